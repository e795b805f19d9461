"""The scanner calibration wizard's workflow (seed §3.4.1–3.4.3), Qt-free.

Target → capture → fit → results → accept (save) or reject → validation. `CalibrationWorkflow`
holds the wizard's state (`CalibrationState`), decides what each user action does in each
state, and runs the long work through its `Jobs`:

- the *scan mode* (`choose_mode`: surface or volume scans) picks that mode's orientations and
  exposure (`devices.plans.calibration.calibration_defaults`, the defaults of ``ltstudio
  simulate calibration --mode``) and is recorded in the capture's plan (``mode``), so the fit
  stores it in the calibration and every reader checks it;
- *Mount target* (virtual rig) configures the rig's scene in the chosen mode, then the live
  grid view streams the camera (room light on, laser off) and finds the grid on the newest
  frame at a modest rate; on a bench it says what to set up for the mode;
- *Capture* records the adaptive plan ``calibration_captures`` (probe → sheet range →
  captures, `devices.plans.calibration`) into a new session of the user's sessions folder —
  the very plan ``ltstudio simulate calibration`` runs; an interrupted capture resumes in the
  same session (`devices.acquisition.resume_session`), the fit follows by itself;
- the fit is the code of ``ltstudio calibrate scanner``; *Accept* saves the ``.npz`` and makes
  it the studio's current calibration (`StudioState.set_calibration`), so the other tabs use it;
- *Validate* scans the sphere and fits a sphere to the triangulated points.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from devices.acquisition import Acquisition, AcquisitionError, resume_session, start_session
from devices.plans.calibration import SCAN_MODES, calibration_defaults
from devices.workflows.events import Signal
from devices.workflows.jobs import Jobs
from devices.workflows.model import WorkflowModel
from devices.workflows.plan_run import (LatestFrame, PlanRun, activity_text, device_activity,
                                        submit_plan_run)
from devices.workflows.studio import StudioState, StreamBusy

TARGET_KINDS = ("dots", "chessboard")
BUILTIN_FOR_KIND = {"dots": "dots-10mm", "chessboard": "chessboard-11x6-25mm"}
ANGLE_TOLERANCE_DEG = 0.2
ROOM_LIGHT = "room"
OWNER = "Scanner calibration"
ROLES = ("camera", "sheet_projector", "turntable")


class CalibrationState(enum.Enum):
    SETUP = "setup"              # choose the target, orientations and sheets
    MOUNTING = "mounting"        # the virtual rig mounts the target
    LIVE = "live"                # live view with the detected grid (room light, laser off)
    CAPTURING = "capturing"      # the calibration plan runs: probe, then captures
    INTERRUPTED = "interrupted"  # the capture was cancelled or failed: it can resume
    FITTING = "fitting"
    RESULTS = "results"          # a fit to accept or reject
    SAVING = "saving"
    SAVED = "saved"              # accepted: the studio's current calibration
    VALIDATING = "validating"    # scanning the sphere and fitting it


#: In these states the wizard is busy: a new capture, fit or validation is refused.
BUSY = frozenset({CalibrationState.MOUNTING, CalibrationState.CAPTURING,
                  CalibrationState.FITTING, CalibrationState.SAVING, CalibrationState.VALIDATING})


class WizardError(ValueError):
    """A request the wizard cannot carry out now (the message says what to do)."""


@dataclass
class CaptureSettings:
    """What the user chose on the target page."""

    target_kind: str = "dots"
    mode: str = "surface"            # the scan geometry calibrated (SCAN_MODES)
    orientations_deg: list[float] = field(
        default_factory=lambda: list(calibration_defaults("surface").orientations_deg))
    exposure_s: float | None = None  # None: the camera's own exposure
    sheets: int = 12
    auto_range: bool = True          # probe which sheets cross the target first
    probe_sheets: int = 16
    first_sheet: int = 17
    last_sheet: int = 156


def parse_orientations(text: str) -> list[float]:
    """``"0,180"`` → [0.0, 180.0] (degrees); at least two: viewing rays need two depths."""
    try:
        values = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise WizardError(f"orientations {text!r}: expected degrees separated by commas, "
                          "e.g. 0,180") from None
    if len(values) < 2 or not all(math.isfinite(v) for v in values):
        raise WizardError("give at least two orientations, e.g. 0,180: viewing rays need the "
                          "target at two depths")
    return values


def defaults_summary(mode: str) -> str:
    """``"target at 340,320,160,140°, 20 ms exposure"``: a mode's calibration defaults."""
    defaults = calibration_defaults(mode)
    exposure = ("the camera's exposure" if defaults.exposure_s is None
                else f"{1000 * defaults.exposure_s:g} ms exposure")
    return f"target at {defaults.orientations_text}°, {exposure}"


