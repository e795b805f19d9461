"""The renderer says how far a turntable angle's precomputation got (for a waiting display)."""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from processing.rig.render import STAGE_SHARES, RigRenderer
from processing.rig.scene import SceneSetup
from processing.rig.target import CalibrationTarget

ANGLE = math.radians(180.0)


class RecordingRenderer(RigRenderer):
    """A real renderer that notes its own activity where each precomputation stage works."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.at_blocks: list = []
        self.at_surface: list = []

    def _precompute_block(self, pre, block, end, intervals) -> None:
        self.at_blocks.append(self.activity())
        super()._precompute_block(pre, block, end, intervals)

    def _surface_terms(self, pre, intersector, angle, hit_cell) -> None:
        self.at_surface.append(self.activity())
        super()._surface_terms(pre, intersector, angle, hit_cell)


class FailingRenderer(RigRenderer):
    """A real renderer whose precomputation fails in its last stage."""

    def _specks(self, pre, visible_end) -> None:
        raise MemoryError("out of memory in the specks")


def watch(renderer: RigRenderer, work) -> list:
    """Everything ``renderer.activity()`` says while ``work()`` runs (polled by a thread)."""
    seen, stop = [], threading.Event()

    def poll() -> None:
        while not stop.is_set():
            seen.append(renderer.activity())
            stop.wait(0.002)

    poller = threading.Thread(target=poll, name="activity-poller")
    poller.start()
    try:
        work()
    finally:
        stop.set()
        poller.join()
    return seen


@pytest.mark.parametrize("setup", [SceneSetup(), SceneSetup(target=CalibrationTarget("dots"))],
                         ids=["sphere", "dot-target"])
def test_activity_runs_from_none_through_fractions_back_to_none(setup):
    renderer = RecordingRenderer(setup, 96, 72)
    assert renderer.activity() is None
    seen = watch(renderer, lambda: renderer.precompute(ANGLE))
    assert renderer.activity() is None                          # back to idle
    busy = [a for a in seen if a is not None]
    assert busy, "no activity was seen during a precomputation"
    assert {description for description, _ in busy} == {"preparing the 180° view"}
    fractions = [fraction for _, fraction in busy]
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert fractions == sorted(fractions)                       # never runs backwards
    # where each stage works, the fraction is that of the stages before it (or more)
    crossings_and_shadows = STAGE_SHARES["crossings"] + STAGE_SHARES["shadows"]
    assert renderer.at_blocks and all(a is not None and a[1] >= crossings_and_shadows - 1e-12
                                      for a in renderer.at_blocks)
    assert renderer.at_surface == [("preparing the 180° view",
                                    pytest.approx(sum(STAGE_SHARES.values())))]
    # a cached angle needs no precomputation: nothing to report
    again = watch(renderer, lambda: renderer.frame(ANGLE, 0.0, np.random.default_rng(0)))
    assert all(a is None for a in again)


def test_activity_names_the_angle_in_degrees():
    renderer = RecordingRenderer(SceneSetup(), 96, 72)
    renderer.precompute(math.radians(22.5))
    renderer.precompute(-1e-9)                                  # not "-0°"
    assert [a[0] for a in renderer.at_surface] == ["preparing the 22.5° view",
                                                   "preparing the 0° view"]


def test_a_failed_precomputation_leaves_no_activity_behind():
    renderer = FailingRenderer(SceneSetup(), 96, 72)
    with pytest.raises(MemoryError):
        renderer.precompute(ANGLE)
    assert renderer.activity() is None
