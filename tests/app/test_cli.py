"""`ltstudio` command line: version, plugin listing, profile checks, screenshots, bad input."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import tomli_w

from devices.profile import load_profile
from resources import VIRTUAL_PROFILE
from tests.cli_server import run as cli_run

REPO = Path(__file__).resolve().parents[2]
BUILT_IN = {
    "sim-camera": ["camera"], "sim-sheet-projector": ["sheet_projector"],
    "sim-turntable": ["turntable"], "sim-filter": ["light_filter", "camera_filter"],
    "sim-light-selector": ["light_selector"], "sim-audio": ["audio_out"],
    "grbl-turntable": ["turntable"], "fw102c-wheel": ["light_filter", "camera_filter"],
    "varispec-lctf": ["light_filter", "camera_filter"], "opencv-camera": ["camera"],
    "raw-folder-camera": ["camera"], "sounddevice-audio": ["audio_out"],
}


def ltstudio(*args: str, timeout: float = 120, env: dict | None = None):
    environment = {**os.environ, "QT_QPA_PLATFORM": "offscreen", **(env or {})}
    return cli_run([sys.executable, "-m", "app", *args], cwd=REPO, capture_output=True,
                   text=True, timeout=timeout, env=environment)


def test_version():
    result = ltstudio("--version")
    assert result.returncode == 0
    assert result.stdout.startswith("ltstudio ")


def test_console_script_is_installed():
    script = Path(sys.executable).with_name("ltstudio")
    assert script.exists(), "pip install -e . should have created the ltstudio console script"
    result = subprocess.run([str(script), "--version"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "ltstudio" in result.stdout


def test_devices_json_lists_built_ins_with_roles_and_health():
    result = ltstudio("devices", "--json")
    assert result.returncode == 0, result.stderr
    plugins = {p["name"]: p for p in json.loads(result.stdout)["plugins"]}
    assert set(BUILT_IN) <= set(plugins)
    for name, roles in BUILT_IN.items():
        assert plugins[name]["roles"] == roles, name
        assert plugins[name]["health"] == "ok", plugins[name]["error"]


def test_broken_plugin_is_listed_with_its_error(tmp_path):
    """A plugin that fails to import stays in the list, with its error and traceback."""
    dist = tmp_path / "broken_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[ltstudio.devices]\nbroken-camera = broken_camera_module:Camera\n")
    (tmp_path / "broken_camera_module.py").write_text("import numpy\nraise ImportError('vendor SDK libfoo.so not found')\n")
    env = {"PYTHONPATH": str(tmp_path)}
    result = ltstudio("devices", "--json", env=env)
    assert result.returncode == 0, result.stderr
    plugins = {p["name"]: p for p in json.loads(result.stdout)["plugins"]}
    broken = plugins["broken-camera"]
    assert broken["health"] == "import-error"
    assert "libfoo.so not found" in broken["error"]
    assert "Traceback" in broken["traceback"]
    text = ltstudio("devices", env=env)
    assert "IMPORT ERROR" in text.stdout and "libfoo.so" in text.stdout


def test_devices_check_virtual_profile_all_ok(tmp_path):
    """The shipped virtual profile with a 160 × 120 camera (the camera's self-test renders a
    frame: at the shipped 640 × 480 that is most of a minute, and proves nothing more)."""
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=160, height=120)
    profile = tmp_path / "virtual-small.toml"
    profile.write_text(tomli_w.dumps(data))
    result = ltstudio("devices", "check", "--profile", str(profile), "--json")
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["ok"] is True
    roles = BUILT_IN["sim-filter"] + ["camera", "sheet_projector", "turntable",
                                      "light_selector", "audio_out"]
    assert set(report["roles"]) == set(roles) == set(load_profile(VIRTUAL_PROFILE).roles)
    assert all(r["status"] == "ok" for r in report["roles"].values())
    assert report["roles"]["camera"]["self_test"]["frame_shape"] == [120, 160]


@pytest.mark.parametrize("args, message", [
    (["devices", "check", "--profile", "/nonexistent/profile.toml"], "profile file not found"),
    (["--profile", "/nonexistent.toml", "--screenshot", "/tmp/x.png"], "profile file not found"),
    (["--screenshot", "/tmp/shot.jpg"], "must end in .png"),
    (["--tab", "9", "--screenshot", "/tmp/shot.png"], "tabs 0 to 4"),
    (["no-such-command"], "invalid choice"),
])
def test_bad_input_gives_one_line_reason_and_nonzero_exit(args, message):
    result = ltstudio(*args)
    assert result.returncode != 0
    lines = [line for line in result.stderr.splitlines() if "error" in line]
    assert lines and message in lines[-1], result.stderr


def test_bad_profile_names_the_field(tmp_path):
    profile = tmp_path / "bad.toml"
    profile.write_text('[turntable]\nurl = "/dev/ttyUSB0"\n')
    result = ltstudio("devices", "check", "--profile", str(profile))
    assert result.returncode == 2
    assert "[turntable] needs plugin" in result.stderr
    profile.write_text('[laser_cannon]\nplugin = "x"\n')
    result = ltstudio("devices", "check", "--profile", str(profile))
    assert "unknown role ['laser_cannon']" in result.stderr


def test_screenshot_writes_png_of_the_window(tmp_path):
    shot = tmp_path / "studio.png"
    result = ltstudio("--screenshot", str(shot), "--tab", "1", timeout=120)
    assert result.returncode == 0, result.stderr
    from PySide6.QtGui import QImage

    image = QImage(str(shot))
    assert not image.isNull()
    assert image.width() >= 1000 and image.height() >= 700
    # not a blank image: the window has drawn widgets of several colours
    colours = {image.pixel(x, y) for x in range(0, image.width(), 37)
               for y in range(0, image.height(), 29)}
    assert len(colours) > 5
