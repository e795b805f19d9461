"""The main window: assembles the registered tabs and the device, task and notification docks."""
from __future__ import annotations

import logging

from PySide6.QtCore import QByteArray, Qt
from PySide6.QtGui import QAction, QCloseEvent, QKeySequence
from PySide6.QtWidgets import QDockWidget, QLabel, QMainWindow, QMessageBox, QTabWidget

from app import __version__
from app.tabs import TABS, TabSpec
from widgets.common.context import StudioContext
from widgets.common.device_panel import DevicePanel
from widgets.common.gui_gc import GuiThreadCollection
from widgets.common.notifications import NotificationPanel
from widgets.common.task_panel import TaskPanel

log = logging.getLogger(__name__)


class MainWindow(QMainWindow):
    def __init__(self, context: StudioContext, tabs: tuple[TabSpec, ...] = TABS,
                 remember_layout: bool = True):
        super().__init__()
        self._collection = GuiThreadCollection()      # gc only on the GUI thread (gui_gc.py)
        self.remember_layout = remember_layout
        self.context = context
        self.setWindowTitle(f"Light Transport Studio — {context.devices.profile.name}")
        self.setObjectName("main-window")
        self.tab_widget = QTabWidget()
        self.tab_widget.setDocumentMode(True)
        self.tabs = []
        for spec in tabs:
            tab = spec.load()(context)
            self.tabs.append(tab)
            self.tab_widget.addTab(tab, spec.title)
        self.setCentralWidget(self.tab_widget)
        self.device_panel = DevicePanel(context)
        self.task_panel = TaskPanel(context.tasks)
        self.notification_panel = NotificationPanel(context.notifier)
        self.setCorner(Qt.BottomLeftCorner, Qt.LeftDockWidgetArea)
        self.setCorner(Qt.BottomRightCorner, Qt.RightDockWidgetArea)
        self.docks = {
            "devices": self._dock("Devices", self.device_panel, Qt.LeftDockWidgetArea),
            "tasks": self._dock("Tasks", self.task_panel, Qt.BottomDockWidgetArea),
            "notifications": self._dock("Notifications", self.notification_panel,
                                        Qt.BottomDockWidgetArea),
        }
        # tasks and notifications share the bottom strip; the workspace keeps the full width
        self.splitDockWidget(self.docks["tasks"], self.docks["notifications"], Qt.Horizontal)
        self._build_menus()
        self.status_label = QLabel()
        # as wide as its longest text from the start: the status bar does not jump (and the
        # text is never cut) while short tasks come and go
        self.status_label.setMinimumWidth(
            self.status_label.fontMetrics().horizontalAdvance("99 tasks running") + 8)
        self.status_label.setAlignment(Qt.AlignRight | Qt.AlignVCenter)
        self.statusBar().addPermanentWidget(self.status_label)
        # bound methods, not lambdas: Qt drops the connections when the window is destroyed
        context.tasks.task_added.connect(self._update_status)
        context.tasks.task_finished.connect(self._update_status)
        context.notifier.posted.connect(self._show_notification)
        self._update_status()
        self.restore_settings()

    def _dock(self, title: str, widget, area) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(f"dock-{title.lower()}")
        dock.setWidget(widget)
        self.addDockWidget(area, dock)
        return dock

    def _build_menus(self) -> None:
        file_menu = self.menuBar().addMenu("&File")
        quit_action = QAction("&Quit", self, shortcut=QKeySequence.Quit)
        quit_action.triggered.connect(self.close)
        file_menu.addAction(quit_action)
        devices_menu = self.menuBar().addMenu("&Devices")
        reconnect = QAction("&Reconnect all", self)
        reconnect.triggered.connect(lambda: self.context.devices.connect_all())
        devices_menu.addAction(reconnect)
        view_menu = self.menuBar().addMenu("&View")
        for dock in self.docks.values():
            view_menu.addAction(dock.toggleViewAction())
        help_menu = self.menuBar().addMenu("&Help")
        about = QAction("&About", self)
        about.triggered.connect(lambda: QMessageBox.about(
            self, "Light Transport Studio",
            f"Light Transport Studio {__version__}\nProfile: {self.context.devices.profile.source}"))
        help_menu.addAction(about)

    def _show_notification(self, notification) -> None:
        if notification.level != "info":
            self.statusBar().showMessage(notification.message, 8000)

    def _update_status(self, _task=None) -> None:
        running = len(self.context.tasks.active)
        self.status_label.setText(f"{running} task{'s' if running != 1 else ''} running"
                                  if running else "idle")

    # settings ---------------------------------------------------------------------------
    def restore_settings(self) -> None:
        settings = self.context.settings
        geometry = settings.value("window/geometry") if self.remember_layout else None
        if isinstance(geometry, QByteArray) and not geometry.isEmpty():
            self.restoreGeometry(geometry)
        else:
            self.resize(1400, 900)
        state = settings.value("window/state") if self.remember_layout else None
        if isinstance(state, QByteArray) and not state.isEmpty():
            self.restoreState(state)
        else:  # first start: give the docks room for their columns
            devices_width = max(340, self.device_panel.sizeHint().width())
            self.resizeDocks([self.docks["devices"], self.docks["tasks"]],
                             [devices_width, 330], Qt.Horizontal)
            self.resizeDocks([self.docks["notifications"]], [190], Qt.Vertical)
        index = int(settings.value("window/tab", 0)) if self.remember_layout else 0
        if 0 <= index < self.tab_widget.count():
            self.tab_widget.setCurrentIndex(index)
        for tab in self.tabs:
            settings.beginGroup(f"tabs/{tab.key}")
            tab.restore_settings(settings)
            settings.endGroup()

    def save_settings(self) -> None:
        settings = self.context.settings
        if self.remember_layout:
            settings.setValue("window/geometry", self.saveGeometry())
            settings.setValue("window/state", self.saveState())
            settings.setValue("window/tab", self.tab_widget.currentIndex())
        for tab in self.tabs:
            settings.beginGroup(f"tabs/{tab.key}")
            tab.save_settings(settings)
            settings.endGroup()
        settings.sync()

    def closeEvent(self, event: QCloseEvent) -> None:
        self.save_settings()
        for tab in self.tabs:        # each tab stops its streams and timers, closes its views
            tab.close()
        self._collection.stop()
        super().closeEvent(event)
