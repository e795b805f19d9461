"""BRRDF measurement planning tab (seed ch. 4)."""
from __future__ import annotations

from widgets.common.workflow_tab import WorkflowTab


class BrrdfTab(WorkflowTab):
    key = "brrdf"
    title = "BRRDF planning"
    summary = ("Plan and run bispectral reflectance measurements of fluorescent materials on a "
               "sphere-on-turntable goniometer, with time estimates before anything moves.")
    roles = ("camera", "turntable", "light_filter", "camera_filter", "light_selector")
    planned = (
        "Choose the wavelength grid (λ_i 380–720 nm, λ_o 400–720 nm, 20 nm: 170 pairs).",
        "Choose the sphere geometry and the (θ_o, θ_i, φ_diff) binning.",
        "Plan a PCA-steered acquisition: dense bispectral at a few turntable angles, a few "
        "wavelength pairs elsewhere; see the number of captures and the estimated time.",
        "Run the plan on the devices (pausable, resumable) and preview renderings.",
    )
    seed_sections = "seed chapter 4"
