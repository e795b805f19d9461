"""Volume mode of the virtual rig: cylinders and torus, scene fields, the index mismatch.

Independent truths: frames rendered by the renderer before the index mismatch existed
(``data/render_before_index_mismatch.npz``, made by the code of commit 3244d89 with the scenes
below), Snell's law through a plane-parallel slab, and the analytic chord of a cylinder cut by
a sheet.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from devices.sim.scene import setup_from_settings
from processing.rig.description import RigError, emission_index_ratio, load_rig
from processing.rig.render import MeshIntersector, RigRenderer, ViewingPaths, trace_path
from processing.rig.scene import SceneSetup, inclusion_spheres
from processing.rig.shapes import CYLINDERS, builtin_shape

REFERENCE = Path(__file__).parent / "data" / "render_before_index_mismatch.npz"
REFERENCE_SCENES = {
    "surface_sphere": dict(object="sphere", size_mm=40.0,
                           artifacts=("particles", "reflections", "bright_line", "needles")),
    "volume_goblet": dict(object="goblet", size_mm=40.0, mode="volume",
                          artifacts=("needles", "particles")),
    "volume_cylinder": dict(object="cylinder", size_mm=40.0, mode="volume"),
}


def test_frames_without_the_mismatch_are_bit_identical_to_the_renderer_before_it():
    reference = np.load(REFERENCE)
    compared = 0
    for name, scene in REFERENCE_SCENES.items():
        renderer = RigRenderer(SceneSetup(seed=3, **scene), 64, 48)
        for angle in (0.0, 0.7):
            for galvo in (-0.05, 0.0, 0.04):
                frame = renderer.electrons(angle, galvo, room_light=(galvo == 0.0))
                assert np.array_equal(frame, reference[f"{name}/{angle}/{galvo}"]), \
                    (name, angle, galvo)
                compared += 1
    assert compared == len(reference.files) == 18


def test_cylinders_are_the_analytic_layout_in_absolute_millimetres():
    mesh = SceneSetup(object="cylinders", size_mm=99.0).mounted_mesh()   # size is ignored
    points = np.asarray(mesh.points)
    assert mesh.n_cells > 3 * 2 * 256
    for cylinder in CYLINDERS:
        radial = np.hypot(points[:, 0] - cylinder.x_mm, points[:, 2] - cylinder.z_mm)
        mine = radial < cylinder.radius_mm + 0.5
        assert radial[mine & (radial > 1.0)] == pytest.approx(cylinder.radius_mm, abs=1e-5)
        assert points[mine, 1].min() == pytest.approx(cylinder.y_low_mm)
        assert points[mine, 1].max() == pytest.approx(cylinder.y_high_mm)
    assert [c.position for c in sorted(CYLINDERS, key=lambda c: c.z_mm)] == \
        ["near", "middle", "far"]
    near, middle, far = CYLINDERS
    overlap = min(far.x_mm, middle.x_mm) + far.radius_mm - (max(far.x_mm, middle.x_mm)
                                                              - middle.radius_mm)
    assert overlap == pytest.approx(far.radius_mm)          # half the far cylinder's width
    assert mesh.volume == pytest.approx(3 * math.pi * 25 * 30, rel=1e-3)


def test_torus_is_a_closed_non_convex_solid():
    torus = builtin_shape("torus")
    edges = torus.extract_feature_edges(boundary_edges=True, feature_edges=False,
                                        manifold_edges=False, non_manifold_edges=True)
    assert edges.n_cells == 0
    assert torus.volume == pytest.approx(2 * math.pi ** 2 * 1.0 * 0.4 ** 2, rel=0.01)
    import vtk
    distance = vtk.vtkImplicitPolyDataDistance()
    distance.SetInput(torus)
    assert distance.EvaluateFunction([0.0, 0.0, 0.0]) == pytest.approx(0.6, abs=0.01)  # hole
    assert distance.EvaluateFunction([1.0, 0.0, 0.0]) == pytest.approx(-0.4, abs=0.01)


def test_scene_fields_round_trip_through_json_and_the_sim_camera_settings():
    setup = SceneSetup(object="cylinders", mode="volume", artifacts=("needles",), inclusions=4,
                       index_mismatch=True, seed=5)
    again = SceneSetup.from_json(setup.to_json())
    assert again.key == setup.key and again.inclusions == 4 and again.index_mismatch
    rebuilt = setup_from_settings(setup.camera_settings(), seed=5)
    assert rebuilt.key == setup.key
    assert SceneSetup(index_mismatch=True).key != SceneSetup().key
    old = {k: v for k, v in SceneSetup().to_json().items()
           if k not in ("inclusions", "index_mismatch")}
    assert SceneSetup.from_json(old).key == SceneSetup().key      # sessions from before
    with pytest.raises(RigError, match="inclusions"):
        SceneSetup(inclusions=-1)
    with pytest.raises(RigError, match="index_mismatch"):
        SceneSetup(index_mismatch="yes")


def test_explicit_inclusions_lie_inside_the_object():
    setup = SceneSetup(object="torus", mode="volume", artifacts=("needles",), inclusions=7)
    centres, radii = inclusion_spheres(setup)
    assert len(centres) == setup.inclusion_count == 7
    import vtk
    distance = vtk.vtkImplicitPolyDataDistance()
    distance.SetInput(setup.mounted_mesh())
    for centre, radius in zip(centres, radii):
        assert distance.EvaluateFunction(centre.tolist()) < -radius


def test_mismatch_from_the_rig_wavelengths_and_bad_values_refused():
    rig = load_rig({"liquid": {"matched_wavelength_nm": 532.0, "emission_wavelength_nm": 552.0,
                               "index_mismatch_per_nm": 0.001}})
    assert emission_index_ratio(rig) == pytest.approx(0.02)
    with pytest.raises(RigError, match="index_mismatch_per_nm"):
        load_rig({"liquid": {"index_mismatch_per_nm": "large"}})
    with pytest.raises(RigError, match="near-matched"):
        load_rig({"liquid": {"index_mismatch_per_nm": 0.05}})


def _slab(thickness: float) -> MeshIntersector:
    box = pv.Box(bounds=(-50, 50, -50, 50, 10.0, 10.0 + thickness)).triangulate()
    return MeshIntersector(box)


def _far(points, directions):
    return np.full(len(points), 200.0)


@pytest.mark.parametrize("incidence_deg", [10.0, 35.0, 60.0])
def test_a_viewing_ray_through_a_glass_slab_is_displaced_by_snells_offset(incidence_deg):
    thickness, ratio = 8.0, 1.05
    a = math.radians(incidence_deg)
    d = np.array([math.sin(a), 0.0, math.cos(a)])
    s, cells, points, directions, end = trace_path(_slab(thickness), np.zeros(3), d, 100.0,
                                                   ratio, _far)
    assert len(s) == 2
    inside = math.asin(math.sin(a) / ratio)
    assert np.arccos(directions[0] @ [0, 0, 1]) == pytest.approx(inside, abs=1e-6)
    assert directions[1] == pytest.approx(d, abs=1e-6)          # parallel again after the slab
    offset = thickness * math.sin(a - inside) / math.cos(inside)     # the analytic shift
    straight_at_exit = points[1] - (points[1] - np.zeros(3)) @ d * d
    assert np.linalg.norm(straight_at_exit) == pytest.approx(offset, rel=1e-6)
    assert s[1] - s[0] == pytest.approx(thickness / math.cos(inside), rel=1e-6)


def test_with_no_mismatch_the_path_is_the_straight_ray():
    d = np.array([0.3, -0.1, 0.95])
    d /= np.linalg.norm(d)
    s, cells, points, directions, end = trace_path(_slab(5.0), np.zeros(3), d, 100.0, 1.0, _far)
    paths = ViewingPaths.straight(1)
    paths.bend_s[0, :len(s)], paths.bend_points[0, :len(s)] = s, points
    paths.bend_directions[0, :len(s)] = directions
    lengths = np.linspace(0.0, 60.0, 25)[None, :]
    bent = paths.points(np.array([0]), np.zeros((1, 3)), d[None, :], lengths)
    assert bent == pytest.approx(lengths[..., None] * d, abs=1e-9)


def test_rendered_frames_with_a_zero_mismatch_equal_the_straight_rays():
    rig = load_rig({"liquid": {"index_mismatch_per_nm": 0.0}})
    plain = RigRenderer(SceneSetup(rig=rig, object="cylinders", mode="volume"), 96, 72)
    bent = RigRenderer(SceneSetup(rig=rig, object="cylinders", mode="volume",
                                  index_mismatch=True), 96, 72)
    assert bent.precompute(0.0).paths is not None
    for galvo in (-0.05, 0.0, 0.05):
        assert bent.electrons(0.0, galvo) == pytest.approx(plain.electrons(0.0, galvo),
                                                           rel=1e-4, abs=0.05)


def _band_edges(row: np.ndarray) -> list[tuple[float, float]]:
    """Sub-pixel 50 % crossings of the dark bands of a row, against the liquid's level."""
    dark = row < 0.5 * np.median(row)
    out, u = [], 0
    while u < len(row):
        if not dark[u]:
            u += 1
            continue
        a = u
        while u < len(row) and dark[u]:
            u += 1
        b = u - 1
        if a < 4 or b > len(row) - 5:
            continue
        side = np.r_[a - 4:a - 1, b + 2:b + 5]
        level = np.polyval(np.polyfit(side, row[side], 1), np.arange(len(row)))
        f = row / level
        out.append((a - 1 + (f[a - 1] - 0.5) / (f[a - 1] - f[a]),
                    b + (f[b] - 0.5) / (f[b] - f[b + 1])))
    return out


