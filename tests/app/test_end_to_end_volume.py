"""End to end on the virtual rig in volume mode (issue 13): ``simulate calibration --mode
volume`` → ``calibrate scanner`` → ``simulate scan --mode volume`` of the seed's 10 mm glass
cylinders (Fig. 3.19) with a matched index and with ``--index-mismatch``, and of a torus with
inclusions → ``reconstruct volume``, scored by the rig's ground truth
(`processing.rig.volume_truth.volume_ground_truth`); and the refusals of bad input on real rig
data: a surface-mode calibration, a sweep without reference frames, an object larger than the
calibrated volume.

320 × 240 px, 256 sheets (the calibration's sweep), 0.1 mm voxels; the calibration is recorded
once, the scans side by side in child processes; the file takes about 9 minutes on this
2-core machine shared by four engineers (load 6–8), nearly all of it the recordings.

The calibration's target orientations matter: in volume mode the sheets are near-vertical
planes across the tank, and the target at the default 340° and 160° crosses only the sheets
near z = ∓30 mm, so the sheet model interpolates the cylinders' sheets (t ≈ 70–170) across
that gap — triangulation error against the rig's true geometry 0.18 mm RMS (12 sheets in
all) to 5.4 mm (24 sheets, quartic in t), and the isosurface RMS follows it (0.17–0.26 mm).
Two more orientations, 320° and 140°, put the target across the middle sheets: ray error
0.019 mm, triangulation error 0.024 mm. Measured then (matched index): isosurface RMS to the
analytic cylinders 0.039 / 0.042 / 0.042 mm near / middle / far, IoU 0.983, no voxel
outside; with ``--index-mismatch`` 0.069 / 0.081 / 0.154 mm (the far one, seen through the
middle cylinder, grows most, seed §3.7); the torus with 3 inclusions IoU 0.992, RMS
0.033 mm, no voxel outside. (With the rig's true geometry as the calibration the cylinders
come out at 0.033 / 0.038 / 0.040 mm: what is left is the pipeline's own error at 0.3 mm
pixels.)
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

RESOLUTION = "320x240"
SHEETS = 256
VOXEL_MM = "0.1"
#: Target orientations of the volume calibration (see the module docstring).
ORIENTATIONS = "340,160,320,140"

pytestmark = pytest.mark.timeout(1500)


def cli(*args) -> list[str]:
    return [sys.executable, "-m", "app", *map(str, args)]


def finish(process: subprocess.Popen, what: str) -> dict:
    out, err = process.communicate(timeout=1200)
    assert process.returncode == 0, f"{what} failed (exit {process.returncode}): {err[-2000:]}"
    return json.loads(out)


def refused(*args) -> str:
    """The one-line message of a command that must fail."""
    done = subprocess.run(cli(*args), capture_output=True, text=True, timeout=600)
    assert done.returncode != 0, f"{args[:2]} succeeded: {done.stdout[-500:]}"
    lines = [line for line in done.stderr.strip().splitlines() if line.startswith("ltstudio: error")]
    assert len(lines) == 1, done.stderr[-2000:]
    return lines[0]


SCANS = {"matched": ["--shape", "cylinders"],
         "mismatched": ["--shape", "cylinders", "--index-mismatch"],
         "torus": ["--shape", "torus", "--size-mm", "40", "--inclusions", "3"],
         "large": ["--shape", "sphere", "--size-mm", "75"]}


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The calibration and the scans, then each reconstruction (not of ``large``)."""
    folder = tmp_path_factory.mktemp("e2e-volume")
    children: list[subprocess.Popen] = []

    def run(*args) -> subprocess.Popen:
        child = subprocess.Popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True)
        children.append(child)
        return child

    try:
        calibration = run("simulate", "calibration", "--mode", "volume", "--resolution",
                          RESOLUTION, "--orientations", ORIENTATIONS, "--sheets", 12,
                          "--sheet-count", SHEETS,
                          "--out", folder / "calibration", "--json")
        scans = {name: run("simulate", "scan", "--mode", "volume", *scene, "--frames", SHEETS,
                           "--resolution", RESOLUTION, "--out", folder / name, "--json")
                 for name, scene in list(SCANS.items())[:1]}
        finish(calibration, "simulate calibration --mode volume")
        fit = run("calibrate", "scanner", folder / "calibration", "--out",
                  folder / "calib.npz", "--json")
        for name, scene in list(SCANS.items())[1:]:
            scans[name] = run("simulate", "scan", "--mode", "volume", *scene, "--frames",
                              SHEETS, "--resolution", RESOLUTION, "--out", folder / name,
                              "--json")
        report = finish(fit, "calibrate scanner")
        for name, process in scans.items():
            finish(process, f"simulate scan {name}")
        results = {}
        for name in ("matched", "mismatched", "torus"):       # one at a time: memory, cores
            results[name] = finish(run("reconstruct", "volume", folder / name, "--calibration",
                                       folder / "calib.npz", "--voxel-mm", VOXEL_MM, "--out",
                                       folder / f"{name}.ome.zarr", "--json"),
                                   f"reconstruct volume {name}")
    finally:                 # never leave a child running (it would slow every later test)
        for child in children:
            if child.poll() is None:
                child.kill()
                child.communicate()
    return folder, report, results


