"""Reading files from elsewhere: one-line reasons for every way a file can be bad.

Calibrations, profiles, presets, parameters and actuator profiles travel between labs and
disks. A reader here turns everything that can go wrong with such a file — missing, a folder,
empty, binary where text was expected, not UTF-8, not TOML/JSON, a broken or truncated
``.npz``, a pickled object — into the caller's own error type, with a one-line message that
starts with the file's path. Nothing read here is ever executed: no pickle, ever.
"""
from __future__ import annotations

import json
import lzma
import math
import re
import struct
import tomllib
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

#: Text files the studio reads (TOML, JSON) are small; anything larger is not one of them.
MAX_TEXT_BYTES = 16 * 2 ** 20
#: The largest ``.npz`` the studio reads (a calibration of a 4096 × 3072 camera is ~0.8 GB).
MAX_NPZ_BYTES = 4 * 2 ** 30

_MAGIC = ((b"\x89PNG\r\n\x1a\n", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
          (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
          (b"PK\x03\x04", "a zip archive"), (b"PK\x05\x06", "an empty zip archive"),
          (b"\x93NUMPY", "a NumPy .npy array"), (b"\x1f\x8b", "a gzip archive"),
          (b"%PDF", "a PDF document"), (b"RIFF", "a RIFF (WAV/AVI) file"),
          (b"\x89HDF", "an HDF5 file"))

# What numpy, zipfile and zlib raise on a damaged archive (truncation, flipped bits, a lying
# header, an unsupported compression method or an encrypted member).
_ARCHIVE_ERRORS = (zipfile.BadZipFile, zlib.error, lzma.LZMAError, EOFError, OSError,
                   ValueError, NotImplementedError, RuntimeError, struct.error, OverflowError,
                   MemoryError)


def _a(noun: str) -> str:
    """``noun`` with its indefinite article."""
    return f"{'an' if noun[:1].lower() in 'aeiou' else 'a'} {noun}"


def one_line(text: object) -> str:
    """``text`` on one line: runs of whitespace holding a line break become one space."""
    return re.sub(r"\s*[\r\n]+\s*", " ", str(text)).strip()


def describe_content(head: bytes) -> str:
    """What the first bytes of a file look like (for messages): "a PNG image", "a Python
    pickle", "binary data", "text"."""
    for magic, name in _MAGIC:
        if head.startswith(magic):
            return name
    if len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5:
        return "a Python pickle"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 3:      # not merely a character cut by the head's end
            return "binary data"
    return "binary data" if b"\x00" in head else "text"


def check_regular_file(path: str | Path, kind: str, error: type[Exception]) -> Path:
    """``path`` if it is a non-empty regular file; else ``error`` saying what it is instead."""
    path = Path(path)
    try:
        if not path.exists():
            raise error(f"{path}: {kind} not found")
        if path.is_dir():
            raise error(f"{path}: is a folder, not {_a(kind)}")
        if not path.is_file():
            raise error(f"{path}: not a regular file, not {_a(kind)}")
        size = path.stat().st_size
    except OSError as exc:
        raise error(f"{path}: cannot read {kind} ({exc.strerror or exc})") from None
    if size == 0:
        raise error(f"{path}: empty file, not {_a(kind)}")
    return path


def read_file_bytes(path: str | Path, kind: str, error: type[Exception], *,
                    max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular, non-empty file of at most ``max_bytes``."""
    path = check_regular_file(path, kind, error)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise error(f"{path}: {size} bytes is too large for {_a(kind)}")
        return path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read {kind} ({exc.strerror or exc})") from None


def read_text_file(path: str | Path, kind: str, error: type[Exception], *,
                   max_bytes: int = MAX_TEXT_BYTES, fallback_encoding: str | None = None) -> str:
    """The UTF-8 text of a file from elsewhere.

    Parameters
    ----------
    kind
        What the file should be, for messages ("rig file", "device profile").
    error
        The exception type to raise; its message names the file and what is wrong.
    max_bytes
        A larger file is refused.
    fallback_encoding
        How to decode a file that is not UTF-8 (e.g. ``"latin-1"``: old Windows software writes
        comments in it); ``None``: refuse it.
    """
    path = Path(path)
    data = read_file_bytes(path, kind, error, max_bytes=max_bytes)
    if not data.strip():
        raise error(f"{path}: empty file (only white space), not {_a(kind)}")
    what = describe_content(data[:64])
    if what != "text" or b"\x00" in data:
        raise error(f"{path}: not {_a(kind)} ({what if what != 'text' else 'binary data'}, "
                    "not text)")
    try:
        return data.decode("utf-8-sig")        # a byte-order mark (Windows editors) is fine
    except UnicodeDecodeError as exc:
        if fallback_encoding is not None:
            return data.decode(fallback_encoding)
        raise error(f"{path}: not {_a(kind)} (not UTF-8 text: byte {exc.start} is "
                    f"0x{data[exc.start]:02x})") from None


def _check_integers(value: Any, path: Path, kind: str, error: type[Exception],
                    where: str = "") -> None:
    """Refuse integers beyond 64 bits (TOML allows no others; checks that compare them with
    floats would overflow)."""
    if isinstance(value, bool):
        return
    if isinstance(value, int):
        if not -2 ** 63 <= value < 2 ** 63:
            raise error(f"{path}: not a valid {kind} (the integer at {where or 'top level'} "
                        "does not fit 64 bits)")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_integers(item, path, kind, error, f"{where}.{key}" if where else str(key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            _check_integers(item, path, kind, error, f"{where}[{index}]")


def read_toml_file(path: str | Path, kind: str, error: type[Exception]) -> dict[str, Any]:
    """The parsed TOML document of a file from elsewhere (see `read_text_file`); integers
    beyond 64 bits, which TOML does not allow, are refused."""
    path = Path(path)
    text = read_text_file(path, kind, error)
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not a valid {kind} (TOML: {one_line(exc)})") from None
    except RecursionError:
        raise error(f"{path}: not a valid {kind} (TOML nested too deeply)") from None
    _check_integers(document, path, kind, error)
    return document


def read_json_file(path: str | Path, kind: str, error: type[Exception]) -> Any:
    """The parsed JSON document of a file from elsewhere (see `read_text_file`).

    NaN and infinities, which JSON does not have, are refused as well, and so are integers
    beyond 64 bits.
    """
    path = Path(path)
    text = read_text_file(path, kind, error)

    def refuse_constant(name: str) -> None:
        raise ValueError(f"{name} is not a JSON number")

    try:
        document = json.loads(text, parse_constant=refuse_constant)
    except ValueError as exc:            # JSONDecodeError is a ValueError
        raise error(f"{path}: not a valid {kind} (JSON: {one_line(exc)})") from None
    except RecursionError:
        raise error(f"{path}: not a valid {kind} (JSON nested too deeply)") from None
    _check_integers(document, path, kind, error)
    return document


def read_npz_arrays(path: str | Path, kind: str, error: type[Exception], *,
                    max_bytes: int = MAX_NPZ_BYTES) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` archive from elsewhere (never unpickles).

    Each member's ``.npy`` header is read and checked against the member's size before its
    data is read, so a damaged header cannot make numpy allocate what the file does not hold;
    every member's CRC-32 is checked. An object array (which numpy would unpickle) is refused
    by name. Everything else that is wrong — not a zip archive, truncated, flipped bits, an
    unsupported compression — becomes ``error`` with a one-line reason.
    """
    path = check_regular_file(path, kind, error)
    try:
        with open(path, "rb") as stream:
            head = stream.read(64)
    except OSError as exc:
        raise error(f"{path}: cannot read {kind} ({exc.strerror or exc})") from None
    if not head.startswith(b"PK"):
        what = describe_content(head)
        if what == "a Python pickle":
            raise error(f"{path}: not {_a(kind)} (a Python pickle: the studio never unpickles)")
        raise error(f"{path}: not {_a(kind)} ({what}, not an .npz archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
            total = sum(member.file_size for member in members)
            if total > max_bytes:
                raise error(f"{path}: {total} bytes of arrays is too large for {_a(kind)}")
            return {member.filename[:-4]: _read_member(archive, member, path, kind, error)
                    for member in members}
    except error:
        raise
    except _ARCHIVE_ERRORS as exc:
        raise error(f"{path}: not a readable {kind} (damaged or truncated .npz: "
                    f"{one_line(exc) or type(exc).__name__})") from None


def _read_member(archive: zipfile.ZipFile, member: zipfile.ZipInfo, path: Path, kind: str,
                 error: type[Exception]) -> np.ndarray:
    name = member.filename
    if not name.endswith(".npy"):
        raise error(f"{path}: not {_a(kind)} (archive member {name!r} is not a .npy array)")
    key = name[:-4]
    fmt = np.lib.format
    with archive.open(member) as stream:
        version = fmt.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(stream)
        else:
            raise error(f"{path}: field {key!r}: unsupported .npy format version {version}")
        if dtype.hasobject:
            raise error(f"{path}: not {_a(kind)} (field {key!r} holds a pickled object array: "
                        "the studio never unpickles)")
        count = math.prod(shape)
        expected = count * dtype.itemsize
        data = stream.read()                # to the end: zipfile checks the CRC-32 there
    header = member.file_size - len(data)
    if len(data) != expected:
        raise error(f"{path}: field {key!r} is damaged (its header says {expected} bytes of "
                    f"data, the archive holds {len(data)} after a {header}-byte header)")
    if dtype.itemsize == 0:
        return np.zeros(shape, dtype)
    array = np.frombuffer(data, dtype=dtype, count=count)
    if fortran:
        return array.reshape(shape[::-1]).transpose().copy()
    return array.reshape(shape).copy()
