"""The metadata of a Zarr v3 group folder (sessions, BRRDF stores), read with errors that name
the file and what the folder is not."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from processing.io.files import one_line


def read_group_attributes(path: Path, error: type[Exception], *, kinds: str, kind: str
                          ) -> tuple[Path, Any]:
    """The ``zarr.json`` of the group folder ``path`` and its ``attributes`` (not checked).

    Parameters
    ----------
    error
        The exception raised, naming the file: no ``zarr.json`` (a Zarr v2 group says so),
        not JSON, or not a Zarr v3 group.
    kinds, kind
        What the folder should be, for the messages: ``"sessions"``, ``"a session folder"``.
    """
    meta_path = path / "zarr.json"
    if not meta_path.is_file():
        if (path / ".zgroup").is_file():
            raise error(f"{path}: a Zarr v2 group; {kinds} are Zarr v3 (zarr.json)")
        raise error(f"{meta_path}: missing — {path} is not {kind}")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise error(f"{meta_path}: not readable JSON ({one_line(exc)})") from None
    if (not isinstance(meta, dict) or meta.get("zarr_format") != 3
            or meta.get("node_type") != "group"):
        raise error(f"{meta_path}: expected a Zarr v3 group (zarr_format 3, node_type group)")
    return meta_path, meta.get("attributes")
