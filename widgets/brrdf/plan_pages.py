"""The BRRDF tab's first two pages: the sample and the plan, and the estimate.

They only lay out widgets and read them into `BrrdfSettings`; `widgets.brrdf.tab.BrrdfTab`
connects them to the `BrrdfWorkflow` model.
"""
from __future__ import annotations

import html
import math

from PySide6.QtWidgets import (QButtonGroup, QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout,
                               QGridLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit,
                               QPushButton, QRadioButton, QSpinBox, QVBoxLayout, QWidget)

from devices.workflows.brrdf import BIN_CHOICES, DEFAULT_RESOLUTION, BrrdfSettings
from widgets.common.layout import wrapped

#: The virtual goniometer's image sizes offered (its default, smaller for a quick look).
RESOLUTIONS = ((64, 48), (160, 120), (320, 240))
#: Turntable steps (seed §4.5): 5° for a specular sample, 10° without a sharp highlight.
ANGLE_STEPS = (("5° (specular)", 5.0), ("10°", 10.0))
AS_TYPED = "as typed"
N_PAIRS = 170


def material_names() -> list[str]:
    """The shipped BFC materials, then the virtual glossy red (for the reciprocity check)."""
    from processing.brrdf.materials import GLOSSY_RED, shipped_materials

    return [*shipped_materials(), GLOSSY_RED]


