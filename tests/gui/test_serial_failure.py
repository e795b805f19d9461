"""A serial cable pulled mid-move: typed error in the GUI, a responsive window, reconnect on request."""
from __future__ import annotations

import math
import time

import pytest
from PySide6.QtCore import Qt, QTimer

from devices.plans.steps import MoveTurntable
from devices.sim.emulators import GrblFirmware, PtyEmulator
from widgets.common.plan_task import submit_plan

VIRTUAL_ROLES = ("camera", "sheet_projector", "light_filter", "camera_filter", "light_selector",
                 "audio_out")


@pytest.fixture
def grbl(tmp_path):
    emulator = PtyEmulator(GrblFirmware(), link_path=tmp_path / "ttyACM0").start()
    yield emulator
    emulator.stop()


@pytest.fixture
def bench_profile(tmp_path, grbl):
    from resources import VIRTUAL_PROFILE

    virtual = VIRTUAL_PROFILE.read_text()
    profile = tmp_path / "bench.toml"
    profile.write_text(virtual.replace('plugin = "sim-turntable"\nurl = "sim://rig"\nspeed_deg_per_s = 90.0',
                                       f'plugin = "grbl-turntable"\nurl = "{grbl.port_path}"\n'
                                       "speed_deg_per_s = 30.0\ntimeout_s = 0.5"))
    assert "grbl-turntable" in profile.read_text()
    return profile


def test_pulled_cable_shows_typed_error_and_reconnects(qtbot, make_studio, grbl, bench_profile):
    port = grbl.port_path
    studio = make_studio(profile=bench_profile)
    devices = studio.context.devices
    assert devices.slot("turntable").state == "connected", devices.slot("turntable").error
    plan = submit_plan(studio.context, [MoveTurntable(math.radians(170.0))], name="turn",
                       start=False)
    ticks = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.monotonic()))
    timer.start(20)
    with qtbot.waitSignal(plan.task.finished, timeout=20000):
        plan.task.start()
        qtbot.wait(400)                    # the table is turning (30°/s)
        grbl.disconnect()                  # the USB cable comes out
    timer.stop()
    assert plan.task.state == "failed"
    error = plan.task.error
    assert type(error).__name__ == "DeviceDisconnected"
    assert port in str(error)
    # the GUI thread kept running its timers throughout: never a gap of a second
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert ticks and max(gaps) < 1.0
    item = studio.device_panel.role_items["turntable"]
    qtbot.waitUntil(lambda: item.text(1) == "error", timeout=5000)
    assert "DeviceDisconnected" in item.toolTip(1)
    notifications = studio.notification_panel.list
    assert any("DeviceDisconnected" in notifications.topLevelItem(i).text(2)
               for i in range(notifications.topLevelItemCount()))
    for role in VIRTUAL_ROLES:                   # the other devices are unaffected
        assert devices.slot(role).state == "connected"
    # a reconnect while the cable is still out fails with a clear reason
    studio.device_panel.tree.setCurrentItem(item)
    qtbot.mouseClick(studio.device_panel.reconnect_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: item.text(1) == "error" and not studio.context.tasks.active,
                    timeout=10000)
    assert port in devices.slot("turntable").error
    # cable back in: reconnect works
    grbl.start()
    qtbot.mouseClick(studio.device_panel.reconnect_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: item.text(1) == "connected", timeout=10000)
    assert "GRBL" in devices.slot("turntable").identity
