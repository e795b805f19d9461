"""Reradiation (Donaldson) matrices: the BFC-450 and CSV files, and resampling onto a grid.

A reradiation matrix gives, for each emission wavelength λ_o (row) and excitation wavelength
λ_i (column), how much light arriving at λ_i leaves at λ_o, in the studio's radiance-factor
convention (``docs: notes/brrdf.md``): the diagonal is reflectance (1 for a perfect white
diffuser), entries with λ_i < λ_o are fluorescence integrated over the excitation band of the
column — output in band λ_o = Σ_i M(λ_o, λ_i) × input in band λ_i. Entries with λ_i > λ_o are
measurement noise (nothing gains energy); they are kept in the matrix as read and ignored by
`resample`.

Files
-----
**BFC-450** (Labsphere bispectral software; the four files in ``resources/materials``)::

    VEC_01<TAB>5167                       optional lines before the format line
    BFC-450 Matrix File                   the format line
    ;comment …                            any number of comment lines
    380<TAB>780<TAB>10<TAB>49<TAB>300<TAB>10   emission start, end, step; excitation count,
                                          start, step
    r:c:<TAB>300<TAB>310 … 780<TAB>       the excitation wavelengths
    380<TAB>0.000401615<TAB>…             one row per emission wavelength: λ_o, then values
    …
    EOD                                   the end of the data

Fields are tab (or blank) separated, lines end in CRLF or LF. `write_bfc` writes what the
Labsphere software writes — CRLF, tabs, the trailing tab of the ``r:c:`` line, numbers in the
shortest ``%g`` form that reads back to the same double — so read → write gives the same bytes
for its files, and read → write → read always the same values, bit for bit.

**CSV**: optional ``#`` comment lines, a header row whose first cell names the axes (any text)
followed by the excitation wavelengths, then one row per emission wavelength: λ_o, then the
values. Comma, semicolon or tab separated (spreadsheets in many locales use ``;``).
"""
from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import TOLERANCE_NM, BispectralGrid
from processing.io.atomic import WriteError, atomic_path
from processing.io.files import one_line, read_text_file

BFC_FORMAT_LINE = "BFC-450 Matrix File"
BFC_END = "EOD"
#: The line the Labsphere software writes before the format line (kept when present).
BFC_PREAMBLE = ("VEC_01\t5167",)
BFC_KIND = "BFC-450 reradiation matrix"
CSV_KIND = "reradiation matrix CSV"
CSV_CORNER = "emission_nm\\excitation_nm"
#: Files larger than this are not reradiation matrices (a 1 nm, 300–830 nm matrix is ~3 MB).
MAX_FILE_BYTES = 64 * 2 ** 20
#: Largest axis accepted from a file (1 nm steps over 0–5000 nm).
MAX_AXIS = 5000

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")


