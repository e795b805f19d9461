"""The volume pipeline of seed §3.6.2: space-time frames + calibration → occupancy volume and
isosurface mesh.

Steps 1–4 run on the space-time stack ``(t, v, u)`` block by block (`processing.volume.
filters`); step 5 resamples it into world voxels through the calibration
(`processing.volume.resample`) and extracts the 0.5 isosurface by VTK's flying edges.

Memory: frames are read ``chunk_frames`` at a time. A numpy frame array keeps the filtered
space-time occupancy (uint8) in memory; any other frame source (a session's Zarr store,
`SessionFrames`) keeps it in a temporary Zarr store on disk, so only blocks are ever held.
With ``use_dask`` the segmentation blocks (the heavy part of steps 1–2) run on a dask local
cluster (or the active Client; `processing.spacetime.out_of_core.local_cluster`). The
results are identical either way.
"""
from __future__ import annotations

import logging
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage

from processing.calibration.calibration_file import ScannerCalibration
from processing.volume import filters
from processing.volume.params import VolumeError, VolumeParams
from processing.volume.resample import GridMapping, WorldGrid, extend_rays, grid_for_box

log = logging.getLogger(__name__)

__all__ = ["VolumeError", "VolumeResult", "reconstruct_volume", "isosurface"]


@dataclass
class VolumeResult:
    """A reconstructed volume.

    ``occupancy`` float32 ``(z, y, x)`` in [0, 1]; ``origin_mm`` (x0, y0, z0) the world centre
    of voxel [0, 0, 0]; the mesh is the 0.5 isosurface in world mm.
    """

    occupancy: np.ndarray
    origin_mm: tuple[float, float, float]
    voxel_mm: float
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray
    object_voxels: int
    seconds: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    box: filters.ObjectBox | None = None
    shadows: int = 0
    max_correction_px: float = 0.0
    #: the ray field's continuation beyond the calibrated pixels (`resample.extend_rays`)
    ray_extension: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.occupancy.shape)


def _check_inputs(frames, calibration: ScannerCalibration, voxel_mm: float) -> None:
    mode = str(calibration.metadata.get("mode", "surface"))
    if mode != "volume":
        raise VolumeError(f"calibration: made for {mode} scans (metadata mode {mode!r}); a "
                          "volume scan needs a volume-mode calibration (simulate calibration "
                          "--mode volume, calibrate scanner)")
    shape = tuple(getattr(frames, "shape", ()))
    if len(shape) != 3 or min(shape) < 1:
        raise VolumeError(f"frames must be a (T, V, U) stack of monochrome frames, got shape "
                          f"{shape}")
    if shape[0] < 3:
        raise VolumeError(f"frames: a sweep of {shape[0]} frames has no reference frames")
    width, height = calibration.resolution
    if (shape[2], shape[1]) != (width, height):
        raise VolumeError(f"frames of {shape[2]}×{shape[1]} px do not match the calibration's "
                          f"{width}×{height} px")
    if not (isinstance(voxel_mm, (int, float)) and np.isfinite(voxel_mm) and voxel_mm > 0):
        raise VolumeError(f"voxel_mm must be a positive number, got {voxel_mm!r}")


class _Stack:
    """The filtered space-time occupancy of frames first … last (uint8), in memory or in a
    temporary Zarr store."""

    def __init__(self, shape: tuple[int, int, int], on_disk: bool, chunk_frames: int):
        self.folder = None
        if on_disk:
            import zarr

            self.folder = tempfile.mkdtemp(prefix="ltstudio-volume-")
            self.array = zarr.create_array(self.folder, shape=shape, dtype="uint8",
                                           chunks=(min(chunk_frames, shape[0]), *shape[1:]),
                                           fill_value=0)
        else:
            self.array = np.zeros(shape, np.uint8)
        self.shape = shape

    def read(self, t0, t1, v0=0, v1=None) -> np.ndarray:
        return np.asarray(self.array[t0:t1, v0:v1])

    def write(self, t0, v0, block) -> None:
        self.array[t0:t0 + len(block), v0:v0 + block.shape[1]] = block

    def close(self) -> None:
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)


def _ranges(start: int, stop: int, step: int):
    return [(a, min(a + step, stop)) for a in range(start, stop, step)]


def _read(frames, a: int, b: int) -> np.ndarray:
    return np.asarray(frames[a:b])


def _segment_task(frames, a, b, refs, params):
    return filters.segment_block(_read(frames, a, b), np.arange(a, b), refs, params)


