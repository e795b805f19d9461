"""Detection parameters (seed §3.5.2) edited live; ``params_changed`` fires debounced."""
from __future__ import annotations

from PySide6.QtCore import QSettings, QTimer, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout, QGroupBox,
                               QSpinBox)

from processing.spacetime import DetectionError, DetectionParams
from processing.spacetime.params import SEGMENT_MODES, default_params_path, load_params

DEBOUNCE_MS = 350


class DetectionParamsPanel(QGroupBox):
    params_changed = Signal(object)          # DetectionParams, after DEBOUNCE_MS of quiet

    def __init__(self, parent=None):
        super().__init__("Detection", parent)
        try:
            self._base = load_params(default_params_path())
        except DetectionError:
            self._base = DetectionParams()
        b = self._base
        self.theta_t = self._double(-100000.0, 0.0, b.theta_t, " counts/frame")
        self.theta_u = self._double(-100000.0, 100000.0, b.theta_u, " counts/px")
        self.theta_alpha = self._double(0.0, 90.0, b.theta_alpha_deg, " °")
        self.blur = self._double(0.0, 20.0, b.blur_sigma, " px")
        self.n_min = QSpinBox()
        self.n_min.setRange(0, 10_000_000)
        self.n_min.setValue(b.n_min)
        self.median = QCheckBox("3×3×3 median")
        self.median.setChecked(b.median)
        self.monotonic = QCheckBox("monotonic scanlines (transparent objects)")
        self.monotonic.setChecked(b.monotonic)
        self.relit = QSpinBox()
        self.relit.setRange(0, 255)
        self.relit.setValue(b.relit_frames)
        self.relit.setSpecialValueText("off")
        self.relit.setSuffix(" frames")
        self.relit.setToolTip("withdraw an edge when its pixel lights up again for this many "
                              "frames (a shadow boundary seen past the object); off for "
                              "transparent objects")
        self.edge_trim = QSpinBox()
        self.edge_trim.setRange(0, 16)
        self.edge_trim.setValue(b.edge_trim)
        self.edge_trim.setSuffix(" px")
        self.edge_trim.setToolTip("remove the outer pixel rings of every segment (silhouettes "
                                  "and occlusion boundaries)")
        self.segment_mode = QComboBox()
        self.segment_mode.addItems(list(SEGMENT_MODES))
        self.segment_mode.setCurrentText(b.segment_mode)
        form = QFormLayout(self)
        form.addRow("θ_t:", self.theta_t)
        form.addRow("θ_u:", self.theta_u)
        form.addRow("θ_α:", self.theta_alpha)
        form.addRow("Blur σ:", self.blur)
        form.addRow("n_min:", self.n_min)
        form.addRow("Small segments:", self.segment_mode)
        form.addRow("Relit edges:", self.relit)
        form.addRow("Edge trim:", self.edge_trim)
        form.addRow(self.median)
        form.addRow(self.monotonic)
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(DEBOUNCE_MS)
        self._timer.timeout.connect(lambda: self.params_changed.emit(self.params()))
        restart = lambda *_: self._timer.start()      # noqa: E731 (the value is no interval)
        for spin in (self.theta_t, self.theta_u, self.theta_alpha, self.blur, self.n_min,
                     self.relit, self.edge_trim):
            spin.valueChanged.connect(restart)
        for box in (self.median, self.monotonic):
            box.toggled.connect(restart)
        self.segment_mode.currentTextChanged.connect(restart)

    @staticmethod
    def _double(low: float, high: float, value: float, suffix: str) -> QDoubleSpinBox:
        spin = QDoubleSpinBox()
        spin.setRange(low, high)
        spin.setDecimals(1)
        spin.setValue(value)
        spin.setSuffix(suffix)
        spin.setKeyboardTracking(False)
        return spin

    def params(self) -> DetectionParams:
        return self._base.with_changes(
            theta_t=self.theta_t.value(), theta_u=self.theta_u.value(),
            theta_alpha_deg=self.theta_alpha.value(), blur_sigma=self.blur.value(),
            n_min=self.n_min.value(), median=self.median.isChecked(),
            monotonic=self.monotonic.isChecked(), segment_mode=self.segment_mode.currentText(),
            relit_frames=self.relit.value(), edge_trim=self.edge_trim.value())

    def save_settings(self, settings: QSettings) -> None:
        for key, value in self.params().to_dict().items():
            if key != "laser_direction":
                settings.setValue(f"detection/{key}", value)

    def restore_settings(self, settings: QSettings) -> None:
        def number(key, default):
            return float(settings.value(f"detection/{key}", default))

        def flag(key, default):
            return str(settings.value(f"detection/{key}", default)).lower() in ("true", "1")

        b = self._base
        self.theta_t.setValue(number("theta_t", b.theta_t))
        self.theta_u.setValue(number("theta_u", b.theta_u))
        self.theta_alpha.setValue(number("theta_alpha_deg", b.theta_alpha_deg))
        self.blur.setValue(number("blur_sigma", b.blur_sigma))
        self.n_min.setValue(int(number("n_min", b.n_min)))
        self.relit.setValue(int(number("relit_frames", b.relit_frames)))
        self.edge_trim.setValue(int(number("edge_trim", b.edge_trim)))
        self.median.setChecked(flag("median", b.median))
        self.monotonic.setChecked(flag("monotonic", b.monotonic))
        mode = settings.value("detection/segment_mode", b.segment_mode)
        if mode in SEGMENT_MODES:
            self.segment_mode.setCurrentText(mode)
        self._timer.stop()