def bench_setup_text(mode: str) -> str:
    """What to set up by hand for a ``mode`` calibration on a bench (not the virtual rig)."""
    if mode == "volume":
        return ("Volume mode: set the projector up to enter through the tank's side wall and "
                "fill the tank with the index-matched liquid; stand the target on the "
                "turntable, centred, its printed face towards the camera (the live view shows "
                "the grid it finds), then press Capture.")
    return ("Surface mode: the projector enters through the tank's front wall, the tank holds "
            "water; stand the target on the turntable, centred, its printed face towards the "
            "camera (the live view shows the grid it finds), then press Capture.")


def turntable_problem(frame_records: list[dict[str, Any]], angles_rad: list[float],
                      tolerance_deg: float = ANGLE_TOLERANCE_DEG) -> str | None:
    """Why the captures are not at the requested orientations (the turntable's reported angle
    per orientation), or ``None``."""
    reached: dict[int, float] = {}
    for record in frame_records:
        meta = record.get("metadata") or {}
        if str(meta.get("role", "")).startswith("probe"):
            continue
        extra = meta.get("camera_extra") or {}
        if "turntable_angle_rad" in extra:
            reached.setdefault(int(meta.get("angle_index", 0)), float(extra["turntable_angle_rad"]))
    for index, wanted in enumerate(angles_rad):
        got = reached.get(index)
        if got is not None and abs(math.degrees(got - wanted)) > tolerance_deg:
            return (f"the turntable did not reach {math.degrees(wanted):g}° (it was at "
                    f"{math.degrees(got):.2f}°): check that it is homed and free to turn, "
                    "then capture again")
    return None


def fit_session_folder(folder: str | Path, target, expected_resolution: tuple[int, int] | None):
    """The fit of ``ltstudio calibrate scanner`` on a session; returns (fit, report)."""
    from processing.calibration.captures import load_session_captures
    from processing.calibration.errors import CalibrationError
    from processing.calibration.session_fit import fit_captures, fit_report

    captures = load_session_captures(folder)
    if expected_resolution is not None and captures.resolution != tuple(expected_resolution):
        width, height = captures.resolution
        raise CalibrationError(f"the session's frames are {width}×{height} but the camera is "
                               f"{expected_resolution[0]}×{expected_resolution[1]}: mismatched "
                               "resolution; capture again with this camera")
    fit = fit_captures(captures, target=target, source=str(folder))
    return fit, fit_report(fit, captures)


