"""Calibration targets: their definitions (TOML) and the positions of their grid points.

A target is a planar pattern with a regular grid of features: dots (the scanner target of
seed §3.4.2), chessboard inner corners, ChArUco inner corners, symmetric or asymmetric circle
grids. Grid points are numbered row by row; point ``(r, c)`` of a rectangular grid sits at
``(c · pitch, r · pitch)`` in the target plane (asymmetric grids: ``((2c + r mod 2) · pitch / 2,
r · pitch / 2)``, OpenCV's convention).

For the scanner, the target stands on the turntable. At turntable angle α its points are
the α = 0 points rotated about the turntable axis +y (right-handed, `rotation_about_y`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.calibration.errors import CalibrationError
from processing.io.files import read_toml_file

KINDS = ("dots", "chessboard", "charuco", "circles", "acircles")
MAX_GRID_POINTS = 1000            # per row or column: beyond that a file is damaged
TARGETS_DIR = Path(__file__).resolve().parents[2] / "resources" / "targets"


@dataclass(frozen=True)
class TargetMount:
    """Where a scanner target sits on the turntable at α = 0 (world frame, mm).

    The grid centre is at ``(0, centre_height_mm, offset_z_mm)``; the target plane is
    perpendicular to z (facing the camera). A plate printed (or drilled) through both faces
    has its back face ``thickness_mm`` behind the front one: at |α| > 90° the camera sees the
    back face, whose grid is at ``offset_z_mm + thickness_mm`` before the rotation.
    """

    centre_height_mm: float = 50.0
    offset_z_mm: float = -20.0
    thickness_mm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("centre_height_mm", "offset_z_mm", "thickness_mm"):
            if not _is_number(getattr(self, name)):
                raise CalibrationError(f"target mount: {name} must be a finite number, "
                                       f"not {getattr(self, name)!r}")
        if self.thickness_mm < 0:
            raise CalibrationError(f"target mount: thickness_mm must be ≥ 0, "
                                   f"not {self.thickness_mm!r}")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


@dataclass(frozen=True)
class TargetDefinition:
    """A planar calibration pattern.

    Parameters
    ----------
    name
        Identifier (the TOML file's stem for built-in targets).
    kind
        One of ``dots``, ``chessboard``, ``charuco``, ``circles``, ``acircles``.
    rows, cols
        Grid points per column and per row (inner corners for chessboard and ChArUco).
    pitch_mm
        Grid spacing (square size; circle spacing within a row for ``acircles``).
    marker_mm, dictionary
        ChArUco marker side and ArUco dictionary name (``DICT_4X4_50`` …).
    dot_diameter_mm, dark_dots
        Dot and circle targets: dot size and whether dots are darker than the background.
    mount
        Scanner targets: placement on the turntable.
    """

    name: str
    kind: str
    rows: int
    cols: int
    pitch_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None
    dot_diameter_mm: float | None = None
    dark_dots: bool = True
    description: str = ""
    mount: TargetMount = field(default_factory=TargetMount)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise CalibrationError(f"target {self.name!r}: kind must be one of {', '.join(KINDS)},"
                                   f" not {self.kind!r}")
        for name in ("rows", "cols"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) \
                    or not 2 <= value <= MAX_GRID_POINTS:
                raise CalibrationError(f"target {self.name!r}: {name} must be an integer "
                                       f"2 … {MAX_GRID_POINTS}, not {value!r}")
        if not (_is_number(self.pitch_mm) and self.pitch_mm > 0):
            raise CalibrationError(f"target {self.name!r}: pitch_mm must be > 0, "
                                   f"not {self.pitch_mm!r}")
        for name in ("marker_mm", "dot_diameter_mm"):
            value = getattr(self, name)
            if value is not None and not (_is_number(value) and value > 0):
                raise CalibrationError(f"target {self.name!r}: {name} must be > 0, "
                                       f"not {value!r}")
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise CalibrationError(f"target {self.name!r}: {name} must be a string, "
                                       f"not {getattr(self, name)!r}")
        if self.dictionary is not None and not isinstance(self.dictionary, str):
            raise CalibrationError(f"target {self.name!r}: dictionary must be a name like "
                                   f"DICT_4X4_50, not {self.dictionary!r}")
        if not isinstance(self.dark_dots, bool):
            raise CalibrationError(f"target {self.name!r}: dark_dots must be true or false, "
                                   f"not {self.dark_dots!r}")
        if not isinstance(self.mount, TargetMount):
            raise CalibrationError(f"target {self.name!r}: mount must be a TargetMount")
        if self.kind == "charuco":
            if self.marker_mm is None or not 0 < self.marker_mm < self.pitch_mm:
                raise CalibrationError(f"target {self.name!r}: a ChArUco board needs marker_mm "
                                       f"between 0 and pitch_mm ({self.pitch_mm}), "
                                       f"not {self.marker_mm!r}")
            if self.dictionary is None:
                raise CalibrationError(f"target {self.name!r}: a ChArUco board needs a "
                                       "dictionary (e.g. DICT_4X4_50)")

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's pattern size ``(points per row, points per column)``."""
        return (self.cols, self.rows)

    @property
    def point_count(self) -> int:
        return self.rows * self.cols

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: dict[str, Any], source: str = "target") -> "TargetDefinition":
        """Build from a parsed TOML/JSON table; unknown keys are refused."""
        if not isinstance(data, dict):
            raise CalibrationError(f"{source}: a target definition must be a table")
        data = dict(data)
        mount = data.pop("mount", {}) or {}
        if not isinstance(mount, dict):
            raise CalibrationError(f"{source}: [mount] must be a table, not {mount!r}")
        known = {f for f in cls.__dataclass_fields__ if f != "mount"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CalibrationError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}")
        mount_unknown = sorted(set(mount) - set(TargetMount.__dataclass_fields__))
        if mount_unknown:
            raise CalibrationError(f"{source}: unknown mount key(s) "
                                   f"{', '.join(map(repr, mount_unknown))}")
        missing = sorted({"name", "kind", "rows", "cols", "pitch_mm"} - set(data))
        if missing:
            raise CalibrationError(f"{source}: missing key(s) {', '.join(missing)}")
        try:
            return cls(**data, mount=TargetMount(**mount))
        except CalibrationError as exc:
            raise CalibrationError(f"{source}: {exc}") from None


