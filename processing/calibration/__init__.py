"""Scanner calibration numerics (seed §3.4.1–3.4.3), Qt-free and device-free.

- `targets`: target definitions (``resources/targets/*.toml``) and grid point positions
- `intrinsics`: camera intrinsics from chessboard / ChArUco / circle-grid views (OpenCV)
- `dots`: the scanner's dot-grid detector with image checks and failure reasons
- `rays`: maps T_α: pixel → world and per-pixel viewing rays (Eq. 3.5)
- `sheets`: laser-line detection and the sheet model z = f(x, y, t) (Eq. 3.3–3.4)
- `triangulation`: ray/sheet intersection, the cubic of Eq. 3.5/3.6, whole frames at once
- `baseline`: pinhole camera and planar sheets, for comparison
- `captures`: the calibration captures per orientation, grouped from session records or an
  in-memory run
- `sheet_range`: the sheets that cross the target, from a coarse probe
- `scanner_fit`: the fit of viewing rays and sheets from the captures, stage by stage
- `session_fit`: a recorded session fitted into a calibration file, and its report
- `calibration_file`: the ``.npz`` calibration file
"""
from processing.calibration.errors import CalibrationError

__all__ = ["CalibrationError"]
