"""The guided scan's running steps: the scan with the live space-time view of the current sweep,
and the reconstruction with its parameters, progress and cancel.

The pages only display: the tab forwards their buttons to `ScanWorkflow` and feeds them the
model's progress; `ScanPage.refresh` (the tab's GUI-rate timer) redraws the current sweep's
stack with the space-time viewer's linked views.
"""
from __future__ import annotations

from PySide6.QtWidgets import (QCheckBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGroupBox,
                               QHBoxLayout, QLabel, QLineEdit, QProgressBar, QPushButton,
                               QScrollArea, QVBoxLayout, QWidget)

from widgets.common.layout import wrapped
from widgets.spacetime.params_panel import DetectionParamsPanel
from widgets.spacetime.views import SpaceTimeViews


def _progress_bar() -> QProgressBar:
    bar = QProgressBar()
    bar.setRange(0, 1000)
    bar.setValue(0)
    bar.setTextVisible(True)
    bar.setFormat("%p %")
    return bar


def show_progress(bar: QProgressBar, label: QLabel, fraction: float | None, text: str) -> None:
    """``fraction`` None: busy without a known end."""
    if fraction is None:
        bar.setRange(0, 0)
    else:
        bar.setRange(0, 1000)
        bar.setValue(int(round(1000 * min(max(fraction, 0.0), 1.0))))
    if text:
        label.setText(text)


class ScanPage(QWidget):
    """Step 4: Start, Stop, Resume; the progress; the current sweep's space-time views."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.start_button = QPushButton("Start scan")
        self.stop_button = QPushButton("Stop")
        self.resume_button = QPushButton("Resume")
        self.progress_bar = _progress_bar()
        self.status_label = wrapped("press Start scan: every orientation is recorded as one "
                                    "session")
        self.sweep_label = QLabel("no sweep yet")
        self.views = SpaceTimeViews()
        self.views.setMinimumHeight(240)
        buttons = QHBoxLayout()
        for button in (self.start_button, self.stop_button, self.resume_button):
            buttons.addWidget(button)
        buttons.addWidget(self.progress_bar, 1)
        column = QVBoxLayout(self)
        column.addLayout(buttons)
        column.addWidget(self.status_label)
        column.addWidget(self.sweep_label)
        column.addWidget(self.views, 1)
        self._shown = None           # the sweep view drawn last, and its frame count
        self._frames = -1

    def refresh(self, sweep_view, orientations: int) -> None:
        """Redraw ``sweep_view`` (a `SweepView` or None) when it has new frames."""
        if sweep_view is None:
            return
        stack = sweep_view.stack
        snapshot = stack.snapshot()
        if sweep_view is self._shown and snapshot.frames == self._frames:
            return
        if sweep_view is not self._shown:
            self._shown = sweep_view
        self._frames = snapshot.frames
        self.views.show(stack, snapshot.depth, None)
        self.sweep_label.setText(
            f"sweep {sweep_view.orientation + 1} of {orientations} at "
            f"{sweep_view.angle_deg:g}°: {snapshot.frames} of {stack.capacity} frames, "
            f"{snapshot.points} surface points so far")


VOLUME_PARAMS_FILTER = "Volume parameters (*.toml)"


class ReconstructionPage(QWidget):
    """Step 5: the reconstruction's parameters (detection for surface scans; the volume
    parameter file, voxel size for volume scans; dask for both), progress, Cancel and
    Reconstruct again."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.params_panel = DetectionParamsPanel()
        self.params_panel.setTitle("Detection (surface scans)")
        self.icp_check = QCheckBox("refine the alignment by ICP")
        self.progress_bar = _progress_bar()
        self.cancel_button = QPushButton("Cancel")
        self.again_button = QPushButton("Reconstruct again")
        self.status_label = wrapped("the reconstruction starts when the scan is complete, or "
                                    "open a recorded scan")
        self.dask_check = QCheckBox("use dask (worker processes)")
        self.dask_check.setToolTip("detect (surface) or segment (volume) on a local cluster "
                                   "of worker processes, as the commands' --dask")
        self.volume_params_edit = QLineEdit()
        self.volume_params_edit.setReadOnly(True)
        self.volume_params_edit.setPlaceholderText("the seed's parameters "
                                                   "(resources/presets/volume/default.toml)")
        self.load_volume_button = QPushButton("Load…")
        self.save_volume_button = QPushButton("Save…")
        self.voxel_spin = QDoubleSpinBox()
        self.voxel_spin.setDecimals(3)
        self.voxel_spin.setRange(0.01, 5.0)
        self.voxel_spin.setValue(0.1)
        self.voxel_spin.setSuffix(" mm")
        self.volume_box = QGroupBox("Volume (volume scans)")
        volume_form = QFormLayout(self.volume_box)
        file_row = QHBoxLayout()
        file_row.addWidget(self.volume_params_edit, 1)
        file_row.addWidget(self.load_volume_button)
        file_row.addWidget(self.save_volume_button)
        volume_form.addRow("Parameters:", file_row)
        volume_form.addRow("Voxel:", self.voxel_spin)
        self.volume_label = wrapped("A [volume] TOML file as `ltstudio reconstruct volume "
                                    "--params` reads; Save… writes the parameters in use.")
        volume_form.addRow(self.volume_label)
        row = QHBoxLayout()
        row.addWidget(self.progress_bar, 1)
        row.addWidget(self.cancel_button)
        row.addWidget(self.again_button)
        progress_box = QGroupBox("Reconstruction")
        box_column = QVBoxLayout(progress_box)
        box_column.addLayout(row)
        box_column.addWidget(self.status_label)
        params = QWidget()
        params_column = QVBoxLayout(params)
        params_column.addWidget(self.volume_box)
        params_column.addWidget(self.params_panel)
        params_column.addWidget(self.icp_check)
        params_column.addWidget(self.dask_check)
        params_column.addStretch(1)
        scroll = QScrollArea()             # the parameters never force the window taller
        scroll.setWidgetResizable(True)
        scroll.setWidget(params)
        column = QVBoxLayout(self)
        column.addWidget(progress_box)
        column.addWidget(scroll, 1)

    def ask_volume_params(self, save: bool) -> str | None:
        """A volume parameter file to load (or to save as); None when cancelled."""
        if save:
            path, _ = QFileDialog.getSaveFileName(self, "Save volume parameters", "",
                                                  VOLUME_PARAMS_FILTER)
        else:
            path, _ = QFileDialog.getOpenFileName(self, "Load volume parameters", "",
                                                  VOLUME_PARAMS_FILTER)
        return path or None

    def show_mode(self, mode: str) -> None:
        """The parameters of ``mode`` first and enabled; the other mode's greyed."""
        self.volume_box.setEnabled(mode == "volume")
        self.params_panel.setEnabled(mode == "surface")
        self.icp_check.setEnabled(mode == "surface")
