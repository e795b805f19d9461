"""The grey occupancy runs from the reference to the object's own level: an object that is not
black (ambient light, long-pass leak — the virtual rig's glass is ~9 % of the sheet) must not
shrink the 0.5 isosurface."""
from __future__ import annotations

import numpy as np
import pytest

from processing.volume import filters
from processing.volume.params import VolumeParams
from processing.volume.pipeline import reconstruct_volume
from processing.volume.synthetic import render_sweep, sphere, synthetic_volume_calibration

LEVEL = 2000.0
OBJECT = 0.12          # the object's brightness, a fraction of the sheet's


def _sweep(object_level: float):
    calibration = synthetic_volume_calibration(160, 120, 64, sheet_step_mm=0.2)
    distance = sphere((0.0, 0.0, 0.0), 4.5)
    frames = render_sweep(calibration, distance, level=LEVEL, falloff=0.0, sheets=64,
                          dtype=np.float32)
    # a pixel covered by the fraction c of the object: (1 − c) + c · object_level of the sheet
    frames = frames + object_level * (LEVEL - frames)
    return calibration, distance, frames


def test_the_object_level_is_measured():
    calibration, _, frames = _sweep(OBJECT)
    params = VolumeParams()
    refs = filters.make_references(frames[0], frames[-1], 1, 62, params)
    ratio = filters.object_ratio([(frames[28:36], np.arange(28, 36))], refs, params)
    assert ratio == pytest.approx(OBJECT, abs=0.005)
    assert filters.object_ratio([(frames[:2], np.arange(2))], refs, params) == 0.0


@pytest.mark.parametrize("object_level", [0.0, OBJECT])
def test_the_isosurface_is_not_biased_by_a_grey_object(object_level):
    calibration, distance, frames = _sweep(object_level)
    result = reconstruct_volume(frames, calibration, voxel_mm=0.1)
    v = result.mesh_vertices
    signed = distance(v[:, 0], v[:, 1], v[:, 2])
    # measured: mean −0.008 mm, RMS 0.037 mm both (a black object's figures); with the
    # grey occupancy normalised to the reference alone the grey object's mean was −0.027 mm,
    # RMS 0.044 mm (the surface moved in)
    assert abs(float(np.mean(signed))) < 0.015
    assert float(np.sqrt(np.mean(signed ** 2))) < 0.04
