"""BRRDF planning tab (seed ch. 4, §4.3–4.7): the view of `devices.workflows.brrdf.BrrdfWorkflow`.

The workflow — the estimate, the spectral calibration and the adaptive measurement in a
session, resume, reconstruction with the ground truth, previews, export, and which devices it
runs on — is the Qt-free model; this tab lays out its pages (`plan_pages`, `run_page`,
`analysis_pages`, `result_pages`), forwards the user's actions to the model and draws what the
model announces. A timer pulls the measurement's progress at GUI rate; the live image pulls
the run's newest frame. Errors go to the status line and the notification panel.
"""
from __future__ import annotations

import html
from pathlib import Path

from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtWidgets import (QFileDialog, QHBoxLayout, QLabel, QPushButton, QTabWidget,
                               QVBoxLayout, QWidget)

from devices.workflows.brrdf import BUSY, GONIOMETER_PROFILE, BrrdfState, BrrdfWorkflow
from widgets.brrdf.analysis_pages import PairsPage, PcaPage
from widgets.brrdf.plan_pages import EstimatePage, SamplePage
from widgets.brrdf.result_pages import PreviewsPage, ReconstructionPage
from widgets.brrdf.run_page import RunPage
from widgets.common.jobs import on_gui_thread
from widgets.common.settings_fields import restore_fields, save_fields
from widgets.common.workflow_tab import WorkflowTab

PROGRESS_INTERVAL_MS = 250
PAGE_NAMES = ("Sample && plan", "Estimate", "Run", "PCA", "Pairs", "Reconstruction", "Previews")


