"""The BRRDF tab's model, without Qt: plans estimated on a prior, small measurements on the
virtual goniometer judged against its ground truth, resume, and bad input.

The studio runs on the FIRS rig (no goniometer camera), so the model measures on the virtual
goniometer's own devices — except in the test whose studio is a goniometer.
"""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
import tomli_w

from devices.acquisition import sessions_root
from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.workflows.brrdf import (BrrdfSettings, BrrdfSetupError, BrrdfState, BrrdfWorkflow,
                                     plan_options, virtual_goniometer_profile)
from devices.workflows.jobs import ThreadJobs
from devices.workflows.studio import StudioState
from processing.brrdf.grid import default_grid
from processing.brrdf.reradiation import ReradiationMatrix, read_bfc, read_csv, write_bfc
from processing.brrdf.timing import full_measurement_hours
from processing.io.session import open_session
from resources import resource_path

TIMEOUT_S = 240.0
#: A small measurement that takes seconds: six angles, three of them key angles, 64 × 48.
ANGLES, KEYS = "0:150:30", "0,60,150"
ANGLES_DEG, KEYS_DEG = [0.0, 30.0, 60.0, 90.0, 120.0, 150.0], [0.0, 60.0, 150.0]
IDLE = (BrrdfState.SETUP, BrrdfState.PLANNED, BrrdfState.DONE, BrrdfState.INTERRUPTED)


def record(signal):
    seen = []
    signal.connect(lambda *args: seen.append(args))
    return seen


def small(settings: BrrdfSettings, **changes) -> BrrdfSettings:
    settings.angles, settings.key_angles = ANGLES, KEYS
    settings.resolution, settings.bins, settings.seed = (64, 48), 16, 3
    for key, value in changes.items():
        setattr(settings, key, value)
    return settings


@pytest.fixture
def studio(small_rig):
    """The studio on the small FIRS rig: its camera is no goniometer camera."""
    return small_rig()


@pytest.fixture
def make_model(studio, tmp_path):
    made = []

    def factory(**kwargs):
        state, jobs = studio
        model = BrrdfWorkflow(state, jobs, sessions_root=str(tmp_path / "sessions"), **kwargs)
        small(model.settings)
        made.append(model)
        return model, jobs

    yield factory
    for model in made:
        model.close()


def wait_idle(model, jobs, timeout_s: float = TIMEOUT_S) -> None:
    jobs.wait_until(lambda: model.state in IDLE and not jobs.active, timeout_s)


def sessions_in(tmp_path) -> list:
    folder = sessions_root(str(tmp_path / "sessions"))
    return sorted(folder.iterdir()) if folder.is_dir() else []


# --- settings ------------------------------------------------------------------------------------

def test_plan_options_are_brrdf_plans_options_and_refuse_what_the_plan_cannot_take():
    options = plan_options(small(BrrdfSettings()))
    assert options == {"angles_deg": ANGLES_DEG, "key_angles_deg": KEYS_DEG, "method": "greedy",
                       "saturate": False, "mask_highlight_deg": 0.0, "oversample": 0,
                       "pairs": 5}
    with_target = plan_options(small(BrrdfSettings(), target_error=0.02))
    assert with_target["target_error"] == 0.02 and with_target["pairs"] is None
    bad = {"pairs": (171, "the plan can measure 1 … 170 pairs"),
           "key_angles": ("0,45,150", "45° are not among the angles"),
           "angles": ("0:150", "expected START:STOP:STEP"),
           "target_error": (1.5, "within 0 … 1"),
           "method": ("best", "expected one of greedy, qr")}
    for name, (value, reason) in bad.items():
        with pytest.raises(BrrdfSetupError, match=reason):
            plan_options(small(BrrdfSettings(), **{name: value}))


def test_the_own_goniometer_runs_in_virtual_time_on_a_scene_of_its_own():
    data = virtual_goniometer_profile("CIBA12", (64, 48), 7)
    assert {data[r]["url"].split("/")[2] for r in data if r != "profile"} == {"brrdf-tab"}
    assert data["camera"]["material"] == "CIBA12" and data["camera"]["seed"] == 7
    assert (data["camera"]["width"], data["camera"]["height"]) == (64, 48)
    assert data["light_filter"]["settle_s"] == data["camera_filter"]["settle_s"] == 0.0


# --- estimate ------------------------------------------------------------------------------------

