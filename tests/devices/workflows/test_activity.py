"""What the studio waits for, said while it waits: a plan step or a live view held up by the
virtual rig preparing a new turntable angle (real devices, `ThreadJobs`, no Qt)."""
from __future__ import annotations

import math
import re

import pytest

from devices.plans.steps import Capture, MoveTurntable
from devices.protocols import REPORTS_ACTIVITY
from devices.sim.scene import reset_scenes
from devices.workflows import plan_run
from devices.workflows.plan_run import PlanRun, device_activity, submit_plan_run
from devices.workflows.spacetime import SpaceTimeWorkflow
from devices.workflows.studio import capabilities

TIMEOUT_S = 120.0
# angles no other test renders, so the shared renderer has to precompute them here
PLAN_ANGLE_DEG = 137.0
LIVE_ANGLE_DEG = 151.0


@pytest.fixture
def fresh_scenes():
    """The tests turn the table: the next test gets a new scene, not the turned one."""
    reset_scenes()
    yield
    reset_scenes()


@pytest.fixture
def rig(fresh_scenes, small_rig, monkeypatch):
    """A fresh virtual rig at 160×120 with a fast turntable; plan steps polled every 20 ms (a
    precomputation at this size may take well under a second on a fast machine)."""
    monkeypatch.setattr(plan_run, "ACTIVITY_POLL_S", 0.02)
    return small_rig()


def test_the_virtual_camera_declares_that_it_reports_activity(rig):
    studio, _ = rig
    camera = studio.manager.device("camera")
    assert REPORTS_ACTIVITY in capabilities(camera)
    assert device_activity(camera) is None                  # idle: nothing holds a frame up
    assert device_activity(studio.manager.device("turntable")) is None   # does not declare it


def test_a_capture_at_a_new_angle_says_the_rig_prepares_it_in_the_task_and_the_run(rig):
    studio, jobs = rig
    plan = [MoveTurntable(math.radians(PLAN_ANGLE_DEG)), Capture("probe target")]
    run = PlanRun(studio.manager, plan=plan, sink=None, roles={"camera", "turntable"},
                  total_steps=len(plan))
    progress: list[tuple[float | None, str]] = []
    outcomes = []
    submit_plan_run(jobs, studio, run, "Probe", on_done=outcomes.append,
                    on_progress=lambda f, m: progress.append((f, m)))
    shown: list[str] = []                                   # what a view shows meanwhile

    def preparing() -> bool:
        if run.activity:
            shown.append(run.activity)
        return "preparing" in (run.activity or "") or bool(outcomes)

    jobs.wait_until(preparing, TIMEOUT_S)
    jobs.wait_idle(TIMEOUT_S)
    assert outcomes and outcomes[0].completed
    prefix = f"step 2 of 2: capture probe target — the virtual rig is preparing the " \
             f"{PLAN_ANGLE_DEG:g}° view ("
    assert shown and shown[-1].startswith(prefix), shown
    waiting = [(f, m) for f, m in progress if "preparing" in m]
    assert waiting, progress
    for fraction, message in waiting:                       # the task panel's lines
        assert message.startswith(prefix), message
        percent = int(re.fullmatch(r".*\((\d+) %\)", message).group(1))
        assert 0 <= percent <= 100
        assert fraction == pytest.approx(0.5)               # the plan's own share: 1 of 2
    assert "preparing" not in progress[-1][1]               # the wait is over: it says so
    assert run.activity is None


def test_the_live_view_says_what_its_first_frame_waits_for(rig):
    studio, jobs = rig
    turntable = studio.manager.device("turntable")
    turntable.move_to(math.radians(LIVE_ANGLE_DEG)).wait(30.0)
    model = SpaceTimeWorkflow(studio, jobs)
    assert model.waiting_text() is None                     # no live view: nothing to say
    texts: list[str] = []

    def preparing() -> bool:
        text = model.waiting_text()
        if text:
            texts.append(text)
        return "preparing" in (text or "") or model.live_frames.get()[1] is not None

    model.start_live()
    jobs.wait_until(preparing, TIMEOUT_S)
    assert model.live_frames.get()[1] is None, "the first frame came before anything was said"
    assert texts[-1].startswith(f"waiting for the camera: the virtual rig is preparing the "
                                f"{LIVE_ANGLE_DEG:g}° view ("), texts
    jobs.wait_until(lambda: model.live_frames.get()[1] is not None, TIMEOUT_S)
    jobs.wait_until(lambda: model.waiting_text() is None, 10.0)   # frames flow: nothing to say
    model.close()
    jobs.wait_idle(TIMEOUT_S)
