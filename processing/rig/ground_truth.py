"""What a simulated session knows to be true: mesh, camera, wall, projector, sheets, target.

`ground_truth_attributes` is stored in the session's attributes (``ground_truth``) and
`write_ground_truth_mesh` writes ``ground_truth.ply``; from the stored rig, the true viewing
ray of every pixel in the liquid (`true_viewing_rays`) and the true sheet surfaces
(`true_sheet_points`) can be recomputed — what the calibration workflow is measured against.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from processing.io.atomic import atomic_path
from processing.optics.refraction import cross_wall
from processing.rig.description import RigGeometry, emission_index_ratio
from processing.rig.scene import SceneSetup, inclusion_spheres
from processing.rig.shapes import CYLINDERS, turntable_rotation

GROUND_TRUTH_MESH = "ground_truth.ply"


def ground_truth_attributes(setup: SceneSetup, width: int, height: int, *,
                            angles_rad: list[float], sheet_count: int,
                            galvo_range_rad: tuple[float, float]) -> dict[str, Any]:
    """JSON-able true geometry of a simulated acquisition.

    Turntable angle α turns ``ground_truth.ply`` (stored at α = 0) by `turntable_rotation`;
    sheet index k has galvo angle ``first + (last − first) · k / (sheet_count − 1)``.
    """
    geometry = RigGeometry(setup.rig, width, height, setup.mode)
    low = np.asarray(setup.mounted_mesh().bounds[0::2])
    high = np.asarray(setup.mounted_mesh().bounds[1::2])
    data: dict[str, Any] = {
        "setup": setup.to_json(), "geometry": geometry.to_json(),
        "mesh_file": GROUND_TRUTH_MESH, "mesh_frame": "world at turntable angle 0 (mm)",
        "mesh_bounds_mm": {"low": low.tolist(), "high": high.tolist()},
        "turntable": {"axis": [0.0, 1.0, 0.0], "angles_rad": list(map(float, angles_rad)),
                      "rotations": [turntable_rotation(a).tolist() for a in angles_rad]},
        "sheets": {"sheet_count": int(sheet_count),
                   "galvo_range_rad": [float(galvo_range_rad[0]), float(galvo_range_rad[1])],
                   "sheet_sigma_mm": geometry.sheet_sigma_mm},
    }
    if setup.target is not None:
        data["target"] = {**setup.target.to_json(),
                          "front_points_mm": setup.target.feature_points("front").tolist(),
                          "back_points_mm": setup.target.feature_points("back").tolist(),
                          "frame": "target frame = world at turntable angle 0"}
    if setup.object == "cylinders" and setup.target is None:     # analytic, world at α = 0
        data["cylinders"] = [c.to_json() for c in CYLINDERS]
    if setup.mode == "volume":
        data["index_mismatch"] = {"enabled": setup.index_mismatch,
                                  "delta_n": emission_index_ratio(setup.rig)
                                  if setup.index_mismatch else 0.0}
    if "needles" in setup.artifacts and setup.target is None:
        centres, radii = inclusion_spheres(setup)
        data["inclusions"] = {"centres_mm": centres.tolist(), "radii_mm": radii.tolist()}
    return data


def write_ground_truth_mesh(folder: str | Path, setup: SceneSetup) -> Path:
    """Write the mounted mesh (α = 0, world mm) as ``folder/ground_truth.ply``, atomically."""
    folder = Path(folder)
    target = folder / GROUND_TRUTH_MESH
    with atomic_path(target) as temporary:
        setup.mounted_mesh().save(str(temporary), binary=True)
    return target


def true_viewing_rays(geometry: RigGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(height, width, 3) origins on the inner wall face and unit directions in the liquid."""
    cam = geometry.camera
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    origins, directions = cam.pixel_rays(u.astype(float), v.astype(float))
    crossing = cross_wall(origins, directions, geometry.front_wall, 1.0, geometry.n_liquid)
    return crossing.inner_points, crossing.liquid_directions


def true_sheet_points(geometry: RigGeometry, galvo_rad: float, *, fan_samples: int = 64,
                      depth_samples: int = 64) -> np.ndarray:
    """(fan_samples, depth_samples, 3) points of the (curved) sheet ``galvo_rad`` in the tank."""
    fan = np.linspace(-geometry.projector.fan_half_angle_rad,
                      geometry.projector.fan_half_angle_rad, fan_samples)
    rays = geometry.projector.rays_in_liquid(np.full_like(fan, galvo_rad), fan,
                                             geometry.n_liquid)
    length = geometry.tank.exit_distance(rays.inner_points, rays.liquid_directions)
    s = np.linspace(0.0, 1.0, depth_samples)[None, :] * length[:, None]
    return rays.inner_points[:, None, :] + s[..., None] * rays.liquid_directions[:, None, :]
