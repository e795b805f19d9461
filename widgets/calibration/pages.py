"""The wizard's four pages as plain widget groups: target, capture, results, validation.

They only lay out widgets; `widgets.calibration.tab.CalibrationTab` connects them to the
`CalibrationWorkflow` model. Every page keeps its buttons in a fixed row outside the parts
that grow, so they stay in view at the studio's default size (1400 × 900) and at 1280 × 800.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout, QGroupBox,
                               QHBoxLayout, QLabel, QLineEdit, QPushButton, QScrollArea,
                               QSizePolicy, QSpinBox, QTabWidget, QVBoxLayout, QWidget)

from devices.plans.calibration import SCAN_MODES
from devices.workflows.calibration import TARGET_KINDS
from widgets.common.layout import wrapped
from widgets.spacetime.live_view import LiveImageView


class TargetPage(QGroupBox):
    """1 · Target: scan mode, kind, orientations, exposure, sheets, the sheet range (by probe
    or by hand)."""

    def __init__(self, probe_sheets: int):
        super().__init__("1 · Target")
        self.mode_combo = QComboBox()
        self.mode_combo.addItems(SCAN_MODES)
        self.mode_combo.setToolTip("the scans this calibration is for: surface (projector "
                                   "through the front wall, water) or volume (projector "
                                   "through the side wall, index-matched liquid)")
        self.mode_label = wrapped()
        self.target_combo = QComboBox()
        self.target_combo.addItems(TARGET_KINDS)
        self.orientations_edit = QLineEdit("0,180")
        self.exposure_spin = QDoubleSpinBox()
        self.exposure_spin.setRange(0.0, 10000.0)
        self.exposure_spin.setDecimals(1)
        self.exposure_spin.setSuffix(" ms")
        self.exposure_spin.setSpecialValueText("the camera's")      # 0: not set by the plan
        self.exposure_spin.setToolTip("exposure of the calibration frames; the camera's own "
                                      "setting at the minimum")
        self.sheets_spin = QSpinBox()
        self.sheets_spin.setRange(4, 256)
        self.sheets_spin.setValue(12)
        self.first_sheet_spin = QSpinBox()
        self.first_sheet_spin.setRange(0, 4095)
        self.first_sheet_spin.setValue(17)
        self.last_sheet_spin = QSpinBox()
        self.last_sheet_spin.setRange(0, 4095)
        self.last_sheet_spin.setValue(156)
        self.auto_range_check = QCheckBox("find the sheets that cross the target (a coarse "
                                          f"probe of {probe_sheets} sheets first)")
        self.auto_range_check.setChecked(True)
        self.auto_range_check.toggled.connect(self._auto_range_toggled)
        self._auto_range_toggled(True)
        self.mount_button = QPushButton("Mount target")
        self.to_capture_button = QPushButton("Next: capture →")
        self.refit_button = QPushButton("Re-fit a saved session…")
        help_text = wrapped("Stand the target on the turntable, centred, its printed face "
                            "towards the camera. On the virtual rig, <i>Mount target</i> puts "
                            "it there; the live view then shows the grid it finds. The sheets "
                            "are spread over the range that crosses the target, found by a short "
                            "probe (or give the range by hand).", rich=True)
        form = QFormLayout(self)
        form.addRow(help_text)
        form.addRow("Scan mode:", self.mode_combo)
        form.addRow(self.mode_label)          # spanning: a field-column label wraps too tall
        form.addRow("Target:", self.target_combo)
        form.addRow("Orientations (°):", self.orientations_edit)
        form.addRow("Exposure:", self.exposure_spin)
        form.addRow("Sheets:", self.sheets_spin)
        sheets_range = QHBoxLayout()
        sheets_range.addWidget(self.first_sheet_spin)
        sheets_range.addWidget(QLabel("…"))
        sheets_range.addWidget(self.last_sheet_spin)
        sheets_range.addStretch(1)
        form.addRow("Sheet range:", sheets_range)
        form.addRow("", self.auto_range_check)
        buttons = QHBoxLayout()
        for button in (self.mount_button, self.to_capture_button, self.refit_button):
            buttons.addWidget(button)
        buttons.addStretch(1)
        form.addRow(buttons)

    def _auto_range_toggled(self, on: bool) -> None:
        self.first_sheet_spin.setEnabled(not on)
        self.last_sheet_spin.setEnabled(not on)


class CapturePage(QGroupBox):
    """2 · Capture: the live image with the grid and sheet curves drawn, and the buttons."""

    def __init__(self):
        super().__init__("2 · Capture: the turntable turns, the laser sweeps, by themselves")
        self.view = LiveImageView()
        self.view.setMinimumSize(200, 150)
        plot = self.view._plot
        self.grid_item = pg.ScatterPlotItem(size=9, pen=pg.mkPen("#00e000", width=2),
                                            brush=None, symbol="o")
        self.curve_item = pg.ScatterPlotItem(size=2, pen=None, brush=pg.mkBrush("#ff3030"))
        plot.addItem(self.grid_item)
        plot.addItem(self.curve_item)
        self.capture_button = QPushButton("Capture")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.resume_button = QPushButton("Resume")
        self.resume_button.setEnabled(False)
        self.resume_button.setToolTip("continue the interrupted capture at its first unfinished "
                                      "step, in the same session")
        self.back_button = QPushButton("← Target")
        self.detection_label = wrapped()
        buttons = QHBoxLayout()
        for button in (self.back_button, self.capture_button, self.cancel_button,
                       self.resume_button):
            buttons.addWidget(button)
        buttons.addStretch(1)
        layout = QVBoxLayout(self)
        layout.addWidget(self.view, 1)
        layout.addWidget(self.detection_label)
        layout.addLayout(buttons)

    def clear_overlay(self) -> None:
        self.grid_item.setData([], [])
        self.curve_item.setData([], [])


class ResultsPage(QGroupBox):
    """3 · Results: the figures, the save row, and the plots in tabs (the 3D view on demand)."""

    def __init__(self, default_path: str):
        super().__init__("3 · Results")
        self.results_label = wrapped(rich=True)
        self.path_edit = QLineEdit(default_path)
        self.browse_button = QPushButton("…")
        self.accept_button = QPushButton("Accept and save")
        self.reject_button = QPushButton("Reject")
        self.to_validation_button = QPushButton("Validate on the sphere →")
        save = QHBoxLayout()
        save.addWidget(QLabel("Save to:"))
        save.addWidget(self.path_edit, 1)
        for button in (self.browse_button, self.accept_button, self.reject_button,
                       self.to_validation_button):
            save.addWidget(button)
        self.residual_plot = pg.PlotWidget(title="per-pixel ray residual (mm)")
        self.residual_plot.setAspectLocked(True)
        self.residual_plot.invertY(True)
        self.residual_image = pg.ImageItem(axisOrder="row-major")
        self.residual_plot.addItem(self.residual_image)
        self.colour_bar = pg.ColorBarItem(values=(0.0, 1e-3), colorMap=pg.colormap.get("viridis"),
                                          label="mm", interactive=False)
        self.colour_bar.setImageItem(self.residual_image, insert_in=self.residual_plot.getPlotItem())
        self.sheet_plot = pg.PlotWidget(title="sheet residual RMS per sheet (mm)")
        self.sheet_plot.setLabel("bottom", "sheet index t")
        self.volume_page = QWidget()
        self.volume_box = QVBoxLayout(self.volume_page)
        self.volume_label = wrapped("choose this page to build the calibrated volume in 3D")
        self.volume_box.addWidget(self.volume_label)
        self.plots = QTabWidget()
        self.plots.addTab(self.residual_plot, "Ray residual")
        self.plots.addTab(self.sheet_plot, "Residual per sheet")
        self.plots.addTab(self.volume_page, "Calibrated volume (3D)")
        # the figures scroll rather than force the window taller (warnings and left-out frames
        # add lines); the usual seven always show
        self.results_scroll = QScrollArea()
        self.results_scroll.setWidgetResizable(True)
        self.results_scroll.setFrameShape(QScrollArea.NoFrame)
        self.results_scroll.setWidget(self.results_label)
        self.results_scroll.setMinimumHeight(7 * self.results_label.fontMetrics().lineSpacing())
        layout = QVBoxLayout(self)
        layout.addWidget(self.results_scroll)
        layout.addLayout(save)
        layout.addWidget(self.plots, 1)

    def show_residuals(self, residual: np.ndarray) -> None:
        shown = np.nan_to_num(residual, nan=0.0)
        top = float(np.nanmax(residual)) if np.isfinite(residual).any() else 0.0
        top = max(top, 1e-3)
        self.residual_image.setImage(shown, autoLevels=False, levels=(0.0, top))
        self.colour_bar.setLevels((0.0, top))

    def show_per_sheet(self, per_sheet: dict[float, float]) -> None:
        self.sheet_plot.clear()
        if not per_sheet:
            return
        t = np.array(sorted(per_sheet))
        values = np.array([per_sheet[k] for k in t])
        width = 0.6 * (np.min(np.diff(t)) if len(t) > 1 else 1.0)
        self.sheet_plot.addItem(pg.BarGraphItem(x=t, height=values, width=width,
                                                brush="#4080ff"))


class ValidationPage(QGroupBox):
    """4 · Validation: the sphere's size, Validate, the figures and the residual histogram."""

    def __init__(self):
        super().__init__("4 · Validation: scan the sphere, fit a sphere to the points")
        self.sphere_spin = QDoubleSpinBox()
        self.sphere_spin.setRange(1.0, 500.0)
        self.sphere_spin.setDecimals(3)
        self.sphere_spin.setValue(40.0)
        self.sphere_spin.setSuffix(" mm")
        self.validate_button = QPushButton("Validate")
        self.back_button = QPushButton("← Results")
        self.plot = pg.PlotWidget(title="distance from the fitted sphere (mm)")
        self.plot.setLabel("bottom", "residual (mm)")
        self.plot.setLabel("left", "points")
        self.plot.setMinimumHeight(220)
        self.plot.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)
        self.label = wrapped("Stand the reference sphere on the turntable (on the virtual rig, "
                             "Validate mounts it) and press Validate.", rich=True)
        form = QFormLayout()
        form.addRow("Sphere diameter:", self.sphere_spin)
        buttons = QHBoxLayout()
        buttons.addWidget(self.back_button)
        buttons.addWidget(self.validate_button)
        buttons.addStretch(1)
        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addLayout(buttons)
        layout.addWidget(self.label)
        layout.addWidget(self.plot, 1)

    def show_histogram(self, residual: np.ndarray) -> None:
        self.plot.clear()
        if not residual.size:
            return
        top = max(float(np.percentile(np.abs(residual), 99.5)), 1e-3)
        counts, edges = np.histogram(residual, bins=60, range=(-top, top))
        self.plot.addItem(pg.BarGraphItem(x=0.5 * (edges[:-1] + edges[1:]), height=counts,
                                          width=edges[1] - edges[0], brush="#40a060"))
