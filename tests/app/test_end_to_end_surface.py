"""End to end on the virtual rig, as the issue asks: ``simulate calibration`` → ``calibrate
scanner`` → ``simulate scan`` (surface mode, 640×480, 256 sheets, default noise) of a sphere,
of the sphere with reflections and particles, and of a non-convex mesh file (a torus from a
PLY), each from 3 orientations → ``reconstruct surface``; measured against the rig's ground
truth (``ground_truth.ply`` and the true visibility).

The CLI runs in child processes, the recordings side by side (the renderer is single-threaded
and this machine has two cores), so the whole file takes about four minutes.

Visibility comes from the true geometry: a ground-truth surface point counts if a camera
pixel's true viewing ray reaches it first and the sheet lights it within the sweep (the
renderer's shadow table), sampled on a 320×240 pixel grid.
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from devices.plans.calibration import spread_sheets
from tests.cli_runs import cli, finish
from tests.cli_server import popen as cli_popen

RESOLUTION = "640x480"
SIZE_MM = 40.0
ORIENTATIONS = "0,120,240"
SCENES = {"sphere": ["--shape", "sphere"],
          "artifacts": ["--shape", "sphere", "--artifacts", "reflections,particles"],
          "torus": None}                   # the mesh file, written by the fixture
N_MIN = 50                                 # the shipped preset's segment size

# The fixture records and reconstructs everything (about 4 minutes here, more on a slower or
# busier machine): the first test's time limit covers it.
pytestmark = pytest.mark.timeout(1500)


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory, default_calibration):
    """The scans, recorded while the default calibration (shared with the calibration tests,
    ``simulate calibration --resolution 640x480``) is recorded or after it was, then each
    reconstructed with that calibration."""
    import pyvista as pv

    folder = tmp_path_factory.mktemp("e2e")
    torus = folder / "torus-model.ply"              # the input mesh file (not an output name)
    pv.ParametricTorus(ringradius=1.0, crosssectionradius=0.4).triangulate().save(torus)
    SCENES_RUN = dict(SCENES, torus=["--mesh", torus])
    children: list[subprocess.Popen] = []

    def run(*args) -> subprocess.Popen:
        child = cli_popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True)
        children.append(child)
        return child

    try:
        scans = {name: run("simulate", "scan", *scene, "--size-mm", SIZE_MM, "--frames", 256,
                           "--orientations", ORIENTATIONS, "--resolution", RESOLUTION,
                           "--out", folder / name, "--json")
                 for name, scene in SCENES_RUN.items()}
        calibration = default_calibration.result()
        fit = calibration.report
        for name, process in scans.items():
            finish(process, f"simulate scan {name}")
        meshes = {name: run("reconstruct", "surface", folder / name, "--calibration",
                            calibration.calibration, "--out", folder / f"{name}.ply", "--json")
                  for name in SCENES}
        results = {name: finish(process, f"reconstruct surface {name}")
                   for name, process in meshes.items()}
    finally:                 # never leave a child running (it would slow every later test)
        for child in children:
            if child.poll() is None:
                child.kill()
                child.communicate()
    return folder, fit, results


def distances_to_truth(session, points: np.ndarray) -> np.ndarray:
    import pyvista as pv
    truth = pv.read(session / "ground_truth.ply").triangulate()
    cloud = pv.PolyData(points).compute_implicit_distance(truth)
    return np.abs(np.asarray(cloud["implicit_distance"]))


def visible_truth(session, width: int = 320, height: int = 240) -> np.ndarray:
    """Object-frame ground-truth points seen by some pixel and lit by the sweep."""
    from processing.io.session import open_session
    from processing.mesh.merge import to_object_frame
    from processing.rig.render import RigRenderer
    from processing.rig.scene import SceneSetup

    truth = open_session(session).attributes["ground_truth"]
    renderer = RigRenderer(SceneSetup.from_json(truth["setup"]), width, height)
    low, high = truth["sheets"]["galvo_range_rad"]
    out = []
    for angle in truth["turntable"]["angles_rad"]:
        pre = renderer.precompute(angle)
        hit = np.isfinite(pre.first_hit_mm)
        points = renderer.ray_origins[hit] + pre.first_hit_mm[hit, None] \
            * renderer.ray_directions[hit]
        flux = renderer.sheet_flux(points, angle)
        lit = (flux["lit"] > 0.5) & flux["in_fan"] & (flux["galvo_rad"] >= low) \
            & (flux["galvo_rad"] <= high)
        out.append(to_object_frame(points[lit], angle))
    return np.concatenate(out)


def measured(pipeline, name: str):
    import pyvista as pv
    from scipy.spatial import cKDTree

    folder, _, results = pipeline
    points = np.asarray(pv.read(folder / f"{name}.ply").points)
    assert results[name]["points"] == len(points)
    error = distances_to_truth(folder / name, points)
    rms = float(np.sqrt(np.mean(error ** 2)))
    near, _ = cKDTree(points).query(visible_truth(folder / name), distance_upper_bound=0.5)
    coverage = float(np.isfinite(near).mean())
    print(f"{name}: {len(points)} points, RMS {rms:.4f} mm ({100 * rms / SIZE_MM:.3f} % of "
          f"{SIZE_MM:g} mm), coverage {coverage:.3f}, max {error.max():.3f} mm, "
          f"reconstruct {results[name]['seconds']:.1f} s")
    return points, error, rms, coverage


@pytest.mark.slow
def test_the_calibration_behind_the_scans(pipeline):
    _, fit, _ = pipeline
    truth = fit["ground_truth"]
    assert truth["triangulation_error_mm"] < 0.03
    assert fit["laser_direction"].startswith("per pixel")


@pytest.mark.slow
def test_sphere_from_three_orientations(pipeline):
    points, _, rms, coverage = measured(pipeline, "sphere")
    assert len(points) > 50000
    assert rms <= 0.001 * SIZE_MM                   # the bar: 0.1 % of the size
    assert coverage >= 0.90


@pytest.mark.slow
def test_sphere_with_reflections_and_particles(pipeline):
    points, error, rms, _ = measured(pipeline, "artifacts")
    assert rms <= 0.002 * SIZE_MM                   # the bar with artifacts: 0.2 %
    # No caustic patch survives. A false surface (a particle's flash, a reflection seen in
    # the liquid) lies at least a sheet step (0.55 mm) and typically millimetres in front of
    # the object; the specular flash at the surface itself only biases the edge (< 0.6 mm
    # measured). Fewer than n_min points in all are 1 mm off, so no patch of n_min is left.
    far = int((error > 1.0).sum())
    print(f"artifacts: {far} points more than 1 mm off, {int((error > 0.5).sum())} more "
          "than 0.5 mm")
    assert far < N_MIN


@pytest.mark.slow
def test_non_convex_mesh_file_from_three_orientations(pipeline):
    """A torus from a PLY file: a hole, self-occlusion and self-shadowing."""
    points, error, rms, coverage = measured(pipeline, "torus")
    assert len(points) > 30000
    assert rms <= 0.001 * SIZE_MM
    assert coverage >= 0.90
    assert error.max() < 1.0                        # no shadow boundary taken for a surface


@pytest.mark.slow
def test_the_default_sheet_range_is_found_by_the_probe_and_meets_the_bars(pipeline,
                                                                         default_calibration):
    """The defaults: dots target at 0° and 180°, 12 sheets each, 640 × 480 — the calibration
    the scans above are reconstructed with (recorded while they are: tests/app/conftest.py)."""
    calibrated = default_calibration.result()
    simulated, report = calibrated.simulated, calibrated.report
    probe = simulated["sheet_probe"]
    # the probe saw the sheets on the target at both orientations; the range spans them
    assert all(len(seen) >= 2 for seen in probe["hits"].values())
    assert 0 < probe["first_sheet"] < probe["last_sheet"] < 255
    truth = report["ground_truth"]
    # each orientation's 12 sheets spread over the range that crosses the target there, and
    # every one of them hit the target (none wasted)
    ranges = probe["ranges"]
    assert len(ranges) == 2 and all(probe["first_sheet"] <= low < high <= probe["last_sheet"]
                                    for low, high in ranges)
    planned = {sheet for low, high in ranges for sheet in spread_sheets(low, high, 12)}
    assert report["sheets"] == len(planned)
    assert min(truth["sheets_sampled"]) >= probe["first_sheet"]
    assert truth["ray_error_mm"] <= 0.05
    assert truth["triangulation_error_mm"] <= 0.05
