"""resources/profiles/emulated.toml: the real serial drivers against in-process emulators."""
from __future__ import annotations

import threading
import tomllib
from pathlib import Path

import pytest

from devices.manager import DeviceManager
from devices.profile import load_profile

PROFILES = Path(__file__).resolve().parents[3] / "resources" / "profiles"
SERIAL_ROLES = {"turntable": ("grbl-turntable", "pty-emulator://grbl"),
                "light_filter": ("varispec-lctf", "pty-emulator://varispec"),
                "camera_filter": ("fw102c-wheel", "pty-emulator://fw102c")}


def read(name: str) -> dict:
    return tomllib.loads((PROFILES / name).read_text(encoding="utf-8"))


def test_serial_roles_point_at_emulators_and_the_rest_is_the_virtual_rig():
    emulated, virtual = read("emulated.toml"), read("virtual.toml")
    for role, (plugin, url) in SERIAL_ROLES.items():
        assert (emulated[role]["plugin"], emulated[role]["url"]) == (plugin, url)
    assert emulated["camera_filter"]["filters_nm"] == [400, 450, 500, 550, 600, 650]
    for role in ("camera", "sheet_projector", "light_selector", "audio_out"):
        assert emulated[role] == virtual[role]
    assert set(emulated) == set(virtual)


@pytest.mark.parametrize("role", sorted(SERIAL_ROLES))
def test_device_manager_connects_and_self_tests_each_serial_role(role):
    manager = DeviceManager(load_profile(PROFILES / "emulated.toml"))
    try:
        slot = manager.connect(role)
        assert slot.state == "connected", slot.error
        device = manager.device(role)
        assert device.port.emulator is not None and device.port.emulator.running
        result = device.self_test()
        assert result["identify"] == slot.identity
    finally:
        manager.close_all()
    assert not [t for t in threading.enumerate() if t.name.startswith("pty-emulator")]
