"""The space-time viewer's workflow opens imported sessions like recorded ones (no Qt)."""
from __future__ import annotations

import numpy as np
import pytest
import tifffile

from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.workflows.jobs import ThreadJobs
from devices.workflows.spacetime import SpaceTimeState, SpaceTimeWorkflow
from devices.workflows.studio import StudioState
from processing.io.image_import import import_images
from processing.io.session import open_session
from processing.spacetime import detect_surface
from processing.spacetime.params import default_params_path, load_params
from processing.spacetime.synthetic import iter_frames, true_depth
from resources import VIRTUAL_PROFILE
from tests.processing.spacetime.test_peak import stripe_stack, true_peak_times

TIMEOUT_S = 120.0


@pytest.fixture
def offline():
    studio, jobs = StudioState(DeviceManager(load_profile(VIRTUAL_PROFILE))), ThreadJobs()
    yield studio, jobs
    jobs.wait_idle(TIMEOUT_S)
    assert jobs.shutdown()


def import_tiffs(tmp_path, frames, **options):
    (tmp_path / "in").mkdir()
    for index, frame in enumerate(frames):
        tifffile.imwrite(tmp_path / "in" / f"frame_{index}.tif", frame)
    import_images([tmp_path / "in"], tmp_path / "s", **options)
    return tmp_path / "s"


def open_and_wait(model, jobs, folder, orientation=0) -> list[tuple[str, bool]]:
    messages = []
    model.message.connect(lambda text, error: messages.append((text, error)))
    job = model.open_session(folder, orientation)
    assert job is not None
    jobs.wait_until(lambda: not job.running and model.state is not SpaceTimeState.LOADING,
                    TIMEOUT_S)
    jobs.wait_idle(TIMEOUT_S)
    return messages


def test_an_imported_16_bit_sweep_opens_and_is_detected_like_a_recorded_one(offline, tmp_path):
    studio, jobs = offline
    depth = true_depth((48, 64), 40, kind="sphere")
    frames = np.stack(list(iter_frames(depth, 40, seed=3)))
    folder = import_tiffs(tmp_path, frames)
    model = SpaceTimeWorkflow(studio, jobs, sessions_root=tmp_path / "sessions")
    messages = open_and_wait(model, jobs, folder)
    assert model.state is SpaceTimeState.READY
    assert [text for text, error in messages if error] == []
    np.testing.assert_array_equal(model.stack.data, frames)              # bit for bit
    np.testing.assert_array_equal(model.depth, detect_surface(frames, model.params).depth)
    finite = np.isfinite(model.depth)
    assert finite.mean() > 0.3
    assert np.median(np.abs(model.depth[finite] - depth[finite])) < 0.1  # the true surface
    assert model.sweep.session == folder and model.sweep.sheet_count == 40
    assert model.calibration_problem() == "no calibration chosen: the 3D view needs one"
    model.close()


def test_peak_mode_in_the_viewer_finds_the_stripes_peak_times(offline, tmp_path):
    studio, jobs = offline
    sweeps = np.concatenate([stripe_stack(seed=4), np.roll(stripe_stack(seed=5), 3, axis=0)])
    folder = import_tiffs(tmp_path, sweeps, angles_deg=[0, 180])
    params = load_params(default_params_path("peak"))
    model = SpaceTimeWorkflow(studio, jobs, sessions_root=tmp_path / "sessions", params=params)
    open_and_wait(model, jobs, folder, orientation=1)
    assert model.state is SpaceTimeState.READY and model.sweep.angle_rad == pytest.approx(np.pi)
    np.testing.assert_array_equal(model.stack.data, open_session(folder).read_frames(40, 80))
    assert np.abs(model.depth - (true_peak_times() + 3)).max() < 0.05
    model.close()
