"""``ltstudio bench volume``: time, memory and accuracy of the volume pipeline (seed §3.6.2) at
the seed's scales (issue 13: the mouse, 500 × 300 × 500, in ≤ 30 s; the bowl,
1100 × 720 × 1400, out of core in ≤ 4 GB).

A synthetic sweep of ``--size U×V×T`` voxels (T frames of U × V px, uint16) of an analytic clear
object — a rounded box filling most of the field, with two inclusions casting needle shadows —
seen through an analytic calibration (straight pinhole rays, planar sheets; `processing.volume.
synthetic`), reconstructed by `processing.volume.pipeline.reconstruct_volume` and scored
against the analytic object: RMS distance of the isosurface's vertices to its surface, IoU of
the occupancy (≥ 0.5) with the true solid at the voxel centres. The world voxel is the pixel's
footprint at the sheets (= the sheet spacing), so the volume has about U × V × T voxels before
downsampling.

In memory (default) the stack is a numpy array; ``--out-of-core`` writes it to a Zarr store on
disk first (not timed, one frame per chunk like a session) and reconstructs from the store —
the pipeline then keeps its intermediates in a temporary Zarr store — with ``--downsample``
(default 2 out of core, as the seed "after downsampling the data by a factor of 0.5"), so
the float32 occupancy is never held at full resolution.

Peak memory is this process's RSS high-water mark (``VmHWM``, reset before the timed part on
Linux) — dask workers' own peaks are added with ``--dask``; ``load_average`` is the 1, 5 and
15 minute load when the reconstruction ended (the machine may be shared).

JSON keys: ``size`` {u, v, t}, ``stack_mvoxel``, ``stack_gb`` (uint16), ``out_of_core``,
``store``, ``write_seconds`` (the store, untimed), ``stage_seconds`` {reference, segmentation,
shadows, horizontal, resampling, isosurface}, ``seconds`` (reconstruction, wall clock),
``mvoxel_per_s`` (stack voxels / seconds), ``cpu_seconds`` (the reconstruction's CPU time, this
process and waited-for children: the figure a busy machine does not inflate; dask workers'
not included), ``peak_rss_mb``, ``rss_before_mb``, ``peak_is_of_reconstruction_only``,
``worker_peak_rss_mb`` / ``total_peak_rss_mb`` (with ``--dask``), ``shape`` (z, y, x),
``voxel_mm``, ``downsample``, ``object_voxels``, ``mesh_triangles``, ``shadows``,
``accuracy`` {``surface_rms_mm``, ``surface_rms_voxels``, ``iou``}, ``load_average``, ``cpus``.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from app.commands import CommandError, emit
from app.commands._arguments import finish_command

#: Pixel footprint at the sheets and sheet spacing (mm) of the synthetic calibration.
PIXEL_MM = 0.1
#: The rounded box's half extents as fractions of the field (u, v, t) and its edge radius.
BOX_FRACTION = (0.40, 0.40, 0.42)
EDGE_FRACTION = 0.25


def add_bench_volume(sub) -> None:
    bench = sub.add_parser("volume", help="volume reconstruction time, peak memory and "
                                          "accuracy on a synthetic sweep (seed §3.6.2)")
    bench.add_argument("--size", default="500x300x500", metavar="UxVxT",
                       help="frame width × height × sheets (default 500x300x500, the seed's "
                            "mouse; its bowl is 1100x720x1400)")
    bench.add_argument("--out-of-core", action="store_true",
                       help="write the sweep to a Zarr store first (not timed) and "
                            "reconstruct from it")
    bench.add_argument("--store", type=Path, default=None, metavar="DIR",
                       help="with --out-of-core: the Zarr store to write (default: a "
                            "temporary folder, removed afterwards)")
    bench.add_argument("--downsample", type=int, default=None,
                       help="block-mean factor of the world volume (default 1 in memory, 2 "
                            "out of core)")
    bench.add_argument("--dask", action="store_true",
                       help="segment on a dask local cluster (workers' memory is added)")
    bench.add_argument("--workers", type=int, default=None, help="dask worker processes")
    finish_command(bench, bench_volume)


def parse_size(text: str) -> tuple[int, int, int]:
    """``UxVxT`` → (u, v, t); `CommandError` for anything else."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        u, v, t = (int(p) for p in parts)
    except ValueError:
        raise CommandError(f"--size must be UxVxT (e.g. 500x300x500), got {text!r}") from None
    if min(u, v) < 32 or t < 16:
        raise CommandError(f"--size {text}: frames need ≥ 32 × 32 px and ≥ 16 sheets")
    return u, v, t


