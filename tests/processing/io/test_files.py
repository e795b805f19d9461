"""Readers of files from elsewhere: every bad file is the caller's error with a one-line reason
naming the file; nothing is ever unpickled."""
from __future__ import annotations

import io
import pathlib
import pickle
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.io.files import (describe_content, read_json_file, read_npz_arrays,
                                 read_text_file, read_toml_file)
from tests.hostile import mutated


class Refused(ValueError):
    """The error type the readers are told to raise."""


class Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def _npz(**arrays) -> bytes:
    stream = io.BytesIO()
    np.savez(stream, **arrays)
    return stream.getvalue()


VALID_NPZ = _npz(a=np.arange(12, dtype=np.int64).reshape(3, 4),
                 b=np.asfortranarray(np.linspace(0, 1, 6).reshape(2, 3)),
                 c=np.str_("text"), d=np.zeros((0, 3), np.float32))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("files")


def assert_refused_by_name(reader, path, content: bytes, reason: str) -> None:
    """``reader`` refuses ``path`` holding ``content`` with `Refused`, naming the file first
    and giving ``reason``."""
    path.write_bytes(content)
    with pytest.raises(Refused) as refused:
        reader(path, "test file", Refused)
    assert str(refused.value).startswith(f"{path}: ") and reason in str(refused.value)


def test_npz_arrays_are_read_exactly(folder):
    path = folder / "valid.npz"
    path.write_bytes(VALID_NPZ)
    arrays = read_npz_arrays(path, "test file", Refused)
    with np.load(path, allow_pickle=False) as reference:
        assert sorted(arrays) == sorted(reference.files)
        for key in reference.files:
            assert arrays[key].dtype == reference[key].dtype
            np.testing.assert_array_equal(arrays[key], reference[key])


@pytest.mark.parametrize(("content", "reason"), [
    (b"", "empty file, not a test file"),
    (b"hello\n", "not a test file (text, not an .npz archive)"),
    (b"\x89PNG\r\n\x1a\n" + bytes(20), "(a PNG image, not an .npz archive)"),
    (VALID_NPZ[:len(VALID_NPZ) // 2], "not a readable test file (damaged or truncated .npz"),
    (_npz(x=np.array([1, "a", None], dtype=object)), "field 'x' holds a pickled object array"),
])
def test_bad_npz_files_are_refused_by_name(folder, content, reason):
    assert_refused_by_name(read_npz_arrays, folder / "bad.npz", content, reason)


def test_a_lying_npy_header_is_refused_before_numpy_allocates(folder):
    """A header claiming 10¹² elements in a member of a few bytes: refused from the sizes."""
    stream = io.BytesIO()
    with zipfile.ZipFile(stream, "w") as archive:
        header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
        header["shape"] = (10 ** 12,)
        member = io.BytesIO()
        np.lib.format.write_array_header_1_0(member, header)
        archive.writestr("big.npy", member.getvalue() + bytes(8))
    path = folder / "lying.npz"
    path.write_bytes(stream.getvalue())
    with pytest.raises(Refused, match="field 'big' is damaged"):
        read_npz_arrays(path, "test file", Refused)


def test_nothing_is_unpickled(folder):
    marker = folder / "EXECUTED"
    for name, content in (("raw.npz", pickle.dumps(Payload(marker))),
                          ("object.npz", _npz(x=np.array([Payload(marker)], dtype=object)))):
        (folder / name).write_bytes(content)
        with pytest.raises(Refused, match="never unpickles"):
            read_npz_arrays(folder / name, "test file", Refused)
    assert not marker.exists()
    pickle.loads(pickle.dumps(Payload(marker)))          # the payload does run when unpickled
    assert marker.exists()


@pytest.mark.parametrize(("content", "reason"), [
    (b"", "empty file"), (b"  \n\n", "only white space"),
    (b"key = 1\n\xff\xfe\n", "not UTF-8 text: byte 8 is 0xff"),
    (b"a = \x00\n", "binary data, not text"),
    (b"\x80\x04\x95" + bytes(10), "a Python pickle, not text"),
])
def test_bad_text_files_are_refused_by_name(folder, content, reason):
    assert_refused_by_name(read_text_file, folder / "bad.toml", content, reason)


def test_missing_files_folders_and_devices_are_refused(folder):
    for path, reason in ((folder / "missing.toml", "test file not found"),
                         (folder, "is a folder, not a test file"),
                         (pathlib.Path("/dev/null"), "not a regular file")):
        with pytest.raises(Refused, match=reason):
            read_toml_file(path, "test file", Refused)


def test_toml_and_json_errors_are_one_line(folder):
    (folder / "bad.toml").write_text("a = [1,\nb = 2\n")
    (folder / "bad.json").write_text('{"a": NaN}')
    (folder / "deep.json").write_text("[" * 100000 + "]" * 100000)
    (folder / "huge.toml").write_text("[t]\na = [1, 1" + "0" * 30 + "]\n")
    (folder / "huge.json").write_text('{"a": 1' + "0" * 30 + "}")
    for reader, name in ((read_toml_file, "bad.toml"), (read_json_file, "bad.json"),
                         (read_json_file, "deep.json"), (read_toml_file, "huge.toml"),
                         (read_json_file, "huge.json")):
        with pytest.raises(Refused) as refused:
            reader(folder / name, "test file", Refused)
        assert "\n" not in str(refused.value) and "not a valid test file" in str(refused.value)
    with pytest.raises(Refused, match=r"integer at t.a\[1\] does not fit 64 bits"):
        read_toml_file(folder / "huge.toml", "test file", Refused)


def test_describe_content():
    assert describe_content(b"\x89PNG\r\n\x1a\nxxxx") == "a PNG image"
    assert describe_content(b"PK\x03\x04") == "a zip archive"
    assert describe_content("naïve = 1".encode()[:4]) == "text"    # a character cut short
    assert describe_content(bytes(range(256))[128:192]) == "binary data"


@settings(max_examples=300, deadline=None)
@given(mutated(VALID_NPZ))
def test_a_damaged_npz_is_read_or_refused(folder, data):
    path = folder / "mutated.npz"
    path.write_bytes(data)
    try:
        arrays = read_npz_arrays(path, "test file", Refused)
    except Refused as exc:
        assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
    else:
        assert all(isinstance(a, np.ndarray) for a in arrays.values())


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_are_read_or_refused(folder, data):
    path = folder / "arbitrary"
    path.write_bytes(data)
    for reader in (read_toml_file, read_json_file, read_npz_arrays):
        try:
            reader(path, "test file", Refused)
        except Refused as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
