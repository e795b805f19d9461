"""Triangle meshes from elsewhere: PLY, STL and OBJ parsed and checked without VTK's readers.

VTK's readers trust the file: a truncated or bit-flipped PLY makes them read past their
buffers and the process dies (a segmentation fault, not an exception). These parsers read
the whole file with numpy, check every count against the bytes present, every face index
against the vertices and every coordinate for finiteness, and only then hand arrays on.
Anything wrong is the caller's error type with a one-line message naming the file.

`read_mesh_arrays` returns ``(points (N, 3) float64, triangles (M, 3) int64)``; polygons are
split into triangle fans.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from processing.io.files import check_regular_file, describe_content, read_file_bytes

MESH_FILE_SUFFIXES = (".ply", ".stl", ".obj")
MAX_MESH_BYTES = 2 * 2 ** 30
#: Coordinates beyond this are damage, not geometry (a flipped exponent bit).
MAX_COORDINATE = 1e9
_MAX_HEADER = 1 << 16

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


class _Refusal(Exception):
    """Raised inside the parsers; `read_mesh_arrays` adds the file and the caller's type."""


def read_mesh_arrays(path: str | Path, error: type[Exception]) -> tuple[np.ndarray, np.ndarray]:
    """The vertices and triangles of a PLY, STL or OBJ file, checked.

    Raises
    ------
    error
        Missing, empty, a folder, of another kind, truncated, with counts that do not match
        the data, face indices out of range, or coordinates that are not finite numbers.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FILE_SUFFIXES:
        raise error(f"{path}: unsupported mesh format {path.suffix!r}; use "
                    f"{', '.join(MESH_FILE_SUFFIXES)}")
    check_regular_file(path, "mesh file", error)
    data = read_file_bytes(path, "mesh file", error, max_bytes=MAX_MESH_BYTES)
    parser = {".ply": _parse_ply, ".stl": _parse_stl, ".obj": _parse_obj}[suffix]
    try:
        points, polygons = parser(data)
        return _checked(points, polygons)
    except _Refusal as exc:
        raise error(f"{path}: {exc}") from None


# --- checks shared by the formats ------------------------------------------------------------

def _checked(points: np.ndarray, polygons: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Points as float64, polygons (arrays of vertex indices) as triangle fans, checked."""
    with np.errstate(invalid="ignore"):       # a signalling NaN casts quietly; refused below
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise _Refusal("the mesh has no vertices")
    if not np.isfinite(points).all():
        raise _Refusal("vertex coordinates must be finite numbers (NaN or infinity found)")
    if np.abs(points).max() > MAX_COORDINATE:
        raise _Refusal(f"vertex coordinates beyond ±{MAX_COORDINATE:g}: a damaged file?")
    triangles = []
    for block in polygons:
        block = np.asarray(block)
        if block.ndim != 2 or block.shape[1] < 3:
            raise _Refusal("a face has fewer than 3 vertices")
        if block.size and (block.min() < 0 or block.max() >= len(points)):
            bad = block[(block < 0) | (block >= len(points))][0]
            raise _Refusal(f"a face refers to vertex {int(bad)} but the mesh has "
                           f"{len(points)} vertices")
        for k in range(1, block.shape[1] - 1):        # fan: (0, k, k + 1)
            triangles.append(block[:, [0, k, k + 1]])
    faces = np.concatenate(triangles).astype(np.int64) if triangles else np.zeros((0, 3),
                                                                                np.int64)
    if len(faces) == 0:
        raise _Refusal("the mesh has no faces")
    return points, faces


def _group_by_length(lists: list[list[int]]) -> list[np.ndarray]:
    """Variable-length polygons as blocks of equal length (for `_checked`)."""
    groups: dict[int, list[list[int]]] = {}
    for polygon in lists:
        groups.setdefault(len(polygon), []).append(polygon)
    return [np.asarray(block, dtype=np.int64).reshape(len(block), size)
            for size, block in groups.items()]


# --- PLY -------------------------------------------------------------------------------------

@dataclass
class _PlyProperty:
    name: str
    dtype: str                      # numpy type code without byte order
    count_dtype: str | None = None  # list properties: the type of the length prefix


@dataclass
class _PlyElement:
    name: str
    count: int
    properties: list[_PlyProperty]


