"""Baseline scanner model for comparison: a pinhole camera (no refraction) and planar sheets.

`fit_pinhole_camera` fits OpenCV intrinsics and extrinsics to the same grid correspondences
the refractive calibration uses; `pinhole_ray_field` turns it into per-pixel rays, so the
baseline triangulates with the same code (`triangulation.triangulate`) and planar sheets
(`sheets.fit_sheet_planes`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.rays import RayField


@dataclass(frozen=True)
class PinholeFit:
    """A pinhole camera fitted by OpenCV: K, distortion (k1 k2 p1 p2 k3), world → camera
    rotation R and translation t, and the reprojection RMS (px) of the fit.

    (The rig's true camera, with its pose in the rig's own terms, is
    `processing.optics.camera.PinholeCamera`.)
    """

    camera_matrix: np.ndarray
    dist: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    rms_px: float

    @property
    def centre(self) -> np.ndarray:
        return -self.rotation.T @ self.translation


def fit_pinhole_camera(pixels: Sequence[np.ndarray], world: Sequence[np.ndarray],
                       image_size: tuple[int, int], *,
                       camera_matrix: np.ndarray | None = None,
                       dist: np.ndarray | None = None) -> PinholeFit:
    """Fit a pinhole camera to pixel ↔ world correspondences of every target orientation.

    With ``camera_matrix`` (and ``dist``) from `intrinsics.calibrate_intrinsics` only the pose
    is fitted (``solvePnP``); otherwise intrinsics and pose together from the non-planar set
    of all orientations (``calibrateCamera`` with an initial guess).
    """
    uv = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in pixels])
    xyz = np.concatenate([np.asarray(w, dtype=np.float64).reshape(-1, 3) for w in world])
    if len(uv) != len(xyz) or len(uv) < 12:
        raise CalibrationError(f"need ≥ 12 matching pixel/world points, got {len(uv)}/{len(xyz)}")
    width, height = image_size
    if camera_matrix is None:
        guess = np.array([[max(width, height), 0, (width - 1) / 2],
                          [0, max(width, height), (height - 1) / 2], [0, 0, 1]], np.float64)
        flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3
        try:
            rms, k, d, rvecs, tvecs = cv2.calibrateCamera(
                [xyz.astype(np.float32)], [uv.astype(np.float32)], (width, height), guess,
                np.zeros(5), flags=flags)
        except cv2.error as exc:
            raise CalibrationError(f"pinhole fit failed: {str(exc).strip().splitlines()[-1]}") \
                from None
        rvec, tvec = rvecs[0], tvecs[0]
    else:
        k = np.asarray(camera_matrix, dtype=np.float64)
        d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
        ok, rvec, tvec = cv2.solvePnP(xyz, uv, k, d)
        if not ok:
            raise CalibrationError("pinhole pose fit (solvePnP) failed")
        projected, _ = cv2.projectPoints(xyz, rvec, tvec, k, d)
        rms = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - uv) ** 2, axis=1))))
    rotation, _ = cv2.Rodrigues(rvec)
    return PinholeFit(np.asarray(k, np.float64), np.asarray(d, np.float64).ravel()[:5],
                         rotation, np.asarray(tvec, np.float64).ravel(), float(rms))


def pinhole_ray_field(camera: PinholeFit, shape: tuple[int, int]) -> RayField:
    """Rays of every pixel of a ``(V, U)`` frame: origin the camera centre, unit direction."""
    height, width = shape
    vv, uu = np.mgrid[0:height, 0:width].astype(np.float64)
    points = np.column_stack([uu.ravel(), vv.ravel()]).reshape(-1, 1, 2)
    normalised = cv2.undistortPoints(points, camera.camera_matrix, camera.dist).reshape(-1, 2)
    rays_cam = np.column_stack([normalised, np.ones(len(normalised))])
    direction = rays_cam @ camera.rotation          # R^T · d for each row
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    direction *= np.where(direction[:, 2:3] < 0, -1.0, 1.0)
    origin = np.broadcast_to(camera.centre, direction.shape).copy()
    return RayField(origin.reshape(height, width, 3), direction.reshape(height, width, 3),
                    np.zeros(shape), np.full(shape, 1))
