"""Multisine engine: phase continuity, click-free ramps, fades, bounded work."""
from __future__ import annotations

import numpy as np
import pytest

from devices.audio.engine import MultisineEngine, benchmark, render_offline
from processing.waves.actuators import load_actuator
from processing.waves.synthesis import plan_synthesis

RATE = 48000


def engine_for(alpha_x: float, **kw) -> tuple[MultisineEngine, object]:
    plan = plan_synthesis(alpha_x, 0.05, actuator=load_actuator("small"))
    engine = MultisineEngine(RATE, max_terms=5, **kw)
    engine.reset(*plan.channel_arrays())
    return engine, plan


def test_blocks_of_any_size_give_the_same_phase_continuous_signal():
    reference, _ = engine_for(0.1)
    reference.fade_in()
    whole = render_offline(reference, 20000, blocksize=20000)
    for blocksize in (1, 37, 256, 4096):
        engine, _ = engine_for(0.1)
        engine.fade_in()
        # equal up to float32 rounding of the accumulated phase
        np.testing.assert_allclose(render_offline(engine, 20000, blocksize=blocksize), whole,
                                   atol=2e-6)


def test_steady_signal_is_the_analytic_multisine():
    engine, plan = engine_for(0.1)
    engine._gain = 1.0                         # no fade: compare with the formula directly
    out = render_offline(engine, 4800)
    n = np.arange(1, 4801)[:, None]
    freqs, amps, phases = plan.channel_arrays()
    expected = (amps[0] * np.sin(2 * np.pi * freqs[0] * n / RATE + phases[0])).sum(axis=1)
    np.testing.assert_allclose(out[:, 0], expected, atol=1e-6)


def max_step(x: np.ndarray) -> float:
    return float(np.max(np.abs(np.diff(x.astype(float)))))


def test_alpha_change_while_playing_is_click_free():
    engine, _ = engine_for(0.05)
    engine.fade_in()
    high = plan_synthesis(0.15, 0.05, actuator=load_actuator("small"))
    at = RATE // 2
    out = render_offline(engine, RATE, events=[(at, lambda: engine.set_terms(*high.channel_arrays()[:2]))])
    steady, _ = engine_for(0.15)
    steady._gain = 1.0
    steady_out = render_offline(steady, RATE)
    limit = max_step(steady_out[:, 0]) * 1.05
    assert max_step(out[at - 256:, 0]) <= limit
    # the change takes ≥ 20 ms: the envelope grows gradually, not at once
    ramp = engine._ramp_frames
    assert ramp >= 0.02 * RATE


def test_start_and_stop_fade():
    engine, _ = engine_for(0.1, fade_s=0.05)
    engine.fade_in()
    out = render_offline(engine, RATE // 5)
    fade = int(0.05 * RATE)
    assert np.max(np.abs(out[:64, 0])) < 0.01 * np.max(np.abs(out[fade:, 0]))
    engine.fade_out()
    tail = render_offline(engine, RATE // 5)
    assert np.all(tail[fade + 1:] == 0.0) and not engine.playing
    assert np.max(np.abs(np.diff(tail[:, 0]))) < 0.05


def test_reset_while_playing_is_refused_and_bad_shapes_are_named():
    engine, plan = engine_for(0.1)
    engine.fade_in()
    with pytest.raises(RuntimeError, match="click"):
        engine.reset(*plan.channel_arrays())
    with pytest.raises(ValueError, match="frequencies_hz"):
        engine.set_terms(np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="ramp_s"):
        MultisineEngine(RATE, ramp_s=0.01)


def test_callback_reuses_its_buffers():
    engine, _ = engine_for(0.1)
    buffers = [engine._freq.ctypes.data, engine._amp.ctypes.data, engine._sum.ctypes.data]
    block = np.zeros((256, 2), np.float32)
    for _ in range(10):
        engine(block)
    assert buffers == [engine._freq.ctypes.data, engine._amp.ctypes.data, engine._sum.ctypes.data]


def test_benchmark_reports_cpu_per_second():
    result = benchmark(seconds=0.1, repeats=1)
    assert result["cpu_ms_per_s"] > 0 and result["blocksize"] == 256
