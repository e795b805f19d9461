"""The guided scan (issue 13), Qt-free: from the mounted object to the merged model.

`ScanWorkflow` holds a scan's settings (`ScanSettings`: mode, object, orientations, sheets,
detection and volume parameters, where results go) and takes it through its states:

- SETUP: the settings and the studio's calibration, checked against the scan by
  `scan_results.scan_calibration_problem` (camera resolution, sheet count, mode);
- SCANNING: every orientation as ONE resumable session of the ``sweep`` plan (its
  ``angles_rad``); on the virtual rig the object is mounted first and stored with the session.
  A hook copies each frame into the current orientation's `SpaceTimeStack`
  (`sweep_view`), which the view shows as the live space-time view of the current sweep;
- INTERRUPTED: a stopped or failed scan keeps its frames; `resume_scan` continues it after its
  last stored step (the virtual rig's object is mounted again from the session);
- RECONSTRUCTING: `scan_results.reconstruct_scan` in a job (progress, cancel: a cancelled
  reconstruction writes nothing);
- RESULT: a `ScanResult` (merged mesh with coverage and holes, or the volume), written beside
  the session (or into ``settings.output_folder``); `export` writes it again as another file;
  `open_scan` reopens a recorded scan and `reconstruct` runs again with other parameters.

Callbacks and so the signals arrive on the model's thread (the `Jobs` port's owner), except
``calibration_changed`` forwarded from the studio (any thread): a view connects through a
GUI-thread bridge.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from devices.acquisition import resume_session, start_session
from devices.errors import DeviceError
from devices.workflows.events import Signal
from devices.workflows.jobs import Jobs
from devices.workflows.model import WorkflowModel
from devices.workflows.plan_run import PlanRun, submit_plan_run
from devices.workflows.scan_results import (ScanError, ScanResult, check_session,
                                            export_result, reconstruct_scan,
                                            scan_calibration_problem)
from devices.workflows.scan_settings import ScanSettings
from devices.workflows.studio import StudioState
from processing.calibration.compatibility import session_sheet_count
from processing.spacetime.stack import SpaceTimeStack


class ScanState(enum.Enum):
    SETUP = "setup"                    # settings, calibration
    PREPARING = "preparing"            # mounting the object, creating (or reopening) the session
    SCANNING = "scanning"              # the sweep plan records every orientation
    INTERRUPTED = "interrupted"        # stopped or failed: the frames are kept, it can resume
    RECONSTRUCTING = "reconstructing"  # the reconstruction job runs
    RESULT = "result"                  # a reconstructed scan


BUSY = frozenset({ScanState.PREPARING, ScanState.SCANNING, ScanState.RECONSTRUCTING})


@dataclass
class SweepView:
    """The current sweep's stack (what the live space-time view shows)."""

    stack: SpaceTimeStack
    orientation: int                  # index into the scan's orientations
    angle_deg: float


