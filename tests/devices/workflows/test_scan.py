"""The guided scan's workflow model, without Qt, on a small virtual rig (160 × 120, 24 sheets).

The truth is ``ltstudio reconstruct surface`` on the same session: the workflow runs the same
code, so its merged mesh has the same vertices, in the same order, as the command's file.
The calibration is the orthographic one of `tests.calibrations` at the rig's resolution and
sheet count (what it triangulates to does not matter for "the same as the command line").
"""
from __future__ import annotations

import tomllib

import numpy as np
import pytest
import tomli_w

from app.cli import main
from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.workflows.jobs import ThreadJobs
from devices.workflows.scan import ScanState, ScanWorkflow
from devices.workflows.scan_settings import parse_orientations
from devices.workflows.scan_results import ScanError, result_files
from devices.workflows.studio import StudioState
from processing.io.session import open_session
from processing.mesh.export import read_mesh_file
from processing.mesh.session_surface import mesh_holes
from processing.spacetime import DetectionParams
from resources import VIRTUAL_PROFILE
from tests.calibrations import write_orthographic_calibration

TIMEOUT_S = 120.0
WIDTH, HEIGHT, SHEETS = 160, 120, 24


def rig_profile(folder, **camera):
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=WIDTH, height=HEIGHT, **camera)
    data["sheet_projector"].update(sheet_count=SHEETS)
    data["turntable"].update(speed_deg_per_s=720.0)
    path = folder / "small.toml"
    path.write_text(tomli_w.dumps(data))
    return path


class Rig:
    """A studio on the small rig with a scan model; closed by `close`."""

    def __init__(self, folder, calibration):
        self.manager = DeviceManager(load_profile(rig_profile(folder)))
        self.manager.connect_all()
        self.studio, self.jobs = StudioState(self.manager), ThreadJobs()
        self.model = ScanWorkflow(self.studio, self.jobs, sessions_root=str(folder / "sessions"))
        self.messages: list[tuple[str, bool]] = []
        self.model.message.connect(lambda text, error: self.messages.append((text, error)))
        if calibration is not None:
            self.studio.set_calibration(calibration)
        assert self.model.update_settings(sheets=SHEETS)

    def wait(self, condition, timeout_s: float = TIMEOUT_S) -> None:
        self.jobs.wait_until(condition, timeout_s)

    def close(self) -> None:
        self.model.close()
        self.jobs.wait_idle(TIMEOUT_S)
        assert self.jobs.shutdown()
        self.manager.close_all()


def calibration_file(folder, **metadata):
    return write_orthographic_calibration(folder / "calib.npz", WIDTH, HEIGHT,
                                          metadata={"sheet_count": SHEETS, **metadata})


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    """A 3-orientation surface scan of the sphere through the workflow, reconstructed."""
    folder = tmp_path_factory.mktemp("scan")
    calib = calibration_file(folder)
    rig = Rig(folder, calib)
    model = rig.model
    assert model.update_settings(sheets=SHEETS, orientations_deg=(0.0, 120.0, 240.0),
                                 object="sphere", size_mm=40.0)
    views = []
    model.sweep_started.connect(views.append)
    assert model.start_scan()
    rig.wait(lambda: model.state in (ScanState.RESULT, ScanState.SETUP, ScanState.INTERRUPTED))
    assert model.state is ScanState.RESULT, rig.messages
    yield rig, calib, model.result, views
    rig.close()


def reconstruct_on_command_line(session, calib, out, params=None):
    argv = ["reconstruct", "surface", str(session), "--calibration", str(calib),
            "--out", str(out)]
    if params is not None:
        argv += ["--params", str(params)]
    assert main(argv) == 0
    return read_mesh_file(out)


def test_a_three_orientation_scan_is_one_session_and_the_mesh_of_reconstruct_surface(
        scanned, tmp_path):
    rig, calib, result, views = scanned
    reader = open_session(result.session)
    assert reader.complete and reader.plan["name"] == "sweep"
    assert np.allclose(np.degrees(reader.plan["params"]["angles_rad"]), [0, 120, 240])
    assert reader.frames_written == 3 * SHEETS
    assert reader.plan["scene"]["object"] == "sphere"
    # the live view got one stack per orientation, each filled with its sweep's frames
    assert [v.orientation for v in views] == [0, 1, 2]
    assert [v.angle_deg for v in views] == [0.0, 120.0, 240.0]
    np.testing.assert_array_equal(views[2].stack.frame(5), reader.read_frame(2 * SHEETS + 5))
    expected = reconstruct_on_command_line(result.session, calib, tmp_path / "cli.ply")
    assert len(result.vertices) == expected.n_points > 500
    np.testing.assert_allclose(result.vertices, np.asarray(expected.points), atol=1e-5)
    assert result.orientations == 3 and 0.05 < result.coverage < 1.0
    holes = mesh_holes(result.faces)
    assert result.hole_loops == holes.loops >= 3      # three open patches, at least
    # the workflow wrote the merged mesh beside the session
    (written,) = result.written
    assert written == result_files(result.session, "surface", None)[0]
    assert read_mesh_file(written).n_points == expected.n_points


