"""Find the controls a user cannot see: buttons, inputs and labels with text that lie outside
the window, are cut by a parent, a scroll area's viewport or a splitter, are squeezed smaller
than their text, and item-view cells and plot axes that are cut off.

`hidden_controls(window, scrolling=…)` walks the widget tree of a shown window and returns
one line per problem, naming the widget (class, text, the chain of its named parents) and what
is wrong. ``scrolling`` lists the scroll areas meant to scroll vertically (a list of task rows,
a long column of parameters): inside them a control may lie above or below the viewport (the
user scrolls to it), but must not be cut sideways.
"""
from __future__ import annotations

from collections.abc import Iterable

import pyqtgraph as pg
from PySide6.QtCore import QModelIndex, QRect, Qt
from PySide6.QtWidgets import (QAbstractButton, QAbstractItemView, QAbstractScrollArea,
                               QAbstractSlider, QAbstractSpinBox, QComboBox, QGraphicsView,
                               QGroupBox, QLabel, QLineEdit, QTabBar, QWidget)

CONTROLS = (QAbstractButton, QLineEdit, QAbstractSpinBox, QComboBox, QAbstractSlider, QLabel,
            QTabBar, QGraphicsView, QAbstractItemView)
TOLERANCE_PX = 1
ELLIPSIS = "…"
FAR = 10 ** 7


def describe(widget: QWidget) -> str:
    """``QPushButton 'Default set' in WavesTab › QGroupBox 'Frequencies (Hz)'``."""
    def name(w: QWidget) -> str:
        text = ""
        if isinstance(w, (QAbstractButton, QLabel, QLineEdit)):
            text = w.text()
        elif isinstance(w, QGroupBox):
            text = w.title()
        elif isinstance(w, QComboBox):
            text = w.currentText()
        text = " ".join(text.split())
        text = f" {text[:40]!r}" if text else ""
        return f"{type(w).__name__}{text}" + (f" #{w.objectName()}" if w.objectName() else "")

    chain, parent = [], widget.parentWidget()
    while parent is not None:
        if isinstance(parent, QGroupBox) or parent.objectName().startswith(("tab-", "dock-")) \
                or type(parent).__module__.startswith("widgets."):
            chain.append(name(parent))
        parent = parent.parentWidget()
    return name(widget) + (" in " + " › ".join(reversed(chain)) if chain else "")


def window_rect(widget: QWidget, window: QWidget, rect: QRect | None = None) -> QRect:
    rect = widget.rect() if rect is None else rect
    return QRect(widget.mapTo(window, rect.topLeft()), rect.size())


def visible_part(widget: QWidget, window: QWidget, scrolling: set[int],
                 rect: QRect | None = None) -> QRect:
    """What of ``rect`` (default: the whole widget) the user sees, in window coordinates: the
    rectangle clipped by every parent and by the window. Inside one of the ``scrolling`` areas
    only sideways: above or below its viewport the user scrolls to it (the area itself is
    checked on its own)."""
    visible = window_rect(widget, window, rect)
    sideways_only = False
    child, parent = widget, widget.parentWidget()
    while parent is not None and child is not window:
        clip = window_rect(parent, window)
        area = parent.parentWidget()
        if isinstance(area, QAbstractScrollArea) and parent is area.viewport() \
                and id(area) in scrolling:
            sideways_only = True
        if sideways_only:
            clip = QRect(clip.left(), -FAR, clip.width(), 2 * FAR)
        visible = visible.intersected(clip)
        child, parent = parent, parent.parentWidget()
    return visible


def _inside(part: QRect, whole: QRect) -> bool:
    return (part.width() >= whole.width() - TOLERANCE_PX
            and part.height() >= whole.height() - TOLERANCE_PX)


