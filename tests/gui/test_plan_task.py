"""Plans run from the GUI through the task mechanism: progress, pause, resume, cancel, failures."""
from __future__ import annotations

import math
import threading
import time

import pytest
from PySide6.QtCore import Qt

from devices.plans.library import dry_run, make_plan
from processing.io.session import SessionWriter, open_session
from widgets.common.plan_task import submit_plan


@pytest.fixture
def studio(make_studio, small_rig_profile):
    """A studio on the virtual rig at 160 × 120: what a plan task does does not depend on the
    frame size (the shipped 640 × 480 only makes each first frame slower)."""
    return make_studio(profile=small_rig_profile(160, 120))


def _writer(path, steps):
    return SessionWriter.create(path, profile={}, plan={"name": "sweep"},
                                capacity=dry_run(steps).captures)


def test_sweep_runs_pauses_resumes_and_cancels_with_devices_safe(qtbot, studio, tmp_path):
    context = studio.context
    projector = context.devices.manager.device("sheet_projector")
    steps = list(make_plan({"name": "sweep", "params": {"sheets": 400}}))
    writer = _writer(tmp_path / "s", steps)
    # The run stops in on_frame (on its own thread, after the frame is stored) at frame
    # `hold_at`, until the test has clicked Cancel: the cancel then takes effect at a known
    # frame, however fast the machine runs the sweep.
    hold_at, holding, release = [None], threading.Event(), threading.Event()

    def on_frame(index, _frame):
        if hold_at[0] is not None and index >= hold_at[0]:
            holding.set()
            release.wait(20)

    plan = submit_plan(context, steps, name="sweep", writer=writer, on_frame=on_frame)
    row = studio.task_panel.rows[plan.task.id]
    assert not row.pause_button.isHidden(), "plans can be paused from the task panel"
    qtbot.waitUntil(lambda: plan.latest_frame.get()[0] >= 5, timeout=20000)

    qtbot.mouseClick(row.pause_button, Qt.LeftButton)
    assert plan.paused and row.pause_button.text() == "Resume"
    # The runner switches the sweep's laser off when it reaches the pause point (between
    # steps): from then on the frame count is final.
    qtbot.waitUntil(lambda: not projector.laser_on, timeout=20000)
    paused_at = plan.latest_frame.get()[0]
    time.sleep(0.3)                      # time passes while paused: nothing may be captured
    assert plan.latest_frame.get()[0] == paused_at, "no frame is captured while paused"
    assert not projector.laser_on

    hold_at[0] = paused_at + 5
    qtbot.mouseClick(row.pause_button, Qt.LeftButton)
    assert holding.wait(20), "the resumed sweep did not reach the frame the test holds it at"
    assert projector.laser_on, "resume switches the laser back on"
    with qtbot.waitSignal(plan.task.finished, timeout=20000):
        qtbot.mouseClick(row.cancel_button, Qt.LeftButton)
        release.set()
    assert plan.task.state == "cancelled" and plan.task.result is None
    assert projector.laser_on is False
    reader = open_session(tmp_path / "s")
    assert reader.frames_written == paused_at + 6, "the run ends at the step after the cancel"
    assert reader.verify().ok


def test_cable_pulled_mid_move_marks_device_and_keeps_frames(qtbot, studio, tmp_path):
    context = studio.context
    steps = list(make_plan({"name": "sweep",
                            "params": {"sheets": 20, "angles_rad": [0.0, math.pi]}}))
    writer = _writer(tmp_path / "s", steps)
    turntable = context.devices.manager.device("turntable")
    plan = submit_plan(context, steps, name="two-angle sweep", writer=writer, start=False)
    with qtbot.waitSignal(plan.task.finished, timeout=30000):
        plan.task.start()
        qtbot.waitUntil(lambda: plan.latest_frame.get()[0] >= 19, timeout=20000)
        qtbot.waitUntil(lambda: turntable.moving, timeout=10000)
        turntable.disconnect()           # the cable comes out during the move to 180°
    assert plan.task.state == "failed"
    assert type(plan.task.error).__name__ == "DeviceDisconnected"
    item = studio.device_panel.role_items["turntable"]
    qtbot.waitUntil(lambda: item.text(1) == "error", timeout=5000)
    assert "DeviceDisconnected" in item.toolTip(1)
    panel = studio.notification_panel

    def reported() -> bool:        # the task, its error type and what happened, as an error
        rows = [panel.list.topLevelItem(i) for i in range(panel.list.topLevelItemCount())]
        return any(row.text(1) == "error" and row.text(2).startswith(
            "two-angle sweep failed: DeviceDisconnected: sim-turntable: cable pulled")
            for row in rows)

    qtbot.waitUntil(reported, timeout=5000)
    reader = open_session(tmp_path / "s")
    assert reader.frames_written == 20 and reader.verify().ok
    assert context.devices.manager.device("sheet_projector").laser_on is False