def _ply_header(data: bytes) -> tuple[str, list[_PlyElement], int]:
    match = re.search(rb"end_header[ \t]*\r?\n", data[:_MAX_HEADER])
    if not data.startswith(b"ply") or data[3:4] not in (b"\n", b"\r"):
        raise _Refusal(f"not a PLY file ({describe_content(data[:64])}; a PLY file starts "
                       "with 'ply')")
    if match is None:
        raise _Refusal("damaged PLY header (no end_header line)")
    try:
        lines = data[:match.start()].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise _Refusal("damaged PLY header (bytes that are not ASCII)") from None
    fmt = None
    elements: list[_PlyElement] = []
    for number, line in enumerate(lines, 2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _PLY_FORMATS or words[2] != "1.0":
                raise _Refusal(f"damaged PLY header line {number}: {line.strip()!r}")
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(_PlyElement(words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) == 3 \
                and words[1] in _PLY_TYPES:
            elements[-1].properties.append(_PlyProperty(words[2], _PLY_TYPES[words[1]]))
        elif words[0] == "property" and elements and len(words) == 5 and words[1] == "list" \
                and words[2] in _PLY_TYPES and words[3] in _PLY_TYPES \
                and _PLY_TYPES[words[2]][0] in "iu" and _PLY_TYPES[words[3]][0] in "iu":
            elements[-1].properties.append(_PlyProperty(words[4], _PLY_TYPES[words[3]],
                                                        _PLY_TYPES[words[2]]))
        else:
            raise _Refusal(f"damaged PLY header line {number}: {line.strip()[:60]!r}")
    if fmt is None:
        raise _Refusal("damaged PLY header (no format line)")
    return fmt, elements, match.end()


def _parse_ply(data: bytes) -> tuple[np.ndarray, list[np.ndarray]]:
    fmt, elements, offset = _ply_header(data)
    names = [e.name for e in elements]
    if "vertex" not in names:
        raise _Refusal("the PLY file has no vertex element")
    vertex = elements[names.index("vertex")]
    if not {"x", "y", "z"} <= {p.name for p in vertex.properties if p.count_dtype is None}:
        raise _Refusal("the PLY vertex element lacks scalar x, y, z properties")
    values = (_ply_ascii_elements(data[offset:], elements) if fmt == "ascii"
              else _ply_binary_elements(data, offset, elements, _PLY_FORMATS[fmt]))
    points = np.column_stack([np.asarray(values["vertex"]["x"], np.float64),
                              np.asarray(values["vertex"]["y"], np.float64),
                              np.asarray(values["vertex"]["z"], np.float64)])
    polygons: list[np.ndarray] = []
    if "face" in values:
        lists = [name for name in ("vertex_indices", "vertex_index") if name in values["face"]]
        if not lists:
            raise _Refusal("the PLY face element has no vertex_indices list")
        polygons = values["face"][lists[0]]
    return points, polygons


def _ply_binary_elements(data: bytes, offset: int, elements: list[_PlyElement],
                         order: str) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for element in elements:
        if all(p.count_dtype is None for p in element.properties):
            dtype = np.dtype([(f"p{i}", order + p.dtype) for i, p in
                              enumerate(element.properties)])
            size = element.count * dtype.itemsize
            if offset + size > len(data):
                raise _Refusal(f"truncated PLY: element {element.name!r} ({element.count} × "
                               f"{dtype.itemsize} bytes) runs past the end of the file")
            records = np.frombuffer(data, dtype, element.count, offset)
            out[element.name] = {p.name: records[f"p{i}"]
                                 for i, p in enumerate(element.properties)}
            offset += size
        else:
            out[element.name], offset = _ply_binary_lists(data, offset, element, order)
    if len(data) - offset > 16 or data[offset:].strip():
        raise _Refusal(f"damaged PLY: {len(data) - offset} bytes after the last element "
                       "(an element count that does not match the data)")
    return out


def _ply_binary_lists(data: bytes, offset: int, element: _PlyElement,
                      order: str) -> tuple[dict, int]:
    """An element with list properties: equal-length lists at numpy speed, else record by
    record."""
    if element.count == 0:
        return {p.name: ([] if p.count_dtype else np.zeros(0)) for p in element.properties}, \
            offset
    fields, position = [], offset
    for i, p in enumerate(element.properties):      # the first record fixes the list lengths
        if p.count_dtype is None:
            fields.append((f"p{i}", order + p.dtype))
            position += np.dtype(p.dtype).itemsize
            continue
        size = np.dtype(p.count_dtype).itemsize
        if position + size > len(data):
            raise _Refusal(f"truncated PLY: element {element.name!r} runs past the end")
        length = int(np.frombuffer(data, order + p.count_dtype, 1, position)[0])
        if length < 0:
            raise _Refusal(f"damaged PLY: list length {length} in element {element.name!r}")
        if position + size + length * np.dtype(p.dtype).itemsize > len(data):
            raise _Refusal(f"truncated PLY: element {element.name!r} runs past the end")
        fields += [(f"n{i}", order + p.count_dtype), (f"p{i}", order + p.dtype, (length,))]
        position += size + length * np.dtype(p.dtype).itemsize
    dtype = np.dtype(fields)
    end = offset + element.count * dtype.itemsize
    if end <= len(data):
        records = np.frombuffer(data, dtype, element.count, offset)
        lengths_ok = all((records[f"n{i}"] == dtype[f"p{i}"].shape[0]).all()
                         for i, p in enumerate(element.properties) if p.count_dtype)
        if lengths_ok:
            return {p.name: ([records[f"p{i}"].reshape(element.count, -1)] if p.count_dtype
                             else records[f"p{i}"])
                    for i, p in enumerate(element.properties)}, end
    values: dict[str, list] = {p.name: [] for p in element.properties}
    view = memoryview(data)
    for _ in range(element.count):
        for p in element.properties:
            count = 1
            if p.count_dtype is not None:
                size = np.dtype(p.count_dtype).itemsize
                if offset + size > len(data):
                    raise _Refusal(f"truncated PLY: element {element.name!r} runs past the end")
                count = int(np.frombuffer(view, order + p.count_dtype, 1, offset)[0])
                if count < 0:
                    raise _Refusal(f"damaged PLY: list length {count} in element "
                                   f"{element.name!r}")
                offset += size
            size = count * np.dtype(p.dtype).itemsize
            if offset + size > len(data):
                raise _Refusal(f"truncated PLY: element {element.name!r} runs past the end")
            items = np.frombuffer(view, order + p.dtype, count, offset)
            values[p.name].append(items.tolist() if p.count_dtype else items[0])
            offset += size
    return {p.name: (_group_by_length(values[p.name]) if p.count_dtype
                     else np.asarray(values[p.name])) for p in element.properties}, offset


def _ply_ascii_elements(body: bytes, elements: list[_PlyElement]) -> dict[str, dict]:
    tokens = body.split()
    position = 0
    out: dict[str, dict] = {}

    def numbers(start: int, stop: int) -> np.ndarray:
        if stop > len(tokens):
            raise _Refusal(f"truncated PLY: element {element.name!r} needs more values than "
                           "the file holds")
        try:
            return np.array([float(t) for t in tokens[start:stop]], dtype=np.float64)
        except ValueError:
            bad = next(t for t in tokens[start:stop] if not _is_number(t))
            raise _Refusal(f"damaged PLY: {_show(bad[:20])} in element {element.name!r} is "
                           "not a number") from None

    for element in elements:
        props = element.properties
        if all(p.count_dtype is None for p in props):
            stop = position + element.count * len(props)
            table = numbers(position, stop).reshape(element.count, len(props))
            out[element.name] = {p.name: table[:, i] for i, p in enumerate(props)}
            position = stop
            continue
        if len(props) == 1 and element.count and position < len(tokens):
            # one list per record (faces): equal lengths are one reshape
            length = float(tokens[position]) if _is_number(tokens[position]) else 0.0
            width = 1 + int(length) if _is_count(length) and length > 0 else 0
            stop = position + element.count * width
            if width and stop <= len(tokens):
                table = numbers(position, stop).reshape(element.count, width)
                if (table[:, 0] == length).all():
                    out[element.name] = {props[0].name: [_indices(table[:, 1:], element)]}
                    position = stop
                    continue
        values: dict[str, list] = {p.name: [] for p in props}
        for _ in range(element.count):
            for p in props:
                if p.count_dtype is None:
                    values[p.name].append(numbers(position, position + 1)[0])
                    position += 1
                    continue
                count = numbers(position, position + 1)[0]
                if not _is_count(count):
                    raise _Refusal(f"damaged PLY: list length {count:g} in element "
                                   f"{element.name!r}")
                items = numbers(position + 1, position + 1 + int(count))
                values[p.name].append(_indices(items, element).tolist())
                position += 1 + int(count)
        out[element.name] = {p.name: (_group_by_length(values[p.name]) if p.count_dtype
                                      else np.asarray(values[p.name])) for p in props}
    if position != len(tokens):
        raise _Refusal(f"damaged PLY: {len(tokens) - position} values after the last element "
                       "(an element count that does not match the data)")
    return out


def _is_count(value: float) -> bool:
    """A list length read as a number: a whole number ≥ 0 (not NaN, not infinite)."""
    return math.isfinite(value) and value >= 0 and value == int(value)


def _indices(values: np.ndarray, element: _PlyElement) -> np.ndarray:
    """Vertex indices read as numbers: whole numbers that fit an int64 exactly."""
    if not (np.isfinite(values).all() and (np.abs(values) < 2.0 ** 53).all()
            and (values == np.round(values)).all()):
        raise _Refusal(f"damaged PLY: an index in element {element.name!r} is not a whole "
                       "number of a mesh's size")
    return values.astype(np.int64)


def _show(raw: bytes) -> str:
    """A line or token of a damaged file, for a message (undecodable bytes as \\xNN)."""
    return repr(raw.strip()[:60].decode("utf-8", "backslashreplace"))


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


# --- STL -------------------------------------------------------------------------------------

_STL_TRIANGLE = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)),
                          ("attribute", "<u2")])


