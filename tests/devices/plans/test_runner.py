"""The plan runner against small in-test fake devices (and, where it matters, a real session)."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from devices.errors import DeviceCancelled, DeviceDisconnected, DeviceNotConnected, DeviceTimeout
from devices.plans.library import make_plan
from devices.plans.runner import (
    FrameCaptured, Paused, PlanProgress, PlanRunner, Resumed, StepFinished, StepStarted,
)
from devices.plans.steps import (
    Capture, Checkpoint, Home, MoveTurntable, SetExposure, SetFilter, SetLaser, SetLight, SetSheet,
    Wait,
)
from devices.protocols import Frame, FrameMetadata
from devices.status import Status
from processing.io.session import SessionWriter, open_session

JOIN_S = 10.0


class FakeTurntable:
    url = "fake://turntable"

    def __init__(self, journal: list, hang: bool = False):
        self.journal, self.hang = journal, hang
        self.angle_rad = 0.0
        self.started = threading.Event()
        self.pending: Status | None = None

    def move_to(self, angle_rad: float) -> Status:
        self.journal.append(("turntable", "move_to", angle_rad))
        return self._motion(angle_rad)

    def home(self) -> Status:
        self.journal.append(("turntable", "home", None))
        return self._motion(0.0)

    def _motion(self, target: float) -> Status:
        if not self.hang:
            self.angle_rad = target
            return Status.finished("move")
        self.pending = Status(f"move to {target}",
                              on_cancel=lambda: self.journal.append(("turntable", "cancel", None)))
        self.pending.add_callback(
            lambda s: setattr(self, "angle_rad", target) if s.success else None)
        self.started.set()
        return self.pending

    def stop(self) -> None:
        self.journal.append(("turntable", "stop", None))


class FakeProjector:
    url = "fake://projector"

    def __init__(self, journal: list, fail_laser_off: bool = False):
        self.journal, self.fail_laser_off = journal, fail_laser_off
        self.sheet, self.laser_on = 0.0, False

    def set_sheet(self, index: float) -> None:
        self.journal.append(("sheet_projector", "set_sheet", index))
        self.sheet = index

    def set_laser(self, on: bool) -> None:
        self.journal.append(("sheet_projector", "set_laser", on))
        if not on and self.fail_laser_off:
            raise DeviceDisconnected("laser controller gone", port=self.url, command="laser off")
        self.laser_on = on


class FakeFilter:
    def __init__(self, role: str, journal: list):
        self.url, self.role, self.journal = f"fake://{role}", role, journal
        self.wavelength_nm = 550.0

    def set_wavelength(self, wavelength_nm: float) -> Status:
        self.journal.append((self.role, "set_wavelength", wavelength_nm))
        self.wavelength_nm = wavelength_nm
        return Status.finished("tune")


class FakeLight:
    url = "fake://light"

    def __init__(self, journal: list):
        self.journal, self.selected = journal, None

    def select(self, source: str | None) -> None:
        self.journal.append(("light_selector", "select", source))
        self.selected = source


class FakeCamera:
    url = "fake://camera"

    def __init__(self, journal: list, fail_at_snap: int | None = None):
        self.journal, self.fail_at_snap = journal, fail_at_snap
        self.exposure_s, self.snaps = 0.01, 0

    def set_exposure(self, exposure_s: float) -> None:
        self.journal.append(("camera", "set_exposure", exposure_s))
        self.exposure_s = exposure_s

    def snap(self, timeout_s: float = 10.0) -> Frame:
        self.snaps += 1
        if self.snaps == self.fail_at_snap:
            raise DeviceDisconnected("camera unplugged", port=self.url, command="snap")
        self.journal.append(("camera", "snap", self.snaps))
        image = np.full((4, 6), self.snaps, dtype=np.uint16)
        return Frame(image, FrameMetadata(self.snaps, time.time(), self.exposure_s))


class FakeAudio:
    url = "fake://audio"

    def __init__(self, journal: list):
        self.journal, self.running = journal, True

    def stop(self) -> None:
        self.journal.append(("audio_out", "stop", None))
        self.running = False


class RecordingWriter:
    """Stands in for a SessionWriter and records the calls the runner makes."""

    def __init__(self):
        self.calls: list[tuple] = []
        self.frames_written = 0

    def append_frame(self, image, *, step_index, metadata):
        self.calls.append(("frame", step_index, int(image[0, 0]), dict(metadata)))
        self.frames_written += 1
        return self.frames_written - 1

    def log_step(self, step_index, kind, params=None, result=None):
        self.calls.append(("step", step_index, kind, dict(params or {})))

    def record_decision(self, name, value):
        self.calls.append(("decision", name, value))

    def finish(self, steps):
        self.calls.append(("finish", steps))

    def flush(self):
        self.calls.append(("flush",))

    def close(self):
        self.calls.append(("close",))


def make_rig(journal: list, **options) -> dict:
    return {"camera": FakeCamera(journal, options.get("fail_at_snap")),
            "sheet_projector": FakeProjector(journal, options.get("fail_laser_off", False)),
            "turntable": FakeTurntable(journal, options.get("hang", False)),
            "light_filter": FakeFilter("light_filter", journal),
            "camera_filter": FakeFilter("camera_filter", journal),
            "light_selector": FakeLight(journal)}


def rig_state(devices: dict) -> dict:
    return {"angle": devices["turntable"].angle_rad, "sheet": devices["sheet_projector"].sheet,
            "laser": devices["sheet_projector"].laser_on,
            "light_nm": devices["light_filter"].wavelength_nm,
            "camera_nm": devices["camera_filter"].wavelength_nm,
            "light": devices["light_selector"].selected, "exposure": devices["camera"].exposure_s}


def run_in_thread(runner: PlanRunner, steps, **kwargs):
    result: dict = {}

    def target():
        try:
            result["outcome"] = runner.run(steps, **kwargs)
        except BaseException as exc:
            result["error"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    return thread, result


def test_a_sweep_runs_every_step_and_ends_with_the_laser_off():
    journal: list = []
    devices = make_rig(journal)
    events = []
    steps = list(make_plan({"name": "sweep", "params": {"sheets": 3, "angles_rad": [0.0, 1.0]}}))
    outcome = PlanRunner(devices).run(steps, on_event=events.append)
    assert outcome.completed and outcome.steps_done == outcome.total_steps == len(steps)
    assert outcome.frames == 6 == devices["camera"].snaps
    assert [e.index for e in events if isinstance(e, StepStarted)] == list(range(len(steps)))
    assert [e.index for e in events if isinstance(e, StepFinished)] == list(range(len(steps)))
    assert [e.done for e in events if isinstance(e, PlanProgress)] == list(range(len(steps) + 1))
    assert [e.index for e in events if isinstance(e, FrameCaptured)] == list(range(6))
    assert not devices["sheet_projector"].laser_on
    assert journal[-2:] == [("sheet_projector", "set_laser", False), ("turntable", "stop", None)]
    moves = [entry[2] for entry in journal if entry[1] == "move_to"]
    assert moves == [0.0, 1.0]


def test_the_writer_gets_every_step_in_order_with_the_frame_state():
    journal: list = []
    writer = RecordingWriter()
    steps = [SetFilter("camera_filter", 600.0), SetLaser(True), MoveTurntable(0.25), SetSheet(7),
             Capture("a", {"note": 1}), Checkpoint("half"), Home(), Capture("b")]
    PlanRunner(make_rig(journal), writer).run(steps)
    assert [c[0] for c in writer.calls] == ["step", "step", "step", "step", "frame", "flush",
                                            "step", "step", "frame", "finish", "close"]
    assert writer.calls[0] == ("step", 0, "set_filter",
                               {"role": "camera_filter", "wavelength_nm": 600.0})
    _, step_index, pixel, metadata = writer.calls[4]
    assert (step_index, pixel) == (4, 1)
    assert metadata["sheet"] == 7 and metadata["angle_rad"] == 0.25 and metadata["laser_on"]
    assert metadata["camera_filter_nm"] == 600.0 and metadata["label"] == "a"
    assert metadata["note"] == 1 and metadata["exposure_s"] == 0.01
    assert writer.calls[8][1] == 7 and writer.calls[8][3]["angle_rad"] == 0.0  # after Home
    assert writer.calls[9] == ("finish", len(steps))


def test_a_move_is_waited_for_until_its_status_finishes():
    journal: list = []
    devices = make_rig(journal, hang=True)
    events: list = []
    runner = PlanRunner(devices)
    thread, result = run_in_thread(runner, [MoveTurntable(1.0), Capture()], on_event=events.append)
    assert devices["turntable"].started.wait(JOIN_S)
    time.sleep(0.05)  # time passes: a runner that did not wait would run ahead meanwhile
    assert not any(isinstance(e, StepFinished) for e in events)
    assert devices["camera"].snaps == 0
    devices["turntable"].pending.set_finished()
    thread.join(JOIN_S)
    assert result["outcome"].completed and devices["camera"].snaps == 1
    assert devices["turntable"].angle_rad == 1.0


def test_cancel_aborts_a_running_move_and_leaves_the_devices_safe():
    journal: list = []
    devices = make_rig(journal, hang=True)
    runner = PlanRunner(devices)
    thread, result = run_in_thread(runner, [SetLaser(True), MoveTurntable(3.0), Capture()])
    assert devices["turntable"].started.wait(JOIN_S)
    runner.cancel()
    thread.join(JOIN_S)
    assert not thread.is_alive()
    outcome = result["outcome"]
    assert outcome.cancelled and outcome.steps_done == 1 and outcome.frames == 0
    assert isinstance(devices["turntable"].pending.error, DeviceCancelled)
    assert ("turntable", "cancel", None) in journal
    assert not devices["sheet_projector"].laser_on
    assert ("turntable", "stop", None) in journal


def test_a_move_that_never_finishes_times_out_and_is_cancelled():
    journal: list = []
    devices = make_rig(journal, hang=True)
    runner = PlanRunner(devices, move_timeout_s=0.05)
    with pytest.raises(DeviceTimeout, match="did not finish within 0.05 s") as caught:
        runner.run([SetLaser(True), MoveTurntable(2.0)])
    assert caught.value.port == "fake://turntable"
    assert any("step 1 (move_turntable)" in note for note in caught.value.__notes__)
    assert isinstance(devices["turntable"].pending.error, DeviceCancelled)
    assert not devices["sheet_projector"].laser_on and ("turntable", "stop", None) in journal


def test_pause_waits_between_steps_with_the_laser_off_and_resume_continues():
    journal: list = []
    devices = make_rig(journal)
    runner = PlanRunner(devices)
    paused = threading.Event()
    events: list = []

    def on_event(event):
        events.append(event)
        if isinstance(event, StepFinished) and event.index == 2:
            runner.pause()
        if isinstance(event, Paused):
            paused.set()

    steps = [SetLaser(True), SetSheet(1), Capture(), SetSheet(2), Capture(), SetLaser(False)]
    thread, result = run_in_thread(runner, steps, on_event=on_event)
    assert paused.wait(JOIN_S) and runner.paused
    started = [e.index for e in events if isinstance(e, StepStarted)]
    assert started == [0, 1, 2]
    assert not devices["sheet_projector"].laser_on  # switched off while paused
    runner.resume()
    thread.join(JOIN_S)
    assert result["outcome"].completed and devices["camera"].snaps == 2
    resumed = next(i for i, e in enumerate(events) if isinstance(e, Resumed))
    assert events[resumed].step_index == 3
    laser = [entry[2] for entry in journal if entry[1] == "set_laser"]
    assert laser == [True, False, True, False, False]  # on, pause off, restored, plan off, safe


def test_cancel_while_paused_ends_the_run():
    journal: list = []
    runner = PlanRunner(make_rig(journal))
    paused = threading.Event()
    runner.pause()
    thread, result = run_in_thread(
        runner, [Capture(), Capture()],
        on_event=lambda e: paused.set() if isinstance(e, Paused) else None)
    assert paused.wait(JOIN_S)
    runner.cancel()
    thread.join(JOIN_S)
    assert result["outcome"].cancelled and result["outcome"].steps_done == 0


def test_waits_are_real_and_cancel_cuts_them_short():
    journal: list = []
    runner = PlanRunner(make_rig(journal))
    start = time.perf_counter()
    assert runner.run([Wait(0.2)]).completed
    assert time.perf_counter() - start >= 0.2
    waiting = threading.Event()
    thread, result = run_in_thread(
        runner, [Wait(30.0), Capture()],
        on_event=lambda e: waiting.set() if isinstance(e, StepStarted) else None)
    assert waiting.wait(JOIN_S)                     # the 30 s wait has begun
    start = time.perf_counter()
    runner.cancel()
    thread.join(JOIN_S)
    assert time.perf_counter() - start < 5.0 and result["outcome"].cancelled
    assert runner.run([Capture()]).completed  # a cancel does not stick to the next run


def test_missing_roles_fail_before_any_device_is_touched():
    journal: list = []
    writer = RecordingWriter()
    devices = {"camera": FakeCamera(journal)}
    with pytest.raises(DeviceNotConnected, match="turntable"):
        PlanRunner(devices, writer).run([Capture(), MoveTurntable(1.0)])
    assert journal == [] and writer.calls == [("close",)]


def test_every_safety_action_runs_even_when_one_fails():
    journal: list = []
    devices = {**make_rig(journal, fail_laser_off=True), "audio_out": FakeAudio(journal)}
    with pytest.raises(DeviceDisconnected, match="laser controller gone"):
        PlanRunner(devices).run([Capture()])
    assert ("turntable", "stop", None) in journal and ("audio_out", "stop", None) in journal


def test_an_error_in_the_event_callback_still_ends_safe():
    journal: list = []
    devices = make_rig(journal)

    def on_event(event):
        if isinstance(event, FrameCaptured):
            raise RuntimeError("display broke")

    with pytest.raises(RuntimeError, match="display broke"):
        PlanRunner(devices).run([SetLaser(True), Capture(), Capture()], on_event=on_event)
    assert not devices["sheet_projector"].laser_on and devices["camera"].snaps == 1


RESUME_PLAN = [SetExposure(0.02), SetFilter("light_filter", 450.0), SetLight("xenon"),
               SetLaser(True), MoveTurntable(0.5), SetSheet(1), Capture(),
               SetFilter("light_filter", 500.0), SetSheet(2), Capture(), Wait(0.0),
               SetLaser(False), MoveTurntable(1.0), SetExposure(0.05),
               SetFilter("camera_filter", 610.0), SetLaser(True), SetSheet(3), Capture(),
               SetLight("uv-led-365"), Capture(), Home(), Capture(), SetLaser(False)]


def _state_before_each_step(devices: dict, skip: int) -> dict[int, dict]:
    states: dict[int, dict] = {}

    def on_event(event):
        if isinstance(event, StepStarted):
            states[event.index] = rig_state(devices)

    PlanRunner(devices).run(RESUME_PLAN, skip_steps=skip, on_event=on_event)
    return states


@pytest.mark.parametrize("skip", range(1, len(RESUME_PLAN)))
def test_resume_reapplies_the_state_the_skipped_steps_set(skip):
    reference = _state_before_each_step(make_rig([]), 0)
    journal: list = []
    devices = make_rig(journal)
    resumed = _state_before_each_step(devices, skip)
    assert resumed[skip] == reference[skip]
    assert devices["camera"].snaps == sum(isinstance(s, Capture) for s in RESUME_PLAN[skip:])


def test_resume_restores_optics_first_moves_then_switches_the_laser_on():
    journal: list = []
    devices = make_rig(journal)
    skip = RESUME_PLAN.index(SetSheet(3)) + 1
    restored: list = []

    def on_event(event):
        if isinstance(event, StepStarted) and event.index == skip:
            restored.extend(journal)

    PlanRunner(devices).run(RESUME_PLAN, skip_steps=skip, on_event=on_event)
    assert restored == [("camera", "set_exposure", 0.05), ("light_selector", "select", "xenon"),
                        ("light_filter", "set_wavelength", 500.0),
                        ("camera_filter", "set_wavelength", 610.0),
                        ("sheet_projector", "set_sheet", 3), ("turntable", "move_to", 1.0),
                        ("sheet_projector", "set_laser", True)]


def test_skip_steps_out_of_range_is_refused():
    with pytest.raises(ValueError, match="skip_steps"):
        PlanRunner(make_rig([])).run([Capture()], skip_steps=2)


def test_a_device_error_keeps_what_was_acquired_and_the_run_resumes(tmp_path):
    path = tmp_path / "session"
    steps = list(make_plan({"name": "count", "params": {"n": 5}}))
    journal: list = []
    writer = SessionWriter.create(path, profile={}, plan={"name": "count", "params": {"n": 5}},
                                  capacity=5)
    with pytest.raises(DeviceDisconnected, match="camera unplugged"):
        PlanRunner(make_rig(journal, fail_at_snap=3), writer).run(steps)
    reader = open_session(path)
    assert reader.frames_written == reader.steps_done == 2 and not reader.complete
    assert reader.verify().ok
    assert [int(reader.read_frame(i)[0, 0]) for i in range(2)] == [1, 2]

    writer = SessionWriter.reopen(path, capacity=5)  # the failed run closed and released it
    outcome = PlanRunner(make_rig([]), writer).run(steps, skip_steps=reader.steps_done)
    assert outcome.completed and outcome.frames == 3
    reader = open_session(path)
    assert reader.complete and reader.frames_written == 5 and reader.verify().ok
    assert [int(reader.read_frame(i)[0, 0]) for i in range(5)] == [1, 2, 1, 2, 3]


# --- adaptive plans ----------------------------------------------------------------------------

def adaptive_plan(threshold: int):
    """Captures until a frame's pixel reaches ``threshold``, then moves by what it saw."""
    from devices.plans.steps import Decision

    seen = []
    yield SetLaser(True)
    while True:
        result = yield Capture("probe")
        if result.dry:
            yield Decision("probes", 3, estimated=True)
            count = 3
            break
        seen.append(int(result.image[0, 0]))
        if seen[-1] >= threshold:
            yield Decision("probes", len(seen))
            count = len(seen)
            break
    arrived = yield MoveTurntable(0.1 * count)
    yield SetSheet(round(arrived.angle_rad * 100))
    yield Capture("after")
    yield SetLaser(False)


