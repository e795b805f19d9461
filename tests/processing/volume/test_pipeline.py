"""The volume pipeline against analytic truth on small synthetic sweeps (seed §3.6.2)."""
import dataclasses

import numpy as np
import pytest
import zarr

from processing.volume.params import VolumeError, VolumeParams
from processing.volume.pipeline import reconstruct_volume
from processing.volume.synthetic import (render_sweep, sphere, synthetic_volume_calibration,
                                         torus)

from .conftest import CENTRE, RADIUS, SHEETS, true_occupancy


def test_sphere_isosurface_within_a_fraction_of_a_voxel(calibration, sphere_sweep):
    steps = []
    result = reconstruct_volume(sphere_sweep, calibration, voxel_mm=0.1,
                                progress=lambda f, text: steps.append(f))
    distance = sphere(CENTRE, RADIUS)
    v = result.mesh_vertices
    error = distance(v[:, 0], v[:, 1], v[:, 2])
    rms = float(np.sqrt(np.mean(error ** 2)))
    # 0.2 mm pixels, 0.5 mm (bent, tilted) sheets: the sheet spacing and the seed's 200 px
    # noise filter (it removes the polar caps' small cross-sections) limit the poles; the
    # rest is ≪ a voxel
    assert rms < 0.08, rms
    equator = np.abs(v[:, 2] - CENTRE[2]) < 0.5 * RADIUS
    assert np.sqrt(np.mean(error[equator] ** 2)) < 0.02
    truth = true_occupancy(result, distance) < 0
    found = result.occupancy >= 0.5
    iou = (truth & found).sum() / (truth | found).sum()
    assert iou > 0.97, iou
    assert result.object_voxels == int(found.sum())
    assert result.occupancy.dtype == np.float32 and result.occupancy.shape == result.shape
    assert steps[-1] == 1.0 and steps == sorted(steps)
    assert set(result.stage_seconds) >= {"reference", "segmentation", "shadows", "horizontal",
                                         "resampling", "isosurface"}


def test_resampling_fine_sheets_is_far_below_a_voxel():
    # sheets 0.2 mm apart, filters off: what is left is the resampling through the calibration
    cal = synthetic_volume_calibration(200, 160, 70, sheet_step_mm=0.2, tilt=0.03, bow=2e-3,
                                       curve=0.001)
    distance = sphere((0.5, 0.3, -0.2), 4.0)
    frames = render_sweep(cal, distance, sheets=70)
    result = reconstruct_volume(frames, cal, VolumeParams(min_region_px=0,
                                                          horizontal_min_height_px=0),
                                voxel_mm=0.1)
    v = result.mesh_vertices
    rms = float(np.sqrt(np.mean(distance(v[:, 0], v[:, 1], v[:, 2]) ** 2)))
    assert rms < 0.015, rms


def test_needle_shadow_is_removed_and_the_sphere_restored(calibration, needle_sweep):
    frames, ((ix, iy, iz), radius) = needle_sweep
    result = reconstruct_volume(frames, calibration, voxel_mm=0.1)
    assert result.shadows >= 1
    distance = sphere(CENTRE, RADIUS)
    sd = true_occupancy(result, distance)
    found = result.occupancy >= 0.5
    # no object voxel farther than 2 voxels outside the true sphere: the shadow is gone
    assert not (found & (sd > 2 * result.voxel_mm)).any()
    iou = ((sd < 0) & found).sum() / ((sd < 0) | found).sum()
    assert iou > 0.97, iou
    # the shadow reaches the image edge, yet the object's box (the grid) is the sphere's
    assert result.box.laser_side == "right"
    assert result.box.u[0] > 100
    assert result.shape[2] < 5 * 2 * RADIUS / 0.1 / 4


