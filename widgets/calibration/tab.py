"""Scanner calibration tab (seed §3.4.1–3.4.3)."""
from __future__ import annotations

from widgets.common.workflow_tab import WorkflowTab


class CalibrationTab(WorkflowTab):
    key = "calibration"
    title = "Scanner calibration"
    summary = ("Calibrate the fluorescent-immersion scanner through its refractive tank wall: "
               "camera intrinsics, a viewing ray per pixel, and the curved laser sheets.")
    roles = ("camera", "sheet_projector", "turntable")
    planned = (
        "Choose the target (dot grid or chessboard) and mount it on the turntable.",
        "The turntable turns the target to each orientation α; the live view shows the "
        "detected grid; capture.",
        "The laser sweeps the calibration sheets; the detected sheet/target curves are drawn.",
        "Fit per-pixel rays and the 18-coefficient sheet polynomial; inspect residual maps, "
        "per-sheet residuals and the calibrated volume in 3D.",
        "Accept to save the calibration file, or go back; validate later by scanning a sphere.",
    )
    seed_sections = "seed §3.4.1–3.4.3, §3.7.2"
