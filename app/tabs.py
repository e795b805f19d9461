"""The tab registry: the one place that says which workflow tabs the studio has, in order."""
from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class TabSpec:
    key: str
    title: str
    target: str            # "module:Class" of a widgets.common.workflow_tab.WorkflowTab

    def load(self):
        module_name, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module_name), attr)


TABS: tuple[TabSpec, ...] = (
    TabSpec("calibration", "Scanner calibration", "widgets.calibration.tab:CalibrationTab"),
    TabSpec("spacetime", "Space-time viewer", "widgets.spacetime.tab:SpaceTimeTab"),
    TabSpec("scan", "Guided scan", "widgets.scan.tab:ScanTab"),
    TabSpec("brrdf", "BRRDF planning", "widgets.brrdf.tab:BrrdfTab"),
    TabSpec("waves", "Wave synthesis", "widgets.waves.tab:WavesTab"),
)
