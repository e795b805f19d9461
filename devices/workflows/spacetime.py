"""The space-time viewer's workflow (seed §3.4.4–3.6), Qt-free: stack, sweeps, sessions, points.

`SpaceTimeWorkflow` owns the space-time stack the viewer shows and everything that fills or
reads it:

- a *sweep* runs the ``sweep`` plan into a new session (`devices.acquisition.start_session`);
  a hook on the plan's thread copies every frame into a preallocated `SpaceTimeStack`, whose
  streaming detector grows the depth map a few frames behind; when the plan ends the detector
  is flushed (FINISHING) and the filtered depth map shown (READY);
- *opening a session* reads one orientation's sweep through the session reader into a new
  stack (LOADING); the stack shown before stays until the new one is complete, so a session
  that turns out damaged (a frame missing or corrupt) is refused with the frame's index and
  leaves the previous session on screen;
- *detection parameters* re-run the detection on the stack (DETECTING): a newer change
  cancels a stale run, a change during a sweep or a load is applied when it ends;
- the *calibration* is the studio's current one (`StudioState.calibration`), checked against
  the stack's resolution and sheet count (`calibration_mismatch`); its laser field feeds the
  detections that start after it was chosen, its rays triangulate the depth map to points;
- the *live view* streams the camera through `StudioState.streams` (a live view of another tab
  is taken over; a plan anywhere takes the camera back, and the view is told);
- on the virtual rig, an object is mounted on the turntable (stored with every sweep).

The stack workflow is `state` (`SpaceTimeState`); the live view is a second, independent state
(`LiveView`) because the camera can stream while a stack is browsed or re-detected. Long work
runs through the `Jobs` port; its callbacks, and so the model's signals, arrive on the model's
thread — except ``live_changed``/``live_taken``/``calibration_status``/``points_changed``, which
may fire on the thread where another owner took the camera or the calibration was set: a view
connects them (it may connect all) through a GUI-thread bridge.
"""
from __future__ import annotations

import enum
import threading
from pathlib import Path
from typing import Any

import numpy as np

from devices.acquisition import AcquisitionError, start_session
from devices.plans.library import PlanError, dry_run, make_plan
from devices.workflows.events import Signal
from devices.workflows.jobs import Jobs
from devices.workflows.plan_run import (LatestFrame, PlanRun, activity_text, device_activity,
                                        submit_plan_run)
from devices.workflows.studio import CurrentCalibration, StudioState
from processing.calibration.compatibility import (calibration_mismatch, session_mode,
                                                  session_sheet_count)
from processing.io.session import FrameError, SessionError
from processing.mesh.depth_points import triangulate_depth
from processing.mesh.session_sweep import LoadedSweep, Sweep, SweepError, load_sweep
from processing.spacetime import DetectionParams
from processing.spacetime.stack import SpaceTimeStack, StackSnapshot, detect_in_stack

SWEEP_ROLES = ("camera", "sheet_projector", "turntable")


class SpaceTimeState(enum.Enum):
    EMPTY = "empty"              # no stack yet
    SWEEPING = "sweeping"        # a sweep records into a session and the stack
    FINISHING = "finishing"      # the sweep ended; its live detector is flushed
    LOADING = "loading"          # a session is read into a new stack (the old one stays shown)
    READY = "ready"              # a stack and its depth map
    DETECTING = "detecting"      # the detection runs again with other parameters


class LiveView(enum.Enum):
    OFF = "off"
    ON = "on"                    # the camera streams into `SpaceTimeWorkflow.live_frames`


def describe_result(depth: np.ndarray | None, frames: int, params: DetectionParams,
                    dark: bool) -> str:
    """The status line for a detection result on ``frames`` frames (``dark``: all zeros)."""
    if depth is None:
        return f"{frames} frame(s): detection needs at least 3 frames"
    points = int(np.isfinite(depth).sum())
    if dark:
        return (f"the sweep is all dark ({frames} frames of zeros): laser off or the camera "
                "capped? No surface to show")
    if points == 0 and params.mode == "peak":
        size = (f" in segments of at least n_min = {params.n_min} pixels"
                if params.n_min > 1 else "")
        return (f"no surface found in {frames} frames in peak mode: no stripe brighter than "
                f"the background by peak_contrast = {params.peak_contrast:g} counts{size}: "
                f"lower peak_contrast{' or n_min' if size else ''}, or is it a FIRS sweep (the "
                "sheet cut off at the surface)? Then use edge mode")
    if points == 0:
        return (f"no surface found in {frames} frames with θ_t = {params.theta_t:g}, θ_u = "
                f"{params.theta_u:g}, n_min = {params.n_min}: loosen θ_t / θ_u or lower n_min")
    return (f"{points} surface points ({100 * points / depth.size:.1f} % of the pixels) in "
            f"{frames} frames")