@dataclass(frozen=True, eq=False)
class ReradiationMatrix:
    """A Donaldson matrix: emission λ_o (rows) × excitation λ_i (columns).

    Parameters
    ----------
    emission_nm
        ``(n_em,)`` strictly increasing emission wavelengths (nm).
    excitation_nm
        ``(n_ex,)`` strictly increasing excitation wavelengths (nm).
    values
        ``(n_em, n_ex)`` finite values in the radiance-factor convention (module docstring).
    comments
        Free-text lines (a BFC file's ``;`` lines, a CSV's ``#`` lines), without the marker.
    preamble
        Lines a BFC file holds before its format line (written back unchanged).
    source
        Where the matrix came from (a file path), for messages.

    Raises
    ------
    BrrdfError
        Axes not strictly increasing or not finite, or ``values`` of the wrong shape or not
        finite.
    """

    emission_nm: np.ndarray
    excitation_nm: np.ndarray
    values: np.ndarray
    comments: tuple[str, ...] = ()
    preamble: tuple[str, ...] = BFC_PREAMBLE
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        name = self.source or "reradiation matrix"
        try:
            grid_axes = BispectralGrid(self.excitation_nm, self.emission_nm)
        except BrrdfError as exc:
            raise BrrdfError(f"{name}: {exc}") from None
        values = np.array(self.values, dtype=np.float64)
        shape = (grid_axes.n_emission, grid_axes.n_excitation)
        if values.shape != shape:
            raise BrrdfError(f"{name}: `values` must have shape {shape} (emission × excitation), "
                             f"got {values.shape}")
        if not np.all(np.isfinite(values)):
            raise BrrdfError(f"{name}: `values` must be finite")
        values.setflags(write=False)
        for line in (*self.comments, *self.preamble):
            if not isinstance(line, str) or "\n" in line or "\r" in line:
                raise BrrdfError(f"{name}: comments and preamble must be single lines of text, "
                                 f"got {line!r:.60}")
        object.__setattr__(self, "emission_nm", grid_axes.emission_nm)
        object.__setattr__(self, "excitation_nm", grid_axes.excitation_nm)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "comments", tuple(self.comments))
        object.__setattr__(self, "preamble", tuple(self.preamble))

    # -- views ----------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """The sample's name: the first comment that is not a file title (the Labsphere
        software's first comment is one, ``;ciba12.BFC``) nor ``<none>``; else the file's stem."""
        for comment in self.comments:
            text = comment.strip()
            if text and not text.replace(" ", "").lower().endswith("bfc") and text != "<none>":
                return text
        return Path(self.source).stem if self.source else "reradiation matrix"

    @property
    def grid(self) -> BispectralGrid:
        """The matrix's own bispectral grid (its lower triangle and diagonal)."""
        return BispectralGrid(self.excitation_nm, self.emission_nm)

    @property
    def diagonal_nm(self) -> np.ndarray:
        """Wavelengths on both axes (where the matrix has a reflectance value)."""
        rows, columns = self._diagonal_indices()
        return self.emission_nm[rows]

    @property
    def reflectance(self) -> np.ndarray:
        """The diagonal: reflectance at `diagonal_nm`."""
        rows, columns = self._diagonal_indices()
        return self.values[rows, columns]

    def fluorescence_mask(self) -> np.ndarray:
        """``(n_em, n_ex)`` bool: λ_i < λ_o (the cells that hold fluorescence)."""
        return self.excitation_nm[None, :] < self.emission_nm[:, None] - TOLERANCE_NM

    def _diagonal_indices(self) -> tuple[np.ndarray, np.ndarray]:
        distance = np.abs(self.emission_nm[:, None] - self.excitation_nm[None, :])
        return np.nonzero(distance <= TOLERANCE_NM)

    @classmethod
    def from_pairs(cls, grid: BispectralGrid, values: Any, *, comments: Sequence[str] = (),
                   source: str = "") -> ReradiationMatrix:
        """The matrix of one bispectral sample: (K,) pair values on ``grid``, zero where
        λ_o < λ_i (for renderers that take Donaldson matrices)."""
        matrix = np.nan_to_num(grid.to_matrix(values), nan=0.0)
        return cls(grid.emission_nm, grid.excitation_nm, matrix, comments=tuple(comments),
                   source=source)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ReradiationMatrix):
            return NotImplemented
        return (np.array_equal(self.emission_nm, other.emission_nm)
                and np.array_equal(self.excitation_nm, other.excitation_nm)
                and np.array_equal(self.values, other.values)
                and self.comments == other.comments)

    __hash__ = None  # type: ignore[assignment]  # holds arrays; equal by value


# -- number formatting -----------------------------------------------------------------------------
def format_number(value: float) -> str:
    """The shortest ``%g`` form (6 significant digits or more) that reads back to ``value``.

    Values measured to 6 digits (the BFC files) come out as the Labsphere software wrote them
    (``0.000401615``, ``2.28435e-05``); any other double still reads back bit for bit.
    """
    number = float(value)
    for digits in range(6, 18):
        text = f"{number:.{digits}g}"
        if float(text) == number:
            return text
    return repr(number)     # pragma: no cover - 17 significant digits always round-trip


# -- reading ---------------------------------------------------------------------------------------
def _read_text(path: Path, kind: str) -> str:
    # Old Windows software writes comments in Latin-1; the numbers are ASCII either way.
    return read_text_file(path, kind, BrrdfError, max_bytes=MAX_FILE_BYTES,
                          fallback_encoding="latin-1")


def _number(path: Path, line: int, where: str, text: str) -> float:
    if not _NUMBER.match(text):
        raise BrrdfError(f"{path}: line {line}, {where}: {text[:24]!r} is not a number")
    value = float(text)
    if not math.isfinite(value):
        raise BrrdfError(f"{path}: line {line}, {where}: {text[:24]!r} is too large")
    return value


