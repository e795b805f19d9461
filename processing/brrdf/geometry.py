"""Geometry of the goniometer (seed §4.4.1, Fig. 4.4): per-pixel angles of the sample sphere.

The sample sphere sits at the turntable centre (world origin, turntable axis +y); the light is
fixed, the camera rides on the turntable arm and looks at the sphere's centre. The turntable
angle β is the angle between the directions from the sphere to the light and to the camera
(β = 0: camera beside the light).

World frame: the light lies along −z from the sphere (at ``light_distance_mm``, or infinitely
far: a collimated beam); the camera's direction from the sphere is the light's turned by β
about +y, ``ĉ = (−sin β, 0, −cos β)``; at β = 0 the camera looks along +z like every camera of
the studio. Image columns u run to the camera's right (``f × ŷ`` for the viewing direction f),
rows v downwards (−y), pixel centres at integer coordinates, the image centre on the sphere's
centre. Seen from the camera, the light is on the left.

Each pixel on the sphere has a normal n, a direction to the camera ω_o and to the light ω_i,
and so the isotropic BRDF angles (θ_o, θ_i, φ_d): θ = the angle of a direction to n, φ_d the
angle between the two directions' projections onto the tangent plane, in [0, π]. The
Rusinkiewicz half/difference angles (`half_difference`) are there for lobes that live around
the half vector (specular highlights).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from processing.brrdf.errors import BrrdfError

#: Direction from the sphere to the light (world).
LIGHT_DIRECTION = np.array([0.0, 0.0, -1.0])
DEFAULT_SPHERE_RADIUS_MM = 25.0
DEFAULT_CAMERA_DISTANCE_MM = 1000.0


@dataclass(frozen=True)
class SphereAngles:
    """Per-pixel geometry of the sample sphere in one camera image (arrays of shape (H, W)).

    Outside ``mask`` (background, the sphere's unlit side) every float array is NaN.

    Attributes
    ----------
    beta_rad
        The turntable angle.
    mask
        Pixels on the sphere that are seen and lit (n·ω_o > 0 and n·ω_i > 0).
    theta_o, theta_i, phi_d
        The angles (radians): θ_o, θ_i ∈ [0, π/2], φ_d ∈ [0, π].
    normals, points_mm, to_camera, to_light
        (H, W, 3) world unit normals, surface points (mm), and unit directions ω_o (to the
        camera) and ω_i (to the light).
    camera_mm, light_mm
        Camera centre and light position (world, mm); ``None`` for a camera or light at
        infinity (orthographic view, collimated light).
    """

    beta_rad: float
    mask: np.ndarray
    theta_o: np.ndarray
    theta_i: np.ndarray
    phi_d: np.ndarray
    normals: np.ndarray
    points_mm: np.ndarray
    to_camera: np.ndarray
    to_light: np.ndarray
    camera_mm: np.ndarray | None
    light_mm: np.ndarray | None

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(θ_o, θ_i, φ_d) of the masked pixels, 1-D, in row-major pixel order."""
        return self.theta_o[self.mask], self.theta_i[self.mask], self.phi_d[self.mask]


def camera_direction(beta_rad: float) -> np.ndarray:
    """Unit direction from the sphere to the camera at turntable angle β (world)."""
    return np.array([-math.sin(beta_rad), 0.0, -math.cos(beta_rad)])


def _resolution(resolution) -> tuple[int, int]:
    if isinstance(resolution, (int, np.integer)) and not isinstance(resolution, bool):
        width = height = int(resolution)
    else:
        try:
            width, height = (int(v) for v in resolution)
        except (TypeError, ValueError):
            raise BrrdfError(f"`resolution` must be N or (width, height) in pixels, "
                             f"got {resolution!r}") from None
    if not (1 <= width <= 16384 and 1 <= height <= 16384):
        raise BrrdfError(f"`resolution` must be 1 … 16384 pixels per side, got {width}×{height}")
    return width, height


def _positive(name: str, value: float | None, *, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    try:
        number = float(value)                      # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise BrrdfError(f"`{name}` must be a number, got {value!r}") from None
    if not math.isfinite(number) or number <= 0:
        raise BrrdfError(f"`{name}` must be a positive finite number, got {value!r}")
    return number


def sphere_angles(beta_rad: float, resolution, *,
                  sphere_radius_mm: float = DEFAULT_SPHERE_RADIUS_MM,
                  camera_distance_mm: float | None = DEFAULT_CAMERA_DISTANCE_MM,
                  light_distance_mm: float | None = None,
                  margin: float = 0.0) -> SphereAngles:
    """(θ_o, θ_i, φ_d) of every pixel of the camera's image of the sample sphere.

    Parameters
    ----------
    beta_rad
        Turntable angle β (radians, 0 … π): the angle light–sphere–camera.
    resolution
        N (an N × N image) or (width, height) in pixels.
    sphere_radius_mm
        Radius of the sample sphere.
    camera_distance_mm
        Distance from the camera's centre of projection to the sphere's centre (must exceed
        the radius); ``None`` for an orthographic camera (the limit of a camera far away).
    light_distance_mm
        Distance of the (point) light from the sphere's centre; ``None`` for a collimated
        beam (a light far away).
    margin
        The shorter image side spans the sphere's silhouette × (1 + ``margin``).

    Returns
    -------
    SphereAngles
        Per-pixel angles, normals, points and directions; NaN outside the seen, lit sphere.

    Raises
    ------
    BrrdfError
        A parameter out of range (named).
    """
    try:
        beta = float(beta_rad)
    except (TypeError, ValueError):
        raise BrrdfError(f"`beta_rad` must be a number, got {beta_rad!r}") from None
    if not (math.isfinite(beta) and -1e-12 <= beta <= math.pi + 1e-12):
        raise BrrdfError(f"`beta_rad` must be within 0 … π, got {beta_rad!r}")
    width, height = _resolution(resolution)
    radius = _positive("sphere_radius_mm", sphere_radius_mm)
    distance = _positive("camera_distance_mm", camera_distance_mm, optional=True)
    light_distance = _positive("light_distance_mm", light_distance_mm, optional=True)
    if distance is not None and distance <= radius:
        raise BrrdfError(f"`camera_distance_mm` {distance:g} must exceed the sphere radius "
                         f"{radius:g} mm")
    if light_distance is not None and light_distance <= radius:
        raise BrrdfError(f"`light_distance_mm` {light_distance:g} must exceed the sphere radius "
                         f"{radius:g} mm")
    if not (math.isfinite(margin) and margin > -1):
        raise BrrdfError(f"`margin` must be > −1, got {margin!r}")

    c_hat = camera_direction(beta)
    forward = -c_hat
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    # Image-plane coordinates of the pixel centres, in units of the half shorter side.
    half = 0.5 * min(width, height)
    x = (np.arange(width) - 0.5 * (width - 1)) / half
    y = (0.5 * (height - 1) - np.arange(height)) / half
    xx, yy = np.meshgrid(x, y)                                  # (H, W), rows are v
    scale = 1.0 + margin
    if distance is None:
        # The shorter side spans the silhouette's diameter 2R × (1 + margin).
        px, py = xx * radius * scale, yy * radius * scale
        inside = px * px + py * py <= radius * radius
        depth = np.sqrt(np.clip(radius * radius - px * px - py * py, 0.0, None))
        points = px[..., None] * right + py[..., None] * up + depth[..., None] * c_hat
        to_camera = np.broadcast_to(c_hat, points.shape).copy()
        camera_mm = None
    else:
        # The silhouette's cone has half-angle asin(R/D); the shorter side spans it.
        tan_half = math.tan(math.asin(radius / distance)) * scale
        rays = (forward + (xx * tan_half)[..., None] * right
                + (yy * tan_half)[..., None] * up)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        camera_mm = distance * c_hat
        # The ray's point closest to the centre, then back along the ray to the sphere: no
        # difference of squares of the distance, which loses everything when D ≫ R.
        closest = camera_mm - (rays @ camera_mm)[..., None] * rays
        discriminant = radius * radius - np.einsum("...k,...k->...", closest, closest)
        inside = discriminant >= 0.0
        points = closest - np.sqrt(np.clip(discriminant, 0.0, None))[..., None] * rays
        to_camera = -rays
    normals = points / radius
    if light_distance is None:
        to_light = np.broadcast_to(LIGHT_DIRECTION, points.shape).copy()
        light_mm = None
    else:
        light_mm = light_distance * LIGHT_DIRECTION
        to_light = light_mm - points
        to_light /= np.linalg.norm(to_light, axis=-1, keepdims=True)

    cos_o = np.einsum("...k,...k->...", normals, to_camera)
    cos_i = np.einsum("...k,...k->...", normals, to_light)
    mask = inside & (cos_o > 0.0) & (cos_i > 0.0)
    theta_o, theta_i, phi_d = _local_angles(normals, to_camera, to_light, cos_o, cos_i)

    def masked(array: np.ndarray) -> np.ndarray:
        out = np.where(mask if array.ndim == 2 else mask[..., None], array, np.nan)
        out.setflags(write=False)
        return out

    mask.setflags(write=False)
    return SphereAngles(beta, mask, masked(theta_o), masked(theta_i), masked(phi_d),
                        masked(normals), masked(points), masked(to_camera), masked(to_light),
                        camera_mm, light_mm)


def _local_angles(normals, to_camera, to_light, cos_o, cos_i):
    theta_o = np.arccos(np.clip(cos_o, -1.0, 1.0))
    theta_i = np.arccos(np.clip(cos_i, -1.0, 1.0))
    tangent_o = to_camera - cos_o[..., None] * normals
    tangent_i = to_light - cos_i[..., None] * normals
    # The cross product of two tangent vectors is along n: its length is |n·(t_o × t_i)|.
    sine = np.abs(np.einsum("...k,...k->...", normals, np.cross(tangent_o, tangent_i)))
    cosine = np.einsum("...k,...k->...", tangent_o, tangent_i)
    phi_d = np.arctan2(sine, cosine)           # [0, π]; 0 where a direction is the normal
    return theta_o, theta_i, phi_d


def angles_from_directions(normal, to_camera, to_light) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray]:
    """(θ_o, θ_i, φ_d) of unit vectors n, ω_o, ω_i (arrays of shape (…, 3))."""
    normal = np.asarray(normal, dtype=np.float64)
    to_camera = np.asarray(to_camera, dtype=np.float64)
    to_light = np.asarray(to_light, dtype=np.float64)
    cos_o = np.einsum("...k,...k->...", normal, to_camera)
    cos_i = np.einsum("...k,...k->...", normal, to_light)
    return _local_angles(normal, to_camera, to_light, cos_o, cos_i)


# -- local directions and the Rusinkiewicz parameterisation ----------------------------------------
def directions(theta_o, theta_i, phi_d) -> tuple[np.ndarray, np.ndarray]:
    """Unit ω_o and ω_i (…, 3) in the local frame n = z, ω_i in the x–z plane (φ_i = 0,
    φ_o = φ_d)."""
    theta_o, theta_i, phi_d = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64)
                                                    for a in (theta_o, theta_i, phi_d)))
    omega_o = np.stack([np.sin(theta_o) * np.cos(phi_d), np.sin(theta_o) * np.sin(phi_d),
                        np.cos(theta_o)], axis=-1)
    omega_i = np.stack([np.sin(theta_i), np.zeros_like(theta_i), np.cos(theta_i)], axis=-1)
    return omega_o, omega_i