def describe_progress(snapshot: StackSnapshot, capacity: int) -> str:
    """The status line while a sweep records."""
    return (f"sweep running: {snapshot.frames} of {capacity} frames, detection at frame "
            f"{snapshot.frames_detected}, {snapshot.points} surface points so far")


class SpaceTimeWorkflow:
    """The space-time viewer's state and decisions (see the module docstring).

    Parameters
    ----------
    studio
        The shared studio state (devices, current calibration, camera streams).
    jobs
        Where long work runs (`widgets.common.jobs.TaskJobs` in the studio, `ThreadJobs`).
    sessions_root
        The user's sessions folder (None: the default, `devices.acquisition.sessions_root`).
    params
        The initial detection parameters.
    owner
        The live view's name towards `CameraStreams` (the tab's title).
    """

    SWEEP_NAME = "Space-time sweep"

    def __init__(self, studio: StudioState, jobs: Jobs, *, sessions_root=None,
                 params: DetectionParams | None = None, owner: str = "Space-time viewer"):
        self.studio, self.jobs, self.sessions_root, self.owner = studio, jobs, sessions_root, owner
        self.state = SpaceTimeState.EMPTY
        self.live = LiveView.OFF
        self.params = params or DetectionParams()
        self.sweep: Sweep | None = None          # where the stack's frames come from
        self.depth: np.ndarray | None = None     # the stack's filtered depth map
        self.points: np.ndarray | None = None    # the depth map triangulated (object frame, mm)
        self.run: PlanRun | None = None          # the sweep's run while it records
        self.live_frames = LatestFrame()
        self._stack: SpaceTimeStack | None = None
        self._result_params: DetectionParams | None = None     # what `depth` was detected with
        self._job: Any = None                    # the job of the current state, if any
        self._token: object | None = None        # identifies that job's callbacks
        self._live_token: object | None = None
        self._live_lock = threading.Lock()       # orders start/stop of this view's stream
        self._lock = threading.RLock()           # live state: also changed by other threads
        self.state_changed = Signal("spacetime.state_changed")        # (SpaceTimeState)
        self.live_changed = Signal("spacetime.live_changed")          # (LiveView)
        self.live_taken = Signal("spacetime.live_taken")              # (new owner)
        self.message = Signal("spacetime.message")                    # (text, is_error)
        self.session_changed = Signal("spacetime.session_changed")    # (text)
        self.result_changed = Signal("spacetime.result_changed")      # () stack or depth
        self.calibration_status = Signal("spacetime.calibration")     # (text, usable)
        self.points_changed = Signal("spacetime.points_changed")      # (points or None)
        self.object_status = Signal("spacetime.object_status")        # (text, is_error)
        studio.streams.taken.connect(self._stream_taken)
        studio.calibration_changed.connect(self._calibration_changed)

    # what the views read -------------------------------------------------------------------
    @property
    def stack(self) -> SpaceTimeStack | None:
        """The stack shown (during a sweep: the one filling, once its first frame arrived)."""
        return self._stack

    @property
    def recording(self) -> bool:
        return self.state is SpaceTimeState.SWEEPING

    def camera_frames(self) -> LatestFrame | None:
        """What the camera page shows: the live stream, the sweep's newest frame, or None —
        then the stack's frame at the t cursor."""
        if self.live is LiveView.ON:
            return self.live_frames
        if self.state is SpaceTimeState.SWEEPING and self.run is not None:
            return self.run.latest_frame
        return None

    def waiting_text(self) -> str | None:
        """What the camera page waits for, or ``None`` (the views' timers ask; any thread): the
        sweep's activity while it records, or, in the live view, what the camera says it is
        busy with ("waiting for the camera: the virtual rig is preparing the 0° view (45 %)")."""
        run = self.run
        if self.state is SpaceTimeState.SWEEPING and run is not None:
            return run.activity
        if self.live is not LiveView.ON:
            return None
        manager = self.studio.manager
        camera = manager.device("camera") if manager.available("camera") else None
        busy = device_activity(camera)
        return None if busy is None else f"waiting for the camera: {activity_text(busy)}"

    # state ------------------------------------------------------------------------------------
    def _set_state(self, state: SpaceTimeState) -> None:
        self.state = state
        self.state_changed.emit(state)

    def _resting_state(self) -> SpaceTimeState:
        return SpaceTimeState.READY if self._stack is not None else SpaceTimeState.EMPTY

    def _new_job_token(self) -> object:
        """Cancel the current state's job (a newer intent wins); a token for the next one."""
        if self._job is not None and self._job.running:
            self._job.cancel()
        self._job, self._token = None, object()
        return self._token

    def _settle(self) -> None:
        """Back at rest: apply what waited (parameters edited during a sweep, a load, a run)."""
        stack = self._stack
        if self.state is SpaceTimeState.READY and stack is not None and stack.count >= 3 \
                and self.params != self._result_params:
            self._detect()

    def _error(self, text: str) -> None:
        self.message.emit(text, True)

    # sweep ------------------------------------------------------------------------------------
    def start_sweep(self, sheets: int, angle_rad: float = 0.0):
        """Record a ``sheets``-frame sweep at turntable ``angle_rad`` into a new session and the
        stack; returns the job (None when refused, with a message why)."""
        if self.state in (SpaceTimeState.SWEEPING, SpaceTimeState.FINISHING):
            self.message.emit("a sweep is running: wait until it ends", False)
            return None
        spec = {"name": "sweep", "params": {"sheets": int(sheets), "angles_rad": [angle_rad]}}
        try:
            roles = dry_run(make_plan(spec)).roles
        except PlanError as exc:
            self._error(f"sweep not started: {exc}")
            return None
        manager = self.studio.manager
        missing = [r for r in sorted(roles) if not manager.available(r)]
        if missing:
            self._error(f"sweep not started: {', '.join(missing)} not connected")
            return None
        profile = manager.profile.session_mapping()
        extra = {}
        scene = self.studio.virtual_rig
        if scene is not None:     # the mounted object goes into the stored profile: resume
            setup = scene.setup()  # and the ground truth rebuild it
            profile["camera"].update(setup.camera_settings())
            extra = {"scene": setup.to_json()}
        try:
            acquisition = start_session(spec, profile, kind="sweep", root=self.sessions_root,
                                        plan_extra=extra)
        except AcquisitionError as exc:
            self._error(f"sweep not started: {exc}")
            return None
        token = self._new_job_token()
        self._stop_live_for_plan()
        self._drop_stack()
        capacity = acquisition.summary.captures
        sheet_count = session_sheet_count({"profile": acquisition.profile})
        self.sweep = Sweep(acquisition.path, 0, (float(np.degrees(angle_rad)),), angle_rad,
                           np.arange(capacity, dtype=float), sheet_count,
                           session_mode({"profile": acquisition.profile}))
        params, calibration = self.params, self.studio.calibration

        def on_frame(index: int, frame) -> None:     # the run's thread: every frame, in order
            stack = self._stack
            if stack is None:
                image = np.asarray(frame.image)
                if image.ndim != 2:
                    raise SweepError(f"{acquisition.path}: frames of shape {image.shape} are "
                                     "not monochrome")
                laser = laser_field(calibration, image.shape, sheet_count)
                stack = SpaceTimeStack(capacity, image.shape, image.dtype, params,
                                       laser_field=laser)
                self._stack = stack            # one assignment: the display sees it whole
            stack.add(index, frame.image)

        self.run = PlanRun(manager, acquisition, on_frame=on_frame)
        path = acquisition.path
        self._job = submit_plan_run(
            self.jobs, self.studio, self.run, self.SWEEP_NAME,
            on_done=lambda outcome: self._sweep_ended(token, path, outcome.status),
            on_cancelled=lambda: self._sweep_ended(token, path, "cancelled"),
            on_error=lambda exc: self._sweep_ended(token, path, "failed", exc),
            report_errors=False)
        self._set_state(SpaceTimeState.SWEEPING)
        self.session_changed.emit(f"recording into {path}")
        self.message.emit("sweep running: the depth map follows with a lag of a few frames",
                          False)
        self.result_changed.emit()
        return self._job

    def stop_sweep(self) -> None:
        if self.state is SpaceTimeState.SWEEPING and self.run is not None:
            self.run.cancel()

    def _sweep_ended(self, token, path: Path, outcome: str,
                     error: BaseException | None = None) -> None:
        if token is not self._token:
            return
        self._job, self.run = None, None
        self.session_changed.emit(f"recording into {path} — {outcome}")
        if error is not None:
            self._error(f"the sweep into {path.name} failed: {error}")
        stack = self._stack
        if stack is None:
            self._set_state(SpaceTimeState.EMPTY)
            if error is None:
                self.message.emit("the sweep recorded no frame", False)
            return
        self._set_state(SpaceTimeState.FINISHING)

        def finish():
            result = stack.finish()
            return result, not stack.data[:stack.count].any()

        self._job = self.jobs.submit(
            finish, name="Finish detection",
            on_done=lambda outcome: self._sweep_finished(token, stack, *outcome, error is None),
            on_error=lambda exc: self._detection_failed(token, exc), report_errors=False)

    def _sweep_finished(self, token, stack: SpaceTimeStack, result, dark: bool,
                        say: bool) -> None:
        if token is not self._token:
            return
        self._job = None
        self._show_result(None if result is None else result.depth, stack.params, dark,
                          say=say)

    def _show_result(self, depth, params, dark: bool, *, say: bool = True) -> None:
        stack = self._stack
        self.depth, self._result_params, self.points = depth, params, None
        self._set_state(SpaceTimeState.READY)
        if say:
            self.message.emit(describe_result(depth, stack.count, params, dark), False)
        self.result_changed.emit()
        self.points_changed.emit(None)
        self._emit_calibration_status()
        self._settle()

    def _drop_stack(self) -> None:
        old, self._stack = self._stack, None
        if old is not None:
            old.close()
        self.depth, self._result_params, self.points = None, None, None

    # detection --------------------------------------------------------------------------------
    def set_params(self, params: DetectionParams) -> None:
        """Detect with ``params`` from now on: at once at rest (a stale run is cancelled),
        after a sweep or a load when one runs."""
        self.params = params
        if self.state is SpaceTimeState.READY:
            self._settle()
        elif self.state is SpaceTimeState.DETECTING:
            self._detect()

    def _detect(self) -> None:
        stack = self._stack
        token = self._new_job_token()
        frames, params = stack.count, self.params
        data = stack.data[:frames]
        laser = laser_field(self.studio.calibration, stack.shape,
                            self.sweep.sheet_count if self.sweep else None)

        def run(control):
            result = detect_in_stack(data, params, check=control.raise_if_cancelled,
                                     progress=lambda f: control.progress(f, "detecting"),
                                     laser_field=laser)
            return result, not data.any()

        def done(outcome) -> None:
            if token is self._token:
                self._job = None
                self._show_result(outcome[0].depth, params, outcome[1])

        def cancelled() -> None:
            if token is self._token:            # cancelled from the task panel
                self._job = None
                self._set_state(SpaceTimeState.READY)
                self.message.emit("detection cancelled: the depth map shown is of the "
                                  "previous parameters", False)

        self._job = self.jobs.submit(run, name="Re-detect surface", with_control=True,
                                     on_done=done, on_cancelled=cancelled,
                                     on_error=lambda exc: self._detection_failed(token, exc),
                                     report_errors=False)
        self._set_state(SpaceTimeState.DETECTING)
        self.message.emit("detecting with the new parameters…", False)

    def _detection_failed(self, token, exc: BaseException) -> None:
        if token is self._token:
            self._job = None
            self._set_state(self._resting_state())
            self._error(f"detection failed: {exc}")

    # sessions ---------------------------------------------------------------------------------
    def open_session(self, folder, orientation: int = 0):
        """Read orientation ``orientation`` of the session ``folder`` into a new stack; the
        stack shown stays until it is complete. Returns the job (None when refused)."""
        if folder is None:
            return None
        if self.state in (SpaceTimeState.SWEEPING, SpaceTimeState.FINISHING):
            self.message.emit("a sweep is running: open the session when it ends", False)
            return None
        token = self._new_job_token()
        folder = Path(folder)
        params, calibration = self.params, self.studio.calibration

        def load(control) -> tuple[LoadedSweep, bool]:
            from processing.io.session import open_session

            try:
                reader = open_session(folder)
            except SessionError as exc:
                raise SweepError(str(exc)) from None
            shape = reader.frame_shape
            laser = (laser_field(calibration, shape, session_sheet_count(reader.attributes))
                     if shape is not None and len(shape) == 2 else None)
            loaded = load_sweep(reader, orientation, params, check=control.raise_if_cancelled,
                                progress=control.progress, laser_field=laser)
            return loaded, not loaded.stack.data.any()

        self._job = self.jobs.submit(
            load, name=f"Open {folder.name}", with_control=True,
            on_done=lambda outcome: self._session_loaded(token, *outcome, params),
            on_cancelled=lambda: self._load_failed(token, None, folder),
            on_error=lambda exc: self._load_failed(token, exc, folder), report_errors=False)
        self._set_state(SpaceTimeState.LOADING)
        self.message.emit(f"loading {folder}…", False)
        return self._job

    def _session_loaded(self, token, loaded: LoadedSweep, dark: bool,
                        params: DetectionParams) -> None:
        if token is not self._token:
            loaded.stack.close()
            return
        self._job = None
        self._drop_stack()
        self._stack, self.sweep = loaded.stack, loaded.sweep
        self.session_changed.emit(f"session {loaded.sweep.session}")
        self._show_result(loaded.stack.result.depth, params, dark)

    def _load_failed(self, token, exc: BaseException | None, folder: Path) -> None:
        if token is not self._token:
            return
        self._job = None
        self._set_state(self._resting_state())      # the previous stack is still shown
        if exc is None:
            self.message.emit(f"opening {folder.name} was cancelled", False)
            return
        if isinstance(exc, FrameError):
            self._error(f"session not opened: {exc}")
        elif isinstance(exc, (SweepError, SessionError)):
            self._error(str(exc))
        else:
            self._error(f"{folder}: the session cannot be read ({type(exc).__name__}: {exc})")
        self._settle()

    # calibration and points -------------------------------------------------------------------
    def choose_calibration(self, path) -> Any:
        """Make the file ``path`` the studio's calibration (loaded in a job); a file that is
        not a usable calibration is refused with the reason and the current one stays."""
        path = Path(path)
        previous = self.studio.calibration

        def failed(exc: BaseException) -> None:
            reason = str(exc) if str(path) in str(exc) else f"{path}: {exc}"
            reason = " ".join(reason.split())
            still = (f"still using {previous.name}" if previous is not None
                     else "no calibration in use")
            self._error(f"calibration not changed: {reason}")
            self.calibration_status.emit(f"{reason} — {still}", self.calibration_usable())

        return self.jobs.submit(lambda: self.studio.set_calibration(path),
                                name=f"Load calibration {path.name}", on_error=failed,
                                report_errors=False)

    def calibration_problem(self) -> str | None:
        """Why the studio's calibration cannot triangulate the stack (None: it can)."""
        current = self.studio.calibration
        if current is None:
            return "no calibration chosen: the 3D view needs one"
        stack, sweep = self._stack, self.sweep
        if stack is None:
            return None
        height, width = stack.shape
        return calibration_mismatch(current.calibration, resolution=(width, height),
                                    sheet_count=sweep.sheet_count if sweep else None,
                                    mode=sweep.mode if sweep else None,
                                    calibration_name=f"the calibration {current.name}")

    def calibration_usable(self) -> bool:
        return self.studio.calibration is not None and self.calibration_problem() is None

    def calibration_summary(self) -> tuple[str, bool]:
        """(what the calibration label says, whether it can triangulate the stack)."""
        problem = self.calibration_problem()
        if problem is not None:
            return problem, False
        return f"calibration {self.studio.calibration.name}", True

    def _emit_calibration_status(self) -> None:
        self.calibration_status.emit(*self.calibration_summary())

    def _calibration_changed(self, _current) -> None:     # any thread (who set it)
        self.points = None
        self._emit_calibration_status()
        self.points_changed.emit(None)

    def request_points(self):
        """Triangulate the depth map through the calibration (a job); ``points_changed`` gets
        the points. Returns the job, or None when there is nothing to triangulate."""
        current, depth, sweep = self.studio.calibration, self.depth, self.sweep
        if depth is None or sweep is None or not self.calibration_usable():
            self.points_changed.emit(None)
            return None

        def done(points: np.ndarray) -> None:
            if depth is self.depth and current is self.studio.calibration:
                self.points = points
                self.points_changed.emit(points)

        return self.jobs.submit(
            lambda: triangulate_depth(current.calibration, depth, sweep.sheets, sweep.angle_rad,
                                      sheet_count=sweep.sheet_count),
            name="Triangulate surface points", on_done=done,
            on_error=lambda exc: self._error(f"triangulation failed: {exc}"),
            report_errors=False)

    # live view --------------------------------------------------------------------------------
    def start_live(self):
        """Stream the camera into `live_frames` (another tab's live view is taken over);
        refused while a sweep records. Returns the job (None when refused)."""
        with self._lock:
            if self.live is LiveView.ON:
                return None
            if self.state in (SpaceTimeState.SWEEPING, SpaceTimeState.FINISHING):
                self.live_changed.emit(self.live)        # the view un-presses its button
                self.message.emit("the sweep uses the camera: the live view can start when "
                                  "it ends", False)
                return None
            token = self._live_token = object()
            self.live_frames = frames = LatestFrame()
            self.live = LiveView.ON
        self.live_changed.emit(LiveView.ON)
        count = [0]

        def on_frame(frame) -> None:           # the camera's thread: only the mailbox
            count[0] += 1
            frames.put(count[0], frame)

        def start() -> None:
            with self._live_lock:
                if self._live_token is token:  # not stopped meanwhile
                    self.studio.streams.start_live(self.owner, on_frame)

        def failed(exc: BaseException) -> None:
            with self._lock:
                if self._live_token is not token:
                    return
                self._live_token, self.live = None, LiveView.OFF
            self.live_changed.emit(LiveView.OFF)
            self._error(f"live view not started: {exc}")

        return self.jobs.submit(start, name="Start live view", on_error=failed,
                                report_errors=False)

    def stop_live(self):
        """Stop the live view (a job stops the stream); returns the job or None."""
        with self._lock:
            if self.live is LiveView.OFF:
                return None
            self._live_token, self.live = None, LiveView.OFF
        self.live_changed.emit(LiveView.OFF)

        def stop() -> None:
            with self._live_lock:
                self.studio.streams.stop_live(self.owner)

        return self.jobs.submit(stop, name="Stop live view",
                                on_error=lambda exc: self._error(f"live view: {exc}"),
                                report_errors=False)

    def _stop_live_for_plan(self) -> None:
        """A sweep starts: its plan takes the camera (and stops this view's stream itself)."""
        with self._lock:
            was_on = self.live is LiveView.ON
            self._live_token, self.live = None, LiveView.OFF
        if was_on:
            self.live_changed.emit(LiveView.OFF)

    def _stream_taken(self, role: str, previous: str, new: str) -> None:   # any thread
        if role != "camera" or previous != self.owner:
            return
        with self._lock:
            if self.live is LiveView.OFF:       # our own sweep, or already stopped
                return
            self._live_token, self.live = None, LiveView.OFF
        self.live_changed.emit(LiveView.OFF)
        self.live_taken.emit(new)
        self.message.emit(f"the live view stopped: {new} took the camera", False)

    # virtual rig -------------------------------------------------------------------------------
    def mount_object(self, spec: str | None, *, size_mm: float, mode: str):
        """Mount a built-in shape or a mesh file on the virtual rig's turntable (a job: meshes
        load slowly); returns the job or None when refused."""
        if self.state is SpaceTimeState.SWEEPING:
            self.object_status.emit("a sweep is recording the mounted object: mount another "
                                    "when it ends", False)
            return None
        scene = self.studio.virtual_rig
        if scene is None:
            self.object_status.emit("the camera is not the virtual rig's: there is no "
                                    "turntable to mount an object on", True)
            return None
        if not spec:
            self.object_status.emit("choose a mesh file first", False)
            return None
        name = Path(spec).name

        def mount() -> str:
            setup = scene.mount_object(spec, size_mm=size_mm, mode=mode)
            setup.mounted_mesh()                  # load and check the mesh here, not in a frame
            return setup.label

        return self.jobs.submit(
            mount, name=f"Mount {name}",
            on_done=lambda label: self.object_status.emit(
                f"mounted: {label}, {size_mm:g} mm, {mode} mode", False),
            on_error=lambda exc: self.object_status.emit(f"{name} not mounted: {exc}", True),
            report_errors=False)

    # lifetime ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the live view and any running work (the view closes)."""
        self.stop_live()
        if self._job is not None and self._job.running:
            self._job.cancel()
        if self.run is not None:
            self.run.cancel()
        self.studio.streams.taken.disconnect(self._stream_taken)
        self.studio.calibration_changed.disconnect(self._calibration_changed)


def laser_field(calibration: CurrentCalibration | None, shape: tuple[int, int],
                sheet_count: int | None) -> np.ndarray | None:
    """The calibration's per-pixel laser directions for frames of ``shape`` (V, U), if it has
    them and fits (another camera's calibration: the detector's constant direction applies)."""
    if calibration is None or calibration.calibration.laser_direction is None:
        return None
    if calibration_mismatch(calibration.calibration, resolution=(shape[1], shape[0]),
                            sheet_count=sheet_count) is not None:
        return None
    return calibration.calibration.laser_direction
