"""Image sequences from other benches made into sessions (``ltstudio session import``).

Inputs are image files, or one folder of them: 8/16-bit TIFF (tifffile), PNG and JPEG (OpenCV,
``IMREAD_UNCHANGED``), and the camera RAW formats LibRaw reads (`processing.io.raw_images`:
half-size, linear, black-subtracted raw counts — not a demosaiced, white-balanced, gamma-coded
picture, because detection needs intensities proportional to light). Colour images give one
channel (``gray``: the luminance 0.299 R + 0.587 G + 0.114 B, rounded; ``r``, ``g``, ``b``: that
channel unchanged; OpenCV's BGR order is taken care of). Lossless inputs are stored bit-exactly:
a 16-bit TIFF becomes ``uint16`` frames equal to the files, an 8-bit PNG ``uint8`` frames.

Frames are in natural name order (``img2`` before ``img10``), or in the order of a *sidecar*
CSV: a header row, then one row per image with the columns ``file`` (the image's name, relative
to the input folder — or to the CSV's folder when files are given) and optionally ``sheet``
(sheet index, an integer ≥ 0), ``angle_deg`` (turntable angle) and ``exposure_s``. What the
sidecar does not give comes from ``sheets`` (frames per sweep: frame i is sheet i mod N of
sweep i // N) or ``angles_deg`` (one sweep per angle, the frames split evenly); with neither,
all frames are one sweep at 0°. With ``sheets`` alone the K sweeps are taken to be spread
evenly over a turn (k · 360° / K), and the session's plan says so. RAW files give their EXIF
exposure when the sidecar gives none.

Everything is checked before a byte is written — each file readable as an image, all of one
size and dtype, nothing else in the folder, the sidecar's rows, names and values — and each
problem is one `ImageImportError` naming the file and why. The session is then written by the
ordinary `SessionWriter` into a hidden folder beside ``out`` and renamed to ``out`` when it is
complete (with its final log line), so a failed import never leaves a session that looks
valid, and an existing ``out`` is refused.
"""
from __future__ import annotations

import csv
import math
import os
import re
import secrets
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.io.raw_images import RAW_EXTENSIONS, decode_raw_half_size, libraw_reason
from processing.io.session import SessionError, SessionWriteError, SessionWriter

TIFF_EXTENSIONS = (".tif", ".tiff")
OPENCV_EXTENSIONS = (".png", ".jpg", ".jpeg")
IMAGE_EXTENSIONS = TIFF_EXTENSIONS + OPENCV_EXTENSIONS + RAW_EXTENSIONS
CHANNELS = ("gray", "r", "g", "b")
SIDECAR_COLUMNS = ("file", "sheet", "angle_deg", "exposure_s")
DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16))
PLAN_NAME = "import"
#: Decoded frames are kept between the check and the write up to this many bytes; above, the
#: files are decoded again for the write (and checked again).
KEEP_BYTES = 256 * 2 ** 20


class ImageImportError(ValueError):
    """An input that cannot become a session: one line naming the file and why."""


@dataclass(frozen=True)
class ImportFrame:
    """One image of the sequence and where it goes in the session."""

    path: Path
    sheet: int
    angle_deg: float
    exposure_s: float | None = None


@dataclass
class ImportPlan:
    """A checked sequence: frames in session order, their size and dtype, and the source."""

    frames: list[ImportFrame]
    shape: tuple[int, int]
    dtype: np.dtype
    source: str
    channel: str
    sidecar: Path | None = None
    angles_assumed: bool = False
    images: list[np.ndarray] | None = field(default=None, repr=False)

    @property
    def angles_deg(self) -> list[float]:
        """The sweeps' turntable angles, in the order they first occur."""
        return list(dict.fromkeys(f.angle_deg for f in self.frames))

    @property
    def sheet_count(self) -> int:
        return max(f.sheet for f in self.frames) + 1


@dataclass(frozen=True)
class ImportResult:
    """What `import_images` wrote."""

    session: Path
    frames: int
    shape: tuple[int, int]
    dtype: str
    sweeps: int
    sheet_count: int
    angles_deg: list[float]
    source: str
    seconds: float