def builtin_targets() -> dict[str, Path]:
    """Built-in target definitions: name → TOML file in ``resources/targets``."""
    return {path.stem: path for path in sorted(TARGETS_DIR.glob("*.toml"))}


def load_target(name_or_path: str | Path) -> TargetDefinition:
    """Read a target definition: a built-in name (``dots-10mm``) or a TOML file path."""
    path = builtin_targets().get(str(name_or_path), Path(name_or_path))
    if not path.exists():
        raise CalibrationError(f"target {str(name_or_path)!r} is neither a built-in target "
                               f"({', '.join(builtin_targets())}) nor a file")
    data = read_toml_file(path, "target definition", CalibrationError)
    return TargetDefinition.from_mapping(data, str(path))


def board_points(target: TargetDefinition) -> np.ndarray:
    """Grid points in the target plane, ``(rows · cols, 3)`` mm, z = 0, row by row."""
    rows, cols = np.mgrid[0:target.rows, 0:target.cols]
    if target.kind == "acircles":
        x = (2 * cols + rows % 2) * target.pitch_mm / 2
        y = rows * target.pitch_mm / 2
    else:
        x, y = cols * target.pitch_mm, rows * target.pitch_mm
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]).astype(np.float64)


def rotation_about_y(angle_rad: float) -> np.ndarray:
    """Right-handed rotation by ``angle_rad`` about +y (the turntable axis), 3 × 3."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def grid_world_points(target: TargetDefinition, angle_rad: float, *,
                      image_right_is_world_minus_x: bool = True) -> np.ndarray:
    """World positions (mm) of a scanner target's grid points at turntable angle α.

    The points are returned as ``(rows, cols, 3)`` in *image order*: row 0 is the top row
    (largest world y), column 0 the leftmost point as the camera sees it. The camera looks
    along +z with world y up, so image right is world −x (``image_right_is_world_minus_x``;
    pass False for a mirrored camera). The target is centred on the turntable axis at α = 0
    and placed by ``target.mount``; it is rotated about +y by α.

    Raises
    ------
    CalibrationError
        If the target is seen edge-on (|cos α| < 0.1): its grid cannot be ordered.
    """
    if not math.isfinite(angle_rad):
        raise CalibrationError(f"angle_rad must be finite, not {angle_rad!r}")
    if abs(math.cos(angle_rad)) < 0.1:
        raise CalibrationError(f"the target is seen edge-on at {math.degrees(angle_rad):.1f}°: "
                               "use orientations facing the camera (e.g. 0° and 180°)")
    local = board_points(target).reshape(target.rows, target.cols, 3)
    centre = local.reshape(-1, 3).mean(axis=0)
    x_local = local[..., 0] - centre[0]
    y_local = centre[1] - local[..., 1]          # row 0 on top
    # In-plane horizontal axis at α is R_y(α)·(1, 0, 0), whose world x is cos α; the columns
    # run towards image right, i.e. towards world −x (or +x for a mirrored camera).
    toward_right = -1.0 if image_right_is_world_minus_x else 1.0
    x_local = x_local * toward_right * math.copysign(1.0, math.cos(angle_rad))
    face_z = target.mount.offset_z_mm
    if math.cos(angle_rad) < 0:                  # the back face turned towards the camera
        face_z += target.mount.thickness_mm
    points = np.stack([x_local, y_local + target.mount.centre_height_mm,
                       np.full_like(x_local, face_z)], axis=-1)
    return points @ rotation_about_y(angle_rad).T


def target_plane(target: TargetDefinition, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The plane of the grid the camera sees at α: a point on it and its unit normal (mm)."""
    points = grid_world_points(target, angle_rad)
    normal = rotation_about_y(angle_rad) @ np.array([0.0, 0.0, 1.0])
    return points.reshape(-1, 3).mean(axis=0), normal


