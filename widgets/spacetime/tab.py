"""Space-time viewer tab (seed §3.4.4–3.6)."""
from __future__ import annotations

from widgets.common.workflow_tab import WorkflowTab


class SpaceTimeTab(WorkflowTab):
    key = "spacetime"
    title = "Space-time viewer"
    summary = ("Watch the space-time stack form while the laser sweeps, detect the surface by "
               "its space-time gradient, and turn sweeps from several orientations into a mesh.")
    roles = ("camera", "sheet_projector", "turntable")
    planned = (
        "Run a sweep: every frame is stored in the session and shown at display rate.",
        "Move the scanline: the space-time slice S_v(u, t) grows row by row, with its "
        "gradient components and the detected surface points.",
        "Tune θ_t, θ_u, θ_α, blur, monotonicity and n_min live; detection re-runs in the "
        "background.",
        "The depth map t(u, v) grows during the sweep; triangulated points appear in 3D.",
        "Merge orientations into one mesh and export PLY/STL/OBJ and the depth map.",
    )
    seed_sections = "seed §3.4.4–3.6"