class SamplePage(QWidget):
    """Sample & plan: the material (a shipped BFC or a file), the angles, the pair choice."""

    def __init__(self):
        super().__init__()
        self.material_combo = QComboBox()
        self.material_combo.addItems(material_names())
        self.material_combo.setCurrentText(BrrdfSettings().material)
        self.material_combo.setToolTip("the sample on the virtual goniometer, and the prior of "
                                       "the estimate")
        self.file_button = QPushButton("File…")
        self.file_button.setToolTip("a BFC-450 or CSV reradiation matrix")
        self.preview_button = QPushButton("Preview the sample")
        self.material_label = wrapped()
        self.resolution_combo = QComboBox()
        for width, height in RESOLUTIONS:
            self.resolution_combo.addItem(f"{width} × {height}")
        self.resolution_combo.setCurrentIndex(RESOLUTIONS.index(DEFAULT_RESOLUTION))
        self.seed_spin = QSpinBox()
        self.seed_spin.setRange(0, 2 ** 31 - 1)
        self.angles_edit = QLineEdit("0:150:5")
        self.angles_edit.setToolTip("START:STOP:STEP (stop included) or degrees separated by "
                                    "commas")
        self.step_combo = QComboBox()
        for text, _ in ANGLE_STEPS:
            self.step_combo.addItem(text)
        self.step_combo.addItem(AS_TYPED)
        self.step_combo.activated.connect(self._step_chosen)
        self.angles_edit.textChanged.connect(self._show_step)
        self.keys_edit = QLineEdit("0,70,150")
        self.pairs_radio = QRadioButton("Pairs:")
        self.target_radio = QRadioButton("Target error:")
        self.pairs_radio.setChecked(True)
        group = QButtonGroup(self)
        group.addButton(self.pairs_radio)
        group.addButton(self.target_radio)
        self.pairs_spin = QSpinBox()
        self.pairs_spin.setRange(1, N_PAIRS)
        self.pairs_spin.setValue(5)
        self.target_spin = QDoubleSpinBox()
        self.target_spin.setRange(0.001, 0.5)
        self.target_spin.setDecimals(3)
        self.target_spin.setSingleStep(0.005)
        self.target_spin.setValue(0.02)
        self.method_combo = QComboBox()
        self.method_combo.addItem("greedy min cond(R)", "greedy")
        self.method_combo.addItem("QR pivoting", "qr")
        self.saturate_check = QCheckBox("saturate before the PCA")
        self.mask_spin = QDoubleSpinBox()
        self.mask_spin.setRange(0.0, 45.0)
        self.mask_spin.setSuffix(" °")
        self.mask_spin.setToolTip("leave pixels whose half angle θ_h is below this out of the "
                                  "PCA (the highlight, seed Fig. 4.9; 0: none)")
        self.oversample_spin = QSpinBox()
        self.oversample_spin.setRange(0, 20)
        self.bins_combo = QComboBox()
        for bins in BIN_CHOICES:
            self.bins_combo.addItem(f"{bins}³" + (" (quick look)" if bins < 32 else
                                                  " (specular)" if bins > 32 else ""))
        self.bins_combo.setCurrentIndex(BIN_CHOICES.index(32))
        layout = QHBoxLayout(self)
        layout.addWidget(self._sample_box(), 1)
        layout.addWidget(self._angles_box(), 1)
        layout.addWidget(self._pairs_box(), 1)

    def _sample_box(self) -> QGroupBox:
        box = QGroupBox("Sample")
        form = QFormLayout()
        row = QHBoxLayout()
        row.addWidget(self.material_combo, 1)
        row.addWidget(self.file_button)
        form.addRow("Material:", row)
        virtual = QFormLayout()
        virtual.addRow("Image (virtual):", self.resolution_combo)
        virtual.addRow("Noise seed:", self.seed_spin)
        column = QVBoxLayout(box)
        column.addLayout(form)
        column.addWidget(self.material_label)     # wraps: outside the form, it gets its height
        column.addLayout(virtual)
        column.addWidget(self.preview_button)
        column.addStretch(1)
        return box

    def _angles_box(self) -> QGroupBox:
        box = QGroupBox("Turntable angles β")
        form = QFormLayout(box)
        form.addRow("Angles (°):", self.angles_edit)
        form.addRow("Step:", self.step_combo)
        form.addRow("Key angles (°):", self.keys_edit)
        form.addRow(wrapped("Every pair is measured at the key angles; their PCA chooses the "
                            "pairs measured at the other angles."))
        return box

    def _pairs_box(self) -> QGroupBox:
        box = QGroupBox("Pairs at the other angles")
        grid = QGridLayout(box)
        grid.addWidget(self.pairs_radio, 0, 0)
        grid.addWidget(self.pairs_spin, 0, 1)
        grid.addWidget(self.target_radio, 1, 0)
        grid.addWidget(self.target_spin, 1, 1)
        grid.addWidget(QLabel("Method:"), 2, 0)
        grid.addWidget(self.method_combo, 2, 1)
        grid.addWidget(self.saturate_check, 3, 0, 1, 2)
        grid.addWidget(QLabel("Mask highlight:"), 4, 0)
        grid.addWidget(self.mask_spin, 4, 1)
        grid.addWidget(QLabel("Oversample:"), 5, 0)
        grid.addWidget(self.oversample_spin, 5, 1)
        grid.addWidget(QLabel("Table bins:"), 6, 0)
        grid.addWidget(self.bins_combo, 6, 1)
        grid.setRowStretch(7, 1)
        return box

    def _show_step(self, text: str) -> None:
        """The step combo says the typed angles' step (or "as typed")."""
        parts = text.split(":")
        index = len(ANGLE_STEPS)
        try:
            step = float(parts[2]) if len(parts) == 3 else None
        except ValueError:
            step = None
        for number, (_, value) in enumerate(ANGLE_STEPS):
            if step is not None and abs(step - value) < 1e-9:
                index = number
        self.step_combo.setCurrentIndex(index)

    def _step_chosen(self, index: int) -> None:
        """Rewrite the angles with the chosen step, keeping their first and last."""
        if index >= len(ANGLE_STEPS):
            return
        step = ANGLE_STEPS[index][1]
        text = self.angles_edit.text().strip()
        start, stop = "0", "150"
        if ":" in text and len(text.split(":")) == 3:
            start, stop, _ = (v.strip() for v in text.split(":"))
        self.angles_edit.setText(f"{start}:{stop}:{step:g}")

    def show_material(self, info: dict) -> None:
        """What the chosen material is (from the model's check)."""
        spec = str(info.get("spec", ""))
        if self.material_combo.findText(spec) < 0:
            self.material_combo.addItem(spec)
        self.material_combo.setCurrentText(spec)
        kind = "fluorescent" if info.get("fluorescent") else "not fluorescent"
        self.material_label.setText(f"{info['name']}: {kind}, λ_o {info['emission_nm'][0]:g}–"
                                    f"{info['emission_nm'][1]:g} nm, λ_i "
                                    f"{info['excitation_nm'][0]:g}–{info['excitation_nm'][1]:g}"
                                    " nm")

    def read_into(self, settings: BrrdfSettings) -> None:
        """Copy the fields into ``settings`` (the model checks them when it plans; a file
        is in the material list only once the model read it)."""
        settings.material = self.material_combo.currentText()
        settings.angles = self.angles_edit.text()
        settings.key_angles = self.keys_edit.text()
        settings.pairs = self.pairs_spin.value()
        settings.target_error = (self.target_spin.value() if self.target_radio.isChecked()
                                 else None)
        settings.method = self.method_combo.currentData()
        settings.saturate = self.saturate_check.isChecked()
        settings.mask_highlight_deg = self.mask_spin.value()
        settings.oversample = self.oversample_spin.value()
        settings.resolution = RESOLUTIONS[max(self.resolution_combo.currentIndex(), 0)]
        settings.seed = self.seed_spin.value()
        settings.bins = BIN_CHOICES[max(self.bins_combo.currentIndex(), 0)]

    def choose_resolution(self, resolution: tuple[int, int]) -> None:
        self.resolution_combo.setCurrentIndex(RESOLUTIONS.index(tuple(resolution)))

    def choose_bins(self, bins: int) -> None:
        self.bins_combo.setCurrentIndex(BIN_CHOICES.index(int(bins)))


