"""Hypothesis strategies for hostile file contents: damaged bytes and arbitrary documents.

Shared by the property tests of the file readers (calibration, meshes, presets, profiles,
actuator profiles, detection parameters, rigs, targets): whatever these produce, a reader
either returns a valid object or raises its one typed error — never another exception
(`read_or_refused`, `read_damaged`).
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from hypothesis import strategies as st

T = TypeVar("T")

_OPERATIONS = ("flip", "truncate", "insert", "delete", "overwrite")


@st.composite
def mutated(draw, data: bytes) -> bytes:
    """``data`` after 1–4 random edits: bits flipped, cut short, bytes inserted, deleted or
    overwritten (what a bad disk block, an interrupted copy or a careless editor does)."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        operation = draw(st.sampled_from(_OPERATIONS))
        position = draw(st.integers(0, max(len(out) - 1, 0)))
        if operation == "flip" and out:
            out[position] ^= draw(st.integers(1, 255))
        elif operation == "truncate":
            del out[position:]
        elif operation == "insert":
            out[position:position] = draw(st.binary(min_size=1, max_size=16))
        elif operation == "delete":
            del out[position:position + draw(st.integers(1, 64))]
        elif operation == "overwrite":
            patch = draw(st.binary(min_size=1, max_size=16))
            out[position:position + len(patch)] = patch
    return bytes(out)


#: TOML scalars (and JSON ones, but for the floats' infinities and NaN).
scalars = st.one_of(st.booleans(), st.integers(-2 ** 63, 2 ** 63 - 1),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12))


def values(keys: tuple[str, ...] = ()) -> st.SearchStrategy:
    """Scalars, lists and tables nested a few levels, table keys often from ``keys``."""
    key = st.sampled_from(keys) | st.text(min_size=1, max_size=8) if keys \
        else st.text(min_size=1, max_size=8)
    return st.recursive(scalars, lambda children: st.lists(children, max_size=4)
                        | st.dictionaries(key, children, max_size=4), max_leaves=8)


def tables(keys: tuple[str, ...], extra: st.SearchStrategy | None = None) -> st.SearchStrategy:
    """A table whose keys are mostly the known ``keys`` (so the checks behind them run),
    with arbitrary values."""
    return st.dictionaries(st.sampled_from(keys) | st.text(min_size=1, max_size=8),
                           extra if extra is not None else values(keys), max_size=len(keys) + 2)


def read_or_refused(read: Callable[[], T], error: type[Exception], prefix: str) -> T | None:
    """``read()``'s value, or ``None`` if it refuses with ``error``.

    A refusal must be one line that starts with ``prefix`` (the file or document it names);
    any other exception propagates and fails the test.
    """
    try:
        return read()
    except error as exc:
        message = str(exc)
        assert message.startswith(prefix) and "\n" not in message, message
        return None


def read_damaged(load: Callable[[Path], T], path: Path, data: bytes, error: type[Exception], *,
                 prefix: str | None = None) -> T | None:
    """Write ``data`` to ``path`` and `read_or_refused` it with ``load`` (a refusal names the
    file: it starts with ``"{path}: "`` unless ``prefix`` says otherwise)."""
    path.write_bytes(data)
    return read_or_refused(lambda: load(path), error, f"{path}: " if prefix is None else prefix)
