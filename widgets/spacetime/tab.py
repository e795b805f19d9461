"""Space-time viewer tab (seed §3.4.4–3.6): live frames while the laser sweeps.

This first version is the base of the full viewer: a live camera view at GUI rate, start/stop
of a sweep plan recorded into a session (through `submit_plan`, never on the GUI thread), and
for the virtual rig the object and scan-mode pickers. Space-time slices, gradients and
detection build on it.
"""
from __future__ import annotations

import math
from pathlib import Path

from PySide6.QtCore import QSettings
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGroupBox,
                               QHBoxLayout, QLabel, QPushButton, QScrollArea, QSpinBox,
                               QVBoxLayout, QWidget)

from devices.plans.library import dry_run, make_plan
from processing.io.session import SessionWriter
from processing.rig.shapes import BUILTIN_SHAPES
from widgets.common.plan_task import LatestFrame, PlanTask, submit_plan
from widgets.common.sessions import new_session_folder
from widgets.common.workflow_tab import WorkflowTab
from widgets.spacetime.live_view import LiveImageView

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
        panel = QWidget()
        controls = QVBoxLayout(panel)
        controls.addWidget(self._sweep_box())
        controls.addWidget(self._object_box())
        controls.addStretch(1)
        scroll = QScrollArea()          # the controls never force the window taller
        scroll.setWidgetResizable(True)
        scroll.setWidget(panel)
        scroll.setMinimumWidth(panel.sizeHint().width() + 20)
        layout = QHBoxLayout(body)
        layout.addWidget(self.view, 3)
        layout.addWidget(scroll, 1)
        self._plan: PlanTask | None = None
        self._live = LatestFrame()
        self._live_camera = None
        self._live_count = [0]
        self._mesh_path: str | None = None
        return body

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
        profile = {role: config.to_json() for role, config in
                   self.context.devices.profile.roles.items()}
        scene = self._rig_scene()
        extra = {}
        if scene is not None:     # the mounted object goes into the stored profile: resume rebuilds it
            setup = scene.setup()
            profile["camera"].update(setup.camera_settings())
            extra = {"scene": setup.to_json()}
        writer = SessionWriter.create(folder, profile=profile, plan={**spec, **extra},
                                      capacity=dry_run(steps).captures)
        plan = submit_plan(self.context, steps, name="Space-time sweep", writer=writer,
                           start=False)
        plan.task.finished.connect(self._sweep_finished)
        self._plan = plan
        self.view.set_source(plan.latest_frame)
        self.session_label.setText(f"recording into {folder}")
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
        super().closeEvent(event)

    def save_settings(self, settings: QSettings) -> None:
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
