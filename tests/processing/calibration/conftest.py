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


# --- analytic target and sheet images -------------------------------------------------------
# The dot plate of ``resources/targets/dots-10mm.toml`` written out independently: 11 × 9 dots
# of ⌀ 5 mm at 10 mm pitch, centred 50 mm above the turntable, its front face 20 mm in front
# of the axis; turning by α rotates it about +y.
PLATE_COLS, PLATE_ROWS, PLATE_PITCH_MM, PLATE_DOT_RADIUS_MM = 11, 9, 10.0, 2.5
PLATE_CENTRE_Y_MM, PLATE_FACE_Z_MM, PLATE_MARGIN_MM = 50.0, -20.0, 8.0
LEVELS = {"plate": 3000.0, "dot": 300.0, "tank": 100.0, "glow": 1500.0, "unlit_plate": 150.0}


def plate_plane(angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """A point on the plate face the camera sees at α, and the plane's normal."""
    rotation = _rot_y(angle_rad)
    return rotation @ np.array([0.0, PLATE_CENTRE_Y_MM, PLATE_FACE_Z_MM]), \
        rotation @ np.array([0.0, 0.0, 1.0])


def _plate_local(points: np.ndarray, angle_rad: float) -> np.ndarray:
    return points @ _rot_y(angle_rad)          # world → plate frame (R^T on row vectors)


def _samples(camera: RefractiveCamera, supersample: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel sample positions (u, v) of every pixel, shape (H, W, S²)."""
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    du, dv = np.meshgrid(offsets, offsets)
    vv, uu = np.mgrid[0:camera.height, 0:camera.width].astype(float)
    return (uu[..., None] + du.ravel()), (vv[..., None] + dv.ravel())


def render_plate(camera: RefractiveCamera, angle_rad: float, *, supersample: int = 3,
                 noise: float = 4.0, seed: int = 0) -> np.ndarray:
    """The lit dot plate at α, traced through the wall and box-filtered (``uint16``)."""
    u, v = _samples(camera, supersample)
    point, normal = plate_plane(angle_rad)
    local = _plate_local(camera.hit_plane(u, v, point, normal), angle_rad)
    x, y = local[..., 0], local[..., 1] - PLATE_CENTRE_Y_MM
    half_w = (PLATE_COLS - 1) / 2 * PLATE_PITCH_MM
    half_h = (PLATE_ROWS - 1) / 2 * PLATE_PITCH_MM
    on_plate = (np.abs(x) <= half_w + PLATE_MARGIN_MM) & (np.abs(y) <= half_h + PLATE_MARGIN_MM)
    cx = np.clip(np.round(x / PLATE_PITCH_MM), -(PLATE_COLS // 2), PLATE_COLS // 2)
    cy = np.clip(np.round(y / PLATE_PITCH_MM), -(PLATE_ROWS // 2), PLATE_ROWS // 2)
    dot = (x - cx * PLATE_PITCH_MM) ** 2 + (y - cy * PLATE_PITCH_MM) ** 2 <= \
        PLATE_DOT_RADIUS_MM ** 2
    value = np.where(on_plate, np.where(dot, LEVELS["dot"], LEVELS["plate"]), LEVELS["tank"])
    image = value.mean(axis=-1) + np.random.default_rng(seed).normal(0, noise, u.shape[:2])
    return np.clip(np.rint(image), 0, 4095).astype(np.uint16)


@dataclass(frozen=True)
class CurvedSheets:
    """Laser sheets x = x0(t) − k·(z + 20) + c·(y − 50)², t = 0, 1, … (world mm).

    Solved for z this is z = (x0(t) − x + c·(y − 50)²)/k − 20, inside the thesis model
    (Eq. 3.4: terms 1, x, y, y² with coefficients quadratic in t).
    """

    x0: tuple[float, float, float] = (0.0, 5.0, 0.05)   # x0(t) = a + b·t + q·t²
    k: float = 1.0
    c: float = 2e-3

    def offset(self, t):
        a, b, q = self.x0
        return a + b * np.asarray(t, float) + q * np.asarray(t, float) ** 2

    def miss_mm(self, points: np.ndarray, t) -> np.ndarray:
        """x − x_sheet(y, z, t) of world points: 0 on sheet t."""
        x, y, z = points[..., 0], points[..., 1], points[..., 2]
        return x - (self.offset(t) - self.k * (z + 20.0) + self.c * (y - 50.0) ** 2)

    def z(self, x, y, t):
        return (self.offset(t) - np.asarray(x) + self.c * (np.asarray(y) - 50.0) ** 2) \
            / self.k - 20.0

    def crossing(self, p: np.ndarray, d: np.ndarray, t) -> np.ndarray:
        """Smallest s > 0 where p + s·d meets sheet t (NaN: never): a quadratic in s."""
        qa = -self.c * d[..., 1] ** 2
        qb = d[..., 0] + self.k * d[..., 2] - 2 * self.c * (p[..., 1] - 50.0) * d[..., 1]
        qc = self.miss_mm(p, t)
        disc = qb ** 2 - 4 * qa * qc
        root = np.sqrt(np.where(disc >= 0, disc, np.nan))
        # numerically stable pair of roots (qa may be ~0)
        q = -0.5 * (qb + np.copysign(root, qb))
        with np.errstate(divide="ignore", invalid="ignore"):
            r1, r2 = qc / q, np.where(qa != 0, q / np.where(qa != 0, qa, 1.0), np.nan)
        r1 = np.where(r1 > 0, r1, np.inf)
        r2 = np.where(r2 > 0, r2, np.inf)
        s = np.minimum(r1, r2)
        return np.where(np.isfinite(s), s, np.nan)


def render_sheet(camera: RefractiveCamera, angle_rad: float, sheets: CurvedSheets, t: float, *,
                 supersample: int = 3, noise: float = 4.0, seed: int = 1) -> np.ndarray:
    """Sheet t glowing in the liquid up to where it meets the (unlit) plate (``uint16``)."""
    u, v = _samples(camera, supersample)
    p, d = camera.water_ray(u, v)
    point, normal = plate_plane(angle_rad)
    to_plate = np.sum((point - p) * normal, axis=-1) / np.sum(d * normal, axis=-1)
    local = _plate_local(p + d * to_plate[..., None], angle_rad)
    half_w = (PLATE_COLS - 1) / 2 * PLATE_PITCH_MM + PLATE_MARGIN_MM
    half_h = (PLATE_ROWS - 1) / 2 * PLATE_PITCH_MM + PLATE_MARGIN_MM
    on_plate = (np.abs(local[..., 0]) <= half_w) & \
        (np.abs(local[..., 1] - PLATE_CENTRE_Y_MM) <= half_h)
    end = np.where(on_plate, to_plate, 400.0)            # else the tank's back wall
    s = sheets.crossing(p, d, t)
    glow = np.isfinite(s) & (s < end)
    value = np.where(glow, LEVELS["glow"], np.where(on_plate, LEVELS["unlit_plate"],
                                                    LEVELS["tank"]))
    image = value.mean(axis=-1) + np.random.default_rng([seed, int(t * 10)]).normal(
        0, noise, u.shape[:2])
    return np.clip(np.rint(image), 0, 4095).astype(np.uint16)


@pytest.fixture(scope="session")
def small_camera() -> RefractiveCamera:
    """The refractive camera at 320 × 240 (the same field of view as the default)."""
    return RefractiveCamera(width=320, height=240, focal_px=450.0)


@pytest.fixture(scope="session")
def curved_sheets() -> CurvedSheets:
    return CurvedSheets()
