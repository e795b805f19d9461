"""The guided scan's settings (`ScanSettings`) and how the orientations are typed, Qt-free."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from devices.workflows.scan_results import MODES, ScanError
from processing.spacetime import DetectionParams


@dataclass(frozen=True)
class ScanSettings:
    """What to scan and how (degrees in, radians to the plan)."""

    mode: str = "surface"                           # surface | volume
    object: str = "sphere"                          # built-in shape or mesh file (virtual rig)
    size_mm: float = 40.0
    orientations_deg: tuple[float, ...] = (0.0, 120.0, 240.0)
    sheets: int = 256
    params: DetectionParams = field(default_factory=DetectionParams)
    volume_params: Any = None                       # processing.volume params (None: defaults)
    volume_params_path: str = ""                    # the file they came from ("" : defaults)
    voxel_mm: float = 0.1
    use_dask: bool = False                          # detect / segment on dask worker processes
    icp: bool = False
    output_folder: str = ""                         # "" → beside the session

    def check(self) -> None:
        """Raise `ScanError` naming the first setting the scan cannot take."""
        if self.mode not in MODES:
            raise ScanError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not self.orientations_deg:
            raise ScanError("choose at least one orientation")
        if not all(math.isfinite(a) for a in self.orientations_deg):
            raise ScanError(f"orientations must be finite angles, got {self.orientations_deg}")
        if len({round(a % 360.0, 6) for a in self.orientations_deg}) != \
                len(self.orientations_deg):
            raise ScanError(f"orientations {list(self.orientations_deg)} repeat an angle")
        if self.mode == "volume" and len(self.orientations_deg) != 1:
            raise ScanError("a volume scan records one orientation (the sheets enter through "
                            "the side wall); choose one angle")
        if not (isinstance(self.sheets, int) and self.sheets >= 3):
            raise ScanError(f"sheets must be an integer ≥ 3, got {self.sheets!r}")
        if not self.size_mm > 0 or not self.voxel_mm > 0:
            raise ScanError("object size and voxel size must be > 0 mm")


def parse_orientations(text: str) -> tuple[float, ...]:
    """``"0, 120, 240"`` (degrees) → angles; ``"3x"`` → 3 evenly spaced orientations.

    Raises
    ------
    ScanError
        Text that is neither.
    """
    text = text.strip()
    if text.lower().endswith("x") and text[:-1].strip().isdigit():
        count = int(text[:-1])
        if count < 1:
            raise ScanError("orientations: at least 1")
        return tuple(round(360.0 * i / count, 6) for i in range(count))
    try:
        values = tuple(float(v) for v in text.replace(";", ",").split(",") if v.strip())
    except ValueError:
        raise ScanError(f"orientations: {text!r} is not a list of angles in degrees "
                        "(e.g. 0, 120, 240) or a count (e.g. 3x)") from None
    if not values:
        raise ScanError("choose at least one orientation")
    return values
