"""Scanner calibration numerics (seed §3.4.1–3.4.3), Qt-free and device-free.

- `targets`: target definitions (``resources/targets/*.toml``) and grid point positions
- `intrinsics`: camera intrinsics from chessboard / ChArUco / circle-grid views (OpenCV)
- `dots`: the scanner's dot-grid detector with image checks and failure reasons
- `rays`: maps T_α: pixel → world and per-pixel viewing rays (Eq. 3.5)
- `sheets`: laser-line detection and the sheet model z = f(x, y, t) (Eq. 3.3–3.4)
- `triangulation`: ray/sheet intersection, the cubic of Eq. 3.5/3.6, whole frames at once
- `baseline`: pinhole camera and planar sheets, for comparison
- `calibration_file`: the ``.npz`` calibration file
"""
from processing.calibration.errors import CalibrationError

__all__ = ["CalibrationError"]
