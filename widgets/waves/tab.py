"""Wave-synthesis control tab (seed ch. 5, appendix A)."""
from __future__ import annotations

from widgets.common.workflow_tab import WorkflowTab


class WavesTab(WorkflowTab):
    key = "waves"
    title = "Wave synthesis"
    summary = ("Drive the water-wave reflectance display: choose the highlight to show "
               "(Ward α_x, α_y) and the studio synthesizes click-free stereo audio for the "
               "two actuators.")
    roles = ("audio_out", "camera")
    planned = (
        "Set α_x, α_y (or σ, ρ), the number of terms and the actuator profile.",
        "Check the frequency set for small-integer relations.",
        "Preview the predicted slope distributions, the highlight and a reflected "
        "checkerboard.",
        "Start the audio stream; change parameters while it plays without clicks.",
        "Characterise an actuator: step the drive frequency and measure the laser-spot "
        "deflection with the camera.",
    )
    seed_sections = "seed chapter 5, appendix A"
