"""Independent ground truth for the calibration tests: a pinhole camera behind a flat glass
wall of a water tank (Snell's law at both faces), and curved laser sheets built by refracting
a galvo-scanned fan of rays through a side wall. Written from scratch here, sharing nothing
with the code under test."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest


def refract(incident: np.ndarray, normal: np.ndarray, n1: float, n2: float) -> np.ndarray:
    """Snell's law, vector form; ``normal`` points back towards the incident side."""
    i = incident / np.linalg.norm(incident, axis=-1, keepdims=True)
    cos_i = -np.sum(i * normal, axis=-1, keepdims=True)
    eta = n1 / n2
    k = 1 - eta ** 2 * (1 - cos_i ** 2)
    return eta * i + (eta * cos_i - np.sqrt(k)) * normal


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


@dataclass
class RefractiveCamera:
    """Pinhole at ``centre`` looking along +z through glass (z_glass..z_water) into water."""

    width: int = 640
    height: int = 480
    focal_px: float = 900.0
    centre: np.ndarray = field(default_factory=lambda: np.array([3.0, 52.0, -320.0]))
    tilt_rad: tuple[float, float] = (0.03, -0.02)
    z_glass: float = -110.0        # air → glass face
    z_water: float = -100.0        # glass → water face
    n_air: float = 1.0
    n_glass: float = 1.5
    n_water: float = 1.333

    @property
    def rotation(self) -> np.ndarray:   # camera → world: image right = −x, image down = −y
        base = np.diag([-1.0, -1.0, 1.0])
        return _rot_y(self.tilt_rad[1]) @ _rot_x(self.tilt_rad[0]) @ base

    def pixel_direction(self, u, v) -> np.ndarray:
        d_cam = np.stack([(np.asarray(u) - (self.width - 1) / 2) / self.focal_px,
                          (np.asarray(v) - (self.height - 1) / 2) / self.focal_px,
                          np.ones(np.shape(u))], axis=-1)
        d = d_cam @ self.rotation.T
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def water_ray(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """The pixel's ray in the water: point on the water face and unit direction."""
        d = self.pixel_direction(u, v)
        normal = np.array([0.0, 0.0, -1.0])
        p1 = self.centre + d * ((self.z_glass - self.centre[2]) / d[..., 2:3])
        d1 = refract(d, normal, self.n_air, self.n_glass)
        p2 = p1 + d1 * ((self.z_water - p1[..., 2:3]) / d1[..., 2:3])
        d2 = refract(d1, normal, self.n_glass, self.n_water)
        return p2, d2 / np.linalg.norm(d2, axis=-1, keepdims=True)

    def hit_plane(self, u, v, plane_point, plane_normal) -> np.ndarray:
        p, d = self.water_ray(u, v)
        s = np.sum((plane_point - p) * plane_normal, axis=-1) / np.sum(d * plane_normal, axis=-1)
        return p + d * s[..., None]

    def project(self, world: np.ndarray, plane_normal: np.ndarray) -> np.ndarray:
        """Pixels (u, v) seeing the world points (on a plane of ``plane_normal``): Newton."""
        world = np.asarray(world, dtype=np.float64).reshape(-1, 3)
        rel = (world - self.centre) @ self.rotation
        uv = np.column_stack([rel[:, 0] / rel[:, 2] * self.focal_px + (self.width - 1) / 2,
                              rel[:, 1] / rel[:, 2] * self.focal_px + (self.height - 1) / 2])
        h = 1e-3
        for _ in range(50):
            f0 = self.hit_plane(uv[:, 0], uv[:, 1], world, plane_normal)
            fu = self.hit_plane(uv[:, 0] + h, uv[:, 1], world, plane_normal)
            fv = self.hit_plane(uv[:, 0], uv[:, 1] + h, world, plane_normal)
            jac = np.stack([(fu - f0) / h, (fv - f0) / h], axis=-1)      # (N, 3, 2)
            jtj = np.einsum("nki,nkj->nij", jac, jac)
            jtr = np.einsum("nki,nk->ni", jac, world - f0)
            step = np.linalg.solve(jtj, jtr[..., None])[..., 0]
            uv = uv + step
            if np.abs(step).max() < 1e-9:
                break
        miss = np.linalg.norm(self.hit_plane(uv[:, 0], uv[:, 1], world, plane_normal) - world,
                              axis=1)
        assert miss.max() < 1e-6, f"projection did not converge: {miss.max()} mm"
        return uv


@pytest.fixture
def refractive_camera() -> RefractiveCamera:
    return RefractiveCamera()
