"""Pinhole camera with Brown–Conrady lens distortion (the model OpenCV calibrates).

Camera frame: x right, y down (image rows), z forward. ``rotation`` maps world → camera
coordinates; the camera centre ``centre_mm`` is in world millimetres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: World → camera rotation of a camera looking along world +z with image up = world +y.
BASE_ROTATION = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_angles(yaw_rad: float, pitch_rad: float, roll_rad: float) -> np.ndarray:
    """World → camera rotation: base orientation, then yaw about world y, pitch about x, roll."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    yaw = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])        # camera → world turn
    pitch = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    roll = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    camera_to_world = yaw @ pitch @ BASE_ROTATION.T @ roll
    return camera_to_world.T


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics (pixels), distortion (k1, k2, p1, p2, k3) and pose of a camera.

    ``fx, fy, cx, cy`` in pixels for an image of ``width`` × ``height`` pixels.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]
    rotation: np.ndarray            # (3, 3) world → camera
    centre_mm: np.ndarray           # (3,) world

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"camera width/height must be >= 1, got {self.width}×{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"camera focal lengths must be positive, got {self.fx}, {self.fy}")

    @property
    def matrix(self) -> np.ndarray:
        """The 3 × 3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distorted normalised coordinates of ideal ones (x = X/Z, y = Y/Z)."""
        k1, k2, p1, p2, k3 = self.distortion
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
        return xd, yd

    def undistort(self, xd: np.ndarray, yd: np.ndarray, iterations: int = 20
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Ideal normalised coordinates of distorted ones (fixed-point iteration)."""
        xn, yn = np.array(xd, dtype=float), np.array(yd, dtype=float)
        for _ in range(iterations):
            xe, ye = self.distort(xn, yn)
            xn, yn = xn - (xe - xd), yn - (ye - yd)
        return xn, yn

    def pixel_rays(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World origins (the camera centre) and unit directions of the rays through pixels.

        ``u, v`` are pixel coordinates (column, row), pixel centres at integers.
        """
        u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
        xn, yn = self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)
        local = np.stack([xn, yn, np.ones_like(xn)], axis=-1)
        directions = local @ self.rotation          # camera → world is rotation.T
        directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
        origins = np.broadcast_to(np.asarray(self.centre_mm, float), directions.shape)
        return np.array(origins), directions

    def project(self, points_mm: np.ndarray) -> np.ndarray:
        """Pixel coordinates (u, v) of world points seen straight (no refraction)."""
        local = (np.asarray(points_mm, float) - self.centre_mm) @ self.rotation.T
        xd, yd = self.distort(local[..., 0] / local[..., 2], local[..., 1] / local[..., 2])
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def to_json(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy, "distortion": list(self.distortion),
                "matrix": self.matrix.tolist(), "rotation_world_to_camera":
                np.asarray(self.rotation).tolist(), "centre_mm": np.asarray(self.centre_mm).tolist()}
