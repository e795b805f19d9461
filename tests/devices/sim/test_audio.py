"""Simulated audio output: real-time pacing, ring buffer, underflows, clean stop."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from devices.errors import DeviceNotConnected
from devices.sim.audio import SimAudioOut

SAMPLERATE = 8000



@pytest.fixture
def audio():
    device = SimAudioOut("sim://ripple-tank", samplerate=SAMPLERATE, channels=2, history_s=1.0)
    device.connect()
    yield device
    device.close()


class Ramp:
    """Renders the running frame number (scaled) on channel 0 and its negative on channel 1."""

    def __init__(self) -> None:
        self.frames = 0
        self.buffers: set[int] = set()

    def __call__(self, out: np.ndarray) -> None:
        self.buffers.add(id(out))
        values = (self.frames + np.arange(len(out))) / 1e6
        out[:, 0], out[:, 1] = values, -values
        self.frames += len(out)


def test_render_fills_a_preallocated_float32_block_at_real_time_pace(audio):
    ramp, shapes = Ramp(), []

    def render(out):
        shapes.append((out.shape, out.dtype))
        ramp(out)

    audio.start(render, blocksize=200)
    assert audio.running
    time.sleep(0.5)
    audio.stop()
    assert not audio.running
    assert set(shapes) == {((200, 2), np.dtype(np.float32))}
    assert len(ramp.buffers) == 1                                     # one buffer, reused
    # one block of lead, then one block per 25 ms
    assert 0.5 * SAMPLERATE * 0.8 <= audio.frames_rendered <= 0.5 * SAMPLERATE + 2 * 200
    assert audio.underflows == 0


def test_recent_samples_returns_the_last_rendered_frames_in_order(audio):
    ramp = Ramp()
    audio.start(ramp, blocksize=128)
    time.sleep(0.3)
    audio.stop()
    total = audio.frames_rendered
    recent = audio.recent_samples(1000)
    expected = np.arange(total - 1000, total) / 1e6
    np.testing.assert_allclose(recent[:, 0], expected, rtol=1e-6)
    np.testing.assert_allclose(recent[:, 1], -expected, rtol=1e-6)


def test_recent_samples_wraps_around_the_history():
    history = int(0.2 * SAMPLERATE)
    ramp = Ramp()
    with SimAudioOut(samplerate=SAMPLERATE, history_s=0.2) as audio:
        audio.start(ramp, blocksize=300)    # blocks do not divide the history: writes straddle
        time.sleep(0.4)
        audio.stop()
        total = audio.frames_rendered
        assert total > 1.5 * history         # the ring buffer has wrapped
        recent = audio.recent_samples(history)
        np.testing.assert_allclose(recent[:, 0], np.arange(total - history, total) / 1e6,
                                   rtol=1e-6)
        with pytest.raises(ValueError, match="history_s"):
            audio.recent_samples(history + 1)


def test_recent_samples_returns_fewer_right_after_start(audio):
    assert audio.recent_samples(50).shape == (0, 2)


def test_a_render_slower_than_real_time_counts_underflows(audio):
    calls = []

    def slow_render(out):
        calls.append(time.monotonic())
        time.sleep(0.03)                    # a 64-frame block lasts 8 ms

    audio.start(slow_render, blocksize=64)
    time.sleep(0.5)
    audio.stop()
    # the 50 ms buffer is empty after the third block; from then on every block is late
    assert len(calls) - 3 <= audio.underflows <= len(calls)
    assert audio.underflows >= 10


def test_the_real_callback_on_a_studio_stream_has_no_underflows():
    """The engine at 48 kHz in 256-frame blocks (what the Wave-synthesis tab plays) keeps up
    easily (~0.3 ms per 5.3 ms block): the sink, like a card with its output buffer, counts no
    underflow although its own thread wakes late now and then."""
    from devices.audio.engine import MultisineEngine
    from processing.waves.actuators import load_actuator
    from processing.waves.synthesis import plan_synthesis

    plan = plan_synthesis(0.10, 0.05, actuator=load_actuator("small"))
    engine = MultisineEngine(48000, max_terms=16)
    engine.reset(*plan.channel_arrays())
    engine.fade_in()
    with SimAudioOut("sim://studio-stream", samplerate=48000) as device:
        device.start(engine, blocksize=256)
        time.sleep(3.0)
        device.stop()
        assert device.frames_rendered >= 0.9 * 3.0 * 48000          # at real-time pace
        assert device.underflows == 0


def test_the_output_buffer_absorbs_a_short_stall_but_not_a_long_one(audio):
    def stalling(stall_s):
        blocks = []

        def render(out):
            blocks.append(len(out))
            if len(blocks) == 10:
                time.sleep(stall_s)         # once, in the middle of the stream

        return render

    for stall_s, expected in ((0.02, 0), (0.12, 1)):     # the buffer holds 50 ms
        audio.start(stalling(stall_s), blocksize=64)
        time.sleep(0.5)
        audio.stop()
        if expected:
            assert audio.underflows >= expected, f"a {stall_s} s stall"
        else:
            assert audio.underflows == 0, f"a {stall_s} s stall"


def test_latency_is_a_setting():
    with pytest.raises(ValueError, match="latency_s"):
        SimAudioOut(latency_s=-1.0)
    with pytest.raises(ValueError, match="latency_s"):
        SimAudioOut(latency_s="soon")


def test_a_failing_render_stops_the_stream_and_keeps_the_error(audio):
    def broken(out):
        raise ZeroDivisionError("bad synthesis")

    audio.start(broken, blocksize=64)
    deadline = time.monotonic() + 2.0
    while audio.running and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not audio.running
    assert isinstance(audio.error, ZeroDivisionError)
    audio.stop()


def test_start_twice_is_refused_and_close_stops(audio):
    started = threading.Event()
    audio.start(lambda out: started.set(), blocksize=64)
    with pytest.raises(RuntimeError, match="already running"):
        audio.start(lambda out: None)
    assert started.wait(1.0)
    audio.close()
    assert not audio.running


def test_start_needs_a_connection_and_a_positive_blocksize(audio):
    with pytest.raises(DeviceNotConnected):
        SimAudioOut().start(lambda out: None)
    with pytest.raises(ValueError, match="blocksize"):
        audio.start(lambda out: None, blocksize=0)


def test_self_test_plays_silence():
    with SimAudioOut(samplerate=8000) as device:
        report = device.self_test()
    assert report["render_calls"] >= 4
