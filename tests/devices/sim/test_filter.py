"""Simulated tunable filter: range, settle time, scene entry."""
from __future__ import annotations

import time

import pytest

from devices.errors import DeviceCancelled, DeviceNotConnected
from devices.sim.filter import SimFilter
from devices.sim.scene import get_scene



@pytest.fixture
def light_filter():
    device = SimFilter("sim://rig/light-filter", min_nm=380.0, max_nm=720.0, settle_s=0.1)
    device.connect()
    yield device
    device.close()


def test_tuning_finishes_after_the_settle_time(light_filter):
    start = time.monotonic()
    status = light_filter.set_wavelength(550.0)
    assert not status.done and light_filter.settling
    status.wait(timeout=2.0)
    assert time.monotonic() - start >= 0.09
    assert status.success and not light_filter.settling
    assert light_filter.wavelength_nm == 550.0


def test_the_wavelength_is_written_to_the_scene_under_the_filter_name(light_filter):
    light_filter.set_wavelength(600.0).wait(2.0)
    assert get_scene("sim://rig").snapshot().filter_wavelengths_nm == {"light-filter": 600.0}


def test_starts_at_min_nm_and_keeps_the_scene_value_on_reconnect():
    device = SimFilter("sim://rig/camera-filter", min_nm=400.0, max_nm=720.0, settle_s=0)
    with device:
        assert device.wavelength_nm == 400.0
        assert device.set_wavelength(512.5).done
    again = SimFilter("sim://rig/camera-filter", min_nm=400.0, max_nm=720.0)
    with again:
        assert again.wavelength_nm == 512.5


@pytest.mark.parametrize("wavelength", [379.9, 720.5, -1.0])
def test_out_of_range_is_rejected_naming_the_range(light_filter, wavelength):
    with pytest.raises(ValueError, match="380 … 720 nm"):
        light_filter.set_wavelength(wavelength)
    assert light_filter.wavelength_range_nm == (380.0, 720.0)
    assert light_filter.wavelength_nm == 380.0


def test_a_new_wavelength_replaces_the_pending_one(light_filter):
    first = light_filter.set_wavelength(500.0)
    second = light_filter.set_wavelength(510.0)
    assert isinstance(first.error, DeviceCancelled)
    second.wait(2.0)
    assert light_filter.wavelength_nm == 510.0


def test_close_while_settling_cancels(light_filter):
    status = light_filter.set_wavelength(450.0)
    light_filter.close()
    assert isinstance(status.error, DeviceCancelled)


def test_needs_a_connection_and_valid_settings():
    with pytest.raises(DeviceNotConnected):
        SimFilter("sim://rig/f").set_wavelength(500)
    with pytest.raises(ValueError, match="min_nm must be below max_nm"):
        SimFilter("sim://rig/f", min_nm=700, max_nm=400)
    with pytest.raises(ValueError, match="settle_s"):
        SimFilter("sim://rig/f", settle_s=-1)
