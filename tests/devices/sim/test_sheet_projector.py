"""Simulated sheet projector: sheet index, galvo angle map, laser, all through the scene."""
from __future__ import annotations

import math

import pytest

from devices.errors import DeviceNotConnected
from devices.sim.scene import get_scene
from devices.sim.sheet_projector import SimSheetProjector



@pytest.fixture
def projector():
    device = SimSheetProjector("sim://rig", sheet_count=101, galvo_range_deg=[-5.0, 15.0])
    device.connect()
    yield device
    device.close()


def test_connect_writes_the_sheet_count_to_the_scene(projector):
    assert get_scene("sim://rig").snapshot().sheet_count == 101
    assert projector.sheet_count == 101


def test_set_sheet_is_read_back_and_seen_by_the_scene(projector):
    projector.set_sheet(37.25)
    assert projector.sheet == 37.25
    assert get_scene("sim://rig").snapshot().sheet == 37.25


@pytest.mark.parametrize("sheet, angle_deg", [(0, -5.0), (50, 5.0), (100, 15.0), (25, 0.0)])
def test_sheet_index_and_galvo_angle_map_linearly(projector, sheet, angle_deg):
    projector.set_sheet(sheet)
    assert projector.galvo_angle_rad == pytest.approx(math.radians(angle_deg))
    projector.set_sheet(3)
    projector.set_galvo_angle(math.radians(angle_deg))
    assert projector.sheet == pytest.approx(sheet)


@pytest.mark.parametrize("index", [-0.5, 100.01, 1e9, math.nan])
def test_out_of_range_sheet_is_rejected_naming_the_value(projector, index):
    with pytest.raises(ValueError, match=str(index)):
        projector.set_sheet(index)


def test_out_of_range_galvo_angle_is_rejected(projector):
    with pytest.raises(ValueError, match="galvo angle"):
        projector.set_galvo_angle(math.radians(20.0))


def test_laser_switches_in_the_scene_and_goes_off_on_close():
    device = SimSheetProjector("sim://rig")
    device.connect()
    device.set_laser(True)
    assert device.laser_on and get_scene("sim://rig").snapshot().laser_on
    device.set_laser(False)
    assert not get_scene("sim://rig").snapshot().laser_on
    device.set_laser(True)
    device.close()
    assert not get_scene("sim://rig").snapshot().laser_on


def test_operations_need_a_connection():
    device = SimSheetProjector("sim://rig")
    with pytest.raises(DeviceNotConnected):
        device.set_sheet(1)
    with pytest.raises(DeviceNotConnected):
        device.set_laser(True)


@pytest.mark.parametrize("settings, message", [
    ({"sheet_count": 1}, "sheet_count"), ({"galvo_range_deg": [3, 3]}, "galvo_range_deg"),
    ({"sheets": 10}, "unknown setting")])
def test_bad_settings_are_rejected(settings, message):
    with pytest.raises(ValueError, match=message):
        SimSheetProjector("sim://rig", **settings)


def test_self_test_reports_the_state(projector):
    projector.set_sheet(12)
    report = projector.self_test()
    assert report["state"] == {"connected": True, "sheet": 12.0,
                               "galvo_angle_rad": pytest.approx(math.radians(-2.6)),
                               "laser_on": False}
