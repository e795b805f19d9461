"""Wave presets: written atomically, read back exactly, anything else refused with
`PresetError` naming the file and the field."""
from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.waves.presets import MAX_TERMS, PRESET_FORMAT, PresetError, check_preset, \
    read_preset, write_preset
from resources import resource_path
from tests.hostile import mutated, read_damaged, read_or_refused, tables, values

KEYS = ("format", "alpha_x", "alpha_y", "terms", "level", "actuator", "frequencies_x_hz",
        "frequencies_y_hz")
positive = st.floats(min_value=1e-6, max_value=1e5, allow_nan=False)
presets = st.fixed_dictionaries(
    {"alpha_x": st.floats(0, 0.3), "alpha_y": st.floats(0, 0.3), "level": st.floats(0, 1),
     "terms": st.integers(1, MAX_TERMS)},
    optional={"actuator": st.text(max_size=10),
              "frequencies_x_hz": st.lists(positive, max_size=MAX_TERMS),
              "frequencies_y_hz": st.lists(positive, max_size=MAX_TERMS)})
SHIPPED = resource_path("presets", "waves", "anisotropic-small.json")


def test_the_shipped_presets_are_valid():
    for path in resource_path("presets", "waves").glob("*.json"):
        assert read_preset(path)["format"] == PRESET_FORMAT


@pytest.mark.parametrize(("change", "field"), [
    ({"format": 2}, "field format must be 1"), ({"alpha_x": -0.1}, "field alpha_x"),
    ({"level": True}, "field level"), ({"terms": 17}, "field terms"),
    ({"frequencies_y_hz": [100.0, 0.0]}, "field frequencies_y_hz"),
    ({"actuator": 3}, "field actuator"),
])
def test_a_bad_field_is_named(tmp_path, change, field):
    data = {**json.loads(SHIPPED.read_text()), **change}
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(PresetError, match=f"bad.json: {field}"):
        read_preset(tmp_path / "bad.json")
    if "format" not in change:                           # writing sets the format itself
        with pytest.raises(PresetError, match=field):
            write_preset(tmp_path / "never.json", data)  # and nothing is written
        assert not (tmp_path / "never.json").exists()


@settings(max_examples=150, deadline=None)
@given(presets)
def test_a_valid_preset_round_trips_exactly(module_tmp_path, preset):
    write_preset(module_tmp_path / "preset.json", preset)
    assert read_preset(module_tmp_path / "preset.json") == {**preset, "format": PRESET_FORMAT}


@settings(max_examples=200, deadline=None)
@given(st.one_of(tables(KEYS), values(KEYS)))
def test_any_document_is_a_preset_or_refused(document):
    checked = read_or_refused(lambda: check_preset(document, "doc.json"), PresetError,
                              "doc.json: ")
    if checked is not None:
        assert 1 <= checked["terms"] <= MAX_TERMS
        assert all(math.isfinite(checked[k]) for k in ("alpha_x", "alpha_y", "level"))


@settings(max_examples=300, deadline=None)
@given(mutated(SHIPPED.read_bytes()))
def test_a_damaged_preset_file_is_read_or_refused(module_tmp_path, data):
    read_damaged(read_preset, module_tmp_path / "damaged.json", data, PresetError)
