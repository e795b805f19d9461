"""Every simulator test starts and ends with no rig scene left over."""
from __future__ import annotations

import pytest

from devices.sim.scene import reset_scenes


@pytest.fixture(autouse=True)
def fresh_scenes():
    reset_scenes()
    yield
    reset_scenes()