def test_the_estimate_on_a_prior_counts_the_plan_and_its_hours(make_model):
    model, jobs = make_model()
    estimates = record(model.estimated)
    model.start_estimate()
    assert model.state is BrrdfState.PLANNING
    wait_idle(model, jobs)
    assert model.state is BrrdfState.PLANNED, model.estimate
    estimate, source = estimates[-1]
    assert "TEXTYELL" in source
    pairs = default_grid().n_pairs
    # every pair at the 3 key angles, the 5 chosen pairs at the 3 others; full: all at all six
    assert estimate.captures_full == len(ANGLES_DEG) * pairs
    assert estimate.captures_planned == len(KEYS_DEG) * pairs + 3 * 5
    assert estimate.hours_full == pytest.approx(full_measurement_hours(ANGLES_DEG, pairs))
    assert 0 < estimate.hours_planned < estimate.hours_full
    assert estimate.speedup == pytest.approx(estimate.hours_full / estimate.hours_planned)
    assert len(estimate.pairs) == 5 and estimate.components == 5
    assert all(o >= i for o, i in estimate.pairs)
    assert 0 < estimate.predicted_error < 0.1


def test_an_estimate_cancelled_from_the_task_panel_leaves_the_model_as_it_was(make_model):
    model, jobs = make_model()
    failures, estimates = record(model.failed), record(model.estimated)
    model.start_estimate()
    job = jobs.jobs[-1]
    jobs.wait_until(lambda: job.message.startswith("estimating: the adaptive plan"), TIMEOUT_S)
    job.cancel()                                  # what the task panel's Cancel does
    wait_idle(model, jobs)
    assert model.state is BrrdfState.SETUP and not estimates
    assert failures[-1] == ("estimate", "estimate cancelled")


# --- a measurement -------------------------------------------------------------------------------

def test_a_small_measurement_on_the_virtual_goniometer_reconstructs_to_its_ground_truth(
        make_model, studio, tmp_path):
    from processing.brrdf.store import read_brrdf

    model, jobs = make_model()
    assert model.device_source().own
    decided, pcas, previews = record(model.pairs_decided), record(model.pca_ready), \
        record(model.previews_ready)
    model.start_measurement()
    assert model.state is BrrdfState.CALIBRATING
    jobs.wait_until(lambda: model.state is not BrrdfState.CALIBRATING, TIMEOUT_S)
    assert model.state is BrrdfState.MEASURING
    assert studio[0].streams.owner() is None, "the studio's camera is not the plan's"
    wait_idle(model, jobs)
    assert model.state is BrrdfState.DONE, model.outcome
    session = open_session(model.session)
    assert session.complete and session.path.name.startswith("brrdf-")
    assert session.path.parent == sessions_root(str(tmp_path / "sessions"))
    assert session.profile["camera"]["plugin"] == "sim-gonio-camera"
    assert session.attributes["ground_truth"]["material"]["name"] == "TEXTYELL"
    decision = session.plan["pca"]
    # the live progress: every pair at each key angle, the chosen pairs at the other angles
    progress = model.run_progress()
    assert [(b, d) for b, d, _ in progress.key_angles] == [(k, 170) for k in KEYS_DEG]
    assert progress.sparse_done == progress.sparse_total == 3 * len(decision["pairs"])
    assert decided[-1][0]["pairs"] == decision["pairs"]
    # the PCA: an orthonormal basis, energy falling from 1, the plan's pairs and components
    view = pcas[-1][0]
    count = view.basis.shape[1]
    np.testing.assert_allclose(view.basis.T @ view.basis, np.eye(count), atol=1e-9)
    assert view.residual_energy[0] == 1.0 and np.all(np.diff(view.residual_energy) <= 1e-12)
    assert view.pairs == decision["pairs"] and view.components == decision["components"]
    assert len(view.residual_curve) == 24
    matrix = view.eigen_matrix(0)
    assert matrix.shape == (17, 18) and np.isnan(matrix[0, 2]) and np.isfinite(matrix[5, 2])
    # the reconstruction against the virtual goniometer's ground truth
    result = model.outcome.reconstruction
    truth = result.ground_truth
    assert truth.relative_rms_error_diffuse <= 0.05 and truth.relative_rms_error <= 0.08
    assert result.sparse_angles_deg == [30.0, 90.0, 120.0]
    stored = read_brrdf(model.outcome.table_path)
    assert model.outcome.table_path == model.session / "BRRDF.zarr"
    np.testing.assert_allclose(stored.values, model.table.values, rtol=1e-6)
    comparison = model.comparison
    assert comparison.beta_deg == 90.0 and comparison.relative_rms_error_diffuse <= 0.05
    # previews of the table: every illuminant × representation, the bispectral its own
    # reference; for the fluorescent yellow the reduced RGB×RGB is closer than the integrated
    shown = previews[-1][0]
    assert len(shown.images) == 15 and shown.images["D65", "rgb"].shape == (160, 160, 3)
    assert shown.delta_e["D65", "bispectral"]["mean"] == 0.0
    assert shown.delta_e["D65", "rgbxrgb-reduced"]["mean"] < \
        shown.delta_e["D65", "rgbxrgb"]["mean"]
    # export: the reradiation matrix at one angle, as BFC and CSV, read back
    exported = record(model.exported)
    for name, read in (("m.BFC", read_bfc), ("m.csv", read_csv)):
        model.export("10,30,170", tmp_path / name)
        jobs.wait_until(lambda: len(exported) == (1 if name == "m.BFC" else 2), 30)
        matrix = read(tmp_path / name)
        expected = model.table.lookup(math.radians(10), math.radians(30), math.radians(170))
        grid = model.table.grid
        np.testing.assert_allclose(grid.from_matrix(matrix.values), expected, rtol=1e-5,
                                   atol=1e-9)