def reconstruct_volume(frames, calibration: ScannerCalibration,
                       params: VolumeParams | None = None, *, voxel_mm: float = 0.1,
                       use_dask: bool = False, progress: Callable[[float, str], None] | None = None,
                       check: Callable[[], None] | None = None,
                       scheduler: str = "local-cluster", workers: int | None = None,
                       name: str = "the sweep") -> VolumeResult:
    """Reconstruct a clear object's volume from one sweep (seed §3.6.2).

    Parameters
    ----------
    frames
        ``(T, V, U)`` monochrome frames, sheet index t increasing: a numpy array, a
        ``zarr.Array`` or `processing.io.session.SessionFrames` (read range by range).
    calibration
        A volume-mode `ScannerCalibration` (metadata ``mode`` = "volume").
    params
        The steps' parameters (`VolumeParams`).
    voxel_mm
        Edge of the world voxels before ``params.downsample``.
    use_dask
        Segment the frame blocks on dask (``scheduler``: "local-cluster" — the active Client
        or a local cluster of ``workers`` processes —, "threads" or "synchronous").
    progress
        ``progress(fraction, text)`` between blocks.
    check
        Called between blocks; raises a `processing.cancellation.Cancelled` to stop.

    Raises
    ------
    VolumeError
        A surface-mode calibration, frames that do not match it, a sweep without reference
        frames, an object larger than the calibrated volume, or an empty result.
    """
    params = params or VolumeParams()
    _check_inputs(frames, calibration, voxel_mm)
    started = time.perf_counter()
    stages: dict[str, float] = {}
    total, height, width = (int(n) for n in frames.shape)
    chunk = params.chunk_frames

    def report(fraction: float, text: str) -> None:
        if check is not None:
            check()
        if progress is not None:
            progress(float(min(1.0, max(0.0, fraction))), text)

    # 1. reference frames: the sheets that miss the object
    clock = time.perf_counter()
    dark = np.zeros(total, np.int64)
    for a, b in _ranges(0, total, chunk):
        report(0.1 * a / total, "finding the reference sheets")
        _, dark[a:b] = filters.frame_levels(_read(frames, a, b), params.threshold_fraction)
    first, last = filters.obstructed_range(dark, height * width, params, name)
    before, after = _read(frames, first - 1, first)[0], _read(frames, last + 1, last + 2)[0]
    filters.check_reference(before, first - 1, params, name)
    filters.check_reference(after, last + 1, params, name)
    refs = filters.make_references(before, after, first, last, params)
    middle = np.unique(np.linspace(first, last, 5).round().astype(int))
    refs = replace(refs, object_ratio=filters.object_ratio(
        ((_read(frames, t, t + 1), np.array([t])) for t in middle), refs, params))
    stages["reference"] = time.perf_counter() - clock

    # 1–2. segmentation and small regions, block by block
    clock = time.perf_counter()
    stack = _Stack((last - first + 1, height, width), not isinstance(frames, np.ndarray), chunk)
    try:
        blocks = _ranges(first, last + 1, chunk)
        stats = []
        if use_dask:
            results = _segment_dask(frames, blocks, refs, params, scheduler, workers, report)
        else:
            results = ((a, _segment_task(frames, a, b, refs, params)) for a, b in blocks)
        for index, (a, (stored, block_stats)) in enumerate(results):
            report(0.1 + 0.35 * index / len(blocks), "segmenting the sheets")
            stack.write(a - first, 0, stored)
            stats.append((a, block_stats))
        box = filters.merge_box(stats, (height, width), name)
        stages["segmentation"] = time.perf_counter() - clock

        # 3. needle shadows
        clock = time.perf_counter()
        report(0.45, "tracing needle shadows")
        shadows = np.zeros((stack.shape[0], height), bool)
        for a, b in _ranges(0, stack.shape[0], chunk):
            shadows[a:b] = filters.shadow_map(stack.read(a, b), box, params.shadow_margin_px)
        if shadows.sum() > params.max_shadow_fraction * (box.t[1] - box.t[0] + 1) \
                * (box.v[1] - box.v[0] + 1):
            raise VolumeError(f"{name}: the object reaches the image edge away from the laser "
                              f"({int(shadows.sum())} rows dark beyond its box: larger than the "
                              "calibrated volume)")
        count = 0
        if params.remove_shadows:
            count = filters.remove_shadows(lambda t0, t1, v0, v1: stack.read(t0, t1, v0, v1),
                                           stack.write, shadows, first, box, params,
                                           stack.shape)
        stages["shadows"] = time.perf_counter() - clock

        # 4. thin horizontal features
        clock = time.perf_counter()
        for a, b in _ranges(0, stack.shape[0], chunk):
            report(0.5 + 0.05 * a / stack.shape[0], "removing thin horizontal features")
            stack.write(a, 0, filters.remove_thin_horizontal(stack.read(a, b),
                                                             params.horizontal_min_height_px))
        stages["horizontal"] = time.perf_counter() - clock

        # 5. resampling into world voxels
        clock = time.perf_counter()
        calibration, extension = extend_rays(calibration, params.ray_extension * height)
        grid = grid_for_box(calibration, box.t, box.v, box.u, voxel_mm,
                            params.margin_voxels * params.downsample, name)
        mapping = GridMapping(calibration, grid, params.lattice_voxels,
                              (first - 1.0, last + 1.0))
        occupancy, grid = _resample(stack, first, mapping, grid, params, report)
        stages["resampling"] = time.perf_counter() - clock
    finally:
        stack.close()

    clock = time.perf_counter()
    report(0.95, "extracting the isosurface")
    object_voxels = int(np.count_nonzero(occupancy >= 0.5))
    if object_voxels == 0:
        raise VolumeError(f"{name}: the reconstructed volume is empty (no voxel ≥ 0.5)")
    vertices, faces = isosurface(occupancy, grid.origin_mm, grid.voxel_mm)
    if len(faces) == 0:
        raise VolumeError(f"{name}: the isosurface is empty")
    stages["isosurface"] = time.perf_counter() - clock
    report(1.0, "done")
    return VolumeResult(occupancy, grid.origin_mm, grid.voxel_mm, vertices, faces,
                        object_voxels, time.perf_counter() - started, stages, box, count,
                        mapping.max_correction_px, extension)


