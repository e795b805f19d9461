"""Simulated turntable: real-time moves, cancel, stop, home, simulated cable pull."""
from __future__ import annotations

import math
import time

import pytest

from devices.errors import DeviceCancelled, DeviceDisconnected
from devices.sim.scene import get_scene
from devices.sim.turntable import SimTurntable
from tests.waiting import wait_until

SPEED_DEG_PER_S = 180.0



@pytest.fixture
def turntable():
    device = SimTurntable("sim://rig", speed_deg_per_s=SPEED_DEG_PER_S)
    device.connect()
    yield device
    device.close()


def angle_bounds(start: float, started: float, before: float, after: float,
                 target: float) -> tuple[float, float]:
    """The angles a move begun between ``start`` and ``started`` (monotonic clock) can have
    reached when read between ``before`` and ``after``, at SPEED_DEG_PER_S from 0."""
    speed = math.radians(SPEED_DEG_PER_S)
    return (min(speed * (before - started), target) - 1e-9,
            min(speed * (after - start), target) + 1e-9)


def test_a_move_takes_angle_over_speed_and_ends_at_the_target(turntable):
    target = math.radians(36.0)                 # 0.2 s at 180°/s
    start = time.monotonic()
    status = turntable.move_to(target)
    started = time.monotonic()
    assert not status.done
    time.sleep(0.1)                             # let the table turn part of the way
    before = time.monotonic()
    angle = turntable.angle_rad
    low, high = angle_bounds(start, started, before, time.monotonic(), target)
    assert low <= angle <= high                 # speed × time, along the way
    status.wait(timeout=2.0)
    elapsed = time.monotonic() - start
    assert status.success
    assert 0.19 <= elapsed < 1.0
    assert turntable.angle_rad == target
    assert get_scene("sim://rig").turntable_angle_rad() == target


def test_cancel_stops_at_the_interpolated_angle(turntable):
    target = math.radians(90.0)                      # 0.5 s
    start = time.monotonic()
    status = turntable.move_to(target)
    started = time.monotonic()
    time.sleep(0.1)                                  # let the table turn part of the way
    before = time.monotonic()
    status.cancel()
    after = time.monotonic()
    stopped = turntable.angle_rad
    assert isinstance(status.error, DeviceCancelled)
    low, high = angle_bounds(start, started, before, after, target)
    assert low <= stopped <= high and stopped < target
    time.sleep(0.05)                                 # time passes: a stopped table stays put
    assert turntable.angle_rad == stopped
    with pytest.raises(DeviceCancelled):
        status.wait(0)


def test_stop_ends_the_move_in_progress(turntable):
    status = turntable.move_to(math.radians(-90.0))
    wait_until(lambda: turntable.angle_rad < 0.0, what="the table turning")
    turntable.stop()
    assert isinstance(status.error, DeviceCancelled)
    assert not turntable.moving
    turntable.stop()                                 # stopping a still table is harmless


def test_a_new_move_replaces_the_one_in_progress(turntable):
    first = turntable.move_to(math.radians(90.0))
    wait_until(lambda: turntable.angle_rad > 0.0, what="the table turning")
    second = turntable.move_to(math.radians(-10.0))
    assert isinstance(first.error, DeviceCancelled)
    second.wait(timeout=2.0)
    assert turntable.angle_rad == pytest.approx(math.radians(-10.0))


def test_home_returns_to_zero(turntable):
    turntable.move_to(math.radians(20.0)).wait(2.0)
    turntable.home().wait(2.0)
    assert turntable.angle_rad == 0.0


def test_close_during_a_move_cancels_it(turntable):
    status = turntable.move_to(math.radians(180.0))
    turntable.close()
    assert isinstance(status.error, DeviceCancelled)


def test_fail_after_s_pulls_the_cable_mid_move():
    device = SimTurntable("sim://rig", speed_deg_per_s=90.0, fail_after_s=0.15)
    device.connect()
    try:
        status = device.move_to(math.radians(90.0))      # 1 s, cut after 0.15 s
        with pytest.raises(DeviceDisconnected, match="cable pulled"):
            status.wait(timeout=2.0)
        with pytest.raises(DeviceDisconnected):
            device.angle_rad
        with pytest.raises(DeviceDisconnected):
            device.move_to(0.0)
        assert device.state() == {"connected": True, "cable": "pulled"}
        frozen = get_scene("sim://rig").turntable_angle_rad()
        assert math.radians(5.0) < frozen < math.radians(45.0)
    finally:
        device.close()


def test_disconnect_fails_the_move_and_reconnecting_recovers(turntable):
    status = turntable.move_to(math.radians(90.0))
    wait_until(lambda: turntable.angle_rad > 0.0, what="the table turning")
    turntable.disconnect()
    with pytest.raises(DeviceDisconnected, match="sim://rig"):
        status.wait(timeout=1.0)
    turntable.close()
    turntable.connect()
    turntable.move_to(0.0).wait(timeout=2.0)
    assert turntable.angle_rad == 0.0


@pytest.mark.parametrize("angle", [math.nan, math.inf, "east"])
def test_a_bad_target_is_rejected(turntable, angle):
    with pytest.raises(ValueError, match="turntable angle"):
        turntable.move_to(angle)


def test_self_test_makes_a_small_move_and_comes_back(turntable):
    turntable.move_to(0.3).wait(2.0)
    report = turntable.self_test()
    assert report["state"]["angle_rad"] == pytest.approx(0.3)
    assert report["state"]["moving"] is False


def test_bad_speed_is_rejected():
    with pytest.raises(ValueError, match="speed_deg_per_s"):
        SimTurntable("sim://rig", speed_deg_per_s=0)