def test_reopened_scans_reconstruct_again_with_other_parameters(scanned, tmp_path):
    rig, calib, first, _ = scanned
    model = rig.model
    model.open_scan(first.session)
    rig.wait(lambda: model.state is ScanState.RESULT and model.result is not first)
    again = model.result
    np.testing.assert_allclose(again.vertices, first.vertices)
    assert model.reconstruct(params=DetectionParams(n_min=400, edge_trim=3))
    rig.wait(lambda: model.state is ScanState.RESULT and model.result is not again)
    other = model.result
    params = tmp_path / "params.toml"
    params.write_text("[detection]\nn_min = 400\nedge_trim = 3\n")
    expected = reconstruct_on_command_line(first.session, calib, tmp_path / "cli.ply", params)
    assert len(other.vertices) == expected.n_points < len(first.vertices)
    np.testing.assert_allclose(other.vertices, np.asarray(expected.points), atol=1e-5)
    # back to the defaults for the other tests of the module
    assert model.update_settings(params=DetectionParams())


def test_a_cancelled_reconstruction_writes_nothing(scanned, tmp_path, monkeypatch):
    import threading

    import devices.workflows.scan as scan_module

    rig, calib, first, _ = scanned
    model = rig.model
    out = tmp_path / "results"
    # the job's first cancel point waits for the test's cancel (a busy machine may otherwise
    # finish the reconstruction before the test asks)
    asked, original = threading.Event(), scan_module.reconstruct_scan

    def gated(*args, check, **options):
        def first_waits():
            asked.wait(30)
            check()
        return original(*args, check=first_waits, **options)

    monkeypatch.setattr(scan_module, "reconstruct_scan", gated)
    assert model.update_settings(output_folder=str(out))
    assert model.reconstruct()
    model.cancel_reconstruction()
    asked.set()
    rig.wait(lambda: model.state is not ScanState.RECONSTRUCTING)
    assert model.state is ScanState.RESULT and model.result is not None
    assert "cancelled: nothing was written" in rig.messages[-1][0]
    assert not out.exists() or not any(out.iterdir())
    assert model.update_settings(output_folder="")


def test_a_volume_export_of_a_surface_scan_is_refused(scanned, tmp_path):
    rig, _calib, _first, _ = scanned
    model = rig.model
    model.export(tmp_path / "volume.ome.zarr")
    rig.jobs.wait_idle(TIMEOUT_S)
    assert rig.messages[-1] == ("volume.ome.zarr not written: volume.ome.zarr: a surface scan "
                                "has no volume; export its mesh (.ply, .stl, .obj)", True)
    model.export(tmp_path / "mesh.stl")
    rig.jobs.wait_idle(TIMEOUT_S)
    assert read_mesh_file(tmp_path / "mesh.stl").n_cells == len(model.result.faces)


@pytest.mark.parametrize("kind", ["resolution", "sheets", "mode", "none"])
def test_a_calibration_that_does_not_fit_the_scan_is_refused_with_why(tmp_path, kind):
    calib = {"resolution": lambda: write_orthographic_calibration(
                 tmp_path / "calib.npz", 320, 240, metadata={"sheet_count": SHEETS}),
             "sheets": lambda: write_orthographic_calibration(
                 tmp_path / "calib.npz", WIDTH, HEIGHT, metadata={"sheet_count": 48}),
             "mode": lambda: calibration_file(tmp_path, mode="volume"),
             "none": lambda: None}[kind]()
    rig = Rig(tmp_path, calib)
    try:
        text, usable = rig.model.calibration_summary()
        assert not usable
        expected = {"resolution": "calib.npz is for a 320×240 camera but the camera's frames "
                                  "are 160×120",
                    "sheets": "runs over a 48-sheet sweep but the camera's frames were scanned "
                              "with 24 sheets",
                    "mode": "calib.npz",
                    "none": "no calibration chosen"}[kind]
        assert expected in text
        if kind == "mode":     # calibration_mismatch's words (mode=), or the fallback's
            assert ("is a volume-mode calibration" in text
                    or "was captured for volume scans, not surface scans" in text), text
        assert not rig.model.start_scan()
        assert rig.messages[-1] == (f"scan not started: {text}", True)
        assert not (tmp_path / "sessions").exists() or not any((tmp_path / "sessions").iterdir())
    finally:
        rig.close()


