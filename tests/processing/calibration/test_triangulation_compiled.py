"""FrameTriangulator: the compiled fast path gives the numpy path's points, bit for bit, and
both lie on the true sheet planes (unlit pixels, uncalibrated pixels, volume rejections)."""
import numpy as np
import pytest

from processing.calibration import triangulation
from processing.calibration.rays import RayField
from processing.calibration.sheets import fit_sheet_model
from processing.calibration.triangulation import FrameTriangulator

pytestmark = pytest.mark.skipif(triangulation._newton_kernel() is None,
                                reason="numba not installed")


def _fan(width=80, height=60):
    vv, uu = np.mgrid[0:height, 0:width].astype(np.float64)
    direction = np.stack([-(uu - width / 2) / (1.5 * width), -(vv - height / 2) / (1.5 * width),
                          np.ones_like(uu)], axis=-1)
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    origin = np.array([0.0, 50.0, -300.0]) + direction * (280.0 / direction[..., 2:3])
    origin[:5, :7] = np.nan                                   # uncalibrated corner
    direction[:5, :7] = np.nan
    return RayField(origin, direction, np.zeros((height, width)), np.full((height, width), 2))


def _planes():
    """Sheets z = −30 + 5 t + 0.1 x (planes: the true intersection is known exactly)."""
    rng = np.random.default_rng(0)
    x, y, t = rng.uniform(-60, 60, 600), rng.uniform(-20, 120, 600), rng.integers(0, 12, 600)
    z = -30 + 5 * t + 0.1 * x
    return fit_sheet_model(np.column_stack([x, y, z]), t.astype(np.float64))


@pytest.mark.parametrize("volume", [None, np.array([[-300.0, -250.0, -100.0],
                                                    [300.0, 350.0, 150.0]]),
                                    np.array([[-300.0, -250.0, -100.0], [300.0, 350.0, 0.0]])])
def test_compiled_equals_numpy_and_the_true_planes(volume):
    rays, model = _fan(), _planes()
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 11, rays.shape)
    t[::5, ::3] = np.nan                                      # unlit pixels
    compiled = FrameTriangulator(rays, model, volume)(t)
    numpy_only = FrameTriangulator(rays, model, volume, compiled=False)(t)
    assert np.array_equal(compiled, numpy_only, equal_nan=True)
    good = np.isfinite(compiled[..., 0])
    assert not good[:5, :7].any() and not good[::5, ::3].any()
    x, z = compiled[..., 0][good], compiled[..., 2][good]
    assert np.allclose(z, -30 + 5 * t[good] + 0.1 * x, atol=1e-6)
    if volume is not None and volume[1, 2] == 0.0:            # the volume cuts sheets off
        assert (z <= 0.0).all() and 0 < good.mean() < 0.9
    else:
        assert good.sum() == np.isfinite(t).sum() - np.isfinite(t[:5, :7]).sum()
