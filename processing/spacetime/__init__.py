"""Space-time surface detection (seed §3.5.2): exact 3×3×3 median, gradient criteria,
streaming, out-of-core and dask runs, depth-map filters."""
from processing.spacetime.detection import (LAG, DetectionResult, FrameDetections,
                                            SurfaceDetector, detect_surface)
from processing.spacetime.params import DetectionError, DetectionParams, load_params

__all__ = ["LAG", "DetectionError", "DetectionParams", "DetectionResult", "FrameDetections",
           "SurfaceDetector", "detect_surface", "load_params"]
