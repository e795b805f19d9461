"""Frames of the renderer before it was made fast (issue 14), stored and compared bit for bit.

``data/render_before_speedup.npz`` holds, for each scene of `SCENES`, at two turntable angles
and three galvo angles, the mean signal (electrons, float32) and a noisy uint16 frame
(``default_rng([7, k])``), rendered at 120 × 90 px (two precomputation blocks) by the code of
commit f8a0407 — before the compiled ray kernels. It covers what
``render_before_index_mismatch.npz`` does not: the torus and the calibration target, opaque
surface scenes with every artifact, volume cylinders with explicit inclusions, and the index
mismatch (bent viewing paths). Regenerate only on purpose, with
``python -m tests.processing.rig.test_render_reference``.

"Bit for bit" on the machine that wrote them: numpy's transcendental functions pick SIMD
kernels by CPU (AVX-512 or not) whose results differ in the last bit, so on another machine a
pixel's mean signal may differ by an ulp (seen: 1 pixel of 10 800, 1 ulp, on an AVX-512 EPYC
against the file's machine). The electrons are compared to `MAX_ULP` units in the last place
— an approximation of the renderer differs by orders of magnitude more — and the noisy frames
(whose Poisson draws see the same means) exactly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scipy.special import erf

from processing.rig.render import ERF_SATURATES, RigRenderer, sheet_window
from processing.rig.scene import SceneSetup
from processing.rig.target import CalibrationTarget

REFERENCE = Path(__file__).parent / "data" / "render_before_speedup.npz"
WIDTH, HEIGHT = 120, 90
ALL_ARTIFACTS = ("particles", "reflections", "bright_line", "needles")
SCENES = {
    "surface_torus": dict(object="torus", size_mm=40.0, artifacts=ALL_ARTIFACTS),
    "surface_sphere": dict(object="sphere", size_mm=40.0, artifacts=ALL_ARTIFACTS, seed=5),
    "surface_target": dict(target=CalibrationTarget(kind="dots")),
    "volume_target": dict(target=CalibrationTarget(kind="chessboard"), mode="volume"),
    "volume_cylinders_inclusions": dict(object="cylinders", mode="volume", inclusions=4,
                                        artifacts=("needles", "particles")),
    "volume_cylinders_mismatch": dict(object="cylinders", mode="volume", inclusions=3,
                                      artifacts=("needles",), index_mismatch=True),
    "volume_torus_mismatch": dict(object="torus", size_mm=40.0, mode="volume",
                                  index_mismatch=True),
}
ANGLES = (0.3, 2.0)
MAX_ULP = 4
GALVOS = (-0.12, -0.04, 0.05)


def render_scene(scene: dict) -> dict[str, np.ndarray]:
    """The stored arrays of one scene: ``{angle}/{galvo}/electrons`` and ``…/frame``."""
    renderer = RigRenderer(SceneSetup(**scene), WIDTH, HEIGHT)
    out = {}
    for angle in ANGLES:
        for k, galvo in enumerate(GALVOS):
            room = k == 1
            out[f"{angle}/{galvo}/electrons"] = renderer.electrons(angle, galvo,
                                                                   room_light=room)
            out[f"{angle}/{galvo}/frame"] = renderer.frame(
                angle, galvo, np.random.default_rng([7, k]), room_light=room)
    return out


@pytest.mark.parametrize("path", ["compiled", "numpy"])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_frames_are_bit_identical_to_the_renderer_before_the_speedup(name, path, monkeypatch):
    """Both paths: the compiled kernels (ray tracer, sheet map, the precomputation's loops,
    the frame's interpolation) and, with ``LTSTUDIO_RENDER=numpy``, the numpy passages."""
    if path == "numpy":
        monkeypatch.setenv("LTSTUDIO_RENDER", "numpy")
    reference = np.load(REFERENCE)
    rendered = render_scene(SCENES[name])
    for key, value in rendered.items():
        stored = reference[f"{name}/{key}"]
        assert value.dtype == stored.dtype, key
        if key.endswith("/electrons"):
            np.testing.assert_array_max_ulp(value, stored, maxulp=MAX_ULP)
        else:
            assert np.array_equal(value, stored), (name, key, float(np.max(np.abs(
                value.astype(float) - stored.astype(float)))))
    assert len([f for f in reference.files if f.startswith(name + "/")]) == len(rendered)


def test_float32_erf_saturates_where_the_sheet_window_stops_evaluating_it():
    x = np.linspace(ERF_SATURATES, 60.0, 1_000_001, dtype=np.float32)
    assert (erf(x) == 1.0).all() and (erf(-x) == -1.0).all()


def test_sheet_window_equals_the_direct_sum_bit_for_bit():
    rng = np.random.default_rng(11)
    n, j = 200_000, 4
    a = rng.uniform(-0.2, 0.2, (n, j)).astype(np.float32)
    b = (a + rng.exponential(0.05, (n, j))).astype(np.float32)
    unused = rng.random((n, j)) < 0.3
    b[unused] = a[unused]                                         # a == b: unused
    b[:, 3] = a[:, 3] - 1.0                                       # a whole unused column
    sigma = rng.uniform(1e-4, 5e-3, n).astype(np.float32)
    sigma[:10] = np.float32(1e-12)                                # a step edge
    a[10:20, 0] = np.nan                                          # not a window
    scale = np.float32(1.0 / np.sqrt(2.0)) / sigma
    for galvo in (-0.1, 0.0, 0.0371, 0.15):
        direct = np.zeros(n, np.float32)
        for k in range(j):
            used = b[:, k] > a[:, k]
            direct += np.where(used, 0.5 * (erf((b[:, k] - galvo) * scale)
                                            - erf((a[:, k] - galvo) * scale)),
                               0.0).astype(np.float32)
        window = sheet_window(a, b, galvo, scale)
        assert window.dtype == np.float32
        assert np.array_equal(window, direct, equal_nan=True), galvo
        # not vacuous: some pixels inside a window, some on an edge, some outside
        assert (window == 1).sum() > 1000 and ((window > 0) & (window < 1)).sum() > 1000
        assert (window == 0).sum() > 1000


def test_the_compiled_frame_interpolation_equals_the_numpy_passage_bit_for_bit():
    from types import SimpleNamespace

    from processing.rig.render import NODES, RigRenderer, _signal_kernel

    assert _signal_kernel() is not None
    rng = np.random.default_rng(5)
    n, j = 100_000, 4
    a = rng.uniform(-0.2, 0.2, (n, j)).astype(np.float32)
    b = (a + rng.exponential(0.05, (n, j))).astype(np.float32)
    b[rng.random((n, j)) < 0.3] = 0.0                             # some unused
    pre = SimpleNamespace(
        galvo_lo=rng.uniform(-0.3, 0.0, n).astype(np.float32),
        galvo_span=rng.uniform(1e-3, 0.4, n).astype(np.float32),
        nodes=rng.uniform(0.0, 5000.0, (NODES, n)).astype(np.float32), window_a=a,
        window_b=b, sigma_galvo=rng.uniform(1e-4, 5e-3, n).astype(np.float32))
    for galvo in (-0.31, -0.1, 0.0371, 0.2):
        expected = RigRenderer._interpolated_window(pre, galvo)
        out = np.empty(n, np.float32)
        _signal_kernel()(np.float32(galvo), pre.galvo_lo, pre.galvo_span, pre.nodes, a, b,
                         pre.sigma_galvo, ERF_SATURATES, out)
        assert np.array_equal(out, expected), galvo
        if galvo < -0.2:                                          # before every window
            assert not out.any()
        else:                                                     # some on a window's edge
            assert ((out > 0) & (out < pre.nodes.min(axis=0) * 0.99)).sum() > 1000


def _write_reference() -> None:
    arrays = {f"{name}/{key}": value for name, scene in SCENES.items()
              for key, value in render_scene(scene).items()}
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {len(arrays)} arrays to {REFERENCE}")


if __name__ == "__main__":
    _write_reference()


def test_every_rig_kernel_compiles_on_first_use_with_an_empty_cache(tmp_path):
    """As after a fresh install: the frame loops, the precomputation's loops and the sensor's
    quantisation compile with nothing cached, and give the numpy passages' frame."""
    from tests.numba_cache import run_with_empty_numba_cache

    script = """
        import os
        import numpy as np
        from processing.rig import render
        from processing.rig.render import RigRenderer
        from processing.rig.scene import SceneSetup
        from processing.optics import sensor

        setup = SceneSetup(artifacts=("particles",))
        fast = RigRenderer(setup, 40, 30).frame(0.0, -0.02, np.random.default_rng(1))
        assert render._signal_kernel() is not None and sensor._quantise() is not None
        os.environ["LTSTUDIO_RENDER"] = "numpy"
        slow = RigRenderer(setup, 40, 30).frame(0.0, -0.02, np.random.default_rng(1))
        assert np.array_equal(fast, slow) and fast.max() > fast.min()
        print("equal")
    """
    assert "equal" in run_with_empty_numba_cache(script, tmp_path, "LTSTUDIO_RENDER")
