"""Simulated light selector."""
from __future__ import annotations

import pytest

from devices.errors import DeviceNotConnected
from devices.sim.light_selector import SimLightSelector
from devices.sim.scene import get_scene



def test_selects_a_source_in_the_scene_and_switches_all_off_on_close():
    selector = SimLightSelector("sim://rig", sources=["xenon", "uv-led-365"])
    selector.connect()
    assert selector.sources == ("xenon", "uv-led-365")
    assert selector.selected is None
    selector.select("uv-led-365")
    assert selector.selected == "uv-led-365"
    assert get_scene("sim://rig").snapshot().light_source == "uv-led-365"
    selector.select(None)
    assert get_scene("sim://rig").snapshot().light_source is None
    selector.select("xenon")
    selector.close()
    assert get_scene("sim://rig").snapshot().light_source is None


def test_unknown_source_is_rejected_listing_the_sources():
    with SimLightSelector("sim://rig") as selector:
        with pytest.raises(ValueError, match="halogen.*xenon, uv-led-365, uv-led-405"):
            selector.select("halogen")
        assert selector.selected is None


def test_needs_a_connection():
    with pytest.raises(DeviceNotConnected):
        SimLightSelector("sim://rig").select("xenon")


@pytest.mark.parametrize("sources", ["xenon", [""], ["a", "a"], [1]])
def test_bad_sources_setting_is_rejected(sources):
    with pytest.raises(ValueError, match="sources|duplicate"):
        SimLightSelector("sim://rig", sources=sources)