def _cylinders(result: dict) -> dict[str, dict]:
    return {c["position"]: c for c in result["ground_truth"]["cylinders"]}


def test_the_volume_calibration_is_fitted_in_volume_mode(rig):
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.evaluation import ground_truth_report
    from processing.io.session import open_session

    folder, report, _ = rig
    calibration = load_calibration(folder / "calib.npz")
    assert calibration.metadata["mode"] == "volume"
    truth = ground_truth_report(calibration,
                                open_session(folder / "calibration").attributes["ground_truth"])
    # the error the reconstruction inherits (see the module docstring)
    assert truth["ray_error_mm"] < 0.04                 # measured 0.019
    assert truth["triangulation_error_mm"] < 0.04       # measured 0.024


def test_cylinders_with_a_matched_index_reach_the_seed_accuracy(rig):
    _, _, results = rig
    result = results["matched"]
    truth = result["ground_truth"]
    cylinders = _cylinders(result)
    assert set(cylinders) == {"near", "middle", "far"}
    for position, cylinder in cylinders.items():
        assert cylinder["samples"] > 1000, position
    # the figure, near and far (seed: 0.037 near, 0.285 far on its bench)
    assert cylinders["near"]["rms_mm"] <= 0.05 and cylinders["far"]["rms_mm"] <= 0.05, cylinders
    assert cylinders["middle"]["rms_mm"] <= 0.06, cylinders
    assert truth["iou"] > 0.97 and truth["outside_voxels"] == 0
    assert result["object_voxels"] > 0 and result["mesh_triangles"] > 1000


def test_the_index_mismatch_moves_the_far_boundary_most(rig):
    _, _, results = rig
    matched, mismatched = _cylinders(results["matched"]), _cylinders(results["mismatched"])
    # seed §3.7: the far cylinder is seen through other glass; its error grows, and more
    # than the near one's (measured: far 0.042 → 0.154 mm, near 0.039 → 0.069 mm)
    assert mismatched["far"]["rms_mm"] > matched["far"]["rms_mm"]
    assert mismatched["far"]["rms_mm"] - matched["far"]["rms_mm"] \
        > mismatched["near"]["rms_mm"] - matched["near"]["rms_mm"]


def test_a_torus_with_inclusions(rig):
    _, _, results = rig
    result = results["torus"]
    truth = result["ground_truth"]
    from processing.io.session import open_session

    folder = rig[0]
    inclusions = open_session(folder / "torus").attributes["ground_truth"]["inclusions"]
    assert len(inclusions["centres_mm"]) == 3
    # no needle shadow left (no object voxel > 2 voxels outside the true solid), the
    # inclusions' own shadows inside the object filled (the IoU); at 0.3 mm pixels the
    # rig's 0.25–0.5 mm inclusions darken the liquid beyond the torus by less than the 50 %
    # threshold, so step 3 may trace none (the synthetic tests of processing/volume trace
    # them)
    assert truth["outside_voxels"] == 0
    assert truth["iou"] >= 0.97                          # measured 0.992
    assert truth["surface_rms_mm"] < 0.06                # measured 0.033


def test_a_surface_mode_calibration_is_refused(rig, tmp_path):
    from processing.calibration.calibration_file import load_calibration, save_calibration

    folder, _, _ = rig
    calibration = load_calibration(folder / "calib.npz")
    calibration.metadata["mode"] = "surface"       # what a surface-mode fit writes
    surface = save_calibration(tmp_path / "surface.npz", calibration)
    out = tmp_path / "v.ome.zarr"
    message = refused("reconstruct", "volume", folder / "matched", "--calibration", surface,
                      "--out", out, "--mesh", tmp_path / "m.ply")
    assert "surface-mode calibration" in message and "volume-mode scan" in message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["surface.npz"]


def test_a_sweep_without_reference_frames_is_refused(rig):
    """The object fills the sweep: the middle of the large sphere's sweep, every frame of
    which shows it."""
    from processing.calibration.calibration_file import load_calibration
    from processing.io.session import open_session
    from processing.volume.params import VolumeError
    from processing.volume.pipeline import reconstruct_volume

    folder, _, _ = rig
    frames = np.asarray(open_session(folder / "large").frame_source()[60:200])
    with pytest.raises(VolumeError, match="no reference frame"):
        reconstruct_volume(frames, load_calibration(folder / "calib.npz"))


def test_an_object_larger_than_the_calibrated_volume_is_refused(rig, tmp_path):
    folder, _, _ = rig
    out = tmp_path / "v.ome.zarr"
    message = refused("reconstruct", "volume", folder / "large", "--calibration",
                      folder / "calib.npz", "--out", out)
    assert "larger than the calibrated volume" in message
    assert list(tmp_path.iterdir()) == []