def _parse_stl(data: bytes) -> tuple[np.ndarray, list[np.ndarray]]:
    if len(data) >= 84:
        count = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if len(data) == 84 + count * _STL_TRIANGLE.itemsize:
            triangles = np.frombuffer(data, _STL_TRIANGLE, count, 84)
            points = triangles["vertices"].reshape(-1, 3)
            return points, [np.arange(3 * count, dtype=np.int64).reshape(count, 3)]
    if data.lstrip().startswith(b"solid"):
        return _parse_ascii_stl(data)
    what = describe_content(data[:64])
    if what not in ("text", "binary data"):
        raise _Refusal(f"not an STL file ({what})")
    if len(data) < 84:
        raise _Refusal(f"not an STL file ({len(data)} bytes: shorter than a binary STL "
                       "header)")
    count = int(np.frombuffer(data, "<u4", 1, 80)[0])
    raise _Refusal(f"damaged binary STL: its header says {count} triangles "
                   f"({84 + count * _STL_TRIANGLE.itemsize} bytes) but the file has "
                   f"{len(data)} bytes")


def _parse_ascii_stl(data: bytes) -> tuple[np.ndarray, list[np.ndarray]]:
    points: list[list[float]] = []
    loop: list[list[float]] | None = None
    facets = 0
    ended = False
    for number, raw in enumerate(data.splitlines(), 1):
        words = raw.split()
        if not words:
            continue
        keyword = words[0]
        if ended and keyword != b"solid":
            raise _Refusal(f"damaged ASCII STL: line {number} follows endsolid")
        if keyword == b"vertex" and loop is not None and len(words) == 4:
            try:
                loop.append([float(w) for w in words[1:]])
            except ValueError:
                raise _Refusal(f"damaged ASCII STL line {number}: {_show(raw)}") from None
        elif keyword == b"outer" and loop is None:
            loop = []
        elif keyword == b"endloop" and loop is not None:
            if len(loop) != 3:
                raise _Refusal(f"damaged ASCII STL line {number}: a facet with {len(loop)} "
                               "vertices")
            points += loop
            loop = None
            facets += 1
        elif keyword == b"endsolid":
            ended = True
        elif keyword == b"solid" and loop is None:
            ended = False                           # a file may hold several solids
        elif keyword in (b"facet", b"endfacet") and loop is None:
            continue
        else:
            raise _Refusal(f"damaged ASCII STL line {number}: {_show(raw)}")
    if not ended:
        raise _Refusal("truncated ASCII STL (no endsolid line)")
    return np.asarray(points, np.float64).reshape(-1, 3), \
        [np.arange(3 * facets, dtype=np.int64).reshape(facets, 3)]


