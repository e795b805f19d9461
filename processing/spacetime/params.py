"""Detection parameters of the space-time detectors (seed §3.5.2; peak mode after Curless &
Levoy 1995), with TOML I/O."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from processing.io.atomic import atomic_write_text
from processing.io.files import read_toml_file

SEGMENT_MODES = ("discard", "fill")
#: "edge": the sheet is cut off at the surface (FIRS, seed §3.5.2); "peak": the surface shows a
#: bright line (conventional laser-stripe scanners; Curless & Levoy 1995).
DETECTION_MODES = ("edge", "peak")


class DetectionError(ValueError):
    """Bad detection parameters, bad input stacks, or a sweep where nothing was found."""


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class DetectionParams:
    """Parameters of `detect_surface` (intensities in camera counts, t in frames).

    Attributes
    ----------
    mode
        "edge" (default): the space-time gradient detector of seed §3.5.2, for a sheet that
        is cut off at the surface; "peak": the time of peak intensity per pixel, for a bright
        stripe on the surface (`processing.spacetime.peak`). theta_t, theta_u,
        theta_alpha_deg, laser_direction, blur_sigma and relit_frames are the edge
        detector's; peak_contrast and peak_half_width the peak detector's; the median and
        the depth-map filters (monotonic, n_min, segment_mode, max_jump, edge_trim) apply to
        both.
    theta_t
        A candidate is a local minimum of g_t along t with g_t < theta_t (counts/frame, < 0).
    theta_u
        Keep candidates with g_u ≤ theta_u (counts/pixel).
    theta_alpha_deg
        Keep candidates whose (g_u, g_v) makes an angle ≤ theta_alpha with the laser line
        direction in the image (angle between lines, 0–90°; 90° keeps everything).
    laser_direction
        (l_u, l_v), the laser's propagation direction in the image (normalised on use).
    median
        Apply the 3×3×3 median before the gradient.
    blur_sigma
        σ (pixels) of a Gaussian blur of each gradient image (0: none).
    monotonic
        Keep only surface points whose t strictly decreases along each scanline in the
        direction of l_u (for transparent objects; see `enforce_monotonic`).
    n_min
        Depth-map segments smaller than this are removed (0 or 1: keep all).
    segment_mode
        "discard" small segments or "fill" them from the surrounding surface.
    max_jump
        Neighbouring depth values further apart than this (frames) belong to different
        segments, and the mesh breaks there.
    edge_trim
        Remove this many outer pixel rings of every segment (silhouettes and occlusion
        boundaries, where a pixel sees two surfaces at once); 0 keeps them.
    relit_frames
        Withdraw a kept point when its pixel lights up again (above halfway between the
        levels before and after its edge) for this many consecutive frames: behind an opaque
        surface the sheet never lights the pixel's ray again, so such an edge was a shadow
        boundary or a caustic seen past the object. The pixel's later edges then count.
        0 turns it off (transparent objects relight pixels behind their surface).
    peak_contrast
        Peak mode: a pixel has a peak when its maximum over t exceeds its background (the mean
        of its frames outside the fit window) by at least this (counts, ≥ 0).
    peak_half_width
        Peak mode: the sub-frame fit uses the frames argmax ± this (1 … 8): a Gaussian, i.e.
        a parabola fitted to the log of the background-subtracted intensity, weighted by the
        squared intensity (1: the exact three-point Gaussian interpolation).
    """

    theta_t: float = -50.0
    theta_u: float = -30.0
    theta_alpha_deg: float = 85.0
    laser_direction: tuple[float, float] = (1.0, 0.0)
    median: bool = True
    blur_sigma: float = 0.0
    monotonic: bool = False
    n_min: int = 50
    segment_mode: str = "discard"
    max_jump: float = 2.0
    relit_frames: int = 3
    edge_trim: int = 1
    mode: str = "edge"
    peak_contrast: float = 30.0
    peak_half_width: int = 2

    def __post_init__(self) -> None:
        for name in ("theta_t", "theta_u", "theta_alpha_deg", "blur_sigma", "max_jump",
                     "peak_contrast"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise DetectionError(f"parameter {name} must be a finite number, got {value!r}")
        if not 0.0 <= self.theta_alpha_deg <= 90.0:
            raise DetectionError(f"parameter theta_alpha_deg must be within 0 … 90, "
                                 f"got {self.theta_alpha_deg}")
        if self.blur_sigma < 0:
            raise DetectionError(f"parameter blur_sigma must be ≥ 0, got {self.blur_sigma}")
        if self.max_jump <= 0:
            raise DetectionError(f"parameter max_jump must be > 0, got {self.max_jump}")
        direction = tuple(self.laser_direction) if isinstance(self.laser_direction,
                                                              (tuple, list)) else ()
        if len(direction) != 2 or not all(isinstance(c, (int, float)) and not isinstance(c, bool)
                                          and math.isfinite(c) for c in direction) \
                or math.hypot(*direction) == 0:
            raise DetectionError(f"parameter laser_direction must be two finite numbers, not "
                                 f"both 0, got {self.laser_direction!r}")
        object.__setattr__(self, "laser_direction", (float(direction[0]), float(direction[1])))
        self._require("n_min", _is_int(self.n_min) and self.n_min >= 0, "an integer ≥ 0")
        self._require("relit_frames", _is_int(self.relit_frames) and 0 <= self.relit_frames <= 255,
                      "an integer within 0 … 255")
        self._require("edge_trim", _is_int(self.edge_trim) and 0 <= self.edge_trim <= 16,
                      "an integer within 0 … 16")
        self._require("segment_mode", self.segment_mode in SEGMENT_MODES,
                      f"one of {SEGMENT_MODES}")
        self._require("mode", isinstance(self.mode, str) and self.mode in DETECTION_MODES,
                      f"one of {DETECTION_MODES}")
        self._require("peak_contrast", self.peak_contrast >= 0, "≥ 0")
        self._require("peak_half_width", _is_int(self.peak_half_width)
                      and 1 <= self.peak_half_width <= 8, "an integer within 1 … 8")
        for name in ("median", "monotonic"):
            self._require(name, isinstance(getattr(self, name), bool), "true or false")

    def _require(self, name: str, ok: bool, requirement: str) -> None:
        """Refuse parameter ``name`` unless ``ok``, saying what it must be and what it got."""
        if not ok:
            raise DetectionError(f"parameter {name} must be {requirement}, "
                                 f"got {getattr(self, name)!r}")

    @property
    def laser_unit(self) -> tuple[float, float]:
        lu, lv = self.laser_direction
        norm = math.hypot(lu, lv)
        return (lu / norm, lv / norm)

    def with_changes(self, **changes: Any) -> DetectionParams:
        """A copy with some parameters changed (validated)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["laser_direction"] = list(self.laser_direction)
        return data