def test_needle_shadow_across_a_torus_hole_is_filled(calibration):
    # the inclusion sits in the ring's laser side: its shadow crosses the hole (liquid)
    distance = torus((0.0, 0.0, 0.0), 4.0, 1.5)
    inclusion = ((4.0, 0.3, 0.0), 0.3)
    frames = render_sweep(calibration, distance, inclusions=[inclusion], sheets=SHEETS, noise=20.0)
    result = reconstruct_volume(frames, calibration, voxel_mm=0.1)
    sd = true_occupancy(result, distance)
    found = result.occupancy >= 0.5
    assert result.shadows >= 1
    assert not (found & (sd > 2 * result.voxel_mm)).any()
    iou = ((sd < 0) & found).sum() / ((sd < 0) | found).sum()
    # the 1.5 mm tube is 6 sheets thick: the sheet spacing bounds the IoU; the shadow must
    # cost (almost) nothing against the same torus without the inclusion
    clear = reconstruct_volume(render_sweep(calibration, distance, sheets=SHEETS, noise=20.0),
                               calibration, voxel_mm=0.1)
    clear_sd = true_occupancy(clear, distance)
    clear_found = clear.occupancy >= 0.5
    clear_iou = ((clear_sd < 0) & clear_found).sum() / ((clear_sd < 0) | clear_found).sum()
    assert iou > 0.85 and iou > clear_iou - 0.01, (iou, clear_iou)


def test_out_of_core_and_dask_equal_in_memory(calibration, needle_sweep, tmp_path):
    frames, _ = needle_sweep
    params = VolumeParams(chunk_frames=7)
    memory = reconstruct_volume(frames, calibration, params, voxel_mm=0.2)
    store = zarr.create_array(str(tmp_path / "frames.zarr"), shape=frames.shape,
                              dtype=frames.dtype, chunks=(1, *frames.shape[1:]))
    store[...] = frames
    out_of_core = reconstruct_volume(store, calibration, params, voxel_mm=0.2)
    dask = reconstruct_volume(store, calibration, params, voxel_mm=0.2, use_dask=True,
                              scheduler="threads", workers=2)
    for other in (out_of_core, dask):
        assert np.array_equal(other.occupancy, memory.occupancy)
        assert other.origin_mm == memory.origin_mm
        assert np.array_equal(other.mesh_faces, memory.mesh_faces)


def test_downsampling_keeps_the_world_frame(calibration, sphere_sweep):
    full = reconstruct_volume(sphere_sweep, calibration, voxel_mm=0.1)
    half = reconstruct_volume(sphere_sweep, calibration, VolumeParams(downsample=2),
                              voxel_mm=0.1)
    assert half.voxel_mm == pytest.approx(0.2)
    v = half.mesh_vertices
    error = sphere(CENTRE, RADIUS)(v[:, 0], v[:, 1], v[:, 2])
    assert np.sqrt(np.mean(error ** 2)) < 0.09
    assert half.object_voxels == pytest.approx(full.object_voxels / 8, rel=0.05)


def test_surface_calibration_is_refused(sphere_sweep, calibration):
    surface = dataclasses.replace(calibration, metadata={})
    with pytest.raises(VolumeError, match="made for surface scans"):
        reconstruct_volume(sphere_sweep, surface)


def test_sweep_without_reference_frames(calibration):
    # a sphere bigger than the swept depth: every sheet hits it
    frames = render_sweep(calibration, sphere((0, 0, 0), 12.0), sheets=SHEETS)
    with pytest.raises(VolumeError, match="no reference frames"):
        reconstruct_volume(frames, calibration)


def test_object_at_the_first_sheet(calibration):
    frames = render_sweep(calibration, sphere((0, 0, -9.0), 4.0), sheets=SHEETS)
    with pytest.raises(VolumeError, match="first sheet of the sweep"):
        reconstruct_volume(frames, calibration)


def test_object_wider_than_the_image(calibration):
    # a cylinder along x across the whole image: it touches the laser's side of the image
    frames = render_sweep(calibration,
                          lambda x, y, z: np.hypot(y, z) - 3.0, sheets=SHEETS)
    with pytest.raises(VolumeError, match="larger than the calibrated volume"):
        reconstruct_volume(frames, calibration)


def test_object_outside_the_calibrated_volume(calibration, sphere_sweep):
    small = dataclasses.replace(calibration,
                                volume_bounds_mm=np.array([[-3.0, -30, -30], [30, 30, 30]]))
    with pytest.raises(VolumeError, match="leaves the calibrated volume"):
        reconstruct_volume(sphere_sweep, small)


def test_no_object(calibration):
    frames = render_sweep(calibration, lambda x, y, z: np.full(x.shape, 10.0), sheets=8)
    with pytest.raises(VolumeError, match="no frame shows an object"):
        reconstruct_volume(frames, calibration)


def test_frames_of_another_size(calibration, sphere_sweep):
    with pytest.raises(VolumeError, match="do not match the calibration"):
        reconstruct_volume(sphere_sweep[:, :100], calibration)