def _too_small(widget: QWidget) -> str | None:
    """Why the widget is smaller than its text needs, if it is."""
    size = widget.size()
    if isinstance(widget, QLabel):
        pixmap = widget.pixmap()
        if not widget.text().strip() or pixmap is not None and not pixmap.isNull():
            return None
        contents = widget.contentsRect()
        if ELLIPSIS in widget.text() and widget.toolTip():
            # elided on purpose, the whole text in its tooltip: what it shows must fit
            needed = widget.fontMetrics().horizontalAdvance(widget.text())
            if needed > contents.width() + TOLERANCE_PX:
                return f"its elided text needs {needed} px, it has {contents.width()}"
            return None
        if widget.wordWrap():
            needed = widget.heightForWidth(widget.width())
            if needed > size.height() + TOLERANCE_PX:
                return f"its wrapped text needs {needed} px height, it has {size.height()}"
            return None
        hint = widget.sizeHint()
        if hint.width() > size.width() + TOLERANCE_PX or \
                hint.height() > size.height() + TOLERANCE_PX:
            return (f"its text needs {hint.width()}×{hint.height()} px, it has "
                    f"{size.width()}×{size.height()} (contents {contents.width()}×"
                    f"{contents.height()})")
        return None
    if isinstance(widget, (QAbstractButton, QAbstractSpinBox)):
        hint = widget.minimumSizeHint()
        if hint.width() > size.width() + TOLERANCE_PX or \
                hint.height() > size.height() + TOLERANCE_PX:
            return (f"squeezed to {size.width()}×{size.height()} px, its text needs "
                    f"{hint.width()}×{hint.height()}")
    return None


def _tab_problems(bar: QTabBar, window: QWidget, scrolling: set[int]) -> list[str]:
    problems = []
    for index in range(bar.count()):
        if not bar.isTabVisible(index):
            continue
        rect = bar.tabRect(index)
        part = visible_part(bar, window, scrolling, rect)
        if not _inside(part, rect) or not bar.rect().contains(rect):
            problems.append(f"tab {bar.tabText(index)!r} of {describe(bar)}: cut off "
                            f"(shows {part.width()}×{part.height()} of {rect.width()}×"
                            f"{rect.height()} px)")
    return problems


def _item_view_problems(view: QAbstractItemView, elided_columns: set[tuple[int, int]]
                        ) -> list[str]:
    """Cells whose text does not fit their column, and columns beyond the viewport's width."""
    model = view.model()
    if model is None:
        return []
    problems = []
    viewport = view.viewport().rect()
    metrics = view.fontMetrics()
    margin = 2 * (view.style().pixelMetric(view.style().PixelMetric.PM_FocusFrameHMargin,
                                           None, view) + 1)

    def walk(parent):
        for row in range(model.rowCount(parent)):
            for column in range(model.columnCount(parent)):
                index = model.index(row, column, parent)
                yield index
            first = model.index(row, 0, parent)
            if hasattr(view, "isExpanded") and view.isExpanded(first):
                yield from walk(first)

    for index in walk(QModelIndex()):
        if (id(view), index.column()) in elided_columns:
            continue
        if hasattr(view, "isColumnHidden") and view.isColumnHidden(index.column()):
            continue
        text = model.data(index, Qt.DisplayRole)
        if text in (None, ""):
            continue
        rect = view.visualRect(index)
        if rect.isEmpty() or rect.bottom() < viewport.top() or rect.top() > viewport.bottom():
            continue                          # rows scroll vertically: that is what lists do
        needed = metrics.horizontalAdvance(str(text)) + margin
        if model.data(index, Qt.DecorationRole) is not None:
            needed += view.iconSize().width() + 4
        where = f"cell {str(text)[:40]!r} of {describe(view)}"
        shown = rect.intersected(QRect(viewport.left(), rect.top(), viewport.width(),
                                       rect.height()))
        if rect.width() < needed:
            problems.append(f"{where}: its column is {rect.width()} px, the text needs "
                            f"{needed}")
        elif shown.width() < needed - TOLERANCE_PX:
            problems.append(f"{where}: lies outside the view's {viewport.width()} px width "
                            f"(the cell at {rect.left()} … {rect.right()} shows "
                            f"{max(shown.width(), 0)} of the {needed} px its text needs)")
    return problems


def _graphics_name(item, view: QGraphicsView) -> str:
    """``label 'arcsine' in plot 'PDF of δ_x' of GraphicsLayoutWidget in WavesTab …``."""
    plot = item
    while plot is not None and not isinstance(plot, pg.PlotItem):
        plot = plot.parentItem()
    where = describe(view)
    if plot is not None and plot is not item and plot.titleLabel.text:
        where = f"plot {plot.titleLabel.text!r} of {where}"
    if isinstance(item, pg.LabelItem) and item.text:
        return f"label {item.text!r} in {where}"
    if isinstance(item, pg.PlotItem) and item.titleLabel.text:
        return f"plot {item.titleLabel.text!r} of {where}"
    return f"{type(item).__name__} in {where}"