def params_from_mapping(mapping: dict[str, Any], source: str = "parameters") -> DetectionParams:
    """Parameters from a mapping (a TOML ``[detection]`` table or the whole document)."""
    table = mapping.get("detection", mapping)
    if not isinstance(table, dict):
        raise DetectionError(f"{source}: [detection] must be a table")
    known = {f.name for f in fields(DetectionParams)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise DetectionError(f"{source}: unknown detection parameter(s) "
                             f"{', '.join(map(repr, unknown))}; "
                             f"known: {', '.join(sorted(known))}")
    values = dict(table)
    if isinstance(values.get("laser_direction"), list):
        values["laser_direction"] = tuple(values["laser_direction"])
    try:
        return DetectionParams(**values)
    except DetectionError as exc:
        raise DetectionError(f"{source}: {exc}") from None


def load_params(path: str | Path) -> DetectionParams:
    """Read detection parameters from a TOML file (see resources/presets/detection/)."""
    path = Path(path)
    mapping = read_toml_file(path, "detection parameter file", DetectionError)
    return params_from_mapping(mapping, str(path))


def save_params(params: DetectionParams, path: str | Path) -> Path:
    """Write ``params`` to ``path`` as a whole ``[detection]`` table (mode included), atomically;
    `load_params` and ``--params`` read it back equal. Raises `WriteError` naming the file."""
    import tomli_w

    text = ("# Detection parameters of Light Transport Studio (seed §3.5.2; peak mode after "
            "Curless & Levoy 1995).\n# Intensities in camera counts, t in frames; see "
            "resources/presets/detection/.\n" + tomli_w.dumps({"detection": params.to_dict()}))
    return atomic_write_text(path, text)


def default_params_path(mode: str = "edge") -> Path:
    """The shipped preset of a detection mode: ``default.toml`` (edge) or ``peak.toml``."""
    if mode not in DETECTION_MODES:
        raise DetectionError(f"detection mode must be one of {DETECTION_MODES}, got {mode!r}")
    return Path(__file__).resolve().parents[2] / "resources" / "presets" / "detection" \
        / ("default.toml" if mode == "edge" else f"{mode}.toml")
