"""Wave-synthesis tab (seed ch. 5, appendix A): a view of `devices.workflows.waves.WaveWorkflow`.

The tab lays out the request (α, σ or ρ per axis, terms, actuator, level), the frequency sets
with the checker's verdict, the stream and WAV export, presets, the characterisation and the
previews (`widgets.waves.previews`); it forwards every edit to the model and shows the model's
state. The stream bar and the headroom verdict and warnings span the tab, so that they stay in
view at the default window size.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

from PySide6.QtCore import QSettings, QStandardPaths, Qt, QTimer, Signal
from PySide6.QtWidgets import (QButtonGroup, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout,
                               QGridLayout, QGroupBox, QHBoxLayout, QLabel, QPushButton,
                               QRadioButton, QScrollArea, QSlider, QSpinBox, QVBoxLayout,
                               QWidget)

from devices.workflows.waves import (CHARACTERISATION_FINISHED, CharacterisationState,
                                     RequestUnit, StreamState, WaveWorkflow)
from processing.waves.presets import MAX_TERMS
from widgets.common.workflow_tab import WorkflowTab
from widgets.waves.controls import FrequencyTable, RoughnessControl
from widgets.waves.previews import WavePreviews

log = logging.getLogger(__name__)

UNIT_LABELS = {RequestUnit.ALPHA: ("α", "Ward α_{axis}:"),
               RequestUnit.SIGMA: ("σ", "σ_{axis} (rad):"),
               RequestUnit.RHO: ("ρ", "ρ_{axis} per term:")}
ERROR_STYLE, WARNING_STYLE = "color: #b00020", "color: #a05a00"


def user_actuator_dir() -> Path:
    """The user's actuator profiles (characterised copies shadow the shipped ones)."""
    base = QStandardPaths.writableLocation(QStandardPaths.AppConfigLocation)
    return Path(base or Path.home() / ".config" / "ltstudio") / "actuators"


def wrapped_label(name: str = "", style: str = "") -> QLabel:
    label = QLabel()
    label.setWordWrap(True)
    if name:
        label.setObjectName(name)
    if style:
        label.setStyleSheet(style)
    return label


