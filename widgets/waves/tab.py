"""Wave-synthesis control tab (seed ch. 5, appendix A).

Controls in the user's terms (Ward α_x, α_y, or σ and ρ), the frequency sets with the checker's
verdict, the audio stream (simulated sink or a sound card through sounddevice), WAV export,
presets, live previews and the actuator characterisation plan. Numerics run in background
tasks; the preview is debounced; the stream follows every change through the engine's ramp.
"""
from __future__ import annotations

import json
import logging
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QSettings, QStandardPaths, Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGridLayout, QGroupBox, QHBoxLayout,
    QLabel, QPushButton, QScrollArea, QSlider, QSpinBox, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget,
)

from devices.audio.engine import MultisineEngine, render_offline
from devices.audio.sounddevice_out import SoundDeviceAudioOut, list_output_devices
from processing.waves.actuators import (
    ActuatorProfile, ActuatorProfileError, actuator_names, load_actuator, save_actuator,
)
from processing.waves.characterisation import gain_table
from processing.io.memory import MemorySink
from processing.waves.presets import read_preset, write_preset
from processing.waves.preview import Preview, compute_preview
from processing.waves.synthesis import SynthesisPlan, frequency_verdict, plan_synthesis
from widgets.common.workflow_tab import WorkflowTab

log = logging.getLogger(__name__)

ALPHA_MAX = 0.3
SLIDER_STEPS = 3000                     # α resolution 1e-4
SIM_SINK = "Simulated sink (virtual ripple tank)"


def user_actuator_dir() -> Path:
    base = QStandardPaths.writableLocation(QStandardPaths.AppConfigLocation)
    return Path(base or Path.home() / ".config" / "ltstudio") / "actuators"


