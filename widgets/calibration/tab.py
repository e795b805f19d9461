"""Scanner calibration tab (seed §3.4.1–3.4.3): a guided wizard.

Target → capture (a `calibration_captures` plan: the turntable turns to each orientation,
the target is captured under room light, the laser sweeps the calibration sheets) → fit
(a background task running the same code as ``ltstudio calibrate scanner`` on the saved
session) → results (ray residual image, residual per sheet, calibrated volume in 3D) →
Accept (save the ``.npz``) or Reject (back to capture). Every step checks its own result and
says what was wrong and what to do. The 3D view is created only when asked for.
"""
from __future__ import annotations

import math
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtWidgets import (QComboBox, QFileDialog, QFormLayout, QGroupBox, QHBoxLayout,
                               QLabel, QLineEdit, QPushButton, QScrollArea, QSpinBox,
                               QStackedWidget,
                               QVBoxLayout, QWidget)

from devices.plans.library import dry_run, make_plan
from processing.calibration.calibration_file import save_calibration
from processing.calibration.errors import CalibrationError
from processing.calibration.scanner import detect_target_grid, ray_residual_image
from processing.calibration.scanner_session import fit_captures, fit_report, load_session_captures
from processing.calibration.targets import definition_from_rig_target, load_target
from processing.io.session import SessionWriter
from processing.rig.target import CalibrationTarget
from widgets.common.plan_task import PlanTask, submit_plan
from widgets.common.workflow_tab import WorkflowTab
from widgets.spacetime.live_view import LiveImageView

TARGET_KINDS = ("dots", "chessboard")
BUILTIN_FOR_KIND = {"dots": "dots-10mm", "chessboard": "chessboard-11x6-25mm"}
ANGLE_TOLERANCE_DEG = 0.2
DEFAULT_CALIBRATION = Path.home() / "ltstudio-calibration.npz"


