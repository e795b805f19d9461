"""Plans as lists of steps: the built-in plans, specs, fingerprints and the dry run."""
from __future__ import annotations

import math

import pytest

from devices.plans.library import (
    DeviceTiming, PlanError, PlanSpec, dry_run, make_plan, normalize_spec, plan_fingerprint,
    plan_names,
)
from devices.plans.steps import (
    Capture, Checkpoint, Home, MoveTurntable, SetExposure, SetFilter, SetLaser, SetLight, SetSheet,
    Wait, step_roles, step_to_json,
)


def test_sweep_is_laser_on_a_capture_per_sheet_per_angle_then_laser_off():
    steps = list(make_plan({"name": "sweep", "params": {"sheets": 3, "angles_rad": [0.0, 1.5]}}))
    assert steps == [
        SetLaser(True),
        MoveTurntable(0.0),
        SetSheet(0), Capture("sheet 0", {"angle_index": 0}),
        SetSheet(1), Capture("sheet 1", {"angle_index": 0}),
        SetSheet(2), Capture("sheet 2", {"angle_index": 0}),
        Checkpoint("angle 0 done"),
        MoveTurntable(1.5),
        SetSheet(0), Capture("sheet 0", {"angle_index": 1}),
        SetSheet(1), Capture("sheet 1", {"angle_index": 1}),
        SetSheet(2), Capture("sheet 2", {"angle_index": 1}),
        Checkpoint("angle 1 done"),
        SetLaser(False),
    ]
    assert step_roles(steps) == {"sheet_projector", "turntable", "camera"}


def test_sweep_sets_the_exposure_first_when_given():
    steps = list(make_plan({"name": "sweep", "params": {"sheets": 1, "exposure_s": 0.02}}))
    assert steps[0] == SetExposure(0.02)


def test_count_waits_between_captures_only():
    steps = list(make_plan({"name": "count", "params": {"n": 3, "interval_s": 0.5}}))
    assert steps == [Capture("frame 0"), Wait(0.5), Capture("frame 1"), Wait(0.5),
                     Capture("frame 2")]


def test_normalize_fills_defaults_and_makes_params_json():
    spec = normalize_spec({"name": "sweep", "params": {"sheets": 4}})
    assert spec == PlanSpec("sweep", {"sheets": 4, "angles_rad": [0.0], "exposure_s": None})
    assert normalize_spec(spec.to_json()) == spec


def test_the_same_spec_builds_the_same_plan():
    spec = {"name": "sweep", "params": {"sheets": 5, "angles_rad": [0.0, 2.0]}}
    assert list(make_plan(spec)) == list(make_plan(spec))
    assert plan_fingerprint(make_plan(spec)) == plan_fingerprint(make_plan(spec))
    other = {"name": "sweep", "params": {"sheets": 5, "angles_rad": [0.0, 2.5]}}
    assert plan_fingerprint(make_plan(other)) != plan_fingerprint(make_plan(spec))


@pytest.mark.parametrize(("spec", "message"), [
    ({"name": "swoop"}, "unknown plan 'swoop'"),
    ({"name": "sweep", "params": {}}, "needs parameter 'sheets'"),
    ({"name": "sweep", "params": {"sheets": 2, "sheet": 1}}, "no parameter 'sheet'"),
    ({"name": "sweep", "params": {"sheets": object()}}, "must be JSON values"),
    ({"params": {}}, "field 'name'"),
    ({"name": "count", "params": [1]}, "field 'params'"),
])
def test_bad_specs_name_the_problem(spec, message):
    with pytest.raises(PlanError, match=message):
        list(make_plan(spec))


@pytest.mark.parametrize(("params", "name"), [
    ({"sheets": 0}, "sheets"), ({"sheets": 2.5}, "sheets"), ({"sheets": True}, "sheets"),
    ({"sheets": 2, "angles_rad": []}, "angles_rad"),
    ({"sheets": 2, "angles_rad": ["a"]}, "angles_rad"),
    ({"sheets": 2, "exposure_s": 0}, "exposure_s"),
])
def test_bad_sweep_values_fail_before_the_first_step(params, name):
    plan = make_plan({"name": "sweep", "params": params})
    with pytest.raises(PlanError, match=name):
        next(plan)


def test_plan_names_lists_the_built_ins():
    assert {"sweep", "count"} <= set(plan_names())


def test_step_validation():
    with pytest.raises(ValueError, match="role"):
        SetFilter("lamp", 500.0)
    with pytest.raises(ValueError, match="seconds"):
        Wait(-1)
    with pytest.raises(ValueError, match="exposure_s"):
        SetExposure(0)
    assert step_to_json(SetFilter("camera_filter", 550.0)) == {
        "kind": "set_filter", "role": "camera_filter", "wavelength_nm": 550.0}
    assert SetFilter("light_filter", 400.0).role == "light_filter"
    assert SetLight("xenon").role == "light_selector" and Wait(1).role is None


def test_dry_run_counts_and_times_without_devices():
    timing = DeviceTiming(turntable_speed_rad_per_s=0.5, home_s=2.0, sheet_settle_s=0.01,
                          filter_settle_s=0.25, light_switch_s=0.125, exposure_s=0.05,
                          readout_s=0.01)
    steps = [SetFilter("light_filter", 500.0), SetLight("xenon"), Capture(),  # .25 + .125 + .06
             MoveTurntable(1.0), SetExposure(0.2), Capture(), SetSheet(3),    # 2 + .21 + .01
             MoveTurntable(-0.5), Wait(1.5), Home(), Checkpoint("end")]  # 3 + 1.5 + 1 + 2
    summary = dry_run(steps, timing)
    assert summary.steps == 11 and summary.captures == 2
    assert summary.kinds["move_turntable"] == 2 and summary.kinds["checkpoint"] == 1
    assert summary.estimated_s == pytest.approx(0.25 + 0.125 + 0.06 + 2.0 + 0.21 + 0.01
                                                + 3.0 + 1.5 + 1.0 + 2.0)
    assert summary.to_json()["captures"] == 2


def test_dry_run_of_a_sweep_matches_its_capture_count():
    steps = make_plan({"name": "sweep", "params": {"sheets": 200, "angles_rad": [0, math.pi]}})
    summary = dry_run(steps)
    assert summary.captures == 400
    assert summary.steps == 1 + 2 * (1 + 2 * 200 + 1) + 1
