"""Space-time viewer tab (seed §3.4.4–3.6): the view of `SpaceTimeWorkflow`.

The workflow — sweeps into sessions, opened sessions, re-detection, the calibration, the live
view, the virtual rig's object — is the Qt-free model `devices.workflows.spacetime`; this tab
lays out its widgets, forwards clicks to the model and shows what the model announces. Its own
logic is display only: a QTimer redraws the linked views (frame + scanline, S_v(u, t), S_u(v,
t), g_t, g_u, depth map) from the stack at GUI rate, paced to a share of the GUI thread during
a sweep; the t slider picks the frame the views and the Camera page show; the 3D page is
created on demand. Errors the model reports also go to the notification panel.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

from PySide6.QtCore import QSettings, Qt, QTimer
from PySide6.QtWidgets import (QHBoxLayout, QLabel, QScrollArea, QSlider, QTabWidget,
                               QVBoxLayout, QWidget)

from devices.workflows.spacetime import (LiveView, SpaceTimeState, SpaceTimeWorkflow,
                                         describe_progress)
from processing.rig.shapes import BUILTIN_SHAPES
from widgets.common.jobs import on_gui_thread
from widgets.common.workflow_tab import WorkflowTab
from widgets.spacetime.controls import ObjectBox, SessionBox, SweepBox
from widgets.spacetime.live_view import (DISPLAY_INTERVAL_MS, DisplayPacer, LiveImageView,
                                         StackFrames)
from widgets.spacetime.params_panel import DetectionParamsPanel
from widgets.spacetime.points_view import PointsPage
from widgets.spacetime.views import SpaceTimeViews

BUSY_SWEEPING = (SpaceTimeState.SWEEPING, SpaceTimeState.FINISHING)


class SpaceTimeTab(WorkflowTab):
    key = "spacetime"
    title = "Space-time viewer"
    summary = ("Watch the space-time stack form while the laser sweeps, detect the surface by "
               "its space-time gradient, and turn sweeps from several orientations into a mesh.")
    roles = ("camera", "sheet_projector", "turntable")
    seed_sections = "seed §3.4.4–3.6"
    body_expands = True

    def build_body(self) -> QWidget:
        context = self.context
        self.params_panel = DetectionParamsPanel()
        self.model = SpaceTimeWorkflow(context.studio, context.jobs,
                                       sessions_root=context.sessions_folder,
                                       params=self.params_panel.params(), owner=self.title)
        self.view = LiveImageView()
        self.view.setMinimumSize(160, 120)
        self.view.set_waiting_text(self.model.waiting_text)    # e.g. the rig preparing an angle
        self.views = SpaceTimeViews()
        self.points_page = PointsPage(context.jobs)
        self.pages = QTabWidget()
        self.pages.addTab(self.views, "Space-time")
        self.pages.addTab(self.view, "Camera")
        self.pages.addTab(self.points_page, "3D points")
        self.t_slider = QSlider(Qt.Horizontal)
        self.t_slider.setRange(0, 0)
        self.t_label = QLabel("t: —")
        self.status_label = QLabel("no stack yet: start a sweep or open a session")
        self.status_label.setWordWrap(True)
        self.sweep_box, self.session_box, self.object_box = SweepBox(), SessionBox(), ObjectBox()
        body = QWidget()
        layout = QHBoxLayout(body)
        layout.addWidget(self._viewer(), 3)
        layout.addWidget(self._controls(), 1)
        self._follow = True                 # the t cursor follows the newest frame
        self._start_at_zero = False         # the next stack shown starts at t = 0
        self._shown_stack = None
        self.cursor_frames = StackFrames(self._cursor)
        self.pacer = DisplayPacer()
        self.refresh_timer = QTimer(self)
        self.refresh_timer.setInterval(DISPLAY_INTERVAL_MS)
        self.refresh_timer.timeout.connect(self.refresh)
        self._points_timer = QTimer(self)   # one triangulation for a burst of changes
        self._points_timer.setSingleShot(True)
        self._points_timer.timeout.connect(self.model.request_points)
        self._connect()
        self._show_state(self.model.state)
        self._show_calibration(*self.model.calibration_summary())
        return body

    # layout ------------------------------------------------------------------------------------
    def _viewer(self) -> QWidget:
        viewer = QWidget()
        column = QVBoxLayout(viewer)
        column.setContentsMargins(0, 0, 0, 0)
        column.addWidget(self.pages, 1)
        slider_row = QHBoxLayout()
        slider_row.addWidget(self.t_label)
        slider_row.addWidget(self.t_slider, 1)
        column.addLayout(slider_row)
        column.addWidget(self.status_label)
        return viewer

    def _controls(self) -> QWidget:
        panel = QWidget()
        column = QVBoxLayout(panel)
        for box in (self.sweep_box, self.session_box, self.params_panel, self.object_box):
            column.addWidget(box)
        column.addStretch(1)
        scroll = QScrollArea()          # the controls never force the window taller
        scroll.setWidgetResizable(True)
        scroll.setWidget(panel)
        scroll.setMinimumWidth(panel.sizeHint().width() + 20)
        return scroll

    def _connect(self) -> None:
        sweep, session, obj, model = self.sweep_box, self.session_box, self.object_box, self.model
        sweep.start_button.clicked.connect(self.start_sweep)
        sweep.stop_button.clicked.connect(model.stop_sweep)
        sweep.live_button.toggled.connect(self.set_live)
        session.open_button.clicked.connect(lambda: self.open_session(session.ask_session()))
        session.orientation_combo.activated.connect(
            lambda i: self.open_session(model.sweep.session if model.sweep else None, i))
        session.calibration_button.clicked.connect(
            lambda: self.choose_calibration(session.ask_calibration()))
        obj.mount_button.clicked.connect(self.mount_object)
        self.params_panel.params_changed.connect(model.set_params)
        self.params_panel.file_message.connect(self._show_file_message)
        self.t_slider.valueChanged.connect(self._t_moved)
        self.views.cursor_moved.connect(lambda *_: self.refresh(force=True))
        self.pages.currentChanged.connect(self._page_changed)
        # some of these fire on the thread where another tab took the camera or set the
        # calibration: every model signal reaches the widgets through the GUI thread
        for signal, slot in ((model.state_changed, self._show_state),
                             (model.live_changed, self._show_live),
                             (model.message, self._show_message),
                             (model.session_changed, self._show_session),
                             (model.result_changed, self._show_result),
                             (model.calibration_status, self._show_calibration),
                             (model.points_changed, self.points_page.show_points),
                             (model.object_status, self._show_object_status)):
            signal.connect(on_gui_thread(slot, owner=self))

    # intents -----------------------------------------------------------------------------------
    def start_sweep(self):
        """Start a sweep with the box's sheets and angle; the job (None when refused)."""
        box = self.sweep_box
        return self.model.start_sweep(box.sheets_spin.value(),
                                      math.radians(box.angle_spin.value()))

    def open_session(self, folder, orientation: int = 0):
        """Open one orientation of a session; the job (None when refused)."""
        return self.model.open_session(folder, orientation)

    def choose_calibration(self, path):
        """Make ``path`` the studio's calibration; the job (None without a path)."""
        return None if not path else self.model.choose_calibration(path)

    def set_live(self, on: bool):
        return self.model.start_live() if on else self.model.stop_live()

    def mount_object(self):
        box = self.object_box
        return self.model.mount_object(box.object_spec(), size_mm=box.size_spin.value(),
                                       mode=box.mode_combo.currentText())

    # what the model announces ----------------------------------------------------------------
    def _show_state(self, _state=None) -> None:
        state = self.model.state
        sweeping = state in BUSY_SWEEPING
        box = self.sweep_box
        box.start_button.setEnabled(not sweeping)
        box.stop_button.setEnabled(state is SpaceTimeState.SWEEPING)
        box.live_button.setEnabled(not sweeping)
        self.session_box.open_button.setEnabled(not sweeping)
        self.object_box.mount_button.setEnabled(state is not SpaceTimeState.SWEEPING)
        if state is SpaceTimeState.SWEEPING:      # a sweep's stack follows its newest frame
            self._follow, self._start_at_zero = True, False
        elif state is SpaceTimeState.LOADING:     # an opened session's starts at t = 0
            self._start_at_zero = True
        if state is not SpaceTimeState.EMPTY and not self.refresh_timer.isActive():
            self.refresh_timer.start()
        self._choose_camera_source()

    def _show_live(self, _live=None) -> None:
        button = self.sweep_box.live_button
        button.blockSignals(True)
        button.setChecked(self.model.live is LiveView.ON)
        button.blockSignals(False)
        self._choose_camera_source()

    def _choose_camera_source(self) -> None:
        """The live stream, the sweep's newest frame, else the stack's frame at the t cursor."""
        source = self.model.camera_frames() or self.cursor_frames
        if source is not self.view.source:
            self.view.set_source(source)

    def _show_message(self, text: str, is_error: bool) -> None:
        self.status_label.setText(text)
        if is_error:
            self.context.notifier.error(text, source=self.title)

    def _show_session(self, text: str) -> None:
        self.sweep_box.session_label.setText(text)
        sweep = self.model.sweep
        if sweep is not None and not self.model.recording:
            self.session_box.show_orientations(sweep.orientations_deg, sweep.orientation)

    def _show_result(self) -> None:
        stack = self.model.stack
        if stack is not self._shown_stack:
            self._shown_stack = stack
            self.view.set_source(self.model.camera_frames() or self.cursor_frames)
            if self._start_at_zero:
                self._follow = self._start_at_zero = False
                self.t_slider.blockSignals(True)
                self.t_slider.setValue(0)
                self.t_slider.blockSignals(False)
        self.refresh(force=True)
        self._update_points()

    def _show_calibration(self, text: str, usable: bool) -> None:
        self.session_box.calibration_label.setText(text)
        self.points_page.set_message("" if usable else text)
        self._update_points()

    def _show_file_message(self, text: str, is_error: bool) -> None:
        if is_error:                          # the panel shows it; errors also go to the notifications
            self.context.notifier.error(text, source=self.title)

    def _show_object_status(self, text: str, is_error: bool) -> None:
        self.object_box.object_status.setText(text)
        if is_error:
            self.context.notifier.error(text, source=self.title)

    # display -------------------------------------------------------------------------------------
    def _t_moved(self, value: int) -> None:
        stack = self.model.stack
        self._follow = stack is None or value >= stack.count - 1
        self.refresh(force=True)

    def current_t(self) -> int | None:
        stack = self.model.stack
        if stack is None or stack.count == 0:
            return None
        return stack.count - 1 if self._follow else min(self.t_slider.value(), stack.count - 1)

    def _cursor(self):
        t = self.current_t()
        return None if t is None else (self.model.stack, self.model.sweep, t)

    def refresh(self, force: bool = False) -> None:
        """Redraw the views from the stack (timer, GUI rate)."""
        model = self.model
        stack = model.stack
        if stack is None:
            waiting = model.waiting_text() if model.recording else None
            if waiting:                           # no first frame yet: say what it waits for
                self.status_label.setText(waiting)
            return
        snapshot = stack.snapshot()
        if not force and snapshot.frames == self.views.shown_frames and not model.recording \
                and model.depth is not None:
            return
        if snapshot.frames:
            self.t_slider.blockSignals(True)
            self.t_slider.setRange(0, snapshot.frames - 1)
            if self._follow:
                self.t_slider.setValue(snapshot.frames - 1)
            self.t_slider.blockSignals(False)
        t = self.current_t()
        depth = model.depth if model.depth is not None else snapshot.depth
        started = time.perf_counter()
        self.views.show(stack, depth, t)
        cost_s = time.perf_counter() - started + self.views.graphics.paint_s
        interval = self.pacer.interval_ms(cost_s, recording=model.recording)
        if interval != self.refresh_timer.interval():
            self.refresh_timer.setInterval(interval)
        if t is not None:
            self.t_label.setText(f"t: {t} / {stack.capacity - 1}")
        if model.recording:
            self.status_label.setText(model.waiting_text()
                                      or describe_progress(snapshot, stack.capacity))

    # 3D ------------------------------------------------------------------------------------------
    def _page_changed(self, index: int) -> None:
        if self.pages.widget(index) is self.points_page:
            self.points_page.ensure_view()
            self._update_points()

    def _update_points(self) -> None:
        """Triangulate again (once for a burst of changes) while the 3D view exists."""
        if self.points_page.view3d is not None:
            self._points_timer.start(0)

    # lifetime and settings ---------------------------------------------------------------------
    def closeEvent(self, event) -> None:  # noqa: N802 (Qt)
        self.model.close()
        self.refresh_timer.stop()
        self._points_timer.stop()
        self.points_page.close_view()
        super().closeEvent(event)

    def save_settings(self, settings: QSettings) -> None:
        self.params_panel.save_settings(settings)
        current = self.context.studio.calibration
        settings.setValue("calibration", str(current.path) if current else "")
        settings.setValue("sheets", self.sweep_box.sheets_spin.value())
        obj = self.object_box
        settings.setValue("object", obj.object_combo.currentText())
        settings.setValue("size_mm", obj.size_spin.value())
        settings.setValue("mode", obj.mode_combo.currentText())

    def restore_settings(self, settings: QSettings) -> None:
        self.sweep_box.sheets_spin.setValue(int(settings.value("sheets", 256)))
        obj = self.object_box
        name = settings.value("object", "sphere")
        if name in BUILTIN_SHAPES:
            obj.object_combo.setCurrentText(name)
        obj.size_spin.setValue(float(settings.value("size_mm", 40.0)))
        obj.mode_combo.setCurrentText(settings.value("mode", "surface"))
        self.params_panel.restore_settings(settings)
        self.model.set_params(self.params_panel.params())
        path = settings.value("calibration", "")
        if path and Path(path).is_file() and self.context.studio.calibration is None:
            self.choose_calibration(path)
