"""Space-time surface detection against analytic sweeps with a known depth map."""
import numpy as np
import pytest
import zarr

from processing.spacetime.detection import LAG, SurfaceDetector, detect_surface
from processing.spacetime.out_of_core import (IndexedFrames, detect_surface_chunked,
                                              detect_surface_dask)
from processing.spacetime.params import (DetectionError, DetectionParams, default_params_path,
                                         load_params, params_from_mapping)
from processing.spacetime.reference import detect_surface_reference
from processing.spacetime.synthetic import render_frame, synthetic_stack, true_depth

SHAPE = (72, 96)
PARAMS = DetectionParams(n_min=20)


@pytest.fixture(scope="module")
def sphere():
    return synthetic_stack(SHAPE, 48, kind="sphere", seed=1)


@pytest.mark.parametrize("kind", ["plane", "sphere"])
def test_depth_matches_the_analytic_surface(kind):
    stack, truth = synthetic_stack(SHAPE, 48, kind=kind, seed=2)
    result = detect_surface(stack, PARAMS)
    error = result.depth - truth
    found = np.isfinite(result.depth)
    assert not (found & np.isnan(truth)).any()                 # nothing where no surface
    # sub-frame precision: the surface is placed to a small fraction of a frame
    assert np.sqrt(np.nanmean(error ** 2)) < 0.15
    # surface points whose t is well inside the sweep are found
    inside = np.isfinite(truth) & (truth > 3) & (truth < 44)
    assert (found & inside).sum() / inside.sum() > 0.9


def test_fast_equals_reference_exactly(sphere):
    stack, _ = sphere
    for params in (PARAMS, PARAMS.with_changes(blur_sigma=1.0),
                   PARAMS.with_changes(median=False, theta_u=-1.0),
                   PARAMS.with_changes(monotonic=True, segment_mode="fill")):
        fast = detect_surface(stack, params)
        reference = detect_surface_reference(stack, params)
        assert np.array_equal(fast.depth_raw, reference.depth_raw, equal_nan=True)
        assert np.array_equal(fast.depth, reference.depth, equal_nan=True)
        assert fast.points > 1000


def test_input_stack_is_not_modified(sphere):
    stack, _ = sphere
    before = stack.copy()
    detect_surface(stack, PARAMS)
    assert np.array_equal(stack, before)


def test_streaming_equals_batch_and_lags_LAG_frames(sphere):
    stack, _ = sphere
    batch = detect_surface(stack, PARAMS)
    detector = SurfaceDetector(SHAPE, stack.dtype, PARAMS, workers=1)
    emitted = {}
    for t, frame in enumerate(stack):
        for found in detector.push(frame):
            assert found.t == t - LAG                    # final exactly LAG frames later
            emitted[found.t] = found
    tail, streamed = detector.finish()
    for found in tail:
        emitted[found.t] = found
    assert np.array_equal(streamed.depth_raw, batch.depth_raw, equal_nan=True)
    assert np.array_equal(streamed.depth, batch.depth, equal_nan=True)
    rebuilt = np.full(SHAPE, np.nan, np.float32)
    for found in emitted.values():
        rebuilt[found.v, found.u] = found.depth
    assert np.array_equal(rebuilt, batch.depth_raw, equal_nan=True)


def shadowed_plane(frames: int = 60, rows=slice(20, 40), cols=slice(30, 70)):
    """A plane sweep where a shadow crosses part of the pixels' rays in front of the surface:
    those pixels go dark for 6 frames from frame 14 − 0.1·(u − 30) on (the sheet passes
    through an occluder's shadow, whose edge moves along u as the sheet moves) and light up
    again before the sheet reaches the surface."""
    truth = true_depth(SHAPE, frames, kind="plane")
    t = np.arange(frames, dtype=np.float64)[:, None, None]
    from scipy.special import erfc
    lit = 0.5 * erfc((t - truth[None]) / (np.sqrt(2.0) * 0.8))
    shadow = np.zeros((frames, *SHAPE))
    u = np.arange(SHAPE[1], dtype=np.float64)[None, None, cols]
    start = 14.0 - 0.1 * (u - 30.0)
    shadow[:, rows, cols] = (0.5 * erfc((start - t) / 1.1)) * (0.5 * erfc((t - start - 6.0) / 1.1))
    image = 200 + 1600 * lit * (1.0 - shadow[:, :, :])
    noise = np.random.default_rng(7).normal(0.0, 6.0, image.shape)
    stack = np.clip(np.rint(image + noise), 0, 65535).astype(np.uint16)
    assert (truth[rows, cols] > 22).all()            # the surface lies behind the shadow
    shadow_start = 14.0 - 0.1 * (np.arange(SHAPE[1])[cols] - 30.0)
    return stack, truth, (rows, cols), shadow_start


