"""``ltstudio simulate scan|calibration``: sessions with ground truth, resumable bit for bit."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import pyvista as pv
import zarr

from app.cli import main
from devices.plans.calibration import spread_sheets
from devices.sim.scene import reset_scenes
from processing.io.session import LOG_NAME, open_session


@pytest.fixture(autouse=True)
def fresh_rig():
    reset_scenes()
    yield
    reset_scenes()


def run_cli(capsys, *argv: str) -> tuple[int, dict]:
    code = main(list(argv))
    out = capsys.readouterr().out
    return code, (json.loads(out) if out.strip().startswith("{") else {})


def test_a_mesh_file_becomes_ground_truth_ply_of_the_given_size(tmp_path, capsys):
    mesh_file = tmp_path / "wedge.stl"
    pv.Cone(direction=(1, 0, 0), height=3.0, radius=1.0, resolution=24).triangulate().save(mesh_file)
    out = tmp_path / "scan"
    code, result = run_cli(capsys, "simulate", "scan", "--mesh", str(mesh_file), "--size-mm", "35",
                           "--frames", "4", "--resolution", "64x48", "--orientations", "0,90",
                           "--seed", "1", "--out", str(out), "--json")
    assert code == 0 and result["frames"] == 8 and result["complete"]
    truth = pv.read(out / "ground_truth.ply")
    extent = np.asarray(truth.bounds[1::2]) - np.asarray(truth.bounds[0::2])
    assert extent.max() == pytest.approx(35.0, rel=1e-6)
    assert truth.bounds[2] == pytest.approx(0.0, abs=1e-6)          # stands on the turntable
    reader = open_session(out)
    attrs = zarr.open_group(out, mode="r").attrs["ground_truth"]
    assert attrs["turntable"]["angles_rad"] == pytest.approx([0.0, np.pi / 2])
    assert attrs["geometry"]["camera"]["width"] == 64
    assert attrs["sheets"]["sheet_count"] == 4
    metas = [r["metadata"] for r in reader.frame_records]
    assert [m["sheet"] for m in metas] == [0, 1, 2, 3] * 2
    assert [m["angle_rad"] for m in metas] == pytest.approx([0.0] * 4 + [np.pi / 2] * 4)
    assert reader.profile["camera"]["object"] == str(mesh_file.resolve())


def test_a_killed_and_resumed_scan_equals_an_uninterrupted_one_bit_for_bit(tmp_path, capsys):
    full = tmp_path / "full"
    args = ["simulate", "scan", "--shape", "die", "--frames", "6", "--resolution", "64x48",
            "--orientations", "0,45", "--artifacts", "particles,reflections", "--seed", "7"]
    assert run_cli(capsys, *args, "--out", str(full), "--json")[0] == 0
    # a process killed after 8 finished steps: the log is cut there (the log is the truth)
    partial = tmp_path / "partial"
    shutil.copytree(full, partial)
    lines = (partial / LOG_NAME).read_text().splitlines(keepends=True)
    (partial / LOG_NAME).write_text("".join(lines[:9]))
    assert not open_session(partial).complete
    reset_scenes()
    code, result = run_cli(capsys, "session", "resume", str(partial), "--json")
    assert code == 0 and result["complete"] and result["frames"] == 12
    a, b = open_session(full), open_session(partial)
    assert result["frames_this_run"] < 12
    for index in range(12):
        np.testing.assert_array_equal(a.read_frame(index), b.read_frame(index))
    assert [r["crc32"] for r in a.frame_records] == [r["crc32"] for r in b.frame_records]


def test_calibration_session_has_target_images_and_sheet_images(tmp_path, capsys):
    out = tmp_path / "calib"
    code, result = run_cli(capsys, "simulate", "calibration", "--target", "dots",
                           "--orientations", "0,180", "--sheets", "3", "--resolution", "160x120",
                           "--out", str(out), "--json")
    # the plan probes 16 sheets per orientation first, then captures 3 sheets in the range
    assert code == 0 and result["frames"] == 2 * (1 + 16) + 2 * (1 + 3)
    reader = open_session(out)
    roles = [r["metadata"]["role"] for r in reader.frame_records]
    assert roles == (["probe-target"] + ["probe-sheet"] * 16) * 2 + ["target", "sheet", "sheet", "sheet"] * 2
    probe = result["sheet_probe"]
    assert probe == reader.plan["sheet_probe"]
    sheets = [r["metadata"]["sheet"] for r in reader.frame_records[34:] if r["metadata"]["role"] == "sheet"]
    # each orientation's 3 sheets spread over the range that crosses the target there
    (low0, high0), (low180, high180) = probe["ranges"]
    assert sheets == spread_sheets(low0, high0, 3) + spread_sheets(low180, high180, 3)
    assert probe["first_sheet"] == min(low0, low180) and probe["last_sheet"] == max(high0, high180)
    assert 0 < probe["first_sheet"] < probe["last_sheet"] < 255
    target = reader.read_frame(34).astype(float)
    # the dot grid is visible: dark dots on the bright red plate
    plate = target[30:90, 40:120]
    assert np.percentile(plate, 95) > 3 * np.percentile(plate, 3)
    truth = zarr.open_group(out, mode="r").attrs["ground_truth"]
    assert len(truth["target"]["front_points_mm"]) == 7 * 6
    assert truth["target"]["pitch_mm"] == 10.0


@pytest.mark.parametrize("argv, message", [
    (["--shape", "sphere", "--resolution", "64"], "resolution"),
    (["--mesh", "nope.ply"], "not found"),
    (["--orientations", "a,b"], "orientations"),
    (["--artifacts", "smoke"], "artifact")])
def test_bad_arguments_exit_2_with_a_reason(tmp_path, capsys, argv, message):
    code = main(["simulate", "scan", *argv, "--frames", "2", "--out", str(tmp_path / "x")])
    assert code == 2
    assert message in capsys.readouterr().err
