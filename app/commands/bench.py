"""``ltstudio bench detect``: speed of the space-time surface detection (seed §3.5.2).

Three measurements on synthetic sweeps with a known surface (`processing.spacetime.synthetic`):

* default: the fast detector and the whole-volume reference (scipy median + numpy.gradient)
  on the same stack; both throughputs, their ratio, and whether both found the same surface;
* ``--streaming``: frames pushed one by one into the streaming detector (frames/s), checked
  against the batch result;
* ``--out-of-core``: the sweep is written to a Zarr store frame by frame, then detected
  chunk-wise (or with ``--dask``) from the store; reports the peak memory of the detection.

The compiled kernels are compiled (or loaded from numba's cache) before any timing, and
that time is reported (``kernel_warm_up_s``); ``--backend numpy`` measures the numpy stages
alone in the same way (the detector without numba).
"""
from __future__ import annotations

import argparse
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from app.commands import CommandError, emit
from app.commands._arguments import add_subcommands, finish_command, parse_resolution

_FIELDS = ("frames", "width", "height")


def register(subparsers) -> None:
    sub = add_subcommands(subparsers, "bench", "benchmarks of the processing code")
    from app.commands._bench_brrdf import add_bench_brrdf
    add_bench_brrdf(sub)
    from app.commands._bench_volume import add_bench_volume
    add_bench_volume(sub)
    detect = sub.add_parser("detect", help="surface detection throughput (Mvoxel/s)")
    detect.add_argument("--frames", type=int, default=64, help="frames of the synthetic sweep")
    detect.add_argument("--resolution", default=None, metavar="WxH",
                        help="frame size (default 1280x960; 640x480 with --streaming)")
    detect.add_argument("--shape", choices=("sphere", "plane"), default="sphere")
    mode = detect.add_mutually_exclusive_group()
    mode.add_argument("--streaming", action="store_true",
                      help="push frames one by one into the streaming detector")
    mode.add_argument("--out-of-core", action="store_true",
                      help="detect chunk-wise from a Zarr store; report peak memory")
    detect.add_argument("--dask", action="store_true", help="with --out-of-core: use dask")
    detect.add_argument("--store", type=Path, default=None, metavar="DIR",
                        help="with --out-of-core: Zarr store to write (default: a temporary "
                             "folder, removed afterwards)")
    detect.add_argument("--reuse-store", action="store_true",
                        help="with --store: detect from the sweep this benchmark wrote there "
                             "before (same --frames and --resolution) instead of writing it")
    detect.add_argument("--no-reference", action="store_true",
                        help="skip the reference implementation")
    detect.add_argument("--workers", type=int, default=None, help="threads (default: CPUs)")
    detect.add_argument("--backend", choices=("auto", "numpy"), default="auto",
                        help="numpy: the detector's numpy stages only, as without numba "
                             "(default auto: the compiled kernels when numba is installed)")
    finish_command(detect, bench_detect)


