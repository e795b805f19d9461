"""The per-mode calibration defaults (`devices.plans.calibration.calibration_defaults`, shared by
the wizard and `ltstudio simulate calibration`) and the plan's recorded ``mode``."""
from __future__ import annotations

import pytest

from devices.plans.calibration import calibration_defaults
from devices.plans.library import PlanError, list_plan, make_plan, plan_fingerprint
from devices.plans.steps import SetExposure

SPEC = {"name": "calibration_captures",
        "params": {"sheets": 3, "sheet_count": 24, "angles_rad": [0.0, 3.14159]}}


def test_the_modes_defaults():
    surface, volume = calibration_defaults("surface"), calibration_defaults("volume")
    assert (surface.orientations_text, surface.exposure_s) == ("0,180", None)
    assert (volume.orientations_text, volume.exposure_s) == ("340,320,160,140", 0.02)
    assert surface.plan_params() == {"mode": "surface"}
    assert volume.plan_params() == {"mode": "volume", "exposure_s": 0.02}
    with pytest.raises(PlanError, match="scan mode must be one of surface, volume, got 'glass'"):
        calibration_defaults("glass")


def test_the_mode_is_recorded_and_changes_no_step():
    plain = list_plan(make_plan(SPEC))
    volume = {**SPEC, "params": {**SPEC["params"], **calibration_defaults("volume").plan_params()}}
    steps = list_plan(make_plan(volume))
    assert steps[0] == SetExposure(0.02) and steps[1:] == plain   # the exposure, nothing else
    surface = {**SPEC, "params": {**SPEC["params"], "mode": "surface"}}
    assert plan_fingerprint(make_plan(surface)) == plan_fingerprint(make_plan(SPEC))
    with pytest.raises(PlanError, match="parameter 'mode' must be one of surface, volume"):
        list_plan(make_plan({**SPEC, "params": {**SPEC["params"], "mode": "glass"}}))
