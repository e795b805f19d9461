"""Virtual ripple tank: slopes from the drive, spot camera, characterisation without hardware."""
from __future__ import annotations

import numpy as np
import pytest

from devices.audio.engine import MultisineEngine, render_offline
from devices.plans.library import make_plan
from devices.plans.runner import FrameCaptured, PlanRunner
from devices.sim.audio import SimAudioOut
from devices.sim.ripple_tank import SimSpotCamera, drive_to_slopes, settle_time_s
from processing.waves.actuators import load_actuator
from processing.waves.analysis import excess_kurtosis
from processing.waves.characterisation import gain_table
from processing.waves.synthesis import plan_synthesis
from tests.waiting import wait_until

RATE = 4800


@pytest.mark.parametrize("key", ["small", "tank"])
def test_tank_slopes_from_rendered_audio_have_the_planned_statistics(key):
    actuator = load_actuator(key)
    rate = 4800 if key == "tank" else 9600
    plan = plan_synthesis(0.10, 0.05, actuator=actuator)
    engine = MultisineEngine(rate, max_terms=5)
    engine.reset(*plan.channel_arrays())
    engine._gain = 1.0
    seconds = 120 if key == "tank" else 30
    audio = render_offline(engine, seconds * rate, blocksize=256)
    slopes = drive_to_slopes(audio, rate, response=actuator.simulation,
                             depth_m=actuator.water_depth_m)
    margin = int(settle_time_s(actuator.simulation) * rate)
    slopes = slopes[margin:-margin]
    for ch, axis in enumerate(plan.axes):
        assert np.var(2 * slopes[:, ch]) == pytest.approx(axis.sigma_rad ** 2, rel=0.05)
        assert excess_kurtosis(slopes[:, ch]) == pytest.approx(-1.5 / axis.terms, abs=0.1)


def test_single_tone_slope_amplitude_is_gain_times_k():
    actuator = load_actuator("tank")
    t = np.arange(2 * RATE) / RATE
    drive = np.stack([0.1 * np.sin(2 * np.pi * 20 * t), np.zeros_like(t)], axis=1)
    slopes = drive_to_slopes(drive, RATE, response=actuator.simulation, depth_m=0.01)
    from processing.waves.physics import wave_number
    expected = 0.1 * actuator.simulation.gain(20.0) * wave_number(20.0, depth_m=0.01)
    assert np.max(np.abs(slopes[RATE // 2:, 0])) == pytest.approx(expected, rel=1e-3)
    assert np.max(np.abs(slopes[:, 1])) == 0.0


def test_spot_camera_sees_a_still_spot_without_drive_and_a_sweep_with_it():
    audio = SimAudioOut("sim://tank-test", samplerate=RATE)
    camera = SimSpotCamera("sim://tank-test", exposure_s=0.2)
    with audio, camera:
        still = camera.snap().image.astype(float)
        rows, cols = camera.sensor_shape
        row, col = np.unravel_index(np.argmax(still), still.shape)
        assert abs(row - rows // 2) <= 3 and abs(col - cols // 2) <= 3
        engine = MultisineEngine(RATE, max_terms=1)
        engine.reset([[20.0], [0.0]], [[0.05], [0.0]])
        engine.fade_in()
        audio.start(engine, blocksize=128)
        try:
            # one second of drive (the fade-in, the tank's transient, then the exposure)
            wait_until(lambda: audio.frames_rendered >= RATE, 10.0, what="1 s of drive")
            swept = camera.snap().image.astype(float) - camera.black_level
        finally:
            audio.stop()
    columns = np.nonzero(swept.sum(axis=0) > 200)[0]
    assert columns[-1] - columns[0] > 20             # swept along x (left channel)
    lit_rows = np.nonzero(swept.sum(axis=1) > 200)[0]
    assert lit_rows[-1] - lit_rows[0] < 12           # not along y


def test_characterisation_plan_measures_the_true_gain_without_hardware():
    audio = SimAudioOut("sim://tank-plan", samplerate=RATE)
    camera = SimSpotCamera("sim://tank-plan")
    spec = {"name": "actuator-characterisation",
            "params": {"start_hz": 16, "stop_hz": 28, "step_hz": 4, "settle_s": 0.6}}
    frames = []
    with audio, camera:
        outcome = PlanRunner({"audio_out": audio, "camera": camera}).run(
            make_plan(spec), on_event=lambda e: frames.append(e)
            if isinstance(e, FrameCaptured) else None)
        assert not audio.running                     # the run ends with audio stopped
    assert outcome.completed and len(frames) == 4
    steps = [s for s in make_plan(spec) if s.kind == "capture"]
    metadata = [{**s.metadata, "camera_extra": dict(f.frame.meta.extra)} for s, f in zip(steps, frames)]
    truth = load_actuator("tank").simulation
    for m in gain_table([f.frame.image for f in frames], metadata, depth_m=0.01):
        assert m.gain_m_per_unit == pytest.approx(float(truth.gain(m.frequency_hz)), rel=0.04)