def fit_session_folder(folder: str, target, expected_resolution: tuple[int, int] | None):
    """Worker: the fit of ``ltstudio calibrate scanner`` on a session; returns fit, report."""
    captures = load_session_captures(folder)
    if expected_resolution is not None and captures.resolution != tuple(expected_resolution):
        width, height = captures.resolution
        raise CalibrationError(f"the session's frames are {width}×{height} but the camera is "
                               f"{expected_resolution[0]}×{expected_resolution[1]}: mismatched "
                               "resolution; capture again with this camera")
    fit = fit_captures(captures, target=target, source=folder)
    return fit, fit_report(fit, captures)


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

    def build_body(self) -> QWidget:
        self._plan: PlanTask | None = None
        self._fit = None
        self._report: dict[str, Any] | None = None
        self._session: str | None = None
        self._target = None
        self._detecting = False
        self._last_detected = -1
        self.view3d = None
        body = QWidget()
        self.steps_label = QLabel()
        self.stack = QStackedWidget()
        self.stack.addWidget(self._target_page())
        self.stack.addWidget(self._capture_page())
        self.stack.addWidget(self._results_page())
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.status.setTextFormat(Qt.RichText)
        layout = QVBoxLayout(body)
        layout.addWidget(self.steps_label)
        scroll = QScrollArea()          # the wizard never forces the window taller
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QScrollArea.NoFrame)
        scroll.setWidget(self.stack)
        layout.addWidget(scroll, 1)
        layout.addWidget(self.status)
        self.stack.currentChanged.connect(self._show_step)
        self._show_step(0)
        self._overlay_timer = QTimer(self)
        self._overlay_timer.setInterval(200)
        self._overlay_timer.timeout.connect(self._detect_latest)
        return body

    # pages -----------------------------------------------------------------------------------
    def _target_page(self) -> QWidget:
        page = QGroupBox("1 · Target")
        self.target_combo = QComboBox()
        self.target_combo.addItems(TARGET_KINDS)
        self.orientations_edit = QLineEdit("0,180")
        self.sheets_spin = QSpinBox()
        self.sheets_spin.setRange(4, 256)
        self.sheets_spin.setValue(12)
        self.first_sheet_spin = QSpinBox()
        self.first_sheet_spin.setRange(0, 4095)
        self.first_sheet_spin.setValue(17)
        self.last_sheet_spin = QSpinBox()
        self.last_sheet_spin.setRange(0, 4095)
        self.last_sheet_spin.setValue(156)
        self.mount_button = QPushButton("Mount target")
        self.mount_button.clicked.connect(self.mount_target)
        self.to_capture_button = QPushButton("Next: capture →")
        self.to_capture_button.clicked.connect(lambda: self.stack.setCurrentIndex(1))
        self.refit_button = QPushButton("Re-fit a saved session…")
        self.refit_button.clicked.connect(self._choose_session)
        help_text = QLabel("Stand the target on the turntable, centred, its printed face "
                           "towards the camera. On the virtual rig, <i>Mount target</i> puts it "
                           "there. The sheets are spread over the range that crosses the "
                           "target (check its result after the capture).")
        help_text.setWordWrap(True)
        form = QFormLayout(page)
        form.addRow(help_text)
        form.addRow("Target:", self.target_combo)
        form.addRow("Orientations (°):", self.orientations_edit)
        form.addRow("Sheets:", self.sheets_spin)
        sheets_range = QHBoxLayout()
        sheets_range.addWidget(self.first_sheet_spin)
        sheets_range.addWidget(QLabel("…"))
        sheets_range.addWidget(self.last_sheet_spin)
        form.addRow("Sheet range:", sheets_range)
        buttons = QHBoxLayout()
        buttons.addWidget(self.mount_button)
        buttons.addWidget(self.to_capture_button)
        buttons.addWidget(self.refit_button)
        form.addRow(buttons)
        return page

    def _capture_page(self) -> QWidget:
        page = QGroupBox("2 · Capture: the turntable turns, the laser sweeps, by themselves")
        self.view = LiveImageView()
        self.view.setMinimumSize(200, 150)
        plot = self.view._plot
        self.grid_item = pg.ScatterPlotItem(size=9, pen=pg.mkPen("#00e000", width=2),
                                            brush=None, symbol="o")
        self.curve_item = pg.ScatterPlotItem(size=2, pen=None, brush=pg.mkBrush("#ff3030"))
        plot.addItem(self.grid_item)
        plot.addItem(self.curve_item)
        self.capture_button = QPushButton("Capture")
        self.capture_button.clicked.connect(self.start_capture)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel_capture)
        self.back_button = QPushButton("← Target")
        self.back_button.clicked.connect(lambda: self.stack.setCurrentIndex(0))
        self.detection_label = QLabel("")
        self.detection_label.setWordWrap(True)
        buttons = QHBoxLayout()
        buttons.addWidget(self.back_button)
        buttons.addWidget(self.capture_button)
        buttons.addWidget(self.cancel_button)
        buttons.addStretch(1)
        layout = QVBoxLayout(page)
        layout.addWidget(self.view, 1)
        layout.addWidget(self.detection_label)
        layout.addLayout(buttons)
        return page

    def _results_page(self) -> QWidget:
        page = QGroupBox("3 · Results")
        self.residual_plot = pg.PlotWidget(title="per-pixel ray residual (mm)")
        self.residual_plot.setAspectLocked(True)
        self.residual_plot.invertY(True)
        self.residual_image = pg.ImageItem(axisOrder="row-major")
        self.residual_plot.addItem(self.residual_image)
        self.sheet_plot = pg.PlotWidget(title="sheet residual RMS per sheet (mm)")
        self.sheet_plot.setLabel("bottom", "sheet index t")
        self.results_label = QLabel("")
        self.results_label.setWordWrap(True)
        self.results_label.setTextFormat(Qt.RichText)
        self.view3d_box = QVBoxLayout()
        self.show3d_button = QPushButton("Show calibrated volume in 3D")
        self.show3d_button.clicked.connect(self.show_3d)
        self.view3d_box.addWidget(self.show3d_button)
        self.path_edit = QLineEdit(str(DEFAULT_CALIBRATION))
        browse = QPushButton("…")
        browse.clicked.connect(self._browse_path)
        self.accept_button = QPushButton("Accept and save")
        self.accept_button.clicked.connect(self.accept_calibration)
        self.reject_button = QPushButton("Reject")
        self.reject_button.clicked.connect(self.reject_calibration)
        plots = QHBoxLayout()
        plots.addWidget(self.residual_plot, 1)
        plots.addWidget(self.sheet_plot, 1)
        plots.addLayout(self.view3d_box, 1)
        save = QHBoxLayout()
        save.addWidget(QLabel("Save to:"))
        save.addWidget(self.path_edit, 1)
        save.addWidget(browse)
        save.addWidget(self.accept_button)
        save.addWidget(self.reject_button)
        layout = QVBoxLayout(page)
        layout.addLayout(plots, 1)
        layout.addWidget(self.results_label)
        layout.addLayout(save)
        return page

    def _show_step(self, index: int) -> None:
        names = ["Target", "Capture", "Results"]
        self.steps_label.setText("  →  ".join(f"<b>{n}</b>" if i == index else n
                                              for i, n in enumerate(names)))

    def _say(self, text: str, *, error: bool = False) -> None:
        colour = "#c00000" if error else "#006000"
        self.status.setText(f'<span style="color:{colour}">{text}</span>')

    # devices ---------------------------------------------------------------------------------
    def _device(self, role: str):
        manager = self.context.devices.manager
        return manager.device(role) if manager.available(role) else None

    def _rig_scene(self):
        camera = self._device("camera")
        return getattr(camera, "scene", None) if hasattr(camera, "set_frame_seed") else None

    def _target_definition(self):
        kind = self.target_combo.currentText()
        if self._rig_scene() is not None:
            return definition_from_rig_target(CalibrationTarget(kind=kind).to_json())
        return load_target(BUILTIN_FOR_KIND[kind])

    def _angles(self) -> list[float]:
        try:
            values = [float(v) for v in self.orientations_edit.text().split(",") if v.strip()]
        except ValueError:
            raise CalibrationError(f"orientations {self.orientations_edit.text()!r}: expected "
                                   "degrees separated by commas, e.g. 0,180") from None
        if len(values) < 2:
            raise CalibrationError("give at least two orientations, e.g. 0,180: viewing rays "
                                   "need the target at two depths")
        return [math.radians(v) for v in values]

    # step 1: mount ---------------------------------------------------------------------------
    def mount_target(self) -> None:
        scene = self._rig_scene()
        if scene is None:
            self._say("Mount the target by hand (the camera is not the virtual rig's), then "
                      "go to Capture.")
            return
        kind = self.target_combo.currentText()

        def mount():
            setup = replace(scene.setup(), target=CalibrationTarget(kind=kind))
            scene.configure(setup)
            return kind

        self.context.tasks.submit(mount, name=f"Mount {kind} target",
                                  on_return=lambda k: self._say(f"{k} target mounted on the "
                                                                "turntable; next: capture"))

    # step 2: capture -------------------------------------------------------------------------
    def start_capture(self) -> PlanTask | None:
        """Run the calibration plan into a new session; the fit follows by itself."""
        if self._plan is not None:
            return self._plan
        projector = self._device("sheet_projector")
        camera = self._device("camera")
        if projector is None or camera is None or self._device("turntable") is None:
            self._say("connect the camera, sheet projector and turntable first", error=True)
            return None
        try:
            angles = self._angles()
            target = self._target_definition()
        except CalibrationError as exc:
            self._say(str(exc), error=True)
            return None
        count = int(projector.sheet_count)
        first, last = self.first_sheet_spin.value(), min(self.last_sheet_spin.value(), count - 1)
        params = {"sheets": self.sheets_spin.value(), "sheet_count": count,
                  "angles_rad": angles, "first_sheet": first, "last_sheet": last}
        spec = {"name": "calibration_captures", "params": params}
        try:
            steps = list(make_plan(spec))
        except ValueError as exc:
            self._say(f"cannot plan the capture: {exc}", error=True)
            return None
        folder = Path(tempfile.mkdtemp(prefix="ltstudio-calibration-"))
        profile = {role: config.to_json() for role, config in
                   self.context.devices.profile.roles.items()}
        writer = SessionWriter.create(folder, profile=profile,
                                      plan={**spec, "target": target.to_json()},
                                      capacity=dry_run(steps).captures)
        scene = self._rig_scene()
        if scene is not None:
            writer.update_attributes({"ground_truth": self._ground_truth(scene, camera,
                                                                         projector, angles)})
        self._target, self._session = target, str(folder)
        self._angles_requested = angles
        plan = submit_plan(self.context, steps, name="Calibration captures", writer=writer,
                           start=False)
        plan.task.finished.connect(self._capture_finished)
        self._plan = plan
        self._last_detected = -1
        self.grid_item.setData([], [])
        self.curve_item.setData([], [])
        self.view.set_source(plan.latest_frame)
        self._overlay_timer.start()
        self.capture_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self._say(f"capturing into {folder}")
        plan.task.start()
        return plan

    @staticmethod
    def _ground_truth(scene, camera, projector, angles) -> dict[str, Any]:
        from processing.rig.ground_truth import ground_truth_attributes

        height, width = camera.sensor_shape
        first = projector.sheet_to_angle_rad(0)
        last = projector.sheet_to_angle_rad(projector.sheet_count - 1)
        return ground_truth_attributes(scene.setup(), width, height, angles_rad=angles,
                                       sheet_count=projector.sheet_count,
                                       galvo_range_rad=(first, last))

    def cancel_capture(self) -> None:
        if self._plan is not None:
            self._plan.task.cancel()

    def _detect_latest(self) -> None:
        """Timer: find the grid on the newest target frame (laser off) in the background."""
        if self._plan is None or self._detecting or self._target is None:
            return
        index, frame = self._plan.latest_frame.get()
        if frame is None or index == self._last_detected:
            return
        extra = getattr(frame.meta, "extra", None) or {}
        if extra.get("laser_on", False):
            return
        self._last_detected, self._detecting = index, True
        bit_depth = extra.get("bit_depth")
        full_scale = float(2 ** int(bit_depth) - 1) if bit_depth else None
        image, target = np.asarray(frame.image), self._target

        def detect():
            return detect_target_grid(image, target, full_scale=full_scale)

        self.context.tasks.submit(detect, name="Detect target grid",
                                  on_return=self._grid_detected, report_errors=False)

    def _grid_detected(self, detection) -> None:
        self._detecting = False
        if detection.found:
            points = detection.points.reshape(-1, 2)
            self.grid_item.setData(points[:, 0], points[:, 1])
            self.detection_label.setText(f"grid found: {len(points)} points")
        else:
            self.grid_item.setData([], [])
            self.detection_label.setText(f"grid not found: {detection.reason}")

    def _capture_finished(self, *_args) -> None:
        plan, self._plan = self._plan, None
        self._overlay_timer.stop()
        self.capture_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        if plan is None:
            return
        if plan.task.state != "done":
            self._say(f"capture {plan.task.state}: frames so far are kept in {self._session}; "
                      "press Capture to start again", error=True)
            return
        problem = self._check_angles()
        if problem:
            self._say(problem, error=True)
            return
        self.start_fit(self._session)

    def _check_angles(self) -> str:
        from processing.io.session import open_session

        reader = open_session(self._session)
        reached = {}
        for record in reader.frame_records:
            meta = record.get("metadata") or {}
            extra = meta.get("camera_extra") or {}
            if "turntable_angle_rad" in extra:
                reached.setdefault(int(meta.get("angle_index", 0)), extra["turntable_angle_rad"])
        for index, wanted in enumerate(self._angles_requested):
            got = reached.get(index)
            if got is not None and abs(math.degrees(got - wanted)) > ANGLE_TOLERANCE_DEG:
                return (f"the turntable did not reach {math.degrees(wanted):g}° (it was at "
                        f"{math.degrees(got):.2f}°): check that it is homed and free to turn, "
                        "then capture again")
        return ""

    # step 3: fit -----------------------------------------------------------------------------
    def start_fit(self, folder: str):
        camera = self._device("camera")
        expected = None
        if camera is not None and hasattr(camera, "sensor_shape"):
            height, width = camera.sensor_shape
            expected = (width, height)
        target = self._target
        self._say(f"fitting rays and sheets from {folder} …")
        task = self.context.tasks.submit(fit_session_folder, folder, target, expected,
                                         name="Fit scanner calibration", start=False,
                                         report_errors=False)
        task.returned.connect(self._fit_returned)
        task.errored.connect(self._fit_errored)
        self._session = folder
        task.start()
        return task

    def _choose_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Calibration session")
        if folder:
            self._target = None
            self.start_fit(folder)

    def _fit_errored(self, exc: BaseException, _traceback: str) -> None:
        text = str(exc) if isinstance(exc, CalibrationError) else f"fit failed: {exc!r}"
        self._say(text, error=True)
        self.fit_failed.emit(text)

    def _fit_returned(self, result) -> None:
        fit, report = result
        self._fit, self._report = fit, report
        self._draw_detections(fit)
        self._draw_results(fit, report)
        self.stack.setCurrentIndex(2)
        warnings = "; ".join(report["warnings"][:2])
        self._say("fit done: check the results, then accept or reject"
                  + (f" (notes: {warnings})" if warnings else ""))
        self.fit_done.emit()

    def _draw_detections(self, fit) -> None:
        last = fit.orientations[-1]
        points = last.grid.points.reshape(-1, 2)
        self.grid_item.setData(points[:, 0], points[:, 1])
        curves = [c for c in last.curves.values() if len(c)]
        if curves:
            both = np.concatenate(curves)
            self.curve_item.setData(both[:, 0], both[:, 1])
        seen = sorted({t for o in fit.orientations for t in o.curves})
        self.detection_label.setText(
            "; ".join(f"{math.degrees(o.angle_rad):g}°: {o.grid.points.shape[0]}×"
                      f"{o.grid.points.shape[1]} grid, {len(o.curves)} sheet curves"
                      for o in fit.orientations) + f" — {len(seen)} sheets in the fit")

    def _draw_results(self, fit, report) -> None:
        residual = ray_residual_image(fit.calibration.rays)
        shown = np.nan_to_num(residual, nan=-1.0)
        top = float(np.nanmax(residual)) if np.isfinite(residual).any() else 0.0
        self.residual_image.setImage(shown, autoLevels=False, levels=(-1e-6, max(top, 1e-3)))
        self.residual_image.setColorMap(pg.colormap.get("viridis"))
        self.sheet_plot.clear()
        per_sheet = fit.calibration.sheets.per_sheet_rms_mm
        if per_sheet:
            t = np.array(sorted(per_sheet))
            values = np.array([per_sheet[k] for k in t])
            width = 0.6 * (np.min(np.diff(t)) if len(t) > 1 else 1.0)
            self.sheet_plot.addItem(pg.BarGraphItem(x=t, height=values, width=width,
                                                    brush="#4080ff"))
        lines = [f"pixels calibrated: <b>{report['pixels_calibrated']}</b>; ray line-fit RMS "
                 f"{report['ray_rms_mm']:.4f} mm"
                 + (" (0 with two orientations)" if len(fit.orientations) == 2 else ""),
                 f"sheet model <b>{report['model']}</b>, RMS {report['sheet_rms_mm']:.4f} mm over "
                 f"{report['sheets']} sheets — {report['model_reason']}"]
        truth = report.get("ground_truth")
        if truth:
            lines.append(f"ground truth: ray error <b>{truth['ray_error_mm']:.4f} mm</b>, "
                         f"triangulation error <b>{truth['triangulation_error_mm']:.4f} mm</b>")
            base = truth.get("baseline")
            if base:
                lines.append(f"baseline (pinhole + planar sheets): ray error "
                             f"{base['ray_error_mm']:.4f} mm, triangulation error "
                             f"{base['triangulation_error_mm']:.4f} mm")
        self.results_label.setText("<br>".join(lines))
        if self.view3d is not None:
            self._fill_3d()

    # 3D view (created on demand) ---------------------------------------------------------------
    def show_3d(self) -> None:
        if self.view3d is None:
            from pyvistaqt import QtInteractor

            self.view3d = QtInteractor(auto_update=False)
            self.view3d.setMinimumSize(200, 150)
            self.view3d_box.addWidget(self.view3d, 1)
            self.show3d_button.setVisible(False)
        self._fill_3d()

    def _fill_3d(self) -> None:
        import pyvista as pv

        view = self.view3d
        view.clear()
        view.set_background("#202020")
        if self._fit is None:
            view.render()
            return
        calibration = self._fit.calibration
        low, high = np.asarray(calibration.volume_bounds_mm)
        view.add_mesh(pv.Box(bounds=(low[0], high[0], low[1], high[1], low[2], high[2])),
                      style="wireframe", color="white")
        rays = calibration.rays
        vv, uu = np.nonzero(rays.calibrated)
        pick = np.linspace(0, len(vv) - 1, min(60, len(vv))).astype(int)
        if len(pick):
            o = rays.origin[vv[pick], uu[pick]]
            d = rays.direction[vv[pick], uu[pick]]
            s0 = (low[2] - o[:, 2]) / d[:, 2]
            s1 = (high[2] - o[:, 2]) / d[:, 2]
            starts, ends = o + s0[:, None] * d, o + s1[:, None] * d
            lines = np.empty((2 * len(pick), 3))
            lines[0::2], lines[1::2] = starts, ends
            view.add_lines(lines, color="#ffd040", width=1)
        sheets = calibration.sheets
        used = sorted(sheets.per_sheet_rms_mm)
        x, y = np.meshgrid(np.linspace(low[0], high[0], 20), np.linspace(low[1], high[1], 12))
        for t in used[::max(1, len(used) // 6)]:
            z = sheets.evaluate(x, y, np.full_like(x, t))
            grid = pv.StructuredGrid(x, y, z)
            view.add_mesh(grid.clip_box(bounds=(low[0], high[0], low[1], high[1], low[2],
                                                high[2]), invert=False),
                          color="#40a0ff", opacity=0.5)
        view.reset_camera()
        view.render()

    # accept / reject -----------------------------------------------------------------------------
    def _browse_path(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save calibration", self.path_edit.text(),
                                              "Calibration (*.npz)")
        if path:
            self.path_edit.setText(path if path.endswith(".npz") else path + ".npz")

    def accept_calibration(self):
        if self._fit is None:
            self._say("nothing to save: fit a calibration first", error=True)
            return None
        path = self.path_edit.text().strip()
        if not path.endswith(".npz"):
            self._say("the calibration file must end in .npz", error=True)
            return None
        calibration = self._fit.calibration
        task = self.context.tasks.submit(save_calibration, path, calibration,
                                         name="Save calibration", start=False)
        task.returned.connect(lambda written: (self._say(f"calibration saved to {written}"),
                                               self.calibration_saved.emit(str(written))))
        task.errored.connect(lambda exc, _tb: self._say(f"not saved: {exc}", error=True))
        task.start()
        return task

    def reject_calibration(self) -> None:
        self._fit = self._report = None
        self.stack.setCurrentIndex(1)
        self._say("calibration rejected: capture again (check the target and the sheet range)")

    # lifetime and settings -----------------------------------------------------------------------
    def closeEvent(self, event) -> None:  # noqa: N802 (Qt)
        if self.view3d is not None:
            self.view3d.close()
        super().closeEvent(event)

    def save_settings(self, settings: QSettings) -> None:
        settings.setValue("target", self.target_combo.currentText())
        settings.setValue("orientations", self.orientations_edit.text())
        settings.setValue("sheets", self.sheets_spin.value())
        settings.setValue("first_sheet", self.first_sheet_spin.value())
        settings.setValue("last_sheet", self.last_sheet_spin.value())
        settings.setValue("calibration_path", self.path_edit.text())

    def restore_settings(self, settings: QSettings) -> None:
        target = settings.value("target", "dots")
        if target in TARGET_KINDS:
            self.target_combo.setCurrentText(target)
        self.orientations_edit.setText(str(settings.value("orientations", "0,180")))
        self.sheets_spin.setValue(int(settings.value("sheets", 12)))
        self.first_sheet_spin.setValue(int(settings.value("first_sheet", 17)))
        self.last_sheet_spin.setValue(int(settings.value("last_sheet", 156)))
        self.path_edit.setText(str(settings.value("calibration_path", str(DEFAULT_CALIBRATION))))
