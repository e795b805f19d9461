"""The space-time viewer's workflow model, without Qt: real virtual-rig devices, real sessions,
`ThreadJobs` delivering the callbacks."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from devices.manager import DeviceManager
from devices.profile import load_profile, parse_profile
from devices.workflows.jobs import JobState, ThreadJobs
from devices.workflows.spacetime import LiveView, SpaceTimeState, SpaceTimeWorkflow
from devices.workflows.studio import StudioState
from processing.io.session import SessionWriter, open_session
from processing.spacetime import DetectionParams, detect_surface
from processing.spacetime.synthetic import iter_frames, true_depth
from resources import VIRTUAL_PROFILE
from tests.calibrations import write_orthographic_calibration

WIDTH, HEIGHT, FRAMES = 64, 48, 40
TIMEOUT_S = 120.0


# --- fixtures and helpers ----------------------------------------------------------------------

@pytest.fixture
def rig(small_rig):
    """A studio on the virtual rig at 160×120 with a 48-sheet projector (devices connected)."""
    return small_rig(sheet_count=48)


@pytest.fixture
def offline(tmp_path):
    """A studio whose devices are not connected (sessions and calibrations only)."""
    manager = DeviceManager(load_profile(VIRTUAL_PROFILE))
    studio, jobs = StudioState(manager), ThreadJobs()
    yield studio, jobs
    jobs.wait_idle(TIMEOUT_S)
    assert jobs.shutdown()


class Recorder:
    """Everything a model announces, in order."""

    def __init__(self, model: SpaceTimeWorkflow):
        self.messages: list[tuple[str, bool]] = []
        self.calibration: list[tuple[str, bool]] = []
        self.taken: list[str] = []
        self.states: list[SpaceTimeState] = []
        model.message.connect(lambda text, error: self.messages.append((text, error)))
        model.calibration_status.connect(lambda text, ok: self.calibration.append((text, ok)))
        model.live_taken.connect(self.taken.append)
        model.state_changed.connect(self.states.append)

    @property
    def errors(self) -> list[str]:
        return [text for text, error in self.messages if error]


def make_model(studio, jobs, tmp_path, **options) -> tuple[SpaceTimeWorkflow, Recorder]:
    model = SpaceTimeWorkflow(studio, jobs, sessions_root=tmp_path / "sessions", **options)
    return model, Recorder(model)


def write_session(path, *, sheet_count: int | None = None, frames: int = FRAMES) -> np.ndarray:
    """A synthetic sphere sweep (64×48, 40 frames); returns the true sub-frame depth."""
    depth = true_depth((HEIGHT, WIDTH), FRAMES, kind="sphere")
    profile = {} if sheet_count is None else {"sheet_projector": {"sheet_count": sheet_count}}
    writer = SessionWriter.create(path, profile=profile, plan={"name": "sweep", "params": {}},
                                  capacity=frames)
    for t, frame in enumerate(iter_frames(depth, FRAMES, seed=3)):
        if t >= frames:
            break
        writer.append_frame(frame, step_index=t,
                            metadata={"sheet": t, "angle_rad": 0.0, "laser_on": True})
    writer.finish(frames)
    writer.close()
    return depth


def write_calibration(path, *, width=WIDTH, height=HEIGHT, sheet_count=None) -> str:
    metadata = {"sheet_count": sheet_count} if sheet_count else None
    return str(write_orthographic_calibration(path, width, height, metadata=metadata))


def open_and_wait(model, jobs, folder) -> None:
    job = model.open_session(folder)
    assert job is not None
    jobs.wait_until(lambda: not job.running and model.state is not SpaceTimeState.LOADING,
                    TIMEOUT_S)
    jobs.wait_idle(TIMEOUT_S)


# --- sweep ------------------------------------------------------------------------------------

def test_a_sweep_fills_the_stack_live_and_its_depth_map_equals_a_batch_detection(
        rig, tmp_path, monkeypatch):
    monkeypatch.delenv("LTSTUDIO_SESSIONS_DIR")      # the model's sessions folder applies
    studio, jobs = rig
    model, seen = make_model(studio, jobs, tmp_path)
    model.mount_object("cylinder", size_mm=25.0, mode="surface")
    jobs.wait_idle(TIMEOUT_S)
    job = model.start_sweep(48)
    assert model.state is SpaceTimeState.SWEEPING and model.camera_frames() is not None
    grown = []                      # (frames in the stack, frames detected) while recording

    def ready() -> bool:
        if model.state is SpaceTimeState.SWEEPING and model.stack is not None:
            grown.append(model.stack.progress())
        return model.state is SpaceTimeState.READY

    jobs.wait_until(ready, TIMEOUT_S)
    assert job.state is JobState.DONE and seen.errors == []
    assert SpaceTimeState.FINISHING in seen.states
    assert any(0 < count < 48 for count, _ in grown)               # seen while recording
    assert any(0 < detected < count for count, detected in grown)  # detection follows
    reader = open_session(model.sweep.session)
    stored = reader.read_frames(0, 48)
    np.testing.assert_array_equal(model.stack.data, stored)       # every frame, in order
    batch = detect_surface(stored, model.params)                  # no calibration chosen
    np.testing.assert_array_equal(model.depth, batch.depth)
    assert batch.points > 500 and f"{batch.points} surface points" in seen.messages[-1][0]
    assert model.sweep.session.parent == tmp_path / "sessions"
    assert model.sweep.session.name.startswith("sweep-") and model.sweep.sheet_count == 48
    # the mounted object is in the stored profile, so a resume rebuilds the same scene
    camera = parse_profile(reader.attributes["profile"]).roles["camera"]
    assert (camera.settings["object"], camera.settings["size_mm"]) == ("cylinder", 25.0)
    assert reader.plan["scene"]["object"] == "cylinder"


def test_parameters_edited_during_a_sweep_are_applied_when_it_ends(rig, tmp_path):
    studio, jobs = rig
    model, seen = make_model(studio, jobs, tmp_path)
    model.start_sweep(12)
    strict = model.params.with_changes(n_min=100000)
    model.set_params(strict)                     # deferred: the sweep detects with its own
    assert model.state is SpaceTimeState.SWEEPING
    jobs.wait_until(lambda: model.state is SpaceTimeState.READY and not jobs.active, TIMEOUT_S)
    assert SpaceTimeState.DETECTING in seen.states
    np.testing.assert_array_equal(model.depth, detect_surface(model.stack.data, strict).depth)
    assert not np.isfinite(model.depth).any() and "no surface found" in seen.messages[-1][0]


# --- sessions ---------------------------------------------------------------------------------

def test_an_opened_session_is_detected_at_its_true_depth(offline, tmp_path):
    studio, jobs = offline
    model, seen = make_model(studio, jobs, tmp_path)
    truth = write_session(tmp_path / "s")
    open_and_wait(model, jobs, tmp_path / "s")
    assert model.state is SpaceTimeState.READY and seen.errors == []
    assert model.stack.count == FRAMES and model.sweep.session == tmp_path / "s"
    np.testing.assert_array_equal(model.sweep.sheets, np.arange(FRAMES))
    finite = np.isfinite(model.depth)
    assert finite.mean() > 0.3
    error = np.abs(model.depth[finite] - truth[finite])
    assert np.median(error) < 0.1 and np.percentile(error, 95) < 0.3
    assert f"{int(finite.sum())} surface points" in seen.messages[-1][0]


def test_stale_redetections_are_cancelled_and_the_newest_parameters_win(offline, tmp_path):
    studio, jobs = offline
    model, seen = make_model(studio, jobs, tmp_path)
    write_session(tmp_path / "s")
    open_and_wait(model, jobs, tmp_path / "s")
    model.set_params(model.params.with_changes(theta_t=-1e5))     # would find nothing
    newest = DetectionParams().with_changes(n_min=10)
    model.set_params(newest)                                      # before the first is done
    jobs.wait_until(lambda: model.state is SpaceTimeState.READY and not jobs.active, TIMEOUT_S)
    assert [s for s in seen.states if s is SpaceTimeState.DETECTING] == [
        SpaceTimeState.DETECTING] * 2
    assert not any("no surface found" in text for text, _ in seen.messages)   # stale: unseen
    np.testing.assert_array_equal(model.depth, detect_surface(model.stack.data, newest).depth)
    assert np.isfinite(model.depth).sum() > 100


@pytest.mark.parametrize("damage", ["missing", "corrupt"])
def test_a_damaged_session_is_refused_with_the_frame_and_the_previous_stack_stays(
        offline, tmp_path, damage):
    studio, jobs = offline
    model, seen = make_model(studio, jobs, tmp_path)
    write_session(tmp_path / "good")
    open_and_wait(model, jobs, tmp_path / "good")
    stack, depth = model.stack, model.depth.copy()
    write_session(tmp_path / "bad")
    chunk = open_session(tmp_path / "bad").chunk_path(27)
    if damage == "missing":
        chunk.unlink()
    else:
        data = bytearray(chunk.read_bytes())
        data[len(data) // 2] ^= 0xFF
        chunk.write_bytes(bytes(data))
    open_and_wait(model, jobs, tmp_path / "bad")
    assert model.state is SpaceTimeState.READY
    (error,) = seen.errors
    assert "frame 27" in error and str(tmp_path / "bad") in error
    assert ("missing" if damage == "missing" else "damaged") in error
    assert model.stack is stack and model.sweep.session == tmp_path / "good"
    np.testing.assert_array_equal(model.depth, depth)


@pytest.mark.parametrize("case", ["empty", "not_a_session", "too_short"])
def test_sessions_without_a_sweep_get_a_reason_naming_the_folder(offline, tmp_path, case):
    studio, jobs = offline
    model, seen = make_model(studio, jobs, tmp_path)
    folder = tmp_path / "s"
    if case == "empty":
        write_session(folder, frames=0)
    elif case == "too_short":
        write_session(folder, frames=2)
    else:
        folder.mkdir()
    open_and_wait(model, jobs, folder)
    assert model.state is SpaceTimeState.EMPTY and model.stack is None
    (error,) = seen.errors
    assert str(folder) in error
    assert {"empty": "has no frames", "too_short": "needs at least 3",
            "not_a_session": str(folder)}[case] in error


# --- calibration ------------------------------------------------------------------------------

def test_a_calibration_of_another_resolution_or_sheet_count_is_refused_with_the_reason(
        offline, tmp_path):
    studio, jobs = offline
    model, seen = make_model(studio, jobs, tmp_path)
    write_session(tmp_path / "s", sheet_count=40)
    open_and_wait(model, jobs, tmp_path / "s")
    assert seen.calibration[-1] == ("no calibration chosen: the 3D view needs one", False)
    model.choose_calibration(write_calibration(tmp_path / "small.npz", width=32, height=24))
    jobs.wait_idle()
    text, usable = seen.calibration[-1]
    assert "32×24" in text and "64×48" in text and not usable
    assert model.request_points() is None
    model.choose_calibration(write_calibration(tmp_path / "long.npz", sheet_count=96))
    jobs.wait_idle()
    text, usable = seen.calibration[-1]
    assert "96-sheet" in text and "40 sheets" in text and "long.npz" in text and not usable
    assert model.request_points() is None
    model.choose_calibration(write_calibration(tmp_path / "good.npz", sheet_count=40))
    jobs.wait_idle()
    assert seen.calibration[-1] == ("calibration good.npz", True) and seen.errors == []


def test_points_are_the_triangulated_true_surface(offline, tmp_path):
    studio, jobs = offline
    model, _ = make_model(studio, jobs, tmp_path)
    truth = write_session(tmp_path / "s")
    open_and_wait(model, jobs, tmp_path / "s")
    studio.set_calibration(write_calibration(tmp_path / "good.npz"))
    shown = []
    model.points_changed.connect(shown.append)
    model.request_points()
    jobs.wait_idle()
    points = shown[-1]
    v, u = np.nonzero(np.isfinite(model.depth))
    assert points is model.points and len(points) == len(v)
    np.testing.assert_allclose(points[:, 0], 0.1 * u, atol=1e-6)
    np.testing.assert_allclose(points[:, 1], 0.1 * v, atol=1e-6)
    np.testing.assert_allclose(points[:, 2], 0.5 * model.depth[v, u], atol=1e-4)
    assert np.median(np.abs(points[:, 2] - 0.5 * truth[v, u])) < 0.05


def _damaged(kind: str, good: bytes, folder) -> bytes:
    if kind == "truncated":
        return good[: len(good) // 2]
    if kind == "bit-flipped":
        data = bytearray(good)
        for offset in range(200, len(data), 997):
            data[offset] ^= 0xFF
        return bytes(data)
    if kind == "empty":
        return b""
    if kind == "text":
        return b"ray_origin = 1, 2, 3\nthis is not a calibration\n"
    return pickle.dumps({"ray_origin": np.zeros((2, 2, 3))})      # pickled


@pytest.mark.parametrize("kind", ["truncated", "bit-flipped", "empty", "text", "pickled"])
def test_a_damaged_calibration_file_is_refused_and_the_current_one_stays(offline, tmp_path,
                                                                          kind):
    studio, jobs = offline
    model, seen = make_model(studio, jobs, tmp_path)
    good = write_calibration(tmp_path / "good.npz")
    model.choose_calibration(good)
    jobs.wait_idle()
    current = studio.calibration
    bad = tmp_path / "bad.npz"
    bad.write_bytes(_damaged(kind, (tmp_path / "good.npz").read_bytes(), tmp_path))
    model.choose_calibration(bad)
    jobs.wait_idle()
    assert studio.calibration is current
    (error,) = seen.errors
    assert str(bad) in error and "\n" not in error and "Traceback" not in error
    text, _ = seen.calibration[-1]
    assert str(bad) in text and "still using good.npz" in text


# --- live view --------------------------------------------------------------------------------

def test_a_live_view_taken_by_another_model_goes_off_and_its_model_is_told(rig, tmp_path):
    studio, jobs = rig
    a, seen_a = make_model(studio, jobs, tmp_path, owner="A")
    b, seen_b = make_model(studio, jobs, tmp_path, owner="B")
    camera = studio.manager.device("camera")
    a.start_live()
    jobs.wait_until(lambda: a.live_frames.get()[0] >= 2, TIMEOUT_S)
    assert studio.streams.live_owner() == "A" and a.camera_frames() is a.live_frames
    b.start_live()
    jobs.wait_until(lambda: b.live_frames.get()[0] >= 2, TIMEOUT_S)
    assert a.live is LiveView.OFF and seen_a.taken == ["B"]
    assert "B took the camera" in seen_a.messages[-1][0]
    assert studio.streams.live_owner() == "B" and b.live is LiveView.ON
    assert seen_a.errors == [] and seen_b.errors == []
    stopped_at = a.live_frames.get()[0]
    jobs.wait_until(lambda: b.live_frames.get()[0] >= 5, TIMEOUT_S)
    assert a.live_frames.get()[0] == stopped_at              # A's mailbox gets no more frames
    b.stop_live()
    jobs.wait_idle()
    assert not camera.streaming and studio.streams.live_owner() is None


def test_a_sweep_takes_the_camera_from_a_live_view_and_refuses_a_new_one(rig, tmp_path):
    studio, jobs = rig
    viewer, seen = make_model(studio, jobs, tmp_path, owner="A")
    sweeper, _ = make_model(studio, jobs, tmp_path, owner="B")
    viewer.start_live()
    jobs.wait_until(lambda: viewer.live_frames.get()[0] >= 1, TIMEOUT_S)
    sweeper.start_sweep(24)
    sweeper.run.pause()                        # keeps the plan (and its claim) running
    jobs.wait_until(lambda: viewer.live is LiveView.OFF, TIMEOUT_S)
    assert seen.taken == [SpaceTimeWorkflow.SWEEP_NAME]
    assert studio.streams.owner() == SpaceTimeWorkflow.SWEEP_NAME
    viewer.start_live()                                    # refused while the plan runs
    jobs.wait_until(lambda: viewer.live is LiveView.OFF and seen.errors, TIMEOUT_S)
    assert f"in use by {SpaceTimeWorkflow.SWEEP_NAME}" in seen.errors[-1]
    sweeper.run.resume()
    jobs.wait_until(lambda: sweeper.state is SpaceTimeState.READY, TIMEOUT_S)
    assert sweeper.stack.count == 24


def test_a_virtual_rig_is_needed_to_mount_an_object(offline, tmp_path):
    studio, jobs = offline
    model, _ = make_model(studio, jobs, tmp_path)
    status = []
    model.object_status.connect(lambda text, error: status.append((text, error)))
    assert model.mount_object("sphere", size_mm=30.0, mode="surface") is None
    assert status == [("the camera is not the virtual rig's: there is no turntable to mount "
                       "an object on", True)]
