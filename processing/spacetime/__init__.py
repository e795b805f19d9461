"""Space-time surface detection (seed §3.5.2): exact 3×3×3 median, gradient criteria,
streaming, out-of-core and dask runs, depth-map filters.

The names below load their module on first use (PEP 562), so importing a light submodule
(``processing.spacetime.params`` for the command line's choices) does not import the
detector, OpenCV and scipy with it."""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_HOMES = {"LAG": "detection", "DetectionResult": "detection", "FrameDetections": "detection",
          "SurfaceDetector": "detection", "detect_surface": "detection",
          "DetectionError": "params", "DetectionParams": "params", "load_params": "params"}

__all__ = sorted(_HOMES)

if TYPE_CHECKING:
    from processing.spacetime.detection import (LAG, DetectionResult, FrameDetections,
                                                SurfaceDetector, detect_surface)
    from processing.spacetime.params import DetectionError, DetectionParams, load_params


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value
