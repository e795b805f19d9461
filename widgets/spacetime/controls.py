"""The space-time tab's control boxes: sweep and live view, session and calibration, object.

Plain widgets: they hold no state of the workflow; the tab connects their buttons to the
model's intents and shows the model's state in them.
"""
from __future__ import annotations

from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGroupBox,
                               QHBoxLayout, QLabel, QPushButton, QSpinBox, QWidget)

from processing.rig.shapes import BUILTIN_SHAPES

MESH_FILE_ITEM = "mesh file…"


def _wrapping_label(text: str = "") -> QLabel:
    label = QLabel(text)
    label.setWordWrap(True)
    return label


class SweepBox(QGroupBox):
    """Sheets and turntable angle of a sweep, Start / Stop, Live view."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__("Sweep", parent)
        self.sheets_spin = QSpinBox()
        self.sheets_spin.setRange(2, 4096)
        self.sheets_spin.setValue(256)
        self.angle_spin = QDoubleSpinBox()
        self.angle_spin.setRange(-360.0, 360.0)
        self.angle_spin.setSuffix(" °")
        self.start_button = QPushButton("Start sweep")
        self.stop_button = QPushButton("Stop")
        self.stop_button.setEnabled(False)
        self.live_button = QPushButton("Live view")
        self.live_button.setCheckable(True)
        self.session_label = _wrapping_label("frames are recorded into a new session folder")
        form = QFormLayout(self)
        form.addRow("Sheets:", self.sheets_spin)
        form.addRow("Turntable:", self.angle_spin)
        buttons = QHBoxLayout()
        buttons.addWidget(self.start_button)
        buttons.addWidget(self.stop_button)
        form.addRow(buttons)
        form.addRow(self.live_button)
        form.addRow(self.session_label)


class SessionBox(QGroupBox):
    """Open a session (and choose its orientation), choose the calibration."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__("Session and calibration", parent)
        self.open_button = QPushButton("Open session…")
        self.orientation_combo = QComboBox()
        self.orientation_combo.setEnabled(False)
        self.calibration_button = QPushButton("Calibration…")
        self.calibration_label = _wrapping_label("no calibration chosen")
        form = QFormLayout(self)
        form.addRow(self.open_button)
        form.addRow("Orientation:", self.orientation_combo)
        form.addRow(self.calibration_button)
        form.addRow(self.calibration_label)

    def show_orientations(self, degrees: tuple[float, ...], current: int) -> None:
        """List a session's orientations without re-opening it (signals blocked)."""
        combo = self.orientation_combo
        combo.blockSignals(True)
        combo.clear()
        combo.addItems([f"{a:.1f}°" for a in degrees])
        combo.setCurrentIndex(current)
        combo.setEnabled(len(degrees) > 1)
        combo.blockSignals(False)

    def ask_session(self) -> str | None:
        return QFileDialog.getExistingDirectory(self, "Open session", "") or None

    def ask_calibration(self) -> str | None:
        path, _ = QFileDialog.getOpenFileName(self, "Scanner calibration", "",
                                              "Calibration (*.npz)")
        return path or None


class ObjectBox(QGroupBox):
    """The object the virtual rig mounts on its turntable: shape or mesh file, size, mode."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__("Virtual rig: mounted object", parent)
        self.object_combo = QComboBox()
        self.object_combo.addItems([*BUILTIN_SHAPES, MESH_FILE_ITEM])
        self.size_spin = QDoubleSpinBox()
        self.size_spin.setRange(5.0, 120.0)
        self.size_spin.setValue(40.0)
        self.size_spin.setSuffix(" mm")
        self.mode_combo = QComboBox()
        self.mode_combo.addItems(["surface", "volume"])
        self.mount_button = QPushButton("Mount")
        self.object_status = _wrapping_label()
        self.mesh_path: str | None = None
        self.object_combo.activated.connect(self._object_chosen)
        form = QFormLayout(self)
        form.addRow("Object:", self.object_combo)
        form.addRow("Size:", self.size_spin)
        form.addRow("Mode:", self.mode_combo)
        form.addRow(self.mount_button)
        form.addRow(self.object_status)

    def object_spec(self) -> str | None:
        """The built-in shape's name or the mesh file chosen (None: no file yet)."""
        name = self.object_combo.currentText()
        return self.mesh_path if name == MESH_FILE_ITEM else name

    def _object_chosen(self, index: int) -> None:
        if self.object_combo.itemText(index) != MESH_FILE_ITEM:
            return
        path, _ = QFileDialog.getOpenFileName(self, "Mesh file", "",
                                              "Meshes (*.ply *.stl *.obj *.vtk *.vtp)")
        self.mesh_path = path or None