# --- reading one image ---------------------------------------------------------------------------

def natural_key(name: str) -> list:
    """Sort key: digit runs compare as numbers (``img2`` < ``img10``), text case-folded."""
    return [(0, int(part), part) if part.isdigit() else (1, part.casefold(), part)
            for part in re.split(r"(\d+)", name) if part]


def _select_channel(image: np.ndarray, channel: str, path: Path, rgb_order: bool) -> np.ndarray:
    """One plane of an image: gray stays, colour gives ``channel`` (luminance for "gray")."""
    if image.ndim == 2:
        if channel != "gray":
            raise ImageImportError(f"{path}: a grayscale image has no channel {channel!r}; "
                                   "use --channel gray")
        return image
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ImageImportError(f"{path}: an image of shape {image.shape} is neither grayscale "
                               "nor RGB(A)")
    red, green, blue = (0, 1, 2) if rgb_order else (2, 1, 0)
    if channel == "gray":
        import cv2

        code = cv2.COLOR_RGB2GRAY if rgb_order else cv2.COLOR_BGR2GRAY
        return cv2.cvtColor(np.ascontiguousarray(image[..., :3]), code)
    index = {"r": red, "g": green, "b": blue}[channel]
    return np.ascontiguousarray(image[..., index])


def _read_tiff(path: Path) -> np.ndarray:
    import tifffile

    try:
        with tifffile.TiffFile(path) as tiff:
            if len(tiff.pages) == 0:
                raise ImageImportError(f"{path}: not a readable TIFF (no image in the file)")
            if len(tiff.pages) != 1:
                raise ImageImportError(f"{path}: holds {len(tiff.pages)} pages; import takes "
                                       "one image per file")
            page = tiff.pages[0]
            image = page.asarray()
            if image.ndim == 3 and page.planarconfig == tifffile.PLANARCONFIG.SEPARATE:
                image = np.moveaxis(image, 0, -1)
    except ImageImportError:
        raise
    except Exception as exc:  # tifffile raises many kinds for a damaged or foreign file
        raise ImageImportError(f"{path}: not a readable TIFF ({type(exc).__name__}: "
                               f"{exc})") from None
    return image


def read_image(path: str | Path, channel: str = "gray") -> tuple[np.ndarray, dict[str, Any]]:
    """One image file as a 2-D ``uint8``/``uint16`` frame and what the file says about it.

    Returns
    -------
    image, info
        ``info`` holds ``exposure_s`` for RAW files with an EXIF exposure (else nothing).

    Raises
    ------
    ImageImportError
        Not a file of a known image type, unreadable, of another dtype, or no such channel.
    """
    path = Path(path)
    if channel not in CHANNELS:
        raise ImageImportError(f"channel must be one of {', '.join(CHANNELS)}, got {channel!r}")
    suffix = path.suffix.lower()
    info: dict[str, Any] = {}
    if suffix in RAW_EXTENSIONS:
        import rawpy

        try:
            image, raw_info = decode_raw_half_size(path, channel)
        except rawpy.LibRawError as exc:
            raise ImageImportError(f"{path}: not a readable RAW file "
                                   f"({libraw_reason(exc)})") from None
        except (ValueError, OSError) as exc:
            raise ImageImportError(f"{path}: not a usable RAW file ({exc})") from None
        if raw_info["exposure_s"] > 0:
            info["exposure_s"] = raw_info["exposure_s"]
    elif suffix in TIFF_EXTENSIONS:
        image = _select_channel(_read_tiff(path), channel, path, rgb_order=True)
    elif suffix in OPENCV_EXTENSIONS:
        import cv2

        if not path.is_file():
            raise ImageImportError(f"{path}: no such file")
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ImageImportError(f"{path}: not a readable {suffix[1:].upper()} image")
        image = _select_channel(image, channel, path, rgb_order=False)
    else:
        raise ImageImportError(f"{path}: not an image file (import reads "
                               f"{', '.join(IMAGE_EXTENSIONS)})")
    if image.dtype not in DTYPES:
        raise ImageImportError(f"{path}: pixels of dtype {image.dtype}; import takes 8- or "
                               "16-bit unsigned integer images")
    if min(image.shape) < 2:
        raise ImageImportError(f"{path}: an image of {image.shape[1]}×{image.shape[0]} px is "
                               "too small")
    return np.ascontiguousarray(image), info