def _regular_axis(path: Path, line: int, what: str, start: float, step: float, count: int
                  ) -> np.ndarray:
    if not step > 0:
        raise BrrdfError(f"{path}: line {line}: the {what} step must be positive, got {step:g}")
    if not 1 <= count <= MAX_AXIS:
        raise BrrdfError(f"{path}: line {line}: {count} {what} wavelengths is not 1 … {MAX_AXIS}")
    return start + step * np.arange(count)


def read_bfc(path: str | Path) -> ReradiationMatrix:
    """Read a Labsphere BFC-450 reradiation matrix file (layout in the module docstring).

    Parameters
    ----------
    path
        The ``.BFC`` file.

    Returns
    -------
    ReradiationMatrix
        Emission and excitation axes from the file, its values, comments and preamble.

    Raises
    ------
    BrrdfError
        One line naming the file and the line/field: missing, empty, binary, no format line,
        a bad range line, excitation wavelengths that disagree with the range line, a row of
        the wrong wavelength or length, a value that is not a finite number, no ``EOD``
        (truncated) or text after it.
    """
    path = Path(path)
    lines = _read_text(path, BFC_KIND).replace("\r\n", "\n").replace("\r", "\n").split("\n")
    # Skip blank lines but remember the 1-based number of each kept line for messages.
    numbered = [(index + 1, text.strip()) for index, text in enumerate(lines) if text.strip()]
    if not numbered:
        raise BrrdfError(f"{path}: empty file (only white space), not a {BFC_KIND}")
    heads = [k for k, (_, text) in enumerate(numbered[:4]) if text == BFC_FORMAT_LINE]
    if not heads or any(text.startswith(";") for _, text in numbered[:heads[0]]):
        number, text = numbered[0]
        raise BrrdfError(f"{path}: not a {BFC_KIND} (no {BFC_FORMAT_LINE!r} line at the top; "
                         f"line {number} is {text[:40]!r})")
    position = heads[0]
    preamble = [lines[number - 1].strip() for number, _ in numbered[:position]]
    position += 1
    comments: list[str] = []
    while position < len(numbered) and numbered[position][1].startswith(";"):
        comments.append(lines[numbered[position][0] - 1].strip()[1:])
        position += 1
    if position == len(numbered):
        raise BrrdfError(f"{path}: truncated: no range line after the comments")

    number, text = numbered[position]
    fields = text.split()
    if len(fields) != 6:
        raise BrrdfError(f"{path}: line {number}: expected the range line (emission start, end, "
                         f"step, excitation count, start, step), got {text[:60]!r}")
    names = ("emission start", "emission end", "emission step", "excitation count",
             "excitation start", "excitation step")
    em_start, em_end, em_step, ex_count, ex_start, ex_step = (
        _number(path, number, name, value) for name, value in zip(names, fields))
    if ex_count != int(ex_count):
        raise BrrdfError(f"{path}: line {number}, excitation count: {fields[3]!r} is not a "
                         "whole number")
    if not em_step > 0 or em_end < em_start:
        raise BrrdfError(f"{path}: line {number}: emission range {fields[0]} … {fields[1]} step "
                         f"{fields[2]} is not increasing")
    em_count_float = (em_end - em_start) / em_step + 1
    em_count = int(round(em_count_float))
    if abs(em_count_float - em_count) > 1e-6:
        raise BrrdfError(f"{path}: line {number}: the emission range {fields[0]} … {fields[1]} "
                         f"is not a whole number of {fields[2]} nm steps")
    emission = _regular_axis(path, number, "emission", em_start, em_step, em_count)
    excitation = _regular_axis(path, number, "excitation", ex_start, ex_step, int(ex_count))
    position += 1

    if position == len(numbered):
        raise BrrdfError(f"{path}: truncated: no 'r:c:' line after the range line {number}")
    number, text = numbered[position]
    fields = text.split()
    if fields[0] != "r:c:":
        raise BrrdfError(f"{path}: line {number}: expected the 'r:c:' line of excitation "
                         f"wavelengths, got {text[:40]!r}")
    if len(fields) - 1 != excitation.size:
        raise BrrdfError(f"{path}: line {number}: {len(fields) - 1} excitation wavelengths, the "
                         f"range line says {excitation.size}")
    header = np.array([_number(path, number, f"field {k + 2}", value)
                       for k, value in enumerate(fields[1:])])
    wrong = np.nonzero(np.abs(header - excitation) > TOLERANCE_NM)[0]
    if wrong.size:
        k = int(wrong[0])
        raise BrrdfError(f"{path}: line {number}, field {k + 2}: excitation {header[k]:g} nm, the "
                         f"range line gives {excitation[k]:g} nm")
    position += 1

    values = np.empty((emission.size, excitation.size))
    for row in range(emission.size):
        if position == len(numbered) or numbered[position][1] == BFC_END:
            at = f"line {numbered[position][0]}" if position < len(numbered) else "the end"
            raise BrrdfError(f"{path}: truncated: {row} of {emission.size} emission rows before "
                             f"{at} (row {emission[row]:g} nm missing)")
        number, text = numbered[position]
        fields = text.split()
        wavelength = _number(path, number, "field 1 (emission wavelength)", fields[0])
        if abs(wavelength - emission[row]) > TOLERANCE_NM:
            raise BrrdfError(f"{path}: line {number}, field 1: emission {fields[0]} nm, expected "
                             f"{emission[row]:g} nm (row {row + 1} of the range line)")
        if len(fields) - 1 != excitation.size:
            raise BrrdfError(f"{path}: line {number} (emission {fields[0]} nm): "
                             f"{len(fields) - 1} values, expected {excitation.size}")
        values[row] = [_number(path, number, f"field {k + 2}", value)
                       for k, value in enumerate(fields[1:])]
        emission[row] = wavelength
        position += 1
    if position == len(numbered) or numbered[position][1] != BFC_END:
        at = (f"line {numbered[position][0]} is {numbered[position][1][:40]!r}"
              if position < len(numbered) else "the file ends")
        raise BrrdfError(f"{path}: expected {BFC_END!r} after the {emission.size} rows, {at} "
                         "(truncated or extra rows?)")
    if position + 1 < len(numbered):
        number, text = numbered[position + 1]
        raise BrrdfError(f"{path}: line {number}: unexpected text after {BFC_END!r}: "
                         f"{text[:40]!r}")
    return ReradiationMatrix(emission, header, values, comments=tuple(comments),
                             preamble=tuple(preamble), source=str(path))