class CalibrationWorkflow(WorkflowModel):
    """The wizard's model: state, decisions and background work (see the module docstring).

    Signals: ``state_changed(state)``, ``message(text, is_error)``, ``failed(stage, text)``
    (stage: setup, live, capture, fit, save, validation), ``progress(fraction, text)``, ``grid_detected(detection, text)``, ``fitted(fit, report)``, ``saved(path)``,
    ``validated(report)``, ``source_changed()`` (the frame source of the view changed).
    """

    BUSY_STATES = BUSY
    INTERRUPTED_STATE = CalibrationState.INTERRUPTED

    def __init__(self, studio: StudioState, jobs: Jobs, *, sessions_root: str | None = None):
        super().__init__("calibration", CalibrationState.SETUP, studio, jobs,
                         sessions_root=sessions_root)
        self.settings = CaptureSettings()
        self.grid_detected = Signal("calibration.grid_detected")
        self.fitted = Signal("calibration.fitted")
        self.saved = Signal("calibration.saved")
        self.validated = Signal("calibration.validated")
        self.source_changed = Signal("calibration.source_changed")
        self.target = None                        # TargetDefinition of the capture
        self.fit = None
        self.report: dict[str, Any] | None = None
        self.validation: dict[str, Any] | None = None
        self.saved_path: Path | None = None
        self.live = LatestFrame()                 # the live grid view's frames
        self.frame_source: LatestFrame = self.live
        self.source_generation = 0
        self._live_target = None
        self._live_count = 0
        self._angles_rad: list[float] = []
        self._detecting = False
        self._last_detected = -1
        self._resume_after: CalibrationState | None = None
        studio.streams.taken.connect(self._stream_taken)

    # state -------------------------------------------------------------------------------------
    @property
    def live_running(self) -> bool:
        return self.studio.streams.live_owner() == OWNER

    def waiting_text(self) -> str | None:
        """What the capture page's image waits for, or ``None`` (its timer asks; any thread):
        the running plan's activity, or, in the live view, what the camera says it is busy
        with ("waiting for the camera: the virtual rig is preparing the 0° view (45 %)")."""
        run = self._run
        if run is not None:
            return run.activity
        if self.frame_source is not self.live:
            return None
        busy = device_activity(self._device("camera"))
        return None if busy is None else f"waiting for the camera: {activity_text(busy)}"

    # devices -------------------------------------------------------------------------------------
    def _device(self, role: str):
        manager = self.studio.manager
        return manager.device(role) if manager.available(role) else None

    def target_definition(self, kind: str | None = None):
        """The target of ``kind`` (default: the chosen one): the rig's own on the virtual rig."""
        from processing.calibration.targets import definition_from_rig_target, load_target
        from processing.rig.target import CalibrationTarget

        kind = kind or self.settings.target_kind
        if kind not in TARGET_KINDS:
            raise WizardError(f"target must be one of {', '.join(TARGET_KINDS)}, not {kind!r}")
        if self.studio.virtual_rig is not None:
            return definition_from_rig_target(CalibrationTarget(kind=kind).to_json())
        return load_target(BUILTIN_FOR_KIND[kind])

    def _require_devices(self) -> None:
        missing = [role for role in ROLES if self._device(role) is None]
        if missing:
            raise WizardError(f"connect the {', '.join(r.replace('_', ' ') for r in missing)} "
                              "first")

    # step 1: scan mode, mount and live grid ----------------------------------------------------
    def choose_mode(self, mode: str) -> bool:
        """Calibrate for ``mode`` scans ("surface"/"volume"): its default orientations and
        exposure replace the settings' (`calibration_defaults`); a target the virtual rig
        shows is mounted again in that mode's scene. False (with the reason) while busy."""
        if mode not in SCAN_MODES:
            self._fail(f"scan mode must be one of {', '.join(SCAN_MODES)}, not {mode!r}")
            return False
        if self.busy:
            self._fail(f"the wizard is {self.state.value}: choose the mode when it is done")
            return False
        defaults = calibration_defaults(mode)
        settings = self.settings
        settings.mode = mode
        settings.orientations_deg = list(defaults.orientations_deg)
        settings.exposure_s = defaults.exposure_s
        self._say(f"{mode} mode: {defaults_summary(mode)}")
        scene = self.studio.virtual_rig
        if scene is not None and scene.setup().target is not None and \
                scene.setup().mode != mode:
            self.mount_target()                 # the live view shows the new mode's scene
        return True

    def mode_text(self) -> str:
        """What the target page says about the chosen mode: the virtual rig mounts the target
        in that mode's scene, or (a bench) what to set up by hand."""
        from processing.calibration.compatibility import MODE_GEOMETRY

        mode = self.settings.mode
        defaults_text = f"defaults: {defaults_summary(mode)}"
        if self.studio.virtual_rig is None:
            return f"{bench_setup_text(mode)} ({defaults_text})"
        return (f"{mode.capitalize()} mode ({MODE_GEOMETRY[mode]}): Mount target puts the "
                f"target in the virtual rig's {mode}-mode tank ({defaults_text}).")

    def mount_target(self) -> None:
        """Mount the chosen target in the chosen mode's scene (virtual rig), then show the live
        grid; on a bench, say what to set up for the mode."""
        if self.busy:
            return
        scene = self.studio.virtual_rig
        mode = self.settings.mode
        if scene is None:
            self._say(bench_setup_text(mode))
            self.start_live_grid()
            return
        from processing.calibration.compatibility import MODE_GEOMETRY
        from processing.rig.target import CalibrationTarget

        kind = self.settings.target_kind
        previous = self.state

        def mount() -> str:
            scene.configure(replace(scene.setup(), target=CalibrationTarget(kind=kind),
                                    mode=mode))
            return kind

        def mounted(kind: str) -> None:
            self._set_state(previous)
            self._say(f"{kind} target mounted on the turntable, {mode} mode "
                      f"({MODE_GEOMETRY[mode]}): check the grid in the live view, then capture")
            self.start_live_grid()

        self._set_state(CalibrationState.MOUNTING)
        self.jobs.submit(mount, name=f"Mount {kind} target", on_done=mounted,
                         on_error=lambda exc: self._fail(f"mounting failed: {exc}", previous),
                         report_errors=False)

    def start_live_grid(self) -> bool:
        """Stream the camera (room light on, laser off) for the live grid view."""
        camera = self._device("camera")
        if camera is None:
            self._fail("no camera is connected: connect the camera")
            return False
        if self.live_running or self.state is CalibrationState.CAPTURING:
            return True
        try:
            self._live_target = self.target_definition()
        except (WizardError, ValueError) as exc:
            self._fail(str(exc))
            return False
        light, projector = self._device("light_selector"), self._device("sheet_projector")

        def on_frame(frame) -> None:               # camera thread: only the mailbox
            self._live_count += 1
            self.live.put(self._live_count, frame)

        def start() -> None:
            if projector is not None:
                projector.set_laser(False)
            if light is not None and ROOM_LIGHT in tuple(light.sources):
                light.select(ROOM_LIGHT)
            self.studio.streams.start_live(OWNER, on_frame)

        def started(_result) -> None:
            if self.state is CalibrationState.SETUP:
                self._set_state(CalibrationState.LIVE)
            self.state_changed.emit(self.state)     # the view shows the live button's state

        def failed(exc: BaseException) -> None:
            text = str(exc) if isinstance(exc, StreamBusy) else f"live view failed: {exc}"
            self._fail(text, stage="live")

        self._new_source(self.live)
        self.jobs.submit(start, name="Live view with grid", on_done=started, on_error=failed,
                         report_errors=False)
        return True

    def stop_live_grid(self, then=None) -> None:
        """Stop the live grid stream (in the background); ``then()`` runs once it stopped."""
        if not self.live_running:
            if self.state is CalibrationState.LIVE:
                self._set_state(CalibrationState.SETUP)
            if then is not None:
                then()
            return

        def stopped(_result) -> None:
            if self.state is CalibrationState.LIVE:
                self._set_state(CalibrationState.SETUP)
            if then is not None:
                then()

        self.jobs.submit(lambda: self.studio.streams.stop_live(OWNER), name="Stop live view",
                         on_done=stopped, report_errors=False)

    def _stream_taken(self, role: str, previous: str, new: str) -> None:
        if previous == OWNER and new != OWNER:
            # may come from a worker thread: only plain attributes change here; the view
            # polls live_running
            if self.state is CalibrationState.LIVE:
                self.state = CalibrationState.SETUP

    def _new_source(self, source: LatestFrame) -> None:
        self.frame_source = source
        self.source_generation += 1
        self._last_detected = -1
        self.source_changed.emit()

    def detect_latest_grid(self) -> None:
        """Find the grid on the newest target frame (laser off) in the background; the view's
        timer calls this at a modest rate. A result for an older source is dropped."""
        target = self.target if self.state is CalibrationState.CAPTURING else self._live_target
        if self._detecting or target is None:
            return
        index, frame = self.frame_source.get()
        if frame is None or index == self._last_detected:
            return
        extra = getattr(frame.meta, "extra", None) or {}
        if extra.get("laser_on", False):
            return
        self._last_detected, self._detecting = index, True
        bit_depth = extra.get("bit_depth")
        full_scale = float(2 ** int(bit_depth) - 1) if bit_depth else None
        image = np.asarray(frame.image)
        generation = self.source_generation

        def detect():
            from processing.calibration.scanner_fit import detect_target_grid
            return detect_target_grid(image, target, full_scale=full_scale)

        def failed(_exc) -> None:
            self._detecting = False

        self.jobs.submit(detect, name="Detect target grid",
                         on_done=lambda d: self.grid_result(d, generation), on_error=failed,
                         report_errors=False)

    def grid_result(self, detection, generation: int | None = None) -> None:
        """A grid detection finished (stale results, for another source, are dropped)."""
        self._detecting = False
        if generation is not None and generation != self.source_generation:
            return
        text = (f"grid found: {detection.points.reshape(-1, 2).shape[0]} points"
                if detection.found else f"grid not found: {detection.reason}")
        self.grid_detected.emit(detection, text)

    # step 2: capture -----------------------------------------------------------------------------
    def capture_spec(self) -> dict[str, Any]:
        """The plan the capture runs (the same as ``ltstudio simulate calibration``'s)."""
        self._require_devices()
        settings = self.settings
        angles = [math.radians(a) for a in parse_orientations(
            ",".join(str(a) for a in settings.orientations_deg))]
        target = self.target_definition()
        count = int(self._device("sheet_projector").sheet_count)
        mode = calibration_defaults(settings.mode).mode          # a known mode (PlanError)
        params: dict[str, Any] = {"sheets": int(settings.sheets), "sheet_count": count,
                                  "angles_rad": angles, "mode": mode}
        if settings.exposure_s is not None:
            params["exposure_s"] = float(settings.exposure_s)
        if settings.auto_range:
            params.update(probe_sheets=int(settings.probe_sheets), target=target.to_json())
        else:
            params.update(first_sheet=int(settings.first_sheet),
                          last_sheet=min(int(settings.last_sheet), count - 1))
        return {"name": "calibration_captures", "params": params}

    def start_capture(self) -> PlanRun | None:
        """Record the calibration plan into a new session; the fit follows by itself."""
        if self.busy:
            return self._run
        try:
            spec = self.capture_spec()
            target = self.target_definition()
            self._scene_in_mode(spec["params"]["mode"])
            acquisition = start_session(spec, self.studio.session_profile(), kind="calibration",
                                        root=self.sessions_root,
                                        plan_extra={"target": target.to_json()},
                                        attributes=self._ground_truth(spec["params"]))
        except (WizardError, AcquisitionError, ValueError) as exc:
            self._fail(str(exc) if isinstance(exc, (WizardError, AcquisitionError))
                       else f"cannot plan the capture: {exc}")
            return None
        self.target, self.session = target, acquisition.path
        self._angles_rad = list(spec["params"]["angles_rad"])
        self.fit = self.report = self.validation = None
        probing = " (probing which sheets cross the target first)" if \
            self.settings.auto_range else ""
        return self._run_capture(acquisition, f"capturing into {acquisition.path}{probing}")

    def _scene_in_mode(self, mode: str) -> None:
        """The virtual rig's scene in ``mode`` before the session stores it (its profile's
        camera settings), as mounting would leave it; what is mounted stays."""
        scene = self.studio.virtual_rig
        if scene is not None and scene.setup().mode != mode:
            scene.configure(replace(scene.setup(), mode=mode))

    def resume_capture(self) -> PlanRun | None:
        """Continue the interrupted capture at its first unfinished step, in the same session."""
        if not self.can_resume:
            return None
        try:
            self._require_devices()
            acquisition = resume_session(self.session)
        except (WizardError, AcquisitionError) as exc:
            self._fail(f"cannot resume {self.session}: {exc}", CalibrationState.INTERRUPTED)
            return None
        from processing.calibration.compatibility import session_mode
        from processing.io.session import open_session

        params = acquisition.spec.params
        self._angles_rad = [float(a) for a in params.get("angles_rad", [])]
        attributes = open_session(acquisition.path).attributes
        if self.target is None:
            from processing.calibration.captures import session_target
            self.target = session_target(attributes)
        mode = session_mode(attributes)
        if mode is not None:            # the session's mode, whatever was chosen since
            self.settings.mode = mode
            self._scene_in_mode(mode)
        done = len(acquisition.replay or ())
        return self._run_capture(acquisition, f"resuming {acquisition.path} after step {done}")

    def _run_capture(self, acquisition: Acquisition, text: str) -> PlanRun:
        run = PlanRun(self.studio.manager, acquisition)
        self._run = run
        self._set_state(CalibrationState.CAPTURING)
        self._new_source(run.latest_frame)
        self._say(text)
        submit_plan_run(self.jobs, self.studio, run, "Calibration captures",
                        on_done=self._capture_done, on_error=self._capture_failed,
                        on_cancelled=lambda: self._capture_stopped("cancelled"),
                        on_progress=lambda f, m: self.progress.emit(f, m), report_errors=False)
        return run

    def cancel_capture(self) -> None:
        self._cancel_run(CalibrationState.CAPTURING)

    def _capture_done(self, outcome) -> None:
        if not self._run_completed(outcome, self._capture_stopped):
            return
        from processing.io.session import open_session

        problem = turntable_problem(open_session(self.session).frame_records, self._angles_rad)
        if problem:
            self._fail(problem, CalibrationState.SETUP, stage="capture")
            return
        self._fit(self.session, self.target)

    def _capture_failed(self, exc: BaseException) -> None:
        self._run = None
        self._capture_stopped("failed", f"{type(exc).__name__}: {exc}")

    def _capture_stopped(self, how: str, reason: str = "") -> None:
        self._run_stopped("capture", how, reason, f"frames so far are kept in {self.session}; "
                          "press Resume to continue it, or Capture to start again",
                          stage="capture")

    def _ground_truth(self, params: dict[str, Any]) -> dict[str, Any] | None:
        scene = self.studio.virtual_rig
        if scene is None:
            return None
        from processing.rig.ground_truth import ground_truth_attributes

        camera, projector = self._device("camera"), self._device("sheet_projector")
        height, width = camera.sensor_shape
        first = projector.sheet_to_angle_rad(0)
        last = projector.sheet_to_angle_rad(projector.sheet_count - 1)
        return {"ground_truth": ground_truth_attributes(
            scene.setup(), width, height, angles_rad=params["angles_rad"],
            sheet_count=projector.sheet_count, galvo_range_rad=(first, last))}

    # step 3: fit -----------------------------------------------------------------------------------
    def start_fit(self, folder: str | Path, *, target=None) -> None:
        """Fit rays and sheets from a capture session (the wizard's own or a saved one)."""
        if self.busy:
            return
        self._fit(Path(folder), target)

    def _fit(self, folder: Path, target=None) -> None:
        camera = self._device("camera")
        expected = None
        if camera is not None:
            height, width = camera.sensor_shape
            expected = (width, height)
        previous = (self.session, self.target)
        if target is not None or folder != self.session:
            self.target = target                      # a saved session names its own target
        self.session = folder
        self._set_state(CalibrationState.FITTING)
        self._say(f"fitting rays and sheets from {folder} …")
        def failed(exc: BaseException) -> None:
            if folder != previous[0]:       # a refused session does not become the wizard's
                self.session, self.target = previous
            self._fit_failed(exc)

        self.jobs.submit(lambda: fit_session_folder(folder, self.target, expected),
                         name="Fit scanner calibration", on_done=self._fit_done,
                         on_error=failed, report_errors=False)

    def _fit_done(self, result) -> None:
        self.fit, self.report = result
        self.saved_path = None
        self._set_state(CalibrationState.RESULTS)
        warnings = "; ".join(self.report["warnings"][:2])
        self._say("fit done: check the results, then accept or reject"
                  + (f" (notes: {warnings})" if warnings else ""))
        self.fitted.emit(self.fit, self.report)

    def _fit_failed(self, exc: BaseException) -> None:
        from processing.calibration.errors import CalibrationError

        text = str(exc) if isinstance(exc, CalibrationError) else f"fit failed: {exc!r}"
        self._fail(text, CalibrationState.SETUP, stage="fit")

    # accept / reject ---------------------------------------------------------------------------------
    def accept(self, path: str | Path) -> None:
        """Save the calibration to ``path`` (atomically) and make it the studio's current one."""
        if self.fit is None or self.state not in (CalibrationState.RESULTS,
                                                  CalibrationState.SAVED):
            self._fail("nothing to save: fit a calibration first")
            return
        path = Path(str(path).strip())
        if path.suffix != ".npz":
            self._fail("the calibration file must end in .npz")
            return
        calibration = self.fit.calibration
        self._set_state(CalibrationState.SAVING)

        def save():
            from processing.calibration.calibration_file import save_calibration
            return save_calibration(path, calibration)

        def saved(written) -> None:
            self.saved_path = Path(written)
            self.studio.set_calibration(self.saved_path, calibration)
            self._set_state(CalibrationState.SAVED)
            self._say(f"calibration saved to {written}; the other tabs use it now")
            self.saved.emit(str(written))

        self.jobs.submit(save, name="Save calibration", on_done=saved,
                         on_error=lambda exc: self._fail(f"not saved: {exc}",
                                                         CalibrationState.RESULTS, stage="save"),
                         report_errors=False)

    def reject(self) -> None:
        if self.busy:
            return
        self.fit = self.report = self.validation = None
        self._set_state(CalibrationState.SETUP)
        self._say("calibration rejected: capture again (check the target and the sheet range)")

    # step 4: validation -------------------------------------------------------------------------------
    def start_validation(self, sphere_mm: float) -> None:
        """Scan the sphere (mounted by itself on the virtual rig), then fit a sphere."""
        if self.fit is None:
            self._fail("nothing to validate: fit a calibration first")
            return
        if self.busy:
            return
        try:
            self._require_devices()
        except WizardError as exc:
            self._fail(str(exc))
            return
        from processing.calibration.compatibility import calibration_mismatch, calibration_mode

        calibration = self.fit.calibration
        if calibration_mode(calibration) != "surface":
            self._fail("the sphere validation is a surface scan: check a volume-mode "
                       "calibration with a volume scan of a known object (Guided scan tab)",
                       stage="validation")
            return
        camera, projector = self._device("camera"), self._device("sheet_projector")
        height, width = camera.sensor_shape
        problem = calibration_mismatch(calibration, resolution=(width, height),
                                       sheet_count=int(projector.sheet_count),
                                       data_name="the camera's frames")
        if problem:
            self._fail(problem, stage="validation")
            return
        self._resume_after = self.state
        self._set_state(CalibrationState.VALIDATING)
        size = float(sphere_mm)
        scene = self.studio.virtual_rig
        if scene is None:
            self._scan_sphere(calibration, size, int(projector.sheet_count))
            return

        def mount() -> None:
            scene.configure(replace(scene.setup(), target=None, object="sphere", size_mm=size,
                                    mode="surface"))

        self.jobs.submit(mount, name="Mount the sphere",
                         on_done=lambda _r: self._scan_sphere(calibration, size,
                                                              int(projector.sheet_count)),
                         on_error=lambda exc: self._validation_failed(f"{exc}"),
                         report_errors=False)

    def _scan_sphere(self, calibration, size: float, sheets: int) -> None:
        spec = {"name": "sweep", "params": {"sheets": sheets, "angles_rad": [0.0]}}
        try:
            acquisition = start_session(spec, self.studio.session_profile(), kind="validation",
                                        root=self.sessions_root)
        except AcquisitionError as exc:
            self._validation_failed(str(exc))
            return
        folder = acquisition.path
        run = PlanRun(self.studio.manager, acquisition)
        self._run = run
        self._new_source(run.latest_frame)
        self._say(f"scanning the sphere into {folder} …")

        def scanned(outcome) -> None:
            self._run = None
            if not outcome.completed:
                self._validation_failed(f"validation scan {outcome.status}")
                return

            def fit_sphere():
                from processing.calibration.validation import validate_scan_session
                return validate_scan_session(folder, calibration, true_radius_mm=0.5 * size,
                                             with_residuals=True)

            self.jobs.submit(fit_sphere, name="Fit the validation sphere",
                             on_done=self._validation_done,
                             on_error=lambda exc: self._validation_failed(_calibration_text(
                                 exc, "validation failed")), report_errors=False)

        submit_plan_run(self.jobs, self.studio, run, "Validation scan", on_done=scanned,
                        on_error=lambda exc: self._validation_failed(f"validation scan failed: "
                                                                     f"{exc}"),
                        on_cancelled=lambda: self._validation_failed("validation scan cancelled"),
                        on_progress=lambda f, m: self.progress.emit(f, m), report_errors=False)

    def _validation_done(self, report: dict[str, Any]) -> None:
        self.validation = report
        self._set_state(self._resume_after or CalibrationState.RESULTS)
        self._say("validation done")
        self.validated.emit(report)

    def _validation_failed(self, text: str) -> None:
        self._run = None
        self._fail(text, self._resume_after or CalibrationState.RESULTS, stage="validation")


def _calibration_text(exc: BaseException, what: str) -> str:
    from processing.calibration.errors import CalibrationError

    return str(exc) if isinstance(exc, CalibrationError) else f"{what}: {exc!r}"
