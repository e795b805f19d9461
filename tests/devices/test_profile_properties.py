"""Device profiles under hypothesis: a valid profile round-trips through its TOML exactly; any
document or damaged file is a profile or `ProfileError`, nothing else."""
from __future__ import annotations

import math

import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.errors import ProfileError
from devices.profile import ROLES, DeviceProfile, RoleConfig, load_profile, parse_profile
from resources import VIRTUAL_PROFILE
from tests.hostile import mutated, read_damaged, read_or_refused, scalars, tables, values

setting_values = scalars.filter(lambda v: not (isinstance(v, float) and math.isnan(v)))


@st.composite
def profiles(draw) -> DeviceProfile:
    roles = {}
    for role in draw(st.lists(st.sampled_from(ROLES), unique=True, max_size=len(ROLES))):
        settings_ = draw(st.dictionaries(st.text(min_size=1, max_size=8).filter(
            lambda k: k not in ("plugin", "url")), setting_values, max_size=3))
        roles[role] = RoleConfig(role, draw(st.text(min_size=1, max_size=12)),
                                 draw(st.text(max_size=20)), settings_)
    return DeviceProfile(name=draw(st.text(max_size=12)), roles=roles)



@settings(max_examples=150, deadline=None)
@given(profiles())
def test_a_valid_profile_round_trips_exactly(module_tmp_path, profile):
    (module_tmp_path / "profile.toml").write_text(tomli_w.dumps(profile.session_mapping()))
    loaded = load_profile(module_tmp_path / "profile.toml")
    assert loaded.name == profile.name and loaded.roles == profile.roles


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.sampled_from(("profile", *ROLES)) | st.text(max_size=6),
                       tables(("plugin", "url", "name", "rig")) | values(), max_size=4))
def test_any_document_is_a_profile_or_refused(document):
    profile = read_or_refused(lambda: parse_profile(document, "doc.toml"), ProfileError,
                              "doc.toml: ")
    assert profile is None or set(profile.roles) <= set(ROLES)


@settings(max_examples=300, deadline=None)
@given(mutated(VIRTUAL_PROFILE.read_bytes()))
def test_a_damaged_profile_file_is_read_or_refused(module_tmp_path, data):
    read_damaged(load_profile, module_tmp_path / "damaged.toml", data, ProfileError)