# --- the sequence ---------------------------------------------------------------------------------

def collect_files(inputs: Sequence[str | Path], sidecar: str | Path | None = None) -> list[Path]:
    """The image files of ``inputs`` (files, or one folder), in natural name order.

    In a folder every entry must be an image (hidden files and the sidecar itself aside).
    """
    inputs = [Path(p) for p in inputs]
    if not inputs:
        raise ImageImportError("no input: give image files or one folder")
    if len(inputs) == 1 and inputs[0].is_dir():
        folder = inputs[0]
        skip = Path(sidecar).resolve() if sidecar is not None else None
        files = []
        for entry in sorted(folder.iterdir(), key=lambda p: natural_key(p.name)):
            if entry.name.startswith(".") or (skip is not None and entry.resolve() == skip):
                continue
            if entry.is_dir():
                raise ImageImportError(f"{entry}: a folder inside the input folder; import "
                                       "takes a folder of image files only")
            if entry.suffix.lower() not in IMAGE_EXTENSIONS:
                raise ImageImportError(f"{entry}: not an image file (import reads "
                                       f"{', '.join(IMAGE_EXTENSIONS)}); move it out of "
                                       f"{folder}")
            files.append(entry)
        if not files:
            raise ImageImportError(f"{folder}: no image files in the folder")
        return files
    for path in inputs:
        if path.is_dir():
            raise ImageImportError(f"{path}: a folder among several inputs; give one folder "
                                   "or image files")
        if not path.is_file():
            raise ImageImportError(f"{path}: no such file")
        if path.suffix.lower() not in IMAGE_EXTENSIONS:
            raise ImageImportError(f"{path}: not an image file (import reads "
                                   f"{', '.join(IMAGE_EXTENSIONS)})")
    if len({p.resolve() for p in inputs}) != len(inputs):
        raise ImageImportError("an input file is given twice")
    return sorted(inputs, key=lambda p: natural_key(p.name))


def _sidecar_value(text: str, column: str, where: str) -> float | int:
    text = text.strip()
    if not text:
        raise ImageImportError(f"{where}: column {column!r} is empty")
    try:
        value = float(text)
    except ValueError:
        raise ImageImportError(f"{where}: column {column!r} is {text!r}, not a number") from None
    if not math.isfinite(value):
        raise ImageImportError(f"{where}: column {column!r} is {text!r}, not a finite number")
    if column == "sheet":
        if value != int(value) or value < 0:
            raise ImageImportError(f"{where}: column 'sheet' is {text!r}; a sheet index is an "
                                   "integer ≥ 0")
        return int(value)
    if column == "exposure_s" and value <= 0:
        raise ImageImportError(f"{where}: column 'exposure_s' is {text!r}; an exposure is > 0 s")
    return value