def read_csv(path: str | Path) -> ReradiationMatrix:
    """Read a reradiation matrix from CSV (layout in the module docstring).

    Raises
    ------
    BrrdfError
        One line naming the file and the line/field: missing, empty, binary, no header row,
        wavelengths not numbers or not increasing, rows of different lengths, values that are
        not finite numbers.
    """
    path = Path(path)
    text = _read_text(path, CSV_KIND)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    comments: list[str] = []
    start = 0
    while start < len(lines) and (not lines[start].strip()
                                  or lines[start].lstrip().startswith("#")):
        if lines[start].strip():
            comments.append(lines[start].lstrip()[1:].strip())
        start += 1
    if start == len(lines):
        raise BrrdfError(f"{path}: not a {CSV_KIND} (only comments, no header row)")
    header_line = lines[start]
    delimiter = max((",", ";", "\t"), key=header_line.count)
    if header_line.count(delimiter) == 0:
        raise BrrdfError(f"{path}: line {start + 1}: expected a header row of excitation "
                         f"wavelengths separated by ',', ';' or tabs, got {header_line[:40]!r}")
    rows: list[tuple[int, list[str]]] = []
    try:
        reader = csv.reader(io.StringIO("\n".join(lines[start:])), delimiter=delimiter)
        for cells in reader:
            if any(cell.strip() for cell in cells):
                rows.append((start + reader.line_num, [cell.strip() for cell in cells]))
    except csv.Error as exc:
        raise BrrdfError(f"{path}: not a readable {CSV_KIND} ({one_line(exc)})") from None
    if not rows:
        raise BrrdfError(f"{path}: not a {CSV_KIND} (no header row of excitation wavelengths)")
    (header_number, header), body = rows[0], rows[1:]
    while header and not header[-1]:
        header.pop()
    excitation = np.array([_number(path, header_number, f"column {k + 2} (excitation)", cell)
                           for k, cell in enumerate(header[1:])])
    if excitation.size == 0:
        raise BrrdfError(f"{path}: line {header_number}: no excitation wavelengths in the header")
    if not body:
        raise BrrdfError(f"{path}: no emission rows after the header (line {header_number})")
    emission = np.empty(len(body))
    values = np.empty((len(body), excitation.size))
    for row, (number, cells) in enumerate(body):
        while cells and not cells[-1]:
            cells.pop()
        if len(cells) - 1 != excitation.size:
            raise BrrdfError(f"{path}: line {number}: {max(len(cells) - 1, 0)} values, the header "
                             f"has {excitation.size} excitation wavelengths")
        emission[row] = _number(path, number, "column 1 (emission)", cells[0])
        values[row] = [_number(path, number, f"column {k + 2}", cell)
                       for k, cell in enumerate(cells[1:])]
    return ReradiationMatrix(emission, excitation, values, comments=tuple(comments), preamble=(),
                             source=str(path))