def _peak_rss_reset() -> bool:
    """Reset the kernel's peak-RSS counter of this process (Linux); False if unsupported."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _peak_rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _same_surface(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True))


def _rms_error(depth: np.ndarray, truth: np.ndarray) -> float | None:
    error = depth - truth
    good = np.isfinite(error)
    return float(np.sqrt(np.mean(error[good] ** 2))) if good.any() else None


def bench_detect(args: argparse.Namespace) -> int:
    if args.frames < 3:
        raise CommandError(f"--frames must be ≥ 3, got {args.frames}")
    default = "640x480" if args.streaming else "1280x960"
    width, height = parse_resolution(args.resolution or default)
    if args.dask and not args.out_of_core:
        raise CommandError("--dask needs --out-of-core")
    if args.reuse_store and args.store is None:
        raise CommandError("--reuse-store needs --store DIR")
    import os

    from processing.spacetime import median_jit

    saved = os.environ.get("LTSTUDIO_MEDIAN")
    if args.backend == "numpy":
        os.environ["LTSTUDIO_MEDIAN"] = "numpy"
    try:
        # Compile or load the kernels before any timing (the studio does it at start).
        warm_up_s = median_jit.warm_up((np.uint16,))
        if args.streaming:
            data = _bench_streaming(args, width, height)
        elif args.out_of_core:
            data = _bench_out_of_core(args, width, height)
        else:
            data = _bench_batch(args, width, height)
        data.update(backend="compiled" if median_jit.available() else "numpy",
                    kernel_warm_up_s=warm_up_s)
    finally:
        if saved is None:
            os.environ.pop("LTSTUDIO_MEDIAN", None)
        else:
            os.environ["LTSTUDIO_MEDIAN"] = saved
    emit(data, args.json, _text)
    return 0 if data.get("same_surface", True) else 1


def _bench_batch(args, width: int, height: int) -> dict:
    from processing.spacetime.detection import detect_surface
    from processing.spacetime.params import DetectionParams
    from processing.spacetime.reference import detect_surface_reference
    from processing.spacetime.synthetic import synthetic_stack

    stack, truth = synthetic_stack((height, width), args.frames, kind=args.shape)
    params = DetectionParams()
    voxels = stack.size
    started = time.perf_counter()
    fast = detect_surface(stack, params, workers=args.workers)
    fast_s = time.perf_counter() - started
    data = {"mode": "batch", "frames": args.frames, "width": width, "height": height,
            "mvoxel": voxels / 1e6, "seconds": fast_s, "mvoxel_per_s": voxels / fast_s / 1e6,
            "coverage": fast.coverage, "rms_error_frames": _rms_error(fast.depth, truth)}
    if not args.no_reference:
        started = time.perf_counter()
        reference = detect_surface_reference(stack, params)
        ref_s = time.perf_counter() - started
        data.update(reference_seconds=ref_s, reference_mvoxel_per_s=voxels / ref_s / 1e6,
                    speedup=ref_s / fast_s,
                    same_surface=_same_surface(fast.depth, reference.depth)
                    and _same_surface(fast.depth_raw, reference.depth_raw))
    return data


def _bench_streaming(args, width: int, height: int) -> dict:
    from processing.spacetime.detection import LAG, SurfaceDetector, detect_surface
    from processing.spacetime.params import DetectionParams
    from processing.spacetime.synthetic import synthetic_stack

    stack, truth = synthetic_stack((height, width), args.frames, kind=args.shape)
    params = DetectionParams()
    detector = SurfaceDetector((height, width), stack.dtype, params, workers=args.workers)
    slowest = 0.0
    started = time.perf_counter()
    for frame in stack:
        t0 = time.perf_counter()
        detector.push(frame)
        slowest = max(slowest, time.perf_counter() - t0)
    _, streamed = detector.finish()
    seconds = time.perf_counter() - started
    detector.close()
    batch = detect_surface(stack, params, workers=args.workers)
    return {"mode": "streaming", "frames": args.frames, "width": width, "height": height,
            "lag_frames": LAG, "seconds": seconds, "frames_per_s": args.frames / seconds,
            "slowest_frame_ms": slowest * 1e3, "mvoxel_per_s": stack.size / seconds / 1e6,
            "coverage": streamed.coverage, "rms_error_frames": _rms_error(streamed.depth, truth),
            "same_surface": _same_surface(streamed.depth, batch.depth)}


def _bench_out_of_core(args, width: int, height: int) -> dict:
    import zarr

    from processing.io.session import FRAME_COMPRESSORS
    from processing.spacetime.out_of_core import detect_surface_chunked, detect_surface_dask
    from processing.spacetime.params import DetectionParams
    from processing.spacetime.synthetic import iter_frames, true_depth

    temporary = args.store is None
    store = Path(tempfile.mkdtemp(prefix="ltstudio-bench-", dir="/tmp")) / "frames.zarr" \
        if temporary else args.store
    try:
        truth = true_depth((height, width), args.frames)
        started = time.perf_counter()
        if args.reuse_store:
            write_s = None
        else:
            array = zarr.create_array(store=str(store), shape=(args.frames, height, width),
                                      chunks=(1, height, width), dtype="uint16",
                                      overwrite=True, compressors=FRAME_COMPRESSORS)
            for t, frame in enumerate(iter_frames(truth, args.frames)):
                array[t] = frame
            write_s = time.perf_counter() - started
        try:
            array = zarr.open_array(str(store), mode="r")
        except Exception as exc:  # noqa: BLE001 - zarr raises several kinds
            raise CommandError(f"--store {store}: not a readable Zarr array ({exc})") from None
        if tuple(array.shape) != (args.frames, height, width) or array.dtype != np.uint16:
            raise CommandError(f"--store {store}: holds {array.shape} {array.dtype}, expected "
                               f"({args.frames}, {height}, {width}) uint16 (written by this "
                               "benchmark with the same --frames and --resolution)")
        params = DetectionParams()
        reset = _peak_rss_reset()
        before = _peak_rss_mb()
        started = time.perf_counter()
        workers_mb = None
        if args.dask:
            from processing.spacetime.out_of_core import local_cluster
            with local_cluster(args.workers) as client:
                result = detect_surface_dask(array, params, workers=args.workers)
                workers_mb = sorted(client.run(_peak_rss_mb).values())
        else:
            result = detect_surface_chunked(array, params, workers=args.workers)
        seconds = time.perf_counter() - started
        peak = _peak_rss_mb()
        voxels = args.frames * width * height
        return {"mode": "out-of-core-dask" if args.dask else "out-of-core", "frames": args.frames,
                "width": width, "height": height, "sweep_gb": voxels * 2 / 1e9,
                "write_seconds": write_s, "seconds": seconds,
                "mvoxel_per_s": voxels / seconds / 1e6, "coverage": result.coverage,
                "rms_error_frames": _rms_error(result.depth, truth),
                "peak_rss_mb": peak, "rss_before_mb": before,
                "peak_is_of_detection_only": reset, "store": str(store),
                **({"worker_peak_rss_mb": workers_mb,
                    "total_peak_rss_mb": peak + sum(workers_mb)} if workers_mb else {})}
    finally:
        if temporary:
            shutil.rmtree(store.parent, ignore_errors=True)


def _text(data: dict) -> str:
    size = f"{data['frames']} frames of {data['width']}×{data['height']}"
    if "backend" in data:
        size += f" ({data['backend']} stages)"
    if data["mode"] == "batch":
        lines = [f"detection: {size}, {data['mvoxel']:.1f} Mvoxel",
                 f"  fast:      {data['mvoxel_per_s']:8.1f} Mvoxel/s ({data['seconds']:.2f} s)"]
        if "speedup" in data:
            lines += [f"  reference: {data['reference_mvoxel_per_s']:8.1f} Mvoxel/s "
                      f"({data['reference_seconds']:.2f} s)",
                      f"  ratio:     {data['speedup']:8.1f}×",
                      f"  same surface: {'yes' if data['same_surface'] else 'NO'}"]
        lines.append(f"  coverage {data['coverage']:.3f}, RMS error "
                     f"{data['rms_error_frames']:.3f} frames")
        return "\n".join(lines)
    if data["mode"] == "streaming":
        return (f"streaming detection: {size}, lag {data['lag_frames']} frames\n"
                f"  {data['frames_per_s']:.1f} frames/s ({data['mvoxel_per_s']:.1f} Mvoxel/s), "
                f"slowest frame {data['slowest_frame_ms']:.1f} ms\n"
                f"  same surface as batch: {'yes' if data['same_surface'] else 'NO'}")
    return (f"out-of-core detection ({data['mode']}): {size} ({data['sweep_gb']:.2f} GB)\n"
            f"  {data['mvoxel_per_s']:.1f} Mvoxel/s ({data['seconds']:.1f} s), "
            f"peak memory {data['peak_rss_mb']:.0f} MB"
            + (f" + dask workers {', '.join(f'{m:.0f}' for m in data['worker_peak_rss_mb'])} MB"
               f" = {data['total_peak_rss_mb']:.0f} MB" if "worker_peak_rss_mb" in data else "")
            + f"\n  coverage {data['coverage']:.3f}, RMS error {data['rms_error_frames']:.3f} frames")
