"""Parameters of the volume pipeline (seed §3.6.2), with TOML I/O.

Every step's parameters are here, the seed's values as defaults; the shipped preset
``resources/presets/volume/default.toml`` documents them.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from processing.io.files import read_toml_file


class VolumeError(ValueError):
    """Bad volume parameters, bad input for a volume reconstruction, or an empty result."""


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


@dataclass(frozen=True)
class VolumeParams:
    """Parameters of `processing.volume.pipeline.reconstruct_volume`.

    Attributes
    ----------
    threshold_fraction
        Step 1: a pixel is object where I < threshold_fraction · reference (seed: 50 %).
    reference_median_px
        Step 1: size of the median filter of the reference sheet images (odd, ≥ 1).
    reference_tolerance
        Step 1: a frame is a reference (its sheet misses the object) when its dark pixels
        exceed the fewest of any frame by at most this fraction of the image.
    reference_gap_frames
        Step 1: frames between the references and the first/last frame found to hit the
        object (its tips darken too few pixels to be found).
    lit_fraction
        Pixels darker than this fraction of the reference's bright level in every reference
        frame are outside the sheet (never lit) and never object.
    min_region_px
        Step 2: four-connected regions (dark or lit) smaller than this are inverted, per slice
        (seed: 200).
    remove_shadows
        Step 3 on (true, the seed's pipeline) or off (false: the needle shadows stay in the
        volume; for comparison — the shadow map is still made, and an object reaching the
        image edge away from the laser still refused).
    shadow_margin_px
        Step 3: columns between the object's bounding box and where shadow features count.
    shadow_gap_px
        Step 3: lit gaps of up to this many pixels do not end a dark run reaching the image
        edge (noise breaks a shadow's edge rows).
    shadow_lit_columns
        Step 3: a shadow's trace ends after this many consecutive columns whose cross-section
        is entirely lit.
    shadow_dilate_px
        Step 3: the traced cross-section is dilated by this many pixels/sheets (the fan rays
        are not exactly image rows).
    max_shadow_fraction
        Step 3: shadow features covering more than this fraction of the box's (t, v)
        cross-section mean the object itself reaches the image edge: refused.
    diffusion_iterations
        Step 3: Jacobi iterations of the 3D diffusion filling the invalid voxels.
    horizontal_min_height_px
        Step 4: dark features less than this many pixels high are removed (seed: 5).
    margin_voxels
        Step 5: voxels added around the object's box in the world grid.
    downsample
        Step 5: block-mean downsampling factor of the world volume (1: none; seed: 2).
    ray_extension
        Step 5: the ray field is continued this fraction of the image height beyond the
        calibrated pixels (an object on the turntable reaches below the target's lowest dot
        row; `processing.volume.resample.extend_rays`); an object beyond it is refused as
        larger than the calibrated volume. 0: calibrated pixels only.
    lattice_voxels
        Step 5: spacing of the lattice on which the calibration is inverted exactly
        (between lattice points the smooth correction is interpolated).
    chunk_frames
        Frames processed per block (memory and dask granularity).
    """

    threshold_fraction: float = 0.5
    reference_median_px: int = 5
    reference_tolerance: float = 0.002
    reference_gap_frames: int = 2
    lit_fraction: float = 0.2
    min_region_px: int = 200
    remove_shadows: bool = True
    shadow_margin_px: int = 2
    shadow_gap_px: int = 6
    shadow_lit_columns: int = 2
    shadow_dilate_px: int = 1
    max_shadow_fraction: float = 0.25
    diffusion_iterations: int = 200
    horizontal_min_height_px: int = 5
    margin_voxels: int = 3
    downsample: int = 1
    ray_extension: float = 0.1
    lattice_voxels: int = 16
    chunk_frames: int = 32

    def __post_init__(self) -> None:
        fractions = {"threshold_fraction": (0.0, 1.0), "reference_tolerance": (0.0, 1.0),
                     "lit_fraction": (0.0, 1.0), "max_shadow_fraction": (0.0, 1.0)}
        for name, (low, high) in fractions.items():
            value = getattr(self, name)
            self._require(name, _is_number(value) and low < value < high,
                          f"a number within ({low:g}, {high:g})")
        self._require("ray_extension", _is_number(self.ray_extension)
                      and 0.0 <= self.ray_extension <= 0.5, "a number within [0, 0.5]")
        self._require("remove_shadows", isinstance(self.remove_shadows, bool),
                      "true or false")
        self._require("reference_median_px", _is_int(self.reference_median_px)
                      and self.reference_median_px >= 1 and self.reference_median_px % 2 == 1,
                      "an odd integer ≥ 1")
        for name, low in (("min_region_px", 0), ("reference_gap_frames", 0), ("shadow_margin_px", 0), ("shadow_gap_px", 0),
                          ("shadow_lit_columns", 1), ("shadow_dilate_px", 0),
                          ("diffusion_iterations", 0), ("horizontal_min_height_px", 0),
                          ("margin_voxels", 0), ("downsample", 1), ("lattice_voxels", 2),
                          ("chunk_frames", 1)):
            self._require(name, _is_int(getattr(self, name)) and getattr(self, name) >= low,
                          f"an integer ≥ {low}")

    def _require(self, name: str, ok: bool, requirement: str) -> None:
        if not ok:
            raise VolumeError(f"parameter {name} must be {requirement}, "
                              f"got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def params_from_mapping(mapping: dict[str, Any], source: str = "parameters") -> VolumeParams:
    """Parameters from a mapping (a TOML ``[volume]`` table or the whole document)."""
    table = mapping.get("volume", mapping)
    if not isinstance(table, dict):
        raise VolumeError(f"{source}: [volume] must be a table")
    known = {f.name for f in fields(VolumeParams)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise VolumeError(f"{source}: unknown volume parameter(s) "
                          f"{', '.join(map(repr, unknown))}; known: {', '.join(sorted(known))}")
    try:
        return VolumeParams(**table)
    except VolumeError as exc:
        raise VolumeError(f"{source}: {exc}") from None


def load_volume_params(path: str | Path) -> VolumeParams:
    """Read volume parameters from a TOML file (see resources/presets/volume/)."""
    path = Path(path)
    return params_from_mapping(read_toml_file(path, "volume parameter file", VolumeError),
                               str(path))


def to_toml(params: VolumeParams) -> str:
    """The parameters as a TOML document with a ``[volume]`` table (`load_volume_params`
    reads it back)."""
    lines = ["[volume]"]
    for name, value in params.to_dict().items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, float):
            value = repr(value)
        lines.append(f"{name} = {value}")
    return "\n".join(lines) + "\n"


def default_volume_params_path() -> Path:
    """The shipped default preset."""
    return Path(__file__).resolve().parents[2] / "resources" / "presets" / "volume" \
        / "default.toml"