def _plot_problems(view: QGraphicsView) -> list[str]:
    """What of a pyqtgraph canvas is cut off: its plots, images and labels beyond the view,
    axis labels wider than their plot (they run into the next one), plots with no room."""
    problems = []
    scene = view.scene()
    if scene is None:
        return problems
    viewport = view.viewport().rect().adjusted(-TOLERANCE_PX, -TOLERANCE_PX, TOLERANCE_PX,
                                               TOLERANCE_PX)

    def shown(item) -> QRect:
        return view.mapFromScene(item.sceneBoundingRect()).boundingRect()

    for item in scene.items():
        if not item.isVisible() or not isinstance(item, (pg.PlotItem, pg.ViewBox, pg.LabelItem,
                                                         pg.AxisItem)):
            continue
        rect = shown(item)
        if rect.isEmpty():
            continue
        name = _graphics_name(item, view)
        if not viewport.contains(rect):
            what = {pg.ViewBox: "the data area",
                    pg.AxisItem: f"the {getattr(item, 'orientation', '')} axis"
                    }.get(type(item), "")
            problems.append(f"{(what + ' of ') if what else ''}{name} is cut off (at "
                            f"{rect.left()}, {rect.top()} size {rect.width()}×{rect.height()} "
                            f"in a {viewport.width()}×{viewport.height()} view)")
        if isinstance(item, pg.AxisItem) and item.label.isVisible() and item.label.toPlainText():
            owner = item.parentItem()
            while owner is not None and not isinstance(owner, pg.PlotItem):
                owner = owner.parentItem()
            label = shown(item.label)
            if owner is not None and item.orientation in ("bottom", "top") and \
                    label.width() > shown(owner).width() + TOLERANCE_PX:
                problems.append(f"the {item.orientation} axis label "
                                f"{item.label.toPlainText()!r} of {_graphics_name(owner, view)} "
                                f"is {label.width()} px wide, its plot {shown(owner).width()} "
                                "px (it runs into its neighbours)")
        if isinstance(item, pg.PlotItem) and not isinstance(item, pg.ColorBarItem) and (
                shown(item.vb).width() < 40 or shown(item.vb).height() < 40):
            problems.append(f"{name} has no room: its data area is {shown(item.vb).width()}×"
                            f"{shown(item.vb).height()} px")
    return problems


def hidden_controls(window: QWidget, *, scrolling: Iterable[QAbstractScrollArea] = (),
                    elided: Iterable[tuple[QAbstractItemView, int]] = ()) -> list[str]:
    """Every visible control of ``window`` the user cannot fully see, one line each.

    ``elided``: (item view, column) whose cells are cut by design (their full text is shown
    elsewhere, e.g. a details pane).
    """
    scrolling_ids = {id(area) for area in scrolling}
    elided_columns = {(id(view), column) for view, column in elided}
    problems = []
    for widget in [window, *window.findChildren(QWidget)]:
        if not (isinstance(widget, CONTROLS) or id(widget) in scrolling_ids) \
                or not widget.isVisible():
            continue
        if isinstance(widget, QLabel) and not widget.text().strip():
            continue
        whole = window_rect(widget, window)
        part = visible_part(widget, window, scrolling_ids)
        if whole.isEmpty():
            problems.append(f"{describe(widget)}: has no size ({whole.width()}×"
                            f"{whole.height()} px)")
            continue
        if not _inside(part, whole):
            problems.append(f"{describe(widget)}: cut off — {part.width()}×{part.height()} of "
                            f"{whole.width()}×{whole.height()} px in view (at "
                            f"{whole.left()}, {whole.top()} in the window)")
            continue
        reason = _too_small(widget)
        if reason:
            problems.append(f"{describe(widget)}: {reason}")
        if isinstance(widget, QTabBar):
            problems += _tab_problems(widget, window, scrolling_ids)
        if isinstance(widget, QAbstractItemView):
            problems += _item_view_problems(widget, elided_columns)
        if isinstance(widget, QGraphicsView):
            problems += _plot_problems(widget)
    return problems
