"""Crash-safe acquisition sessions: a Zarr v3 group of frames plus an append-only step log.

A session is a folder::

    SESSION/
      zarr.json          group metadata; attributes: session_format, software, software_version,
                         created, profile, settings, plan (written atomically)
      frames/            array (capacity, V, U) of the camera dtype, chunks (1, V, U): one frame
                         per chunk file frames/c/<t>/0/0; capacity preallocated, trimmed at the end
      steps.jsonl        one JSON line per finished step, in order; a capture's line (with its
                         frame index, metadata and crc32) is written only after its chunk is
                         on disk; the last line {"kind": "end", ...} marks a complete session
      .lock              held (flock) by the one process writing the session

Each capture line also records the size and CRC-32 of the frame's stored chunk, so a missing or
damaged chunk is found cheaply when a session is opened (`SessionReader.missing_frames`,
`SessionReader.check_chunks`), and every frame read is checked against the pixel CRC-32
(`FrameMissing`, `FrameDamaged` name the frame).

Frames are counted from the log, never from the array: a chunk whose log line is missing is the
frame that was in flight when the process died and is written again on resume. Zarr's
`LocalStore` writes every chunk and metadata document to a temporary file and renames it into
place (zarr >= 3.1.3), so a killed process never leaves a half-written chunk or zarr.json.
Everything survives a killed process; after a power loss only what `SessionWriter.flush` synced.
"""
from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import queue
import threading
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from processing.io.zarr_group import read_group_attributes
from processing.version import SOFTWARE, software_version

try:  # advisory lock so two processes never write one session; released when a process dies
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger(__name__)

SESSION_FORMAT = 1
LOG_NAME = "steps.jsonl"
LOCK_NAME = ".lock"
FRAMES_NAME = "frames"
#: How frame chunks are compressed: Zstandard at level 1, not zarr's default level 3 — a
#: 640×480 rig frame encodes in 1.6 ms instead of 3.6 ms (1280×960: 6.6 against 11.8 ms, a
#: fifth of a core less at 30 frames/s) for 3 % more bytes (2.02 : 1 against 2.09 : 1); reading
#: costs the same. The codec is in each array's metadata, so sessions written either way open.
FRAME_COMPRESSORS = (zarr.codecs.ZstdCodec(level=1),)
END_KIND = "end"
CAPTURE_KIND = "capture"
REQUIRED_ATTRIBUTES: dict[str, type] = {"software_version": str, "created": str,
                                        "profile": dict, "settings": dict, "plan": dict}


class SessionError(Exception):
    """A folder is not a usable session; the message names the file and the field."""


class SessionWriteError(Exception):
    """Writing a session failed (raised in the caller at its next call to the writer)."""


class FrameError(SessionError):
    """A logged frame cannot be read as it was recorded; ``frame`` is its index."""

    def __init__(self, message: str, frame: int):
        super().__init__(message)
        self.frame = frame

    def __reduce__(self):            # crosses process boundaries (dask workers) intact
        return (type(self), (str(self), self.frame))


class FrameMissing(FrameError):
    """The log records the frame but the store has no chunk for it (deleted, lost block)."""


class FrameDamaged(FrameError):
    """The frame's chunk does not decode, or decodes to other pixels than the log's CRC-32."""


def frame_crc32(image: np.ndarray) -> int:
    """CRC-32 of the frame's pixels as little-endian, C-ordered bytes (as stored)."""
    little = np.ascontiguousarray(image, dtype=image.dtype.newbyteorder("<"))
    return zlib.crc32(little.data.cast("B")) & 0xFFFFFFFF


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} {value!r} is not JSON-serialisable")


def _json_line(record: Mapping[str, Any]) -> bytes:
    try:
        text = json.dumps(record, separators=(",", ":"), default=_json_default)
    except (TypeError, ValueError) as exc:
        raise SessionWriteError(f"log record for step {record.get('step')} is not JSON: {exc}")
    return (text + "\n").encode("utf-8")


def _json_value(value: Mapping[str, Any], what: str) -> dict[str, Any]:
    try:
        return json.loads(json.dumps(dict(value), default=_json_default))
    except (TypeError, ValueError) as exc:
        raise SessionWriteError(f"{what} must be JSON-serialisable: {exc}") from None


def _now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


