"""Fixtures of the workflow-model tests: a studio on a small virtual rig, without Qt."""
from __future__ import annotations

import tomllib

import pytest
import tomli_w

from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.workflows.jobs import ThreadJobs
from devices.workflows.studio import StudioState
from resources import VIRTUAL_PROFILE

TIMEOUT_S = 120.0


@pytest.fixture
def small_rig(tmp_path):
    """Factory: ``small_rig(**sheet_projector)`` → ``(StudioState, ThreadJobs)`` on the virtual
    rig at 160 × 120 with a fast turntable, devices connected; the jobs are waited for and the
    devices closed after the test."""
    made = []

    def start(**sheet_projector):
        data = tomllib.loads(VIRTUAL_PROFILE.read_text())
        data["camera"].update(width=160, height=120)
        data["sheet_projector"].update(sheet_projector)
        data["turntable"].update(speed_deg_per_s=720.0)
        path = tmp_path / f"small-{len(made)}.toml"
        path.write_text(tomli_w.dumps(data))
        manager = DeviceManager(load_profile(path))
        manager.connect_all()
        studio, jobs = StudioState(manager), ThreadJobs()
        made.append((manager, jobs))
        return studio, jobs

    yield start
    for manager, jobs in made:
        jobs.wait_idle(TIMEOUT_S)
        assert jobs.shutdown()
        manager.close_all()