class BrrdfTab(WorkflowTab):
    key = "brrdf"
    title = "BRRDF planning"
    summary = ("Plan, run and reconstruct bispectral reflectance measurements of fluorescent "
               "materials on a sphere-on-turntable goniometer: key angles, PCA, a few "
               "wavelength pairs elsewhere — and what it means for rendering.")
    roles = ("camera", "turntable", "light_filter", "camera_filter", "light_selector")
    seed_sections = "seed §4.3–4.7"
    body_expands = True

    state_shown = Signal(str)             # tests wait on the state the tab shows
    previews_shown = Signal()
    reconstruction_shown = Signal()

    def build_body(self) -> QWidget:
        self.model = BrrdfWorkflow(self.context.studio, self.context.jobs,
                                   sessions_root=self.context.sessions_folder)
        self.sample_page, self.estimate_page = SamplePage(), EstimatePage()
        self.run_page, self.pca_page, self.pairs_page = RunPage(), PcaPage(), PairsPage()
        self.reconstruction_page, self.previews_page = ReconstructionPage(), PreviewsPage()
        self.run_page.view.set_waiting_text(self.model.waiting_text)
        self.pages = QTabWidget()
        for page, name in zip((self.sample_page, self.estimate_page, self.run_page,
                               self.pca_page, self.pairs_page, self.reconstruction_page,
                               self.previews_page), PAGE_NAMES):
            self.pages.addTab(page, name)
        self.estimate_button = QPushButton("Estimate")
        self.measure_button = QPushButton("Measure")
        self.pause_button = QPushButton("Pause")
        self.pause_button.setCheckable(True)
        self.cancel_button = QPushButton("Cancel")
        self.resume_button = QPushButton("Resume")
        self.resume_button.setToolTip("continue the interrupted measurement after its last "
                                      "stored capture, in the same session")
        self.open_button = QPushButton("Open session…")
        self.table_button = QPushButton("Open BRRDF.zarr…")
        self.devices_label = QLabel()
        self.devices_label.setWordWrap(True)
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.status.setTextFormat(Qt.RichText)
        actions = QHBoxLayout()
        for button in (self.estimate_button, self.measure_button, self.pause_button,
                       self.cancel_button, self.resume_button, self.open_button,
                       self.table_button):
            actions.addWidget(button)
        actions.addStretch(1)
        body = QWidget()
        layout = QVBoxLayout(body)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(actions)
        layout.addWidget(self.devices_label)
        layout.addWidget(self.pages, 1)
        layout.addWidget(self.status)
        self._connect()
        self.progress_timer = QTimer(self)
        self.progress_timer.setInterval(PROGRESS_INTERVAL_MS)
        self.progress_timer.timeout.connect(self._pull_progress)
        self.progress_timer.start()
        self._show_state(self.model.state)
        self._show_devices()
        self.refresh_devices()                          # now that the model can say whose
        self._say("Choose the sample and the plan, then Estimate (nothing moves) or Measure.")
        self.model.choose_material(self.sample_page.material_combo.currentText())
        return body

    # wiring ------------------------------------------------------------------------------------
    def _connect(self) -> None:
        model, sample, estimate = self.model, self.sample_page, self.estimate_page
        self.estimate_button.clicked.connect(self.start_estimate)
        estimate.estimate_button.clicked.connect(self.start_estimate)
        estimate.session_button.clicked.connect(self._estimate_from_session)
        self.measure_button.clicked.connect(self.start_measurement)
        self.pause_button.toggled.connect(self._pause_toggled)
        self.cancel_button.clicked.connect(model.cancel)
        self.resume_button.clicked.connect(model.resume_measurement)
        self.open_button.clicked.connect(self._choose_session)
        self.table_button.clicked.connect(self._choose_table)
        sample.material_combo.activated.connect(
            lambda _i: model.choose_material(sample.material_combo.currentText()))
        sample.file_button.clicked.connect(self._choose_material_file)
        sample.preview_button.clicked.connect(self.preview_sample)
        rec = self.reconstruction_page
        rec.angle_combo.activated.connect(
            lambda _i: model.compare_at(rec.angle_combo.currentData()))
        rec.pair_combo.activated.connect(self._show_pair)
        rec.export_button.clicked.connect(self._export)
        rec.reconstruct_button.clicked.connect(self._reconstruct_again)
        gui = lambda callback: on_gui_thread(callback, self)     # noqa: E731
        model.state_changed.connect(gui(self._show_state))
        model.message.connect(gui(self._say))
        model.failed.connect(gui(self._failed))
        model.progress.connect(gui(self._progress))
        model.material_changed.connect(gui(sample.show_material))
        model.estimated.connect(gui(self._estimated))
        model.pairs_decided.connect(gui(self._pairs_decided))
        model.pca_ready.connect(gui(self._pca_ready))
        model.reconstructed.connect(gui(self._reconstructed))
        model.compared.connect(gui(self._compared))
        model.previews_ready.connect(gui(self._previews_ready))
        model.source_changed.connect(gui(lambda: self.run_page.view.set_source(
            model.frame_source)))
        self.context.devices.changed.connect(lambda _role: self._show_devices())

    # user actions ------------------------------------------------------------------------------
    def _sync(self) -> None:
        self.sample_page.read_into(self.model.settings)

    def start_estimate(self) -> None:
        self._sync()
        self.model.start_estimate()
        self.pages.setCurrentWidget(self.estimate_page)

    def start_measurement(self) -> None:
        self._sync()
        self.model.start_measurement()

    def preview_sample(self) -> None:
        self._sync()
        self.model.preview_material()

    def _estimate_from_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Measurement session with key angles")
        if folder:
            self._sync()
            self.model.start_estimate(key_session=folder)

    def _choose_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "BRRDF measurement session")
        if folder:
            self._sync()
            self.model.open_session(folder)

    def _choose_table(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "BRRDF table (BRRDF.zarr)")
        if folder:
            self.model.open_table(folder)

    def _choose_material_file(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Reradiation matrix", "",
                                              "Reradiation matrices (*.BFC *.bfc *.csv *.txt)")
        if path:
            self.model.choose_material(path)

    def _pause_toggled(self, on: bool) -> None:
        if on:
            self.model.pause()
        else:
            self.model.unpause()

    def _reconstruct_again(self) -> None:
        self._sync()
        self.model.reconstruct()

    def _export(self) -> None:
        start = str(Path(self.model.session or Path.home()) / "reradiation.BFC")
        path, _ = QFileDialog.getSaveFileName(self, "Export the reradiation matrix", start,
                                              "BFC-450 (*.BFC);;CSV (*.csv)")
        if path:
            self.model.export(self.reconstruction_page.export_angles.text(), path)

    # showing the model ---------------------------------------------------------------------------
    def _show_devices(self) -> None:
        source = self.model.device_source()
        self.devices_label.setText(f"Measurements run on {source.short}.")
        self.devices_label.setToolTip(source.text)

    def refresh_devices(self, role: str = "") -> None:
        """The "Devices used" box: the studio's devices, or the own virtual goniometer's."""
        model = getattr(self, "model", None)         # the base class asks before the model is
        if model is None or not model.device_source().own:
            super().refresh_devices(role)
            return
        plugins = model.own_plugins()
        for name, label in self.device_labels.items():
            label.setText(f"{plugins[name]} — <i>the tab's own virtual goniometer</i>")
            label.setToolTip(f"resources/profiles/{GONIOMETER_PROFILE}, connected while a "
                             "measurement runs")

    def _show_state(self, state: BrrdfState) -> None:
        model = self.model
        busy = state in BUSY
        for button in (self.estimate_button, self.measure_button, self.open_button,
                       self.table_button, self.estimate_page.estimate_button,
                       self.estimate_page.session_button, self.sample_page.preview_button,
                       self.sample_page.file_button):
            button.setEnabled(not busy)
        self.sample_page.material_combo.setEnabled(not busy)
        measuring = state is BrrdfState.MEASURING
        self.pause_button.setEnabled(measuring)
        if not measuring and self.pause_button.isChecked():
            self.pause_button.blockSignals(True)
            self.pause_button.setChecked(False)
            self.pause_button.blockSignals(False)
        self.cancel_button.setEnabled(measuring)
        self.resume_button.setEnabled(model.can_resume)
        rec = self.reconstruction_page
        rec.export_button.setEnabled(model.table is not None and not busy)
        rec.reconstruct_button.setEnabled(model.session is not None and not busy
                                          and model.outcome is not None)
        if state in (BrrdfState.CALIBRATING, BrrdfState.MEASURING):
            self.pages.setCurrentWidget(self.run_page)
        self._show_devices()
        self.state_shown.emit(state.value)

    def _say(self, text: str, error: bool = False) -> None:
        colour = "#c00000" if error else "#006000"
        self.status.setText(f'<span style="color:{colour}">{html.escape(text)}</span>')

    def _failed(self, stage: str, text: str) -> None:
        self.context.notifier.error(text, source="brrdf")

    def _progress(self, fraction, text: str) -> None:
        if self.model.state is BrrdfState.PLANNING:
            self.estimate_page.note.setText(html.escape(text) + " …")
        else:
            self.run_page.show_step(fraction, text)

    def _pull_progress(self) -> None:
        if self.model.state in (BrrdfState.MEASURING, BrrdfState.INTERRUPTED) or \
                self.pages.currentWidget() is self.run_page:
            self.run_page.show_progress(self.model.run_progress())
        if self.pause_button.isChecked() != self.model.paused:   # paused from the task panel
            self.pause_button.blockSignals(True)
            self.pause_button.setChecked(self.model.paused)
            self.pause_button.blockSignals(False)

    def _estimated(self, estimate, source: str) -> None:
        from processing.brrdf.grid import default_grid

        self.estimate_page.show_estimate(estimate, source)
        self.pca_page.show_energy(estimate.energy, source)
        if estimate.pairs:
            grid = default_grid()
            pairs = [grid.index(o, i) for o, i in estimate.pairs]
            self.pairs_page.show_pairs(grid, pairs, f"the estimate ({source})",
                                       curve=estimate.residual_curve,
                                       target_error=self.model.settings.target_error,
                                       predicted_error=estimate.predicted_error)

    def _pairs_decided(self, decision: dict) -> None:
        from processing.brrdf.grid import default_grid

        self.pairs_page.show_pairs(default_grid(), decision["pairs"], "the key angles",
                                   curve=decision.get("residual_curve"),
                                   target_error=self.model.settings.target_error,
                                   predicted_error=decision.get("predicted_error"))

    def _pca_ready(self, view) -> None:
        self.pca_page.show_pca(view)
        self.pairs_page.show_pairs(view.grid, view.pairs, "the key angles' PCA",
                                   curve=view.residual_curve,
                                   target_error=self.model.settings.target_error,
                                   predicted_error=view.predicted_error)

    def _reconstructed(self, outcome) -> None:
        rec = self.reconstruction_page
        result = outcome.reconstruction
        rec.table_label.setText(f"BRRDF table: {outcome.table_path}" if outcome.table_path
                                else f"BRRDF table not saved: {outcome.table_error}")
        rec.show_figures(outcome, outcome.comparison)
        comparison = outcome.comparison
        if comparison is not None:
            grid = result.table.grid
            measured = [grid.index(o, i) for o, i in result.pairs_measured]
            angles = [float(a) for a in outcome.params.get("angles_deg", [])]
            rec.set_choices(angles, grid, measured, comparison.strongest_fluorescence_pair(),
                            comparison.beta_deg)
        self.pages.setCurrentWidget(rec)
        self._show_state(self.model.state)
        self.reconstruction_shown.emit()

    def _compared(self, comparison) -> None:
        rec = self.reconstruction_page
        rec.show_figures(self.model.outcome, comparison)
        pair = rec.pair_combo.currentData()
        rec.show_pair(comparison, comparison.strongest_fluorescence_pair() if pair is None
                      else int(pair))

    def _show_pair(self, _index: int) -> None:
        comparison = self.model.comparison
        if comparison is not None:
            self.reconstruction_page.show_pair(comparison,
                                               int(self.reconstruction_page.pair_combo
                                                   .currentData()))

    def _previews_ready(self, previews) -> None:
        self.previews_page.show_previews(previews)
        if self.model.outcome is None:
            self.pages.setCurrentWidget(self.previews_page)
        self.previews_shown.emit()

    # lifetime and settings -----------------------------------------------------------------------
    def closeEvent(self, event) -> None:  # noqa: N802 (Qt)
        self.progress_timer.stop()
        self.model.close()
        super().closeEvent(event)

    def _settings_fields(self) -> dict:
        """The plain fields saved with the tab (their widgets hold the defaults)."""
        page = self.sample_page
        return {"angles": page.angles_edit, "key_angles": page.keys_edit,
                "pairs": page.pairs_spin, "target_error": page.target_spin,
                "use_target_error": page.target_radio, "method": page.method_combo,
                "saturate": page.saturate_check, "mask_highlight_deg": page.mask_spin,
                "oversample": page.oversample_spin, "resolution": page.resolution_combo,
                "seed": page.seed_spin, "bins": page.bins_combo,
                "export_angles": self.reconstruction_page.export_angles}

    def save_settings(self, settings: QSettings) -> None:
        settings.setValue("material", self.sample_page.material_combo.currentText())
        save_fields(settings, self._settings_fields())

    def restore_settings(self, settings: QSettings) -> None:
        page = self.sample_page
        material = str(settings.value("material", "TEXTYELL"))
        if page.material_combo.findText(material) >= 0:
            page.material_combo.setCurrentText(material)
        elif material and Path(material).is_file():
            self.model.choose_material(material)    # checked again: the file may have changed
        restore_fields(settings, self._settings_fields())
        self.model.settings.material = page.material_combo.currentText()
