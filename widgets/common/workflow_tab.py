"""The template every workflow tab shares: a header, the devices it uses, and its body.

A tab subclass sets the class attributes and overrides `build_body`; until its workflow is
built, the default body says what the tab will do. Tabs keep their own settings under
their ``key`` group in the studio's QSettings.
"""
from __future__ import annotations

from typing import ClassVar

from PySide6.QtCore import QSettings, Qt
from PySide6.QtWidgets import (QFormLayout, QGroupBox, QHBoxLayout, QLabel, QVBoxLayout,
                               QWidget)

from devices.protocols import ROLE_LABELS
from widgets.common.context import StudioContext
from widgets.common.device_panel import STATE_COLOURS


class WorkflowTab(QWidget):
    key: ClassVar[str] = ""
    title: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    roles: ClassVar[tuple[str, ...]] = ()
    planned: ClassVar[tuple[str, ...]] = ()      # what the workflow will do, step by step
    seed_sections: ClassVar[str] = ""
    body_expands: ClassVar[bool] = False         # True once a tab has a real workspace

    def __init__(self, context: StudioContext, parent: QWidget | None = None):
        super().__init__(parent)
        self.context = context
        self.setObjectName(f"tab-{self.key}")
        header = QLabel(f"<h2>{self.title}</h2><p>{self.summary}</p>")
        header.setWordWrap(True)
        header.setTextFormat(Qt.RichText)
        self.device_labels: dict[str, QLabel] = {}
        devices_box = QGroupBox("Devices used")
        form = QFormLayout(devices_box)
        for role in self.roles:
            label = QLabel()
            label.setTextFormat(Qt.RichText)
            self.device_labels[role] = label
            form.addRow(ROLE_LABELS[role] + ":", label)
        top = QHBoxLayout()
        top.addWidget(header, 3)
        top.addWidget(devices_box, 2)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(self.build_body(), 1 if self.body_expands else 0)
        if not self.body_expands:
            layout.addStretch(1)
        context.devices.changed.connect(self.refresh_devices)
        self.refresh_devices()

    def build_body(self) -> QWidget:
        """The workflow's own widgets. Default: what the workflow will do, step by step."""
        box = QGroupBox("What this workflow does")
        steps = "".join(f"<li>{step}</li>" for step in self.planned)
        text = QLabel(f"<ol>{steps}</ol><p><i>Method: {self.seed_sections}. "
                      "This workflow is not built yet; the devices it needs are listed above "
                      "and can be connected and checked from the device panel.</i></p>")
        text.setWordWrap(True)
        text.setTextFormat(Qt.RichText)
        text.setAlignment(Qt.AlignTop | Qt.AlignLeft)
        QVBoxLayout(box).addWidget(text)
        return box

    def refresh_devices(self, role: str = "") -> None:
        for name, label in self.device_labels.items():
            if role and name != role:
                continue
            slot = self.context.devices.slot(name)
            plugin = slot.config.plugin if slot.config else "not configured"
            colour = STATE_COLOURS.get(slot.state, "#000000")
            label.setText(f"{plugin} — <span style='color:{colour}'>{slot.state}</span>")
            label.setToolTip(slot.error or slot.identity or "")

    # settings -------------------------------------------------------------------------
    def save_settings(self, settings: QSettings) -> None:
        """Store the tab's own settings (override; call within the tab's group)."""

    def restore_settings(self, settings: QSettings) -> None:
        """Restore what `save_settings` stored (override)."""