def read_matrix(path: str | Path) -> ReradiationMatrix:
    """`read_csv` for ``.csv``/``.txt`` files, `read_bfc` for everything else."""
    path = Path(path)
    if path.suffix.lower() in (".csv", ".txt"):
        return read_csv(path)
    return read_bfc(path)


# -- writing ---------------------------------------------------------------------------------------
def _step(path: Path, name: str, axis: np.ndarray, fallback: float) -> float:
    if axis.size == 1:
        return fallback
    steps = np.diff(axis)
    step = (axis[-1] - axis[0]) / (axis.size - 1)
    if not np.allclose(steps, step, rtol=0.0, atol=1e-6):
        raise BrrdfError(f"{path}: a BFC file needs evenly spaced wavelengths; {name} is not "
                         "(write a CSV instead)")
    return float(step)


def _write_bytes(path: Path, data: bytes) -> Path:
    try:
        with atomic_path(path) as temporary:
            temporary.write_bytes(data)
    except WriteError as exc:
        raise BrrdfError(str(exc)) from None
    return path


def bfc_text(matrix: ReradiationMatrix, *, path: str | Path = "BFC") -> str:
    """The BFC-450 text of ``matrix`` (CRLF line ends), as `write_bfc` writes it."""
    path = Path(path)
    em, ex = matrix.emission_nm, matrix.excitation_nm
    ex_step = _step(path, "excitation_nm", ex, 10.0)
    em_step = _step(path, "emission_nm", em, ex_step)
    lines = [*matrix.preamble, BFC_FORMAT_LINE, *(f";{c}" for c in matrix.comments)]
    lines.append("\t".join([format_number(em[0]), format_number(em[-1]), format_number(em_step),
                            str(ex.size), format_number(ex[0]), format_number(ex_step)]))
    lines.append("\t".join(["r:c:", *(format_number(v) for v in ex)]) + "\t")
    for wavelength, row in zip(em, matrix.values):
        lines.append("\t".join([format_number(wavelength), *(format_number(v) for v in row)]))
    lines.append(BFC_END)
    return "".join(line + "\r\n" for line in lines)


def write_bfc(path: str | Path, matrix: ReradiationMatrix) -> Path:
    """Write ``matrix`` as a BFC-450 file, atomically.

    Raises
    ------
    BrrdfError
        The axes are not evenly spaced (BFC describes them by start and step), or the file
        cannot be written (nothing is left behind).
    """
    path = Path(path)
    return _write_bytes(path, bfc_text(matrix, path=path).encode("utf-8"))


def write_csv(path: str | Path, matrix: ReradiationMatrix) -> Path:
    """Write ``matrix`` as CSV (comma separated, ``#`` comments, LF), atomically.

    Raises
    ------
    BrrdfError
        The file cannot be written (nothing is left behind).
    """
    path = Path(path)
    out = [f"# {c}" for c in matrix.comments]
    out.append(",".join([CSV_CORNER, *(format_number(v) for v in matrix.excitation_nm)]))
    for wavelength, row in zip(matrix.emission_nm, matrix.values):
        out.append(",".join([format_number(wavelength), *(format_number(v) for v in row)]))
    return _write_bytes(path, ("\n".join(out) + "\n").encode("utf-8"))


def write_matrix(path: str | Path, matrix: ReradiationMatrix) -> Path:
    """`write_csv` for ``.csv``/``.txt`` paths, `write_bfc` for everything else."""
    path = Path(path)
    if path.suffix.lower() in (".csv", ".txt"):
        return write_csv(path, matrix)
    return write_bfc(path, matrix)


