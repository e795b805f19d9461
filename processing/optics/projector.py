"""Galvo laser-sheet projector behind a planar tank wall (seed §3.4.1, Fig. 3.11).

One mirror fans the beam into a sheet (fan angle φ, about a horizontal axis), the other turns
the sheet about the vertical (world +y) axis through the projector (galvo angle θ). In air a
sheet is the plane through the projector containing +y and the horizontal direction
``(sin γ, 0, cos γ)`` with ``γ = yaw + θ``; its rays refract at both wall faces, so in the
liquid the sheet is a curved surface. `GalvoProjector.sheet_coordinates` inverts the map:
which (θ, φ) ray reaches a point in the liquid, and after how much liquid.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from processing.compiled import lazy_kernels
from processing.optics.refraction import PlanarWall, WallCrossing, cross_wall, solve_sine_invariant

#: Points from which the compiled path pays for its call overhead.
COMPILED_MIN_POINTS = 64
#: The compiled per-point path (`_projector_kernels`), or None without numba (or with
#: ``LTSTUDIO_RENDER=numpy``).
_kernel, _galvo_kernel, _table_kernel = lazy_kernels(
    "processing.optics._projector_kernels", "LTSTUDIO_RENDER", "sheet coordinates",
    "sheet_coordinates_points", "galvo_points", "start_table")
NEWTON_ITERATIONS, NEWTON_TOLERANCE = 30, 1e-11
#: The compiled path's start tables, per (projector, liquid index).
_tables: dict[tuple, np.ndarray] = {}
_tables_lock = threading.Lock()


@dataclass(frozen=True)
class SheetCoordinates:
    """Per point: the sheet ray through it and where that ray entered the liquid."""

    galvo_rad: np.ndarray        # sheet angle θ
    fan_rad: np.ndarray          # fan angle φ
    liquid_path_mm: np.ndarray   # distance from the liquid entry point along the ray
    total_path_mm: np.ndarray    # geometric path from the projector (air + glass + liquid)
    entry_mm: np.ndarray         # (..., 3) entry point on the inner wall face
    liquid_direction: np.ndarray  # (..., 3) ray direction in the liquid
    valid: np.ndarray            # point lies on the liquid side of the wall


@dataclass(frozen=True)
class GalvoProjector:
    """Projector at ``position_mm`` (outside the tank) shining through ``wall``.

    ``yaw_rad`` is the horizontal direction of galvo angle 0, measured from +z towards +x;
    ``fan_half_angle_rad`` the half opening of the fan; ``n_outside`` the index around it.
    ``liquid_box_mm`` (low and high corners), when given, is where the points asked about
    lie: the compiled inverse map then starts each solve from a table over that box.
    """

    position_mm: tuple[float, float, float]
    yaw_rad: float
    fan_half_angle_rad: float
    wall: PlanarWall
    n_outside: float = 1.0
    liquid_box_mm: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def air_directions(self, galvo_rad: np.ndarray, fan_rad: np.ndarray) -> np.ndarray:
        """Unit directions in air of the rays (θ, φ) (broadcast)."""
        gamma = self.yaw_rad + np.asarray(galvo_rad, dtype=float)
        fan = np.asarray(fan_rad, dtype=float)
        gamma, fan = np.broadcast_arrays(gamma, fan)
        cos_fan = np.cos(fan)
        return np.stack([cos_fan * np.sin(gamma), np.sin(fan), cos_fan * np.cos(gamma)], axis=-1)

    def rays_in_liquid(self, galvo_rad: np.ndarray, fan_rad: np.ndarray,
                       n_liquid: float) -> WallCrossing:
        """Trace rays (θ, φ) from the projector through the wall into the liquid."""
        d = self.air_directions(galvo_rad, fan_rad)
        origin = np.broadcast_to(np.asarray(self.position_mm, float), d.shape)
        return cross_wall(origin, d, self.wall, self.n_outside, n_liquid)

    def sheet_coordinates(self, points_mm: np.ndarray, n_liquid: float, *,
                          compiled: bool = True) -> SheetCoordinates:
        """Invert the projection: the ray (θ, φ) of every point in the liquid.

        The ray from the projector to a point stays in the plane spanned by the wall normal
        and the line between them, so the problem is one equation in Snell's invariant
        (`solve_sine_invariant`). ``compiled``: the numba path when it is installed (the same
        arithmetic point by point, equal to a few units in the last place); False: numpy.
        """
        x = np.asarray(points_mm, dtype=float)
        g, normal, h_air = self._placement()
        n_glass = self.wall.n_glass
        if compiled and x.size >= 3 * COMPILED_MIN_POINTS and _kernel() is not None:
            return self._compiled_coordinates(x, n_liquid)
        h_liquid = (x - np.asarray(self.wall.inner_point, float)) @ normal
        valid = h_liquid >= 0
        h_l = np.clip(h_liquid, 0.0, None)
        offset = x - g
        lateral = offset - (offset @ normal)[..., None] * normal
        rho = np.linalg.norm(lateral, axis=-1)
        safe_rho = np.where(rho > 0, rho, 1.0)
        e = np.where((rho > 0)[..., None], lateral / safe_rho[..., None], 0.0)
        heights = (np.full_like(rho, h_air), np.full_like(rho, self.wall.thickness_mm), h_l)
        indices = (self.n_outside, n_glass, n_liquid)
        p = solve_sine_invariant(rho, heights, indices)
        sin_a = p / self.n_outside
        cos_a = np.sqrt(1.0 - sin_a * sin_a)
        d_air = sin_a[..., None] * e + cos_a[..., None] * normal
        galvo = np.arctan2(d_air[..., 0], d_air[..., 2]) - self.yaw_rad
        galvo = (galvo + math.pi) % (2.0 * math.pi) - math.pi
        fan = np.arcsin(np.clip(d_air[..., 1], -1.0, 1.0))
        sin_l = p / n_liquid
        cos_l = np.sqrt(1.0 - sin_l * sin_l)
        sin_g = p / n_glass
        cos_g = np.sqrt(1.0 - sin_g * sin_g)
        liquid_path = h_l / cos_l
        d_liquid = sin_l[..., None] * e + cos_l[..., None] * normal
        total = h_air / cos_a + self.wall.thickness_mm / cos_g + liquid_path
        entry = x - liquid_path[..., None] * d_liquid
        return SheetCoordinates(galvo, fan, liquid_path, total, entry, d_liquid, valid)

    def _placement(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The projector's position, the wall's unit normal and the air gap to the wall."""
        g = np.asarray(self.position_mm, dtype=float)
        normal = self.wall.unit_normal
        h_air = float((self.wall.outer_point - g) @ normal)
        if h_air <= 0:
            raise ValueError(f"projector at {self.position_mm} is not outside the wall")
        return g, normal, h_air

    def _compiled_coordinates(self, x: np.ndarray, n_liquid: float) -> SheetCoordinates:
        shape = x.shape[:-1]
        flat = np.ascontiguousarray(x.reshape(-1, 3))
        count = len(flat)
        scalars = [np.empty(count) for _ in range(4)]
        vectors = [np.empty((count, 3)) for _ in range(2)]
        valid = np.empty(count, bool)
        _kernel()(flat, *self._kernel_geometry(n_liquid), *scalars, *vectors, valid)
        galvo, fan, liquid_path, total = (a.reshape(shape) for a in scalars)
        entry, direction = (a.reshape(*shape, 3) for a in vectors)
        return SheetCoordinates(galvo, fan, liquid_path, total, entry, direction,
                                valid.reshape(shape))

    def galvo_angles(self, points_mm: np.ndarray, n_liquid: float, *,
                     gradient_step: float | None = None, compiled: bool = True
                     ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """The galvo angle θ of the sheet ray through each point (`sheet_coordinates`'s
        ``galvo_rad``); with ``gradient_step`` also |∇θ| (rad/mm) by forward differences of
        that step along x, y and z: ``(θ, |∇θ|)``. The compiled path computes only these."""
        x = np.asarray(points_mm, dtype=float)
        if compiled and x.size >= 3 * COMPILED_MIN_POINTS and _galvo_kernel() is not None:
            flat = np.ascontiguousarray(x.reshape(-1, 3))
            galvo, gradient = np.empty(len(flat)), np.empty(len(flat))
            _galvo_kernel()(flat, *self._kernel_geometry(n_liquid), float(gradient_step or 0.0),
                            galvo, gradient)
            galvo = galvo.reshape(x.shape[:-1])
            return galvo if gradient_step is None else (galvo, gradient.reshape(x.shape[:-1]))
        galvo = self.sheet_coordinates(x, n_liquid, compiled=False).galvo_rad
        if gradient_step is None:
            return galvo
        total = np.zeros(x.shape[:-1])
        for e in np.eye(3):
            moved = self.sheet_coordinates(x + gradient_step * e, n_liquid, compiled=False)
            total += ((moved.galvo_rad - galvo) / gradient_step) ** 2
        return galvo, np.sqrt(total)

    def _kernel_geometry(self, n_liquid: float) -> tuple:
        """The compiled kernels' geometry arguments, up to the start table and its step."""
        from processing.optics._projector_kernels import TABLE_STEP_MM

        g, normal, h_air = self._placement()
        return (g, np.ascontiguousarray(normal, dtype=float),
                np.asarray(self.wall.inner_point, float), h_air, float(self.wall.thickness_mm),
                float(self.n_outside), float(self.wall.n_glass), float(n_liquid),
                float(self.yaw_rad), NEWTON_ITERATIONS, NEWTON_TOLERANCE,
                self._start_table(g, normal, h_air, n_liquid, TABLE_STEP_MM), TABLE_STEP_MM)

    def _start_table(self, g: np.ndarray, normal: np.ndarray, h_air: float, n_liquid: float,
                     step: float) -> np.ndarray:
        """Snell's invariant on a grid over the liquid box's (ρ, h) (one row without a box:
        every point starts from the straight line)."""
        if self.liquid_box_mm is None:
            return np.zeros((1, 1))
        key = (self, float(n_liquid))
        with _tables_lock:
            table = _tables.get(key)
            if table is None:
                low, high = (np.asarray(c, float) for c in self.liquid_box_mm)
                corners = np.array([[(low, high)[k >> b & 1][b] for b in range(3)]
                                    for k in range(8)])
                offset = corners - g
                h = (corners - np.asarray(self.wall.inner_point, float)) @ normal
                rho = np.linalg.norm(offset - (offset @ normal)[:, None] * normal, axis=1)
                counts = (int(rho.max() / step) + 3, int(max(h.max(), 0.0) / step) + 3)
                table = _table_kernel()(*counts, step, h_air, float(self.wall.thickness_mm),
                                        float(self.n_outside), float(self.wall.n_glass),
                                        float(n_liquid), NEWTON_ITERATIONS, NEWTON_TOLERANCE)
                while len(_tables) >= 8:
                    _tables.pop(next(iter(_tables)))
                _tables[key] = table
            return table

    def to_json(self) -> dict:
        return {"position_mm": list(self.position_mm), "yaw_rad": self.yaw_rad,
                "fan_half_angle_rad": self.fan_half_angle_rad, "n_outside": self.n_outside,
                "wall": {"inner_point": list(self.wall.inner_point),
                         "normal": list(self.wall.normal),
                         "thickness_mm": self.wall.thickness_mm, "n_glass": self.wall.n_glass}}