def test_on_a_goniometer_studio_the_model_measures_with_the_studios_devices(tmp_path):
    data = virtual_goniometer_profile("TEXTYELL", (64, 48), 1)
    data["profile"]["name"] = "Goniometer bench"
    path = tmp_path / "gonio.toml"
    path.write_text(tomli_w.dumps(data))
    manager = DeviceManager(load_profile(path))
    manager.connect_all()
    jobs = ThreadJobs()
    try:
        model = BrrdfWorkflow(StudioState(manager), jobs, sessions_root=str(tmp_path / "s"))
        small(model.settings, material="CIBA12")
        source = model.device_source()
        assert not source.own and "Goniometer bench" in source.text
        claimed = []
        model.studio.streams.changed.connect(lambda role, owner: claimed.append(owner))
        model.start_measurement()
        jobs.wait_until(lambda: model.state in IDLE and not jobs.active, TIMEOUT_S)
        assert model.state is BrrdfState.DONE
        session = open_session(model.session)
        # the studio's camera, with the chosen sample mounted and stored for a resume
        assert manager.device("camera").material_settings()["material"] == "CIBA12"
        assert session.profile["camera"]["material"] == "CIBA12"
        assert session.attributes["ground_truth"]["material"]["name"] == "CIBA12"
        assert "BRRDF planning" in claimed and "BRRDF measurement" in claimed
        assert model.outcome.reconstruction.ground_truth.relative_rms_error_diffuse <= 0.05
    finally:
        jobs.wait_idle(60)
        assert jobs.shutdown()
        manager.close_all()


def test_a_cancelled_measurement_resumes_without_measuring_anything_again(make_model):
    reference, jobs = make_model()
    reference.start_measurement()
    wait_idle(reference, jobs)
    assert reference.state is BrrdfState.DONE
    expected = open_session(reference.session)

    model, _ = make_model()
    model.start_measurement()
    jobs.wait_until(lambda: model.run_progress() is not None
                    and model.run_progress().key_angles[1][1] >= 40, TIMEOUT_S)
    model.cancel()
    wait_idle(model, jobs)
    assert model.state is BrrdfState.INTERRUPTED and model.can_resume
    before = open_session(model.session)
    assert 0 < before.frames_written < expected.frames_written
    assert model.run_progress().key_angles[0][1] == 170

    model.resume_measurement()
    wait_idle(model, jobs)
    assert model.state is BrrdfState.DONE, model.outcome
    after = open_session(model.session)
    # the stored frames are untouched, none measured twice, and the whole is the reference's
    assert after.frame_records[:before.frames_written] == before.frame_records
    seen = [(r["metadata"]["capture"], r["metadata"]["exposure_s"]) for r in after.frame_records]
    assert len(seen) == len(set(seen))
    assert [r["crc32"] for r in after.frame_records] == \
        [r["crc32"] for r in expected.frame_records]
    assert after.plan["pca"]["pairs"] == expected.plan["pca"]["pairs"]
    np.testing.assert_array_equal(model.table.values, reference.table.values)


# --- bad input -----------------------------------------------------------------------------------