def bench_volume(args: argparse.Namespace) -> int:
    u, v, t = parse_size(args.size)
    if args.store is not None and not args.out_of_core:
        raise CommandError("--store needs --out-of-core")
    if args.store is not None and args.store.exists():
        raise CommandError(f"--store {args.store}: exists; name a new folder")
    downsample = args.downsample if args.downsample is not None else (2 if args.out_of_core
                                                                      else 1)
    if downsample < 1:
        raise CommandError(f"--downsample must be ≥ 1, got {downsample}")
    from processing.volume.params import VolumeError

    try:
        data = run_bench(u, v, t, out_of_core=args.out_of_core, store=args.store,
                         downsample=downsample, use_dask=args.dask, workers=args.workers)
    except VolumeError as exc:
        raise CommandError(f"bench volume --size {args.size}: {exc}") from None
    emit(data, args.json, _text)
    return 0


def bench_scene(u: int, v: int, t: int):
    """The synthetic calibration, the object's signed distance and its inclusions."""
    from processing.volume.synthetic import rounded_box, synthetic_volume_calibration

    # the camera stands back in proportion to the sweep's depth, so that the near sheets'
    # magnification stays ≤ ~6 % and the object inside the frame
    calibration = synthetic_volume_calibration(u, v, t, pixel_mm=PIXEL_MM,
                                               sheet_step_mm=PIXEL_MM,
                                               distance_mm=max(400.0, 8.0 * t * PIXEL_MM))
    half = [f * n * PIXEL_MM for f, n in zip(BOX_FRACTION, (u, v, t))]
    # shifted towards the laser (+x, image right) so the shadows have room on the left
    centre = (0.03 * u * PIXEL_MM, 0.0, 0.0)
    distance = rounded_box(centre, half, EDGE_FRACTION * min(half))
    radius = max(2.5 * PIXEL_MM, 0.02 * min(half))
    inclusions = [((centre[0] + 0.3 * half[0], 0.3 * half[1], -0.2 * half[2]), radius),
                  ((centre[0] - 0.2 * half[0], -0.35 * half[1], 0.3 * half[2]), radius)]
    return calibration, distance, inclusions


def _render(calibration, distance, inclusions, t: int, first: int, count: int) -> np.ndarray:
    from processing.volume.synthetic import render_sweep

    # the sheet dims by 20 % over the sweep, whatever its length
    return render_sweep(calibration, distance, inclusions=inclusions, noise=8.0,
                        falloff=0.2 / t, sheets=count, first=first)


def _write_store(store: Path, calibration, distance, inclusions, shape) -> None:
    import zarr

    from processing.io.session import FRAME_COMPRESSORS

    t, v, u = shape
    array = zarr.create_array(store=str(store), shape=shape, chunks=(1, v, u), dtype="uint16",
                              overwrite=True, compressors=FRAME_COMPRESSORS)
    step = 16
    for first in range(0, t, step):
        count = min(step, t - first)
        array[first:first + count] = _render(calibration, distance, inclusions, t, first, count)


def _peak_rss_reset() -> bool:
    from app.commands.bench import _peak_rss_reset as reset
    return reset()


def _peak_rss_mb() -> float:
    from app.commands.bench import _peak_rss_mb as peak
    return peak()


