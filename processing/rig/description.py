"""A rig description (TOML) → tank walls, camera, projector: the true geometry of the rig.

Every field has a default (``resources/rigs/default.toml``); a rig file overrides some. The
parsed rig is a plain nested dict (JSON-able, stored in sessions); `RigGeometry` builds the
optics objects from it for a camera resolution and a scan mode.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from processing.io.files import read_toml_file
from processing.optics.camera import PinholeCamera, rotation_from_angles
from processing.optics.projector import GalvoProjector
from processing.optics.refraction import PlanarWall

DEFAULT_RIG_FILE = Path(__file__).resolve().parents[2] / "resources" / "rigs" / "default.toml"
MODES = ("surface", "volume")


class RigError(ValueError):
    """A rig description is unreadable or has a bad field (the message names it)."""


def default_rig() -> dict[str, Any]:
    """The default rig as a nested dict."""
    return _read_toml(DEFAULT_RIG_FILE)


def _read_toml(path: Path) -> dict[str, Any]:
    return read_toml_file(path, "rig file", RigError)


def _merge(base: dict[str, Any], override: dict[str, Any], where: str) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in override.items():
        if key not in base:
            raise RigError(f"{where}: unknown field {key!r}; expected one of "
                           f"{', '.join(sorted(base))}")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise RigError(f"{where}.{key}: must be a table, got {value!r}")
            out[key] = _merge(base[key], value, f"{where}.{key}")
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_rig(source: str | Path | dict[str, Any] | None = None) -> dict[str, Any]:
    """The full rig: defaults overridden by a rig file (path) or mapping; validated.

    Raises
    ------
    RigError
        Unknown field, bad value or unreadable file (the message names file and field).
    """
    where = "rig"
    if source is None:
        override: dict[str, Any] = {}
    elif isinstance(source, dict):
        override = source
    else:
        where = str(source)
        override = _read_toml(Path(source))
    rig = _merge(default_rig(), override, where)
    _validate(rig, where)
    return rig


def _number(rig: dict, section: str, key: str, where: str, *, low: float | None = None,
            positive: bool = False) -> float:
    value = rig[section][key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise RigError(f"{where}: [{section}].{key} must be a number, got {value!r}")
    if positive and not value > 0:
        raise RigError(f"{where}: [{section}].{key} must be > 0, got {value!r}")
    if low is not None and value < low:
        raise RigError(f"{where}: [{section}].{key} must be >= {low}, got {value!r}")
    return float(value)


def _vector(value: Any, length: int, name: str, where: str) -> list[float]:
    if (not isinstance(value, list) or len(value) != length
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise RigError(f"{where}: {name} must be a list of {length} numbers, got {value!r}")
    return [float(v) for v in value]


def _validate(rig: dict[str, Any], where: str) -> None:
    _vector(rig["tank"]["inner_size_mm"], 3, "[tank].inner_size_mm", where)
    for key in ("wall_thickness_mm",):
        _number(rig, "tank", key, where, low=0.0)
    for section, key in (("tank", "floor_y_mm"), ("camera", "yaw_deg"),
                         ("camera", "pitch_deg"), ("camera", "roll_deg")):
        _number(rig, section, key, where)
    for key in ("object_albedo", "background_albedo"):
        _number(rig, "optics", key, where, low=0.0)
    for section, key in (("tank", "n_glass"), ("liquid", "n_surface"), ("liquid", "n_volume"),
                         ("camera", "focal_length_mm"), ("camera", "sensor_width_mm"),
                         ("sheet", "thickness_mm"), ("sheet", "reference_exposure_s"),
                         ("camera", "full_well_e")):
        _number(rig, section, key, where, positive=True)
    for key in ("matched_wavelength_nm", "emission_wavelength_nm"):
        _number(rig, "liquid", key, where, positive=True)
    _number(rig, "liquid", "index_mismatch_per_nm", where)
    if not abs(emission_index_ratio(rig)) < 0.2:
        raise RigError(f"{where}: [liquid] index mismatch {emission_index_ratio(rig):+.3f} is "
                       "beyond a near-matched liquid (|Δn| < 0.2): check index_mismatch_per_nm")
    for section, key in (("liquid", "attenuation_per_mm"), ("sheet", "peak_electrons"),
                         ("optics", "longpass_leak"), ("optics", "ambient_electrons"),
                         ("optics", "dark_electrons"), ("camera", "read_noise_e")):
        _number(rig, section, key, where, low=0.0)
    _vector(rig["camera"]["position_mm"], 3, "[camera].position_mm", where)
    _vector(rig["camera"]["distortion"], 5, "[camera].distortion", where)
    for mode in MODES:
        table = rig["projector"].get(mode)
        if not isinstance(table, dict):
            raise RigError(f"{where}: [projector.{mode}] is missing")
        _vector(table["position_mm"], 3, f"[projector.{mode}].position_mm", where)
        _vector(table["aim_mm"], 3, f"[projector.{mode}].aim_mm", where)
        _number({f"projector.{mode}": table}, f"projector.{mode}", "fan_half_angle_deg", where,
                positive=True)


def emission_index_ratio(rig: dict[str, Any]) -> float:
    """Δn: the object's index over the liquid's at the emission wavelength, minus 1.

    The liquid is matched to the glass at ``matched_wavelength_nm`` (the laser line); the
    mismatch grows linearly with the wavelength distance of the fluorescence from it,
    Δn = ``index_mismatch_per_nm`` · |``emission_wavelength_nm`` − ``matched_wavelength_nm``|
    (seed §3.4.1, §3.7). A viewing ray crossing into the object refracts with relative index
    1 + Δn (Snell), and with 1 / (1 + Δn) when it leaves.
    """
    liquid = rig["liquid"]
    return float(liquid["index_mismatch_per_nm"]) * abs(
        float(liquid["emission_wavelength_nm"]) - float(liquid["matched_wavelength_nm"]))


@dataclass(frozen=True)
class TankBox:
    """The liquid volume: an axis-aligned box (inner faces of the walls)."""

    low_mm: np.ndarray
    high_mm: np.ndarray

    def exit_distance(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance along each ray (starting inside the box) to where it leaves the liquid."""
        with np.errstate(divide="ignore", invalid="ignore"):
            to_high = (self.high_mm - origins) / directions
            to_low = (self.low_mm - origins) / directions
        far = np.where(directions > 0, to_high, np.where(directions < 0, to_low, np.inf))
        return np.min(far, axis=-1)

    def contains(self, points: np.ndarray, margin: float = 1e-6) -> np.ndarray:
        return np.all((points >= self.low_mm - margin) & (points <= self.high_mm + margin),
                      axis=-1)


