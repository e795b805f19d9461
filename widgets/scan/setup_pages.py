"""The guided scan's first steps: mode and object, orientations and sheets, the calibration.

Plain input pages: they hold the widgets the tab reads into `ScanSettings` (and saves with
`widgets.common.settings_fields`) and show what the model says about them; no decisions.
"""
from __future__ import annotations

import html

from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout,
                               QGroupBox, QHBoxLayout, QLineEdit, QPushButton, QSpinBox,
                               QVBoxLayout, QWidget)

from processing.rig.shapes import BUILTIN_SHAPES
from widgets.common.layout import wrapped

MESH_FILE_ITEM = "mesh file…"
MODE_TEXT = {
    "surface": "<b>Surface scan</b> — opaque, glossy or dark objects: the laser sheet is cut "
               "off where it meets the surface; several orientations are merged into one "
               "mesh (seed §3.5).",
    "volume": "<b>Volume scan</b> — clear objects in an index-matched liquid: the sheets "
              "light the object's inside, which is segmented, resampled into voxels and "
              "turned into an isosurface (seed §3.6). One orientation.",
}


class ObjectPage(QWidget):
    """Step 1: the scan mode and the object (the virtual rig's shape or mesh file)."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.mode_combo = QComboBox()
        self.mode_combo.addItems(list(MODE_TEXT))
        self.mode_text = wrapped(rich=True)
        self.object_combo = QComboBox()
        self.object_combo.addItems([*BUILTIN_SHAPES, MESH_FILE_ITEM])
        self.size_spin = QDoubleSpinBox()
        self.size_spin.setRange(5.0, 120.0)
        self.size_spin.setValue(40.0)
        self.size_spin.setSuffix(" mm")
        self.mesh_path = QLineEdit()
        self.mesh_path.setPlaceholderText("a .ply, .stl, .obj, .vtk or .vtp file")
        self.mesh_button = QPushButton("Choose…")
        self.bench_text = wrapped()
        mode_box = QGroupBox("Mode")
        form = QFormLayout(mode_box)
        form.addRow("Scan:", self.mode_combo)
        form.addRow(self.mode_text)
        self.object_box = QGroupBox("Object")
        form = QFormLayout(self.object_box)
        form.addRow("Object:", self.object_combo)
        mesh_row = QHBoxLayout()
        mesh_row.addWidget(self.mesh_path, 1)
        mesh_row.addWidget(self.mesh_button)
        form.addRow("Mesh file:", mesh_row)
        form.addRow("Size:", self.size_spin)
        form.addRow(self.bench_text)
        column = QVBoxLayout(self)
        column.addWidget(mode_box)
        column.addWidget(self.object_box)
        column.addStretch(1)
        self.mode_combo.currentTextChanged.connect(self._mode_chosen)
        self.object_combo.currentTextChanged.connect(self._object_chosen)
        self.mesh_button.clicked.connect(self._ask_mesh)
        self._mode_chosen(self.mode_combo.currentText())
        self._object_chosen(self.object_combo.currentText())

    def object_spec(self) -> str:
        """The built-in shape's name or the mesh file's path."""
        name = self.object_combo.currentText()
        return self.mesh_path.text().strip() if name == MESH_FILE_ITEM else name

    def set_virtual_rig(self, virtual: bool) -> None:
        """On a bench the object is what is mounted: the rig's object choice is off."""
        for widget in (self.object_combo, self.size_spin, self.mesh_path, self.mesh_button):
            widget.setEnabled(virtual)
        self.bench_text.setText(
            "The virtual rig mounts this object on its turntable when the scan starts." if virtual
            else "Bench: the scan records what is mounted on the turntable now — mount the "
                 "object, then go on.")
        if virtual:
            self._object_chosen(self.object_combo.currentText())

    def _mode_chosen(self, mode: str) -> None:
        self.mode_text.setText(MODE_TEXT.get(mode, ""))

    def _object_chosen(self, name: str) -> None:
        mesh = name == MESH_FILE_ITEM and self.object_combo.isEnabled()
        self.mesh_path.setEnabled(mesh)
        self.mesh_button.setEnabled(mesh)

    def _ask_mesh(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Mesh file", "",
                                              "Meshes (*.ply *.stl *.obj *.vtk *.vtp)")
        if path:
            self.mesh_path.setText(path)


class OrientationsPage(QWidget):
    """Step 2: the turntable orientations and the sheets of each sweep."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.orientations_edit = QLineEdit("0, 120, 240")
        self.orientations_edit.setToolTip("angles in degrees (0, 120, 240) or a count (3x)")
        self.sheets_spin = QSpinBox()
        self.sheets_spin.setRange(3, 4096)
        self.sheets_spin.setValue(256)
        self.summary = wrapped()
        box = QGroupBox("Orientations and sheets")
        form = QFormLayout(box)
        form.addRow("Orientations (°):", self.orientations_edit)
        form.addRow("Sheets per sweep:", self.sheets_spin)
        form.addRow(self.summary)
        column = QVBoxLayout(self)
        column.addWidget(box)
        column.addWidget(wrapped("Each orientation is one sweep of the laser sheet over the "
                                 "object; all of them are recorded as one session, which a "
                                 "stop leaves resumable."))
        column.addStretch(1)


class CalibrationPage(QWidget):
    """Step 3: the scanner calibration and whether it fits the scan."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.path_edit = QLineEdit()
        self.path_edit.setReadOnly(True)
        self.path_edit.setPlaceholderText("no calibration chosen")
        self.choose_button = QPushButton("Choose calibration…")
        self.check_label = wrapped(rich=True)
        box = QGroupBox("Scanner calibration")
        form = QFormLayout(box)
        row = QHBoxLayout()
        row.addWidget(self.path_edit, 1)
        row.addWidget(self.choose_button)
        form.addRow("File:", row)
        form.addRow(self.check_label)
        column = QVBoxLayout(self)
        column.addWidget(box)
        column.addWidget(wrapped("The calibration must be of this camera's resolution, of "
                                 "the projector's sheet count and of the scan's mode "
                                 "(surface or volume geometry). Calibrate in the Scanner "
                                 "calibration tab."))
        column.addStretch(1)

    def ask_calibration(self) -> str | None:
        path, _ = QFileDialog.getOpenFileName(self, "Scanner calibration", "",
                                              "Calibration (*.npz)")
        return path or None

    def show_check(self, text: str, usable: bool) -> None:
        colour = "#1a7f37" if usable else "#b42318"
        self.check_label.setText(f"<span style='color:{colour}'>{'✓' if usable else '✗'} "
                                 f"{html.escape(text, quote=False)}</span>")