# -- resampling ------------------------------------------------------------------------------------
def _overlaps(target_edges: np.ndarray, source_edges: np.ndarray) -> np.ndarray:
    """``(n_target, n_source)`` length (nm) of each target band's overlap with each source band."""
    low = np.maximum(target_edges[:-1, None], source_edges[None, :-1])
    high = np.minimum(target_edges[1:, None], source_edges[None, 1:])
    return np.clip(high - low, 0.0, None)


def _span(edges: np.ndarray) -> str:
    return f"{edges[0]:g}–{edges[-1]:g}"


def _check_coverage(matrix: ReradiationMatrix, grid: BispectralGrid, name: str
                    ) -> tuple[np.ndarray, np.ndarray]:
    own = matrix.grid
    source_em, source_ex = own.emission_edges_nm, own.excitation_edges_nm
    target_em, target_ex = grid.emission_edges_nm, grid.excitation_edges_nm
    slack = 1e-6
    if (target_em[0] < source_em[0] - slack or target_em[-1] > source_em[-1] + slack
            or target_ex[0] < source_ex[0] - slack or target_ex[-1] > source_ex[-1] + slack):
        raise BrrdfError(f"{name}: covers λ_o {_span(source_em)} nm, λ_i {_span(source_ex)} nm; "
                         f"the grid needs λ_o {_span(target_em)} nm, λ_i {_span(target_ex)} nm "
                         f"({grid.describe()})")
    diagonal = grid.pairs[grid.diagonal, 0]
    if diagonal.size:
        known = matrix.diagonal_nm
        if known.size == 0:
            raise BrrdfError(f"{name}: has no reflectance diagonal (no wavelength on both axes); "
                             "the grid's diagonal pairs need one")
        if diagonal[0] < known[0] - TOLERANCE_NM or diagonal[-1] > known[-1] + TOLERANCE_NM:
            raise BrrdfError(f"{name}: covers the reflectance diagonal at {known[0]:g}–"
                             f"{known[-1]:g} nm, the grid needs {diagonal[0]:g}–"
                             f"{diagonal[-1]:g} nm")
    return source_em, source_ex


def resample(matrix: ReradiationMatrix, grid: BispectralGrid, *, clip_negative: bool = False
             ) -> np.ndarray:
    """The (K,) pair values of ``matrix`` on ``grid``, reflectance and fluorescence apart.

    - **Diagonal** (λ_o = λ_i): the reflectance curve (the matrix's diagonal) interpolated
      linearly at the grid wavelength.
    - **Off-diagonal** (λ_i < λ_o): the matrix's fluorescence cells only (λ_i < λ_o; never a
      diagonal cell, never the upper triangle's noise), integrated over the grid's bands in the
      radiance-factor convention: a grid cell sums the matrix cells whose excitation band falls
      in its excitation band (weighted by the overlapping fraction of each) and averages over
      its emission band (weighted by overlap length). A band is the range half-way to its
      neighbours (`processing.brrdf.grid.band_edges`).

    Fluorescence with both wavelengths inside one grid band (it would land on the grid's
    diagonal) is left out: the diagonal stays the reflectance curve. On the matrix's own grid
    each cell overlaps only itself, so `resample` returns the matrix's lower triangle exactly.

    Parameters
    ----------
    matrix
        The reradiation matrix.
    grid
        The target grid; its bands must lie within the matrix's bands.
    clip_negative
        Set negative results (measurement noise) to zero; by default they are kept.

    Returns
    -------
    numpy.ndarray
        ``(K,)`` values in ``grid`` pair order.

    Raises
    ------
    BrrdfError
        The matrix does not cover the grid's wavelength bands or its diagonal.
    """
    name = matrix.source or "reradiation matrix"
    source_em, source_ex = _check_coverage(matrix, grid, name)
    emission_weights = _overlaps(grid.emission_edges_nm, source_em)
    emission_weights /= emission_weights.sum(axis=1, keepdims=True)      # band average
    excitation_weights = _overlaps(grid.excitation_edges_nm, source_ex) / np.diff(source_ex)
    fluorescence = np.where(matrix.fluorescence_mask(), matrix.values, 0.0)
    off_diagonal = emission_weights @ fluorescence @ excitation_weights.T
    values = grid.from_matrix(off_diagonal)
    if np.any(grid.diagonal):
        values[grid.diagonal] = np.interp(grid.pairs[grid.diagonal, 0], matrix.diagonal_nm,
                                          matrix.reflectance)
    if clip_negative:
        np.clip(values, 0.0, None, out=values)
    return values
