"""Volume files: OME-Zarr (NGFF 0.5), TIFF stacks (ImageJ) and VTK image data (``.vti``).

Every writer is all-or-nothing: the file (or the OME-Zarr folder) is written under a
temporary name beside the target and renamed into place only when complete.

OME-Zarr: a Zarr v3 group whose ``ome`` attribute holds ``version`` "0.5" and one
``multiscales`` entry with axes z, y, x (type space, unit millimeter); level ``0`` is the
volume, level ``1`` its 2× block mean (while each axis still has ≥ 2 voxels), each with
its ``scale`` (voxel size) and ``translation`` (world centre of voxel [0, 0, 0]).
"""
from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import numpy as np

from processing.io.atomic import WriteError, atomic_path
from processing.volume.params import VolumeError

NGFF_VERSION = "0.5"
_AXES = [{"name": axis, "type": "space", "unit": "millimeter"} for axis in ("z", "y", "x")]


def _check_volume(occupancy: np.ndarray, origin_mm, voxel_mm: float) -> np.ndarray:
    occupancy = np.asarray(occupancy)
    if occupancy.ndim != 3 or min(occupancy.shape) < 1:
        raise VolumeError(f"a volume must be a (z, y, x) array, got shape {occupancy.shape}")
    if len(tuple(origin_mm)) != 3 or not np.isfinite(origin_mm).all():
        raise VolumeError(f"origin_mm must be three finite numbers, got {origin_mm!r}")
    if not (np.isfinite(voxel_mm) and voxel_mm > 0):
        raise VolumeError(f"voxel_mm must be a positive number, got {voxel_mm!r}")
    return occupancy


def _downsample2(volume: np.ndarray) -> np.ndarray:
    nz, ny, nx = (n // 2 for n in volume.shape)
    return volume[:2 * nz, :2 * ny, :2 * nx].reshape(nz, 2, ny, 2, nx, 2).mean(
        axis=(1, 3, 5)).astype(volume.dtype)


def write_ome_zarr(path: str | Path, occupancy: np.ndarray, origin_mm, voxel_mm: float, *,
                   levels: int = 2, name: str = "volume") -> Path:
    """Write a (z, y, x) volume as OME-Zarr NGFF 0.5 with ``levels`` resolution levels."""
    import zarr

    path = Path(path)
    occupancy = _check_volume(occupancy, origin_mm, voxel_mm)
    if path.exists() and not path.is_dir():
        raise WriteError(f"{path}: exists and is not an OME-Zarr folder")
    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    x0, y0, z0 = (float(o) for o in origin_mm)
    try:
        group = zarr.open_group(str(temporary), mode="w", zarr_format=3)
        datasets, level_data, scale = [], occupancy, float(voxel_mm)
        offset = np.array([z0, y0, x0])
        for level in range(max(1, int(levels))):
            if level and min(level_data.shape) < 2:
                break
            if level:
                level_data = _downsample2(level_data)
                offset = offset + scale / 2          # centre of the first 2×2×2 block
                scale *= 2
            chunks = tuple(min(64, n) for n in level_data.shape)
            array = group.create_array(str(level), shape=level_data.shape,
                                       dtype=level_data.dtype, chunks=chunks,
                                       dimension_names=("z", "y", "x"))
            array[...] = level_data
            datasets.append({"path": str(level), "coordinateTransformations": [
                {"type": "scale", "scale": [scale] * 3},
                {"type": "translation", "translation": [float(o) for o in offset]}]})
        group.attrs["ome"] = {"version": NGFF_VERSION, "multiscales": [
            {"name": name, "axes": _AXES, "datasets": datasets}]}
        _replace_folder(temporary, path)
    except OSError as exc:
        raise WriteError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        if temporary.exists():
            shutil.rmtree(temporary, ignore_errors=True)
    return path


def _replace_folder(temporary: Path, path: Path) -> None:
    """Move the finished folder into place; an existing result is removed only after."""
    if path.exists():
        old = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.old")
        os.replace(path, old)
        os.replace(temporary, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(temporary, path)


def read_ome_zarr(path: str | Path) -> tuple[np.ndarray, tuple[float, float, float], float]:
    """Level 0 of an OME-Zarr volume written by `write_ome_zarr`: (array (z, y, x),
    origin_mm (x0, y0, z0), voxel_mm). `VolumeError` names the file and what is wrong."""
    import zarr

    path = Path(path)
    try:
        group = zarr.open_group(str(path), mode="r")
        ome = dict(group.attrs).get("ome")
    except Exception as exc:  # zarr raises assorted errors for a non-Zarr folder
        raise VolumeError(f"{path}: not an OME-Zarr volume ({exc})") from None
    if not isinstance(ome, dict) or ome.get("version") != NGFF_VERSION:
        raise VolumeError(f"{path}: not an OME-Zarr {NGFF_VERSION} volume (attribute 'ome' "
                          f"version {None if not isinstance(ome, dict) else ome.get('version')!r})")
    try:
        multiscale = ome["multiscales"][0]
        axes = [a["name"] for a in multiscale["axes"]]
        dataset = multiscale["datasets"][0]
        transforms = {t["type"]: t for t in dataset["coordinateTransformations"]}
        scale = [float(s) for s in transforms["scale"]["scale"]]
        translation = [float(s) for s in transforms.get("translation", {"translation":
                                                                         [0, 0, 0]})["translation"]]
        array = np.asarray(group[dataset["path"]][...])
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise VolumeError(f"{path}: malformed multiscales metadata ({exc!r})") from None
    if axes != ["z", "y", "x"] or array.ndim != 3:
        raise VolumeError(f"{path}: expected axes z, y, x, got {axes}")
    if len(set(scale)) != 1:
        raise VolumeError(f"{path}: anisotropic voxels {scale} are not supported")
    z0, y0, x0 = translation
    return array, (x0, y0, z0), scale[0]


def write_tiff_stack(path: str | Path, occupancy: np.ndarray, origin_mm, voxel_mm: float) -> Path:
    """A (z, y, x) float32 ImageJ hyperstack: pixel size in the TIFF resolution (pixels per
    mm), the slice spacing and unit in the ImageJ metadata, the origin in the description."""
    import tifffile

    occupancy = _check_volume(occupancy, origin_mm, voxel_mm).astype(np.float32)
    resolution = 1.0 / float(voxel_mm)
    with atomic_path(path) as temporary:
        tifffile.imwrite(temporary, occupancy, imagej=True, resolution=(resolution, resolution),
                         metadata={"spacing": float(voxel_mm), "unit": "mm", "axes": "ZYX",
                                   "origin_mm": ",".join(f"{o:.6f}" for o in origin_mm)})
    return Path(path)


def write_vti(path: str | Path, occupancy: np.ndarray, origin_mm, voxel_mm: float) -> Path:
    """VTK image data (``.vti``) with the world origin and spacing; point array
    ``occupancy``."""
    import pyvista as pv

    occupancy = _check_volume(occupancy, origin_mm, voxel_mm)
    nz, ny, nx = occupancy.shape
    image = pv.ImageData(dimensions=(nx, ny, nz), spacing=(float(voxel_mm),) * 3,
                         origin=tuple(float(o) for o in origin_mm))
    image.point_data["occupancy"] = np.ascontiguousarray(occupancy, np.float32).ravel()
    with atomic_path(path) as temporary:
        image.save(str(temporary))
    return Path(path)
