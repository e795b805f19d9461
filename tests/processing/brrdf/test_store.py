"""BRRDF.zarr stores: exact float32 round trips, atomic replacement, damaged stores refused."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.store import read_brrdf, store_attributes, write_brrdf
from processing.brrdf.table import BrrdfTable
from tests.hostile import mutated, read_or_refused

GRID = BispectralGrid([400, 450, 500], [450, 500])


def sample_table(seed=0, bins=(6, 5, 4), grid=GRID):
    rng = np.random.default_rng(seed)
    values = rng.uniform(-0.01, 1.0, bins + (grid.n_pairs,)).astype(np.float32)
    counts = rng.integers(0, 5, bins)
    return BrrdfTable.from_values(grid, values, counts,
                                  metadata={"material": {"name": "TEXTYELL", "file": "x.BFC"},
                                            "provenance": {"session": "s1"}, "note": "α"})


def test_write_then_read_gives_the_same_table(tmp_path):
    table = sample_table()
    path = write_brrdf(tmp_path / "BRRDF.zarr", table)
    again = read_brrdf(path)
    assert again.grid == GRID and again.bins == (6, 5, 4)
    assert again.values.tobytes() == table.values.tobytes()        # float32-exact values
    assert np.array_equal(again.counts, table.counts)
    assert again.metadata == {"material": {"name": "TEXTYELL", "file": "x.BFC"},
                              "provenance": {"session": "s1"}, "note": "α"}
    attrs = store_attributes(path)
    assert attrs["format"] == "ltstudio-brrdf" and attrs["format_version"] == 1
    assert attrs["grid"] == GRID.to_dict() and attrs["bins"] == [6, 5, 4]
    assert attrs["material"]["name"] == "TEXTYELL"
    assert again.lookup(0.3, 0.4, 1.0).shape == (GRID.n_pairs,)


def test_the_default_grid_at_32_cubed_round_trips(tmp_path):
    table = sample_table(bins=(32, 32, 32), grid=default_grid())
    again = read_brrdf(write_brrdf(tmp_path / "big.zarr", table))
    assert np.array_equal(again.values, table.values)


def test_an_existing_store_is_replaced_and_nothing_else_is(tmp_path):
    path = tmp_path / "BRRDF.zarr"
    write_brrdf(path, sample_table(1))
    write_brrdf(path, sample_table(2))
    assert np.array_equal(read_brrdf(path).values, sample_table(2).values)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["BRRDF.zarr"]     # no leftovers
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "keep.jpg").write_bytes(b"x")
    with pytest.raises(BrrdfError, match="exists and is a folder, not a BRRDF store"):
        write_brrdf(folder, sample_table())
    assert (folder / "keep.jpg").exists()
    (tmp_path / "file.zarr").write_text("x")
    with pytest.raises(BrrdfError, match="exists and is a file"):
        write_brrdf(tmp_path / "file.zarr", sample_table())


def test_unfinished_tables_and_bad_metadata_are_refused(tmp_path):
    with pytest.raises(BrrdfError, match="not finished"):
        write_brrdf(tmp_path / "a.zarr", BrrdfTable(GRID, (4, 4, 4)))
    table = sample_table()
    table.metadata["bad"] = float("nan")
    with pytest.raises(BrrdfError, match="`metadata` must be JSON data"):
        write_brrdf(tmp_path / "b.zarr", table)
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_target_leaves_nothing(tmp_path):
    with pytest.raises(BrrdfError, match="^/proc/BRRDF.zarr: cannot write"):
        write_brrdf("/proc/BRRDF.zarr", sample_table())


@pytest.fixture
def store(tmp_path):
    return write_brrdf(tmp_path / "BRRDF.zarr", sample_table())


def _edit_attributes(store, edit):
    meta_path = store / "zarr.json"
    meta = json.loads(meta_path.read_text())
    edit(meta["attributes"])
    meta_path.write_text(json.dumps(meta))


@pytest.mark.parametrize("edit, message", [
    (lambda a: a.update(format="session"), "attribute 'format' is 'session'"),
    (lambda a: a.update(format_version=7), "'format_version' is 7; this version reads 1"),
    (lambda a: a.update(bins=[6, 5]), "attribute 'bins' must be three"),
    (lambda a: a.update(bins=[6, 5, 3]), r"values: expected shape \(6, 5, 3, 5\)"),
    (lambda a: a["grid"].update(emission_nm=[500, 450]), "attribute 'grid'.*must increase"),
    (lambda a: a["grid"].pop("excitation_nm"), "attribute 'grid'.excitation_nm"),
    (lambda a: a["checksums"].update(values=1), "values: damaged or missing chunks"),
    (lambda a: a.pop("checksums"), "attribute 'checksums' is missing"),
    (lambda a: a.update(metadata=[1]), "attribute 'metadata' must be a table"),
])
def test_damaged_attributes_are_refused_in_one_line(store, edit, message):
    _edit_attributes(store, edit)
    with pytest.raises(BrrdfError, match=message) as info:
        read_brrdf(store)
    assert "\n" not in str(info.value) and str(store) in str(info.value)


def test_damaged_chunks_and_arrays_are_refused(store):
    chunk = next(p for p in (store / "values").rglob("*") if p.is_file() and p.name != "zarr.json")
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    with pytest.raises(BrrdfError, match="values: damaged") as info:
        read_brrdf(store)
    assert "\n" not in str(info.value)
    chunk.write_bytes(bytes(data[: len(data) // 3]))                     # truncated
    with pytest.raises(BrrdfError, match="values: damaged"):
        read_brrdf(store)
    chunk.unlink()                                                       # missing: NaN fill
    with pytest.raises(BrrdfError, match="values: damaged or missing chunks"):
        read_brrdf(store)


def test_a_missing_array_is_named(store):
    shutil.rmtree(store / "counts")
    with pytest.raises(BrrdfError, match="counts: missing array 'counts'"):
        read_brrdf(store)


@pytest.mark.parametrize("make, message", [
    (lambda p: None, "no such BRRDF store"),
    (lambda p: p.write_text("x"), "is a file, not a BRRDF store"),
    (lambda p: p.mkdir(), "zarr.json: missing"),
    (lambda p: (p.mkdir(), (p / ".zgroup").write_text("{}")), "a Zarr v2 group"),
    (lambda p: (p.mkdir(), (p / "zarr.json").write_text("{not json")), "not readable JSON"),
    (lambda p: (p.mkdir(), (p / "zarr.json").write_text('{"zarr_format": 3, '
                                                       '"node_type": "array"}')),
     "expected a Zarr v3 group"),
])
def test_things_that_are_not_stores_are_refused(tmp_path, make, message):
    path = tmp_path / "x.zarr"
    make(path)
    with pytest.raises(BrrdfError, match=message):
        read_brrdf(path)


def test_a_session_folder_is_not_a_brrdf_store(tmp_path):
    from processing.io.session import SessionWriter
    writer = SessionWriter.create(tmp_path / "session", profile={}, plan={})
    writer.close()
    with pytest.raises(BrrdfError, match="attribute 'format' is None"):
        read_brrdf(tmp_path / "session")


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_any_damaged_group_document_is_read_or_refused(module_tmp_path, data):
    path = module_tmp_path / "fuzz.zarr"
    if not path.exists():
        write_brrdf(path, sample_table())
        (module_tmp_path / "original.json").write_bytes((path / "zarr.json").read_bytes())
    original = (module_tmp_path / "original.json").read_bytes()
    damaged = data.draw(mutated(original))
    (path / "zarr.json").write_bytes(damaged)
    read_or_refused(lambda: read_brrdf(path), BrrdfError, str(path))
