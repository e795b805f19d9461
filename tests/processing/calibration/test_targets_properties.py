"""Target definitions under hypothesis: any table is a target or `CalibrationError`; a damaged
target file is read or refused."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from processing.calibration.errors import CalibrationError
from processing.calibration.targets import (TargetDefinition, board_points, builtin_targets,
                                            load_target)
from tests.hostile import mutated, read_damaged, read_or_refused, tables

KEYS = ("name", "kind", "rows", "cols", "pitch_mm", "marker_mm", "dictionary",
        "dot_diameter_mm", "dark_dots", "description")
MOUNT = ("centre_height_mm", "offset_z_mm", "thickness_mm")
SHIPPED = builtin_targets()["charuco-7x5-30mm"]



@settings(max_examples=200, deadline=None)
@given(tables(KEYS, st.sampled_from(["dots", "charuco", "DICT_4X4_50"]) | st.integers(-1, 12)
              | st.floats(-1, 50) | st.booleans() | tables(MOUNT)))
def test_any_table_is_a_target_or_refused(table):
    target = read_or_refused(lambda: TargetDefinition.from_mapping(table, "doc.toml"),
                             CalibrationError, "doc.toml: ")
    assert target is None or board_points(target).shape == (target.point_count, 3)


@settings(max_examples=200, deadline=None)
@given(mutated(SHIPPED.read_bytes()))
def test_a_damaged_target_file_is_read_or_refused(module_tmp_path, data):
    read_damaged(load_target, module_tmp_path / "damaged.toml", data, CalibrationError)