class RigGeometry:
    """The rig's optics for one camera resolution and scan mode.

    Attributes: ``tank`` (`TankBox`), ``front_wall`` and ``projector_wall``
    (`PlanarWall`), ``camera`` (`PinholeCamera`), ``projector`` (`GalvoProjector`),
    ``n_liquid``, ``sheet_sigma_mm`` and the radiometric constants of the rig.
    """

    def __init__(self, rig: dict[str, Any], width: int, height: int, mode: str):
        if mode not in MODES:
            raise RigError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        self.rig, self.mode = rig, mode
        tank = rig["tank"]
        size = np.asarray(tank["inner_size_mm"], float)
        floor = float(tank["floor_y_mm"])
        self.tank = TankBox(np.array([-size[0] / 2, floor, -size[2] / 2]),
                            np.array([size[0] / 2, floor + size[1], size[2] / 2]))
        thickness, n_glass = float(tank["wall_thickness_mm"]), float(tank["n_glass"])
        self.front_wall = PlanarWall((0.0, 0.0, float(self.tank.low_mm[2])), (0.0, 0.0, 1.0),
                                     thickness, n_glass)
        self.side_wall = PlanarWall((float(self.tank.high_mm[0]), 0.0, 0.0), (-1.0, 0.0, 0.0),
                                    thickness, n_glass)
        self.n_liquid = float(rig["liquid"]["n_surface" if mode == "surface" else "n_volume"])
        self.attenuation_per_mm = float(rig["liquid"]["attenuation_per_mm"])
        self.camera = self._camera(rig["camera"], width, height)
        table = rig["projector"][mode]
        position = np.asarray(table["position_mm"], float)
        aim = np.asarray(table["aim_mm"], float) - position
        wall = self.front_wall if mode == "surface" else self.side_wall
        box = tuple(tuple(float(v) for v in corner)
                    for corner in (self.tank.low_mm, self.tank.high_mm))
        self.projector = GalvoProjector(tuple(position), math.atan2(aim[0], aim[2]),
                                        math.radians(float(table["fan_half_angle_deg"])), wall,
                                        liquid_box_mm=box)
        sheet = rig["sheet"]
        self.sheet_sigma_mm = float(sheet["thickness_mm"]) / 4.0   # 1/e² full width = 4σ
        self.peak_electrons = float(sheet["peak_electrons"])
        self.reference_exposure_s = float(sheet["reference_exposure_s"])
        self.optics = dict(rig["optics"])
        # the fan-spreading reference: projector to the turntable axis
        self.reference_path_mm = float(np.linalg.norm(position - np.array([0.0, position[1], 0.0])))

    @staticmethod
    def _camera(table: dict[str, Any], width: int, height: int) -> PinholeCamera:
        pixel_mm = float(table["sensor_width_mm"]) / width
        focal_px = float(table["focal_length_mm"]) / pixel_mm
        rotation = rotation_from_angles(math.radians(table["yaw_deg"]),
                                        math.radians(table["pitch_deg"]),
                                        math.radians(table["roll_deg"]))
        return PinholeCamera(width, height, focal_px, focal_px, (width - 1) / 2.0,
                             (height - 1) / 2.0, tuple(float(v) for v in table["distortion"]),
                             rotation, np.asarray(table["position_mm"], float))

    def to_json(self) -> dict[str, Any]:
        """The true geometry, as stored in a simulated session."""
        return {"mode": self.mode, "n_liquid": self.n_liquid,
                "tank": {"low_mm": self.tank.low_mm.tolist(), "high_mm": self.tank.high_mm.tolist()},
                "front_wall": _wall_json(self.front_wall),
                "camera": self.camera.to_json(), "projector": self.projector.to_json(),
                "sheet_sigma_mm": self.sheet_sigma_mm,
                "attenuation_per_mm": self.attenuation_per_mm}


def _wall_json(wall: PlanarWall) -> dict[str, Any]:
    return {"inner_point": list(wall.inner_point), "normal": list(wall.normal),
            "thickness_mm": wall.thickness_mm, "n_glass": wall.n_glass}
