"""A PCA-steered bispectral measurement on the virtual goniometer, SIGKILLed during the sparse
angles and resumed: it re-measures no stored capture, chooses the same pairs and reconstructs
to the same BRRDF as an uninterrupted run with the same seed."""
from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from processing.io.session import open_session
from tests.cli_server import run as cli_run

ANGLES = "0,10,20,30,40,50,60,70,80,90,100,110,120,130,140,150"
KEYS = "0,70,150"


def ltstudio(*args) -> list[str]:
    return [sys.executable, "-m", "app", *map(str, args)]


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """A small virtual goniometer whose filters take real time to settle (so the kill lands in
    the sparse angles), the same goniometer in virtual time (no settling: the uninterrupted
    reference run; the settling time changes no frame), and its spectral calibration, as plan
    parameters in JSON files."""
    from devices.manager import DeviceManager
    from devices.profile import load_profile
    from devices.workflows.brrdf_measurement import goniometer_params, run_spectral_calibration
    from resources import resource_path

    folder = tmp_path_factory.mktemp("gonio")
    data = tomllib.loads(resource_path("profiles", "goniometer.toml").read_text())
    data["camera"].update(width=64, height=48, material="TEXTYELL", seed=5)
    data["turntable"]["speed_deg_per_s"] = 3600.0

    def profile_file(name: str, settle_s: float) -> Path:
        for role in ("light_filter", "camera_filter"):
            data[role]["settle_s"] = settle_s
        path = folder / f"{name}.toml"
        path.write_text(tomli_w.dumps(data))
        return path

    profiles = {"settling": profile_file("gonio", 0.01),
                "virtual time": profile_file("gonio-virtual-time", 0.0)}
    manager = DeviceManager(load_profile(profiles["virtual time"]))
    try:
        manager.connect_all()
        devices = manager.devices()
        params = goniometer_params(devices["camera"])
        calibration = run_spectral_calibration(devices, params)
    finally:
        manager.close_all()
    files = {}
    for name, value in (("calibration", calibration), ("geometry", params["geometry"]),
                        ("sensor", params["sensor"])):
        files[name] = folder / f"{name}.json"
        files[name].write_text(json.dumps(value))
    return profiles, files


def acquire(bench, out, filters: str = "settling") -> list[str]:
    profiles, files = bench
    return ltstudio("acquire", "brrdf", "--profile", profiles[filters], "--out", out,
                    "-p", f"calibration=@{files['calibration']}",
                    "-p", f"geometry=@{files['geometry']}", "-p", f"sensor=@{files['sensor']}",
                    "-p", f"angles_deg={ANGLES}", "-p", f"key_angles_deg={KEYS}")


@pytest.mark.slow
def test_a_measurement_killed_in_the_sparse_angles_resumes_to_the_same_brrdf(bench, tmp_path):
    from tests.app.test_sigkill import kill_when_logged, resume
    from processing.brrdf.reconstruct import reconstruct_session

    reference = tmp_path / "reference"
    done = cli_run(acquire(bench, reference, "virtual time"), capture_output=True,
                   text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    expected = open_session(reference)
    key_frames = sum(r["metadata"]["role"] == "key" for r in expected.frame_records)
    sparse_frames = expected.frames_written - key_frames
    assert sparse_frames >= 40

    session = tmp_path / "session"
    frames = kill_when_logged(acquire(bench, session), session / "steps.jsonl",
                              key_frames + 10, tmp_path / "acquire.err")
    assert key_frames < frames < expected.frames_written, "killed during the sparse angles"
    killed = open_session(session)
    assert killed.plan["pca"]["pairs"] == expected.plan["pca"]["pairs"]
    result = resume(session)
    assert result["complete"]
    final = open_session(session)
    # nothing stored was measured again, nothing is missing, frames bit-identical
    assert final.frames_written == expected.frames_written
    assert [r["frame"] for r in final.frame_records] == list(range(final.frames_written))
    assert [r["crc32"] for r in final.frame_records] == \
        [r["crc32"] for r in expected.frame_records]
    assert final.plan["pca"] == expected.plan["pca"]
    a = reconstruct_session(final).table.values
    b = reconstruct_session(expected).table.values
    np.testing.assert_array_equal(a, b)
