"""Every control in view for a newcomer at the studio's default size (1400 × 900) and at
1280 × 800 (issue 11): on every tab, and on every page of the calibration wizard — target,
capture (live), results (after a fit, with each plot page and the 3D view), validation (before
and after a validation scan) — every visible button, input and label with text lies fully
inside what the window shows (`tests.gui.visibility.hidden_controls`).

The BRRDF tab is checked page by page, before and after a small measurement. Two kinds of
scroll area may scroll vertically: the task panel's list of tasks, and the
space-time tab's column of detection parameters (a long form beside the views); their
controls must still never be cut sideways. The notification list's message column is elided
by design (the full message is in the details pane beside it and in the row's tooltip).
"""
from __future__ import annotations

import os
import re

import pytest
from PySide6.QtWidgets import (QHBoxLayout, QLabel, QMainWindow, QPushButton, QScrollArea,
                               QTreeWidget, QTreeWidgetItem, QVBoxLayout, QWidget)

from devices.workflows.calibration import CalibrationState
from tests.gui.small_rig import record_calibration_session, small_rig_profile
from tests.gui.visibility import hidden_controls, visible_part

SIZES = [(1400, 900), (1280, 800)]
SIZE_IDS = [f"{w}x{h}" for w, h in SIZES]


def tab_of(window, key: str):
    return next(tab for tab in window.tabs if tab.key == key)


def scrolling_areas(window) -> list[QScrollArea]:
    """The scroll areas meant to scroll vertically (see the module docstring)."""
    areas = [window.task_panel.scroll_area]
    column = tab_of(window, "spacetime").sweep_box
    while column is not None and not isinstance(column, QScrollArea):
        column = column.parentWidget()
    assert column is not None, "the space-time controls are no longer in a scroll area"
    return areas + [column]


def problems_at(qtbot, window, size: tuple[int, int], what: str) -> list[str]:
    """The hidden controls of ``window`` resized to ``size``, each line naming ``what``."""
    window.resize(*size)
    qtbot.wait(150)                               # layouts and plots settle on events
    found = []
    if (window.width(), window.height()) != size:
        found.append(f"the window cannot shrink to {size[0]}×{size[1]}: it is "
                     f"{window.width()}×{window.height()}")
    found += hidden_controls(window, scrolling=scrolling_areas(window),
                             elided=[(window.notification_panel.list, 2)])
    save_screenshot(window, f"{what} {size[0]}x{size[1]}")
    return [f"{what} at {size[0]}×{size[1]}: {problem}" for problem in found]


def save_screenshot(window, what: str) -> None:
    """With LTSTUDIO_SCREENSHOTS=FOLDER, the window as checked, one PNG per page and size
    (to look at what the checker saw)."""
    folder = os.environ.get("LTSTUDIO_SCREENSHOTS")
    if folder:
        name = re.sub(r"[^A-Za-z0-9]+", "-", what).strip("-").lower()
        window.grab().save(os.path.join(folder, f"{name}.png"))


def assert_all_in_view(problems: list[str]) -> None:
    assert not problems, f"{len(problems)} controls out of view:\n" + "\n".join(problems)


# --- the checker finds what it is meant to find --------------------------------------------------

def test_the_checker_reports_controls_out_of_view_and_nothing_else(qtbot):
    window = QMainWindow()
    qtbot.addWidget(window)
    body = QWidget()
    layout = QVBoxLayout(body)
    ok = QPushButton("In view")
    layout.addWidget(ok)
    clip = QWidget()                               # a parent too small for its child
    clip.setFixedSize(60, 30)
    cut = QPushButton("Cut by its parent", clip)
    cut.setGeometry(0, 0, 200, 30)
    layout.addWidget(clip)
    squeezed = QPushButton("A squeezed button with a long text")
    squeezed.setFixedWidth(50)
    layout.addWidget(squeezed)
    tree = QTreeWidget()
    tree.setHeaderLabels(["Name", "Far column"])
    tree.setColumnWidth(0, 400)
    tree.addTopLevelItem(QTreeWidgetItem(["short", "beyond the view"]))
    tree.setFixedWidth(200)
    layout.addWidget(tree)
    row = QHBoxLayout()
    label = QLabel("wrapped text " * 30)
    label.setWordWrap(True)
    label.setFixedHeight(20)
    row.addWidget(label)
    layout.addLayout(row)
    window.setCentralWidget(body)
    outside = QPushButton("Outside the window", body)
    outside.move(390, 10)
    window.resize(400, 400)
    window.show()
    qtbot.waitExposed(window)
    problems = hidden_controls(window)
    text = "\n".join(problems)
    assert "'Cut by its parent'" in text and "'Outside the window'" in text
    assert "'A squeezed button with a long text': squeezed" in text
    assert "cell 'beyond the view'" in text and "wrapped text" in text
    assert "'In view'" not in text and "cell 'short'" not in text
    assert len(problems) == 5, text