class WavesTab(WorkflowTab):
    key = "waves"
    title = "Wave synthesis"
    summary = ("Drive the water-wave reflectance display: choose the highlight to show "
               "(Ward α_x, α_y) and the studio synthesizes click-free stereo audio for the "
               "two actuators.")
    roles = ("audio_out", "camera")
    seed_sections = "seed chapter 5, appendix A"
    body_expands = True

    preview_ready = Signal(object)       # tests wait on it
    stream_changed = Signal(str)

    # -- construction --------------------------------------------------------------------------
    def build_body(self) -> QWidget:
        self.model = WaveWorkflow(self.context.studio, self.context.jobs,
                                  actuator_dir=user_actuator_dir(),
                                  sessions_root=self.context.sessions_folder)
        body = QWidget()
        layout = QVBoxLayout(body)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(self._build_stream_bar())
        layout.addLayout(self._build_strip())
        columns = QWidget()
        row = QHBoxLayout(columns)
        row.setContentsMargins(0, 0, 0, 0)
        row.addWidget(self._build_request_box(), 0, Qt.AlignTop)
        second = QVBoxLayout()
        second.addWidget(self._build_frequency_box())
        second.addWidget(self._build_characterisation_box())
        second.addStretch(1)
        row.addLayout(second)
        # at the default sizes everything fits; on a smaller screen the controls scroll
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QScrollArea.NoFrame)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        scroll.setWidget(columns)
        scroll.setFixedWidth(columns.sizeHint().width() + 12)
        self.previews = WavePreviews()
        main = QHBoxLayout()
        main.addWidget(scroll, 0)
        main.addWidget(self.previews, 1)
        layout.addLayout(main, 1)
        self._connect_model()
        self._status_timer = QTimer(self)
        self._status_timer.setInterval(200)          # the stream label, at display rate
        self._status_timer.timeout.connect(self._refresh_stream_status)
        self._status_timer.start()
        QTimer.singleShot(0, self.model.find_outputs)
        return body

    def _build_stream_bar(self) -> QHBoxLayout:
        bar = QHBoxLayout()
        self.output_combo = QComboBox()
        self.output_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.output_combo.setMinimumContentsLength(26)
        self.output_combo.currentIndexChanged.connect(
            lambda i: i >= 0 and self.model.choose_output(self.output_combo.itemData(i)))
        self.start_button = QPushButton("Start")
        self.start_button.setObjectName("start-stream")
        self.start_button.clicked.connect(self.model.toggle_stream)
        self.stream_label = QLabel("stopped")
        self.stream_label.setObjectName("stream-state")
        self.export_seconds = QDoubleSpinBox()
        self.export_seconds.setRange(0.5, 600.0)
        self.export_seconds.setValue(10.0)
        self.export_seconds.setSuffix(" s")
        export = QPushButton("Export WAV…")
        export.clicked.connect(self._export_dialog)
        for widget, stretch in ((QLabel("Output:"), 0), (self.output_combo, 0),
                                (self.start_button, 0), (self.stream_label, 1),
                                (self.export_seconds, 0), (export, 0)):
            bar.addWidget(widget, stretch)
        return bar

    def _build_strip(self) -> QGridLayout:
        """Messages across the tab: outputs, status, headroom verdict, warnings."""
        strip = QGridLayout()
        self.output_message = wrapped_label("output-message")
        self.output_message.setText("Looking for audio output devices…")
        self.status_label = wrapped_label("status")
        self.headroom_label = wrapped_label("headroom")
        self.achievable_button = QPushButton("Use achievable α")
        self.achievable_button.setVisible(False)
        self.achievable_button.clicked.connect(self.model.use_achievable_alpha)
        self.warning_label = wrapped_label("warning", WARNING_STYLE)
        strip.addWidget(self.output_message, 0, 0, 1, 3)
        strip.addWidget(self.headroom_label, 1, 0)
        strip.addWidget(self.status_label, 1, 1)
        strip.addWidget(self.achievable_button, 1, 2)
        strip.addWidget(self.warning_label, 2, 0, 1, 3)
        strip.setColumnStretch(0, 1)
        strip.setColumnStretch(1, 1)
        return strip

    def _build_request_box(self) -> QGroupBox:
        box = QGroupBox("Reflectance to show")
        box.setFixedWidth(290)
        form = QFormLayout(box)
        units = QHBoxLayout()
        self.unit_buttons = QButtonGroup(self)
        for unit, (symbol, _) in UNIT_LABELS.items():
            button = QRadioButton(symbol)
            button.setObjectName(f"unit-{unit.value}")
            button.setChecked(unit is self.model.request_unit)
            self.unit_buttons.addButton(button)
            button.toggled.connect(lambda on, u=unit: on and self.model.set_request_unit(u))
            units.addWidget(button)
        form.addRow("Request as:", units)
        self.axis_labels, self.controls = [], []
        for axis in "xy":
            control = RoughnessControl(f"{axis}")
            control.changed.connect(lambda v, a=axis: self.model.set_request(**{a: v}))
            label = QLabel()
            form.addRow(label, control)
            self.axis_labels.append(label)
            self.controls.append(control)
        self.request_x, self.request_y = self.controls
        self.derived_label = wrapped_label("derived")
        form.addRow(self.derived_label)
        self.terms = QSpinBox()
        self.terms.setRange(1, MAX_TERMS)
        self.terms.valueChanged.connect(self.model.set_terms)
        form.addRow("Terms per axis:", self.terms)
        self.actuator_combo = QComboBox()
        self.actuator_combo.currentTextChanged.connect(self._actuator_chosen)
        form.addRow("Actuator:", self.actuator_combo)
        self.level = QSlider(Qt.Horizontal)
        self.level.setRange(0, 100)
        self.level_label = QLabel("100 %")
        self.level.valueChanged.connect(lambda v: self.model.set_level(v / 100.0))
        level = QHBoxLayout()
        level.addWidget(self.level, 1)
        level.addWidget(self.level_label)
        form.addRow("Level:", level)
        presets = QHBoxLayout()
        save, load = QPushButton("Save preset…"), QPushButton("Load preset…")
        save.clicked.connect(self._save_preset_dialog)
        load.clicked.connect(self._load_preset_dialog)
        presets.addWidget(save)
        presets.addWidget(load)
        form.addRow(presets)
        return box

    def _build_frequency_box(self) -> QGroupBox:
        box = QGroupBox("Frequencies (Hz)")
        box.setFixedWidth(260)
        layout = QVBoxLayout(box)
        self.frequency_table = FrequencyTable()
        self.frequency_table.edited.connect(self.model.set_frequencies)
        self.verdict_label = wrapped_label("verdict")
        self.default_button = QPushButton("Default set")
        self.default_button.setObjectName("default-frequencies")
        self.default_button.clicked.connect(self.model.use_default_frequencies)
        layout.addWidget(self.frequency_table)
        layout.addWidget(self.verdict_label)
        layout.addWidget(self.default_button)
        return box

    def _build_characterisation_box(self) -> QGroupBox:
        box = QGroupBox("Actuator characterisation (1 Hz steps)")
        box.setFixedWidth(260)
        grid = QGridLayout(box)
        self.char_start, self.char_stop = QDoubleSpinBox(), QDoubleSpinBox()
        for spin in (self.char_start, self.char_stop):
            spin.setRange(1.0, 2000.0)
            spin.setSuffix(" Hz")
            spin.setDecimals(1)
        self.char_channel = QComboBox()
        self.char_channel.addItems(["x (left)", "y (right)"])
        self.char_button = QPushButton("Characterise")
        self.char_button.clicked.connect(self._characterise_clicked)
        self.char_label = wrapped_label("characterisation")
        self.char_button.setMinimumWidth(self.char_button.sizeHint().width())
        grid.addWidget(self.char_start, 0, 0)
        grid.addWidget(self.char_stop, 0, 1)
        grid.addWidget(self.char_channel, 1, 0)
        grid.addWidget(self.char_button, 1, 1)
        grid.addWidget(self.char_label, 2, 0, 1, 2)
        return box

    # -- the model's state on screen -----------------------------------------------------------
    def _connect_model(self) -> None:
        model = self.model
        model.request_changed.connect(lambda _r: self._show_plan())   # a refusal shows the old
        model.plan_changed.connect(lambda _p: self._show_plan())
        model.actuator_changed.connect(lambda _a: self._show_actuator())
        model.preview_ready.connect(self._show_preview)
        model.outputs_changed.connect(self._show_outputs)
        model.stream_state_changed.connect(self._show_stream_state)
        model.characterisation_changed.connect(self._show_characterisation)
        model.gain_table_written.connect(self._gain_table_written)
        model.exported.connect(lambda path: self.context.notifier.info(f"wrote {path}",
                                                                       source="waves"))
        model.characterisation_progress.connect(lambda _f, text: self.char_label.setText(text))
        model.message.connect(self._show_message)
        model.failed.connect(lambda text: self.context.notifier.error(text, source="waves"))
        for problem in model.startup_problems:
            self.context.notifier.error(problem, source="waves")
        self._show_outputs(model.outputs, None)
        self._show_actuator()
        self._show_plan()

    @property
    def preview(self):
        return self.model.preview

    def _show_request(self) -> None:
        model, request = self.model, self.model.request
        unit = model.request_unit
        values, maxima = request.in_unit(unit), request.maximum_in_unit(unit)
        for axis, label, control, value, maximum in zip("xy", self.axis_labels, self.controls,
                                                        values, maxima):
            label.setText(UNIT_LABELS[unit][1].format(axis=axis))
            control.set_maximum(maximum)
            control.set_value(value)
        others = []
        for other in RequestUnit:
            if other is not unit:
                x, y = request.in_unit(other)
                suffix = " rad" if other is RequestUnit.SIGMA else ""
                others.append(f"{other.symbol} = {x:.4f}, {y:.4f}{suffix}")
        self.derived_label.setText(" · ".join(others))
        for widget, value in ((self.terms, max(request.terms_per_axis)),
                              (self.level, int(round(request.level * 100)))):
            widget.blockSignals(True)
            widget.setValue(value)
            widget.blockSignals(False)
        self.level_label.setText(f"{int(round(request.level * 100))} %")

    def _show_plan(self) -> None:
        self._show_request()
        plan, verdict = self.model.plan, self.model.verdict
        if plan is None:
            return
        self.frequency_table.show_sets(plan.x.frequencies_hz, plan.y.frequencies_hz)
        colour = "#1b7f1b" if verdict.ok else "#b00020"
        self.verdict_label.setText(f"<span style='color:{colour}'>{verdict.describe()}</span>")
        self.headroom_label.setText(plan.headroom_message())
        self.headroom_label.setStyleSheet("" if plan.fits else ERROR_STYLE)
        self.achievable_button.setVisible(not plan.fits)
        self.warning_label.setText("\n".join(self.model.warnings))
        self.warning_label.setVisible(bool(self.model.warnings))

    def _show_actuator(self) -> None:
        actuator = self.model.actuator
        combo = self.actuator_combo
        combo.blockSignals(True)
        combo.clear()
        combo.addItems(self.model.actuator_names())
        if combo.findText(actuator.key) < 0:
            combo.addItem(actuator.key)
        combo.setCurrentText(actuator.key)
        combo.setToolTip(str(actuator.path or actuator.name))
        combo.blockSignals(False)
        low, high = actuator.band_hz
        self.char_start.setValue(low)
        self.char_stop.setValue(high)

    def _actuator_chosen(self, name: str) -> None:
        if name and name != self.model.actuator.key and not self.model.choose_actuator(name):
            self._show_actuator()                 # refused: show the one still in use

    def _show_preview(self, preview) -> None:
        self.previews.show_preview(preview)
        self.preview_ready.emit(preview)

    def _show_outputs(self, outputs, message) -> None:
        combo = self.output_combo
        combo.blockSignals(True)
        combo.clear()
        for key, label in outputs:
            combo.addItem(label, key)
        combo.setCurrentIndex(max(combo.findData(self.model.output), 0))
        combo.blockSignals(False)
        if message is not None:
            self.output_message.setText(message)

    @property
    def outputs_message(self) -> str | None:
        return self.model.outputs_message

    def _show_stream_state(self, state: StreamState) -> None:
        self.start_button.setText("Stop" if state in (StreamState.PLAYING, StreamState.STARTING)
                                  else "Start")
        self.start_button.setEnabled(state is not StreamState.STOPPING)
        self._refresh_stream_status()
        self.stream_changed.emit(state.value)

    def _refresh_stream_status(self) -> None:
        self.stream_label.setText(self.model.stream_status().describe())

    def _show_characterisation(self, state: CharacterisationState) -> None:
        running = state not in CHARACTERISATION_FINISHED
        self.char_button.setText("Cancel" if running else "Characterise")
        self.char_button.setEnabled(state is not CharacterisationState.ANALYSING
                                    and state is not CharacterisationState.CANCELLING)
        texts = {CharacterisationState.CANCELLED: "cancelled",
                 CharacterisationState.FAILED: "failed (see the notifications)",
                 CharacterisationState.ANALYSING: "measuring G(f)…",
                 CharacterisationState.CANCELLING: "cancelling…"}
        if state in texts:
            self.char_label.setText(texts[state])

    def _gain_table_written(self, path: Path) -> None:
        self.char_label.setText(f"G(f) written to {path}")
        self.context.notifier.info(f"actuator gain table written to {path}", source="waves")

    def _show_message(self, text: str, is_error: bool) -> None:
        self.status_label.setText(text)
        self.status_label.setStyleSheet(ERROR_STYLE if is_error else "")

    # -- intents that need a dialog ------------------------------------------------------------
    def _characterise_clicked(self) -> None:
        if self.model.characterisation_state not in CHARACTERISATION_FINISHED:
            self.model.cancel_characterisation()
            return
        self.char_label.setText("running…")
        self.model.start_characterisation(start_hz=self.char_start.value(),
                                          stop_hz=self.char_stop.value(),
                                          channel=self.char_channel.currentIndex())

    def _export_dialog(self) -> None:
        name, _ = QFileDialog.getSaveFileName(self, "Export WAV", "waves.wav", "WAV (*.wav)")
        if name:
            self.model.export_wav(Path(name), self.export_seconds.value())

    def _presets_dir(self) -> str:
        from resources import resource_path
        return str(resource_path("presets", "waves"))

    def _save_preset_dialog(self) -> None:
        name, _ = QFileDialog.getSaveFileName(self, "Save preset", self._presets_dir(),
                                              "Wave presets (*.json)")
        if name:
            self.model.save_preset(Path(name))

    def _load_preset_dialog(self) -> None:
        name, _ = QFileDialog.getOpenFileName(self, "Load preset", self._presets_dir(),
                                              "Wave presets (*.json)")
        if name:
            self.model.load_preset(Path(name))

    # -- settings ------------------------------------------------------------------------------
    def save_settings(self, settings: QSettings) -> None:
        settings.setValue("preset", json.dumps(self.model.preset_data()))
        settings.setValue("request_unit", self.model.request_unit.value)

    def restore_settings(self, settings: QSettings) -> None:
        unit = settings.value("request_unit")
        if unit in {u.value for u in RequestUnit}:
            for button in self.unit_buttons.buttons():
                if button.objectName() == f"unit-{unit}":
                    button.setChecked(True)
        text = settings.value("preset")
        if not text:
            return
        try:
            data = json.loads(str(text))
        except ValueError as exc:
            log.warning("waves: ignoring stored settings (%s)", exc)
            return
        if isinstance(data, dict):
            self.model.apply_preset(data, source="the stored settings")

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt name
        self.model.close()
        super().closeEvent(event)
