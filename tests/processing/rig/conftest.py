"""Small renderers shared by the rig tests (a precomputation takes about a second)."""
from __future__ import annotations

import pytest

from processing.rig.render import RigRenderer
from processing.rig.scene import SceneSetup

ANGLE = 0.3


@pytest.fixture(scope="session")
def sphere_renderer():
    renderer = RigRenderer(SceneSetup(object="sphere", size_mm=40.0), 160, 120)
    renderer.precompute(ANGLE)
    return renderer


@pytest.fixture(scope="session")
def volume_renderer():
    renderer = RigRenderer(SceneSetup(object="cylinder", size_mm=40.0, mode="volume"), 160, 120)
    renderer.precompute(0.0)
    return renderer
