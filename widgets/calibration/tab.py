"""Scanner calibration tab (seed §3.4.1–3.4.3): the guided wizard's view.

The workflow — its state, what each button does when, the plan it records, the fit, saving,
validation — is `devices.workflows.calibration.CalibrationWorkflow`; this tab lays out the four
pages (`widgets.calibration.pages`), forwards the user's actions to the model and shows its
state. A timer shows the newest frame and asks the model to find the grid on it at a modest
rate; the 3D view of the calibrated volume is built in the background on first use.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtWidgets import QFileDialog, QLabel, QStackedWidget, QVBoxLayout, QWidget

from devices.plans.calibration import SCAN_MODES
from devices.workflows.calibration import (BUSY, TARGET_KINDS, CalibrationState,
                                           CalibrationWorkflow, WizardError, parse_orientations)
from widgets.calibration.pages import CapturePage, ResultsPage, TargetPage, ValidationPage
from widgets.calibration.volume_view import VolumeView
from widgets.common.jobs import on_gui_thread
from widgets.common.workflow_tab import WorkflowTab

DEFAULT_CALIBRATION = Path.home() / "ltstudio-calibration.npz"
LIVE_DETECT_INTERVAL_MS = 300
PAGES = {CalibrationState.SETUP: 0, CalibrationState.MOUNTING: 0, CalibrationState.LIVE: 1,
         CalibrationState.CAPTURING: 1, CalibrationState.INTERRUPTED: 1,
         CalibrationState.FITTING: 1, CalibrationState.RESULTS: 2, CalibrationState.SAVING: 2,
         CalibrationState.SAVED: 2, CalibrationState.VALIDATING: 3}


class CalibrationTab(WorkflowTab):
    key = "calibration"
    title = "Scanner calibration"
    summary = ("Calibrate the fluorescent-immersion scanner through its refractive tank wall: "
               "a viewing ray per pixel and the curved laser sheets, from a target turned on "
               "the turntable.")
    roles = ("camera", "sheet_projector", "turntable")
    seed_sections = "seed §3.4.1–3.4.3, §3.7.2"
    body_expands = True

    calibration_saved = Signal(str)
    fit_done = Signal()
    fit_failed = Signal(str)
    capture_stopped = Signal(str)          # the state the capture stopped in
    validation_done = Signal(dict)
    validation_failed = Signal(str)
    grid_shown = Signal(str)               # the live detection status line

    def build_body(self) -> QWidget:
        self.model = CalibrationWorkflow(self.context.studio, self.context.jobs,
                                         sessions_root=self.context.sessions_folder)
        self.target_page = TargetPage(self.model.settings.probe_sheets)
        self.capture_page = CapturePage()
        # over the image: what it waits for (the rig preparing an angle, a plan's device)
        self.capture_page.view.set_waiting_text(self.model.waiting_text)
        self.results_page = ResultsPage(str(DEFAULT_CALIBRATION))
        self.validation_page = ValidationPage()
        self.volume_view = VolumeView(self.context, self.results_page.volume_box,
                                      self.results_page.volume_label)
        body = QWidget()
        self.steps_label = QLabel()
        self.stack = QStackedWidget()
        for page in (self.target_page, self.capture_page, self.results_page,
                     self.validation_page):
            self.stack.addWidget(page)
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.status.setTextFormat(Qt.RichText)
        layout = QVBoxLayout(body)
        layout.addWidget(self.steps_label)
        layout.addWidget(self.stack, 1)
        layout.addWidget(self.status)
        self._connect_pages()
        self._connect_model()
        self._show_mode_settings()
        self.stack.currentChanged.connect(self._show_step)
        self._show_step(0)
        self._overlay_timer = QTimer(self)
        self._overlay_timer.setInterval(LIVE_DETECT_INTERVAL_MS)
        self._overlay_timer.timeout.connect(self.model.detect_latest_grid)
        self._overlay_timer.start()
        self._show_state(self.model.state)
        return body

    # wiring ------------------------------------------------------------------------------------
    def _connect_pages(self) -> None:
        target, capture = self.target_page, self.capture_page
        results, validation = self.results_page, self.validation_page
        target.mode_combo.currentTextChanged.connect(self.choose_mode)
        target.mount_button.clicked.connect(self.mount_target)
        target.to_capture_button.clicked.connect(lambda: self.stack.setCurrentIndex(1))
        target.refit_button.clicked.connect(self._choose_session)
        capture.capture_button.clicked.connect(self.start_capture)
        capture.cancel_button.clicked.connect(self.model.cancel_capture)
        capture.resume_button.clicked.connect(self.model.resume_capture)
        capture.back_button.clicked.connect(lambda: self.stack.setCurrentIndex(0))
        results.browse_button.clicked.connect(self._browse_path)
        results.accept_button.clicked.connect(
            lambda: self.model.accept(results.path_edit.text()))
        results.reject_button.clicked.connect(self.model.reject)
        results.to_validation_button.clicked.connect(lambda: self.stack.setCurrentIndex(3))
        results.plots.currentChanged.connect(self._plots_page_changed)
        validation.back_button.clicked.connect(lambda: self.stack.setCurrentIndex(2))
        validation.validate_button.clicked.connect(
            lambda: self.model.start_validation(validation.sphere_spin.value()))

    def _connect_model(self) -> None:
        model = self.model
        model.state_changed.connect(on_gui_thread(self._show_state, self))
        model.message.connect(on_gui_thread(self._say, self))
        model.failed.connect(on_gui_thread(self._failed, self))
        model.grid_detected.connect(on_gui_thread(self._grid_detected, self))
        model.fitted.connect(on_gui_thread(self._fitted, self))
        model.saved.connect(on_gui_thread(self.calibration_saved.emit, self))
        model.validated.connect(on_gui_thread(self._validated, self))
        model.source_changed.connect(on_gui_thread(self._source_changed, self))
        model.progress.connect(on_gui_thread(self._progress, self))
        self.context.studio.streams.changed.connect(
            on_gui_thread(lambda *_: self._show_state(self.model.state), self))

    def _sync_settings(self) -> None:
        """Copy the target page's fields into the model (raises `WizardError` for bad text)."""
        page, settings = self.target_page, self.model.settings
        settings.target_kind = page.target_combo.currentText()
        settings.orientations_deg = parse_orientations(page.orientations_edit.text())
        exposure_ms = page.exposure_spin.value()
        settings.exposure_s = exposure_ms / 1000.0 if exposure_ms > 0 else None
        settings.sheets = page.sheets_spin.value()
        settings.auto_range = page.auto_range_check.isChecked()
        settings.first_sheet = page.first_sheet_spin.value()
        settings.last_sheet = page.last_sheet_spin.value()

    def _show_mode_settings(self) -> None:
        """Show the model's mode, its orientations and exposure on the target page."""
        page, settings = self.target_page, self.model.settings
        page.mode_combo.blockSignals(True)
        page.mode_combo.setCurrentText(settings.mode)
        page.mode_combo.blockSignals(False)
        page.orientations_edit.setText(",".join(f"{a:g}" for a in settings.orientations_deg))
        page.exposure_spin.setValue(1000.0 * (settings.exposure_s or 0.0))
        page.mode_label.setText(self.model.mode_text())

    # user actions ------------------------------------------------------------------------------
    def choose_mode(self, mode: str) -> None:
        """The scan mode chosen: the model takes its defaults (or refuses: the choice is
        undone), the page shows them."""
        self.model.choose_mode(mode)
        self._show_mode_settings()

    def mount_target(self) -> None:
        self.model.settings.target_kind = self.target_page.target_combo.currentText()
        self.model.mount_target()

    def start_capture(self):
        try:
            self._sync_settings()
        except WizardError as exc:
            self._say(str(exc), True)
            return None
        return self.model.start_capture()

    def _choose_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Calibration session")
        if folder:
            self.model.start_fit(folder, target=None)

    def _browse_path(self) -> None:
        edit = self.results_page.path_edit
        path, _ = QFileDialog.getSaveFileName(self, "Save calibration", edit.text(),
                                              "Calibration (*.npz)")
        if path:
            edit.setText(path if path.endswith(".npz") else path + ".npz")

    def stop_live_grid(self, then=None) -> None:
        self.model.stop_live_grid(then)

    @property
    def live_grid_running(self) -> bool:
        return self.model.live_running

    # showing the model ---------------------------------------------------------------------------
    def _show_step(self, index: int) -> None:
        names = ["Target", "Capture", "Results", "Validation"]
        self.steps_label.setText("  →  ".join(f"<b>{n}</b>" if i == index else n
                                              for i, n in enumerate(names)))

    def _show_state(self, state: CalibrationState) -> None:
        model, capture = self.model, self.capture_page
        page = PAGES[state]
        if state is CalibrationState.FITTING and self.stack.currentIndex() == 0:
            page = 0        # a saved session re-fitted from the target page: stay until done
        if state in (CalibrationState.SETUP, CalibrationState.RESULTS) and \
                self.stack.currentIndex() == 3 and model.validation is not None:
            page = 3                          # stay on the validation figures
        if state is not CalibrationState.SETUP or self.stack.currentIndex() != 1:
            self.stack.setCurrentIndex(page)
        busy = state in BUSY
        capture.capture_button.setEnabled(not busy)
        capture.cancel_button.setEnabled(state is CalibrationState.CAPTURING)
        capture.resume_button.setEnabled(model.can_resume)
        self.target_page.mount_button.setEnabled(not busy)
        self.target_page.mode_combo.setEnabled(not busy)
        if self.target_page.mode_combo.currentText() != model.settings.mode:   # a resumed one's
            self.target_page.mode_combo.blockSignals(True)
            self.target_page.mode_combo.setCurrentText(model.settings.mode)
            self.target_page.mode_combo.blockSignals(False)
        self.target_page.mode_label.setText(model.mode_text())     # a bench or the rig now
        self.target_page.refit_button.setEnabled(not busy)
        for button in (self.results_page.accept_button, self.results_page.reject_button,
                       self.results_page.to_validation_button):
            button.setEnabled(state in (CalibrationState.RESULTS, CalibrationState.SAVED))
        if model.fit is not None and model.fit.calibration.metadata.get("mode") == "volume":
            self.results_page.to_validation_button.setEnabled(False)
        self.validation_page.validate_button.setEnabled(
            model.fit is not None and not busy)
        if state is CalibrationState.INTERRUPTED:
            self.capture_stopped.emit(state.value)

    def _say(self, text: str, error: bool = False) -> None:
        colour = "#c00000" if error else "#006000"
        self.status.setText(f'<span style="color:{colour}">{html.escape(text)}</span>')

    def _failed(self, stage: str, text: str) -> None:
        self.context.notifier.error(text, source="calibration")
        if stage == "validation":
            self.validation_page.label.setText(
                f'<span style="color:#c00000">{html.escape(text)}</span>')
            self.validation_failed.emit(text)
        elif stage in ("capture", "fit"):
            self.fit_failed.emit(text)

    def _progress(self, fraction, text: str) -> None:
        # the plan's share first: the text may end in a percentage of its own (a device's)
        percent = "" if fraction is None else f"{100 * fraction:.0f} % · "
        self.capture_page.detection_label.setText(f"{percent}{text}")

    def _source_changed(self) -> None:
        self.capture_page.clear_overlay()
        self.capture_page.view.set_source(self.model.frame_source)

    def _grid_detected(self, detection, text: str) -> None:
        if detection.found:
            points = detection.points.reshape(-1, 2)
            self.capture_page.grid_item.setData(points[:, 0], points[:, 1])
        else:
            self.capture_page.grid_item.setData([], [])
        self.capture_page.detection_label.setText(text)
        self.grid_shown.emit(text)

    def _fitted(self, fit, report) -> None:
        from processing.calibration.compatibility import MODE_GEOMETRY
        from processing.calibration.scanner_fit import ray_residual_image
        from processing.calibration.session_fit import report_lines

        last = fit.orientations[-1]
        points = last.grid.points.reshape(-1, 2)
        capture = self.capture_page
        capture.grid_item.setData(points[:, 0], points[:, 1])
        curves = [c for c in last.curves.values() if len(c)]
        if curves:
            both = np.concatenate(curves)
            capture.curve_item.setData(both[:, 0], both[:, 1])
        seen = sorted({t for o in fit.orientations for t in o.curves})
        capture.detection_label.setText(
            "; ".join(f"{math.degrees(o.angle_rad):g}°: {o.grid.points.shape[0]}×"
                      f"{o.grid.points.shape[1]} grid, {len(o.curves)} sheet curves"
                      for o in fit.orientations) + f" — {len(seen)} sheets in the fit")
        results = self.results_page
        results.show_residuals(ray_residual_image(fit.calibration.rays))
        results.show_per_sheet(fit.calibration.sheets.per_sheet_rms_mm)
        mode = fit.calibration.metadata.get("mode", "surface")
        geometry = MODE_GEOMETRY.get(mode)
        results.setTitle(f"3 · Results: a {mode}-mode calibration"
                         + (f" ({geometry})" if geometry else ""))
        validation = results.to_validation_button
        validation.setToolTip("" if mode == "surface" else "the sphere validation is a surface "
                              "scan: check a volume calibration with a volume scan (Guided scan)")
        results.results_label.setText("<br>".join(report_lines(
            report, escape=html.escape, emphasis=lambda s: f"<b>{s}</b>", with_mode=False)))
        if results.plots.currentWidget() is results.volume_page:
            self.volume_view.show(fit.calibration)
        self.fit_done.emit()

    def _plots_page_changed(self, _index: int) -> None:
        results = self.results_page
        if results.plots.currentWidget() is results.volume_page and self.model.fit is not None:
            self.volume_view.show(self.model.fit.calibration)

    def show_3d(self) -> None:
        """Show the calibrated volume page (the view builds in the background)."""
        results = self.results_page
        results.plots.setCurrentWidget(results.volume_page)
        self._plots_page_changed(results.plots.currentIndex())

    def _validated(self, report: dict) -> None:
        residual = np.asarray(report.pop("residuals_mm", []), float)
        page = self.validation_page
        page.show_histogram(residual)
        page.label.setText(
            f"sphere radius <b>{report['radius_mm']:.4f} mm</b> (true "
            f"{report['true_radius_mm']:.4f} mm): error <b>{report['radius_error_mm']:+.4f} "
            f"mm</b>; RMS from the fitted sphere <b>{report['rms_mm']:.4f} mm</b> over "
            f"{report['inliers']} of {report['points']} points")
        self.stack.setCurrentIndex(3)
        self.validation_done.emit(report)

    def refresh_devices(self, role: str = "") -> None:
        super().refresh_devices(role)
        if hasattr(self, "target_page"):            # the base class asks before the body exists
            virtual = self.context.studio.virtual_rig is not None
            # a bench: the target is mounted by hand, the button only starts the live grid
            self.target_page.mount_button.setText("Mount target" if virtual else "Live grid")
            self.target_page.mode_label.setText(self.model.mode_text())

    # lifetime and settings -----------------------------------------------------------------------
    def closeEvent(self, event) -> None:  # noqa: N802 (Qt)
        self._overlay_timer.stop()
        self.model.stop_live_grid()
        self.volume_view.close()
        super().closeEvent(event)

    def save_settings(self, settings: QSettings) -> None:
        page = self.target_page
        settings.setValue("mode", page.mode_combo.currentText())
        settings.setValue("target", page.target_combo.currentText())
        settings.setValue("orientations", page.orientations_edit.text())
        settings.setValue("exposure_ms", page.exposure_spin.value())
        settings.setValue("sheets", page.sheets_spin.value())
        settings.setValue("first_sheet", page.first_sheet_spin.value())
        settings.setValue("last_sheet", page.last_sheet_spin.value())
        settings.setValue("calibration_path", self.results_page.path_edit.text())
        settings.setValue("auto_sheet_range", page.auto_range_check.isChecked())
        settings.setValue("sphere_mm", self.validation_page.sphere_spin.value())

    def restore_settings(self, settings: QSettings) -> None:
        page = self.target_page
        mode = settings.value("mode", "surface")
        self.choose_mode(mode if mode in SCAN_MODES else "surface")   # the mode's defaults …
        target = settings.value("target", "dots")
        if target in TARGET_KINDS:
            page.target_combo.setCurrentText(target)
        # … unless the user's own were saved
        page.orientations_edit.setText(str(settings.value("orientations",
                                                          page.orientations_edit.text())))
        try:
            page.exposure_spin.setValue(float(settings.value("exposure_ms",
                                                             page.exposure_spin.value())))
        except (TypeError, ValueError):
            pass                      # a hand-edited settings file: the mode's default stays
        page.sheets_spin.setValue(int(settings.value("sheets", 12)))
        page.first_sheet_spin.setValue(int(settings.value("first_sheet", 17)))
        page.last_sheet_spin.setValue(int(settings.value("last_sheet", 156)))
        self.results_page.path_edit.setText(str(settings.value("calibration_path",
                                                               str(DEFAULT_CALIBRATION))))
        page.auto_range_check.setChecked(str(settings.value("auto_sheet_range", True)).lower()
                                         in ("true", "1"))
        self.validation_page.sphere_spin.setValue(float(settings.value("sphere_mm", 40.0)))
        try:
            self._sync_settings()          # the model holds what the page shows
        except WizardError:
            pass                           # bad orientations are refused when capturing
