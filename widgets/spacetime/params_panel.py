"""Detection parameters (seed §3.5.2; peak mode) edited live; ``params_changed`` fires debounced.

The mode selector shows the fields of the chosen detector (θ_t, θ_u, θ_α, blur and relit
edges for edge mode; peak contrast and half width for peak mode) and the fields both read.
Which parameters a mode switch brings is `devices.workflows.detection_modes.ParamsByMode`'s
decision: the mode's last values, or its shipped preset the first time.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout,
                               QGroupBox, QHBoxLayout, QLabel, QPushButton, QSizePolicy,
                               QSpinBox, QWidget)

from devices.workflows.detection_modes import ParamsByMode, shipped_preset
from processing.io.atomic import WriteError
from processing.spacetime import DetectionError, DetectionParams
from processing.spacetime.params import (DETECTION_MODES, SEGMENT_MODES, default_params_path,
                                         load_params, save_params)

DEBOUNCE_MS = 350
MODE_LABELS = {"edge": "edge (sheet cut off)", "peak": "peak (bright stripe)"}


class DetectionParamsPanel(QGroupBox):
    params_changed = Signal(object)          # DetectionParams, after DEBOUNCE_MS of quiet
    file_message = Signal(str, bool)         # (what loading/saving a file did, is_error)

    def __init__(self, parent=None):
        super().__init__("Detection", parent)
        self._modes = ParamsByMode(shipped_preset("edge"))
        self.mode_combo = QComboBox()
        for mode in DETECTION_MODES:
            self.mode_combo.addItem(MODE_LABELS.get(mode, mode), mode)
        self.mode_combo.setToolTip("edge: the space-time gradient detector of the FIRS tank, "
                                   "where the laser sheet is cut off at the surface; peak: the "
                                   "time of peak intensity, for a laser stripe the surface "
                                   "reflects (conventional line scanners)")
        self.theta_t = self._double(-100000.0, 0.0, " counts/frame")
        self.theta_u = self._double(-100000.0, 100000.0, " counts/px")
        self.theta_alpha = self._double(0.0, 90.0, " °")
        self.blur = self._double(0.0, 20.0, " px")
        self.peak_contrast = self._double(0.0, 100000.0, " counts")
        self.peak_contrast.setToolTip("a pixel's peak must exceed its background (the mean of "
                                      "its frames outside the fit window) by this")
        self.peak_half_width = QSpinBox()
        self.peak_half_width.setRange(1, 8)
        self.peak_half_width.setSuffix(" frames")
        self.peak_half_width.setToolTip("the sub-frame Gaussian fit uses the frames of the "
                                        "maximum ± this (1: the three-point fit)")
        self.n_min = QSpinBox()
        self.n_min.setRange(0, 10_000_000)
        self.median = QCheckBox("3×3×3 median")
        self.monotonic = QCheckBox("monotonic scanlines (transparent objects)")
        self.relit = QSpinBox()
        self.relit.setRange(0, 255)
        self.relit.setSpecialValueText("off")
        self.relit.setSuffix(" frames")
        self.relit.setToolTip("withdraw an edge when its pixel lights up again for this many "
                              "frames (a shadow boundary seen past the object); off for "
                              "transparent objects")
        self.edge_trim = QSpinBox()
        self.edge_trim.setRange(0, 16)
        self.edge_trim.setSuffix(" px")
        self.edge_trim.setToolTip("remove the outer pixel rings of every segment (silhouettes "
                                  "and occlusion boundaries)")
        self.segment_mode = QComboBox()
        self.segment_mode.addItems(list(SEGMENT_MODES))
        self.load_button = QPushButton("Load…")
        self.load_button.setToolTip("parameters from a TOML file (its mode included), as "
                                    "ltstudio detect/reconstruct --params read it")
        self.save_button = QPushButton("Save…")
        self.save_button.setToolTip("the parameters shown, mode included, as a TOML file for "
                                    "--params")
        self.file_label = QLabel("")
        self.file_label.setWordWrap(True)
        self.file_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        # a long path is one unbreakable word: it must not widen the controls column
        self.file_label.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        files = QHBoxLayout()
        files.addWidget(self.load_button)
        files.addWidget(self.save_button)
        self.form = form = QFormLayout(self)
        form.setFieldGrowthPolicy(QFormLayout.AllNonFixedFieldsGrow)
        form.addRow("Mode:", self.mode_combo)
        form.addRow("θ_t:", self.theta_t)
        form.addRow("θ_u:", self.theta_u)
        form.addRow("θ_α:", self.theta_alpha)
        form.addRow("Blur σ:", self.blur)
        form.addRow("Peak contrast:", self.peak_contrast)
        form.addRow("Fit half width:", self.peak_half_width)
        form.addRow("n_min:", self.n_min)
        form.addRow("Small segments:", self.segment_mode)
        form.addRow("Relit edges:", self.relit)
        form.addRow("Edge trim:", self.edge_trim)
        form.addRow(self.median)
        form.addRow(self.monotonic)
        form.addRow("Parameters:", files)
        form.addRow(self.file_label)
        form.setRowVisible(self.file_label, False)          # until a file was loaded or saved
        #: the fields only one mode's detector reads: shown in that mode only
        self.mode_widgets: dict[str, tuple[QWidget, ...]] = {
            "edge": (self.theta_t, self.theta_u, self.theta_alpha, self.blur, self.relit),
            "peak": (self.peak_contrast, self.peak_half_width)}
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(DEBOUNCE_MS)
        self._timer.timeout.connect(lambda: self.params_changed.emit(self.params()))
        self._show(self._modes.current)
        restart = lambda *_: self._timer.start()      # noqa: E731 (the value is no interval)
        for spin in self._spins():
            spin.valueChanged.connect(restart)
        for box in (self.median, self.monotonic):
            box.toggled.connect(restart)
        self.segment_mode.currentTextChanged.connect(restart)
        self.mode_combo.currentIndexChanged.connect(self._mode_chosen)
        self.load_button.clicked.connect(lambda: self.load_file(self._ask_path(save=False)))
        self.save_button.clicked.connect(lambda: self.save_file(self._ask_path(save=True)))

    @staticmethod
    def _double(low: float, high: float, suffix: str) -> QDoubleSpinBox:
        spin = QDoubleSpinBox()
        spin.setRange(low, high)
        spin.setDecimals(1)
        spin.setSuffix(suffix)
        spin.setKeyboardTracking(False)
        return spin

    def _spins(self) -> tuple[QWidget, ...]:
        return (self.theta_t, self.theta_u, self.theta_alpha, self.blur, self.peak_contrast,
                self.peak_half_width, self.n_min, self.relit, self.edge_trim)

    @property
    def mode(self) -> str:
        return self.mode_combo.currentData()

    def params(self) -> DetectionParams:
        """The parameters shown (the mode's others — laser direction, max jump — as loaded)."""
        return self._fields_as(self.mode)

    def set_mode(self, mode: str) -> None:
        """Switch to ``mode`` as the selector does (its parameters shown, detection re-run)."""
        self.mode_combo.setCurrentIndex(self.mode_combo.findData(mode))

    def _mode_chosen(self, _index: int) -> None:
        left = self._fields_as(self._modes.mode)        # the fields still show the mode left
        self._show(self._modes.switch(self.mode, left))
        self._timer.start()

    def _fields_as(self, mode: str) -> DetectionParams:
        return self._modes.current.with_changes(
            mode=mode, theta_t=self.theta_t.value(), theta_u=self.theta_u.value(),
            theta_alpha_deg=self.theta_alpha.value(), blur_sigma=self.blur.value(),
            n_min=self.n_min.value(), median=self.median.isChecked(),
            monotonic=self.monotonic.isChecked(), segment_mode=self.segment_mode.currentText(),
            relit_frames=self.relit.value(), edge_trim=self.edge_trim.value(),
            peak_contrast=self.peak_contrast.value(),
            peak_half_width=self.peak_half_width.value())

    def _show(self, params: DetectionParams) -> None:
        """Show ``params`` (signals blocked: one debounced change, not one per field)."""
        widgets = (*self._spins(), self.median, self.monotonic, self.segment_mode,
                   self.mode_combo)
        for widget in widgets:
            widget.blockSignals(True)
        try:
            self.mode_combo.setCurrentIndex(self.mode_combo.findData(params.mode))
            self.theta_t.setValue(params.theta_t)
            self.theta_u.setValue(params.theta_u)
            self.theta_alpha.setValue(params.theta_alpha_deg)
            self.blur.setValue(params.blur_sigma)
            self.peak_contrast.setValue(params.peak_contrast)
            self.peak_half_width.setValue(params.peak_half_width)
            self.n_min.setValue(params.n_min)
            self.relit.setValue(params.relit_frames)
            self.edge_trim.setValue(params.edge_trim)
            self.median.setChecked(params.median)
            self.monotonic.setChecked(params.monotonic)
            self.segment_mode.setCurrentText(params.segment_mode)
        finally:
            for widget in widgets:
                widget.blockSignals(False)
        for mode, shown in self.mode_widgets.items():
            for widget in shown:
                self.form.setRowVisible(widget, mode == params.mode)

    # files ---------------------------------------------------------------------------------------
    def _ask_path(self, *, save: bool) -> str:
        folder = str(default_params_path().parent)
        if save:
            path, _ = QFileDialog.getSaveFileName(self, "Save detection parameters", folder,
                                                  "TOML files (*.toml)")
        else:
            path, _ = QFileDialog.getOpenFileName(self, "Load detection parameters", folder,
                                                  "TOML files (*.toml);;All files (*)")
        return path

    def load_file(self, path) -> bool:
        """Show the parameters of the file ``path`` in its mode (detection re-runs); a bad file
        is refused with the reason and the fields stay. False when nothing was loaded."""
        if not path:
            return False
        try:
            params = load_params(path)
        except DetectionError as exc:
            self._tell(f"parameters not loaded: {exc}", True)
            return False
        self._modes.use(params, self._fields_as(self._modes.mode))
        self._show(params)
        self._timer.start()
        shown, loaded = self.params().to_dict(), params.to_dict()
        changed = [f"{key} {loaded[key]!r} → {shown[key]!r}" for key in loaded
                   if shown[key] != loaded[key]]
        note = f"; beyond the fields' range or precision: {', '.join(changed)}" if changed else ""
        self._tell(f"loaded {Path(path).name} ({params.mode} mode){note}", False)
        return True

    def save_file(self, path) -> bool:
        """Write the parameters shown, mode included, to ``path`` (atomically)."""
        if not path:
            return False
        params = self.params()
        try:
            saved = save_params(params, path)
        except WriteError as exc:
            self._tell(f"parameters not saved: {exc}", True)
            return False
        self._tell(f"saved {saved.name} ({params.mode} mode)", False)
        return True

    def _tell(self, text: str, is_error: bool) -> None:
        self.file_label.setText(text)
        self.file_label.setToolTip(text)
        self.form.setRowVisible(self.file_label, True)
        self.file_message.emit(text, is_error)

    # settings --------------------------------------------------------------------------------
    def save_settings(self, settings: QSettings) -> None:
        self._modes.current = self.params()
        for key, value in self._modes.to_settings().items():
            settings.setValue(f"detection/{key}", value)

    def restore_settings(self, settings: QSettings) -> None:
        settings.beginGroup("detection")
        try:
            values = {key: settings.value(key) for key in settings.allKeys()}
        finally:
            settings.endGroup()
        self._modes = ParamsByMode.from_settings(values)
        self._show(self._modes.current)
        self._timer.stop()
