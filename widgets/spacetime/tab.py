"""Space-time viewer tab (seed §3.4.4–3.6): the space-time stack forms while the laser sweeps.

A sweep runs as a plan into a new session (`submit_plan`, never on the GUI thread); a hook on
the plan's worker thread copies *every* frame into a preallocated `SpaceTimeStack` and pushes
it into a streaming `SurfaceDetector`, so the depth map grows with a lag of a few frames. The
linked views (frame + scanline, S_v(u, t), S_u(v, t), g_t, g_u, depth map) are redrawn by a
QTimer at GUI rate from copies; a slow screen never drops a frame from the stack or the
session. A finished session opens into the same views (loaded chunk-wise in a background task)
and is scrubbed with the t slider. Detection parameters re-run the detection in the
background, debounced, a stale run cancelled. With a calibration file chosen, the 3D view
(created on demand) shows the triangulated surface points.
"""
from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings, Qt, QTimer
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGroupBox,
                               QHBoxLayout, QLabel, QPushButton, QScrollArea, QSlider, QSpinBox,
                               QTabWidget, QVBoxLayout, QWidget)

from devices.plans.library import dry_run, make_plan
from processing.io.session import SessionWriter
from processing.rig.shapes import BUILTIN_SHAPES
from widgets.common.plan_task import LatestFrame, PlanTask, submit_plan
from widgets.common.sessions import new_session_folder
from widgets.common.workflow_tab import WorkflowTab
from widgets.spacetime.live_view import (DISPLAY_BUDGET, DISPLAY_INTERVAL_MS, MAX_INTERVAL_MS,
                                         LiveImageView)
from widgets.spacetime.params_panel import DetectionParamsPanel
from widgets.spacetime.session_loader import (LoadedSweep, ViewerError, check_calibration,
                                              calibration_laser_field, load_sweep,
                                              triangulate_depth)
from widgets.spacetime.stack import SpaceTimeStack, detect_in_stack
from widgets.spacetime.views import SpaceTimeViews

log = logging.getLogger(__name__)

MESH_FILE_ITEM = "mesh file…"


