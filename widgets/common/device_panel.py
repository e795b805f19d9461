"""Each role with its plugin, connection and state; the plugin registry with import errors.

The tree shows role, state and plugin (kind, for the registry's plugins) in columns that fit
their longest text; the connection URL or module is in each row's tooltip and in the details
line below the tree, so the panel needs no sideways scrolling (`DevicePanel.sizeHint` is the
width the columns need).
"""
from __future__ import annotations

from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (QHBoxLayout, QHeaderView, QLabel, QPushButton, QTreeWidget,
                               QTreeWidgetItem, QVBoxLayout, QWidget)

from devices.profile import ROLES
from devices.protocols import ROLE_LABELS
from widgets.common.context import StudioContext

STATE_COLOURS = {
    "connected": "#2f855a", "connecting": "#b7791f", "error": "#c53030",
    "disconnected": "#718096", "not configured": "#a0aec0",
}
COLUMNS = ["Role / plugin", "State", "Plugin / kind", "Connection / module"]
CONNECTION_COLUMN = 3                  # kept in the items, shown in tooltips and the details
PLUGIN_STATES = ("ok", "import error")
INDENTATION_PX = 14


class DevicePanel(QWidget):
    """Tree of roles (top) and plugins (below); buttons reconnect or check the selected role."""

    def __init__(self, context: StudioContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.context = context
        self.tree = QTreeWidget()
        self.tree.setHeaderLabels(COLUMNS)
        self.tree.setRootIsDecorated(True)
        self.tree.setIndentation(INDENTATION_PX)
        self.tree.setColumnHidden(CONNECTION_COLUMN, True)
        header = self.tree.header()
        header.setStretchLastSection(False)
        header.setSectionResizeMode(QHeaderView.ResizeToContents)
        # the state column is as wide as its longest possible text, so a state that changes
        # (connecting, not configured, import error) never widens the tree
        header.setSectionResizeMode(1, QHeaderView.Fixed)
        metrics = self.tree.fontMetrics()
        header.resizeSection(1, max([header.sectionSizeHint(1)] + [
            metrics.horizontalAdvance(text) + 12 for text in (*STATE_COLOURS, *PLUGIN_STATES)]))
        self.role_items: dict[str, QTreeWidgetItem] = {}
        self.roles_root = QTreeWidgetItem([f"Profile: {context.devices.profile.name}"])
        self.plugins_root = QTreeWidgetItem(["Plugins"])
        self.tree.addTopLevelItems([self.roles_root, self.plugins_root])
        for role in ROLES:
            item = QTreeWidgetItem([ROLE_LABELS[role], "", "", ""])
            item.setData(0, Qt.UserRole, role)
            self.roles_root.addChild(item)
            self.role_items[role] = item
        self._fill_plugins()
        self.roles_root.setExpanded(True)
        self.plugins_root.setExpanded(True)
        self.details = QLabel("Select a role to see its device.")
        self.details.setWordWrap(True)
        self.details.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.details.setStyleSheet("color: #333; padding: 2px;")
        self.reconnect_button = QPushButton("Reconnect")
        self.reconnect_all_button = QPushButton("Reconnect all")
        self.check_button = QPushButton("Self-test")
        self.reconnect_button.clicked.connect(self.reconnect_selected)
        self.reconnect_all_button.clicked.connect(lambda: context.devices.connect_all())
        self.check_button.clicked.connect(self.check_selected)
        buttons = QHBoxLayout()
        for button in (self.reconnect_button, self.check_button, self.reconnect_all_button):
            buttons.addWidget(button)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(2, 2, 2, 2)
        layout.addWidget(self.tree, 1)
        layout.addWidget(self.details)
        layout.addLayout(buttons)
        context.devices.changed.connect(self.refresh)
        self.tree.currentItemChanged.connect(lambda *_: self._update_buttons())
        self.refresh()

    def _fill_plugins(self) -> None:
        bad = 0
        for name, info in sorted(self.context.plugins.items()):
            state = PLUGIN_STATES[0] if info.ok else PLUGIN_STATES[1]
            item = QTreeWidgetItem([name, state, info.kind or "?", info.target])
            item.setToolTip(2, info.target)
            if not info.ok:
                # the reason is the row's tooltip and, selected, the details line (a child
                # row holding the message would make the name column as wide as the message)
                bad += 1
                item.setForeground(1, QBrush(QColor(STATE_COLOURS["error"])))
                item.setToolTip(1, info.traceback or info.error or "")
                item.setToolTip(0, info.error or "")
            self.plugins_root.addChild(item)
        self.plugins_root.setText(1, f"{bad} failed" if bad else "all ok")
        if bad:
            self.plugins_root.setForeground(1, QBrush(QColor(STATE_COLOURS["error"])))
            self.plugins_root.setExpanded(True)

    def sizeHint(self) -> QSize:  # noqa: N802 (Qt)
        """Wide enough for every shown column, with the tree's frame and a scroll bar."""
        tree, header = self.tree, self.tree.header()
        columns = sum(max(tree.sizeHintForColumn(c), header.sectionSizeHint(c))
                      if header.sectionResizeMode(c) != QHeaderView.Fixed
                      else header.sectionSize(c)
                      for c in range(len(COLUMNS)) if not tree.isColumnHidden(c))
        margins = self.layout().contentsMargins()
        width = (columns + 2 * tree.frameWidth() + tree.verticalScrollBar().sizeHint().width()
                 + margins.left() + margins.right())
        return QSize(max(width, super().sizeHint().width()), super().sizeHint().height())

    def selected_role(self) -> str | None:
        item = self.tree.currentItem()
        return item.data(0, Qt.UserRole) if item is not None else None

    def refresh(self, role: str = "") -> None:
        for name in ([role] if role else ROLES):
            slot = self.context.devices.slot(name)
            item = self.role_items[name]
            config = slot.config
            item.setText(1, slot.state)
            item.setText(2, config.plugin if config else "—")
            item.setText(CONNECTION_COLUMN, config.url if config else "")
            item.setToolTip(2, config.url if config else "")
            item.setForeground(1, QBrush(QColor(STATE_COLOURS.get(slot.state, "#000000"))))
            tip = slot.error or slot.identity or ""
            item.setToolTip(1, tip)
            item.setToolTip(0, tip)
        self._update_buttons()

    def _update_buttons(self) -> None:
        role = self.selected_role()
        slot = self.context.devices.slot(role) if role else None
        self._show_details(slot)
        configured = slot is not None and slot.config is not None
        self.reconnect_button.setEnabled(configured and slot.state != "connecting")
        self.check_button.setEnabled(slot is not None and slot.state == "connected")

    def _show_details(self, slot) -> None:
        item = self.tree.currentItem()
        if slot is None:
            plugin = self.context.plugins.get(item.text(0)) if item is not None else None
            if plugin is not None:
                self.details.setText(f"{plugin.name}: {plugin.error}" if not plugin.ok else
                                     f"{plugin.name} ({plugin.kind}) from {plugin.target}, "
                                     f"fills {', '.join(plugin.roles)}")
            else:
                failed = [p.name for p in self.context.plugins.values() if not p.ok]
                self.details.setText("Select a role to see its device." + (
                    f" {len(failed)} plugin(s) failed to import ({', '.join(failed)}): select "
                    "one for the reason." if failed else ""))
            return
        if slot.config is None:
            self.details.setText(f"{ROLE_LABELS[slot.role]}: not in this profile.")
            return
        text = f"<b>{ROLE_LABELS[slot.role]}</b>: {slot.config.plugin} at {slot.config.url} — {slot.state}"
        if slot.identity:
            text += f"<br>{slot.identity}"
        if slot.error:
            text += f"<br><span style='color:{STATE_COLOURS['error']}'>{slot.error}</span>"
        self.details.setText(text)

    def reconnect_selected(self) -> None:
        role = self.selected_role()
        if role:
            self.context.devices.reconnect(role)

    def check_selected(self) -> None:
        role = self.selected_role()
        if role and self.context.devices.slot(role).state == "connected":
            self.context.devices.self_test(role)