# --- reading ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StepLog:
    """The complete lines of a step log (a torn last line is left out)."""

    records: list[dict[str, Any]]
    valid_bytes: int          # length of the file up to the end of the last complete line
    truncated_tail: bool      # whether a torn last line was ignored


def _require(record: dict, key: str, kind: type, where: str) -> Any:
    value = record.get(key)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise SessionError(f"{where}: field {key!r} must be {kind.__name__}, got {value!r}")
    return value


def _check_log_record(record: Any, where: str, next_step: int, next_frame: int) -> None:
    if not isinstance(record, dict):
        raise SessionError(f"{where}: expected a JSON object, got {type(record).__name__}")
    kind = _require(record, "kind", str, where)
    if kind == END_KIND:
        steps = _require(record, "steps", int, where)
        if steps != next_step:
            raise SessionError(f"{where}: field 'steps' is {steps} but {next_step} steps "
                               "are logged")
        return
    step = _require(record, "step", int, where)
    if step != next_step:
        raise SessionError(f"{where}: field 'step' is {step}; expected {next_step} (steps are "
                           "logged in order, without gaps)")
    if kind == CAPTURE_KIND:
        frame = _require(record, "frame", int, where)
        if frame != next_frame:
            raise SessionError(f"{where}: field 'frame' is {frame}; expected {next_frame}")
        _require(record, "crc32", int, where)
        _require(record, "metadata", dict, where)


def read_step_log(path: str | Path) -> StepLog:
    """Read and validate ``steps.jsonl``; `SessionError` names the file, line and field."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise SessionError(f"{path}: step log missing — not a session folder") from None
    *lines, tail = data.split(b"\n")
    records: list[dict[str, Any]] = []
    next_step = next_frame = 0
    for number, raw in enumerate(lines, start=1):
        where = f"{path} line {number}"
        if records and records[-1].get("kind") == END_KIND:
            raise SessionError(f"{where}: a line follows the final 'end' line")
        try:
            record = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SessionError(f"{where}: not valid JSON ({exc})") from None
        _check_log_record(record, where, next_step, next_frame)
        if record["kind"] != END_KIND:
            next_step += 1
            next_frame += record["kind"] == CAPTURE_KIND
        records.append(record)
    if tail:
        log.warning("%s: ignoring a torn last line of %d bytes", path, len(tail))
    return StepLog(records, len(data) - len(tail), bool(tail))


def _read_group_attributes(path: Path) -> dict[str, Any]:
    meta_path, attrs = read_group_attributes(path, SessionError, kinds="sessions",
                                             kind="a session folder")
    if not isinstance(attrs, dict) or attrs.get("software") != SOFTWARE:
        raise SessionError(f"{meta_path}: attribute 'software' is not {SOFTWARE!r} — "
                           "not a Light Transport Studio session")
    if attrs.get("session_format") != SESSION_FORMAT:
        raise SessionError(f"{meta_path}: attribute 'session_format' is "
                           f"{attrs.get('session_format')!r}; this version reads {SESSION_FORMAT}")
    for key, kind in REQUIRED_ATTRIBUTES.items():
        if not isinstance(attrs.get(key), kind):
            raise SessionError(f"{meta_path}: attribute {key!r} must be a {kind.__name__}, "
                               f"got {attrs.get(key)!r}")
    return attrs


@dataclass(frozen=True)
class FrameCheck:
    """Result of a check of a session's frames: how many were checked, which are bad."""

    checked: int
    corrupt: list[int] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.corrupt and not self.missing

    @property
    def bad(self) -> list[int]:
        return sorted(set(self.corrupt) | set(self.missing))

    def describe(self) -> str:
        parts = []
        if self.missing:
            parts.append(f"missing frame(s) {_index_list(self.missing)}")
        if self.corrupt:
            parts.append(f"damaged frame(s) {_index_list(self.corrupt)}")
        return "; ".join(parts) or f"all {self.checked} frames intact"


def _index_list(indices: list[int], limit: int = 12) -> str:
    shown = ", ".join(str(i) for i in indices[:limit])
    return shown + (f" … ({len(indices)} in all)" if len(indices) > limit else "")


_ZERO_CRC: dict[tuple[tuple[int, ...], str], int] = {}