def _cpu_seconds() -> float:
    """User + system CPU time of this process and its waited-for children."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run_bench(u: int, v: int, t: int, *, out_of_core: bool = False, store: Path | None = None,
              downsample: int = 1, use_dask: bool = False, workers: int | None = None) -> dict:
    """The measurement (see the module docstring for the keys)."""
    from processing.volume.params import VolumeParams
    from processing.volume.pipeline import reconstruct_volume

    calibration, distance, inclusions = bench_scene(u, v, t)
    params = replace(VolumeParams(), downsample=downsample)
    temporary = out_of_core and store is None
    folder = Path(tempfile.mkdtemp(prefix="ltstudio-bench-volume-")) if temporary else None
    store = folder / "frames.zarr" if temporary else store
    try:
        clock = time.perf_counter()
        if out_of_core:
            import zarr

            _write_store(store, calibration, distance, inclusions, (t, v, u))
            frames = zarr.open_array(str(store), mode="r")
        else:
            frames = _render(calibration, distance, inclusions, t, 0, t)
        write_seconds = time.perf_counter() - clock
        reset = _peak_rss_reset()
        before = _peak_rss_mb()
        cpu_before = _cpu_seconds()
        worker_mb = None
        if use_dask:
            from processing.spacetime.out_of_core import local_cluster

            with local_cluster(workers) as client:
                result = reconstruct_volume(frames, calibration, params, voxel_mm=PIXEL_MM,
                                            use_dask=True, workers=workers, name="the bench")
                worker_mb = sorted(client.run(_peak_rss_mb).values())
        else:
            result = reconstruct_volume(frames, calibration, params, voxel_mm=PIXEL_MM,
                                        name="the bench")
        peak = _peak_rss_mb()
        cpu = _cpu_seconds() - cpu_before
        load = os.getloadavg()
        accuracy = score(result, distance)
    finally:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
    voxels = u * v * t
    data = {"size": {"u": u, "v": v, "t": t}, "stack_mvoxel": voxels / 1e6,
            "stack_gb": voxels * 2 / 1e9, "out_of_core": out_of_core,
            "store": None if (store is None or temporary) else str(store),
            "write_seconds": write_seconds, "stage_seconds": result.stage_seconds,
            "seconds": result.seconds, "mvoxel_per_s": voxels / result.seconds / 1e6,
            "cpu_seconds": cpu,
            "peak_rss_mb": peak, "rss_before_mb": before,
            "peak_is_of_reconstruction_only": reset, "shape": list(result.shape),
            "voxel_mm": result.voxel_mm, "downsample": downsample,
            "object_voxels": result.object_voxels, "mesh_triangles": int(len(result.mesh_faces)),
            "shadows": result.shadows, "accuracy": accuracy,
            "load_average": [round(x, 2) for x in load], "cpus": os.cpu_count()}
    if worker_mb:
        data.update(worker_peak_rss_mb=worker_mb, total_peak_rss_mb=peak + sum(worker_mb))
    return data


def score(result, distance) -> dict:
    """Isosurface RMS (mm and voxels) to the analytic surface and IoU of the occupancy with
    the true solid, slab by slab (the truth is never held whole)."""
    vertices = result.mesh_vertices
    rms = float(np.sqrt(np.mean(distance(vertices[:, 0], vertices[:, 1], vertices[:, 2]) ** 2)))
    occupancy = result.occupancy
    nz, ny, nx = occupancy.shape
    x0, y0, z0 = result.origin_mm
    h = result.voxel_mm
    x = x0 + h * np.arange(nx)
    y = y0 + h * np.arange(ny)
    both = either = 0
    slab = max(1, 8_000_000 // (ny * nx))
    for k0 in range(0, nz, slab):
        k1 = min(nz, k0 + slab)
        z = z0 + h * np.arange(k0, k1)
        truth = distance(x[None, None, :], y[None, :, None], z[:, None, None]) < 0
        found = np.asarray(occupancy[k0:k1]) >= 0.5
        both += int(np.count_nonzero(truth & found))
        either += int(np.count_nonzero(truth | found))
    return {"surface_rms_mm": rms, "surface_rms_voxels": rms / h,
            "iou": both / either if either else 0.0}


def _text(data: dict) -> str:
    size = data["size"]
    z, y, x = data["shape"]
    stages = ", ".join(f"{k} {s:.1f}" for k, s in data["stage_seconds"].items())
    mode = "out of core (Zarr store)" if data["out_of_core"] else "in memory"
    accuracy = data["accuracy"]
    lines = [f"volume reconstruction {mode}: {size['u']}×{size['v']} px × {size['t']} sheets "
             f"({data['stack_mvoxel']:.0f} Mvoxel, {data['stack_gb']:.2f} GB uint16)",
             f"  {data['seconds']:.1f} s ({data['mvoxel_per_s']:.1f} Mvoxel/s; CPU "
             f"{data['cpu_seconds']:.1f} s): {stages}",
             f"  peak memory {data['peak_rss_mb']:.0f} MB"
             + (f" + dask workers {', '.join(f'{m:.0f}' for m in data['worker_peak_rss_mb'])}"
                f" MB = {data['total_peak_rss_mb']:.0f} MB" if "worker_peak_rss_mb" in data
                else "")
             + f" (before: {data['rss_before_mb']:.0f} MB)",
             f"  volume {z}×{y}×{x} (z, y, x) of {data['voxel_mm']:g} mm (downsample "
             f"{data['downsample']}), {data['object_voxels']} object voxels, "
             f"{data['mesh_triangles']} triangles, {data['shadows']} needle shadow(s)",
             f"  accuracy: isosurface RMS {accuracy['surface_rms_mm']:.4f} mm "
             f"({accuracy['surface_rms_voxels']:.2f} voxels), IoU {accuracy['iou']:.4f}",
             f"  load average {', '.join(f'{x:.2f}' for x in data['load_average'])} on "
             f"{data['cpus']} CPUs"]
    return "\n".join(lines)