def definition_from_rig_target(data: dict[str, Any]) -> TargetDefinition:
    """The definition of the virtual rig's target (``processing.rig.target.CalibrationTarget``
    as JSON, e.g. a simulated session's ``ground_truth.target``).

    The rig's plate: features on a ``pitch_mm`` grid ``margin_mm`` inside the plate, which
    stands on the turntable (y = 0) with its front face ``offset_mm`` in front of the axis.
    Dots: ``columns × rows`` dots. Chessboard: ``(columns − 1) × (rows − 1)`` squares, so
    ``(columns − 2) × (rows − 2)`` inner corners. Either grid is centred on the axis at
    height ``margin_mm + (rows − 1) · pitch_mm / 2``.
    """
    try:
        kind = str(data["kind"])
        pitch, columns, rows = float(data["pitch_mm"]), int(data["columns"]), int(data["rows"])
        margin, offset = float(data["margin_mm"]), float(data["offset_mm"])
        thickness = float(data["thickness_mm"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"rig target description incomplete or invalid: {exc}") from None
    mount = TargetMount(centre_height_mm=margin + (rows - 1) * pitch / 2,
                        offset_z_mm=-offset, thickness_mm=thickness)
    if kind == "dots":
        return TargetDefinition(name=f"rig-dots-{columns}x{rows}-{pitch:g}mm", kind="dots",
                                rows=rows, cols=columns, pitch_mm=pitch,
                                dot_diameter_mm=float(data.get("dot_diameter_mm") or 0) or None,
                                dark_dots=True, mount=mount,
                                description="the virtual rig's dot target")
    if kind == "chessboard":
        return TargetDefinition(name=f"rig-chessboard-{columns - 1}x{rows - 1}-{pitch:g}mm",
                                kind="chessboard", rows=rows - 2, cols=columns - 2,
                                pitch_mm=pitch, mount=mount,
                                description="the virtual rig's chessboard target")
    raise CalibrationError(f"rig target kind must be dots or chessboard, not {kind!r}")
