"""The shared rig scene: URL lookup, turntable motion model, consistent snapshots."""
from __future__ import annotations

import math
import threading

import pytest

from devices.sim.scene import (RigScene, TurntableMotion, get_scene, part_name, reset_scenes,
                               scene_key)



class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_devices_naming_the_same_scene_share_it():
    rig = get_scene("sim://rig")
    assert get_scene("sim://rig") is rig
    assert get_scene("sim://rig/light-filter") is rig
    assert get_scene("sim://other") is not rig
    reset_scenes()
    assert get_scene("sim://rig") is not rig


@pytest.mark.parametrize("url", ["/dev/ttyUSB0", "rig", "sim://", "socket://sim:1"])
def test_non_sim_urls_are_rejected(url):
    with pytest.raises(ValueError, match="sim://rig"):
        scene_key(url)


def test_part_name_is_the_path_else_the_scene_name():
    assert part_name("sim://rig/light-filter") == "light-filter"
    assert part_name("sim://camera-filter") == "camera-filter"


def test_motion_interpolates_linearly_and_clamps():
    motion = TurntableMotion(start_angle_rad=0.0, target_angle_rad=-2.0, start_time_s=10.0,
                             speed_rad_per_s=0.5)
    assert motion.duration_s == pytest.approx(4.0)
    assert motion.angle_at(9.0) == 0.0
    assert motion.angle_at(11.0) == pytest.approx(-0.5)
    assert motion.angle_at(13.0) == pytest.approx(-1.5)
    assert motion.angle_at(20.0) == -2.0


def test_turntable_moves_in_clock_time_and_stops_where_it_is():
    clock = FakeClock()
    scene = RigScene("sim://test", clock=clock)
    scene.start_turntable_move(math.pi, speed_rad_per_s=math.pi / 2)   # 2 s
    clock.now += 0.5
    assert scene.turntable_angle_rad() == pytest.approx(math.pi / 4)
    assert scene.turntable_moving()
    assert scene.stop_turntable() == pytest.approx(math.pi / 4)
    clock.now += 5.0
    assert scene.turntable_angle_rad() == pytest.approx(math.pi / 4)
    assert not scene.turntable_moving()


def test_a_new_move_starts_from_the_interpolated_angle():
    clock = FakeClock()
    scene = RigScene("sim://test", clock=clock)
    first = scene.start_turntable_move(2.0, speed_rad_per_s=1.0)
    clock.now += 1.0
    second = scene.start_turntable_move(0.0, speed_rad_per_s=1.0)
    assert second.start_angle_rad == pytest.approx(1.0)
    scene.finish_turntable_move(first)          # stale: must not override the new move
    clock.now += 0.25
    assert scene.turntable_angle_rad() == pytest.approx(0.75)
    scene.finish_turntable_move(second)
    assert scene.turntable_angle_rad() == 0.0


def test_zero_or_negative_speed_is_rejected():
    with pytest.raises(ValueError, match="speed"):
        RigScene("sim://test").start_turntable_move(1.0, 0.0)


def test_snapshot_is_consistent_and_immutable():
    scene = RigScene("sim://test")
    scene.set_sheet_count(64)
    scene.set_sheet(12.5, 0.1)
    scene.set_laser(True)
    scene.set_light_source("xenon")
    scene.set_filter_wavelength("light-filter", 550.0)
    scene.mount_object("goblet", size_mm=30.0)
    snap = scene.snapshot()
    assert (snap.sheet, snap.sheet_count, snap.galvo_angle_rad) == (12.5, 64, 0.1)
    assert snap.laser_on
    assert (snap.light_source, snap.object_name) == ("xenon", "goblet")
    assert (snap.setup.object, snap.setup.size_mm) == ("goblet", 30.0)
    assert snap.filter_wavelengths_nm == {"light-filter": 550.0}
    with pytest.raises(TypeError):
        snap.filter_wavelengths_nm["light-filter"] = 600.0   # type: ignore[index]
    scene.set_filter_wavelength("light-filter", 600.0)
    assert snap.filter_wavelengths_nm["light-filter"] == 550.0


def test_shrinking_the_sheet_count_brings_an_out_of_range_sheet_back_to_zero():
    scene = RigScene("sim://test")
    scene.set_sheet(200.0, 0.0)
    scene.set_sheet_count(100)
    assert scene.snapshot().sheet == 0.0


def test_concurrent_writers_never_produce_a_torn_snapshot():
    scene = RigScene("sim://test")
    stop = threading.Event()

    def writer(offset: int) -> None:
        i = offset
        while not stop.is_set():
            scene.set_sheet(float(i), 2.0 * i)   # galvo angle is always twice the sheet
            i += 2

    threads = [threading.Thread(target=writer, args=(k,)) for k in (0, 1)]
    for thread in threads:
        thread.start()
    try:
        torn = [s for s in (scene.snapshot() for _ in range(5000))
                if s.galvo_angle_rad != 2.0 * s.sheet]
    finally:
        stop.set()
        for thread in threads:
            thread.join()
    assert torn == []