def read_sidecar(path: str | Path, files: Sequence[Path],
                 base: Path) -> tuple[list[Path], dict[str, list]]:
    """The sidecar's order of ``files`` and its columns (names relative to ``base``).

    Returns
    -------
    order, columns
        The files in the sidecar's row order; per optional column present, a value per row.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ImageImportError(f"{path}: no such sidecar file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ImageImportError(f"{path}: not a readable CSV text file ({exc})") from None
    try:
        rows = list(csv.reader(text.splitlines()))
    except csv.Error as exc:
        raise ImageImportError(f"{path}: not valid CSV ({exc})") from None
    rows = [row for row in rows if any(cell.strip() for cell in row)]
    if not rows:
        raise ImageImportError(f"{path}: empty; expected a header row with the column 'file'")
    header = [cell.strip() for cell in rows[0]]
    unknown = [c for c in header if c not in SIDECAR_COLUMNS]
    if unknown or "file" not in header or len(set(header)) != len(header):
        raise ImageImportError(f"{path} line 1: header {','.join(header)!r}; expected the "
                               f"column 'file' and optionally {', '.join(SIDECAR_COLUMNS[1:])}, "
                               "each once")
    by_path = {p.resolve(): p for p in files}
    order: list[Path] = []
    columns: dict[str, list] = {c: [] for c in header if c != "file"}
    seen: set[Path] = set()
    for number, row in enumerate(rows[1:], start=2):
        where = f"{path} line {number}"
        if len(row) != len(header):
            raise ImageImportError(f"{where}: {len(row)} fields; the header has {len(header)}")
        cells = dict(zip(header, row))
        name = cells["file"].strip()
        if not name:
            raise ImageImportError(f"{where}: column 'file' is empty")
        target = (base / name).resolve()
        if target not in by_path:
            state = "is not among the input images" if target.exists() else "does not exist"
            raise ImageImportError(f"{where}: names {name!r}, which {state} (in {base})")
        if target in seen:
            raise ImageImportError(f"{where}: names {name!r} a second time")
        seen.add(target)
        order.append(by_path[target])
        for column in columns:
            columns[column].append(_sidecar_value(cells[column], column, where))
    if len(order) != len(files):
        left = [p.name for p in files if p.resolve() not in seen]
        raise ImageImportError(f"{path}: {len(order)} rows for {len(files)} images; no row for "
                               f"{', '.join(left[:5])}{' …' if len(left) > 5 else ''}")
    return order, columns


def _parse_counts(frames: int, sheets: int | None,
                  angles_deg: Sequence[float] | None) -> tuple[int, list[float], bool]:
    """Frames per sweep, the sweeps' angles and whether the angles are assumed."""
    if sheets is not None and (isinstance(sheets, bool) or int(sheets) != sheets or sheets < 1):
        raise ImageImportError(f"--sheets must be an integer ≥ 1, got {sheets!r}")
    if angles_deg is not None:
        angles_deg = [float(a) for a in angles_deg]
        if not angles_deg or not all(math.isfinite(a) for a in angles_deg):
            raise ImageImportError("--angles: expected at least one finite angle")
        if len(set(angles_deg)) != len(angles_deg):
            raise ImageImportError(f"--angles {angles_deg}: an angle is given twice")
    if sheets is None and angles_deg is None:
        return frames, [0.0], False
    if sheets is None:
        if frames % len(angles_deg):
            raise ImageImportError(f"{frames} images do not split evenly into "
                                   f"{len(angles_deg)} sweeps (--angles)")
        return frames // len(angles_deg), angles_deg, False
    if frames % sheets:
        raise ImageImportError(f"{frames} images are not a whole number of {sheets}-frame "
                               "sweeps (--sheets)")
    sweeps = frames // sheets
    if angles_deg is not None:
        if len(angles_deg) != sweeps:
            raise ImageImportError(f"{frames} images of {sheets} sheets are {sweeps} sweeps but "
                                   f"--angles gives {len(angles_deg)} angles")
        return sheets, angles_deg, False
    return sheets, [360.0 * k / sweeps for k in range(sweeps)], sweeps > 1