# --- every tab -----------------------------------------------------------------------------------

@pytest.mark.parametrize("size", SIZES, ids=SIZE_IDS)
def test_every_tab_shows_its_controls(qtbot, make_studio, tmp_path, size):
    from tests.gui.test_spacetime_viewer import (choose_and_wait, open_and_wait,
                                                 write_calibration, write_session)

    window = make_studio()
    problems = []
    for index in range(window.tab_widget.count()):
        if window.tabs[index].key == "waves":
            continue                          # test_the_waves_tab_shows_its_controls
        window.tab_widget.setCurrentIndex(index)
        problems += problems_at(qtbot, window, size, f"tab {window.tab_widget.tabText(index)!r}")
    # the space-time tab with a session open and a calibration chosen
    window.tab_widget.setCurrentWidget(tab_of(window, "spacetime"))
    spacetime = tab_of(window, "spacetime")
    folder = tmp_path / "sessions-of-the-lab" / "scan-2026-12-16-101112"
    write_session(folder)
    open_and_wait(qtbot, spacetime, folder)
    choose_and_wait(qtbot, spacetime, write_calibration(tmp_path / "calibration-of-the-bench.npz"))
    assert "calibration-of-the-bench.npz" in spacetime.session_box.calibration_label.text()
    assert str(folder) in spacetime.sweep_box.session_label.text()
    for page in range(spacetime.pages.count()):
        if spacetime.pages.widget(page) is spacetime.points_page:
            continue                 # its VTK view needs a real X server: the xvfb test below
        spacetime.pages.setCurrentIndex(page)
        problems += problems_at(qtbot, window, size, f"space-time tab, page "
                                f"{spacetime.pages.tabText(page)!r}, session open")
    assert_all_in_view(problems)


@pytest.mark.xvfb
def test_the_space_time_3d_page_keeps_the_controls_in_view(qtbot, make_studio, tmp_path):
    from tests.gui.test_spacetime_viewer import (choose_and_wait, open_and_wait,
                                                 write_calibration, write_session)

    window = make_studio(tab=1)
    spacetime = tab_of(window, "spacetime")
    write_session(tmp_path / "s")
    open_and_wait(qtbot, spacetime, tmp_path / "s")
    choose_and_wait(qtbot, spacetime, write_calibration(tmp_path / "good.npz"))
    spacetime.pages.setCurrentWidget(spacetime.points_page)
    qtbot.waitUntil(lambda: spacetime.points_page.drawn is not None, timeout=30000)
    problems = []
    for size in SIZES:
        problems += problems_at(qtbot, window, size, "space-time tab, page '3D points'")
    assert_all_in_view(problems)


# --- the calibration wizard ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def calibration_session(tmp_path_factory):
    return record_calibration_session(tmp_path_factory.mktemp("wizard") / "calibration")


@pytest.fixture
def wizard(make_studio, tmp_path):
    from widgets.calibration.tab import CalibrationTab

    window = make_studio(profile=str(small_rig_profile(tmp_path / "small.toml")), tab=0)
    return window, window.findChild(CalibrationTab)


def fit_and_wait(qtbot, tab, session) -> None:
    tab.model.start_fit(str(session))
    qtbot.waitUntil(lambda: tab.model.state is not CalibrationState.FITTING, timeout=120000)
    assert tab.model.state is CalibrationState.RESULTS, tab.status.text()