def test_a_plan_receives_each_steps_result_and_decides_from_it():
    journal: list = []
    devices = make_rig(journal)
    writer = RecordingWriter()
    outcome = PlanRunner(devices, writer).run(adaptive_plan(4))
    assert outcome.completed and outcome.frames == 5        # probes 1, 2, 3, 4, then "after"
    assert ("decision", "probes", 4) in writer.calls
    assert devices["turntable"].angle_rad == pytest.approx(0.4)
    assert devices["sheet_projector"].sheet == 40           # from the move's reported angle
    assert outcome.total_steps == outcome.steps_done == 1 + 4 + 1 + 3 + 1


def test_dry_run_feeds_stand_in_readings_and_says_the_counts_are_estimates():
    from devices.plans.library import dry_run

    summary = dry_run(adaptive_plan(4))
    assert summary.captures == 2 and summary.counts_estimated
    assert summary.estimate_notes == ("probes: assumed 3 until measured",)
    assert set(summary.roles) == {"camera", "sheet_projector", "turntable"}
    plain = dry_run(make_plan({"name": "sweep", "params": {"sheets": 3}}))
    assert not plain.counts_estimated and plain.estimate_notes == ()


def test_resume_replays_the_log_and_takes_the_same_decisions(tmp_path):
    """Interrupted after the probes: the replay feeds the stored frames back, the plan decides
    the same, and only the rest runs on the devices."""
    from devices.plans.replay import StepReplay

    path = tmp_path / "session"
    writer = SessionWriter.create(path, profile={}, plan={"name": "adaptive"}, capacity=8)
    journal: list = []
    devices = make_rig(journal, fail_at_snap=5)            # the camera fails at "after"
    with pytest.raises(DeviceDisconnected):
        PlanRunner(devices, writer).run(adaptive_plan(4))
    reader = open_session(path)
    assert reader.frames_written == 4 and reader.plan["probes"] == 4
    assert [r["kind"] for r in reader.records][-3:] == ["decision", "move_turntable", "set_sheet"]
    assert reader.records[-2]["result"] == {"angle_rad": pytest.approx(0.4)}

    journal = []
    devices = make_rig(journal)
    writer = SessionWriter.reopen(path, capacity=8)
    outcome = PlanRunner(devices, writer).run(adaptive_plan(4),
                                              replay=StepReplay.from_session(reader))
    assert outcome.completed and outcome.frames == 1
    snaps = [entry for entry in journal if entry[1] == "snap"]
    assert len(snaps) == 1, "nothing already stored is captured again"
    # state re-applied before the rest: laser, turntable at the decided angle, the sheet
    assert devices["turntable"].angle_rad == pytest.approx(0.4)
    assert devices["sheet_projector"].sheet == 40
    final = open_session(path)
    assert final.complete and final.frames_written == 5 and final.verify().ok


def test_a_plan_that_no_longer_yields_the_logged_steps_is_refused(tmp_path):
    from devices.plans.replay import PlanReplayError, StepReplay

    path = tmp_path / "session"
    writer = SessionWriter.create(path, profile={}, plan={"name": "adaptive"}, capacity=8)
    with pytest.raises(DeviceDisconnected):
        PlanRunner(make_rig([], fail_at_snap=5), writer).run(adaptive_plan(4))
    reader = open_session(path)
    journal: list = []
    writer = SessionWriter.reopen(path, capacity=8)
    with pytest.raises(PlanReplayError, match="cannot be resumed safely"):
        PlanRunner(make_rig(journal), writer).run(adaptive_plan(3),     # another threshold
                                                  replay=StepReplay.from_session(reader))
    assert not any(entry[1] in ("snap", "move_to") for entry in journal), \
        "no device moves when the replay does not match"