class ScanWorkflow(WorkflowModel):
    """The guided scan's state and decisions (see the module docstring).

    Signals (besides `WorkflowModel`'s): ``settings_changed(settings)``,
    ``calibration_status(text, usable)``, ``sweep_started(SweepView)``,
    ``result_ready(ScanResult)``, ``exported(path)``, ``session_changed(path or None)``.
    """

    BUSY_STATES = BUSY
    INTERRUPTED_STATE = ScanState.INTERRUPTED
    NAME = "Guided scan"

    def __init__(self, studio: StudioState, jobs: Jobs, *, sessions_root: str | None = None,
                 settings: ScanSettings | None = None):
        super().__init__("scan", ScanState.SETUP, studio, jobs, sessions_root=sessions_root)
        self.settings = settings or ScanSettings()
        self.result: ScanResult | None = None
        self.sweep_view: SweepView | None = None
        self._recon_job = None
        self.settings_changed = Signal("scan.settings_changed")
        self.calibration_status = Signal("scan.calibration_status")
        self.sweep_started = Signal("scan.sweep_started")
        self.result_ready = Signal("scan.result_ready")
        self.exported = Signal("scan.exported")
        self.session_changed = Signal("scan.session_changed")
        studio.calibration_changed.connect(self._calibration_changed)

    # settings and the calibration --------------------------------------------------------------
    def update_settings(self, **changes: Any) -> bool:
        """Change settings (refused while busy); False with a message when refused."""
        if self.busy:
            self._say("the scan is busy: change the settings when it ends")
            return False
        try:
            settings = replace(self.settings, **changes)
            settings.check()
        except (ScanError, TypeError) as exc:
            self._fail(str(exc))
            return False
        self.settings = settings
        self.settings_changed.emit(settings)
        self._calibration_changed(None)
        return True

    def choose_calibration(self, path: str | Path):
        """Make ``path`` the studio's calibration (a job); the job."""
        path = Path(path)
        return self.jobs.submit(
            lambda: self.studio.set_calibration(path), name=f"Load calibration {path.name}",
            on_error=lambda exc: self._fail(f"calibration not changed: {exc}",
                                            stage="calibration"),
            report_errors=False)

    def _scan_resolution(self) -> tuple[tuple[int, int] | None, int | None]:
        """(camera width, height) and the projector's sheet count from the profile, if known."""
        profile = self.studio.manager.profile.session_mapping()
        camera = profile.get("camera") or {}
        size = ((camera["width"], camera["height"])
                if isinstance(camera.get("width"), int) and isinstance(camera.get("height"), int)
                else None)
        return size, session_sheet_count({"profile": profile})

    def calibration_problem(self) -> str | None:
        """Why the studio's calibration cannot reconstruct the scan set up (None: it can)."""
        current = self.studio.calibration
        if current is None:
            return "no calibration chosen: choose the scanner's calibration file"
        resolution, sheet_count = self._scan_resolution()
        if sheet_count is not None and self.settings.sheets > sheet_count:
            return (f"the scan asks for {self.settings.sheets} sheets but the projector has "
                    f"{sheet_count}: scan with at most {sheet_count} sheets")
        return scan_calibration_problem(current.calibration, resolution=resolution,
                                        sheet_count=sheet_count, mode=self.settings.mode,
                                        calibration_name=f"the calibration {current.name}")

    def calibration_summary(self) -> tuple[str, bool]:
        problem = self.calibration_problem()
        if problem is not None:
            return problem, False
        return f"calibration {self.studio.calibration.name} fits this scan", True

    def _calibration_changed(self, _current) -> None:       # any thread
        self.calibration_status.emit(*self.calibration_summary())

    def load_volume_params(self, path: str | Path) -> bool:
        """Use the volume parameters of the TOML file ``path`` (a ``[volume]`` table, as
        ``reconstruct volume --params`` reads); False with the file's name and why when
        refused (the parameters in use stay)."""
        from processing.volume.params import VolumeError, load_volume_params

        path = Path(path)
        try:
            params = load_volume_params(path)
        except VolumeError as exc:
            self._fail(f"volume parameters not loaded: {_one_line(exc)}", stage="parameters")
            return False
        if not self.update_settings(volume_params=params, volume_params_path=str(path)):
            return False
        self._say(f"volume parameters from {path}")
        return True

    def save_volume_params(self, path: str | Path) -> bool:
        """Write the volume parameters in use (defaults: the shipped preset's) as the TOML
        file ``path``, atomically; afterwards they are that file's. False with why."""
        from processing.io.atomic import atomic_path
        from processing.volume.params import VolumeParams, load_volume_params, to_toml

        path = Path(path)
        params = self.settings.volume_params or VolumeParams()
        try:
            with atomic_path(path) as temporary:
                Path(temporary).write_text(to_toml(params), encoding="utf-8")
                load_volume_params(temporary)     # reads back: what --params will take
        except (OSError, ValueError) as exc:
            self._fail(f"{path.name} not written: {_one_line(exc)}", stage="parameters")
            return False
        self.update_settings(volume_params=params, volume_params_path=str(path))
        self._say(f"volume parameters saved as {path}")
        return True

    # the scan ----------------------------------------------------------------------------------
    def start_scan(self) -> bool:
        """Mount the object (virtual rig), create the session and record every orientation
        as one sweep plan; False (with a message why) when refused."""
        if self.busy:
            self._say("the scan is busy: wait until it ends")
            return False
        settings = self.settings
        try:
            settings.check()
        except ScanError as exc:
            self._fail(str(exc))
            return False
        problem = self.calibration_problem()
        if problem is not None:
            self._fail(f"scan not started: {problem}", stage="calibration")
            return False
        manager = self.studio.manager
        missing = [r for r in ("camera", "sheet_projector", "turntable")
                   if not manager.available(r)]
        if missing:
            self._fail(f"scan not started: {', '.join(missing)} not connected")
            return False
        spec = {"name": "sweep", "params": {
            "sheets": settings.sheets,
            "angles_rad": [math.radians(a) for a in settings.orientations_deg]}}
        scene = self.studio.virtual_rig

        def prepare():
            profile = manager.profile.session_mapping()
            extra = {}
            if scene is not None:                 # the object goes into the stored profile
                setup = scene.mount_object(settings.object, size_mm=settings.size_mm,
                                           mode=settings.mode)
                setup.mounted_mesh()              # load and check the mesh before the plan
                profile["camera"].update(setup.camera_settings())
                extra = {"scene": setup.to_json()}
            return start_session(spec, profile, kind="scan", root=self.sessions_root,
                                 plan_extra=extra)

        self._prepare(prepare, "scan not started: ", ScanState.SETUP)
        return True

    def resume_scan(self) -> bool:
        """Continue the interrupted scan in its session after its last stored step."""
        if not self.can_resume or self.busy:
            return False
        path, scene = self.session, self.studio.virtual_rig

        def prepare():
            acquisition = resume_session(path)
            if scene is not None:          # the object the session was recorded of
                from processing.io.session import open_session
                from processing.rig.scene import SceneSetup

                stored_scene = open_session(path).plan.get("scene")
                if stored_scene:
                    scene.configure(SceneSetup.from_json(stored_scene))
            return acquisition

        self._prepare(prepare, f"cannot resume {path}: ", ScanState.INTERRUPTED)
        return True

    def _prepare(self, prepare, prefix: str, resting: ScanState) -> None:
        """Run ``prepare`` (→ an `Acquisition`) in a job, then record; a failure rests in
        ``resting`` with ``prefix`` and the reason."""
        self.result = None
        self._set_state(ScanState.PREPARING)
        self.jobs.submit(prepare, name=f"{self.NAME}: prepare", on_done=self._record,
                         on_error=lambda exc: self._fail(f"{prefix}{_one_line(exc)}", resting,
                                                         stage="scan"),
                         report_errors=False)

    def _record(self, acquisition) -> None:
        self.session = acquisition.path
        self.session_changed.emit(acquisition.path)
        stored = acquisition.spec.params                 # a resumed scan: the session's
        sheets = int(stored["sheets"])
        angles = tuple(round(float(np.degrees(a)), 6) for a in stored["angles_rad"])
        if (sheets, angles) != (self.settings.sheets, self.settings.orientations_deg):
            self.settings = replace(self.settings, sheets=sheets, orientations_deg=angles)
            self.settings_changed.emit(self.settings)
        params = self.settings.params
        current = self.studio.calibration
        laser = current.calibration.laser_direction if current is not None else None

        def on_frame(index: int, frame) -> None:     # the run's thread: every new frame
            orientation, t = divmod(index, sheets)
            view = self.sweep_view
            if view is None or view.orientation != orientation:
                image = np.asarray(frame.image)
                field_ = laser if laser is not None and laser.shape[:2] == image.shape \
                    else None
                view = SweepView(SpaceTimeStack(sheets, image.shape, image.dtype, params,
                                                laser_field=field_),
                                 orientation, angles[orientation])
                self.sweep_view = view            # one assignment: the display sees it whole
                self.sweep_started.emit(view)
            view.stack.add(t, frame.image)

        try:
            run = PlanRun(self.studio.manager, acquisition, on_frame=on_frame)
        except DeviceError as exc:
            acquisition.close()
            self._run_stopped("the scan", "did not start", _one_line(exc), "press Resume "
                              "once the devices are connected", stage="scan")
            return
        self._run = run
        self._set_state(ScanState.SCANNING)
        done = len(acquisition.replay or ()) if acquisition.resumed else 0
        self._say(f"scanning {len(angles)} orientation(s) × {sheets} sheets into "
                  f"{acquisition.path}" + (f" (resumed after step {done})" if done else ""))
        submit_plan_run(self.jobs, self.studio, run, self.NAME,
                        on_done=self._scanned, on_error=self._scan_failed,
                        on_cancelled=lambda: self._interrupted("stopped"),
                        on_progress=self.progress.emit, report_errors=False)

    @property
    def latest_frame(self):
        """The run's newest frame mailbox while it records (None otherwise)."""
        run = self._run
        return None if run is None else run.latest_frame

    def waiting_text(self) -> str | None:
        run = self._run
        return None if run is None else run.activity

    def stop_scan(self) -> None:
        """Stop the scan at its next step (the frames so far stay in the session)."""
        self._cancel_run(ScanState.SCANNING)

    def _scanned(self, outcome) -> None:
        if not self._run_completed(outcome, self._interrupted):
            return
        self._say(f"scan complete: {self.session}; reconstructing …")
        self._reconstruct()

    def _scan_failed(self, exc: BaseException) -> None:
        self._interrupted("failed", _one_line(exc))

    def _interrupted(self, how: str, reason: str = "") -> None:
        self._run_stopped("the scan", how, reason, f"the frames so far are kept in "
                          f"{self.session}; press Resume to continue it", stage="scan")

    # sessions ----------------------------------------------------------------------------------
    def open_scan(self, path: str | Path) -> None:
        """Reopen a recorded scan: reconstruct it when complete, else offer Resume."""
        if self.busy:
            self._say("the scan is busy: open a session when it ends")
            return

        def opened(found) -> None:
            reader, info = found
            self.session = reader.path
            self.result = None
            changes = {"mode": info["mode"] or self.settings.mode,   # unsaid: as chosen
                       "orientations_deg": tuple(info["orientations_deg"])}
            if isinstance(info["sheets"], int):
                changes["sheets"] = info["sheets"]
            self.settings = replace(self.settings, **changes)
            self.settings_changed.emit(self.settings)
            self.session_changed.emit(reader.path)
            if info["complete"]:
                self._reconstruct()
                return
            self._fail(f"{reader.path}: the scan stopped after {info['steps']} steps; press "
                       "Resume to continue it", ScanState.INTERRUPTED, stage="session")

        self.jobs.submit(lambda: check_session(path), name=f"{self.NAME}: open {Path(path).name}",
                         on_done=opened,
                         on_error=lambda exc: self._fail(_one_line(exc), stage="session"),
                         report_errors=False)

    # reconstruction ----------------------------------------------------------------------------
    def reconstruct(self, **changes: Any) -> bool:
        """Reconstruct the session (again), with setting ``changes`` (e.g. ``params=…``);
        False with a message when refused."""
        if self.busy or self.session is None:
            self._say("nothing to reconstruct: scan or open a scan first" if self.session is None
                      else "the scan is busy: reconstruct when it ends")
            return False
        if changes and not self.update_settings(**changes):
            return False
        return self._reconstruct()

    def _reconstruct(self) -> bool:
        current = self.studio.calibration
        if current is None:
            self._fail("no calibration chosen: choose the scanner's calibration file",
                       stage="reconstruction")
            return False
        settings, path = self.settings, self.session

        def work(control):
            from processing.io.session import open_session

            reader = open_session(path)
            return reconstruct_scan(
                reader, current.calibration, mode=settings.mode, params=settings.params,
                volume_params=settings.volume_params, voxel_mm=settings.voxel_mm,
                icp=settings.icp, use_dask=settings.use_dask, out_folder=settings.output_folder or None,
                calibration_name=f"the calibration {current.name}",
                progress=control.progress, check=control.raise_if_cancelled)

        resting = ScanState.RESULT if self.result is not None else ScanState.SETUP
        self._set_state(ScanState.RECONSTRUCTING)
        self._recon_job = self.jobs.submit(
            work, name=f"{self.NAME}: reconstruct {Path(path).name}", with_control=True,
            on_done=self._reconstructed, on_progress=self.progress.emit,
            on_error=lambda exc: self._fail(f"reconstruction of {Path(path).name} failed: "
                                            f"{_one_line(exc)}", resting,
                                            stage="reconstruction"),
            on_cancelled=lambda: self._fail(f"reconstruction of {Path(path).name} cancelled: "
                                            "nothing was written", resting,
                                            stage="reconstruction"),
            report_errors=False)
        return True

    def cancel_reconstruction(self) -> None:
        job = self._recon_job
        if job is not None and self.state is ScanState.RECONSTRUCTING:
            job.cancel()

    def _reconstructed(self, result: ScanResult) -> None:
        self._recon_job = None
        self.result = result
        self._set_state(ScanState.RESULT)
        self._say(f"reconstructed {Path(result.session).name}: written to "
                  f"{', '.join(p.name for p in result.written)} in {result.written[0].parent}")
        self.result_ready.emit(result)

    def export(self, path: str | Path) -> None:
        """Write the result as ``path`` (format by its extension) in a job."""
        result = self.result
        if result is None:
            self._say("nothing to export yet: reconstruct a scan first")
            return
        path = Path(path)

        def done(written: Path) -> None:
            self._say(f"exported {written}")
            self.exported.emit(written)

        self.jobs.submit(lambda: export_result(result, path), name=f"Export {path.name}",
                         on_done=done,
                         on_error=lambda exc: self._fail(f"{path.name} not written: "
                                                         f"{_one_line(exc)}", stage="export"),
                         report_errors=False)

    # lifetime ----------------------------------------------------------------------------------
    def close(self) -> None:
        if self._run is not None:
            self._run.cancel()
        self.cancel_reconstruction()
        self.studio.calibration_changed.disconnect(self._calibration_changed)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
