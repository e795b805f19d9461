"""`ltstudio devices check` in a child process against emulated firmware on pseudo-terminals."""
from __future__ import annotations

import json
import os
import sys
import tomllib
from pathlib import Path

import pytest
import tomli_w

from devices.sim.emulators import FW102CFirmware, GrblFirmware, PtyEmulator, VariSpecFirmware
from resources import VIRTUAL_PROFILE
from tests.cli_server import run as cli_run

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def emulators(tmp_path):
    running = {
        "grbl": PtyEmulator(GrblFirmware(), link_path=tmp_path / "ttyGRBL").start(),
        "fw102c": PtyEmulator(FW102CFirmware(), link_path=tmp_path / "ttyFW").start(),
        "varispec": PtyEmulator(VariSpecFirmware(), link_path=tmp_path / "ttyLCTF").start(),
    }
    yield running
    for emulator in running.values():
        emulator.stop()


def _profile(tmp_path: Path, emulators) -> Path:
    """The virtual rig with its turntable and filters replaced by the emulated GRBL table,
    VariSpec and FW102C (the camera at 160 × 120: its self-test renders a frame)."""
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=160, height=120)
    data["turntable"] = {"plugin": "grbl-turntable", "url": emulators["grbl"].slave_path,
                         "home_on_connect": True}
    data["light_filter"] = {"plugin": "varispec-lctf", "url": emulators["varispec"].slave_path}
    data["camera_filter"] = {"plugin": "fw102c-wheel", "url": emulators["fw102c"].slave_path,
                             "filters_nm": [400, 450, 500, 550, 600, 650]}
    profile = tmp_path / "bench.toml"
    profile.write_text(tomli_w.dumps(data))
    return profile


def test_devices_check_reports_every_role_ok(tmp_path, emulators):
    profile = _profile(tmp_path, emulators)
    result = cli_run([sys.executable, "-m", "app", "devices", "check", "--profile",
                      str(profile), "--json"], cwd=REPO, capture_output=True, text=True,
                     timeout=120, env={**os.environ})
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["ok"] is True
    assert {r: v["status"] for r, v in report["roles"].items()} == dict.fromkeys(
        ["camera", "sheet_projector", "light_selector", "audio_out", "turntable",
         "light_filter", "camera_filter"], "ok")
    assert "GRBL 1.1" in report["roles"]["turntable"]["identity"]
    assert "FW102C" in report["roles"]["camera_filter"]["identity"]
    # the child really talked to the emulators over the ptys
    assert b"$H" in b"".join(emulators["grbl"].firmware.commands())
    assert any(c.startswith(b"pos=") for c in emulators["fw102c"].firmware.commands())
    assert any(c.startswith(b"W ") for c in emulators["varispec"].firmware.commands())


def test_devices_check_names_the_role_that_does_not_answer(tmp_path, emulators):
    profile = _profile(tmp_path, emulators)
    emulators["fw102c"].mute = True
    result = cli_run([sys.executable, "-m", "app", "devices", "check", "--profile",
                      str(profile), "--json"], cwd=REPO, capture_output=True, text=True,
                     timeout=120)
    assert result.returncode == 1
    report = json.loads(result.stdout)
    wheel = report["roles"]["camera_filter"]
    assert wheel["status"] == "error" and "DeviceTimeout" in wheel["error"]
    assert emulators["fw102c"].slave_path in wheel["error"]    # the port, as the profile names it
    assert report["roles"]["turntable"]["status"] == "ok"