def _sheet_crossings(renderer, rows, galvo):
    """Where the straight viewing rays of ``rows`` cross the sheet ``galvo`` (bisection)."""
    g = renderer.geometry
    o, d = renderer.ray_origins[rows], renderer.ray_directions[rows]
    lo, hi = np.zeros(len(rows)), np.full(len(rows), 300.0)
    for _ in range(50):
        mid = (lo + hi) / 2
        before = g.projector.sheet_coordinates(o + mid[:, None] * d, g.n_liquid).galvo_rad < galvo
        lo, hi = np.where(before, mid, lo), np.where(before, hi, mid)
    return o + lo[:, None] * d


@pytest.fixture(scope="module")
def cylinder_renderers():
    width, height = 320, 240
    return {mismatch: RigRenderer(SceneSetup(object="cylinders", mode="volume",
                                             index_mismatch=mismatch), width, height)
            for mismatch in (False, True)}


def test_a_slice_through_a_cylinder_is_a_dark_band_of_the_analytic_width(cylinder_renderers):
    renderer = cylinder_renderers[False]
    g, width, height = renderer.geometry, renderer.width, renderer.height
    near = CYLINDERS[0]
    galvo = float(g.projector.sheet_coordinates(np.array([[near.x_mm, 15.0, near.z_mm + 2.0]]),
                                                g.n_liquid).galvo_rad[0])
    v = height // 2
    rows = v * width + np.arange(width)
    crossing = _sheet_crossings(renderer, rows, galvo)
    # analytic: the pixels whose ray meets the sheet inside the circle
    signed = np.hypot(crossing[:, 0] - near.x_mm, crossing[:, 2] - near.z_mm) - near.radius_mm
    inside = np.flatnonzero(signed < 0)
    a, b = inside[0], inside[-1]
    left = a - 1 + signed[a - 1] / (signed[a - 1] - signed[a])
    right = b + signed[b] / (signed[b] - signed[b + 1])
    bands = _band_edges(renderer.electrons(0.0, galvo)[v])
    band = min(bands, key=lambda e: abs(e[0] - left))
    assert band[0] == pytest.approx(left, abs=0.5) and band[1] == pytest.approx(right, abs=0.5)
    assert 25 < right - left < 40                     # about 10 mm at 0.3 mm per pixel


