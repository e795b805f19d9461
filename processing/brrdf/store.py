"""``BRRDF.zarr``: a finished bispectral BRRDF table on disk (a Zarr v3 group).

Layout::

    BRRDF.zarr/
      zarr.json    group; attributes: format ("ltstudio-brrdf"), format_version, software,
                   software_version, created, grid {excitation_nm, emission_nm}, bins
                   [n_θo, n_θi, n_φd], angles (ranges and unit), values (the convention),
                   material, provenance, metadata (anything else), checksums {values, counts}
      values/      float32 (n_θo, n_θi, n_φd, K): the radiance factor π·f per wavelength pair
      counts/      int32 (n_θo, n_θi, n_φd): samples per bin (0: filled by diffusion)

Writing is atomic: the store is built in a temporary folder beside the target and renamed into
place, so a crash never leaves a half-written store under the target's name (an existing store
is replaced only once the new one is complete). Reading checks everything and refuses a
damaged store with one line naming the store and the field: not a Zarr v3 group, another
format or version, a bad grid or bins, arrays of the wrong shape or type, missing or damaged
chunks (each array's CRC-32 is in the attributes), values that are not finite.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import secrets
import shutil
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import BispectralGrid
from processing.brrdf.table import AXIS_MAX, AXIS_NAMES, BrrdfTable
from processing.io.files import one_line
from processing.io.zarr_group import read_group_attributes
from processing.version import SOFTWARE, software_version

STORE_FORMAT = "ltstudio-brrdf"
STORE_VERSION = 1
VALUES_CONVENTION = ("radiance factor π·f per wavelength pair (λ_o, λ_i), band-integrated over "
                     "the excitation band; diagonal = reflectance")
#: Metadata keys stored as attributes of their own (the rest go under "metadata").
TOP_LEVEL_METADATA = ("material", "provenance")


def _crc32(array: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(array).tobytes()) & 0xFFFFFFFF


def _json_ready(value: Any, name: str) -> Any:
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise BrrdfError(f"`{name}` must be JSON data (no NaN, no objects): "
                         f"{one_line(exc)}") from None


def _is_store(path: Path) -> bool:
    try:
        meta = json.loads((path / "zarr.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(meta, dict) and isinstance(meta.get("attributes"), dict) \
        and meta["attributes"].get("format") == STORE_FORMAT


def write_brrdf(path: str | Path, table: BrrdfTable) -> Path:
    """Write a finished ``table`` as a ``BRRDF.zarr`` store, atomically.

    ``table.metadata["material"]`` and ``["provenance"]`` become attributes of their own, the
    rest of the metadata the attribute ``metadata``.

    Parameters
    ----------
    path
        The store folder. An existing BRRDF store there is replaced; anything else is not.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    BrrdfError
        The table is not finished, its metadata is not JSON data, the target exists and is
        not a BRRDF store, or the store cannot be written (nothing is left behind).
    """
    path = Path(path)
    values = np.asarray(table.values, dtype=np.float32)            # refuses an unfinished table
    if not np.all(np.isfinite(values)):
        raise BrrdfError(f"{path}: the table's values do not fit float32 (too large)")
    counts = np.asarray(table.counts)
    if counts.size and counts.max() > np.iinfo(np.int32).max:
        raise BrrdfError(f"{path}: sample counts beyond 2³¹ do not fit the store")
    counts = counts.astype(np.int32)
    metadata = _json_ready(table.metadata, "metadata")
    if path.exists() and not (path.is_dir() and _is_store(path)):
        kind = "a folder" if path.is_dir() else "a file"
        raise BrrdfError(f"{path}: exists and is {kind}, not a BRRDF store; not replacing it")
    attributes = {
        "format": STORE_FORMAT, "format_version": STORE_VERSION, "software": SOFTWARE,
        "software_version": software_version(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "grid": table.grid.to_dict(), "bins": list(table.bins),
        "angles": {name: [0.0, top] for name, top in zip(AXIS_NAMES, AXIS_MAX)} | {"unit": "rad"},
        "values": VALUES_CONVENTION,
        **{key: metadata.get(key, {}) for key in TOP_LEVEL_METADATA},
        "metadata": {k: v for k, v in metadata.items() if k not in TOP_LEVEL_METADATA},
        "checksums": {"values": _crc32(values), "counts": _crc32(counts)},
    }
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BrrdfError(f"{path}: cannot create its folder ({exc.strerror or exc})") from None
    temporary = parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
    backup = parent / f".{path.name}.{secrets.token_hex(4)}.old"
    try:
        group = zarr.open_group(temporary, mode="w-", zarr_format=3, attributes=attributes)
        stored_values = group.create_array("values", shape=values.shape, dtype=np.float32,
                                           chunks=(1,) + values.shape[1:], fill_value=np.nan,
                                           dimension_names=(*AXIS_NAMES, "pair"))
        stored_values[...] = values
        stored_counts = group.create_array("counts", shape=counts.shape, dtype=np.int32,
                                           chunks=counts.shape, fill_value=-1,
                                           dimension_names=AXIS_NAMES)
        stored_counts[...] = counts
        _sync_tree(temporary)
        if path.exists():
            os.rename(path, backup)
        os.rename(temporary, path)
    except OSError as exc:
        shutil.rmtree(temporary, ignore_errors=True)
        if backup.exists() and not path.exists():
            os.rename(backup, path)                    # put the old store back
        raise BrrdfError(f"{path}: cannot write the BRRDF store "
                         f"({exc.strerror or one_line(exc)})") from None
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    shutil.rmtree(backup, ignore_errors=True)
    return path


def _sync_tree(folder: Path) -> None:
    """fsync every file and folder below ``folder`` (the rename must not outrun the data)."""
    for root, _, files in os.walk(folder):
        for name in files:
            with open(Path(root) / name, "rb") as stream:
                os.fsync(stream.fileno())
        handle = os.open(root, os.O_RDONLY)
        try:
            os.fsync(handle)
        finally:
            os.close(handle)


def _attributes(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise BrrdfError(f"{path}: no such BRRDF store")
    if not path.is_dir():
        raise BrrdfError(f"{path}: is a file, not a BRRDF store (a .zarr folder)")
    meta_path, attrs = read_group_attributes(path, BrrdfError, kinds="BRRDF stores",
                                             kind="a BRRDF store")
    if not isinstance(attrs, dict) or attrs.get("format") != STORE_FORMAT:
        found = attrs.get("format") if isinstance(attrs, dict) else None
        raise BrrdfError(f"{meta_path}: attribute 'format' is {found!r}, not {STORE_FORMAT!r} — "
                         "not a BRRDF store")
    if attrs.get("format_version") != STORE_VERSION:
        raise BrrdfError(f"{meta_path}: attribute 'format_version' is "
                         f"{attrs.get('format_version')!r}; this version reads {STORE_VERSION}")
    return attrs


def _bins(attrs: dict[str, Any], meta_path: Path) -> tuple[int, int, int]:
    bins = attrs.get("bins")
    if (not isinstance(bins, list) or len(bins) != 3
            or not all(isinstance(b, int) and not isinstance(b, bool) and 2 <= b <= 512
                       for b in bins)):
        raise BrrdfError(f"{meta_path}: attribute 'bins' must be three bin counts 2 … 512, "
                         f"got {bins!r:.60}")
    return tuple(bins)  # type: ignore[return-value]


def _read_array(path: Path, name: str, shape: tuple[int, ...], kinds: str, checksum: Any
                ) -> np.ndarray:
    where = path / name
    if not (where / "zarr.json").is_file():
        raise BrrdfError(f"{where}: missing array {name!r}")
    try:
        array = zarr.open_array(where, mode="r", zarr_format=3)
    except Exception as exc:  # zarr raises many kinds for a damaged array document
        raise BrrdfError(f"{where}: not a readable Zarr array ({one_line(exc)[:200]})") from None
    if array.shape != shape or array.dtype.kind not in kinds:
        raise BrrdfError(f"{where}: expected shape {shape} of kind {kinds!r}, got "
                         f"{array.shape} {array.dtype}")
    if math.prod(shape) * array.dtype.itemsize > 8 * 2 ** 30:
        raise BrrdfError(f"{where}: {array.shape} is too large for a BRRDF table")
    try:
        data = np.asarray(array[...])
    except Exception as exc:  # a truncated or garbled chunk: codec errors of any kind
        raise BrrdfError(f"{where}: damaged chunk ({type(exc).__name__}: "
                         f"{one_line(exc)[:200]})") from None
    if not isinstance(checksum, int) or _crc32(data) != checksum:
        raise BrrdfError(f"{where}: damaged or missing chunks (CRC-32 {_crc32(data):08x}, the "
                         f"store recorded {checksum!r})")
    return data


def read_brrdf(path: str | Path) -> BrrdfTable:
    """Read a ``BRRDF.zarr`` store as a finished `BrrdfTable`.

    The table's metadata holds the store's ``material``, ``provenance`` and ``metadata``
    attributes (the latter's keys merged in).

    Raises
    ------
    BrrdfError
        One line naming the store and the field: missing, not a Zarr v3 group, another format
        or version, a bad grid or bins, a missing, damaged or wrongly shaped array, values that
        are not finite or negative counts.
    """
    path = Path(path)
    attrs = _attributes(path)
    meta_path = path / "zarr.json"
    grid = BispectralGrid.from_dict(attrs.get("grid"), where=f"{meta_path}: attribute 'grid'")
    bins = _bins(attrs, meta_path)
    checksums = attrs.get("checksums")
    if not isinstance(checksums, dict):
        raise BrrdfError(f"{meta_path}: attribute 'checksums' is missing")
    values = _read_array(path, "values", bins + (grid.n_pairs,), "f", checksums.get("values"))
    counts = _read_array(path, "counts", bins, "iu", checksums.get("counts"))
    if not np.all(np.isfinite(values)):
        raise BrrdfError(f"{path / 'values'}: holds values that are not finite")
    if counts.size and counts.min() < 0:
        raise BrrdfError(f"{path / 'counts'}: holds negative counts")
    extra = attrs.get("metadata", {})
    if not isinstance(extra, dict):
        raise BrrdfError(f"{meta_path}: attribute 'metadata' must be a table, got "
                         f"{type(extra).__name__}")
    metadata = {key: attrs[key] for key in TOP_LEVEL_METADATA if attrs.get(key)} | extra
    return BrrdfTable.from_values(grid, values.astype(np.float64), counts.astype(np.int64),
                                  metadata=metadata)


def store_attributes(path: str | Path) -> dict[str, Any]:
    """The checked group attributes of a BRRDF store (format, grid, bins, material, …) without
    reading its arrays."""
    path = Path(path)
    attrs = _attributes(path)
    BispectralGrid.from_dict(attrs.get("grid"), where=f"{path / 'zarr.json'}: attribute 'grid'")
    _bins(attrs, path / "zarr.json")
    return dict(attrs)
