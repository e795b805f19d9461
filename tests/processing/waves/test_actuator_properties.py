"""Actuator profiles under hypothesis: a valid profile round-trips through `save_actuator` and
`load_actuator` exactly; any document or damaged file is a profile or `ActuatorProfileError`."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from processing.waves.actuators import (ActuatorProfile, ActuatorProfileError, ResonanceModel,
                                        load_actuator, parse_actuator, save_actuator)
from resources import resource_path
from tests.hostile import mutated, read_damaged, read_or_refused, tables, values

SHIPPED = resource_path("actuators", "small.toml")
positive = st.floats(min_value=1e-9, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def profiles(draw) -> ActuatorProfile:
    import numpy as np

    frequencies = sorted(set(draw(st.lists(st.floats(1, 1e4), min_size=2, max_size=12))))
    if len(frequencies) < 2:
        frequencies = [1.0, 2.0]
    low, high = sorted(draw(st.lists(st.sampled_from(frequencies), min_size=2, max_size=2,
                                     unique=True)))
    simulation = draw(st.none() | st.builds(ResonanceModel, positive, positive, positive))
    return ActuatorProfile(
        key=draw(st.text(min_size=1, max_size=8)), name=draw(st.text(max_size=12)),
        band_hz=(low, high), water_depth_mm=draw(positive),
        gain_frequency_hz=np.array(frequencies),
        gain_m_per_unit=np.array(draw(st.lists(positive, min_size=len(frequencies),
                                               max_size=len(frequencies)))),
        default_x_hz=tuple(draw(st.lists(positive, min_size=1, max_size=5))),
        default_y_hz=tuple(draw(st.lists(positive, min_size=1, max_size=5))),
        averaging_time_s=draw(positive), max_drive=draw(positive), max_rho=draw(positive),
        gain_source=draw(st.text(max_size=10)), simulation=simulation,
        checker_pitch_mm=draw(positive), checker_distance_mm=draw(positive))



@settings(max_examples=150, deadline=None)
@given(profiles())
def test_a_valid_profile_round_trips_exactly(module_tmp_path, profile):
    loaded = load_actuator(save_actuator(profile, module_tmp_path / "profile.toml"))
    assert loaded.to_toml_dict() == profile.to_toml_dict()
    assert loaded.path == module_tmp_path / "profile.toml"


@settings(max_examples=200, deadline=None)
@given(st.fixed_dictionaries({}, optional={
    "format": values(), "actuator": tables(("key", "name", "band_hz", "water_depth_mm",
                                            "averaging_time_s", "max_drive", "max_rho",
                                            "frequencies_x_hz", "frequencies_y_hz")),
    "gain": tables(("source", "frequency_hz", "gain_m_per_unit")),
    "simulation": tables(("resonance_hz", "quality", "peak_gain_m_per_unit")),
    "display": tables(("checker_pitch_mm", "checker_distance_mm"))}))
def test_any_document_is_a_profile_or_refused(document):
    profile = read_or_refused(lambda: parse_actuator(document, source="doc.toml"),
                              ActuatorProfileError, "doc.toml: ")
    assert profile is None or profile.band_hz[0] < profile.band_hz[1]


@settings(max_examples=300, deadline=None)
@given(mutated(SHIPPED.read_bytes()))
def test_a_damaged_profile_file_is_read_or_refused(module_tmp_path, data):
    read_damaged(load_actuator, module_tmp_path / "damaged.toml", data, ActuatorProfileError)