class SpaceTimeTab(WorkflowTab):
    key = "spacetime"
    title = "Space-time viewer"
    summary = ("Watch the space-time stack form while the laser sweeps, detect the surface by "
               "its space-time gradient, and turn sweeps from several orientations into a mesh.")
    roles = ("camera", "sheet_projector", "turntable")
    seed_sections = "seed §3.4.4–3.6"
    body_expands = True

    def build_body(self) -> QWidget:
        body = QWidget()
        self.view = LiveImageView()
        self.view.setMinimumSize(160, 120)
        self.views = SpaceTimeViews()
        self.view3d = None
        self.view3d_page = QWidget()
        self.view3d_box = QVBoxLayout(self.view3d_page)
        self.view3d_label = QLabel("choose a calibration file to see the triangulated points")
        self.view3d_label.setWordWrap(True)
        self.view3d_box.addWidget(self.view3d_label)
        self.pages = QTabWidget()
        self.pages.addTab(self.views, "Space-time")
        self.pages.addTab(self.view, "Camera")
        self.pages.addTab(self.view3d_page, "3D points")
        self.pages.currentChanged.connect(self._page_changed)
        self.t_slider = QSlider(Qt.Horizontal)
        self.t_slider.setRange(0, 0)
        self.t_slider.valueChanged.connect(self._t_moved)
        self.t_label = QLabel("t: —")
        self.status_label = QLabel("no stack yet: start a sweep or open a session")
        self.status_label.setWordWrap(True)
        viewer = QWidget()
        viewer_layout = QVBoxLayout(viewer)
        viewer_layout.setContentsMargins(0, 0, 0, 0)
        viewer_layout.addWidget(self.pages, 1)
        slider_row = QHBoxLayout()
        slider_row.addWidget(self.t_label)
        slider_row.addWidget(self.t_slider, 1)
        viewer_layout.addLayout(slider_row)
        viewer_layout.addWidget(self.status_label)
        panel = QWidget()
        controls = QVBoxLayout(panel)
        controls.addWidget(self._sweep_box())
        controls.addWidget(self._session_box())
        self.params_panel = DetectionParamsPanel()
        self.params_panel.params_changed.connect(self.redetect)
        controls.addWidget(self.params_panel)
        controls.addWidget(self._object_box())
        controls.addStretch(1)
        scroll = QScrollArea()          # the controls never force the window taller
        scroll.setWidgetResizable(True)
        scroll.setWidget(panel)
        scroll.setMinimumWidth(panel.sizeHint().width() + 20)
        layout = QHBoxLayout(body)
        layout.addWidget(viewer, 3)
        layout.addWidget(scroll, 1)
        self._plan: PlanTask | None = None
        self._live = LatestFrame()
        self._live_camera = None
        self._live_count = [0]
        self._mesh_path: str | None = None
        self._stack: SpaceTimeStack | None = None
        self._sweep: LoadedSweep | None = None     # sheets of the stack's frames, session
        self._depth: np.ndarray | None = None      # result of the last (re-)detection
        self._follow = True                        # the t cursor follows the newest frame
        self._detect_task = None
        self._load_task = None
        self._calibration_path: str | None = None
        self._points3d: np.ndarray | None = None
        self.refresh_timer = QTimer(self)
        self.refresh_timer.setInterval(DISPLAY_INTERVAL_MS)
        self._display_cost_s = 0.0
        self.refresh_timer.timeout.connect(self.refresh)
        self.views.cursor_moved.connect(lambda *_: self.refresh(force=True))
        return body

    def _session_box(self) -> QGroupBox:
        box = QGroupBox("Session and calibration")
        self.open_button = QPushButton("Open session…")
        self.open_button.clicked.connect(self._choose_session)
        self.orientation_combo = QComboBox()
        self.orientation_combo.setEnabled(False)
        self.orientation_combo.activated.connect(lambda i: self.open_session(
            self._sweep.session if self._sweep else None, orientation=i))
        self.calibration_button = QPushButton("Calibration…")
        self.calibration_button.clicked.connect(self._choose_calibration)
        self.calibration_label = QLabel("no calibration chosen")
        self.calibration_label.setWordWrap(True)
        form = QFormLayout(box)
        form.addRow(self.open_button)
        form.addRow("Orientation:", self.orientation_combo)
        form.addRow(self.calibration_button)
        form.addRow(self.calibration_label)
        return box

    # widgets ---------------------------------------------------------------------------------
    def _sweep_box(self) -> QGroupBox:
        box = QGroupBox("Sweep")
        self.sheets_spin = QSpinBox()
        self.sheets_spin.setRange(2, 4096)
        self.sheets_spin.setValue(256)
        self.angle_spin = QDoubleSpinBox()
        self.angle_spin.setRange(-360.0, 360.0)
        self.angle_spin.setSuffix(" °")
        self.start_button = QPushButton("Start sweep")
        self.stop_button = QPushButton("Stop")
        self.stop_button.setEnabled(False)
        self.live_button = QPushButton("Live view")
        self.live_button.setCheckable(True)
        self.session_label = QLabel("frames are recorded into a new session folder")
        self.session_label.setWordWrap(True)
        self.start_button.clicked.connect(self.start_sweep)
        self.stop_button.clicked.connect(self.stop_sweep)
        self.live_button.toggled.connect(self.set_live)
        form = QFormLayout(box)
        form.addRow("Sheets:", self.sheets_spin)
        form.addRow("Turntable:", self.angle_spin)
        buttons = QHBoxLayout()
        buttons.addWidget(self.start_button)
        buttons.addWidget(self.stop_button)
        form.addRow(buttons)
        form.addRow(self.live_button)
        form.addRow(self.session_label)
        return box

    def _object_box(self) -> QGroupBox:
        box = QGroupBox("Virtual rig: mounted object")
        self.object_combo = QComboBox()
        self.object_combo.addItems([*BUILTIN_SHAPES, MESH_FILE_ITEM])
        self.size_spin = QDoubleSpinBox()
        self.size_spin.setRange(5.0, 120.0)
        self.size_spin.setValue(40.0)
        self.size_spin.setSuffix(" mm")
        self.mode_combo = QComboBox()
        self.mode_combo.addItems(["surface", "volume"])
        self.mount_button = QPushButton("Mount")
        self.mount_button.clicked.connect(self.mount_object)
        self.object_combo.activated.connect(self._object_chosen)
        self.object_status = QLabel("")
        self.object_status.setWordWrap(True)
        form = QFormLayout(box)
        form.addRow("Object:", self.object_combo)
        form.addRow("Size:", self.size_spin)
        form.addRow("Mode:", self.mode_combo)
        form.addRow(self.mount_button)
        form.addRow(self.object_status)
        return box

    # device helpers --------------------------------------------------------------------------
    def _camera(self):
        manager = self.context.devices.manager
        return manager.device("camera") if manager.available("camera") else None

    def _rig_scene(self):
        camera = self._camera()
        return getattr(camera, "scene", None) if hasattr(camera, "set_frame_seed") else None

    # live view -------------------------------------------------------------------------------
    def set_live(self, on: bool) -> None:
        """Stream the camera into the view (not during a sweep: the plan owns the camera)."""
        if on and self._plan is None:
            camera = self._camera()
            if camera is None or not hasattr(camera, "start_stream"):
                self.live_button.setChecked(False)
                self.session_label.setText("no streaming camera is connected")
                return
            count = self._live_count

            def on_frame(frame) -> None:       # camera thread: only the mailbox is touched
                count[0] += 1
                self._live.put(count[0], frame)

            self._live_camera = camera
            self.context.tasks.submit(camera.start_stream, on_frame, name="Start live view")
            self.view.set_source(self._live)
        elif not on:
            self._stop_live()

    def _stop_live(self) -> None:
        camera, self._live_camera = self._live_camera, None
        if camera is not None:
            self.context.tasks.submit(camera.stop_stream, name="Stop live view")

    # sweep -------------------------------------------------------------------------------------
    def start_sweep(self) -> PlanTask | None:
        """Run a sweep plan into a new session; the view shows its frames as they come."""
        if self._plan is not None:
            return self._plan
        if self.live_button.isChecked():
            self.live_button.setChecked(False)
        spec = {"name": "sweep", "params": {"sheets": self.sheets_spin.value(),
                                            "angles_rad": [math.radians(self.angle_spin.value())]}}
        steps = list(make_plan(spec))
        folder = new_session_folder(self.context.settings, "sweep")
        profile = self.context.devices.profile.session_mapping()
        scene = self._rig_scene()
        extra = {}
        if scene is not None:     # the mounted object goes into the stored profile: resume rebuilds it
            setup = scene.setup()
            profile["camera"].update(setup.camera_settings())
            extra = {"scene": setup.to_json()}
        captures = dry_run(steps).captures
        writer = SessionWriter.create(folder, profile=profile, plan={**spec, **extra},
                                      capacity=captures)
        params = self.params_panel.params()
        calibration = self._calibration_path
        holder: dict[str, SpaceTimeStack] = {}

        def on_frame(index: int, frame) -> None:   # worker thread: every frame, in order
            stack = holder.get("stack")
            if stack is None:
                image = np.asarray(frame.image)
                if image.ndim != 2:
                    raise ViewerError(f"frames of shape {image.shape} are not monochrome")
                stack = SpaceTimeStack(captures, image.shape, image.dtype, params,
                                       laser_field=calibration_laser_field(calibration,
                                                                           image.shape))
                holder["stack"] = stack
                self._stack = stack                 # one assignment: the timer sees it whole
            stack.add(index, frame.image)

        self._reset_stack()
        self._sweep = LoadedSweep(session=Path(folder), sheets=np.arange(captures, dtype=float),
                                  angle_rad=math.radians(self.angle_spin.value()),
                                  orientations=[self.angle_spin.value()])
        plan = submit_plan(self.context, steps, name="Space-time sweep", writer=writer,
                           start=False, on_frame=on_frame)
        plan.task.finished.connect(self._sweep_finished)
        self._plan = plan
        self._follow = True
        self.view.set_source(plan.latest_frame)
        self.refresh_timer.start()
        self.session_label.setText(f"recording into {folder}")
        self.status_label.setText("sweep running: the depth map follows with a lag of a few "
                                  "frames")
        self.start_button.setEnabled(False)
        self.stop_button.setEnabled(True)
        plan.task.start()
        return plan

    def stop_sweep(self) -> None:
        if self._plan is not None:
            self._plan.task.cancel()

    def _sweep_finished(self, *_args) -> None:
        plan, self._plan = self._plan, None
        self.start_button.setEnabled(True)
        self.stop_button.setEnabled(False)
        if plan is not None:
            self.session_label.setText(f"{self.session_label.text()} — {plan.task.state}")
        stack = self._stack
        if stack is None:
            self.status_label.setText("the sweep recorded no frame")
            return
        self._finish_stack(stack)

    def _finish_stack(self, stack: SpaceTimeStack) -> None:
        """Flush the live detector off the GUI thread, then show the filtered result."""
        def done(result) -> None:
            if stack is not self._stack:
                return
            if result is None:
                self.status_label.setText(f"{stack.count} frame(s): detection needs at least "
                                          "3 frames")
                return
            self._set_result(result.depth, stack.count, stack.params)
            if stack.params != self.params_panel.params():   # edited during the sweep
                self.redetect(self.params_panel.params())

        self.context.tasks.submit(stack.finish, name="Finish detection", on_return=done)

    # stack, display ------------------------------------------------------------------------------
    def _reset_stack(self) -> None:
        if self._detect_task is not None:
            self._detect_task.cancel()
        old, self._stack = self._stack, None
        if old is not None and self._plan is None:
            old.close()
        self._depth = None
        self._points3d = None

    def _t_moved(self, value: int) -> None:
        stack = self._stack
        self._follow = stack is None or value >= stack.count - 1
        self.refresh(force=True)

    def current_t(self) -> int | None:
        stack = self._stack
        if stack is None or stack.count == 0:
            return None
        return stack.count - 1 if self._follow else min(self.t_slider.value(), stack.count - 1)

    def depth_shown(self) -> np.ndarray | None:
        """The depth map the views overlay: the re-detected one, else the live detector's."""
        if self._depth is not None:
            return self._depth
        stack = self._stack
        return None if stack is None else stack.snapshot().depth

    def refresh(self, force: bool = False) -> None:
        """Redraw the views from the stack (timer, GUI rate)."""
        stack = self._stack
        if stack is None:
            return
        snapshot = stack.snapshot()
        if not force and snapshot.frames == self.views.shown_frames and self._plan is None \
                and self._depth is not None:
            return
        if snapshot.frames:
            self.t_slider.blockSignals(True)
            self.t_slider.setRange(0, snapshot.frames - 1)
            if self._follow:
                self.t_slider.setValue(snapshot.frames - 1)
            self.t_slider.blockSignals(False)
        t = self.current_t()
        depth = self._depth if self._depth is not None else snapshot.depth
        started = time.perf_counter()
        self.views.show(stack, depth, t)
        self._pace_display(time.perf_counter() - started + self.views.graphics.paint_s)
        if t is not None:
            self.t_label.setText(f"t: {t} / {stack.capacity - 1}")
        if self._plan is not None:
            self.status_label.setText(
                f"sweep running: {snapshot.frames} of {stack.capacity} frames, detection at "
                f"frame {snapshot.frames_detected}, {snapshot.points} surface points so far")

    def _pace_display(self, cost_s: float) -> None:
        """During a sweep keep the views within DISPLAY_BUDGET of the GUI thread (GUI rate,
        never camera rate); otherwise refresh at the normal rate."""
        if self._plan is None:
            interval = DISPLAY_INTERVAL_MS
        else:
            self._display_cost_s = 0.7 * self._display_cost_s + 0.3 * cost_s
            interval = int(np.clip(1000.0 * self._display_cost_s / DISPLAY_BUDGET,
                                   DISPLAY_INTERVAL_MS, MAX_INTERVAL_MS))
        if interval != self.refresh_timer.interval():
            self.refresh_timer.setInterval(interval)

    def _set_result(self, depth: np.ndarray, frames: int, params) -> None:
        self._depth = depth
        self._points3d = None
        points = int(np.isfinite(depth).sum())
        stack = self._stack
        if stack is not None and stack.count and not stack.data[:stack.count].any():
            text = (f"the sweep is all dark ({frames} frames of zeros): laser off or the "
                    "camera capped? No surface to show")
        elif points == 0:
            text = (f"no surface found in {frames} frames with θ_t = {params.theta_t:g}, "
                    f"θ_u = {params.theta_u:g}, n_min = {params.n_min}: loosen θ_t / θ_u or "
                    "lower n_min")
        else:
            text = (f"{points} surface points ({100 * points / depth.size:.1f} % of the pixels) "
                    f"in {frames} frames")
        self.status_label.setText(text)
        self.refresh(force=True)
        if self.view3d is not None:
            self.update_3d()

    # re-detection ------------------------------------------------------------------------------
    def redetect(self, params=None) -> None:
        """Detect again on the stack with ``params`` in the background; a stale run is cancelled."""
        params = params or self.params_panel.params()
        stack = self._stack
        if stack is None or self._plan is not None or \
                (self._load_task is not None and self._load_task.running):
            return                         # applied when the sweep / the load finishes
        frames = stack.count
        if frames < 3:
            self.status_label.setText(f"{frames} frame(s): detection needs at least 3 frames")
            return
        if self._detect_task is not None:
            self._detect_task.cancel()
        data = stack.data[:frames]
        calibration = self._calibration_path

        def run(control):
            laser = calibration_laser_field(calibration, data.shape[1:])
            return detect_in_stack(data, params, check=control.raise_if_cancelled,
                                   progress=lambda f: control.progress(f, "detecting"),
                                   laser_field=laser)

        def done(result, task_ref=[None]) -> None:
            if task is not self._detect_task or stack is not self._stack:
                return                     # a newer run or another stack took over
            self._detect_task = None
            self._set_result(result.depth, frames, params)

        task = self.context.tasks.submit(run, name="Re-detect surface", on_return=done,
                                         report_errors=False, start=False)
        task.errored.connect(lambda exc, _tb: self._detect_failed(task, exc))
        self._detect_task = task
        self.status_label.setText("detecting with the new parameters…")
        task.start()

    def _detect_failed(self, task, exc: BaseException) -> None:
        if task is self._detect_task:
            self._detect_task = None
            self.status_label.setText(f"detection failed: {exc}")

    # sessions ------------------------------------------------------------------------------------
    def _choose_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Open session", "")
        if folder:
            self.open_session(folder)

    def open_session(self, folder, orientation: int = 0, *, start: bool = True):
        """Load one orientation's sweep of a session into the stack (background, chunk-wise);
        returns the loading task (not started with ``start=False``: connect first)."""
        if folder is None:
            return None
        if self._plan is not None:
            self.status_label.setText("a sweep is running: open the session when it ends")
            return None
        if self._load_task is not None:
            self._load_task.cancel()
        self._reset_stack()
        params = self.params_panel.params()
        calibration = self._calibration_path
        self.status_label.setText(f"loading {folder}…")

        def run(control):
            laser = calibration_laser_field(calibration, None)
            return load_sweep(folder, orientation, params, check=control.raise_if_cancelled,
                              progress=lambda f, text: control.progress(f, text),
                              on_stack=lambda stack: setattr(self, "_stack", stack),
                              laser_field=laser)

        def done(loaded: LoadedSweep) -> None:
            if task is not self._load_task:
                return
            self._load_task = None
            self._sweep = loaded
            self.orientation_combo.blockSignals(True)
            self.orientation_combo.clear()
            self.orientation_combo.addItems([f"{a:.1f}°" for a in loaded.orientations])
            self.orientation_combo.setCurrentIndex(orientation)
            self.orientation_combo.setEnabled(len(loaded.orientations) > 1)
            self.orientation_combo.blockSignals(False)
            self._stack = loaded.stack
            self._follow = False
            self.t_slider.setValue(0)
            self.session_label.setText(f"session {loaded.session}")
            self._set_result(loaded.stack.result.depth, loaded.stack.count, params)
            if params != self.params_panel.params():
                self.redetect()
            self._check_calibration()

        def failed(exc, _tb) -> None:
            if task is self._load_task:
                self._load_task = None
                self._stack = None
                self.status_label.setText(str(exc))

        task = self.context.tasks.submit(run, name=f"Open {Path(folder).name}", on_return=done,
                                         report_errors=False, start=False)
        task.errored.connect(failed)
        self._load_task = task
        self.refresh_timer.start()
        if start:
            task.start()
        return task

    # calibration and 3D --------------------------------------------------------------------------
    def _choose_calibration(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Scanner calibration", "",
                                              "Calibration (*.npz)")
        if path:
            self.set_calibration(path)

    def set_calibration(self, path: str | None) -> None:
        self._calibration_path = path or None
        self._points3d = None
        self._check_calibration()
        if self.view3d is not None:
            self.update_3d()

    def _check_calibration(self) -> str | None:
        """Check the chosen calibration against the stack; the message shown (None: usable)."""
        path = self._calibration_path
        if path is None:
            message = "no calibration chosen: the 3D view needs one"
        else:
            stack = self._stack
            try:
                message = check_calibration(path, None if stack is None else stack.shape)
            except ViewerError as exc:
                message = str(exc)
        ok = message is None
        self.calibration_label.setText(f"calibration {Path(path).name}" if ok else message)
        self.view3d_label.setText("" if ok else message)
        return message

    def _page_changed(self, index: int) -> None:
        if self.pages.widget(index) is self.view3d_page:
            self.show_3d()

    def show_3d(self) -> None:
        """Create the 3D view on first use (VTK is slow to start) and fill it."""
        if self.view3d is None:
            from pyvistaqt import QtInteractor

            self.view3d = QtInteractor(auto_update=False)
            self.view3d.setMinimumSize(200, 150)
            self.view3d_box.addWidget(self.view3d, 1)
        self.update_3d()

    def update_3d(self) -> None:
        """Triangulate the depth map through the calibration (background), then draw."""
        if self.view3d is None:
            return
        if self._check_calibration() is not None or self._sweep is None \
                or self._depth is None:
            self._draw_points(None)
            return
        depth, sheets, path = self._depth, self._sweep.sheets, self._calibration_path
        angle = self._sweep.angle_rad

        def done(points) -> None:
            if depth is self._depth:
                self._points3d = points
                self._draw_points(points)

        self.context.tasks.submit(triangulate_depth, path, depth, sheets, angle,
                                  name="Triangulate surface points", on_return=done,
                                  on_error=lambda exc, _tb: self.view3d_label.setText(str(exc)),
                                  report_errors=False)

    def _draw_points(self, points: np.ndarray | None) -> None:
        import pyvista as pv

        view = self.view3d
        view.clear()
        view.set_background("#202020")
        if points is not None and len(points):
            cloud = pv.PolyData(points)
            cloud["y (mm)"] = points[:, 1]
            view.add_mesh(cloud, scalars="y (mm)", render_points_as_spheres=False,
                          point_size=2, show_scalar_bar=False)
            view.reset_camera()
            self.view3d_label.setText(f"{len(points)} triangulated points (object frame, mm)")
        elif points is not None:
            self.view3d_label.setText("no surface point triangulates inside the calibrated "
                                      "volume")
        view.render()

    # object ------------------------------------------------------------------------------------
    def _object_chosen(self, index: int) -> None:
        if self.object_combo.itemText(index) != MESH_FILE_ITEM:
            return
        path, _ = QFileDialog.getOpenFileName(self, "Mesh file", "",
                                              "Meshes (*.ply *.stl *.obj *.vtk *.vtp)")
        self._mesh_path = path or None

    def mount_object(self) -> None:
        """Mount the chosen object on the virtual rig (off the GUI thread: meshes load slowly)."""
        scene = self._rig_scene()
        if scene is None:
            self.object_status.setText("the camera is not the virtual rig's")
            return
        name = self.object_combo.currentText()
        spec = self._mesh_path if name == MESH_FILE_ITEM else name
        if not spec:
            self.object_status.setText("choose a mesh file first")
            return
        size, mode = self.size_spin.value(), self.mode_combo.currentText()

        def mount():
            setup = scene.mount_object(spec, size_mm=size, mode=mode)
            setup.mounted_mesh()                 # load and check the mesh here, not in a frame
            return setup.label

        self._mounting = (size, mode)
        self.context.tasks.submit(mount, name=f"Mount {Path(spec).name}",
                                  on_return=self._object_mounted)

    def _object_mounted(self, label: str) -> None:
        size, mode = self._mounting
        self.object_status.setText(f"mounted: {label}, {size:g} mm, {mode} mode")

    # lifetime and settings ---------------------------------------------------------------------
    def closeEvent(self, event) -> None:  # noqa: N802 (Qt)
        self._stop_live()
        self.refresh_timer.stop()
        if self.view3d is not None:
            self.view3d.close()
        super().closeEvent(event)

    def save_settings(self, settings: QSettings) -> None:
        self.params_panel.save_settings(settings)
        settings.setValue("calibration", self._calibration_path or "")
        settings.setValue("sheets", self.sheets_spin.value())
        settings.setValue("object", self.object_combo.currentText())
        settings.setValue("size_mm", self.size_spin.value())
        settings.setValue("mode", self.mode_combo.currentText())

    def restore_settings(self, settings: QSettings) -> None:
        self.sheets_spin.setValue(int(settings.value("sheets", 256)))
        obj = settings.value("object", "sphere")
        if obj in BUILTIN_SHAPES:
            self.object_combo.setCurrentText(obj)
        self.size_spin.setValue(float(settings.value("size_mm", 40.0)))
        self.mode_combo.setCurrentText(settings.value("mode", "surface"))
        self.params_panel.restore_settings(settings)
        path = settings.value("calibration", "")
        if path and Path(path).is_file():
            self.set_calibration(path)
