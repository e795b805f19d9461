"""Detection parameter files under hypothesis: valid parameters round-trip through TOML
exactly; any table or damaged file is parameters or `DetectionError`, nothing else."""
from __future__ import annotations

from dataclasses import fields

import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.spacetime.params import (SEGMENT_MODES, DetectionError, DetectionParams,
                                         default_params_path, load_params, params_from_mapping)
from tests.hostile import mutated, read_damaged, read_or_refused, tables

finite = st.floats(-1e4, 1e4, allow_nan=False)
valid_params = st.builds(
    DetectionParams, theta_t=finite, theta_u=finite, theta_alpha_deg=st.floats(0, 90),
    laser_direction=st.tuples(finite, finite).filter(lambda d: d != (0.0, 0.0)),
    median=st.booleans(), blur_sigma=st.floats(0, 10), monotonic=st.booleans(),
    n_min=st.integers(0, 10 ** 6), segment_mode=st.sampled_from(SEGMENT_MODES),
    max_jump=st.floats(1e-3, 100), relit_frames=st.integers(0, 255), edge_trim=st.integers(0, 16))
NAMES = tuple(f.name for f in fields(DetectionParams))



@settings(max_examples=150, deadline=None)
@given(valid_params, st.booleans())
def test_valid_parameters_round_trip_exactly(module_tmp_path, params, in_a_table):
    document = {"detection": params.to_dict()} if in_a_table else params.to_dict()
    (module_tmp_path / "params.toml").write_text(tomli_w.dumps(document))
    assert load_params(module_tmp_path / "params.toml") == params


@settings(max_examples=150, deadline=None)
@given(tables(NAMES) | st.fixed_dictionaries({"detection": tables(NAMES)}))
def test_any_table_is_parameters_or_refused(table):
    params = read_or_refused(lambda: params_from_mapping(table, "doc.toml"), DetectionError,
                             "doc.toml: ")
    assert params is None or params == params.with_changes()  # valid: survives its own checks


@settings(max_examples=300, deadline=None)
@given(mutated(default_params_path().read_bytes()))
def test_a_damaged_parameter_file_is_read_or_refused(module_tmp_path, data):
    read_damaged(load_params, module_tmp_path / "damaged.toml", data, DetectionError)
