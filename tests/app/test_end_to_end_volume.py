"""End to end on the virtual rig in volume mode (issue 13): ``simulate calibration --mode
volume`` → ``calibrate scanner`` → ``simulate scan --mode volume`` of the seed's 10 mm glass
cylinders (Fig. 3.19) with a matched index and with ``--index-mismatch``, and of a torus with
inclusions → ``reconstruct volume``, scored by the rig's ground truth
(`processing.rig.volume_truth.volume_ground_truth`); and the refusals of bad input on real rig
data: a surface-mode calibration, a sweep without reference frames, an object larger than the
calibrated volume.

320 × 240 px, 256 sheets (the calibration's sweep), 0.1 mm voxels; the calibration is recorded
once, the scans side by side in child processes.

The calibration uses the volume-mode default target orientations of ``simulate calibration
--mode volume``, 340, 320, 160, 140° (`devices.plans.calibration.calibration_defaults`): at
340° and 160° alone the target crosses only the sheets near z = ∓30 mm and the sheet model
interpolates the cylinders' sheets across that gap (isosurface RMS 0.17–0.26 mm); 320° and
140° put it across the middle sheets.

The torus's 3 inclusions are 0.8–1.5 mm bubbles (`processing.rig.scene.inclusion_spheres`):
their needle shadows reach the liquid beyond the torus (to the image edge away from the
laser) below half the sheet, so step 3 must trace and fill them; the same session
reconstructed with ``remove_shadows = false`` is the control that keeps them.

Measured 2026-12-25 (the torus alone, on the same rig data): 3 shadows traced, IoU 0.992,
RMS 0.034 mm, no object voxel more than 2 voxels outside the true torus, against 1829 without
step 3. Before the trace filled the streak's one-pixel fringe (`filters.streak_wings`) 118
were left at the torus's outer edge away from the laser, beside the inclusion at
(−7.3, 12.0, 2.2) mm: the streak frays there in the liquid between that sheet's annulus and
the box's edge. The cylinders (2026-12-17): 0.039 / 0.042 / 0.042 mm matched,
0.069 / 0.081 / 0.154 mm mismatched (near / middle / far).
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from tests.cli_runs import cli, finish, refused
from tests.cli_server import popen as cli_popen

RESOLUTION = "320x240"
SHEETS = 256
VOXEL_MM = "0.1"
#: Step 3 off: the control that the torus's shadows are there to be removed.
NO_SHADOW_STEP = "[volume]\nremove_shadows = false\n"

pytestmark = pytest.mark.timeout(1500)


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
        child = cli_popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True)
        children.append(child)
        return child

    try:
        calibration = run("simulate", "calibration", "--mode", "volume", "--resolution",
                          RESOLUTION, "--sheets", 12,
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
        params = folder / "no-shadow-step.toml"
        params.write_text(NO_SHADOW_STEP, encoding="utf-8")
        results["torus without step 3"] = finish(
            run("reconstruct", "volume", folder / "torus", "--calibration", folder / "calib.npz",
                "--voxel-mm", VOXEL_MM, "--params", params, "--out",
                folder / "torus-no-shadow-step.ome.zarr", "--json"),
            "reconstruct volume torus --params (no shadow step)")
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
    from processing.io.session import open_session

    folder, _, results = rig
    session = open_session(folder / "torus")
    inclusions = session.attributes["ground_truth"]["inclusions"]
    assert len(inclusions["centres_mm"]) == 3
    assert min(inclusions["radii_mm"]) >= 0.8                    # bubbles, not specks
    # the rendered frames: the needle shadows reach the liquid beyond the torus away from
    # the laser (the image's right edge: the torus never reaches it) below half the sheet
    frames = np.asarray(session.frame_source()[:], np.float32)
    reference = 0.5 * (frames[0] + frames[-1])                   # sheets that miss the torus
    edge = (slice(None), slice(None), slice(-4, None))
    lit = reference[edge[1:]] > 0.5 * np.percentile(reference, 95)
    shadowed = (frames[edge] < 0.5 * reference[edge[1:]]) & lit
    assert shadowed.any(axis=(1, 2)).sum() >= 3                  # frames with a streak there
    result, control = results["torus"], results["torus without step 3"]
    truth = result["ground_truth"]
    # traced and filled: the inclusions' own shadows inside the object filled (the IoU)
    assert result["shadows"] > 0
    assert truth["iou"] >= 0.97                          # measured 0.992
    assert truth["surface_rms_mm"] < 0.06
    # the control: the same session without step 3 keeps its needle shadows
    assert control["shadows"] == 0
    assert control["ground_truth"]["outside_voxels"] > 0      # measured 1829
    # no needle shadow left in the volume (measured 0)
    assert truth["outside_voxels"] == 0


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