def test_a_stopped_scan_resumes_in_its_session(tmp_path):
    rig = Rig(tmp_path, calibration_file(tmp_path))
    model = rig.model
    try:
        assert model.update_settings(sheets=SHEETS, orientations_deg=(0.0, 180.0))
        stopped = []
        model.sweep_started.connect(lambda view: stopped.append(view) or (
            view.orientation == 1 and model.stop_scan()))
        assert model.start_scan()
        rig.wait(lambda: model.state is ScanState.INTERRUPTED)
        session = model.session
        assert SHEETS <= open_session(session).frames_written < 2 * SHEETS
        assert model.can_resume and "press Resume" in rig.messages[-1][0]
        assert model.resume_scan()
        rig.wait(lambda: model.state in (ScanState.RESULT, ScanState.SETUP))
        assert model.state is ScanState.RESULT, rig.messages
        reader = open_session(session)
        assert reader.complete and reader.frames_written == 2 * SHEETS
        assert model.result.orientations == 2 and model.result.session == session
    finally:
        rig.close()


def test_orientations_and_settings_are_checked():
    assert parse_orientations("3x") == (0.0, 120.0, 240.0)
    assert parse_orientations("0, 90; 180") == (0.0, 90.0, 180.0)
    with pytest.raises(ScanError, match="not a list of angles"):
        parse_orientations("north")


# --- volume scans -----------------------------------------------------------------------------

VOLUME_SHAPE = (160, 120, 32)        # width, height, sheets


def write_volume_scan(folder):
    """A volume sweep of a 3 mm sphere through `processing.volume.synthetic`'s calibration
    (a session of the sweep plan, as another bench would record it) and that calibration."""
    from processing.calibration.calibration_file import save_calibration
    from processing.io.session import SessionWriter
    from processing.volume.synthetic import render_sweep, sphere, synthetic_volume_calibration

    width, height, sheets = VOLUME_SHAPE
    calibration = synthetic_volume_calibration(width, height, sheets, tilt=0.01)
    calib = save_calibration(folder / "volume-calib.npz", calibration)
    frames = render_sweep(calibration, sphere((0, 0, 0), 3.0), sheets=sheets, noise=10.0)
    session = folder / "volume-scan"
    writer = SessionWriter.create(session, profile={}, plan={"name": "sweep", "params": {}},
                                  capacity=len(frames))
    for t, frame in enumerate(frames):
        writer.append_frame(frame, step_index=t, metadata={"sheet": t, "laser_on": True})
    writer.finish(len(frames))
    writer.close()
    return session, calib


def test_a_volume_scan_reconstructs_as_reconstruct_volume_and_exports(tmp_path, capsys):
    import json

    from processing.volume.formats import read_ome_zarr

    session, calib = write_volume_scan(tmp_path)
    rig = Rig(tmp_path, calib)
    model = rig.model
    try:
        assert model.update_settings(mode="volume", orientations_deg=(0.0,), voxel_mm=0.1)
        model.open_scan(session)
        rig.wait(lambda: model.state is ScanState.RESULT or any(e for _t, e in rig.messages))
        assert model.state is ScanState.RESULT, rig.messages
        result = model.result
        capsys.readouterr()
        assert main(["reconstruct", "volume", str(session), "--calibration", str(calib),
                     "--out", str(tmp_path / "cli.ome.zarr"), "--voxel-mm", "0.1",
                     "--json"]) == 0
        cli = json.loads(capsys.readouterr().out)
        assert list(result.volume.occupancy.shape) == cli["shape"]
        assert result.volume.object_voxels == cli["object_voxels"]
        assert len(result.faces) == cli["mesh_triangles"]
        expected = 4 / 3 * np.pi * 3.0 ** 3 / 0.1 ** 3
        assert result.volume.object_voxels == pytest.approx(expected, rel=0.06)
        # written beside the session: the OME-Zarr volume and the isosurface
        zarr_path, mesh_path = result.written
        volume, origin, voxel = read_ome_zarr(zarr_path)
        np.testing.assert_array_equal(volume, result.volume.occupancy)
        assert voxel == 0.1 and read_mesh_file(mesh_path).n_cells == len(result.faces)
        for name in ("again.vti", "again.tif"):
            model.export(tmp_path / name)
            rig.jobs.wait_idle(TIMEOUT_S)
            assert rig.messages[-1] == (f"exported {tmp_path / name}", False)
    finally:
        rig.close()


def test_a_surface_calibration_is_refused_for_a_volume_scan(tmp_path):
    session, _calib = write_volume_scan(tmp_path)
    surface = write_orthographic_calibration(tmp_path / "surface.npz", *VOLUME_SHAPE[:2])
    rig = Rig(tmp_path, surface)
    model = rig.model
    try:
        assert model.update_settings(mode="volume", orientations_deg=(0.0,))
        model.open_scan(session)
        rig.wait(lambda: model.state is not ScanState.RECONSTRUCTING and rig.messages
                 and rig.messages[-1][1])
        text = rig.messages[-1][0]
        assert text.startswith("reconstruction of volume-scan failed: ") and "surface" in text
        assert model.result is None
        assert not list(tmp_path.glob("volume-scan.volume*"))
    finally:
        rig.close()