def _place_frames(files: list[Path], columns: dict[str, list], sheets: int | None,
                  angles_deg: Sequence[float] | None) -> tuple[list[ImportFrame], bool]:
    """Sheet, angle and exposure of each file, from the sidecar's columns and the counts."""
    n = len(files)
    given_sheet, given_angle = columns.get("sheet"), columns.get("angle_deg")
    if given_sheet is not None and sheets is not None:
        raise ImageImportError("the sidecar gives the sheets: leave out --sheets")
    if given_angle is not None and angles_deg is not None:
        raise ImageImportError("the sidecar gives the angles: leave out --angles")
    assumed = False
    if given_sheet is not None and given_angle is not None:
        sheet_of, angle_of = list(given_sheet), list(given_angle)
    elif given_angle is not None:
        if sheets is not None:
            raise ImageImportError("the sidecar gives the angles: its rows of one angle are "
                                   "that sweep's sheets in order; leave out --sheets")
        counter: dict[float, int] = {}
        sheet_of, angle_of = [], list(given_angle)
        for angle in angle_of:
            sheet_of.append(counter.get(angle, 0))
            counter[angle] = sheet_of[-1] + 1
    elif given_sheet is not None:
        if angles_deg is not None:
            raise ImageImportError("the sidecar gives the sheets but not the angles: add an "
                                   "'angle_deg' column instead of --angles")
        sheet_of, angle_of = list(given_sheet), [0.0] * n
    else:
        per_sweep, angles, assumed = _parse_counts(n, sheets, angles_deg)
        sheet_of = [i % per_sweep for i in range(n)]
        angle_of = [float(angles[i // per_sweep]) for i in range(n)]
    exposures = columns.get("exposure_s") or [None] * n
    placed, seen = [], {}
    for path, sheet, angle, exposure in zip(files, sheet_of, angle_of, exposures):
        key = (round(angle, 9), sheet)
        if key in seen:
            raise ImageImportError(f"{path}: sheet {sheet} at {angle:g}° is also "
                                   f"{seen[key].name}; a sweep captures each sheet once")
        seen[key] = path
        placed.append(ImportFrame(path, int(sheet), float(angle), exposure))
    for angle in dict.fromkeys(f.angle_deg for f in placed):
        count = sum(1 for f in placed if f.angle_deg == angle)
        if count < 3:
            raise ImageImportError(f"the sweep at {angle:g}° has {count} frame(s); a sweep needs "
                                   "at least 3")
    return placed, assumed


def plan_import(inputs: Sequence[str | Path], *, sheets: int | None = None,
                angles_deg: Sequence[float] | None = None, sidecar: str | Path | None = None,
                channel: str = "gray") -> ImportPlan:
    """Check a sequence completely (every file decoded) and say where each frame goes.

    Raises
    ------
    ImageImportError
        The first problem found, naming the file and why.
    """
    if channel not in CHANNELS:
        raise ImageImportError(f"--channel must be one of {', '.join(CHANNELS)}, got {channel!r}")
    inputs = [Path(p) for p in inputs]
    files = collect_files(inputs, sidecar)
    columns: dict[str, list] = {}
    if sidecar is not None:
        base = inputs[0] if len(inputs) == 1 and inputs[0].is_dir() else Path(sidecar).parent
        files, columns = read_sidecar(sidecar, files, base)
    frames, assumed = _place_frames(files, columns, sheets, angles_deg)
    shape = dtype = None
    images: list[np.ndarray] | None = []
    kept, checked = 0, []
    for frame in frames:
        image, info = read_image(frame.path, channel)
        if shape is None:
            shape, dtype, first = image.shape, image.dtype, frame.path
        elif image.shape != shape:
            raise ImageImportError(f"{frame.path}: {image.shape[1]}×{image.shape[0]} px, but "
                                   f"{first.name} is {shape[1]}×{shape[0]}; all images must "
                                   "be one size")
        elif image.dtype != dtype:
            raise ImageImportError(f"{frame.path}: {image.dtype} pixels, but {first.name} has "
                                   f"{dtype}; all images must be of one bit depth")
        if frame.exposure_s is None and "exposure_s" in info:
            frame = ImportFrame(frame.path, frame.sheet, frame.angle_deg, info["exposure_s"])
        checked.append(frame)
        if images is not None:
            kept += image.nbytes
            if kept <= KEEP_BYTES:
                images.append(image)
            else:
                images = None
    source = str(inputs[0]) if len(inputs) == 1 else f"{len(inputs)} files in " \
        f"{os.path.commonpath([str(p.resolve().parent) for p in inputs])}"
    return ImportPlan(checked, tuple(shape), np.dtype(dtype), source, channel,
                      Path(sidecar) if sidecar is not None else None, assumed, images)


# --- writing ----------------------------------------------------------------------------------------

def _session_documents(plan: ImportPlan) -> tuple[dict, dict, dict]:
    """(profile, plan, settings) attributes of an imported session."""
    note = f"imported from {plan.source}"
    profile = {"camera": {"plugin": "imported-images", "source": plan.source,
                          "channel": plan.channel, "width": plan.shape[1],
                          "height": plan.shape[0], "dtype": str(plan.dtype), "note": note},
               "sheet_projector": {"plugin": "imported-images", "sheet_count": plan.sheet_count}}
    params = {"source": plan.source, "images": len(plan.frames), "channel": plan.channel,
              "sheet_count": plan.sheet_count, "angles_deg": plan.angles_deg,
              "angles_assumed": plan.angles_assumed,
              "sidecar": None if plan.sidecar is None else str(plan.sidecar)}
    plan_record = {"name": PLAN_NAME, "params": params, "imported_from": plan.source,
                   "note": note + (" (turntable angles assumed evenly spread over a turn)"
                                   if plan.angles_assumed else "")}
    return profile, plan_record, {"import": {"channel": plan.channel}}


def write_imported_session(plan: ImportPlan, out: str | Path) -> Path:
    """Write a checked sequence as the session ``out`` (hidden folder, renamed at the end)."""
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise ImageImportError(f"{out}: already exists; choose a new session folder")
    if not out.parent.is_dir():
        raise ImageImportError(f"{out}: its folder {out.parent} does not exist")
    temporary = out.parent / f".{out.name}.import-{secrets.token_hex(4)}"
    profile, plan_record, settings = _session_documents(plan)
    try:
        writer = SessionWriter.create(temporary, profile=profile, plan=plan_record,
                                      settings=settings, capacity=len(plan.frames))
        try:
            for index, frame in enumerate(plan.frames):
                image = plan.images[index] if plan.images is not None else \
                    read_image(frame.path, plan.channel)[0]
                if image.shape != plan.shape or image.dtype != plan.dtype:
                    raise ImageImportError(f"{frame.path}: changed while importing "
                                           f"(now {image.shape} {image.dtype})")
                metadata: dict[str, Any] = {
                    "label": PLAN_NAME, "source_file": str(frame.path),
                    "timestamp_s": frame.path.stat().st_mtime, "camera_frame_index": index,
                    "sheet": frame.sheet, "angle_rad": math.radians(frame.angle_deg),
                    "angle_deg": frame.angle_deg}
                if frame.exposure_s is not None:
                    metadata["exposure_s"] = frame.exposure_s
                writer.append_frame(image, step_index=index, metadata=metadata)
            writer.finish(steps=len(plan.frames))
        finally:
            writer.close()
        if out.exists():
            raise ImageImportError(f"{out}: appeared while importing; the import is left out")
        os.rename(temporary, out)
    except BaseException as exc:
        shutil.rmtree(temporary, ignore_errors=True)
        if isinstance(exc, (SessionError, SessionWriteError, OSError)):
            raise ImageImportError(f"{out}: cannot write the session ({exc})") from None
        raise
    return out


def import_images(inputs: Sequence[str | Path], out: str | Path, *, sheets: int | None = None,
                  angles_deg: Sequence[float] | None = None, sidecar: str | Path | None = None,
                  channel: str = "gray") -> ImportResult:
    """Make the session ``out`` from an image sequence (see the module docstring).

    Raises
    ------
    ImageImportError
        Bad input (checked before anything is written) or a failed write; no session is left.
    """
    started = time.perf_counter()
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise ImageImportError(f"{out}: already exists; choose a new session folder")
    plan = plan_import(inputs, sheets=sheets, angles_deg=angles_deg, sidecar=sidecar,
                       channel=channel)
    write_imported_session(plan, out)
    return ImportResult(out, len(plan.frames), plan.shape, str(plan.dtype),
                        len(plan.angles_deg), plan.sheet_count, plan.angles_deg, plan.source,
                        time.perf_counter() - started)