# --- OBJ -------------------------------------------------------------------------------------

def _parse_obj(data: bytes) -> tuple[np.ndarray, list[np.ndarray]]:
    """Vertices (``v``) and faces (``f``, 1-based or negative indices, ``v/vt/vn`` forms);
    other statements (normals, texture coordinates, groups, materials) are skipped."""
    if b"\x00" in data[:4096] or describe_content(data[:64]) != "text":
        raise _Refusal(f"not an OBJ file ({describe_content(data[:64])})")
    points: list[list[float]] = []
    faces: list[list[int]] = []
    for number, raw in enumerate(data.splitlines(), 1):
        words = raw.split()
        if not words or words[0].startswith(b"#"):
            continue
        try:
            if words[0] == b"v":
                if len(words) not in (4, 5, 7):     # x y z [w] or x y z r g b
                    raise ValueError
                points.append([float(w) for w in words[1:4]])
            elif words[0] == b"f":
                if len(words) < 4:
                    raise ValueError
                indices = [int(w.split(b"/")[0]) for w in words[1:]]
                if 0 in indices or max(map(abs, indices)) > 2 ** 53:
                    raise ValueError
                faces.append([i - 1 if i > 0 else len(points) + i for i in indices])
        except ValueError:
            raise _Refusal(f"damaged OBJ line {number}: {_show(raw)}") from None
    return np.asarray(points, np.float64).reshape(-1, 3), _group_by_length(faces)
