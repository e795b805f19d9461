"""Labels and layouts the tabs' pages and the studio's panels share."""
from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QHBoxLayout, QLabel, QLayout, QPushButton, QVBoxLayout, QWidget


def wrapped(text: str = "", rich: bool = False) -> QLabel:
    """A label that wraps its words; ``rich``: ``text`` is HTML (``<i>``, ``<b>``, links)."""
    label = QLabel(text)
    label.setWordWrap(True)
    if rich:
        label.setTextFormat(Qt.RichText)
    return label


def main_beside_column(page: QWidget, main: QWidget | QLayout, column: QVBoxLayout, *,
                       min_width: int) -> QWidget:
    """Lay ``page`` out as ``main`` (3/5 of the width) beside ``column`` (2/5, at least
    ``min_width`` pixels); the column's widget."""
    side = QWidget()
    side.setLayout(column)
    side.setMinimumWidth(min_width)
    layout = QHBoxLayout(page)
    if isinstance(main, QLayout):
        layout.addLayout(main, 3)
    else:
        layout.addWidget(main, 3)
    layout.addWidget(side, 2)
    return side


def summary_panel(panel: QWidget, summary: QLabel, button: QPushButton, body: QWidget) -> None:
    """Lay ``panel`` out as a row of ``summary`` (taking the width) and ``button``, above
    ``body``."""
    top = QHBoxLayout()
    top.addWidget(summary, 1)
    top.addWidget(button)
    layout = QVBoxLayout(panel)
    layout.setContentsMargins(2, 2, 2, 2)
    layout.addLayout(top)
    layout.addWidget(body)