def half_difference(theta_o, theta_i, phi_d) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rusinkiewicz's (θ_h, θ_d, φ_diff) of (θ_o, θ_i, φ_d).

    h = (ω_i + ω_o)/|ω_i + ω_o|; the difference vector is ω_i in the frame where h is the
    pole: θ_d its polar angle, φ_diff its azimuth in (−π, π] (isotropy makes φ_h irrelevant).
    ``cos θ_h = h·n`` and ``cos θ_d = h·ω_i``.
    """
    omega_o, omega_i = directions(theta_o, theta_i, phi_d)
    half = omega_o + omega_i
    half /= np.linalg.norm(half, axis=-1, keepdims=True)
    theta_h = np.arccos(np.clip(half[..., 2], -1.0, 1.0))
    phi_h = np.arctan2(half[..., 1], half[..., 0])
    difference = _rotate_y(_rotate_z(omega_i, -phi_h), -theta_h)
    theta_d = np.arccos(np.clip(difference[..., 2], -1.0, 1.0))
    phi_diff = np.arctan2(difference[..., 1], difference[..., 0])
    return theta_h, theta_d, phi_diff


def from_half_difference(theta_h, theta_d, phi_diff) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
    """(θ_o, θ_i, φ_d) of Rusinkiewicz's (θ_h, θ_d, φ_diff) (the inverse of `half_difference`
    for isotropic materials)."""
    theta_h, theta_d, phi_diff = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64)
                                                       for a in (theta_h, theta_d, phi_diff)))
    difference = np.stack([np.sin(theta_d) * np.cos(phi_diff),
                           np.sin(theta_d) * np.sin(phi_diff), np.cos(theta_d)], axis=-1)
    omega_i = _rotate_y(difference, theta_h)              # φ_h = 0: isotropy
    half = np.stack([np.sin(theta_h), np.zeros_like(theta_h), np.cos(theta_h)], axis=-1)
    omega_o = 2.0 * np.einsum("...k,...k->...", omega_i, half)[..., None] * half - omega_i
    normal = np.array([0.0, 0.0, 1.0])
    return angles_from_directions(np.broadcast_to(normal, omega_o.shape), omega_o, omega_i)


def _rotate_z(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]],
                    axis=-1)


def _rotate_y(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] + s * v[..., 2], v[..., 1], -s * v[..., 0] + c * v[..., 2]],
                    axis=-1)
