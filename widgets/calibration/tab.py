"""Scanner calibration tab (seed §3.4.1–3.4.3): a guided wizard.

Target → capture (a `calibration_captures` plan: the turntable turns to each orientation,
the target is captured under room light, the laser sweeps the calibration sheets) → fit
(a background task running the same code as ``ltstudio calibrate scanner`` on the saved
session) → results (ray residual image, residual per sheet, calibrated volume in 3D) →
Accept (save the ``.npz``) or Reject (back to capture). Every step checks its own result and
says what was wrong and what to do. The 3D view is created only when asked for.

After *Mount target* the capture page shows the live camera (room light on, laser off) with
the detected grid drawn on it; the detection runs in a background task at a modest rate and a
result older than the one shown is dropped. By default a coarse probe plan (a few sheets per
orientation, kept in memory) finds the sheets that cross the target before the captures. An
interrupted capture (Cancel, device error) can be resumed: *Resume* continues the same
session at its first unfinished step. *Validate* scans the sphere (mounted by itself on the
virtual rig) and fits a sphere to the triangulated points: radius error and RMS.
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
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout,
                               QGroupBox, QHBoxLayout, QLabel, QLineEdit, QPushButton,
                               QScrollArea, QSpinBox, QStackedWidget, QVBoxLayout, QWidget)

from devices.plans.library import PlanSpec, dry_run, make_plan
from processing.calibration.calibration_file import save_calibration
from processing.calibration.errors import CalibrationError
from processing.calibration.scanner import detect_target_grid, ray_residual_image
from processing.calibration.scanner_session import fit_captures, fit_report, load_session_captures
from processing.calibration.sheet_range import describe_range, probe_range_from_frames
from processing.calibration.validation import validate_scan_session
from processing.io.memory import MemorySink
from processing.calibration.targets import definition_from_rig_target, load_target
from processing.io.session import SessionWriter, open_session
from processing.rig.target import CalibrationTarget
from widgets.common.plan_task import LatestFrame, PlanTask, submit_plan
from widgets.common.workflow_tab import WorkflowTab
from widgets.spacetime.live_view import LiveImageView

TARGET_KINDS = ("dots", "chessboard")
BUILTIN_FOR_KIND = {"dots": "dots-10mm", "chessboard": "chessboard-11x6-25mm"}
ANGLE_TOLERANCE_DEG = 0.2
DEFAULT_CALIBRATION = Path.home() / "ltstudio-calibration.npz"
PROBE_SHEETS = 16
LIVE_DETECT_INTERVAL_MS = 300
ROOM_LIGHT = "room"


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
    capture_stopped = Signal(str)          # the plan's end state when it did not complete
    validation_done = Signal(dict)
    validation_failed = Signal(str)
    grid_shown = Signal(str)               # the live detection status line

    def build_body(self) -> QWidget:
        self._plan: PlanTask | None = None
        self._fit = None
        self._report: dict[str, Any] | None = None
        self._session: str | None = None
        self._target = None
        self._detecting = False
        self._last_detected = -1
        self._overlay_generation = 0
        self._live = LatestFrame()
        self._live_camera = None
        self._live_target = None
        self._validation: dict[str, Any] | None = None
        self._validating = False
        self.view3d = None
        body = QWidget()
        self.steps_label = QLabel()
        self.stack = QStackedWidget()
        self.stack.addWidget(self._target_page())
        self.stack.addWidget(self._capture_page())
        self.stack.addWidget(self._results_page())
        self.stack.addWidget(self._validation_page())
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
        self._overlay_timer.setInterval(LIVE_DETECT_INTERVAL_MS)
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
        self.auto_range_check = QCheckBox("find the sheets that cross the target (a coarse "
                                          f"probe of {PROBE_SHEETS} sheets first)")
        self.auto_range_check.setChecked(True)
        self.auto_range_check.toggled.connect(self._auto_range_toggled)
        self._auto_range_toggled(True)
        self.mount_button = QPushButton("Mount target")
        self.mount_button.clicked.connect(self.mount_target)
        self.to_capture_button = QPushButton("Next: capture →")
        self.to_capture_button.clicked.connect(lambda: self.stack.setCurrentIndex(1))
        self.refit_button = QPushButton("Re-fit a saved session…")
        self.refit_button.clicked.connect(self._choose_session)
        help_text = QLabel("Stand the target on the turntable, centred, its printed face "
                           "towards the camera. On the virtual rig, <i>Mount target</i> puts it "
                           "there; the live view then shows the grid it finds. The sheets are "
                           "spread over the range that crosses the target, found by a short "
                           "probe (or give the range by hand).")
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
        form.addRow("", self.auto_range_check)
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
        self.resume_button = QPushButton("Resume")
        self.resume_button.setEnabled(False)
        self.resume_button.setToolTip("continue the interrupted capture at its first unfinished "
                                      "step, in the same session")
        self.resume_button.clicked.connect(self.resume_capture)
        self.back_button = QPushButton("← Target")
        self.back_button.clicked.connect(lambda: self.stack.setCurrentIndex(0))
        self.detection_label = QLabel("")
        self.detection_label.setWordWrap(True)
        buttons = QHBoxLayout()
        buttons.addWidget(self.back_button)
        buttons.addWidget(self.capture_button)
        buttons.addWidget(self.cancel_button)
        buttons.addWidget(self.resume_button)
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
        self.to_validation_button = QPushButton("Validate on the sphere →")
        self.to_validation_button.clicked.connect(lambda: self.stack.setCurrentIndex(3))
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
        save.addWidget(self.to_validation_button)
        layout = QVBoxLayout(page)
        layout.addWidget(self.results_label)
        layout.addLayout(save)
        layout.addLayout(plots, 1)
        return page

    def _validation_page(self) -> QWidget:
        page = QGroupBox("4 · Validation: scan the sphere, fit a sphere to the points")
        self.sphere_spin = QDoubleSpinBox()
        self.sphere_spin.setRange(1.0, 500.0)
        self.sphere_spin.setDecimals(3)
        self.sphere_spin.setValue(40.0)
        self.sphere_spin.setSuffix(" mm")
        self.validate_button = QPushButton("Validate")
        self.validate_button.clicked.connect(self.start_validation)
        back = QPushButton("← Results")
        back.clicked.connect(lambda: self.stack.setCurrentIndex(2))
        self.validation_plot = pg.PlotWidget(title="distance from the fitted sphere (mm)")
        self.validation_plot.setLabel("bottom", "residual (mm)")
        self.validation_plot.setLabel("left", "points")
        self.validation_label = QLabel("Stand the reference sphere on the turntable (on the "
                                       "virtual rig, Validate mounts it) and press Validate.")
        self.validation_label.setWordWrap(True)
        self.validation_label.setTextFormat(Qt.RichText)
        form = QFormLayout()
        form.addRow("Sphere diameter:", self.sphere_spin)
        buttons = QHBoxLayout()
        buttons.addWidget(back)
        buttons.addWidget(self.validate_button)
        buttons.addStretch(1)
        layout = QVBoxLayout(page)
        layout.addLayout(form)
        layout.addLayout(buttons)
        layout.addWidget(self.validation_label)
        layout.addWidget(self.validation_plot, 1)
        return page

    def _auto_range_toggled(self, on: bool) -> None:
        self.first_sheet_spin.setEnabled(not on)
        self.last_sheet_spin.setEnabled(not on)

    def _show_step(self, index: int) -> None:
        names = ["Target", "Capture", "Results", "Validation"]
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
            self._say("Mount the target by hand (the camera is not the virtual rig's); the "
                      "live view shows the grid it finds, then press Capture.")
            self.start_live_grid()
            return
        kind = self.target_combo.currentText()

        def mount():
            setup = replace(scene.setup(), target=CalibrationTarget(kind=kind))
            scene.configure(setup)
            return kind

        def mounted(k) -> None:
            self._say(f"{k} target mounted on the turntable: check the grid in the live view, "
                      "then capture")
            self.start_live_grid()

        self.context.tasks.submit(mount, name=f"Mount {kind} target", on_return=mounted)

    # live grid -------------------------------------------------------------------------------
    def start_live_grid(self) -> bool:
        """Stream the camera (room light on, laser off) with the detected grid drawn on it."""
        camera = self._device("camera")
        if camera is None or not hasattr(camera, "start_stream"):
            self._say("no streaming camera is connected: connect the camera", error=True)
            return False
        if self._live_camera is not None or self._plan is not None:
            return True
        try:
            self._live_target = self._target_definition()
        except CalibrationError as exc:
            self._say(str(exc), error=True)
            return False
        light, projector = self._device("light_selector"), self._device("sheet_projector")
        live, count = self._live, [0]

        def on_frame(frame) -> None:
            count[0] += 1
            live.put(count[0], frame)

        def start() -> None:
            if projector is not None:
                projector.set_laser(False)
            if light is not None and ROOM_LIGHT in tuple(light.sources):
                light.select(ROOM_LIGHT)
            camera.start_stream(on_frame)

        self._live_camera = camera
        self._new_overlay_source(self._live)
        self.stack.setCurrentIndex(1)
        self.detection_label.setText("live view: looking for the grid …")
        self.context.tasks.submit(start, name="Live view with grid")
        return True

    def stop_live_grid(self, then=None) -> None:
        """Stop the live stream (in the background); ``then()`` runs once it has stopped."""
        camera, self._live_camera = self._live_camera, None
        if camera is None:
            if then is not None:
                then()
            return
        self._overlay_timer.stop()
        self.context.tasks.submit(camera.stop_stream, name="Stop live view",
                                  on_return=(lambda _r: then()) if then else None)

    @property
    def live_grid_running(self) -> bool:
        return self._live_camera is not None

    def _new_overlay_source(self, source) -> None:
        self._overlay_source = source
        self._overlay_generation += 1
        self._last_detected = -1
        self.grid_item.setData([], [])
        self.curve_item.setData([], [])
        self.view.set_source(source)
        self._overlay_timer.start()

    # step 2: capture -------------------------------------------------------------------------
    def start_capture(self) -> PlanTask | None:
        """Run the calibration plan into a new session; the fit follows by itself.

        With the automatic sheet range, a coarse probe plan runs first (frames in memory) and
        a background task finds the sheets that cross the target; the captures follow.
        """
        if self._plan is not None:
            return self._plan
        if self._live_camera is not None:
            self.stop_live_grid(then=self.start_capture)
            return None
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
        if self.auto_range_check.isChecked():
            return self._start_probe(target, angles, count)
        first, last = self.first_sheet_spin.value(), min(self.last_sheet_spin.value(), count - 1)
        return self._start_captures(target, angles, count, first, last)

    def _start_probe(self, target, angles, count) -> PlanTask | None:
        spec = {"name": "calibration_sheet_probe",
                "params": {"probes": PROBE_SHEETS, "sheet_count": count, "angles_rad": angles}}
        try:
            steps = list(make_plan(spec))
        except ValueError as exc:
            self._say(f"cannot plan the sheet probe: {exc}", error=True)
            return None
        sink = MemorySink()
        plan = submit_plan(self.context, steps, name="Calibration sheet probe", writer=sink,
                           start=False)
        sheets_needed = self.sheets_spin.value()

        def probed(*_args) -> None:
            self._plan = None
            self._overlay_timer.stop()
            if plan.task.state != "done":
                self._capture_controls(running=False)
                self._say(f"sheet probe {plan.task.state}: press Capture to start again",
                          error=True)
                self.capture_stopped.emit(plan.task.state)
                return
            task = self.context.tasks.submit(
                probe_range_from_frames, sink.images, sink.metadata, target, sheet_count=count,
                sheets_needed=sheets_needed, name="Find the sheet range", start=False,
                report_errors=False)
            task.returned.connect(lambda found: self._range_found(found, target, angles, count))
            task.errored.connect(self._range_failed)
            task.start()

        plan.task.finished.connect(probed)
        self._plan, self._target = plan, target
        self._new_overlay_source(plan.latest_frame)
        self._capture_controls(running=True)
        self._say("probing which sheets cross the target …")
        plan.task.start()
        return plan

    def _range_failed(self, exc: BaseException, _traceback: str) -> None:
        self._capture_controls(running=False)
        text = str(exc) if isinstance(exc, CalibrationError) else f"sheet probe failed: {exc!r}"
        self._say(text, error=True)
        self.fit_failed.emit(text)

    def _range_found(self, found, target, angles, count) -> None:
        self.first_sheet_spin.setValue(found.first)
        self.last_sheet_spin.setValue(found.last)
        self._probe = found.to_json()
        self._say(describe_range(found))
        self._start_captures(target, angles, count, found.first, found.last)

    def _capture_controls(self, *, running: bool) -> None:
        self.capture_button.setEnabled(not running)
        self.cancel_button.setEnabled(running)
        self.resume_button.setEnabled(False)

    def _start_captures(self, target, angles, count, first, last) -> PlanTask | None:
        params = {"sheets": self.sheets_spin.value(), "sheet_count": count,
                  "angles_rad": angles, "first_sheet": first, "last_sheet": last}
        spec = {"name": "calibration_captures", "params": params}
        try:
            steps = list(make_plan(spec))
        except ValueError as exc:
            self._capture_controls(running=False)
            self._say(f"cannot plan the capture: {exc}", error=True)
            return None
        projector, camera = self._device("sheet_projector"), self._device("camera")
        folder = Path(tempfile.mkdtemp(prefix="ltstudio-calibration-"))
        profile = self.context.devices.profile.session_mapping()
        probe = getattr(self, "_probe", None) if self.auto_range_check.isChecked() else None
        writer = SessionWriter.create(folder, profile=profile,
                                      plan={**spec, "target": target.to_json(),
                                            **({"sheet_probe": probe} if probe else {})},
                                      capacity=dry_run(steps).captures)
        scene = self._rig_scene()
        if scene is not None:
            writer.update_attributes({"ground_truth": self._ground_truth(scene, camera,
                                                                         projector, angles)})
        self._target, self._session = target, str(folder)
        self._angles_requested = angles
        return self._run_capture_plan(steps, writer, 0, f"capturing into {folder}")

    def _run_capture_plan(self, steps, writer, skip_steps: int, message: str) -> PlanTask:
        plan = submit_plan(self.context, steps, name="Calibration captures", writer=writer,
                           skip_steps=skip_steps, start=False)
        plan.task.finished.connect(self._capture_finished)
        self._plan = plan
        self._new_overlay_source(plan.latest_frame)
        self._capture_controls(running=True)
        self._say(message)
        plan.task.start()
        return plan

    def resume_capture(self) -> PlanTask | None:
        """Continue the interrupted capture session at its first unfinished step."""
        if self._plan is not None or self._session is None:
            return None
        try:
            reader = open_session(self._session)
            spec = PlanSpec.from_json(reader.plan, f"{self._session} plan")
            steps = list(make_plan(spec))
            done = reader.steps_done
            if reader.complete or done >= len(steps):
                raise CalibrationError("the capture is already complete")
            writer = SessionWriter.reopen(self._session, capacity=dry_run(steps).captures)
        except (CalibrationError, ValueError, OSError) as exc:
            self._say(f"cannot resume {self._session}: {exc}", error=True)
            return None
        self._angles_requested = [float(a) for a in spec.params.get("angles_rad", [])]
        if self._target is None and isinstance(reader.plan.get("target"), dict):
            from processing.calibration.targets import TargetDefinition
            self._target = TargetDefinition.from_mapping(reader.plan["target"], "session target")
        return self._run_capture_plan(steps, writer, done, f"resuming {self._session} at step "
                                      f"{done + 1} of {len(steps)}")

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
        target = self._target if self._plan is not None else self._live_target
        source = getattr(self, "_overlay_source", None)
        if source is None or self._detecting or target is None:
            return
        index, frame = source.get()
        if frame is None or index == self._last_detected:
            return
        extra = getattr(frame.meta, "extra", None) or {}
        if extra.get("laser_on", False):
            return
        self._last_detected, self._detecting = index, True
        bit_depth = extra.get("bit_depth")
        full_scale = float(2 ** int(bit_depth) - 1) if bit_depth else None
        image = np.asarray(frame.image)
        generation = self._overlay_generation

        def detect():
            return detect_target_grid(image, target, full_scale=full_scale)

        def failed(exc, _tb) -> None:
            self._detecting = False

        self.context.tasks.submit(detect, name="Detect target grid",
                                  on_return=lambda d: self._grid_detected(d, generation),
                                  on_error=failed, report_errors=False)

    def _grid_detected(self, detection, generation: int | None = None) -> None:
        self._detecting = False
        if generation is not None and generation != self._overlay_generation:
            return                      # stale: the view shows another source by now
        if detection.found:
            points = detection.points.reshape(-1, 2)
            self.grid_item.setData(points[:, 0], points[:, 1])
            text = f"grid found: {len(points)} points"
        else:
            self.grid_item.setData([], [])
            text = f"grid not found: {detection.reason}"
        self.detection_label.setText(text)
        self.grid_shown.emit(text)

    def _capture_finished(self, *_args) -> None:
        plan, self._plan = self._plan, None
        self._overlay_timer.stop()
        self._capture_controls(running=False)
        if plan is None:
            return
        if plan.task.state != "done":
            self.resume_button.setEnabled(True)
            self._say(f"capture {plan.task.state}: frames so far are kept in {self._session}; "
                      "press Resume to continue it, or Capture to start again", error=True)
            self.capture_stopped.emit(plan.task.state)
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

    # step 4: validation ------------------------------------------------------------------------
    def start_validation(self) -> PlanTask | None:
        """Scan the sphere (a sweep over every sheet), then fit it in the background."""
        if self._fit is None:
            self._say("nothing to validate: fit a calibration first", error=True)
            return None
        if self._plan is not None or self._validating:
            return None
        if self._live_camera is not None:
            self.stop_live_grid(then=self.start_validation)
            return None
        projector, camera = self._device("sheet_projector"), self._device("camera")
        if projector is None or camera is None or self._device("turntable") is None:
            self._say("connect the camera, sheet projector and turntable first", error=True)
            return None
        calibration = self._fit.calibration
        height, width = camera.sensor_shape
        if tuple(calibration.resolution) != (width, height):
            self._say("the calibration is for another camera resolution: mismatched "
                      "resolution", error=True)
            return None
        size = float(self.sphere_spin.value())
        scene = self._rig_scene()
        self._validating = True
        self.validate_button.setEnabled(False)
        if scene is not None:
            def mount():
                scene.configure(replace(scene.setup(), target=None, object="sphere",
                                        size_mm=size))

            task = self.context.tasks.submit(mount, name="Mount the sphere", start=False)
            task.returned.connect(lambda _r: self._scan_sphere(projector, calibration, size))
            task.errored.connect(lambda exc, _tb: self._validation_error(f"{exc}"))
            task.start()
            return None
        return self._scan_sphere(projector, calibration, size)

    def _scan_sphere(self, projector, calibration, size: float) -> PlanTask | None:
        spec = {"name": "sweep", "params": {"sheets": int(projector.sheet_count),
                                            "angles_rad": [0.0]}}
        steps = list(make_plan(spec))
        folder = Path(tempfile.mkdtemp(prefix="ltstudio-validation-"))
        profile = self.context.devices.profile.session_mapping()
        writer = SessionWriter.create(folder, profile=profile, plan=spec,
                                      capacity=dry_run(steps).captures)
        plan = submit_plan(self.context, steps, name="Validation scan", writer=writer,
                           start=False)

        def scanned(*_args) -> None:
            self._plan = None
            if plan.task.state != "done":
                self._validation_error(f"validation scan {plan.task.state}")
                return
            task = self.context.tasks.submit(validate_scan_session, str(folder), calibration,
                                             true_radius_mm=0.5 * size, with_residuals=True,
                                             name="Fit the validation sphere", start=False,
                                             report_errors=False)
            task.returned.connect(self._validation_returned)
            task.errored.connect(lambda exc, _tb: self._validation_error(
                str(exc) if isinstance(exc, CalibrationError) else f"validation failed: {exc!r}"))
            task.start()

        plan.task.finished.connect(scanned)
        self._plan = plan
        self.validation_label.setText(f"scanning the sphere into {folder} …")
        plan.task.start()
        return plan

    def _validation_error(self, text: str) -> None:
        self._validating = False
        self.validate_button.setEnabled(True)
        self.validation_label.setText(f'<span style="color:#c00000">{text}</span>')
        self._say(text, error=True)
        self.validation_failed.emit(text)

    def _validation_returned(self, report: dict[str, Any]) -> None:
        self._validating = False
        self.validate_button.setEnabled(True)
        self._validation = report
        residual = np.asarray(report.pop("residuals_mm", []), float)
        self.validation_plot.clear()
        if residual.size:
            top = max(float(np.percentile(np.abs(residual), 99.5)), 1e-3)
            counts, edges = np.histogram(residual, bins=60, range=(-top, top))
            self.validation_plot.addItem(pg.BarGraphItem(x=0.5 * (edges[:-1] + edges[1:]),
                                                         height=counts, width=edges[1] - edges[0],
                                                         brush="#40a060"))
        self.validation_label.setText(
            f"sphere radius <b>{report['radius_mm']:.4f} mm</b> (true "
            f"{report['true_radius_mm']:.4f} mm): error <b>{report['radius_error_mm']:+.4f} "
            f"mm</b>; RMS from the fitted sphere <b>{report['rms_mm']:.4f} mm</b> over "
            f"{report['inliers']} of {report['points']} points")
        self._say("validation done")
        self.validation_done.emit(report)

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
        self.stop_live_grid()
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
        settings.setValue("auto_sheet_range", self.auto_range_check.isChecked())
        settings.setValue("sphere_mm", self.sphere_spin.value())

    def restore_settings(self, settings: QSettings) -> None:
        target = settings.value("target", "dots")
        if target in TARGET_KINDS:
            self.target_combo.setCurrentText(target)
        self.orientations_edit.setText(str(settings.value("orientations", "0,180")))
        self.sheets_spin.setValue(int(settings.value("sheets", 12)))
        self.first_sheet_spin.setValue(int(settings.value("first_sheet", 17)))
        self.last_sheet_spin.setValue(int(settings.value("last_sheet", 156)))
        self.path_edit.setText(str(settings.value("calibration_path", str(DEFAULT_CALIBRATION))))
        self.auto_range_check.setChecked(str(settings.value("auto_sheet_range", True)).lower()
                                         in ("true", "1"))
        self.sphere_spin.setValue(float(settings.value("sphere_mm", 40.0)))
