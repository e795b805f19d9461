"""The physically based renderer of the virtual FIRS rig (seed §3.3–3.6).

Light transport, per camera pixel:

* the viewing ray refracts at both faces of the front wall (`cross_wall`) and runs straight
  through the liquid (and, in volume mode, through the index-matched object);
* in surface mode it stops at the first object hit (opaque, non-fluorescent object); in
  volume mode the liquid glows around the object, which stays dark (seed Fig. 3.15); a
  mounted calibration target is opaque in both modes (it stops the sheet and the view);
* volume mode with ``index_mismatch``: the liquid matches the glass at the laser line only, so
  the sheets stay planar but the fluorescence refracts at every crossing of the object (Snell,
  relative index 1 + Δn, `description.emission_index_ratio`; seed §3.7, Fig. 3.20): each
  viewing ray becomes a polyline (`ViewingPaths`, traced by `trace_path` with the VTK cell
  normals), and every point "at distance s along the ray" is the point at arc length s along
  the pixel's path. Without the mismatch a path is the straight ray, computed as before;
* a point x of the liquid is lit by the sheet ray (θ, φ) that reaches it (the inverse map of
  `GalvoProjector.sheet_coordinates`), unless that ray hit the object (surface mode) or an
  inclusion before x — looked up in a table of first hits of the fan rays (ray/mesh
  intersection by `mesh_rays.MeshIntersector`: a compiled grid walk, VTK's cell locator
  without numba);
* the dye absorbs the laser by Beer–Lambert and re-emits isotropically in proportion to the
  absorbed power; the emission reaches the camera unattenuated (seed §3.3.2). With a Gaussian
  sheet of width σ, a pixel collects ``E · F(x*) / |cos β|`` where F is the transmitted fraction
  times the fan spreading at the crossing x*, and β the angle between ray and sheet normal.

Geometry is static per turntable angle, so `RigRenderer.precompute` evaluates, for every
pixel, the liquid flux at nodes spaced uniformly in the galvo angle θ along its viewing ray,
the θ-intervals where the ray is in lit liquid, and the terms at the object surface. A frame
at galvo angle θ_t is then a cheap interpolation plus erf window per pixel. Precomputations
are cached per (scene, resolution, angle). A precomputation takes a second or two at 640×480
(minutes without numba), so the renderer says how far it got (`RigRenderer.activity`) for
whoever waits on a frame meanwhile.

The hot loops are compiled (numba: `_render_kernels`, `mesh_rays`, the projector's sheet map,
the sensor's quantisation), each next to the numpy passage it replaces, with the same
floating-point operations in the same order where the result must be bit-identical;
``LTSTUDIO_RENDER=numpy`` runs the numpy passages (a test renders stored scenes both ways).
"""
from __future__ import annotations

import itertools
import logging
import math
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from processing.compiled import lazy_kernels
from processing.optics.beer_lambert import transmitted_fraction
from processing.optics.refraction import cross_wall
from processing.optics.sensor import SensorModel, expose
from processing.rig.description import RigGeometry, emission_index_ratio
from processing.rig.mesh_rays import (PROGRESS_RAYS, WORKERS, MeshIntersector,
                                      sphere_first_hits)
from processing.rig.scene import SceneSetup, inclusion_spheres
from processing.rig.shapes import turntable_rotation

log = logging.getLogger(__name__)

NODES = 40                  # flux nodes per pixel, uniform in θ along the visible ray
COARSE_SAMPLES = 10         # θ(s) samples used to place the nodes
MAX_INTERVALS = 4           # lit liquid segments per ray (around the object, between shadows)
EDGE_BISECTIONS = 10        # refinement steps of a shadow edge along a viewing ray
GRADIENT_STEP_MM = 0.02     # forward-difference step of |∇θ| (the sheet σ in θ, 1/cos β)
CHUNK = 8192                # pixels per vectorised block (bounds memory)
SHADOW_TOLERANCE_MM = 0.4   # a point this close before a fan ray's hit is still lit
MIN_COS = 0.05              # rays grazing the sheet: cap the 1/cos path-length factor
SPECULAR_STRENGTH = 60.0    # reflected laser light relative to fluorescence (before the leak)
BRIGHT_LINE_STRENGTH = 0.6  # diffusely scattered laser re-exciting dye right at the surface
ROOM_LIGHT = np.array([0.3, 0.8, -1.0]) / np.linalg.norm([0.3, 0.8, -1.0])
#: |x| from which float32 erf(x) is exactly ±1 (from 3.92 on; checked by a test)
ERF_SATURATES = np.float32(4.0)
#: Frames from this many pixels compute the sheet's signal in two halves, one per core.
FRAME_SPLIT_PIXELS = 500_000
#: Share of a precomputation's time in each stage, for its progress (measured at 320×240 and
#: 640×480 with the sphere and the dot target; every stage grows with the pixel count):
#: viewing-ray crossings, the fan-ray shadow table, the per-pixel blocks; the surface terms
#: and specks take the rest.
STAGE_SHARES = {"crossings": 0.18, "shadows": 0.12, "blocks": 0.68}
#: The compiled loops of the precomputation (`_render_kernels`; None: the numpy passages).
_lit_kernel, _nodes_kernel, _windows_kernel, _signal_kernel = lazy_kernels(
    "processing.rig._render_kernels", "LTSTUDIO_RENDER", "renderer loops",
    "shadow_lit", "place_nodes", "cut_windows", "sheet_signal")


MAX_BENDS = 12              # refractions traced along one viewing path (index mismatch)
MIN_SEGMENT_MM = 1e-5       # a crossing closer than this to a bend is the bend itself