def test_an_edge_whose_pixel_lights_up_again_is_withdrawn():
    stack, truth, (rows, cols), start = shadowed_plane()
    plain = detect_surface(stack, PARAMS.with_changes(relit_frames=0))
    # without the relight watch the shadow's edge is taken as the surface
    assert np.nanmedian(np.abs(plain.depth[rows, cols] - start[None, :])) < 1.0
    watched = detect_surface(stack, PARAMS)
    error = watched.depth[rows, cols] - truth[rows, cols]
    assert np.isfinite(error).mean() > 0.95
    assert np.sqrt(np.nanmean(error ** 2)) < 0.15
    # streaming reports the withdrawal (NaN) and the later true edge, in order
    detector = SurfaceDetector(SHAPE, stack.dtype, PARAMS, workers=1)
    rebuilt = np.full(SHAPE, np.nan, np.float32)
    withdrawn = 0
    found_all = [f for frame in stack for f in detector.push(frame)]
    tail, streamed = detector.finish()
    for found in found_all + tail:
        withdrawn += int(np.isnan(found.depth).sum())
        rebuilt[found.v, found.u] = found.depth
    assert withdrawn >= 0.95 * truth[rows, cols].size
    assert detector.revoked_total == withdrawn
    assert np.array_equal(rebuilt, watched.depth_raw, equal_nan=True)
    assert np.array_equal(streamed.depth, watched.depth, equal_nan=True)
    # the plain-numpy reference implements the same rule
    reference = detect_surface_reference(stack, PARAMS)
    assert np.array_equal(reference.depth_raw, watched.depth_raw, equal_nan=True)
    # and the out-of-core paths, whose blocks cut through the shadow
    for result in (detect_surface_chunked(stack, PARAMS, chunk_frames=4),
                   detect_surface_dask(stack, PARAMS, block_frames=6, workers=2,
                                       scheduler="threads")):
        assert np.array_equal(result.depth_raw, watched.depth_raw, equal_nan=True)


def test_out_of_core_chunked_and_dask_equal_batch(sphere, tmp_path):
    stack, _ = sphere
    store = zarr.create_array(store=str(tmp_path / "f.zarr"), shape=stack.shape,
                              chunks=(1, *SHAPE), dtype="uint16")
    store[:] = stack
    batch = detect_surface(stack, PARAMS)
    for result in (detect_surface_chunked(store, PARAMS, chunk_frames=5),
                   detect_surface_dask(stack, PARAMS, block_frames=1, workers=1,
                                       scheduler="threads"),
                   detect_surface_dask(IndexedFrames(store, range(len(stack))), PARAMS,
                                       block_frames=11, scheduler="synchronous")):
        assert np.array_equal(result.depth, batch.depth, equal_nan=True)
    # the default: a local dask cluster of worker processes reading the Zarr store themselves
    from processing.spacetime.out_of_core import local_cluster
    with local_cluster(2) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        for source in (store, IndexedFrames(store, range(len(stack))), stack):
            result = detect_surface_dask(source, PARAMS, block_frames=7, workers=2)
            assert np.array_equal(result.depth, batch.depth, equal_nan=True)


def test_all_dark_sweep_finds_nothing():
    stack = np.full((10, *SHAPE), 70, np.uint16)
    assert detect_surface(stack, PARAMS).points == 0


def test_rising_edges_are_not_surfaces():
    # the sheet *entering* the view (dark → bright) has g_t > 0: no detection
    depth = true_depth(SHAPE, 40, kind="plane")
    frames = np.stack([4000 - render_frame(depth, t, noise=0) for t in range(40)])
    assert detect_surface(frames.astype(np.uint16), PARAMS).points == 0