class AlphaControl(QWidget):
    """Slider and field for one α (0 … ALPHA_MAX), kept in sync with signals blocked."""

    changed = Signal(float)

    def __init__(self, name: str, value: float, parent: QWidget | None = None):
        super().__init__(parent)
        self.slider = QSlider(Qt.Horizontal)
        self.slider.setObjectName(f"slider-{name}")
        self.slider.setRange(0, SLIDER_STEPS)
        self.spin = QDoubleSpinBox()
        self.spin.setObjectName(f"spin-{name}")
        self.spin.setDecimals(4)
        self.spin.setRange(0.0, ALPHA_MAX)
        self.spin.setSingleStep(0.005)
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.slider, 1)
        layout.addWidget(self.spin)
        self.slider.valueChanged.connect(lambda v: self._set(v * ALPHA_MAX / SLIDER_STEPS))
        self.spin.valueChanged.connect(self._set)
        self.set_value(value)

    def value(self) -> float:
        return self.spin.value()

    def set_value(self, value: float) -> None:
        for widget, v in ((self.spin, value),
                          (self.slider, int(round(value / ALPHA_MAX * SLIDER_STEPS)))):
            widget.blockSignals(True)
            widget.setValue(v)
            widget.blockSignals(False)

    def _set(self, value: float) -> None:
        self.set_value(value)
        self.changed.emit(self.value())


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
        self.actuator: ActuatorProfile = load_actuator("small")
        self.plan: SynthesisPlan | None = None
        self.preview: Preview | None = None
        self.engine: MultisineEngine | None = None
        self.stream_device: Any = None
        self.stream_state = "stopped"
        self._preview_task = None
        self._preview_dirty = False
        self._characterisation = None
        self._custom_frequencies: tuple[list[float], list[float]] | None = None
        self.outputs_message: str | None = None

        body = QWidget()
        layout = QHBoxLayout(body)
        layout.setContentsMargins(0, 0, 0, 0)
        column = QWidget()
        controls = QVBoxLayout(column)
        controls.setContentsMargins(0, 0, 0, 0)
        # the controls scroll, so the previews keep the rest of the window at any height
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QScrollArea.NoFrame)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        scroll.setWidget(column)
        controls.addWidget(self._build_target_box())
        controls.addWidget(self._build_frequency_box(), 1)
        controls.addWidget(self._build_output_box())
        controls.addWidget(self._build_characterisation_box())
        scroll.setFixedWidth(400)
        layout.addWidget(scroll, 0)
        layout.addWidget(self._build_plots(), 1)

        self._debounce = QTimer(self)
        self._debounce.setSingleShot(True)
        self._debounce.setInterval(120)
        self._debounce.timeout.connect(self._start_preview)
        self._status_timer = QTimer(self)
        self._status_timer.setInterval(200)
        self._status_timer.timeout.connect(self._refresh_stream_status)
        self._status_timer.start()
        self._fill_actuators()
        self._parameters_changed()
        QTimer.singleShot(0, self._probe_outputs)
        return body

    def _build_target_box(self) -> QGroupBox:
        box = QGroupBox("Reflectance to show")
        form = QFormLayout(box)
        self.alpha_x = AlphaControl("alpha-x", 0.10)
        self.alpha_y = AlphaControl("alpha-y", 0.05)
        form.addRow("Ward α_x:", self.alpha_x)
        form.addRow("Ward α_y:", self.alpha_y)
        self.derived_label = QLabel()
        self.derived_label.setObjectName("derived")
        self.derived_label.setWordWrap(True)
        form.addRow("σ, ρ:", self.derived_label)
        self.terms = QSpinBox()
        self.terms.setRange(1, 12)
        self.terms.setValue(5)
        form.addRow("Terms per axis:", self.terms)
        self.actuator_combo = QComboBox()
        form.addRow("Actuator:", self.actuator_combo)
        self.level = QSlider(Qt.Horizontal)
        self.level.setRange(0, 100)
        self.level.setValue(100)
        self.level_label = QLabel("100 %")
        row = QHBoxLayout()
        row.addWidget(self.level, 1)
        row.addWidget(self.level_label)
        form.addRow("Level:", row)
        self.headroom_label = QLabel()
        self.headroom_label.setWordWrap(True)
        self.headroom_label.setObjectName("headroom")
        self.achievable_button = QPushButton("Use achievable α")
        self.achievable_button.setVisible(False)
        self.achievable_button.clicked.connect(self._use_achievable)
        form.addRow(self.headroom_label)
        form.addRow(self.achievable_button)
        self.warning_label = QLabel()
        self.warning_label.setWordWrap(True)
        self.warning_label.setStyleSheet("color: #a05a00")
        form.addRow(self.warning_label)
        presets = QHBoxLayout()
        save, load = QPushButton("Save preset…"), QPushButton("Load preset…")
        save.clicked.connect(self._save_preset_dialog)
        load.clicked.connect(self._load_preset_dialog)
        presets.addWidget(save)
        presets.addWidget(load)
        form.addRow(presets)
        self.alpha_x.changed.connect(self._parameters_changed)
        self.alpha_y.changed.connect(self._parameters_changed)
        self.terms.valueChanged.connect(self._terms_changed)
        self.level.valueChanged.connect(self._parameters_changed)
        self.actuator_combo.currentTextChanged.connect(self._actuator_changed)
        return box

    def _build_frequency_box(self) -> QGroupBox:
        box = QGroupBox("Frequencies (Hz)")
        layout = QVBoxLayout(box)
        self.frequency_table = QTableWidget(5, 2)
        self.frequency_table.setHorizontalHeaderLabels(["x (left)", "y (right)"])
        self.frequency_table.setMinimumHeight(120)
        self.frequency_table.itemChanged.connect(self._frequencies_edited)
        self.verdict_label = QLabel()
        self.verdict_label.setWordWrap(True)
        self.verdict_label.setObjectName("verdict")
        reset = QPushButton("Default set")
        reset.clicked.connect(self._default_frequencies)
        layout.addWidget(self.frequency_table, 1)
        layout.addWidget(self.verdict_label)
        layout.addWidget(reset)
        return box

    def _build_output_box(self) -> QGroupBox:
        box = QGroupBox("Audio output")
        grid = QGridLayout(box)
        self.output_combo = QComboBox()
        self.output_combo.addItem(SIM_SINK, "sim")
        self.output_message = QLabel("Looking for audio output devices…")
        self.output_message.setObjectName("output-message")
        self.output_message.setWordWrap(True)
        self.start_button = QPushButton("Start")
        self.start_button.clicked.connect(self.toggle_stream)
        self.stream_label = QLabel("stopped")
        self.stream_label.setObjectName("stream-state")
        self.export_seconds = QDoubleSpinBox()
        self.export_seconds.setRange(0.5, 600.0)
        self.export_seconds.setValue(10.0)
        self.export_seconds.setSuffix(" s")
        export = QPushButton("Export WAV…")
        export.clicked.connect(self._export_dialog)
        grid.addWidget(QLabel("Output:"), 0, 0)
        grid.addWidget(self.output_combo, 0, 1, 1, 2)
        grid.addWidget(self.output_message, 1, 0, 1, 3)
        grid.addWidget(self.start_button, 2, 0)
        grid.addWidget(self.stream_label, 2, 1, 1, 2)
        grid.addWidget(self.export_seconds, 3, 0)
        grid.addWidget(export, 3, 1, 1, 2)
        return box

    def _build_characterisation_box(self) -> QGroupBox:
        box = QGroupBox("Actuator characterisation (laser spot, 1 Hz steps)")
        grid = QGridLayout(box)
        self.char_start, self.char_stop = QDoubleSpinBox(), QDoubleSpinBox()
        for spin in (self.char_start, self.char_stop):
            spin.setRange(1.0, 2000.0)
            spin.setSuffix(" Hz")
            spin.setDecimals(1)
        self.char_channel = QComboBox()
        self.char_channel.addItems(["x (left)", "y (right)"])
        self.char_button = QPushButton("Characterise")
        self.char_button.clicked.connect(self.start_characterisation)
        self.char_label = QLabel("")
        self.char_label.setWordWrap(True)
        grid.addWidget(self.char_start, 0, 0)
        grid.addWidget(self.char_stop, 0, 1)
        grid.addWidget(self.char_channel, 0, 2)
        grid.addWidget(self.char_button, 1, 0)
        grid.addWidget(self.char_label, 1, 1, 1, 2)
        return box

    def _build_plots(self) -> QWidget:
        pdfs = pg.GraphicsLayoutWidget()
        pdfs.setBackground("w")
        self.pdf_plots, self.pdf_curves = [], []
        styles = [("arcsine (1 term)", "#1f77b4", Qt.SolidLine),
                  ("exact A.9 (1 term)", "#17becf", Qt.DashLine),
                  ("n-fold convolution", "#2ca02c", Qt.SolidLine),
                  ("Gaussian", "#d62728", Qt.DashLine),
                  ("Ward lobe", "#9467bd", Qt.DotLine)]
        for col, axis in enumerate("xy"):
            plot = pdfs.addPlot(row=0, col=col, title=f"Reflection angle δ_{axis} PDF")
            plot.addLegend(offset=(5, 5), labelTextSize="7pt")
            plot.setLabel("bottom", f"δ_{axis}", units="rad")
            curves = {}
            hist = pg.PlotDataItem(stepMode="center", fillLevel=0, brush=(120, 120, 120, 70),
                                   pen=pg.mkPen("#777777"), name="synthesized field")
            plot.addItem(hist)
            curves["histogram"] = hist
            for name, colour, style in styles:
                curves[name] = plot.plot(pen=pg.mkPen(colour, width=2, style=style), name=name)
            self.pdf_plots.append(plot)
            self.pdf_curves.append(curves)
        images = pg.GraphicsLayoutWidget()
        images.setBackground("w")
        self.highlight_views = []
        titles = ("Predicted highlight (Gaussian)", "Time-averaged laser trajectory",
                  "Checkerboard seen in it")
        for col, title in enumerate(titles):
            view = images.addViewBox(row=0, col=col, lockAspect=True)
            item = pg.ImageItem(axisOrder="row-major")
            if col < 2:
                item.setColorMap(pg.colormap.get("inferno"))
                self.highlight_views.append(item)
            else:
                self.checker_item = item
            view.addItem(item)
            label = images.addLabel(title, row=1, col=col, size="8pt")
            if col == 2:
                self.checker_label = label
        panel = QWidget()
        panel.setObjectName("wave-previews")
        column = QVBoxLayout(panel)
        column.setContentsMargins(0, 0, 0, 0)
        column.addWidget(pdfs, 1)
        column.addWidget(images, 1)
        self.plot_panel = panel
        return panel

    # -- parameters ----------------------------------------------------------------------------
    def _fill_actuators(self) -> None:
        self.actuator_combo.blockSignals(True)
        self.actuator_combo.clear()
        self.actuator_combo.addItems(actuator_names((user_actuator_dir(),)))
        self.actuator_combo.setCurrentText(self.actuator.key)
        self.actuator_combo.blockSignals(False)
        self._set_band_defaults()

    def _set_band_defaults(self) -> None:
        low, high = self.actuator.band_hz
        self.char_start.setValue(low)
        self.char_stop.setValue(high)

    def _actuator_changed(self, name: str) -> None:
        if not name:
            return
        try:
            self.actuator = load_actuator(name, search_dirs=(user_actuator_dir(),))
        except ActuatorProfileError as exc:
            self.context.notifier.error(str(exc), source="waves")
            return
        self._custom_frequencies = None
        self._set_band_defaults()
        self._parameters_changed()

    def _terms_changed(self) -> None:
        self._custom_frequencies = None
        self._parameters_changed()

    def _default_frequencies(self) -> None:
        self._custom_frequencies = None
        self._parameters_changed()

    def _frequencies_edited(self, _item) -> None:
        columns = []
        for col in range(2):
            values = []
            for row in range(self.frequency_table.rowCount()):
                item = self.frequency_table.item(row, col)
                try:
                    value = float(item.text()) if item and item.text().strip() else None
                except ValueError:
                    value = None
                if value is not None and value > 0:
                    values.append(value)
            columns.append(values)
        if columns[0] and columns[1]:
            self._custom_frequencies = (columns[0], columns[1])
            self._parameters_changed()

    def current_plan(self) -> SynthesisPlan:
        fx, fy = self._custom_frequencies or (None, None)
        return plan_synthesis(self.alpha_x.value(), self.alpha_y.value(), actuator=self.actuator,
                              terms=self.terms.value(), frequencies_x_hz=fx, frequencies_y_hz=fy,
                              level=self.level.value() / 100.0, seed=1)

    def _parameters_changed(self, *_args) -> None:
        self.level_label.setText(f"{self.level.value()} %")
        try:
            plan = self.current_plan()
        except ValueError as exc:
            self.verdict_label.setText(f"<span style='color:#b00020'>{exc}</span>")
            return
        self.plan = plan
        self._show_frequencies(plan)
        verdict = frequency_verdict(plan, self.actuator)
        colour = "#1b7f1b" if verdict.ok else "#b00020"
        self.verdict_label.setText(f"<span style='color:{colour}'>{verdict.describe()}</span>")
        self.derived_label.setText(
            f"σ_x = {plan.x.sigma_rad:.4f} rad, ρ_x = {plan.x.rho:.4f}; "
            f"σ_y = {plan.y.sigma_rad:.4f} rad, ρ_y = {plan.y.rho:.4f}")
        self.headroom_label.setText(plan.headroom_message())
        self.headroom_label.setStyleSheet("" if plan.fits else "color: #b00020")
        self.achievable_button.setVisible(not plan.fits)
        self.warning_label.setText("\n".join(w for w in plan.warnings
                                             if not w.startswith("α_")))
        self._apply_to_stream()
        self._debounce.start()

    def _show_frequencies(self, plan: SynthesisPlan) -> None:
        table = self.frequency_table
        table.blockSignals(True)
        rows = max(plan.x.terms, plan.y.terms)
        table.setRowCount(rows)
        for col, axis in enumerate(plan.axes):
            for row in range(rows):
                text = f"{axis.frequencies_hz[row]:g}" if row < axis.terms else ""
                table.setItem(row, col, QTableWidgetItem(text))
        table.blockSignals(False)

    def _use_achievable(self) -> None:
        if self.plan is None:
            return
        ax, ay = self.plan.achievable_alpha
        self.alpha_x.set_value(math.floor(ax * 1e4) / 1e4)
        self.alpha_y.set_value(math.floor(ay * 1e4) / 1e4)
        self._parameters_changed()

    def playable_plan(self) -> SynthesisPlan:
        """The plan the stream plays: the requested one, or scaled to full scale (never clipped)."""
        plan = self.plan or self.current_plan()
        if plan.fits:
            return plan
        ax, ay = plan.achievable_alpha
        fx, fy = plan.x.frequencies_hz, plan.y.frequencies_hz
        return plan_synthesis(ax * (1 - 1e-9), ay * (1 - 1e-9), actuator=self.actuator,
                              frequencies_x_hz=fx, frequencies_y_hz=fy, level=plan.level, seed=1)

    # -- preview -------------------------------------------------------------------------------
    def _start_preview(self) -> None:
        if self._preview_task is not None:
            self._preview_dirty = True
            return
        plan = self.playable_plan()
        task = self.context.tasks.submit(
            compute_preview, args=(plan,), name="Wave preview", start=False,
            kwargs={"checker_pitch_mm": self.actuator.checker_pitch_mm,
                    "checker_distance_mm": self.actuator.checker_distance_mm})
        task.returned.connect(self._show_preview)
        task.finished.connect(self._preview_finished)
        self._preview_task = task
        task.start()

    def _preview_finished(self) -> None:
        self._preview_task = None
        if self._preview_dirty:
            self._preview_dirty = False
            self._start_preview()

    def _show_preview(self, preview: Preview) -> None:
        self.preview = preview
        for curves, axis in zip(self.pdf_curves, (preview.x, preview.y)):
            grid = axis.delta_rad
            edges = np.linspace(grid[0], grid[-1], len(axis.histogram) + 1)
            curves["histogram"].setData(edges, axis.histogram)
            top = max(float(np.max(axis.nfold)), float(np.max(axis.histogram)), 1e-9) * 1.6
            for name, values in (("arcsine (1 term)", axis.single_linear),
                                 ("exact A.9 (1 term)", axis.single_exact),
                                 ("n-fold convolution", axis.nfold), ("Gaussian", axis.gaussian),
                                 ("Ward lobe", axis.ward)):
                curves[name].setData(grid, np.minimum(values, top))
        for item, image in zip(self.highlight_views, (preview.highlight_predicted,
                                                      preview.highlight_trajectory)):
            item.setImage(image, levels=(0.0, max(float(image.max()), 1e-12)))
        self.checker_item.setImage(preview.checkerboard * 255, levels=(0, 255))
        self.checker_label.setText(f"Checkerboard seen in it (R at 30° = {preview.fresnel:.3f})",
                                   size="8pt")
        self.preview_ready.emit(preview)

    # -- outputs and stream --------------------------------------------------------------------
    def _probe_outputs(self) -> None:
        self.context.tasks.submit(list_output_devices, name="List audio outputs",
                                  on_return=self._outputs_found)

    def _outputs_found(self, result) -> None:
        outputs, message = result
        for index, name in outputs:
            self.output_combo.addItem(f"Sound card #{index}: {name}", index)
        self.outputs_message = message
        self.output_message.setText(
            f"{message} — use the simulated sink or WAV export." if message
            else f"{len(outputs)} sound card output(s) found.")

    def _output_device(self):
        choice = self.output_combo.currentData()
        if choice == "sim":
            return self.context.devices.manager.device("audio_out")
        device = SoundDeviceAudioOut(str(choice), samplerate=48000, channels=2)
        device.connect()
        return device

    def toggle_stream(self) -> None:
        if self.stream_state in ("starting", "stopping"):
            return
        if self.stream_state == "playing":
            self.stop_stream()
        else:
            self.start_stream()

    def start_stream(self) -> None:
        plan = self.playable_plan()
        self._set_stream_state("starting")

        def start() -> tuple[Any, MultisineEngine]:
            device = self._output_device()
            top = max(plan.x.terms, plan.y.terms, 16)
            engine = MultisineEngine(device.samplerate, channels=device.channels, max_terms=top)
            freqs, amps, phases = plan.channel_arrays()
            engine.reset(freqs[:device.channels], amps[:device.channels],
                         phases[:device.channels])
            engine.fade_in()
            device.start(engine, 256)
            return device, engine

        self.context.tasks.submit(start, name="Start wave audio", cancellable=False,
                                  on_return=self._stream_started,
                                  on_error=lambda *_: self._set_stream_state("stopped"))

    def _stream_started(self, result) -> None:
        self.stream_device, self.engine = result
        self._set_stream_state("playing")
        self._apply_to_stream()

    def stop_stream(self) -> None:
        device, engine = self.stream_device, self.engine
        if device is None:
            return
        self._set_stream_state("stopping")

        def stop() -> None:
            import time
            engine.fade_out()
            deadline = time.monotonic() + engine.fade_s * 3 + 0.5
            while engine.playing and device.running and time.monotonic() < deadline:
                time.sleep(0.01)             # worker thread: wait for the fade to finish
            device.stop()
            if device is not self.context.devices.manager.device("audio_out"):
                device.close()

        self.context.tasks.submit(stop, name="Stop wave audio", cancellable=False,
                                  on_return=lambda _r: self._stream_stopped())

    def _stream_stopped(self) -> None:
        self.stream_device, self.engine = None, None
        self._set_stream_state("stopped")

    def _set_stream_state(self, state: str) -> None:
        self.stream_state = state
        self.start_button.setText("Stop" if state in ("playing", "starting") else "Start")
        self._refresh_stream_status()
        self.stream_changed.emit(state)

    def _refresh_stream_status(self) -> None:
        device = self.stream_device
        text = self.stream_state
        if device is not None:
            running = "running" if device.running else "not running"
            text = f"{self.stream_state} ({running}), underflows: {device.underflows}"
        self.stream_label.setText(text)

    def _apply_to_stream(self) -> None:
        if self.engine is None or self.stream_device is None or self.stream_state != "playing":
            return
        plan = self.playable_plan()
        if max(plan.x.terms, plan.y.terms) > self.engine.max_terms:
            self.context.notifier.warning("stop and restart the stream for more terms",
                                          source="waves")
            return
        freqs, amps, _ = plan.channel_arrays()
        channels = self.engine.channels
        self.engine.set_terms(freqs[:channels], amps[:channels])

    # -- WAV export, presets -------------------------------------------------------------------
    def export_wav(self, path: Path, seconds: float, samplerate: int = 48000):
        """Render ``seconds`` of the current (playable) plan to ``path`` in a background task."""
        plan = self.playable_plan()

        def render() -> Path:
            from scipy.io import wavfile
            top = max(plan.x.terms, plan.y.terms)
            engine = MultisineEngine(samplerate, max_terms=top)
            engine.reset(*plan.channel_arrays())
            engine.fade_in()
            audio = render_offline(engine, int(round(seconds * samplerate)))
            wavfile.write(path, samplerate, audio)
            return path

        return self.context.tasks.submit(render, name=f"Export {Path(path).name}",
                                         on_return=lambda p: self.context.notifier.info(
                                             f"wrote {p}", source="waves"))

    def _export_dialog(self) -> None:
        name, _ = QFileDialog.getSaveFileName(self, "Export WAV", "waves.wav", "WAV (*.wav)")
        if name:
            self.export_wav(Path(name), self.export_seconds.value())

    def preset_data(self) -> dict[str, Any]:
        plan = self.plan or self.current_plan()
        return {"alpha_x": self.alpha_x.value(), "alpha_y": self.alpha_y.value(),
                "terms": self.terms.value(), "level": self.level.value() / 100.0,
                "actuator": self.actuator.key,
                "frequencies_x_hz": [float(v) for v in plan.x.frequencies_hz],
                "frequencies_y_hz": [float(v) for v in plan.y.frequencies_hz]}

    def save_preset(self, path: Path) -> None:
        write_preset(Path(path), self.preset_data())

    def load_preset(self, path: Path) -> None:
        data = read_preset(Path(path))
        if data.get("actuator"):
            self.actuator_combo.setCurrentText(data["actuator"])
        for widget in (self.terms, self.level):
            widget.blockSignals(True)
        self.terms.setValue(int(data["terms"]))
        self.level.setValue(int(round(100 * min(float(data["level"]), 1.0))))
        for widget in (self.terms, self.level):
            widget.blockSignals(False)
        self.alpha_x.set_value(float(data["alpha_x"]))
        self.alpha_y.set_value(float(data["alpha_y"]))
        fx, fy = data.get("frequencies_x_hz"), data.get("frequencies_y_hz")
        self._custom_frequencies = (fx, fy) if fx and fy else None
        self._parameters_changed()

    def _presets_dir(self) -> str:
        from resources import resource_path
        return str(resource_path("presets", "waves"))

    def _save_preset_dialog(self) -> None:
        name, _ = QFileDialog.getSaveFileName(self, "Save preset", self._presets_dir(),
                                              "Wave presets (*.json)")
        if name:
            self.save_preset(Path(name))

    def _load_preset_dialog(self) -> None:
        name, _ = QFileDialog.getOpenFileName(self, "Load preset", self._presets_dir(),
                                              "Wave presets (*.json)")
        if name:
            try:
                self.load_preset(Path(name))
            except ValueError as exc:
                self.context.notifier.error(str(exc), source="waves")

    # -- characterisation ----------------------------------------------------------------------
    def start_characterisation(self, *, output: Path | None = None, step_hz: float = 1.0,
                               settle_s: float = 0.8):
        """Run the characterisation plan, then write G(f) into the actuator profile (atomically).

        The shipped profiles are read-only: the result goes to ``output`` (default: the user's
        actuator folder, same key), which then shadows the shipped profile of that name.
        """
        from devices.plans.library import make_plan
        from widgets.common.plan_task import submit_plan

        if self.stream_state != "stopped":
            self.context.notifier.warning("stop the wave stream before characterising",
                                          source="waves")
            return None
        spec = {"name": "actuator-characterisation",
                "params": {"start_hz": self.char_start.value(), "stop_hz": self.char_stop.value(),
                           "step_hz": step_hz, "channel": self.char_channel.currentIndex(),
                           "settle_s": settle_s}}
        steps = list(make_plan(spec))
        collector = MemorySink()
        target = Path(output) if output else user_actuator_dir() / f"{self.actuator.key}.toml"
        actuator = self.actuator
        plan_task = submit_plan(self.context, steps, name="Actuator characterisation",
                                writer=collector, start=False)
        self._characterisation = plan_task
        self.char_button.setEnabled(False)
        self.char_label.setText("running…")

        def analyse(_outcome) -> None:
            if not collector.images:
                return
            def write() -> Path:
                measured = gain_table(collector.images, collector.metadata,
                                      depth_m=actuator.water_depth_m)
                f = np.array([m.frequency_hz for m in measured])
                g = np.array([m.gain_m_per_unit for m in measured])
                # keep the old table outside the measured band, replace it inside
                keep = (actuator.gain_frequency_hz < f[0]) | (actuator.gain_frequency_hz > f[-1])
                freqs = np.concatenate([actuator.gain_frequency_hz[keep], f])
                gains = np.concatenate([actuator.gain_m_per_unit[keep], g])
                order = np.argsort(freqs)
                updated = actuator.with_gain_table(freqs[order], gains[order],
                                                   f"characterised {f[0]:g}–{f[-1]:g} Hz")
                return save_actuator(updated, target)
            self.context.tasks.submit(write, name="Write gain table",
                                      on_return=self._characterisation_written)

        plan_task.task.returned.connect(analyse)
        plan_task.task.finished.connect(self._characterisation_ended)
        plan_task.task.cancelled.connect(self._characterisation_cancelled)
        plan_task.task.start()
        return plan_task

    def _characterisation_ended(self) -> None:
        self.char_button.setEnabled(True)

    def _characterisation_cancelled(self) -> None:
        self.char_label.setText("cancelled")

    def _characterisation_written(self, path: Path) -> None:
        self.char_label.setText(f"G(f) written to {path}")
        self.context.notifier.info(f"actuator gain table written to {path}", source="waves")
        key = self.actuator.key
        self._fill_actuators()
        self.actuator_combo.setCurrentText(key)
        self._actuator_changed(key)

    # -- settings ------------------------------------------------------------------------------
    def save_settings(self, settings: QSettings) -> None:
        settings.setValue("preset", json.dumps(self.preset_data()))

    def restore_settings(self, settings: QSettings) -> None:
        text = settings.value("preset")
        if not text:
            return
        try:
            data = json.loads(str(text))
            with tempfile.TemporaryDirectory() as folder:
                path = Path(folder) / "settings.json"
                write_preset(path, {k: v for k, v in data.items() if k != "format"})
                self.load_preset(path)
        except (ValueError, TypeError) as exc:
            log.warning("waves: ignoring stored settings (%s)", exc)

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt name
        if self.stream_device is not None:
            self.stream_device.stop()
        super().closeEvent(event)