def test_the_mismatch_moves_the_far_cylinders_boundary_more_than_the_near_ones(
        cylinder_renderers):
    """Slices through each cylinder's axis: the far one is seen through glass (its own, at
    grazing incidence at its rim, and the middle one's), so its edges move most (seed §3.7)."""
    g = cylinder_renderers[False].geometry
    width, height = 320, 240
    v = height // 2
    shift_mm = {}
    for cylinder in CYLINDERS:
        galvo = float(g.projector.sheet_coordinates(
            np.array([[cylinder.x_mm, 15.0, cylinder.z_mm]]), g.n_liquid).galvo_rad[0])
        crossing = _sheet_crossings(cylinder_renderers[False], v * width + np.arange(width), galvo)
        mm_per_px = float(np.abs(np.gradient(crossing[:, 0])).mean())
        edges = {m: _band_edges(cylinder_renderers[m].electrons(0.0, galvo)[v])
                 for m in (False, True)}
        pairs = [(e0, e1) for e0 in edges[False] for e1 in edges[True]
                 if abs(e0[0] - e1[0]) < 3 and abs(e0[1] - e1[1]) < 3]
        band = min(pairs, key=lambda p: abs((p[0][0] + p[0][1]) / 2 - width / 2))
        shift_mm[cylinder.position] = max(abs(band[1][0] - band[0][0]),
                                          abs(band[1][1] - band[0][1])) * mm_per_px
    assert shift_mm["far"] > 0.1
    assert shift_mm["near"] < 0.05
    assert shift_mm["far"] > 3 * shift_mm["near"]