def test_every_page_of_the_calibration_wizard_shows_its_controls(qtbot, wizard,
                                                                 calibration_session):
    window, tab = wizard
    problems = []

    def check(what: str) -> None:
        for size in SIZES:
            problems.extend(problems_at(qtbot, window, size, f"wizard: {what}"))

    check("target page")
    tab.target_page.to_capture_button.click()
    check("capture page")
    tab.mount_target()
    qtbot.waitUntil(lambda: tab.model.state is CalibrationState.LIVE, timeout=60000)
    qtbot.waitUntil(lambda: tab.model.live.get()[1] is not None, timeout=120000)
    qtbot.wait(2 * 300)                            # the live image and its grid are drawn
    assert tab.stack.currentIndex() == 1
    check("capture page, live with the grid")
    fit_and_wait(qtbot, tab, calibration_session)
    assert tab.stack.currentIndex() == 2
    results = tab.results_page
    assert "triangulation error" in results.results_label.text()
    for page in range(results.plots.count()):
        if results.plots.widget(page) is results.volume_page:
            continue                  # the 3D view needs a real X server: the xvfb test below
        results.plots.setCurrentIndex(page)
        check(f"results page, {results.plots.tabText(page)!r}")
    results.to_validation_button.click()
    assert tab.stack.currentIndex() == 3
    check("validation page")
    tab.validation_page.validate_button.click()
    qtbot.waitUntil(lambda: tab.model.validation is not None
                    or tab.model.state is not CalibrationState.VALIDATING
                    and "c00000" in tab.status.text(), timeout=180000)
    assert tab.model.validation is not None, tab.status.text()
    qtbot.waitUntil(lambda: "sphere radius" in tab.validation_page.label.text(), timeout=5000)
    check("validation page with the residual histogram")
    assert_all_in_view(problems)


@pytest.mark.xvfb
def test_the_results_page_keeps_its_controls_in_view_with_the_3d_view(qtbot, wizard,
                                                                      calibration_session):
    window, tab = wizard
    fit_and_wait(qtbot, tab, calibration_session)
    tab.show_3d()
    qtbot.waitUntil(lambda: "calibrated volume:" in tab.results_page.volume_label.text(),
                    timeout=60000)
    interactor = tab.volume_view.interactor
    problems = []
    for size in SIZES:
        problems += problems_at(qtbot, window, size, "wizard: results page with the 3D view")
        # the 3D view itself has room and lies within the page
        shown = visible_part(interactor, window, set())
        if shown.height() < 100 or shown.size() != interactor.size():
            problems.append(f"the 3D view at {size[0]}×{size[1]} shows {shown.width()}×"
                            f"{shown.height()} of {interactor.width()}×{interactor.height()} px"
                            f" (page {tab.results_page.volume_page.height()} px high)")
    for button in (tab.results_page.accept_button, tab.results_page.reject_button):
        assert button.isEnabled()
    assert_all_in_view(problems)


# --- the BRRDF tab --------------------------------------------------------------------------------

def test_every_page_of_the_brrdf_tab_shows_its_controls(qtbot, make_studio):
    """Each page before anything is measured, and again after a small measurement on the
    virtual goniometer: live image and progress, PCA maps, pairs, reconstruction, previews."""
    from tests.gui.test_brrdf_tab import measure_small

    window = make_studio(tab=3)
    tab = tab_of(window, "brrdf")
    problems = []

    def check_pages(when: str) -> None:
        for index in range(tab.pages.count()):
            tab.pages.setCurrentIndex(index)
            name = tab.pages.tabText(index).replace("&&", "&")
            for size in SIZES:
                problems.extend(problems_at(qtbot, window, size,
                                            f"BRRDF tab, page {name!r}, {when}"))

    check_pages("nothing measured")
    measure_small(qtbot, window)
    assert tab.model.previews is not None and tab.model.comparison is not None
    check_pages("after a measurement")
    assert_all_in_view(problems)


# --- the waves tab --------------------------------------------------------------------------------

@pytest.mark.parametrize("size", SIZES, ids=SIZE_IDS)
def test_the_waves_tab_shows_its_controls(qtbot, make_studio, size):
    window = make_studio()
    tab = tab_of(window, "waves")
    window.tab_widget.setCurrentWidget(tab)
    qtbot.waitUntil(lambda: not window.context.tasks.active, timeout=30000)
    problems = []
    pages = tab.previews.pages
    for index in range(pages.count()):             # every preview page, controls beside it
        pages.setCurrentIndex(index)
        problems += problems_at(qtbot, window, size,
                                f"tab 'Wave synthesis', previews '{pages.tabText(index)}'")
    assert_all_in_view(problems)


def test_the_device_panel_fits_its_columns_and_keeps_the_connection(studio):
    """The default dock is as wide as the tree's columns; the URL moved to tooltips."""
    panel = studio.device_panel
    tree = panel.tree
    used = sum(tree.columnWidth(c) for c in range(tree.columnCount())
               if not tree.isColumnHidden(c))
    assert tree.horizontalScrollBar().maximum() == 0 and used <= tree.viewport().width()
    item = panel.role_items["sheet_projector"]
    slot = studio.context.devices.slot("sheet_projector")
    assert item.text(2) == "sim-sheet-projector" and item.toolTip(2) == slot.config.url
    tree.setCurrentItem(item)
    assert slot.config.url in panel.details.text()
    assert panel.width() >= panel.sizeHint().width() - 2