def _segment_dask(frames, blocks, refs, params, scheduler, workers, report):
    """Segmentation results ``(first frame, (stored, stats))`` in order, ``workers`` blocks
    at a time on dask."""
    import dask

    from processing.spacetime.median import default_workers
    from processing.spacetime.out_of_core import _compute_with, _is_zarr

    workers = default_workers() if workers is None else max(1, int(workers))
    source = frames
    if not isinstance(frames, np.ndarray) and not _is_zarr(frames):
        source = frames   # SessionFrames reopens its reader in a worker (it pickles its path)
    with _compute_with(scheduler, workers) as compute:
        for start in range(0, len(blocks), workers):
            group = blocks[start:start + workers]
            if isinstance(source, np.ndarray):
                tasks = [dask.delayed(filters.segment_block)(source[a:b], np.arange(a, b),
                                                              refs, params) for a, b in group]
            else:
                tasks = [dask.delayed(_segment_task, pure=False)(source, a, b, refs, params)
                         for a, b in group]
            for (a, _), result in zip(group, compute(tasks)):
                yield a, result


def _resample(stack: _Stack, first: int, mapping: GridMapping, grid: WorldGrid,
              params: VolumeParams, report) -> tuple[np.ndarray, WorldGrid]:
    """Trilinear samples of the stored stack at every voxel, downsampled; float32 (z, y, x)."""
    nz, ny, nx = grid.shape
    factor = params.downsample
    nz_out, ny_out, nx_out = nz // factor, ny // factor, nx // factor
    if min(nz_out, ny_out, nx_out) < 2:
        raise VolumeError(f"the grid {grid.shape} is too small for downsample {factor}")
    output = np.zeros((nz_out, ny_out, nx_out), np.float32)
    slab = max(factor, (max(1, 4_000_000 // (ny * nx)) // factor) * factor)
    for k0 in range(0, nz_out * factor, slab):
        k1 = min(k0 + slab, nz_out * factor)
        report(0.55 + 0.4 * k0 / nz, "resampling into world voxels")
        coords = np.stack([mapping.coordinates(k) for k in range(k0, k1)], axis=1)
        t = coords[0]
        finite = np.isfinite(t)
        if not finite.any():
            continue
        t0 = int(np.clip(np.floor(np.nanmin(t)) - first, 0, stack.shape[0] - 1))
        t1 = int(np.clip(np.ceil(np.nanmax(t)) - first + 1, t0 + 1, stack.shape[0]))
        block = stack.read(t0, t1)
        coords[0] -= first + t0
        coords[~np.isfinite(coords)] = -10.0
        values = ndimage.map_coordinates(block, coords, order=1, mode="constant", cval=0.0,
                                         output=np.float32, prefilter=False)
        values *= 1.0 / filters.FULL
        if factor > 1:
            values = values[:, :ny_out * factor, :nx_out * factor].reshape(
                (k1 - k0) // factor, factor, ny_out, factor, nx_out, factor).mean(axis=(1, 3, 5))
        output[k0 // factor:k1 // factor] = values
    shift = (factor - 1) / 2 * grid.voxel_mm
    return output, WorldGrid(tuple(o + shift for o in grid.origin_mm), grid.voxel_mm * factor,
                             output.shape)


def isosurface(occupancy: np.ndarray, origin_mm, voxel_mm: float,
               level: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The ``level`` isosurface of a (z, y, x) volume by VTK's flying edges: vertices (N, 3)
    world mm float64, triangles (M, 3) int64."""
    import pyvista as pv

    nz, ny, nx = occupancy.shape
    image = pv.ImageData(dimensions=(nx, ny, nz), spacing=(voxel_mm,) * 3,
                         origin=tuple(float(o) for o in origin_mm))
    image.point_data["occupancy"] = np.ascontiguousarray(occupancy, np.float32).ravel()
    surface = image.contour([level], scalars="occupancy", method="flying_edges")
    if surface.n_points == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    surface = surface.triangulate()
    return (np.asarray(surface.points, np.float64),
            np.asarray(surface.regular_faces, np.int64))