def test_a_garbled_or_narrow_matrix_is_refused_in_one_line_and_the_sample_stays(make_model,
                                                                               tmp_path):
    model, jobs = make_model()
    failures = record(model.failed)
    garbled = tmp_path / "garbled.BFC"
    text = resource_path("materials", "TEXTYELL.BFC").read_text()
    garbled.write_text(text[:3000])                       # truncated mid-row
    model.choose_material(str(garbled))
    jobs.wait_idle(30)
    assert failures[-1][0] == "material" and "garbled.BFC: line" in failures[-1][1]
    narrow = tmp_path / "narrow.BFC"
    wavelengths = np.arange(500.0, 701.0, 10.0)
    write_bfc(narrow, ReradiationMatrix(wavelengths, wavelengths, 0.5 * np.eye(21)))
    model.choose_material(str(narrow))
    jobs.wait_idle(30)
    assert "covers λ_o 495–705 nm" in failures[-1][1]
    assert all("\n" not in text for _, text in failures)
    assert model.settings.material == "TEXTYELL" and model.state is BrrdfState.SETUP
    # the estimate of such a matrix (set by hand, past the check) fails in one line too
    model.settings.material = str(narrow)
    model.start_estimate()
    wait_idle(model, jobs)
    assert model.state is BrrdfState.SETUP and model.estimate is None
    assert failures[-1][0] == "estimate" and "\n" not in failures[-1][1]
    changed = record(model.material_changed)
    model.choose_material("CIBA12")                       # still usable
    jobs.wait_idle(30)
    assert changed[-1][0]["name"] == "CIBA12" and model.settings.material == "CIBA12"


def test_more_pairs_than_exist_are_refused_before_any_work(make_model, tmp_path):
    model, jobs = make_model()
    failures = record(model.failed)
    model.settings.pairs = 171
    model.start_estimate()
    model.start_measurement()
    assert [f[0] for f in failures] == ["estimate", "measurement"]
    assert "1 … 170 pairs" in failures[-1][1]
    assert model.state is BrrdfState.SETUP and not jobs.active and not sessions_in(tmp_path)


@pytest.mark.parametrize("scale, reason", [(1e-4, "is not positive (dark"),
                                           (1e9, "saturates at")],
                         ids=["all-dark", "saturated"])
def test_dark_or_saturated_captures_abort_the_plan_before_a_session_exists(make_model, tmp_path,
                                                                           scale, reason):
    base = tomllib.loads(resource_path("profiles", "goniometer.toml").read_text())
    base["camera"]["radiance_scale_e_per_s"] = scale
    model, jobs = make_model(virtual_profile=base)
    failures = record(model.failed)
    model.start_measurement()
    wait_idle(model, jobs)
    assert model.state is BrrdfState.SETUP
    assert failures[-1][0] == "measurement" and reason in failures[-1][1]
    assert failures[-1][1].startswith("measurement not started: spectral calibration:")
    assert not sessions_in(tmp_path), "nothing half-written"


def test_sessions_without_key_angles_are_refused_in_one_line(make_model, tmp_path):
    model, jobs = make_model()
    failures = record(model.failed)
    model.start_measurement()
    jobs.wait_until(lambda: model.run_progress() is not None
                    and 0 < model.run_progress().key_angles[0][1] < 170, TIMEOUT_S)
    model.cancel()
    wait_idle(model, jobs)
    early = model.session
    model.start_estimate(key_session=early)
    wait_idle(model, jobs)
    assert failures[-1][0] == "estimate" and "key angles are not all measured" in failures[-1][1]
    assert model.state is BrrdfState.INTERRUPTED and model.can_resume
    not_a_session = tmp_path / "empty"
    not_a_session.mkdir()
    model.open_session(not_a_session)
    wait_idle(model, jobs)
    assert failures[-1][0] == "session" and "empty" in failures[-1][1]
    model.start_estimate(key_session=not_a_session)
    wait_idle(model, jobs)
    assert failures[-1][0] == "estimate" and "\n" not in failures[-1][1]
    assert model.state is BrrdfState.INTERRUPTED and model.session == early


def test_an_export_that_cannot_be_written_leaves_nothing(make_model, tmp_path):
    from processing.brrdf.table import BrrdfTable

    model, jobs = make_model()
    failures = record(model.failed)
    model.export("0,30,180", tmp_path / "m.BFC")
    assert "nothing to export" in failures[-1][1]
    grid = default_grid()
    model.table = BrrdfTable.from_values(grid, np.full((4, 4, 4, grid.n_pairs), 0.5))
    model.export("0,30,200", tmp_path / "m.BFC")
    assert "φ_d must be 0 … 180 degrees" in failures[-1][1]
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for target in (tmp_path / "m.txt", blocker / "m.BFC"):
        model.export("0,30,180", target)
        jobs.wait_idle(30)
        assert failures[-1][0] == "export" and "\n" not in failures[-1][1]
    assert not list(tmp_path.glob("m.*")) and not list(tmp_path.glob(".m.*"))
