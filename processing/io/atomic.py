"""Atomic file writes: a crash never leaves a half-written file that looks valid.

Write to a temporary name in the target's folder, flush it to disk, then rename it over the
target (``os.replace`` is atomic on one file system). The file gets the permissions any new
file of the user gets (``0666 & ~umask``); every failure — an unwritable folder, a path under
a file, a full disk — is a `WriteError` naming the target, and leaves neither the temporary
nor the folders created for it behind.
"""
from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class WriteError(OSError):
    """A file could not be written: the message is one line naming the file and why."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def _missing_folders(target: Path) -> list[Path]:
    """The folders to create for ``target``, outermost first; `WriteError` if a file is in the
    way."""
    missing, current = [], target.parent
    while not current.exists():          # also False below a file (ENOTDIR)
        missing.append(current)
        if current.parent == current:
            break
        current = current.parent
    if current.exists() and not current.is_dir():
        raise WriteError(f"{target}: cannot write: {current} is a file, not a folder")
    return missing[::-1]


def _make_folders(target: Path) -> list[Path]:
    created: list[Path] = []
    try:
        for folder in _missing_folders(target):
            try:
                folder.mkdir()
            except FileExistsError:      # made by someone else meanwhile: not ours to remove
                if not folder.is_dir():
                    raise
                continue
            created.append(folder)
    except WriteError:
        _remove_folders(created)
        raise
    except OSError as exc:
        _remove_folders(created)
        raise WriteError(f"{target}: cannot create its folder ({_reason(exc)})") from None
    return created


def _remove_folders(created: list[Path]) -> None:
    for folder in reversed(created):
        try:
            folder.rmdir()
        except OSError:                  # not empty (someone else's file): leave it
            break


def _create_temporary(target: Path, folder: Path | None = None) -> tuple[Path, int]:
    """A new empty file beside ``target`` (or in ``folder``) and the mode the target should
    get.

    Created with mode 0666, so the kernel applies the umask (and a default ACL): that mode is
    what any file the user saves gets. Until the rename the owner can also write it.
    """
    folder = target.parent if folder is None else folder
    for _ in range(100):
        temporary = folder / f".{target.stem}.{secrets.token_hex(4)}{target.suffix}"
        try:
            handle = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC,
                             0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise WriteError(f"{target}: cannot write in {folder} "
                             f"({_reason(exc)})") from None
        try:
            mode = os.fstat(handle).st_mode & 0o7777
            os.fchmod(handle, mode | 0o600)
        finally:
            os.close(handle)
        return temporary, mode
    raise WriteError(f"{target}: cannot find a free temporary name in {folder}")


def check_writable(path: str | os.PathLike) -> None:
    """Raise `WriteError` unless a file can be written at ``path``; creates nothing.

    For commands that compute for a while before they write: refuse an unwritable ``--out``
    (under ``/proc``, below a file, in a read-only folder, a folder itself) first.
    """
    target = Path(path)
    if target.is_dir():
        raise WriteError(f"{target}: is a folder, not a file name")
    missing = _missing_folders(target)
    temporary, _ = _create_temporary(target, missing[0].parent if missing else target.parent)
    temporary.unlink()


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block succeeds it replaces ``path``.

    For writers that want a file name (VTK, numpy, tifffile). The temporary keeps the target's
    suffix, so writers that choose a format by extension still do. On error it is removed, and
    so are the folders made for it; an `OSError` of the block becomes a `WriteError` naming
    ``path``.
    """
    target = Path(path)
    if target.is_dir():
        raise WriteError(f"{target}: is a folder, not a file name")
    created = _make_folders(target)
    try:
        temporary, mode = _create_temporary(target)
    except BaseException:
        _remove_folders(created)
        raise
    try:
        yield temporary
        with open(temporary, "rb+") as stream:
            os.fsync(stream.fileno())
        os.chmod(temporary, mode)
        os.replace(temporary, target)
    except BaseException as exc:
        temporary.unlink(missing_ok=True)
        _remove_folders(created)
        if isinstance(exc, OSError) and not isinstance(exc, WriteError):
            raise WriteError(f"{target}: cannot write ({_reason(exc)})") from None
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_path(path) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return Path(path)