def _zero_frame_crc(shape: tuple[int, ...], dtype: np.dtype) -> int:
    """CRC-32 of an all-zero frame (zarr stores no chunk for a frame of the fill value)."""
    key = (tuple(shape), np.dtype(dtype).str)
    if key not in _ZERO_CRC:
        _ZERO_CRC[key] = frame_crc32(np.zeros(shape, dtype))
    return _ZERO_CRC[key]


def record_has_chunk(record: Mapping[str, Any]) -> bool:
    """Whether a capture line says its frame has a chunk file (an all-zero frame has none)."""
    chunk = record.get("chunk")
    return bool(chunk.get("bytes")) if chunk else True


def _file_crc32(path: Path) -> tuple[int, int]:
    """(size, CRC-32) of a file's bytes; (0, 0) if it does not exist."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return 0, 0
    return len(data), zlib.crc32(data) & 0xFFFFFFFF


class SessionReader:
    """A validated view of a session folder (use `open_session`).

    Every frame read is checked against its log line: a frame without a chunk raises
    `FrameMissing`, one that does not decode or has other pixels than its CRC-32 raises
    `FrameDamaged` — both name the frame. ``missing_frames`` is found when the session is
    opened (a stat per frame).
    """

    def __init__(self, path: Path, attributes: dict[str, Any], step_log: StepLog,
                 frames: zarr.Array | None):
        self.path = path
        self.attributes = attributes
        self.step_log = step_log
        self._frames = frames
        self._frame_records = [r for r in step_log.records if r["kind"] == CAPTURE_KIND]
        self._crc = [int(r["crc32"]) for r in self._frame_records]
        self._missing: set[int] = set(self._find_missing())

    @property
    def missing_frames(self) -> list[int]:
        """Logged frames whose chunk is not in the store (found when the session was opened)."""
        return sorted(self._missing)

    @property
    def records(self) -> list[dict[str, Any]]:
        return self.step_log.records

    @property
    def frame_records(self) -> list[dict[str, Any]]:
        return self._frame_records

    @property
    def frames_written(self) -> int:
        return len(self._frame_records)

    @property
    def steps_done(self) -> int:
        return sum(1 for r in self.records if r["kind"] != END_KIND)

    @property
    def complete(self) -> bool:
        return bool(self.records) and self.records[-1]["kind"] == END_KIND

    @property
    def plan(self) -> dict[str, Any]:
        return self.attributes["plan"]

    @property
    def profile(self) -> dict[str, Any]:
        return self.attributes["profile"]

    @property
    def settings(self) -> dict[str, Any]:
        return self.attributes["settings"]

    @property
    def frame_shape(self) -> tuple[int, ...] | None:
        return tuple(self._frames.shape[1:]) if self._frames is not None else None

    @property
    def dtype(self) -> np.dtype | None:
        return np.dtype(self._frames.dtype) if self._frames is not None else None

    # chunks on disk ---------------------------------------------------------------------------
    def chunk_path(self, index: int) -> Path:
        """The file that holds frame ``index`` in the Zarr store."""
        key = self._frames.metadata.chunk_key_encoding.encode_chunk_key(
            (int(index),) + (0,) * (self._frames.ndim - 1))
        return self.path / FRAMES_NAME / key

    def _find_missing(self) -> list[int]:
        if self._frames is None or not self._frame_records:
            return []
        zero = _zero_frame_crc(self._frames.shape[1:], self._frames.dtype)
        missing = []
        for index, record in enumerate(self._frame_records):
            chunk = record.get("chunk") or {}
            expected = chunk.get("bytes", 0 if record["crc32"] == zero else None)
            if expected != 0 and not self.chunk_path(index).is_file():
                missing.append(index)
        return missing

    def check_chunks(self) -> FrameCheck:
        """Missing and damaged chunks by their files alone (size and CRC-32 of the stored bytes,
        recorded when each frame was written; no decompression)."""
        damaged = []
        for index, record in enumerate(self._frame_records):
            chunk = record.get("chunk")
            if not chunk or index in self._missing:
                continue
            if _file_crc32(self.chunk_path(index)) != (chunk.get("bytes"), chunk.get("crc32")):
                damaged.append(index)
        return FrameCheck(self.frames_written, damaged, list(self.missing_frames))

    # frames -----------------------------------------------------------------------------------
    def _check_index(self, index: int) -> int:
        index = int(index)
        if not 0 <= index < self.frames_written:
            raise IndexError(f"frame {index} is not in {self.path} "
                             f"({self.frames_written} frames logged)")
        return index

    def _missing_error(self, index: int) -> FrameMissing:
        return FrameMissing(f"{self.path}: frame {index} is missing from the store "
                            f"({self.chunk_path(index).relative_to(self.path)} is gone); the "
                            "log records it", index)

    def _checked(self, index: int, image: np.ndarray) -> np.ndarray:
        if frame_crc32(image) != self._crc[index]:
            if not self.chunk_path(index).is_file() and record_has_chunk(
                    self._frame_records[index]):
                self._missing.add(index)
                raise self._missing_error(index)
            raise FrameDamaged(f"{self.path}: frame {index} is damaged (its pixels do not match "
                               "the CRC-32 logged when it was recorded)", index)
        return image

    def read_frame(self, index: int) -> np.ndarray:
        """Logged frame ``index`` (0 … frames_written − 1), checked against its CRC-32.

        Raises
        ------
        FrameMissing, FrameDamaged
            The frame's chunk is gone, does not decode, or holds other pixels.
        """
        index = self._check_index(index)
        if index in self._missing:
            raise self._missing_error(index)
        try:
            image = np.asarray(self._frames[index])
        except Exception as exc:  # any codec error of a damaged chunk
            raise FrameDamaged(f"{self.path}: frame {index} is damaged (its chunk does not "
                               f"decode: {type(exc).__name__})", index) from None
        return self._checked(index, image)

    def read_frames(self, start: int, stop: int) -> np.ndarray:
        """Frames ``start`` … ``stop`` − 1 as one (n, v, u) array, each checked (one read)."""
        if self._frames is None:
            raise SessionError(f"{self.path}: no frames recorded yet")
        start, stop = max(0, int(start)), min(int(stop), self.frames_written)
        if stop <= start:
            return np.empty((0, *self._frames.shape[1:]), self._frames.dtype)
        bad = [i for i in sorted(self._missing) if start <= i < stop]
        if bad:
            raise self._missing_error(bad[0])
        try:
            block = np.asarray(self._frames[start:stop])
        except Exception:  # find which frame's chunk does not decode
            return np.stack([self.read_frame(i) for i in range(start, stop)])
        for offset in range(stop - start):
            self._checked(start + offset, block[offset])
        return block

    def bad_frames(self) -> list[int]:
        """Missing and damaged frames: by their chunk files (cheap) where the log recorded
        them, by reading the frame back for older sessions whose log did not."""
        check = self.check_chunks()
        bad = set(check.bad)
        for index, record in enumerate(self._frame_records):
            if "chunk" in record or index in bad:
                continue
            try:
                self.read_frame(index)
            except FrameError:
                bad.add(index)
        return sorted(bad)

    def frame_source(self) -> SessionFrames:
        """The logged frames as a frame source for out-of-core work (checked reads, picklable:
        dask workers reopen the session)."""
        return SessionFrames(self)

    def stack(self) -> np.ndarray:
        """All logged frames as one (t, v, u) array (each checked)."""
        return self.read_frames(0, self.frames_written)

    def verify(self) -> FrameCheck:
        """Read every logged frame back and compare it with the CRC-32 of its log line."""
        corrupt = []
        for index in range(self.frames_written):
            if index in self._missing:
                continue
            try:
                self.read_frame(index)
            except FrameMissing:
                pass                                    # read_frame added it to the missing
            except FrameDamaged as exc:
                log.warning("%s", exc)
                corrupt.append(index)
        return FrameCheck(self.frames_written, corrupt, sorted(self.missing_frames))


class SessionFrames:
    """A session's logged frames as an array-like: ``shape``, ``dtype``, ``[i]`` and ``[a:b]``
    read through `SessionReader.read_frame` / `read_frames`, so every frame is checked."""

    def __init__(self, reader: SessionReader):
        if reader.frame_shape is None:
            raise SessionError(f"{reader.path}: no frames recorded yet")
        self._reader: SessionReader | None = reader
        self.path = reader.path
        self.shape = (reader.frames_written, *reader.frame_shape)
        self.dtype = reader.dtype
        self.ndim = len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    @property
    def reader(self) -> SessionReader:
        if self._reader is None:
            self._reader = open_session(self.path)
        return self._reader

    def __getitem__(self, item):
        if isinstance(item, slice):
            start, stop, step = item.indices(self.shape[0])
            if step != 1:
                return np.stack([self.reader.read_frame(i) for i in range(start, stop, step)])
            return self.reader.read_frames(start, stop)
        if isinstance(item, (int, np.integer)):
            return self.reader.read_frame(int(item))
        raise TypeError("session frames support an index or a slice")

    def __getstate__(self):
        return {"path": self.path, "shape": self.shape, "dtype": self.dtype}

    def __setstate__(self, state) -> None:
        self.__dict__.update(state, _reader=None, ndim=len(state["shape"]))


def open_session(path: str | Path) -> SessionReader:
    """Open and validate a session folder for reading.

    Raises
    ------
    SessionError
        The folder is missing, not a session, of another format version, or its log is bad.
    """
    path = Path(path)
    if not path.is_dir():
        raise SessionError(f"{path}: no such session folder")
    attributes = _read_group_attributes(path)
    step_log = read_step_log(path / LOG_NAME)
    frames = _open_frames(path, mode="r")
    count = sum(1 for r in step_log.records if r["kind"] == CAPTURE_KIND)
    if count and (frames is None or frames.shape[0] < count):
        raise SessionError(f"{path / FRAMES_NAME / 'zarr.json'}: array holds "
                           f"{0 if frames is None else frames.shape[0]} frames but the log "
                           f"records {count}")
    return SessionReader(path, attributes, step_log, frames)


def _open_frames(path: Path, mode: str) -> zarr.Array | None:
    if not (path / FRAMES_NAME / "zarr.json").is_file():
        return None
    try:
        frames = zarr.open_array(path / FRAMES_NAME, mode=mode, zarr_format=3)
    except Exception as exc:  # zarr raises many kinds for a damaged array document
        raise SessionError(f"{path / FRAMES_NAME / 'zarr.json'}: not a readable Zarr array "
                           f"({exc})") from None
    if frames.ndim < 3 or frames.chunks != (1, *frames.shape[1:]):
        raise SessionError(f"{path / FRAMES_NAME / 'zarr.json'}: expected shape (t, v, u …) with "
                           f"one frame per chunk, got shape {frames.shape} chunks {frames.chunks}")
    return frames


# --- writing ------------------------------------------------------------------------------------

class _Flush:
    def __init__(self) -> None:
        self.done = threading.Event()


_STOP = object()


class SessionWriter:
    """The one writer of a session: frames and log lines, in order, on one thread.

    Calls put work on a bounded queue and return; when the queue is full they block until the
    writer thread catches up, so nothing is ever dropped. An error on the writer thread is
    raised as `SessionWriteError` by the next call. Create with `create` or `reopen`.
    """

    def __init__(self, path: Path, *, lock_fd: int | None, log_fd: int,
                 frames: zarr.Array | None, next_frame: int, capacity: int, queue_size: int,
                 plan_record: Mapping[str, Any] | None = None):
        self.path = path
        self._plan_record = dict(plan_record or {})
        self._lock_fd = lock_fd
        self._log_fd = log_fd
        self._frames = frames
        self._next_frame = next_frame
        self._capacity = max(1, capacity)
        self._format = ((tuple(frames.shape[1:]), np.dtype(frames.dtype))
                        if frames is not None else None)
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._error: BaseException | None = None
        self._error_reported = False
        self._closed = self._finished = False
        self._thread = threading.Thread(target=self._work, name=f"session-writer {path.name}",
                                        daemon=True)
        self._thread.start()

    # construction

    @classmethod
    def create(cls, path: str | Path, *, profile: Mapping[str, Any], plan: Mapping[str, Any],
               settings: Mapping[str, Any] | None = None, capacity: int = 1,
               queue_size: int = 32) -> SessionWriter:
        """Start a new session folder (which must not exist, or be empty).

        ``capacity`` is the number of frames to preallocate (the plan's dry-run capture count).
        """
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise SessionError(f"{path}: already exists and is not an empty folder")
        attributes = {"session_format": SESSION_FORMAT, "software": SOFTWARE,
                      "software_version": software_version(), "created": _now_iso(),
                      "profile": _json_value(profile, "profile"),
                      "settings": _json_value(settings or {}, "settings"),
                      "plan": _json_value(plan, "plan")}
        path.mkdir(parents=True, exist_ok=True)
        lock_fd = _lock(path)
        # The log exists before the group document: a folder that looks like a session has one.
        (path / LOG_NAME).touch(exist_ok=False)
        zarr.open_group(path, mode="a", zarr_format=3, attributes=attributes)
        log_fd = os.open(path / LOG_NAME, os.O_WRONLY | os.O_APPEND)
        return cls(path, lock_fd=lock_fd, log_fd=log_fd, frames=None, next_frame=0,
                   capacity=capacity, queue_size=queue_size, plan_record=attributes["plan"])

    @classmethod
    def reopen(cls, path: str | Path, *, capacity: int | None = None,
               queue_size: int = 32) -> SessionWriter:
        """Continue writing an unfinished session: new frames and lines follow the logged ones.

        A torn last log line is cut off and temporary files of a killed write are removed.
        """
        path = Path(path)
        reader = open_session(path)
        if reader.complete:
            raise SessionError(f"{path / LOG_NAME}: session is already complete")
        lock_fd = _lock(path)
        try:
            os.truncate(path / LOG_NAME, reader.step_log.valid_bytes)
            for stale in path.rglob("*.partial"):
                stale.unlink()
            log_fd = os.open(path / LOG_NAME, os.O_WRONLY | os.O_APPEND)
            frames = _open_frames(path, mode="r+")
        except BaseException:
            _unlock(lock_fd)
            raise
        return cls(path, lock_fd=lock_fd, log_fd=log_fd, frames=frames,
                   next_frame=reader.frames_written,
                   capacity=capacity or (frames.shape[0] if frames is not None else 1),
                   queue_size=queue_size, plan_record=reader.plan)

    # calls from the producer

    @property
    def frames_written(self) -> int:
        """Frames handed to the writer so far (including those of earlier runs)."""
        return self._next_frame

    def append_frame(self, image: np.ndarray, *, step_index: int,
                     metadata: Mapping[str, Any]) -> int:
        """Queue a frame and its capture-step log line; return its frame index.

        The image is copied, so the camera may reuse its buffer at once. Blocks while the
        queue is full.
        """
        self._check_open()
        image = np.array(image, order="C", copy=True)
        self._check_format(image)
        index = self._next_frame
        record = {"step": step_index, "kind": CAPTURE_KIND, "frame": index,
                  "crc32": frame_crc32(image), "metadata": dict(metadata),
                  "time_s": _wall_time()}
        _json_line(record)            # refuse a metadata that is not JSON here, in the caller
        self._queue.put((self._write_frame, (index, image, record)))
        self._next_frame += 1
        return index

    def log_step(self, step_index: int, kind: str, params: Mapping[str, Any] | None = None,
                 result: Mapping[str, Any] | None = None) -> None:
        """Queue the log line of a finished step that stored no frame.

        ``result`` is what the device reported (a move's final angle …): a resumed plan gets it
        back from the log.
        """
        self._check_open()
        if kind in (CAPTURE_KIND, END_KIND):
            raise ValueError(f"kind {kind!r} is written by append_frame/finish, not log_step")
        record = {"step": step_index, "kind": kind, "params": dict(params or {})}
        if result is not None:
            record["result"] = dict(result)
        record["time_s"] = _wall_time()
        self._queue.put((self._write_line, (_json_line(record),)))

    def record_decision(self, name: str, value: Any) -> None:
        """Store a plan's decision in the session's plan record (attribute ``plan[name]``)."""
        self._check_open()
        self._plan_record = {**self._plan_record, name: value}
        self._queue.put((self._write_attributes,
                         (_json_value({"plan": self._plan_record}, "plan decision"),)))

    def update_attributes(self, attributes: Mapping[str, Any]) -> None:
        """Queue an atomic update of the session's group attributes (e.g. ground truth)."""
        self._check_open()
        self._queue.put((self._write_attributes, (_json_value(attributes, "attributes"),)))

    def finish(self, steps: int) -> None:
        """Queue the end: trim the frame array to the frames written, then the final 'end' line."""
        self._check_open()
        line = _json_line({"kind": END_KIND, "steps": steps, "frames": self._next_frame,
                           "time_s": _wall_time()})
        self._queue.put((self._write_end, (self._next_frame, line)))
        self._finished = True

    def flush(self) -> None:
        """Wait until everything queued so far is written and the log is synced to disk."""
        self._raise_pending()
        if self._closed:
            return
        marker = _Flush()
        self._queue.put(marker)
        marker.done.wait()
        self._raise_pending()

    def close(self) -> None:
        """Write what is queued, stop the writer thread and release the session."""
        if not self._closed:
            self._closed = True
            self._queue.put(_STOP)
            self._thread.join()
            os.close(self._log_fd)
            _unlock(self._lock_fd)
        if not self._error_reported:
            self._raise_pending()

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def _check_open(self) -> None:
        self._raise_pending()
        if self._closed or self._finished:
            state = "closed" if self._closed else "finished"
            raise SessionWriteError(f"{self.path}: the writer is {state}")

    def _raise_pending(self) -> None:
        if self._error is not None:
            self._error_reported = True
            raise SessionWriteError(f"writing session {self.path} failed: "
                                    f"{type(self._error).__name__}: {self._error}") from self._error

    def _check_format(self, image: np.ndarray) -> None:
        if image.ndim not in (2, 3) or image.dtype.hasobject:
            raise SessionWriteError(f"frame must be a 2-D (or 3-D colour) numeric array, "
                                    f"got shape {image.shape} dtype {image.dtype}")
        if self._format is None:
            self._format = (image.shape, image.dtype)
        elif (image.shape, image.dtype) != self._format:
            raise SessionWriteError(f"frame of shape {image.shape} {image.dtype} does not match "
                                    f"the session's {self._format[0]} {self._format[1]}")

    # the writer thread

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if isinstance(item, _Flush):
                self._sync(item)
                continue
            if self._error is not None:
                continue  # keep draining so a blocked producer wakes up and sees the error
            function, args = item
            try:
                function(*args)
            except BaseException as exc:  # reported to the producer at its next call
                log.error("session writer for %s failed: %s", self.path, exc)
                self._error = exc

    def _sync(self, marker: _Flush) -> None:
        try:
            if self._error is None:
                os.fsync(self._log_fd)
        except OSError as exc:
            self._error = exc
        finally:
            marker.done.set()

    def _write_frame(self, index: int, image: np.ndarray, record: dict[str, Any]) -> None:
        if self._frames is None:
            self._frames = self._create_frames(image)
        if index >= self._frames.shape[0]:
            grown = max(index + 1, 2 * self._frames.shape[0])
            log.info("%s: growing frame capacity to %d", self.path, grown)
            self._frames.resize((grown, *self._frames.shape[1:]))
        self._frames[index] = image  # returns once the chunk file is renamed into place
        key = self._frames.metadata.chunk_key_encoding.encode_chunk_key(
            (index,) + (0,) * (image.ndim))
        size, crc = _file_crc32(self.path / FRAMES_NAME / key)   # read back from the page cache
        record["chunk"] = {"bytes": size, "crc32": crc}
        self._write_line(_json_line(record))

    def _create_frames(self, image: np.ndarray) -> zarr.Array:
        group = zarr.open_group(self.path, mode="r+", zarr_format=3)
        names = ("t", "v", "u", "c")[: image.ndim + 1]
        return group.create_array(FRAMES_NAME, shape=(self._capacity, *image.shape),
                                  chunks=(1, *image.shape), dtype=image.dtype, fill_value=0,
                                  compressors=FRAME_COMPRESSORS, dimension_names=names)

    def _write_line(self, line: bytes) -> None:
        view = memoryview(line)
        while view:
            view = view[os.write(self._log_fd, view):]

    def _write_attributes(self, attributes: dict[str, Any]) -> None:
        zarr.open_group(self.path, mode="r+", zarr_format=3).attrs.update(attributes)

    def _write_end(self, frames: int, line: bytes) -> None:
        if self._frames is not None and frames and self._frames.shape[0] != frames:
            self._frames.resize((frames, *self._frames.shape[1:]))
        self._write_line(line)
        os.fsync(self._log_fd)


def _wall_time() -> float:
    return round(_dt.datetime.now(_dt.timezone.utc).timestamp(), 6)


def _lock(path: Path) -> int | None:
    if fcntl is None:  # pragma: no cover - Windows
        return None
    fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise SessionError(f"{path}: another process is writing this session") from None
    return fd


def _unlock(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)  # closing the descriptor releases the flock
