"""Detection parameters per mode (the panel's mode switch) and the status of a failed peak
detection, without Qt."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from devices.workflows.detection_modes import ParamsByMode, shipped_preset
from devices.workflows.spacetime import describe_result
from processing.spacetime import DetectionParams, detect_surface
from processing.spacetime.params import default_params_path
from tests.processing.spacetime.test_peak import T, stripe_stack, true_peak_times


def preset_table(mode: str) -> dict:
    """The shipped preset's TOML as written (the truth the switch must bring)."""
    return tomllib.loads(default_params_path(mode).read_text())["detection"]


def as_ini(values: dict) -> dict:
    """What QSettings' INI file gives back: strings."""
    return {key: str(value).lower() if isinstance(value, bool) else str(value)
            for key, value in values.items()}


# --- describe_result ----------------------------------------------------------------------------

def test_a_failed_peak_detection_is_explained_by_peak_contrast_not_the_edge_thresholds():
    stack = stripe_stack(amplitude=1500.0)           # the stripe rises ≈1500 counts
    params = shipped_preset("peak").with_changes(peak_contrast=3000.0, n_min=0)
    depth = detect_surface(stack, params).depth
    assert not np.isfinite(depth).any()
    text = describe_result(depth, T, params, dark=False)
    assert text.startswith(f"no surface found in {T} frames in peak mode")
    assert "no stripe brighter than the background by peak_contrast = 3000 counts" in text
    assert "3000 counts: lower peak_contrast, or is it a FIRS sweep" in text   # n_min = 0
    assert text.endswith("Then use edge mode") and "θ_t" not in text and "θ_u" not in text
    sized = describe_result(depth, T, params.with_changes(n_min=20), dark=False)
    assert ("3000 counts in segments of at least n_min = 20 pixels: lower peak_contrast or "
            "n_min") in sized
    # the same stripe found with the preset's contrast: the count of points, not a failure
    found = detect_surface(stack, params.with_changes(peak_contrast=30.0)).depth
    assert np.abs(found - true_peak_times()).max() < 0.05
    assert describe_result(found, T, params, dark=False) == (
        f"{found.size} surface points (100.0 % of the pixels) in {T} frames")


def test_a_failed_edge_detection_still_names_the_edge_thresholds():
    depth = np.full((16, 160), np.nan)
    params = DetectionParams(theta_t=-80.0, theta_u=-20.0, n_min=7)
    text = describe_result(depth, T, params, dark=False)
    assert "θ_t = -80, θ_u = -20, n_min = 7" in text and "peak_contrast" not in text
    assert "all dark" in describe_result(depth, T, params.with_changes(mode="peak"), dark=True)


# --- ParamsByMode -------------------------------------------------------------------------------

def test_the_first_switch_brings_the_modes_shipped_preset():
    modes = ParamsByMode(shipped_preset("edge"))
    for mode in ("peak", "edge"):
        params = modes.switch(mode)
        assert params.mode == mode and modes.mode == mode
        for key, value in preset_table(mode).items():
            expected = tuple(value) if key == "laser_direction" else value
            assert getattr(params, key) == expected, (mode, key)
        assert modes.switch(mode) is params
    assert shipped_preset("edge").median is True and shipped_preset("peak").median is False


def test_switching_back_restores_what_the_user_set_in_each_mode():
    modes = ParamsByMode(shipped_preset("edge"))
    edited_edge = modes.current.with_changes(theta_t=-70.0, n_min=123, median=False)
    peak = modes.switch("peak", edited_edge)
    assert modes.remembered("edge") == edited_edge and modes.remembered("peak") is None
    edited_peak = peak.with_changes(peak_contrast=55.0, peak_half_width=3, n_min=9)
    assert modes.switch("edge", edited_peak) == edited_edge
    assert modes.switch("peak") == edited_peak
    assert modes.switch("peak", edited_peak.with_changes(n_min=10)).n_min == 10   # same mode


def test_settings_round_trip_both_modes_through_ini_strings():
    modes = ParamsByMode(shipped_preset("edge"))
    edge = modes.current.with_changes(theta_t=-70.0, theta_alpha_deg=60.0, relit_frames=0)
    modes.switch("peak", edge)
    modes.current = modes.current.with_changes(peak_contrast=55.5, peak_half_width=4,
                                               segment_mode="fill", monotonic=True)
    stored = modes.to_settings()
    assert stored["mode"] == "peak" and stored["remembered/edge/theta_t"] == -70.0
    assert "laser_direction" not in stored
    restored = ParamsByMode.from_settings(as_ini(stored))
    assert restored.current == modes.current
    assert restored.switch("edge") == edge


def test_older_or_hand_edited_settings_keep_the_presets_where_unusable():
    # settings written before the mode existed: edge parameters without a mode
    old = ParamsByMode.from_settings({"theta_t": "-65.0", "n_min": "80", "median": "false"})
    assert old.mode == "edge" and old.current == shipped_preset("edge").with_changes(
        theta_t=-65.0, n_min=80, median=False)
    # an unknown mode, unparsable and invalid values, a float count: the preset's values
    foreign = ParamsByMode.from_settings({"mode": "laser", "theta_t": "steep", "n_min": "2.5",
                                          "theta_alpha_deg": "120", "median": "maybe",
                                          "segment_mode": "melt", "blur_sigma": "nan"})
    assert foreign.current == shipped_preset("edge")
    peak = ParamsByMode.from_settings({"mode": "peak", "peak_half_width": "9",
                                       "peak_contrast": "-1", "remembered/edge/theta_t": "-61"})
    assert peak.current == shipped_preset("peak")
    assert peak.switch("edge").theta_t == -61.0


def test_a_loaded_file_is_used_in_its_own_mode_and_the_mode_left_is_remembered():
    modes = ParamsByMode(shipped_preset("edge"))
    edited = modes.current.with_changes(theta_t=-75.0)
    loaded = DetectionParams(mode="peak", peak_contrast=80.0)
    modes.use(loaded, edited)
    assert modes.current == loaded and modes.remembered("edge") == edited
    assert modes.switch("edge") == edited
    modes.use(edited.with_changes(theta_t=-12.0))        # same mode: nothing remembered
    assert modes.remembered("edge") is None and modes.current.theta_t == -12.0
    assert modes.switch("peak") == loaded


def test_saved_parameters_read_back_equal_and_a_failed_write_leaves_nothing(tmp_path):
    from processing.io.atomic import WriteError
    from processing.spacetime.params import load_params, save_params

    params = shipped_preset("peak").with_changes(peak_contrast=12.25, laser_direction=(0.6, 0.8))
    assert save_params(params, tmp_path / "p.toml") == tmp_path / "p.toml"
    assert load_params(tmp_path / "p.toml") == params
    assert tomllib.loads((tmp_path / "p.toml").read_text())["detection"]["mode"] == "peak"
    (tmp_path / "f").write_text("")
    with pytest.raises(WriteError, match="p.toml"):
        save_params(params, tmp_path / "f" / "p.toml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f", "p.toml"]
