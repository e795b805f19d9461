"""The laser direction in the image, per pixel (seed §3.5.2, criterion 3).

The detector mistrusts edges whose image gradient is perpendicular to the laser rays: shadow
boundaries run along laser rays (a ray grazing an occluder), true surface edges cross them.
With a fan of rays the direction changes across the image (the rays radiate from the
projector), so one constant direction lets shadow edges at the fan's top and bottom pass.

`laser_image_directions` computes, for every calibrated pixel, the image direction of the
laser ray through the pixel's ray point inside the tank: the ray comes from the projector's
nominal geometry (position, aim, the front wall it shines through and the liquid's index —
a rig description measured to about a centimetre is enough: on the virtual rig 10 mm of
error turns the directions by at most 2.6°, well inside the detector's θ_α tolerance) refracted into the liquid, and it is mapped into the image by
the calibrated viewing rays themselves (their local Jacobian), so the camera's refraction
and distortion are those the calibration measured.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.rays import RayField
from processing.optics.projector import GalvoProjector


def laser_image_directions(rays: RayField, projector: GalvoProjector,
                           n_liquid: float) -> np.ndarray:
    """Unit image direction (l_u, l_v) of the laser ray at each pixel, ``(V, U, 2)`` float32.

    Parameters
    ----------
    rays
        The calibrated viewing rays; each pixel's ray point is its ``origin`` (inside the
        calibrated volume).
    projector
        The projector's nominal geometry (position, aim, wall).
    n_liquid
        Refractive index of the liquid.

    Returns
    -------
    numpy.ndarray
        NaN at uncalibrated pixels and where the Jacobian is undetermined (frame border
        pixels take their neighbours' one-sided differences).

    Notes
    -----
    A 3D direction r at a pixel's ray point X moves the image point by (du, dv) solving
    ``r = du·∂X/∂u + dv·∂X/∂v + ds·d`` (d: the pixel's ray direction, motion along it does not
    move the image point); ∂X/∂u, ∂X/∂v come from the neighbouring pixels' ray points.
    """
    if not n_liquid >= 1.0:
        raise CalibrationError(f"n_liquid must be ≥ 1, not {n_liquid!r}")
    origin = np.asarray(rays.origin, np.float64)
    direction = np.asarray(rays.direction, np.float64)
    if origin.ndim != 3 or origin.shape[-1] != 3 or min(origin.shape[:2]) < 2:
        raise CalibrationError(f"rays must be (V, U, 3) with V, U ≥ 2, got {origin.shape}")
    d_v, d_u = _one_sided_gradient(origin)
    coords = projector.sheet_coordinates(origin, n_liquid)
    r = np.where(coords.valid[..., None], coords.liquid_direction, np.nan)
    # Solve [∂X/∂u ∂X/∂v d] · (du, dv, ds) = r per pixel.
    matrix = np.stack([d_u, d_v, direction], axis=-1)            # (V, U, 3, 3)
    good = np.isfinite(matrix).all(axis=(-1, -2)) & np.isfinite(r).all(axis=-1)
    out = np.full(origin.shape[:2] + (2,), np.nan)
    if good.any():
        m = matrix[good]
        ok = np.abs(np.linalg.det(m)) > 1e-12
        solved = np.full((len(m), 3), np.nan)
        solved[ok] = np.linalg.solve(m[ok], r[good][ok][..., None])[..., 0]
        image = solved[:, :2]
        norm = np.linalg.norm(image, axis=1, keepdims=True)
        image = np.where(norm > 0, image / np.where(norm > 0, norm, 1.0), np.nan)
        out[good] = image
    return out.astype(np.float32)


def _one_sided_gradient(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences along v and u; one-sided where a neighbour is NaN or missing."""
    out = []
    for axis in (0, 1):
        forward = np.full_like(field, np.nan)
        backward = np.full_like(field, np.nan)
        n = field.shape[axis]
        take = lambda a, b: np.take(field, np.arange(a, b), axis=axis)   # noqa: E731
        diff = take(1, n) - take(0, n - 1)
        index_f = [slice(None)] * 3
        index_b = [slice(None)] * 3
        index_f[axis] = slice(0, n - 1)
        index_b[axis] = slice(1, n)
        forward[tuple(index_f)] = diff
        backward[tuple(index_b)] = diff
        central = 0.5 * (forward + backward)
        grad = np.where(np.isfinite(central), central,
                        np.where(np.isfinite(forward), forward, backward))
        out.append(grad)
    return out[0], out[1]


def projector_from_rig(rig: dict[str, Any], width: int, height: int, mode: str = "surface"
                       ) -> tuple[GalvoProjector, float]:
    """The projector and liquid index of scan ``mode`` of a rig description (`load_rig` dict)."""
    from processing.rig.description import RigError, RigGeometry, load_rig
    try:
        geometry = RigGeometry(load_rig(rig), width, height, mode)
    except (RigError, KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"rig description unusable for the laser direction: {exc}") \
            from None
    return geometry.projector, geometry.n_liquid


def rig_from_profile(profile: dict[str, Any] | None) -> dict[str, Any] | None:
    """The rig description a session's stored profile names, or None.

    A bench profile names a rig TOML in its ``[profile]`` table (``rig = "bench.toml"``); the
    virtual rig keeps the whole description in the camera's settings (``rig``).
    """
    if not isinstance(profile, dict):
        return None
    for role in ("profile", "camera"):
        settings = profile.get(role)
        if not isinstance(settings, dict):
            continue
        rig = settings.get("rig")
        if isinstance(rig, dict) and rig:
            return rig
        if isinstance(rig, str) and rig:
            from processing.rig.description import RigError, load_rig
            try:
                return load_rig(rig)
            except (RigError, OSError) as exc:
                raise CalibrationError(f"the profile's {role} names rig {rig!r}: {exc}") \
                    from None
    return None