def trace_path(intersector: MeshIntersector, origin: np.ndarray, direction: np.ndarray,
               length_mm: float, relative_index: float, exit_distance: Callable
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """The refracted path of one viewing ray through a clear object in the liquid.

    From ``origin`` along unit ``direction`` (``length_mm`` to the tank's far side), the ray
    refracts at each crossing of the mesh: into the object with indices 1 → ``relative_index``,
    out of it with the inverse (vector Snell's law on the crossed cell's normal; a totally
    reflected ray reflects and stays inside). ``exit_distance(points, directions)`` gives the
    distance to where a segment leaves the tank.

    Returns
    -------
    crossings_s, cells, bend_points, bend_directions, end_s
        Arc lengths of the crossings along the path and the crossed cells, the crossing points
        and the directions after them ((k, 3) each), and the path's arc length at the tank.
    """
    from processing.optics.refraction import refract

    point, d = np.asarray(origin, float), np.asarray(direction, float)
    travelled, remaining = 0.0, float(length_mm)
    crossings, cells, points, directions = [], [], [], []
    inside = False
    for _ in range(MAX_BENDS):
        s, ids = intersector.hits(point, d, remaining)
        keep = s > MIN_SEGMENT_MM
        s, ids = s[keep], ids[keep]
        if not s.size:
            break
        point = point + s[0] * d
        travelled += float(s[0])
        normal = intersector.cell_normals[ids[0]]
        n_from, n_to = (relative_index, 1.0) if inside else (1.0, relative_index)
        bent, tir = refract(d[None, :], normal, n_from, n_to)
        if tir[0]:
            oriented = normal if float(normal @ d) < 0 else -normal
            d = d - 2.0 * float(d @ oriented) * oriented
        else:
            d = bent[0] / np.linalg.norm(bent[0])
            inside = not inside
        crossings.append(travelled)
        cells.append(int(ids[0]))
        points.append(point)
        directions.append(d)
        remaining = float(exit_distance(point[None, :], d[None, :])[0])
    end = travelled + remaining
    return (np.array(crossings), np.array(cells, dtype=np.int64),
            np.array(points).reshape(-1, 3), np.array(directions).reshape(-1, 3), end)


@dataclass
class ViewingPaths:
    """The bent viewing rays of one turntable angle (index mismatch), per pixel.

    Bend k of pixel i is at arc length ``bend_s[i, k]`` (sorted; ``inf`` where unused) at
    ``bend_points[i, k]``, after which the path runs along ``bend_directions[i, k]``; before
    the first bend it is the straight ray ``o + s·d``.
    """

    bend_s: np.ndarray            # (N, MAX_BENDS)
    bend_points: np.ndarray       # (N, MAX_BENDS, 3)
    bend_directions: np.ndarray   # (N, MAX_BENDS, 3)

    @classmethod
    def straight(cls, n: int) -> ViewingPaths:
        return cls(np.full((n, MAX_BENDS), np.inf), np.zeros((n, MAX_BENDS, 3)),
                   np.zeros((n, MAX_BENDS, 3)))

    def points(self, rows, origins: np.ndarray, directions: np.ndarray,
               s: np.ndarray) -> np.ndarray:
        """Points at arc lengths ``s`` ((m,) or (m, K)) along the paths of pixels ``rows``
        (an index array or a slice; ``origins``/``directions`` their straight rays)."""
        bend_s = self.bend_s[rows]
        flat = s.ndim == 1
        s2 = s[:, None] if flat else s
        straight = origins[:, None, :] + s2[..., None] * directions[:, None, :]
        k = np.sum(bend_s[:, None, :] <= s2[..., None], axis=-1)        # bends passed
        bent = k > 0
        if bent.any():
            r, c = np.nonzero(bent)
            j = k[r, c] - 1
            point = self.bend_points[rows][r, j]
            step = (s2[r, c] - bend_s[r, j])[:, None]
            straight[r, c] = point + step * self.bend_directions[rows][r, j]
        return straight[:, 0] if flat else straight


# --- per-angle precomputation -----------------------------------------------------------------

@dataclass
class ShadowTable:
    """First-hit distance in the liquid of the fan ray (θᵢ, φⱼ), on a regular grid."""

    galvo0: float
    galvo_step: float
    fan0: float
    fan_step: float
    first_hit_mm: np.ndarray     # (n_galvo, n_fan), inf where the ray is unobstructed

    def lit(self, galvo: np.ndarray, fan: np.ndarray, path_mm: np.ndarray) -> np.ndarray:
        """Fraction (0…1, bilinear) of the neighbouring fan rays that reach ``path_mm``."""
        kernel = _lit_kernel()
        if kernel is not None:
            galvo, fan, path_mm = np.broadcast_arrays(galvo, fan, path_mm)
            out = np.empty(path_mm.shape)
            kernel(*(np.ascontiguousarray(a, dtype=float).reshape(-1)
                     for a in (galvo, fan, path_mm)), self.galvo0, self.galvo_step, self.fan0,
                   self.fan_step, self.first_hit_mm, SHADOW_TOLERANCE_MM, out.reshape(-1))
            return out
        n_g, n_f = self.first_hit_mm.shape
        gi = np.clip((galvo - self.galvo0) / self.galvo_step, 0.0, n_g - 1.000001)
        fj = np.clip((fan - self.fan0) / self.fan_step, 0.0, n_f - 1.000001)
        i0, j0 = gi.astype(np.int64), fj.astype(np.int64)
        wi, wj = gi - i0, fj - j0
        table = self.first_hit_mm
        reach = path_mm - SHADOW_TOLERANCE_MM
        total = np.zeros_like(path_mm)
        for di, dj, w in ((0, 0, (1 - wi) * (1 - wj)), (1, 0, wi * (1 - wj)),
                          (0, 1, (1 - wi) * wj), (1, 1, wi * wj)):
            total += w * (reach < table[i0 + di, j0 + dj])
        return total


@dataclass
class AnglePrecompute:
    """Everything a frame at one turntable angle needs, per pixel (flattened, row-major)."""

    galvo_lo: np.ndarray       # (N,) θ of the first node
    galvo_span: np.ndarray     # (N,) θ range of the nodes (> 0)
    nodes: np.ndarray          # (NODES, N) electrons per unit window at the reference exposure
    #                            (node-major: a frame reads neighbouring pixels' nodes together)
    window_a: np.ndarray       # (N, J) lit θ-intervals [a, b] (a == b: unused)
    window_b: np.ndarray
    sigma_galvo: np.ndarray    # (N,) sheet σ in θ at the pixel
    hit_galvo: np.ndarray      # (N,) θ of the sheet at the surface hit (nan: no hit)
    surface_amp: np.ndarray    # (N,) specular + bright-line electrons when the sheet is there
    ambient: np.ndarray        # (N,) electrons under room light
    speck_index: np.ndarray    # particles/bubbles: pixel, θ, amplitude (< 0: bubble, fraction)
    speck_galvo: np.ndarray
    speck_amp: np.ndarray
    shadow: ShadowTable
    first_hit_mm: np.ndarray   # (N,) viewing-ray distance in the liquid to the object (inf)
    paths: ViewingPaths | None = None   # bent viewing rays (index mismatch); None: straight


def sheet_window(window_a: np.ndarray, window_b: np.ndarray, galvo: float,
                 scale: np.ndarray) -> np.ndarray:
    """The Gaussian sheet's share (float32) of each pixel's lit θ-intervals ``[a, b]``
    (``(N, J)``; a ≥ b: unused) at galvo angle ``galvo``: Σⱼ ½ (erf((bⱼ − θ)·s) −
    erf((aⱼ − θ)·s)), ``scale`` s = 1 / (√2 σ) per pixel.

    float32 erf is exactly ±1 beyond |x| ≥ `ERF_SATURATES`, so an interval whose two edges
    are that far from the sheet adds exactly 1 (the sheet inside it) or 0; erf runs only for
    the few pixels with an edge near the sheet — the direct sum's values, bit for bit."""
    window = np.zeros(window_a.shape[0], np.float32)
    for j in range(window_a.shape[1]):
        a, b = window_a[:, j], window_b[:, j]
        used = b > a
        if not used.any():
            continue
        xa, xb = (a - galvo) * scale, (b - galvo) * scale
        settled = (np.abs(xa) >= ERF_SATURATES) & (np.abs(xb) >= ERF_SATURATES)
        window[used & settled & (xa < 0) & (xb > 0)] += np.float32(1.0)
        edge = np.flatnonzero(used & ~settled)
        if len(edge):
            window[edge] += 0.5 * (erf(xb[edge]) - erf(xa[edge]))
    return window


class RigRenderer:
    """Renders frames of a `SceneSetup` for a camera of ``width`` × ``height`` pixels."""

    def __init__(self, setup: SceneSetup, width: int, height: int, *, cache_size: int = 3):
        self.setup = setup
        self.width, self.height = int(width), int(height)
        self.geometry = RigGeometry(setup.rig, self.width, self.height, setup.mode)
        self.sensor = SensorModel(full_well_e=float(setup.rig["camera"]["full_well_e"]),
                                  read_noise_e=float(setup.rig["camera"]["read_noise_e"]))
        self._cache: OrderedDict[float, AnglePrecompute] = OrderedDict()
        self._cache_size = cache_size
        self._lock = threading.Lock()
        self._activity_lock = threading.Lock()       # never held while computing
        self._activity: tuple[str, float] | None = None
        self._viewing_rays()

    # viewing rays (static: the camera and the wall do not move) ----------------------------
    def _viewing_rays(self) -> None:
        g = self.geometry
        v, u = np.mgrid[0:self.height, 0:self.width]
        origins, directions = g.camera.pixel_rays(u.ravel().astype(float), v.ravel().astype(float))
        crossing = cross_wall(origins, directions, g.front_wall, 1.0, g.n_liquid)
        self.ray_origins = crossing.inner_points
        self.ray_directions = np.where(crossing.valid[:, None], crossing.liquid_directions,
                                       np.array([0.0, 0.0, 1.0]))
        self.ray_valid = crossing.valid & g.tank.contains(crossing.inner_points, 1e-3)
        self.ray_exit_mm = np.where(self.ray_valid,
                                    g.tank.exit_distance(self.ray_origins, self.ray_directions),
                                    0.0)

    # public API -----------------------------------------------------------------------------
    def precompute(self, angle_rad: float) -> AnglePrecompute:
        """The per-pixel tables for turntable angle ``angle_rad`` (cached)."""
        key = round(float(angle_rad), 12)
        with self._lock:
            cached = self._cache.get(key)
            if cached is not None:
                self._cache.move_to_end(key)
                return cached
            self._set_activity((f"preparing the {_degrees_text(key)}° view", 0.0))
            try:
                pre = self._precompute(key)
            finally:
                self._set_activity(None)
            self._cache[key] = pre
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
            return pre

    def activity(self) -> tuple[str, float] | None:
        """What the renderer is busy with, for anyone waiting on a frame (any thread).

        Returns
        -------
        tuple or None
            ``(description, fraction done 0…1)`` while a turntable angle is precomputed, e.g.
            ``("preparing the 180° view", 0.45)``; ``None`` otherwise.
        """
        with self._activity_lock:
            return self._activity

    def electrons(self, angle_rad: float, galvo_rad: float, *, laser_on: bool = True,
                  room_light: bool = False, exposure_s: float | None = None) -> np.ndarray:
        """Mean signal (electrons, float32, (height, width)) of a frame, before noise."""
        pre = self.precompute(angle_rad)
        g = self.geometry
        scale = np.float32((exposure_s or g.reference_exposure_s) / g.reference_exposure_s)
        signal = np.full(pre.galvo_lo.shape, np.float32(g.optics["dark_electrons"]))
        if room_light:
            signal += pre.ambient
        if laser_on:
            signal += self._sheet_signal(pre, float(galvo_rad))
        return (signal * scale).reshape(self.height, self.width)

    def frame(self, angle_rad: float, galvo_rad: float, rng: np.random.Generator, *,
              laser_on: bool = True, room_light: bool = False, exposure_s: float | None = None,
              sensor: SensorModel | None = None) -> np.ndarray:
        """A noisy ``uint16`` frame (shot + read noise, quantised by ``sensor``)."""
        mean = self.electrons(angle_rad, galvo_rad, laser_on=laser_on, room_light=room_light,
                              exposure_s=exposure_s)
        return expose(mean, sensor or self.sensor, rng)

    def sheet_flux(self, points_mm: np.ndarray, angle_rad: float) -> dict[str, np.ndarray]:
        """Sheet coordinates and the laser flux (transmitted · spreading · lit) at points."""
        pre = self.precompute(angle_rad)
        return self._flux(np.asarray(points_mm, float), pre.shadow)

    # frame evaluation -----------------------------------------------------------------------
    def _sheet_signal(self, pre: AnglePrecompute, galvo: float) -> np.ndarray:
        kernel = _signal_kernel()
        if kernel is not None:
            signal = np.empty(pre.galvo_lo.shape, np.float32)
            n = len(signal)

            def part(rows: slice) -> None:
                kernel(np.float32(galvo), pre.galvo_lo[rows], pre.galvo_span[rows],
                       pre.nodes[:, rows], pre.window_a[rows], pre.window_b[rows],
                       pre.sigma_galvo[rows], ERF_SATURATES, signal[rows])

            if n < FRAME_SPLIT_PIXELS or WORKERS == 1:
                part(slice(None))
            else:                               # both cores: the kernel releases the GIL
                half = n // 2
                list(_frame_pool().map(part, (slice(0, half), slice(half, n))))
        else:
            signal = self._interpolated_window(pre, galvo)
        near = np.abs(pre.hit_galvo - galvo) < 5 * pre.sigma_galvo
        if near.any():
            d = (pre.hit_galvo[near] - galvo) / pre.sigma_galvo[near]
            signal[near] += pre.surface_amp[near] * np.exp(-0.5 * d * d)
        if pre.speck_index.size:
            d = (pre.speck_galvo - galvo) / pre.sigma_galvo[pre.speck_index]
            profile = np.exp(-0.5 * d * d).astype(np.float32)
            bright = pre.speck_amp > 0
            np.add.at(signal, pre.speck_index[bright], pre.speck_amp[bright] * profile[bright])
            dark = ~bright
            signal[pre.speck_index[dark]] *= 1 + pre.speck_amp[dark] * profile[dark]
        return signal

    @staticmethod
    def _interpolated_window(pre: AnglePrecompute, galvo: float) -> np.ndarray:
        """The nodes interpolated at the sheet's θ times `sheet_window` (float32; the numpy
        passage of the compiled `_render_kernels.sheet_signal`)."""
        f = (np.float32(galvo) - pre.galvo_lo) / pre.galvo_span * np.float32(NODES - 1)
        f = np.clip(f, 0.0, NODES - 1.0001)
        i0 = f.astype(np.int64)
        w = (f - i0).astype(np.float32)
        flat = pre.nodes.reshape(-1)
        base = i0 * len(i0) + np.arange(len(i0))
        value = flat[base] * (1 - w) + flat[base + len(i0)] * w
        scale = np.float32(1.0 / math.sqrt(2.0)) / pre.sigma_galvo
        return value * sheet_window(pre.window_a, pre.window_b, galvo, scale)

    # precomputation -------------------------------------------------------------------------
    def _set_activity(self, activity: tuple[str, float] | None) -> None:
        with self._activity_lock:
            self._activity = activity

    def _stage(self, name: str, total: int) -> Callable[[float], None]:
        """A thread-safe reporter of stage ``name``'s progress: called with the count of its
        ``total`` work items done (blocks may finish in any order), it sets `activity`."""
        names = list(STAGE_SHARES)
        start = sum(STAGE_SHARES[n] for n in names[:names.index(name)])
        share = STAGE_SHARES[name]

        def done(count: float) -> None:
            fraction = start + share * min(count / total, 1.0) if total else start + share
            with self._activity_lock:
                if self._activity is not None and fraction > self._activity[1]:
                    self._activity = (self._activity[0], fraction)

        return done

    def _scene_meshes(self, angle: float):
        setup = self.setup
        mesh = setup.world_mesh(angle)
        intersector = MeshIntersector(mesh)
        inclusions = (np.empty((0, 3)), np.empty(0))
        if "needles" in setup.artifacts and setup.target is None:
            centres, radii = inclusion_spheres(setup)
            inclusions = (centres @ turntable_rotation(angle).T, radii)
        return intersector, inclusions

    def _flux(self, points: np.ndarray, shadow: ShadowTable) -> dict[str, np.ndarray]:
        g = self.geometry
        sc = g.projector.sheet_coordinates(points, g.n_liquid)
        in_fan = np.abs(sc.fan_rad) <= g.projector.fan_half_angle_rad
        lit = shadow.lit(sc.galvo_rad, sc.fan_rad, sc.liquid_path_mm)
        transmitted = transmitted_fraction(sc.liquid_path_mm, g.attenuation_per_mm)
        spreading = g.reference_path_mm / sc.total_path_mm
        unshadowed = transmitted * spreading * in_fan * sc.valid
        return {"galvo_rad": sc.galvo_rad, "fan_rad": sc.fan_rad, "flux": unshadowed * lit,
                "unshadowed": unshadowed, "lit": lit,
                "transmitted": transmitted, "liquid_path_mm": sc.liquid_path_mm,
                "liquid_direction": sc.liquid_direction, "in_fan": in_fan}

    def _shadow_table(self, intersector: MeshIntersector, inclusions, galvo_range,
                      on_progress: Callable[[float], None] | None = None,
                      opaque: bool | None = None) -> ShadowTable:
        g = self.geometry
        n_g = int(np.clip(2 * self.width, 192, 1600))
        n_f = int(np.clip(self.height, 96, 960))
        lo, hi = galvo_range
        margin = 0.02 * (hi - lo) + 1e-3
        galvo = np.linspace(lo - margin, hi + margin, n_g)
        fan = np.linspace(-g.projector.fan_half_angle_rad, g.projector.fan_half_angle_rad, n_f)
        if opaque is None:
            opaque = self.setup.mode == "surface" or self.setup.target is not None
        first = np.full((n_g, n_f), np.inf)
        # galvo rows in chunks on the worker threads (numpy and the tracer release the GIL)
        chunks = np.array_split(np.arange(n_g), min(n_g, 4 * WORKERS))
        done, lock = [0], threading.Lock()

        def trace(rows: np.ndarray) -> None:
            gg, ff = np.meshgrid(galvo[rows], fan, indexing="ij")
            rays = g.projector.rays_in_liquid(gg.ravel(), ff.ravel(), g.n_liquid)
            origins = rays.inner_points
            dirs = np.where(rays.valid[:, None], rays.liquid_directions,
                            np.array([0.0, 0.0, 1.0]))
            lengths = np.where(rays.valid, g.tank.exit_distance(origins, dirs), 0.0)
            hits = np.full(len(origins), np.inf)
            if opaque:                        # an opaque object (or target) stops the sheet
                hits = intersector.first_hits(origins, dirs, lengths)
            if len(inclusions[1]):
                hits = np.minimum(hits, sphere_first_hits(origins, dirs, *inclusions))
            first[rows] = hits.reshape(len(rows), n_f)
            if on_progress is not None:
                with lock:
                    done[0] += len(rows)
                    on_progress(done[0] / n_g)

        with ThreadPoolExecutor(max_workers=WORKERS) as pool:
            list(pool.map(trace, chunks))
        return ShadowTable(float(galvo[0]), float(galvo[1] - galvo[0]), float(fan[0]),
                           float(fan[1] - fan[0]), first)

    def _precompute(self, angle: float) -> AnglePrecompute:
        g, setup = self.geometry, self.setup
        intersector, inclusions = self._scene_meshes(angle)
        n = len(self.ray_origins)
        o, d, valid = self.ray_origins, self.ray_directions, self.ray_valid
        exit_mm = self.ray_exit_mm
        opaque = setup.mode == "surface" or setup.target is not None
        # with an index mismatch the viewing rays bend at the object (a target is opaque)
        paths = ViewingPaths.straight(n) if (setup.index_mismatch and not opaque) else None
        if paths is not None:
            exit_mm = exit_mm.copy()           # the bent path's length to the far wall
            relative_index = 1.0 + emission_index_ratio(setup.rig)
        # object crossings along every viewing ray
        first_hit = np.full(n, np.inf)
        hit_cell = np.full(n, -1, dtype=np.int64)
        intervals = np.zeros((n, MAX_INTERVALS, 2))
        intervals[:, 0, 1] = exit_mm
        candidates = np.flatnonzero(valid & intersector.candidates(o, d, exit_mm))
        crossings_done = self._stage("crossings", len(candidates))
        if paths is None:
            self._straight_crossings(intersector, candidates, exit_mm, opaque, first_hit,
                                     hit_cell, intervals, crossings_done)
        else:
            self._bent_crossings(intersector, candidates, exit_mm, relative_index, paths,
                                 first_hit, hit_cell, intervals, crossings_done)
        visible_end = np.where(opaque, np.minimum(first_hit, exit_mm), exit_mm)
        visible_end = np.where(valid, visible_end, 0.0)
        # galvo range seen by the camera: θ at the wall and at the visible end of each ray
        far_ends = (o + visible_end[:, None] * d) if paths is None else \
            paths.points(slice(None), o, d, visible_end)
        ends = g.projector.galvo_angles(np.concatenate([o[valid], far_ends[valid]]),
                                        g.n_liquid)
        galvo_range = (float(ends.min()), float(ends.max())) if ends.size else (-0.2, 0.2)
        shadows_done = self._stage("shadows", 1)
        shadow = self._shadow_table(intersector, inclusions, galvo_range, shadows_done, opaque)
        shadows_done(1)
        pre = AnglePrecompute(
            galvo_lo=np.zeros(n, np.float32), galvo_span=np.ones(n, np.float32),
            nodes=np.zeros((NODES, n), np.float32),
            window_a=np.zeros((n, MAX_INTERVALS), np.float32),
            window_b=np.zeros((n, MAX_INTERVALS), np.float32),
            sigma_galvo=np.ones(n, np.float32), hit_galvo=np.full(n, np.nan, np.float32),
            surface_amp=np.zeros(n, np.float32), ambient=np.zeros(n, np.float32),
            speck_index=np.empty(0, np.int64), speck_galvo=np.empty(0, np.float32),
            speck_amp=np.empty(0, np.float32), shadow=shadow, first_hit_mm=first_hit,
            paths=paths)
        blocks = [slice(start, min(start + CHUNK, n)) for start in range(0, n, CHUNK)]
        blocks_done, finished = self._stage("blocks", len(blocks)), itertools.count(1)

        def block(b: slice) -> None:
            self._precompute_block(pre, b, visible_end[b], intervals[b])
            blocks_done(next(finished))          # count() is atomic under the GIL

        # blocks write disjoint rows; numpy releases the GIL, so the cores share the work
        with ThreadPoolExecutor(max_workers=WORKERS) as pool:
            list(pool.map(block, blocks))
        self._surface_terms(pre, intersector, angle, hit_cell)
        self._specks(pre, visible_end)
        pre.hit_galvo[~np.isfinite(pre.hit_galvo)] = np.nan
        log.debug("precomputed angle %.4f rad: %d pixels, %d object candidates", angle, n,
                  len(candidates))
        return pre

    def _straight_crossings(self, intersector: MeshIntersector, candidates: np.ndarray,
                            exit_mm: np.ndarray, opaque: bool, first_hit: np.ndarray,
                            hit_cell: np.ndarray, intervals: np.ndarray,
                            crossings_done: Callable[[float], None]) -> None:
        """The object's crossings along the straight viewing rays ``candidates``: the first
        one (distance and cell) and the liquid intervals (up to the first, when opaque)."""
        o, d = self.ray_origins[candidates], self.ray_directions[candidates]
        s, cells, count = intersector.all_hits(
            o, d, exit_mm[candidates],
            on_progress=lambda f: crossings_done(f * len(candidates)))
        crossed = count > 0
        rows = candidates[crossed]
        s, cells, count = s[crossed], cells[crossed], count[crossed]
        first_hit[rows], hit_cell[rows] = s[:, 0], cells[:, 0]
        if opaque:
            intervals[rows, 0, 1] = s[:, 0]
        else:
            intervals[rows] = _liquid_segments(s, count, exit_mm[rows])

    def _bent_crossings(self, intersector: MeshIntersector, candidates: np.ndarray,
                        exit_mm: np.ndarray, relative_index: float, paths: ViewingPaths,
                        first_hit: np.ndarray, hit_cell: np.ndarray, intervals: np.ndarray,
                        crossings_done: Callable[[float], None]) -> None:
        """The bent viewing paths of ``candidates`` (index mismatch) ray by ray: their bends,
        the first crossing and the liquid intervals; ``exit_mm`` becomes each path's length."""
        o, d = self.ray_origins, self.ray_directions
        for start in range(0, len(candidates), PROGRESS_RAYS):
            for i in candidates[start:start + PROGRESS_RAYS]:
                s, cells, bend_p, bend_d, exit_mm[i] = trace_path(
                    intersector, o[i], d[i], float(exit_mm[i]), relative_index,
                    self.geometry.tank.exit_distance)
                paths.bend_s[i, :len(s)] = s
                paths.bend_points[i, :len(s)] = bend_p
                paths.bend_directions[i, :len(s)] = bend_d
                if not s.size:
                    continue
                first_hit[i], hit_cell[i] = s[0], cells[0]
                intervals[i] = _liquid_segments(s[None], np.array([len(s)]),
                                                exit_mm[i:i + 1])[0]
            crossings_done(start + PROGRESS_RAYS)

    def _precompute_block(self, pre: AnglePrecompute, block: slice, end: np.ndarray,
                          intervals: np.ndarray) -> None:
        g = self.geometry
        o, d = self.ray_origins[block], self.ray_directions[block]
        valid = self.ray_valid[block] & (end > 1e-6)
        m = len(o)
        # coarse θ(s) along each ray, made monotonic (it is, for both rig layouts)
        s_coarse = end[:, None] * np.linspace(0.0, 1.0, COARSE_SAMPLES)[None, :]
        pts = self._along(pre, block, o, d, s_coarse)
        # θ and |∇θ| (forward differences of GRADIENT_STEP_MM) at the coarse samples
        theta, grad_coarse = g.projector.galvo_angles(pts, g.n_liquid,
                                                      gradient_step=GRADIENT_STEP_MM)
        theta = np.maximum.accumulate(theta, axis=1)
        lo, hi = theta[:, 0], theta[:, -1]
        span = np.where(hi - lo > 1e-9, hi - lo, 1e-9)
        targets = lo[:, None] + span[:, None] * np.linspace(0.0, 1.0, NODES)[None, :]
        nodes_kernel = _nodes_kernel()
        if nodes_kernel is not None:
            s_nodes, slope, grad_nodes = np.empty((3, m, NODES))
            nodes_kernel(theta, s_coarse, grad_coarse, targets, s_nodes, slope, grad_nodes)
        else:
            s_nodes, slope, grad_nodes = self._place_nodes(theta, s_coarse, grad_coarse,
                                                           targets)
        nodes = self._along(pre, block, o, d, s_nodes)
        flux = self._flux(nodes, pre.shadow)
        # nodes keep the smooth part; shadow edges become exact window bounds (below)
        smooth = flux["unshadowed"]
        lit = flux["lit"] >= 0.5
        # |∇θ| along the ray: the sheet σ in θ and the 1/cos path-length factor |∇θ| / |dθ/ds|
        grad_norm = grad_coarse.mean(axis=1)
        inv_cos = np.minimum(grad_nodes / np.abs(slope), 1.0 / MIN_COS)
        value = g.peak_electrons * smooth * inv_cos
        value[~valid] = 0.0
        pre.nodes[:, block] = value.T.astype(np.float32)
        pre.galvo_lo[block] = lo.astype(np.float32)
        pre.galvo_span[block] = span.astype(np.float32)
        pre.sigma_galvo[block] = np.maximum(g.sheet_sigma_mm * grad_norm, 1e-9).astype(np.float32)
        # visible θ-intervals from the distance intervals (θ(s) by the coarse samples)
        visible_a = np.stack([self._theta_at(intervals[:, j, 0], s_coarse, theta)
                              for j in range(MAX_INTERVALS)], axis=1)
        visible_b = np.stack([self._theta_at(intervals[:, j, 1], s_coarse, theta)
                              for j in range(MAX_INTERVALS)], axis=1)
        used = valid[:, None] & (intervals[:, :, 1] > intervals[:, :, 0])
        window_a = np.where(used, visible_a, 0.0)
        window_b = np.where(used, visible_b, 0.0)
        dark = valid & ~lit.any(axis=1)
        window_a[dark] = window_b[dark] = 0.0
        mixed = np.flatnonzero(valid & lit.any(axis=1) & ~lit.all(axis=1))
        if mixed.size:
            self._split_at_shadow_edges(pre, mixed, o, d, s_nodes, lit, targets,
                                        window_a, window_b, block)
        pre.window_a[block] = window_a.astype(np.float32)
        pre.window_b[block] = window_b.astype(np.float32)

    @staticmethod
    def _place_nodes(theta: np.ndarray, s_coarse: np.ndarray, grad_coarse: np.ndarray,
                     targets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance, slope dθ/ds and |∇θ| of each θ target along the coarse samples'
        piecewise-linear θ(s) (the numpy passage of `_render_kernels.place_nodes`)."""
        s_nodes = np.zeros(targets.shape)
        slope = np.full(targets.shape, 1e-9)
        grad_nodes = np.zeros(targets.shape)
        for k in range(theta.shape[1] - 1):
            t0, t1 = theta[:, k:k + 1], theta[:, k + 1:k + 2]
            inside = (targets >= t0) & (targets <= t1)
            dt = np.where(t1 - t0 > 1e-15, t1 - t0, 1e-15)
            frac = (targets - t0) / dt
            ds = (s_coarse[:, k + 1] - s_coarse[:, k])[:, None]
            s_nodes = np.where(inside, s_coarse[:, k:k + 1] + frac * ds, s_nodes)
            slope = np.where(inside, dt / np.where(ds > 0, ds, 1.0), slope)
            grad_nodes = np.where(inside, grad_coarse[:, k:k + 1] * (1 - frac)
                                  + grad_coarse[:, k + 1:k + 2] * frac, grad_nodes)
        return s_nodes, slope, grad_nodes

    def _split_at_shadow_edges(self, pre, rows, o, d, s_nodes, lit, targets, window_a,
                               window_b, block: slice = slice(None)) -> None:
        """Cut the visible windows of ``rows`` where the ray enters or leaves a shadow.

        Each change of the lit state between two nodes is refined by bisection along the ray
        to the exact shadow boundary, so edges stay sharp whatever the node spacing.
        """
        g = self.geometry
        change = lit[rows, 1:] != lit[rows, :-1]
        r_idx, m_idx = np.nonzero(change)
        pix = rows[r_idx]
        s_lo, s_hi = s_nodes[pix, m_idx], s_nodes[pix, m_idx + 1]
        lit_lo = lit[pix, m_idx]
        for _ in range(EDGE_BISECTIONS):
            s_mid = 0.5 * (s_lo + s_hi)
            pts = self._along(pre, _rows_of(block, pix), o[pix], d[pix], s_mid)
            mid_lit = self._flux(pts, pre.shadow)["lit"] >= 0.5
            same = mid_lit == lit_lo
            s_lo, s_hi = np.where(same, s_mid, s_lo), np.where(same, s_hi, s_mid)
        edge = 0.5 * (s_lo + s_hi)
        edge_theta = g.projector.galvo_angles(
            self._along(pre, _rows_of(block, pix), o[pix], d[pix], edge), g.n_liquid)
        windows_kernel = _windows_kernel()
        if windows_kernel is not None:
            windows_kernel(rows, r_idx, edge_theta, ~lit_lo, lit[rows, 0], targets[rows, 0],
                           targets[rows, -1], window_a, window_b)
            return
        for r in np.unique(r_idx):
            p = rows[r]
            mine = r_idx == r
            edges, rising = edge_theta[mine], ~lit_lo[mine]
            runs, start = [], (targets[p, 0] if lit[p, 0] else None)
            for theta_e, up in zip(edges, rising):
                if up:
                    start = theta_e
                elif start is not None:
                    runs.append((start, theta_e))
                    start = None
            if start is not None:
                runs.append((start, targets[p, -1] + 1.0))
            windows = []
            for a, b in zip(window_a[p], window_b[p]):
                if b <= a:
                    continue
                for ra, rb in runs:
                    lo_, hi_ = max(a, ra), min(b, rb)
                    if hi_ > lo_:
                        windows.append((lo_, hi_))
            window_a[p] = window_b[p] = 0.0
            for j, (a, b) in enumerate(windows[:MAX_INTERVALS]):
                window_a[p, j], window_b[p, j] = a, b

    @staticmethod
    def _along(pre: AnglePrecompute, rows, o: np.ndarray, d: np.ndarray,
               s: np.ndarray) -> np.ndarray:
        """Points at distance ``s`` ((m,) or (m, K)) along the viewing paths of pixels ``rows``
        (straight rays ``o``, ``d``): the bent paths under an index mismatch, else o + s·d."""
        if pre.paths is None:
            return o + s[:, None] * d if s.ndim == 1 else o[:, None, :] + s[..., None] * d[:, None, :]
        return pre.paths.points(rows, o, d, s)

    @staticmethod
    def _theta_at(s: np.ndarray, s_coarse: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """θ at distances ``s`` by linear interpolation of each ray's coarse samples."""
        end = s_coarse[:, -1]
        frac = np.where(end > 0, np.clip(s / np.where(end > 0, end, 1.0), 0.0, 1.0), 0.0)
        pos = frac * (COARSE_SAMPLES - 1)
        k = np.minimum(pos.astype(np.int64), COARSE_SAMPLES - 2)
        w = pos - k
        rows = np.arange(len(s))
        return theta[rows, k] * (1 - w) + theta[rows, k + 1] * w

    def _surface_terms(self, pre: AnglePrecompute, intersector: MeshIntersector,
                       angle: float, hit_cell: np.ndarray) -> None:
        g, setup = self.geometry, self.setup
        opaque = setup.mode == "surface" or setup.target is not None
        optics = g.optics
        hit = np.isfinite(pre.first_hit_mm)
        idx = np.flatnonzero(hit)
        o, d = self.ray_origins[idx], self.ray_directions[idx]
        points = o + pre.first_hit_mm[idx, None] * d
        cells = hit_cell[idx]                  # the cell of each ray's first crossing
        normals = intersector.cell_normals[cells] if len(idx) else np.empty((0, 3))
        normals = np.where((np.sum(normals * d, axis=1) > 0)[:, None], -normals, normals)
        # room light (Lambert) with the albedo of the object or the printed target
        if setup.target is not None:
            local = points @ turntable_rotation(angle)       # world → target frame
            albedo = setup.target.albedo_at(local)
        else:
            albedo = np.full(len(idx), float(optics["object_albedo"]))
        shade = 0.35 + 0.65 * np.clip(normals @ ROOM_LIGHT, 0.0, None)
        ambient = np.full(len(pre.ambient), float(optics["background_albedo"]))
        ambient[idx] = albedo * shade
        pre.ambient[:] = (ambient * float(optics["ambient_electrons"])
                          * self.ray_valid).astype(np.float32)
        if not opaque or not len(idx):
            return
        flux = self._flux(points, pre.shadow)
        incident = flux["liquid_direction"]
        cos_i = np.clip(-np.sum(incident * normals, axis=1), 0.0, 1.0)
        lit_flux = flux["flux"] * (cos_i > 0)
        pre.hit_galvo[idx] = flux["galvo_rad"].astype(np.float32)
        amp = np.zeros(len(idx))
        if "bright_line" in setup.artifacts:
            amp += BRIGHT_LINE_STRENGTH * g.peak_electrons * lit_flux * cos_i * albedo
        if "reflections" in setup.artifacts:
            reflected = incident - 2 * np.sum(incident * normals, axis=1)[:, None] * normals
            lobe = np.clip(np.sum(reflected * -d, axis=1), 0.0, 1.0) ** 40
            amp += (SPECULAR_STRENGTH * float(optics["longpass_leak"]) * g.peak_electrons
                    * lit_flux * lobe)
        pre.surface_amp[idx] = amp.astype(np.float32)

    def _specks(self, pre: AnglePrecompute, visible_end: np.ndarray) -> None:
        """Suspended particles (bright) and bubbles (dark), fixed in the liquid (seed §3.6.2)."""
        if "particles" not in self.setup.artifacts:
            return
        g = self.geometry
        rng = np.random.default_rng([int(self.setup.seed), 11])
        n = len(self.ray_origins)
        count = max(8, int(0.002 * n))
        pixels = rng.integers(0, n, count)
        depth = rng.uniform(0.0, 1.0, count) * self.ray_exit_mm[pixels]
        kind_bubble = rng.uniform(size=count) < 0.35
        strength = rng.uniform(1.0, 4.0, count)
        visible = self.ray_valid[pixels] & (depth < visible_end[pixels])
        pixels, depth, kind_bubble, strength = (pixels[visible], depth[visible],
                                                kind_bubble[visible], strength[visible])
        points = self._along(pre, pixels, self.ray_origins[pixels],
                             self.ray_directions[pixels], depth)
        flux = self._flux(points, pre.shadow)
        amp = np.where(kind_bubble, -0.9, strength * g.peak_electrons * flux["flux"])
        pre.speck_index = pixels.astype(np.int64)
        pre.speck_galvo = flux["galvo_rad"].astype(np.float32)
        pre.speck_amp = amp.astype(np.float32)


def _liquid_segments(s: np.ndarray, count: np.ndarray, exit_mm: np.ndarray) -> np.ndarray:
    """The liquid intervals ``(m, MAX_INTERVALS, 2)`` of viewing rays through a clear object:
    from the wall to the first crossing, between the second and the third, …, the last one
    to the far wall ``exit_mm``; ``s`` the sorted crossings (``(m, ≥ count)``), ``count``
    their number (> 0). Unused intervals are (0, 0)."""
    m, width = len(s), 2 * MAX_INTERVALS
    bounds = np.repeat(exit_mm[:, None], width, axis=1).astype(float)
    bounds[:, 0] = 0.0
    inner = min(width - 1, s.shape[1])
    taken = np.arange(inner)[None, :] < count[:, None]
    bounds[:, 1:1 + inner] = np.where(taken, s[:, :inner], exit_mm[:, None])
    segments = bounds.reshape(m, MAX_INTERVALS, 2)
    pairs = (count + 3) // 2                   # [0, s…, exit] padded to an even length
    return np.where((np.arange(MAX_INTERVALS)[None, :] < pairs[:, None])[..., None],
                    segments, 0.0)


_frame_executor: ThreadPoolExecutor | None = None
_frame_executor_lock = threading.Lock()


def _frame_pool() -> ThreadPoolExecutor:
    """Two threads shared by every renderer for the halves of a large frame."""
    global _frame_executor
    with _frame_executor_lock:
        if _frame_executor is None:
            _frame_executor = ThreadPoolExecutor(2, "rig-frame")
        return _frame_executor


def _rows_of(block: slice, local: np.ndarray) -> np.ndarray:
    """Pixel indices of the rows ``local`` of a block."""
    return (block.start or 0) + local


def _degrees_text(angle_rad: float) -> str:
    """``3.14159…`` → ``"180"``, ``0.3927`` → ``"22.5"`` (never ``"-0"``)."""
    return f"{round(math.degrees(angle_rad), 1) + 0.0:g}"


def warm_up() -> float:
    """Compile (or load from numba's cache) every compiled kernel of the virtual rig — the
    sheet map, the ray tracer, the precomputation's loops, the frame's interpolation (both
    layouts) and the sensor's quantisation — by rendering a tiny frame; seconds taken (0
    without numba). The studio and the benchmarks call this before the rig's first frame."""
    import time

    from processing.rig.scene import SceneSetup

    started = time.perf_counter()
    if _signal_kernel() is None:
        return 0.0
    renderer = RigRenderer(SceneSetup(), 48, 36)
    renderer.frame(0.0, 0.0, np.random.default_rng(0))
    pre = renderer.precompute(0.0)
    halves = slice(0, len(pre.galvo_lo) // 2)          # the split frame's strided views
    _signal_kernel()(np.float32(0.0), pre.galvo_lo[halves], pre.galvo_span[halves],
                     pre.nodes[:, halves], pre.window_a[halves], pre.window_b[halves],
                     pre.sigma_galvo[halves], ERF_SATURATES,
                     np.empty(halves.stop, np.float32))
    return time.perf_counter() - started


# --- shared renderers ---------------------------------------------------------------------

_renderers: OrderedDict[tuple, RigRenderer] = OrderedDict()
_renderers_lock = threading.Lock()


def shared_renderer(setup: SceneSetup, width: int, height: int) -> RigRenderer:
    """A renderer for ``setup`` at this resolution, shared by every camera that asks (LRU 4)."""
    key = (setup.key, int(width), int(height))
    with _renderers_lock:
        renderer = _renderers.get(key)
        if renderer is None:
            renderer = _renderers[key] = RigRenderer(setup, width, height)
        _renderers.move_to_end(key)
        while len(_renderers) > 4:
            _renderers.popitem(last=False)
        return renderer


def existing_shared_renderer(setup: SceneSetup, width: int, height: int) -> RigRenderer | None:
    """The renderer `shared_renderer` made for ``setup`` at this resolution, if any; ``None``
    too while another thread builds one — it never waits (a display may ask)."""
    if not _renderers_lock.acquire(blocking=False):
        return None
    try:
        return _renderers.get((setup.key, int(width), int(height)))
    finally:
        _renderers_lock.release()
