"""Small synthetic volume sweeps with analytic truth (processing.volume.synthetic)."""
import numpy as np
import pytest

from processing.volume.synthetic import render_sweep, sphere, synthetic_volume_calibration

WIDTH, HEIGHT, SHEETS = 320, 240, 40
CENTRE, RADIUS = (1.0, -0.5, 0.3), 5.0


@pytest.fixture(scope="session")
def calibration():
    return synthetic_volume_calibration(WIDTH, HEIGHT, SHEETS, tilt=0.02, bow=1e-3, curve=0.002)


@pytest.fixture(scope="session")
def sphere_sweep(calibration):
    return render_sweep(calibration, sphere(CENTRE, RADIUS), sheets=SHEETS, noise=20.0)


@pytest.fixture(scope="session")
def needle_sweep(calibration):
    """The sphere with one inclusion whose needle shadow runs to the image edge (−x)."""
    inclusion = ((CENTRE[0] + 2.0, CENTRE[1] + 1.0, CENTRE[2]), 0.3)
    return render_sweep(calibration, sphere(CENTRE, RADIUS), inclusions=[inclusion],
                        sheets=SHEETS, noise=20.0), inclusion


def true_occupancy(result, distance):
    nz, ny, nx = result.shape
    x0, y0, z0 = result.origin_mm
    zz, yy, xx = np.meshgrid(*(o + result.voxel_mm * np.arange(n)
                               for o, n in ((z0, nz), (y0, ny), (x0, nx))), indexing="ij")
    return distance(xx, yy, zz)
