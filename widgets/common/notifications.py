"""The one notification channel: messages for the user, with details (tracebacks) for the log.

`Notifier.post` may be called from any thread; the panel shows notifications on the GUI thread.
Log records of level WARNING and above from any logger become notifications too, so device
threads can report through ``logging`` without knowing about Qt.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (QLabel, QPlainTextEdit, QPushButton, QSplitter, QTabWidget,
                               QTreeWidget, QTreeWidgetItem, QWidget)

from widgets.common.layout import summary_panel

LEVEL_COLOURS = {"info": "#2b6cb0", "warning": "#b7791f", "error": "#c53030"}


@dataclass(frozen=True)
class Notification:
    level: str                     # info | warning | error
    message: str
    details: str = ""
    source: str = ""
    time_s: float = field(default_factory=time.time)


class Notifier(QObject):
    """Posts notifications and mirrors the log into the panel."""

    posted = Signal(object)        # Notification
    logged = Signal(str)           # one formatted log line

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self.history: list[Notification] = []
        self.posted.connect(self.history.append)
        self._handler = _SignalLogHandler(self)

    def post(self, level: str, message: str, details: str = "", source: str = "") -> None:
        self.posted.emit(Notification(level, message, details, source))

    def info(self, message: str, **kw) -> None:
        self.post("info", message, **kw)

    def warning(self, message: str, **kw) -> None:
        self.post("warning", message, **kw)

    def error(self, message: str, **kw) -> None:
        self.post("error", message, **kw)

    def install_log_handler(self, level: int = logging.INFO) -> None:
        self._handler.setLevel(level)
        logging.getLogger().addHandler(self._handler)

    def remove_log_handler(self) -> None:
        logging.getLogger().removeHandler(self._handler)


class _SignalLogHandler(logging.Handler):
    def __init__(self, notifier: Notifier):
        super().__init__()
        self.notifier = notifier
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s",
                                            "%H:%M:%S"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            line = self.format(record)
            self.notifier.logged.emit(line)
            if record.levelno >= logging.WARNING and not getattr(record, "notified", False):
                level = "error" if record.levelno >= logging.ERROR else "warning"
                details = self.formatter.formatException(record.exc_info) if record.exc_info else ""
                self.notifier.post(level, record.getMessage(), details=details, source=record.name)
        except RuntimeError:  # the notifier was deleted during shutdown
            pass


class NotificationPanel(QWidget):
    """Notifications (newest first, details on selection) above the running log."""

    def __init__(self, notifier: Notifier, parent: QWidget | None = None):
        super().__init__(parent)
        self.notifier = notifier
        self.list = QTreeWidget()
        self.list.setHeaderLabels(["Time", "Level", "Message"])
        self.list.setRootIsDecorated(False)
        self.list.setColumnWidth(0, 70)
        self.list.setColumnWidth(1, 60)
        self.list.setMinimumHeight(60)
        self.details = QPlainTextEdit(readOnly=True)
        self.details.setPlaceholderText("Select a notification to see its details.")
        self.log_view = QPlainTextEdit(readOnly=True)
        self.log_view.setMaximumBlockCount(5000)
        self.log_view.setPlaceholderText("Log")
        self.summary = QLabel("No notifications")
        clear = QPushButton("Clear")
        clear.clicked.connect(self.clear)
        splitter = QSplitter(Qt.Horizontal)
        splitter.addWidget(self.list)
        splitter.addWidget(self.details)
        splitter.setSizes([700, 300])
        self.views = QTabWidget()
        self.views.addTab(splitter, "Notifications")
        self.views.addTab(self.log_view, "Log")
        summary_panel(self, self.summary, clear, self.views)
        notifier.posted.connect(self.add)
        notifier.logged.connect(self.log_view.appendPlainText)
        self.list.currentItemChanged.connect(self._show_details)
        for notification in notifier.history:
            self.add(notification)

    def add(self, n: Notification) -> None:
        item = QTreeWidgetItem([time.strftime("%H:%M:%S", time.localtime(n.time_s)), n.level,
                                n.message])
        item.setData(0, Qt.UserRole, n)
        item.setToolTip(2, n.message)
        item.setForeground(1, QBrush(QColor(LEVEL_COLOURS.get(n.level, "#000000"))))
        self.list.insertTopLevelItem(0, item)
        if n.details:
            self.log_view.appendPlainText(f"{n.level.upper()}: {n.message}\n{n.details}")
        self._update_summary()

    def _update_summary(self) -> None:
        count = self.list.topLevelItemCount()
        errors = sum(1 for i in range(count)
                     if self.list.topLevelItem(i).data(0, Qt.UserRole).level == "error")
        self.summary.setText(f"{count} notification{'s' if count != 1 else ''}"
                             + (f", {errors} error{'s' if errors != 1 else ''}" if errors else ""))

    def _show_details(self, item: QTreeWidgetItem | None, _previous=None) -> None:
        if item is None:
            self.details.clear()
            return
        n: Notification = item.data(0, Qt.UserRole)
        text = n.message + (f"\n\nfrom {n.source}" if n.source else "")
        self.details.setPlainText(text + (f"\n\n{n.details}" if n.details else ""))

    def clear(self) -> None:
        self.list.clear()
        self.details.clear()
        self._update_summary()
