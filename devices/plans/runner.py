"""The plan runner: executes a plan's steps on devices, for the GUI and the command line alike.

Qt-free. `PlanRunner.run` executes on the calling thread (a worker task in the GUI, the main
thread on the command line); `pause`, `resume` and `cancel` may be called from any thread and
take effect at the next step (a cancel also aborts a running move or filter change). Whatever
happens, the run ends with the laser off, the turntable stopped and audio stopped, and with
everything captured so far written to the session.

A plan is a generator that receives each step's result (`devices.plans.steps.CaptureResult`,
`MoveResult`, …), so it can decide its next steps from what it measured. To resume an
interrupted run, the runner replays the session's step log into a fresh generator — feeding
back the recorded frames and results, touching no device — until the log ends, checks that the
plan yields the very steps that were logged, re-applies the device state they left, and
continues on the devices (`devices.plans.replay.StepReplay`).
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from devices.errors import DeviceCancelled, DeviceNotConnected, DeviceTimeout
from processing.cancellation import Cancelled
from devices.plans.replay import StepReplay
from devices.plans.steps import (
    STATE_STEP_TYPES, STEP_TYPES, Capture, CaptureResult, Checkpoint, Decision, DriveTone,
    FilterResult, Home, MoveResult, MoveTurntable, SetExposure, SetFilter, SetLaser, SetLight,
    SetSheet, Step, StepResult, Wait, as_plan, result_to_json, step_params, step_roles,
)
from devices.protocols import Frame
from devices.status import Status

log = logging.getLogger(__name__)


# --- events -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _StepEvent:
    index: int
    step: Step


class StepStarted(_StepEvent):
    """Step ``index`` begins."""


class StepFinished(_StepEvent):
    """Step ``index`` is done."""


@dataclass(frozen=True)
class PlanProgress:
    done: int
    total: int           # the plan's steps (its dry-run count while an adaptive plan runs)


@dataclass(frozen=True)
class FrameCaptured:
    index: int          # frame index in the session (or in this run, without a writer)
    frame: Frame
    step_index: int


@dataclass(frozen=True)
class _PauseEvent:
    step_index: int     # the step that runs next


class Paused(_PauseEvent):
    """The run stopped before step ``step_index`` (it runs next on resume)."""


class Resumed(_PauseEvent):
    """The run goes on with step ``step_index``."""


RunEvent = StepStarted | StepFinished | PlanProgress | FrameCaptured | Paused | Resumed
EventCallback = Callable[[RunEvent], None]


@dataclass(frozen=True)
class RunOutcome:
    """How a run ended (errors are raised instead)."""

    status: Literal["completed", "cancelled"]
    steps_done: int      # including the steps skipped on resume
    total_steps: int
    frames: int          # frames captured by this run
    elapsed_s: float

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    @property
    def cancelled(self) -> bool:
        return self.status == "cancelled"


class SessionSink(Protocol):
    """What the runner needs of a session writer (`processing.io.session.SessionWriter`)."""

    @property
    def frames_written(self) -> int: ...

    def append_frame(self, image: Any, *, step_index: int, metadata: Mapping[str, Any]) -> int: ...

    def log_step(self, step_index: int, kind: str, params: Mapping[str, Any] | None = None,
                 result: Mapping[str, Any] | None = None) -> None: ...

    def record_decision(self, name: str, value: Any) -> None: ...

    def finish(self, steps: int) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


class _Cancelled(Cancelled):
    """Internal: unwinds the run loop when the runner is cancelled."""


# Order in which a resumed run re-establishes state: settle optics first, move, laser last.
_RESTORE_ORDER = ("exposure", "light", "filter:light_filter", "filter:camera_filter", "sheet",
                  "turntable", "audio", "laser")


def _state_key(step: Step) -> str:
    if isinstance(step, (MoveTurntable, Home)):
        return "turntable"
    if isinstance(step, SetFilter):
        return f"filter:{step.role}"
    return {SetSheet: "sheet", SetLaser: "laser", SetLight: "light",
            SetExposure: "exposure", DriveTone: "audio"}[type(step)]


class PlanRunner:
    """Executes plans on ``devices`` (role → connected device), storing frames with ``writer``.

    Parameters
    ----------
    devices
        Connected devices by profile role (``camera``, ``turntable`` …); a plan may only use
        roles present here. Every present device is made safe at the end of a run.
    writer
        Session writer for frames and the step log, or ``None`` (frames only reach events).
        A run flushes and closes it when it ends, whichever way.
    move_timeout_s, filter_timeout_s, snap_timeout_s
        How long a turntable move, a filter change or a snap may take before `DeviceTimeout`.
    """

    def __init__(self, devices: Mapping[str, Any], writer: SessionSink | None = None, *,
                 move_timeout_s: float = 120.0, filter_timeout_s: float = 30.0,
                 snap_timeout_s: float = 10.0):
        self.devices = dict(devices)
        self.writer = writer
        self.move_timeout_s = move_timeout_s
        self.filter_timeout_s = filter_timeout_s
        self.snap_timeout_s = snap_timeout_s
        self._unpaused = threading.Event()
        self._unpaused.set()
        self._cancel_requested = threading.Event()
        self._lock = threading.Lock()
        self._active_status: Status | None = None
        self._running = False
        self._state: dict[str, Step] = {}
        self._frames = 0
        self._done = 0
        self._current: Step | None = None
        self._emit: EventCallback = _ignore
        self._executors: dict[type, Callable[[int, Any], StepResult]] = {
            MoveTurntable: self._move_turntable, Home: self._home, SetSheet: self._set_sheet,
            SetLaser: self._set_laser, SetFilter: self._set_filter, SetLight: self._set_light,
            SetExposure: self._set_exposure, DriveTone: self._drive_tone,
            Capture: self._capture, Wait: self._wait, Checkpoint: self._checkpoint,
            Decision: self._decision,
        }
        self._tone_engine: Any = None

    # control from any thread

    @property
    def paused(self) -> bool:
        return not self._unpaused.is_set()

    def pause(self) -> None:
        """Stop before the next step (the laser is switched off while paused)."""
        self._unpaused.clear()

    def resume(self) -> None:
        self._unpaused.set()

    def cancel(self) -> None:
        """End the run at the next step; a running move or filter change is cancelled now."""
        self._cancel_requested.set()
        self._unpaused.set()
        with self._lock:
            status = self._active_status
        if status is not None:
            status.cancel()

    # running

    def run(self, plan: Iterable[Step], *, skip_steps: int = 0, replay: StepReplay | None = None,
            total_steps: int | None = None, on_event: EventCallback | None = None) -> RunOutcome:
        """Execute ``plan``; with ``replay`` continue an interrupted run after its logged steps.

        Parameters
        ----------
        plan
            A plan generator (it receives each step's result) or a list of steps. A list is
            checked whole before any device moves; a generator's roles are checked step by
            step (dry-run it first to check it whole).
        replay
            The logged steps of the interrupted run (`StepReplay.from_session`): they are fed
            into the plan without touching a device, the last device state they set (turntable
            angle, sheet, laser, filters, light, exposure) is re-applied, then the run goes on.
        skip_steps
            Shorthand for ``StepReplay.blind(skip_steps)``: skip the first steps without their
            results (for plans that do not look at them).
        total_steps
            The plan's step count for progress events (default: a list's length, else grows).

        Returns
        -------
        RunOutcome
            ``completed`` or ``cancelled``.

        Raises
        ------
        DeviceError
            A device failed; the devices are safe and the writer flushed and closed.
        PlanReplayError
            The plan no longer yields the logged steps (it cannot be resumed safely).
        """
        with self._lock:
            if self._running:
                raise RuntimeError("this runner is already running a plan")
            self._running = True
        self._state, self._frames, self._done, self._current = {}, 0, 0, None
        self._emit = on_event or _ignore
        start = time.perf_counter()
        generator = None
        total = total_steps
        try:
            if isinstance(plan, (list, tuple)):
                self._check_roles(plan)
                total = len(plan) if total is None else total
                if not 0 <= skip_steps <= len(plan):
                    raise ValueError(f"skip_steps must be within 0 … {len(plan)}, "
                                     f"got {skip_steps}")
            if replay is None:
                replay = StepReplay.blind(skip_steps)
            elif skip_steps:
                raise ValueError("give either replay or skip_steps, not both")
            generator = as_plan(plan)
            status = self._execute(generator, replay, total)
        except BaseException as exc:
            if self._current is not None:
                exc.add_note(f"while running step {self._done} ({self._current.kind}) "
                             "of the plan")
            self._close_plan(generator, exc)
            self._end_run(exc)
            raise
        self._close_plan(generator, None)
        self._end_run(None)
        total_done = self._done if status == "completed" else max(total or 0, self._done)
        return RunOutcome(status, self._done, total_done, self._frames,
                          time.perf_counter() - start)

    def _check_roles(self, steps: Iterable[Step]) -> None:
        missing = sorted(step_roles(list(steps)) - set(self.devices))
        if missing:
            raise DeviceNotConnected(f"the plan needs role(s) {', '.join(missing)}, "
                                     "which have no connected device")

    def _execute(self, generator, replay: StepReplay, total: int | None
                 ) -> Literal["completed", "cancelled"]:
        try:
            result = self._replay(generator, replay)
            if result is _ENDED:
                raise ValueError(f"the plan ends after {self._done} steps but the log holds "
                                 f"{len(replay)}: nothing is left to run")
            self._emit(PlanProgress(self._done, max(total or 0, self._done)))
            while True:
                step = self._next_step(generator, result)
                if step is None:
                    break
                self._current = step
                if step.role is not None and step.role not in self.devices:
                    self._check_roles([step])
                result = self._run_step(self._done, step)
                self._done += 1
                self._current = None
                total = max(total or 0, self._done)
                self._emit(PlanProgress(self._done, total))
            if self.writer is not None:
                self.writer.finish(self._done)
        except _Cancelled:
            log.info("plan cancelled after %d steps", self._done)
            return "cancelled"
        return "completed"

    def _replay(self, generator, replay: StepReplay) -> StepResult | object:
        """Feed the logged steps into the plan; re-apply the state they left on the devices."""
        result: StepResult = None
        replayed: list[Step] = []
        for index in range(len(replay)):
            step = self._next_step(generator, result)
            if step is None:
                return _ENDED
            replay.check(index, step)
            result = replay.result(index, step)
            replayed.append(step)
            self._done = index + 1
        if replayed:
            self._restore_state(replayed)
        return result

    def _next_step(self, generator, result: StepResult) -> Step | None:
        """The plan's next step given the last result (None when the plan has ended)."""
        try:
            step = generator.send(result)
        except StopIteration:
            return None
        except Exception as exc:
            exc.add_note(f"the plan stopped itself after {self._done} steps")
            raise
        if not isinstance(step, STEP_TYPES):
            raise TypeError(f"a plan yielded {step!r} after {self._done} steps; plans yield "
                            "the steps of devices.plans.steps")
        return step

    def _run_step(self, index: int, step: Step) -> StepResult:
        self._pause_point(index)
        self._emit(StepStarted(index, step))
        result = self._executors[type(step)](index, step)
        if isinstance(step, STATE_STEP_TYPES):
            self._state[_state_key(step)] = step
        if self.writer is not None and not isinstance(step, Capture):
            self.writer.log_step(index, step.kind, step_params(step),
                                 result=result_to_json(result))
        self._emit(StepFinished(index, step))
        return result

    def _restore_state(self, skipped: list[Step]) -> None:
        last: dict[str, Step] = {}
        for step in skipped:
            if isinstance(step, STATE_STEP_TYPES):
                last[_state_key(step)] = step
        missing = sorted({s.role for s in last.values() if s.role is not None}
                         - set(self.devices))
        if missing:
            raise DeviceNotConnected(f"resuming needs role(s) {', '.join(missing)}, "
                                     "which have no connected device")
        for key in sorted(last, key=_RESTORE_ORDER.index):
            self._check_cancel()
            log.info("resume: re-applying %s", last[key])
            self._executors[type(last[key])](-1, last[key])
            self._state[key] = last[key]

    @staticmethod
    def _close_plan(generator, problem: BaseException | None) -> None:
        """Close the plan generator so its ``finally`` blocks run; never mask ``problem``."""
        if generator is None:
            return
        try:
            generator.close()
        except Exception as exc:  # a plan that fails while closing must not hide the cause
            if problem is not None:
                problem.add_note(f"also while closing the plan: {exc}")
            else:
                log.error("closing the plan failed: %s", exc)

    def _pause_point(self, index: int) -> None:
        self._check_cancel()
        if self._unpaused.is_set():
            return
        laser = self._state.get("laser")
        laser_was_on = isinstance(laser, SetLaser) and laser.on
        if laser_was_on:
            self.devices["sheet_projector"].set_laser(False)
        self._emit(Paused(index))
        self._unpaused.wait()
        self._check_cancel()
        if laser_was_on:
            self.devices["sheet_projector"].set_laser(True)
        self._emit(Resumed(index))

    def _check_cancel(self) -> None:
        if self._cancel_requested.is_set():
            raise _Cancelled

    def _end_run(self, primary: BaseException | None) -> None:
        """Make the devices safe and close the writer; raise a problem only if nothing else did."""
        problems = self._make_safe()
        if self.writer is not None:
            try:
                self.writer.close()
            except Exception as exc:
                problems.append(exc)
        self._running = False
        self._cancel_requested.clear()
        self._unpaused.set()
        for problem in problems:
            log.error("ending the run: %s", problem)
            if primary is not None:
                primary.add_note(f"also while ending the run: {problem}")
        if primary is None and problems:
            raise problems[0]

    def _make_safe(self) -> list[Exception]:
        with self._lock:
            status, self._active_status = self._active_status, None
        actions: list[tuple[str, Callable[[], None]]] = []
        if status is not None:
            actions.append(("cancel the running operation", status.cancel))
        if "sheet_projector" in self.devices:
            actions.append(("laser off", lambda: self.devices["sheet_projector"].set_laser(False)))
        if "turntable" in self.devices:
            actions.append(("turntable stop", self.devices["turntable"].stop))
        audio = self.devices.get("audio_out")
        if audio is not None and audio.running:
            actions.append(("audio stop", audio.stop))
        problems = []
        for what, action in actions:
            try:
                action()
            except Exception as exc:  # every safety action runs, whatever the others do
                exc.add_note(f"safe state: {what} failed")
                problems.append(exc)
        return problems

    # step executors (index −1: re-applied state on resume, not a logged step)

    def _await(self, status: Status, timeout_s: float, what: str, device: Any) -> None:
        with self._lock:
            self._active_status = status
        try:
            if self._cancel_requested.is_set():
                status.cancel()
            status.wait(timeout_s)
        except DeviceTimeout:
            if status.done:
                raise  # the device itself reported a timeout
            status.cancel()
            raise DeviceTimeout(f"{what} did not finish within {timeout_s} s",
                                port=getattr(device, "url", None)) from None
        except DeviceCancelled:
            if self._cancel_requested.is_set():
                raise _Cancelled from None
            raise
        finally:
            with self._lock:
                self._active_status = None

    def _move_turntable(self, index: int, step: MoveTurntable) -> MoveResult:
        turntable = self.devices["turntable"]
        self._await(turntable.move_to(step.angle_rad), self.move_timeout_s,
                    f"turntable move to {step.angle_rad:.4f} rad", turntable)
        return MoveResult(_reported(turntable, "angle_rad", step.angle_rad), step.angle_rad)

    def _home(self, index: int, step: Home) -> MoveResult:
        turntable = self.devices["turntable"]
        self._await(turntable.home(), self.move_timeout_s, "turntable homing", turntable)
        return MoveResult(_reported(turntable, "angle_rad", 0.0), 0.0)

    def _set_sheet(self, index: int, step: SetSheet) -> None:
        self.devices["sheet_projector"].set_sheet(step.index)

    def _set_laser(self, index: int, step: SetLaser) -> None:
        self.devices["sheet_projector"].set_laser(step.on)

    def _set_filter(self, index: int, step: SetFilter) -> FilterResult:
        device = self.devices[step.role]
        self._await(device.set_wavelength(step.wavelength_nm), self.filter_timeout_s,
                    f"{step.role} change to {step.wavelength_nm} nm", device)
        return FilterResult(step.role, _reported(device, "wavelength_nm", step.wavelength_nm),
                            step.wavelength_nm)

    def _set_light(self, index: int, step: SetLight) -> None:
        self.devices["light_selector"].select(step.source)

    def _set_exposure(self, index: int, step: SetExposure) -> None:
        self.devices["camera"].set_exposure(step.exposure_s)

    def _drive_tone(self, index: int, step: DriveTone) -> None:
        from devices.audio.engine import MultisineEngine

        audio = self.devices["audio_out"]
        if step.channel >= audio.channels:
            raise ValueError(f"DriveTone channel {step.channel} needs a stereo output; "
                             f"{getattr(audio, 'url', 'audio_out')} has {audio.channels} channel(s)")
        freqs = [[0.0] for _ in range(audio.channels)]
        amps = [[0.0] for _ in range(audio.channels)]
        freqs[step.channel][0], amps[step.channel][0] = step.frequency_hz, step.amplitude
        engine = self._tone_engine
        if engine is None or not audio.running:
            engine = self._tone_engine = MultisineEngine(audio.samplerate,
                                                         channels=audio.channels,
                                                         max_terms=1)
            engine.reset(freqs, amps)
            engine.fade_in()
            audio.start(engine)
        else:
            engine.set_terms(freqs, amps)

    def _capture(self, index: int, step: Capture) -> CaptureResult:
        camera = self.devices["camera"]
        if self.writer is not None and "seeded-frames" in getattr(camera, "capabilities", ()):
            # A simulated camera's noise then follows the session frame index, so a frame is
            # the same whether or not the run was interrupted and resumed before it.
            camera.set_frame_seed(self.writer.frames_written)
        frame = camera.snap(self.snap_timeout_s)
        metadata = self._frame_metadata(step, frame)
        if self.writer is not None:
            frame_index = self.writer.append_frame(frame.image, step_index=index,
                                                   metadata=metadata)
        else:
            frame_index = self._frames
        self._frames += 1
        self._emit(FrameCaptured(frame_index, frame, index))
        return CaptureResult(frame_index, metadata, frame.image)

    def _frame_metadata(self, step: Capture, frame: Frame) -> dict[str, Any]:
        meta = frame.meta
        metadata: dict[str, Any] = {"label": step.label, "timestamp_s": meta.timestamp_s,
                                    "exposure_s": meta.exposure_s,
                                    "camera_frame_index": meta.frame_index}
        if meta.roi is not None:
            metadata["roi"] = list(meta.roi)
        metadata.update(self._commanded_state())
        if meta.extra:
            metadata["camera_extra"] = dict(meta.extra)
        metadata.update(step.metadata)
        return metadata

    def _commanded_state(self) -> dict[str, Any]:
        """Device state as the plan set it (what a resumed run re-applies)."""
        state: dict[str, Any] = {}
        for step in self._state.values():
            if isinstance(step, MoveTurntable):
                state["angle_rad"] = step.angle_rad
            elif isinstance(step, Home):
                state["angle_rad"] = 0.0
            elif isinstance(step, SetSheet):
                state["sheet"] = step.index
            elif isinstance(step, SetLaser):
                state["laser_on"] = step.on
            elif isinstance(step, SetFilter):
                state[f"{step.role}_nm"] = step.wavelength_nm
            elif isinstance(step, SetLight):
                state["light"] = step.source
        return state

    def _wait(self, index: int, step: Wait) -> None:
        if self._cancel_requested.wait(step.seconds):
            raise _Cancelled

    def _checkpoint(self, index: int, step: Checkpoint) -> None:
        if self.writer is not None:
            self.writer.flush()

    def _decision(self, index: int, step: Decision) -> None:
        log.info("plan decided %s = %s", step.name, step.value)
        if self.writer is not None:
            self.writer.record_decision(step.name, step.value)


_ENDED = object()


def _reported(device: Any, attribute: str, commanded: float) -> float:
    """What the device reports after a step (the commanded value if it cannot say)."""
    value = getattr(device, attribute, commanded)
    try:
        value = float(value)
    except (TypeError, ValueError):
        return float(commanded)
    return value if value == value else float(commanded)      # NaN: the device does not know


def _ignore(event: RunEvent) -> None:
    pass
