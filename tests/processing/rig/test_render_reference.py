"""Frames of the renderer before it was made fast (issue 14), stored and compared bit for bit.

``data/render_before_speedup.npz`` holds, for each scene of `SCENES`, at two turntable angles
and three galvo angles, the mean signal (electrons, float32) and a noisy uint16 frame
(``default_rng([7, k])``), rendered at 120 × 90 px (two precomputation blocks) by the code of
commit f8a0407 — before the compiled ray kernels. It covers what
``render_before_index_mismatch.npz`` does not: the torus and the calibration target, opaque
surface scenes with every artifact, volume cylinders with explicit inclusions, and the index
mismatch (bent viewing paths). Regenerate only on purpose, with
``python -m tests.processing.rig.test_render_reference``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from processing.rig.render import RigRenderer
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


@pytest.mark.parametrize("name", sorted(SCENES))
def test_frames_are_bit_identical_to_the_renderer_before_the_speedup(name):
    reference = np.load(REFERENCE)
    rendered = render_scene(SCENES[name])
    for key, value in rendered.items():
        stored = reference[f"{name}/{key}"]
        assert value.dtype == stored.dtype, key
        assert np.array_equal(value, stored), (name, key, float(np.max(np.abs(
            value.astype(float) - stored.astype(float)))))
    assert len([f for f in reference.files if f.startswith(name + "/")]) == len(rendered)


def _write_reference() -> None:
    arrays = {f"{name}/{key}": value for name, scene in SCENES.items()
              for key, value in render_scene(scene).items()}
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {len(arrays)} arrays to {REFERENCE}")


if __name__ == "__main__":
    _write_reference()
