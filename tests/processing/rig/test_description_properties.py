"""Rig descriptions under hypothesis: any override is a validated rig or `RigError` (and the
rig's geometry can then be built); a damaged rig file is read or refused."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from processing.rig.description import (DEFAULT_RIG_FILE, RigError, RigGeometry, default_rig,
                                         load_rig)
from tests.hostile import mutated, read_damaged, read_or_refused, tables, values

# overrides whose sections and keys are mostly the rig's own, so every check behind them runs
OVERRIDES = st.fixed_dictionaries({}, optional={
    section: tables(tuple(table), values(tuple(table)) if section != "projector"
                    else tables(tuple(table["surface"])))
    for section, table in default_rig().items()}) | st.dictionaries(st.text(max_size=5),
                                                                     values(), max_size=2)



@settings(max_examples=200, deadline=None)
@given(OVERRIDES)
def test_any_override_is_a_rig_or_refused(override):
    rig = read_or_refused(lambda: load_rig(override), RigError, "rig")
    if rig is not None:
        RigGeometry(rig, 32, 24, "surface")      # a validated rig builds its optics


@settings(max_examples=200, deadline=None)
@given(mutated(DEFAULT_RIG_FILE.read_bytes()))
def test_a_damaged_rig_file_is_read_or_refused(module_tmp_path, data):
    path = module_tmp_path / "damaged.toml"               # the message goes on "{path}: " or "{path}.key"
    read_damaged(load_rig, path, data, RigError, prefix=str(path))