class EstimatePage(QWidget):
    """The estimate: captures and hours of the full and the planned measurement, the speed-up,
    the pairs and the predicted error — before anything moves."""

    FIGURES = (("source", "From"), ("captures", "Captures"), ("hours", "Hours"),
               ("speedup", "Speed-up"), ("pairs", "Pairs (λ_o, λ_i)"),
               ("error", "Predicted error"))

    def __init__(self):
        super().__init__()
        self.estimate_button = QPushButton("Estimate from the sample")
        self.estimate_button.setToolTip("run the whole adaptive plan on a small virtual "
                                        "goniometer holding the sample, in memory "
                                        "(ltstudio brrdf plan --material)")
        self.session_button = QPushButton("From a session's key angles…")
        self.session_button.setToolTip("decide the pairs from the key-angle captures of a "
                                       "recorded measurement (ltstudio brrdf plan "
                                       "--key-session)")
        self.labels = {key: wrapped(rich=True) for key, _ in self.FIGURES}
        form = QFormLayout()
        for key, title in self.FIGURES:
            form.addRow(f"{title}:", self.labels[key])
        buttons = QHBoxLayout()
        buttons.addWidget(self.estimate_button)
        buttons.addWidget(self.session_button)
        buttons.addStretch(1)
        self.note = wrapped("No estimate yet: choose the sample and the plan, then press "
                            "<i>Estimate from the sample</i>.", rich=True)
        layout = QVBoxLayout(self)
        layout.addLayout(buttons)
        layout.addWidget(self.note)
        layout.addLayout(form)
        layout.addStretch(1)

    def show_estimate(self, estimate, source: str) -> None:
        data = estimate.to_json()
        bold = lambda s: f"<b>{html.escape(s)}</b>"   # noqa: E731
        estimated = " (counts estimated)" if data.get("counts_estimated") else ""
        self.labels["source"].setText(html.escape(source))
        self.labels["captures"].setText(
            f"planned {bold(str(data['captures_planned']))} of {data['captures_full']} "
            f"(every pair at every angle){estimated}")
        planned_hours = f"{data['hours_planned']:.2f} h"
        self.labels["hours"].setText(f"planned {bold(planned_hours)}, full "
                                     f"{data['hours_full']:.1f} h")
        self.labels["speedup"].setText(bold(f"{data['speedup']:.1f} : 1"))
        pairs = data["pairs"]
        self.labels["pairs"].setText(
            ", ".join(f"({o:g}, {i:g})" for o, i in pairs) + f" nm — {data['components']} PCA "
            "components" if pairs else "chosen from the key angles once they are measured")
        error = data["predicted_error"]
        self.labels["error"].setText("—" if error is None or not math.isfinite(error) else
                                     f"{error:.4f} (relative RMS at the key angles)")
        self.note.setText("A dry run of the measurement's plan (after its spectral "
                          "calibration): the exposures come from the calibration's nominal "
                          "response, the pairs from the key angles once measured."
                          if estimated else "The whole adaptive plan, run in memory on a "
                          "virtual goniometer: its captures and the time model's hours.")