def test_theta_u_rejects_edges_against_the_laser():
    stack, _ = synthetic_stack(SHAPE, 48, kind="plane", seed=3)
    mirrored = np.ascontiguousarray(stack[:, :, ::-1])       # the drop now runs along −u
    assert detect_surface(mirrored, PARAMS).points == 0
    flipped = PARAMS.with_changes(laser_direction=(-1.0, 0.0), theta_u=1e9)
    assert detect_surface(mirrored, flipped).points > 1000


def test_small_caustic_patch_is_removed():
    stack, truth = synthetic_stack(SHAPE, 40, kind="plane", seed=4)
    stack = stack.copy()
    # a small bright-then-dark patch in front of the surface (a caustic), 4×4 pixels
    stack[:8, 10:14, 40:44] = 3000
    stack[8:, 10:14, 40:44] = np.minimum(stack[8:, 10:14, 40:44], 200)
    raw = detect_surface(stack, PARAMS.with_changes(n_min=0, edge_trim=0))
    assert np.isfinite(raw.depth[10:14, 40:44]).any()
    assert (raw.depth[10:14, 40:44] < truth[10:14, 40:44] - 5).any()
    filtered = detect_surface(stack, PARAMS.with_changes(n_min=30))
    assert not (filtered.depth[10:14, 40:44] < truth[10:14, 40:44] - 5).any()


def test_bad_parameters_and_stacks():
    with pytest.raises(DetectionError, match="theta_alpha_deg"):
        DetectionParams(theta_alpha_deg=120)
    with pytest.raises(DetectionError, match="segment_mode"):
        DetectionParams(segment_mode="erase")
    with pytest.raises(DetectionError, match="n_min"):
        DetectionParams(n_min=-1)
    with pytest.raises(DetectionError, match="laser_direction"):
        DetectionParams(laser_direction=(0, 0))
    with pytest.raises(DetectionError, match="relit_frames"):
        DetectionParams(relit_frames=-1)
    with pytest.raises(DetectionError, match="unknown"):
        params_from_mapping({"detection": {"theta_q": 1}})
    with pytest.raises(DetectionError, match="at least 3"):
        detect_surface(np.zeros((2, 8, 8), np.uint16))
    with pytest.raises(DetectionError, match="integer"):
        detect_surface(np.zeros((5, 8, 8), np.float32))


def test_default_preset_is_the_default_parameters():
    assert load_params(default_params_path()) == DetectionParams()


def test_a_per_pixel_laser_field_rejects_edges_along_the_laser():
    stack, _ = synthetic_stack(SHAPE, 48, kind="plane", seed=5)   # gradient along +u
    params = PARAMS.with_changes(theta_alpha_deg=60.0)
    along = np.zeros((*SHAPE, 2), np.float32)
    along[..., 0] = 1.0
    across = np.zeros((*SHAPE, 2), np.float32)
    across[..., 1] = 1.0                 # the laser would run along v: the edge lies along it
    unknown = np.full((*SHAPE, 2), np.nan, np.float32)
    assert detect_surface(stack, params, laser_field=along).points > 3000
    assert detect_surface(stack, params, laser_field=across).points == 0
    # unknown directions fall back to the constant parameter (1, 0)
    assert detect_surface(stack, params, laser_field=unknown).points == \
        detect_surface(stack, params).points
    half = along.copy()
    half[:, SHAPE[1] // 2:] = across[:, SHAPE[1] // 2:]
    result = detect_surface(stack, params.with_changes(n_min=0), laser_field=half)
    assert np.isfinite(result.depth[:, :SHAPE[1] // 2 - 2]).mean() > 0.9
    assert not np.isfinite(result.depth[:, SHAPE[1] // 2 + 2:]).any()
    assert np.array_equal(detect_surface_reference(stack, params, laser_field=half).depth_raw,
                          result.depth_raw, equal_nan=True)
    with pytest.raises(DetectionError, match="laser direction field"):
        detect_surface(stack, params, laser_field=np.zeros((4, 4, 2)))
