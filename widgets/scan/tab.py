"""Guided scan tab (issue 13): from the mounted object to the model on screen, step by step.

The workflow — settings, the calibration check, the one resumable scan session, the
reconstruction, reopening and export — is the Qt-free `devices.workflows.scan.ScanWorkflow`;
this tab lays out its steps (mode & object → orientations & sheets → calibration → scan →
reconstruction → result), reads its input widgets into the model's settings, forwards the
buttons and shows what the model announces. The model's state moves the step shown; a
GUI-rate timer redraws the current sweep's live space-time view. Errors also go to the
notification panel, one line each.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QSettings, QTimer
from PySide6.QtWidgets import (QButtonGroup, QFileDialog, QHBoxLayout, QPushButton,
                               QStackedWidget, QVBoxLayout, QWidget)

from devices.workflows.scan import ScanState, ScanWorkflow
from devices.workflows.scan_settings import parse_orientations
from devices.workflows.scan_results import ScanError
from widgets.common.jobs import on_gui_thread
from widgets.common.layout import wrapped
from widgets.common.settings_fields import restore_fields, save_fields
from widgets.common.workflow_tab import WorkflowTab
from widgets.scan.result_view import ResultPage
from widgets.scan.run_pages import ReconstructionPage, ScanPage, show_progress
from widgets.scan.setup_pages import CalibrationPage, ObjectPage, OrientationsPage
from widgets.spacetime.live_view import DISPLAY_INTERVAL_MS

STEPS = ("1. Mode and object", "2. Orientations and sheets", "3. Calibration", "4. Scan",
         "5. Reconstruction", "6. Result")
PAGE_OF_STATE = {ScanState.PREPARING: 3, ScanState.SCANNING: 3, ScanState.INTERRUPTED: 3,
                 ScanState.RECONSTRUCTING: 4, ScanState.RESULT: 5}


class ScanTab(WorkflowTab):
    key = "scan"
    title = "Guided scan"
    summary = ("Scan an object from mount to model: choose the mode and the object, the "
               "orientations and the calibration, scan, and see the merged mesh or the "
               "volume in 3D; export it, or open a recorded scan and reconstruct it again.")
    roles = ("camera", "sheet_projector", "turntable")
    seed_sections = "seed §3.4–3.7"
    body_expands = True

    def build_body(self) -> QWidget:
        context = self.context
        self.model = ScanWorkflow(context.studio, context.jobs,
                                  sessions_root=context.sessions_folder)
        self.object_page, self.orientations_page = ObjectPage(), OrientationsPage()
        self.calibration_page, self.scan_page = CalibrationPage(), ScanPage()
        self.reconstruction_page, self.result_page = ReconstructionPage(), ResultPage(
            context.jobs)
        self.steps = QButtonGroup(self)           # the steps, one checkable button each
        steps_column = QVBoxLayout()
        for index, text in enumerate(STEPS):
            button = QPushButton(text)
            button.setCheckable(True)
            button.setStyleSheet("text-align: left; padding: 4px 8px")
            self.steps.addButton(button, index)
            steps_column.addWidget(button)
        steps_column.addStretch(1)
        self.stack = QStackedWidget()
        for page in (self.object_page, self.orientations_page, self.calibration_page,
                     self.scan_page, self.reconstruction_page, self.result_page):
            self.stack.addWidget(page)
        self.back_button, self.next_button = QPushButton("← Back"), QPushButton("Next →")
        self.open_button = QPushButton("Open scan…")
        self.session_label = wrapped("no scan session yet")
        self.status_label = wrapped()
        nav = QHBoxLayout()
        nav.addWidget(self.open_button)
        nav.addWidget(self.session_label, 1)
        nav.addWidget(self.back_button)
        nav.addWidget(self.next_button)
        right = QVBoxLayout()
        right.addWidget(self.stack, 1)
        right.addWidget(self.status_label)
        right.addLayout(nav)
        body = QWidget()
        layout = QHBoxLayout(body)
        layout.addLayout(steps_column)
        layout.addLayout(right, 1)
        self.refresh_timer = QTimer(self)
        self.refresh_timer.setInterval(DISPLAY_INTERVAL_MS)
        self.refresh_timer.timeout.connect(self._refresh_sweep)
        self._connect()
        self.go_to(0)
        self._show_state()
        self.reconstruction_page.show_mode(self.model.settings.mode)
        self.object_page.set_virtual_rig(context.studio.virtual_rig is not None)
        self._show_calibration(*self.model.calibration_summary())
        return body

    def _connect(self) -> None:
        model, pages = self.model, self
        self.steps.idClicked.connect(self.go_to)
        self.back_button.clicked.connect(lambda: self.go_to(self.stack.currentIndex() - 1))
        self.next_button.clicked.connect(lambda: self.go_to(self.stack.currentIndex() + 1))
        self.open_button.clicked.connect(lambda: self.open_scan(self._ask_session()))
        self.object_page.mode_combo.currentTextChanged.connect(lambda _m: self.apply_settings())
        self.object_page.mode_combo.currentTextChanged.connect(
            self.reconstruction_page.show_mode)
        self.orientations_page.sheets_spin.valueChanged.connect(lambda _n: self.apply_settings())
        self.calibration_page.choose_button.clicked.connect(
            lambda: self.choose_calibration(self.calibration_page.ask_calibration()))
        scan = self.scan_page
        scan.start_button.clicked.connect(self.start_scan)
        scan.stop_button.clicked.connect(model.stop_scan)
        scan.resume_button.clicked.connect(model.resume_scan)
        recon = self.reconstruction_page
        recon.cancel_button.clicked.connect(model.cancel_reconstruction)
        recon.again_button.clicked.connect(self.reconstruct_again)
        recon.load_volume_button.clicked.connect(
            lambda: self.load_volume_params(recon.ask_volume_params(False)))
        recon.save_volume_button.clicked.connect(
            lambda: self.save_volume_params(recon.ask_volume_params(True)))
        result = pages.result_page
        result.export_mesh_button.clicked.connect(lambda: self.export(result.ask_export(False)))
        result.export_volume_button.clicked.connect(lambda: self.export(result.ask_export(True)))
        for signal, slot in ((model.state_changed, self._show_state),
                             (model.message, self._show_message),
                             (model.progress, self._show_progress),
                             (model.calibration_status, self._show_calibration),
                             (model.result_ready, self._show_result),
                             (model.session_changed, self._show_session),
                             (model.settings_changed, self._show_settings)):
            signal.connect(on_gui_thread(slot, owner=self))

    # intents -----------------------------------------------------------------------------------
    def go_to(self, index: int) -> None:
        index = max(0, min(index, self.stack.count() - 1))
        if self.stack.currentIndex() <= 2:
            self.apply_settings()
        self.stack.setCurrentIndex(index)
        self.steps.button(index).setChecked(True)
        self.back_button.setEnabled(index > 0)
        self.next_button.setEnabled(index < self.stack.count() - 1)

    def apply_settings(self) -> bool:
        """Read the input pages into the model's settings; False (with why) when refused."""
        if self.model.busy:
            return False
        obj, orient, recon = self.object_page, self.orientations_page, self.reconstruction_page
        try:
            orientations = parse_orientations(orient.orientations_edit.text())
        except ScanError as exc:
            self._show_message(str(exc), True)
            return False
        changes = dict(mode=obj.mode_combo.currentText(), orientations_deg=orientations,
                       sheets=orient.sheets_spin.value(), voxel_mm=recon.voxel_spin.value(),
                       params=recon.params_panel.params(), icp=recon.icp_check.isChecked(),
                       use_dask=recon.dask_check.isChecked())
        if self.context.studio.virtual_rig is not None:
            changes.update(object=obj.object_spec(), size_mm=obj.size_spin.value())
        if changes["mode"] == "volume" and len(orientations) > 1:
            changes["orientations_deg"] = orientations[:1]     # one sweep through the side
        return self.model.update_settings(**changes)

    def choose_calibration(self, path):
        return None if not path else self.model.choose_calibration(path)

    def start_scan(self) -> bool:
        return self.apply_settings() and self.model.start_scan()

    def reconstruct_again(self) -> bool:
        recon = self.reconstruction_page
        return self.model.reconstruct(params=recon.params_panel.params(),
                                      icp=recon.icp_check.isChecked(),
                                      voxel_mm=recon.voxel_spin.value(),
                                      use_dask=recon.dask_check.isChecked())

    def load_volume_params(self, path) -> bool:
        return bool(path) and self.model.load_volume_params(path)

    def save_volume_params(self, path) -> bool:
        return bool(path) and self.model.save_volume_params(path)

    def open_scan(self, folder) -> None:
        if folder:
            self.model.open_scan(folder)

    def export(self, path) -> None:
        if path:
            self.model.export(path)

    def _ask_session(self) -> str | None:
        return QFileDialog.getExistingDirectory(self, "Open scan session", "") or None

    # what the model announces ------------------------------------------------------------------
    def _show_state(self, _state=None) -> None:
        state, model = self.model.state, self.model
        scan, recon = self.scan_page, self.reconstruction_page
        busy = model.busy
        scan.start_button.setEnabled(not busy)
        scan.stop_button.setEnabled(state is ScanState.SCANNING)
        scan.resume_button.setEnabled(model.can_resume and not busy)
        recon.cancel_button.setEnabled(state is ScanState.RECONSTRUCTING)
        recon.again_button.setEnabled(not busy and model.session is not None)
        self.open_button.setEnabled(not busy)
        for page in (self.object_page, self.orientations_page, self.calibration_page):
            page.setEnabled(not busy)
        if state is ScanState.SCANNING:
            self.refresh_timer.start()
        else:
            self.refresh_timer.stop()
            self._refresh_sweep()
        if state in PAGE_OF_STATE and state is not ScanState.INTERRUPTED:
            self.go_to(PAGE_OF_STATE[state])
        if state is ScanState.RECONSTRUCTING:
            show_progress(recon.progress_bar, recon.status_label, None, "reconstructing …")

    def _show_message(self, text: str, is_error: bool) -> None:
        self.status_label.setText(text)
        state = self.model.state
        if state in (ScanState.RECONSTRUCTING, ScanState.RESULT) or "reconstruct" in text:
            self.reconstruction_page.status_label.setText(text)
        elif state in (ScanState.SCANNING, ScanState.INTERRUPTED, ScanState.PREPARING):
            self.scan_page.status_label.setText(text)
        if is_error:
            self.context.notifier.error(text, source=self.title)

    def _show_progress(self, fraction, text: str) -> None:
        if self.model.state is ScanState.RECONSTRUCTING:
            page = self.reconstruction_page
        else:
            page = self.scan_page
        show_progress(page.progress_bar, page.status_label, fraction, text)

    def _show_calibration(self, text: str, usable: bool) -> None:
        current = self.context.studio.calibration
        self.calibration_page.path_edit.setText(str(current.path) if current else "")
        self.calibration_page.show_check(text, usable)

    def _show_result(self, result) -> None:
        show_progress(self.reconstruction_page.progress_bar,
                      self.reconstruction_page.status_label, 1.0, result.summary())
        self.result_page.show_result(result)
        self.go_to(5)

    def _show_session(self, path) -> None:
        self.session_label.setText(f"session: {path}" if path else "no scan session yet")

    def _show_settings(self, settings) -> None:
        """A reopened or resumed scan's settings shown in the input pages."""
        obj, orient = self.object_page, self.orientations_page
        for widget in (obj.mode_combo, orient.orientations_edit, orient.sheets_spin):
            widget.blockSignals(True)
        obj.mode_combo.setCurrentText(settings.mode)
        orient.orientations_edit.setText(", ".join(f"{a:g}" for a in settings.orientations_deg))
        orient.sheets_spin.setValue(settings.sheets)
        for widget in (obj.mode_combo, orient.orientations_edit, orient.sheets_spin):
            widget.blockSignals(False)
        self.reconstruction_page.volume_params_edit.setText(settings.volume_params_path)
        self.reconstruction_page.show_mode(settings.mode)
        count = len(settings.orientations_deg)
        orient.summary.setText(f"{count} orientation(s) × {settings.sheets} sheets = "
                               f"{count * settings.sheets} frames, recorded as one session")

    def _refresh_sweep(self) -> None:
        self.scan_page.refresh(self.model.sweep_view, len(self.model.settings.orientations_deg))

    def refresh_devices(self, role: str = "") -> None:
        super().refresh_devices(role)
        if hasattr(self, "object_page"):
            self.object_page.set_virtual_rig(self.context.studio.virtual_rig is not None)
            self._show_calibration(*self.model.calibration_summary())

    # lifetime and settings ---------------------------------------------------------------------
    def _fields(self) -> dict[str, QWidget]:
        obj, orient, recon = self.object_page, self.orientations_page, self.reconstruction_page
        return {"mode": obj.mode_combo, "object": obj.object_combo, "mesh": obj.mesh_path,
                "size_mm": obj.size_spin, "orientations": orient.orientations_edit,
                "sheets": orient.sheets_spin, "voxel_mm": recon.voxel_spin,
                "icp": recon.icp_check, "use_dask": recon.dask_check,
                "volume_params": recon.volume_params_edit}

    def save_settings(self, settings: QSettings) -> None:
        save_fields(settings, self._fields())
        self.reconstruction_page.params_panel.save_settings(settings)
        current = self.context.studio.calibration
        settings.setValue("calibration", str(current.path) if current else "")

    def restore_settings(self, settings: QSettings) -> None:
        restore_fields(settings, self._fields())
        self.reconstruction_page.params_panel.restore_settings(settings)
        volume_params = str(settings.value("volume_params", "") or "")
        self.reconstruction_page.volume_params_edit.setText("")   # shown once loaded
        self.apply_settings()
        self.reconstruction_page.show_mode(self.model.settings.mode)
        if volume_params and Path(volume_params).is_file():
            self.model.load_volume_params(volume_params)
        elif volume_params:
            self._show_message(f"volume parameters {volume_params} not found: the seed's "
                               "parameters are used", False)
        path = settings.value("calibration", "")
        if path and Path(path).is_file() and self.context.studio.calibration is None:
            self.choose_calibration(path)

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt)
        self.model.close()
        self.refresh_timer.stop()
        self.result_page.close_view()
        super().closeEvent(event)
