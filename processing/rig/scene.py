"""What is in the tank: the rig, the mounted object or calibration target, mode, artifacts.

`SceneSetup` is immutable and JSON-able (stored in sessions and device profiles); its `key`
identifies it for the renderer's caches.

Volume mode extras: ``inclusions`` (the count of opaque inclusion spheres of the ``needles``
artifact, seed §3.6.2; 0 with ``needles`` means the historical 6) and ``index_mismatch`` (the
liquid matches the glass at the laser line only, so the fluorescence the camera sees refracts
at every crossing of the object: seed §3.7, `processing.rig.description.emission_index_ratio`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
import pyvista as pv

from processing.rig.catalog import ARTIFACTS
from processing.rig.description import MODES, RigError, load_rig
from processing.rig.shapes import mount_object, rotate_on_turntable
from processing.rig.target import CalibrationTarget

DEFAULT_OBJECT = "sphere"
DEFAULT_SIZE_MM = 40.0
DEFAULT_INCLUSIONS = 6      # inclusion spheres of the needles artifact when no count is given
#: Radii (mm) of explicit-count inclusions: bubbles/particles large enough that their needle
#: shadows cross the pipeline's 50 % threshold in the liquid beyond the object at ~0.3 mm px
EXPLICIT_INCLUSION_RADII_MM = (0.8, 1.5)


@dataclass(frozen=True, eq=False)
class SceneSetup:
    """The rig (full nested dict), what is mounted, the scan mode, artifacts and seed.

    ``target`` set: the calibration target is mounted instead of ``object``.
    """

    rig: dict[str, Any] = field(default_factory=load_rig)
    object: str = DEFAULT_OBJECT
    size_mm: float = DEFAULT_SIZE_MM
    mode: str = "surface"
    artifacts: tuple[str, ...] = ()
    seed: int = 0
    target: CalibrationTarget | None = None
    inclusions: int = 0
    index_mismatch: bool = False

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise RigError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        unknown = sorted(set(self.artifacts) - set(ARTIFACTS))
        if unknown:
            raise RigError(f"unknown artifact {unknown[0]!r}; artifacts: {', '.join(ARTIFACTS)}")
        if not (isinstance(self.size_mm, (int, float)) and self.size_mm > 0):
            raise RigError(f"size_mm must be a positive number, got {self.size_mm!r}")
        if (isinstance(self.inclusions, bool) or not isinstance(self.inclusions, int)
                or self.inclusions < 0):
            raise RigError(f"inclusions must be a count >= 0, got {self.inclusions!r}")
        if not isinstance(self.index_mismatch, bool):
            raise RigError(f"index_mismatch must be true or false, got {self.index_mismatch!r}")
        object.__setattr__(self, "artifacts", tuple(sorted(set(self.artifacts))))

    @property
    def inclusion_count(self) -> int:
        """Inclusion spheres in the object: none without the ``needles`` artifact."""
        if "needles" not in self.artifacts or self.target is not None:
            return 0
        return self.inclusions or DEFAULT_INCLUSIONS

    def with_changes(self, **changes: Any) -> SceneSetup:
        return replace(self, **changes)

    @property
    def label(self) -> str:
        return f"target:{self.target.kind}" if self.target else self.object

    def to_json(self) -> dict[str, Any]:
        return {"rig": self.rig, "object": self.object, "size_mm": self.size_mm,
                "mode": self.mode, "artifacts": list(self.artifacts), "seed": self.seed,
                "target": self.target.to_json() if self.target else None,
                "inclusions": self.inclusions, "index_mismatch": self.index_mismatch}

    def camera_settings(self) -> dict[str, Any]:
        """The sim-camera profile settings that rebuild this scene (stored in sessions)."""
        settings: dict[str, Any] = {"seed": self.seed, "rig": self.rig, "object": self.object,
                                    "size_mm": self.size_mm, "mode": self.mode,
                                    "artifacts": list(self.artifacts),
                                    "inclusions": self.inclusions,
                                    "index_mismatch": self.index_mismatch}
        if self.target is not None:
            settings["target"] = self.target.kind
        return settings

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SceneSetup:
        target = data.get("target")
        return cls(rig=load_rig(data.get("rig") or {}), object=data.get("object", DEFAULT_OBJECT),
                   size_mm=float(data.get("size_mm", DEFAULT_SIZE_MM)),
                   mode=data.get("mode", "surface"),
                   artifacts=tuple(data.get("artifacts", ())), seed=int(data.get("seed", 0)),
                   target=CalibrationTarget(**target) if target else None,
                   inclusions=data.get("inclusions", 0),
                   index_mismatch=data.get("index_mismatch", False))

    @property
    def key(self) -> str:
        return json.dumps(self.to_json(), sort_keys=True, separators=(",", ":"))

    # geometry ------------------------------------------------------------------------------
    def mounted_mesh(self) -> pv.PolyData:
        """The mounted object (or target) at turntable angle 0, world millimetres."""
        return _mounted_mesh(self.object, float(self.size_mm),
                             json.dumps(self.target.to_json()) if self.target else "").copy()

    def world_mesh(self, angle_rad: float) -> pv.PolyData:
        """The mounted object turned with the table to ``angle_rad``."""
        return rotate_on_turntable(self.mounted_mesh(), angle_rad)


@lru_cache(maxsize=8)
def _mounted_mesh(object_spec: str, size_mm: float, target_json: str) -> pv.PolyData:
    if target_json:
        return CalibrationTarget(**json.loads(target_json)).mesh()
    return mount_object(object_spec, size_mm)


def inclusion_spheres(setup: SceneSetup, count: int | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Opaque inclusions (centres at angle 0, radii) in the object (seed §3.6.2).

    With an explicit ``setup.inclusions`` count each sphere (radius 0.8–1.5 mm,
    `EXPLICIT_INCLUSION_RADII_MM`: a bubble or particle whose needle shadow darkens the
    liquid beyond the object below half the sheet) lies wholly inside the object (drawn in
    its bounding box, kept where the sphere is at least its radius + 0.2 mm inside the mesh),
    so a non-convex object (torus, cylinders) holds them all; without one (the ``needles``
    artifact alone) the historical 6 small ones (0.25–0.5 mm) draw in the bounding box's
    central part, as before (frames of existing scenes unchanged).
    """
    rng = np.random.default_rng([int(setup.seed), 3])
    mesh = setup.mounted_mesh()
    low, high = np.asarray(mesh.bounds[0::2]), np.asarray(mesh.bounds[1::2])
    centre, half = (low + high) / 2, (high - low) / 2
    if count is None and setup.inclusions > 0:
        return _inclusions_inside(mesh, setup.inclusions, rng, low, high)
    count = DEFAULT_INCLUSIONS if count is None else count
    points = centre + rng.uniform(-0.45, 0.45, (count, 3)) * half
    radii = rng.uniform(0.25, 0.5, count)
    return points, radii


def _inclusions_inside(mesh: pv.PolyData, count: int, rng: np.random.Generator,
                       low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import vtk

    distance = vtk.vtkImplicitPolyDataDistance()
    distance.SetInput(mesh)
    centres: list[np.ndarray] = []
    radii: list[float] = []
    for _ in range(200):                       # rounds of candidates; a solid fills them fast
        points = rng.uniform(low, high, (64, 3))
        sizes = rng.uniform(*EXPLICIT_INCLUSION_RADII_MM, 64)
        for point, radius in zip(points, sizes):
            if distance.EvaluateFunction(point.tolist()) < -(radius + 0.2):
                centres.append(point)
                radii.append(float(radius))
                if len(centres) == count:
                    return np.array(centres), np.array(radii)
    raise RigError(f"cannot place {count} inclusions inside the object (too thin?)")
