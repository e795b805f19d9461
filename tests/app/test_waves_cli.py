"""``ltstudio waves``: render spectrum, σ from the WAV, live change, headroom, checker, bench."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.io import wavfile

from app.cli import main
from processing.waves.actuators import load_actuator
from processing.waves.analysis import spectral_peaks
from processing.waves.physics import wave_number

KEYS = {"frequencies_hz", "audio_amplitudes", "gains_m_per_unit", "wave_numbers_per_m", "rho",
        "sigma_rad", "peak_level", "clipped"}


def run(capsys, *argv) -> tuple[int, dict]:
    code = main(list(argv))
    out = capsys.readouterr().out
    return code, (json.loads(out) if "--json" in argv and code in (0, 1) else {})


@pytest.mark.parametrize("actuator", ["small", "tank"])
def test_render_spectrum_and_sigma_from_the_wav(tmp_path, capsys, actuator):
    path = tmp_path / "w.wav"
    code, data = run(capsys, "waves", "render", "--alpha-x", "0.10", "--alpha-y", "0.05",
                     "--terms", "5", "--actuator", actuator, "--seconds", "10", "--seed", "1",
                     "--out", str(path), "--json")
    assert code == 0 and KEYS <= set(data) and data["clipped"] is False
    rate, audio = wavfile.read(path)
    assert rate == 48000 and audio.shape == (480000, 2) and audio.dtype == np.float32
    profile = load_actuator(actuator)
    for ch, axis in enumerate("xy"):
        steady = audio[48000:, ch]                   # after the fade-in
        peaks = spectral_peaks(steady, rate, threshold=0.05)
        assert len(peaks) == 5
        np.testing.assert_allclose([p.frequency_hz for p in peaks], data["frequencies_hz"][axis],
                                   atol=rate / len(steady))
        np.testing.assert_allclose([p.amplitude for p in peaks], data["audio_amplitudes"][axis],
                                   rtol=0.01)
        f = np.array([p.frequency_hz for p in peaks])
        rho = (np.array([p.amplitude for p in peaks]) * profile.gain(f)
               * wave_number(f, depth_m=profile.water_depth_m))
        alpha = 0.10 if axis == "x" else 0.05
        assert 2 * np.sum(rho ** 2) == pytest.approx(4 * alpha ** 2, rel=0.02)
        assert data["sigma_rad"][axis] == pytest.approx(2 * alpha)


def test_render_is_deterministic_for_a_seed(tmp_path, capsys):
    outs = []
    for name, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        run(capsys, "waves", "render", "--alpha-x", "0.1", "--alpha-y", "0.05", "--seconds", "1",
            "--seed", seed, "--out", str(tmp_path / f"{name}.wav"))
        outs.append((tmp_path / f"{name}.wav").read_bytes())
    assert outs[0] == outs[1] != outs[2]


def test_live_change_is_click_free(tmp_path, capsys):
    changed, steady = tmp_path / "changed.wav", tmp_path / "steady.wav"
    run(capsys, "waves", "render", "--alpha-x", "0.05", "--alpha-y", "0.05", "--seconds", "2",
        "--out", str(changed), "--at", "1", "--then-alpha-x", "0.15")
    run(capsys, "waves", "render", "--alpha-x", "0.15", "--alpha-y", "0.05", "--seconds", "2",
        "--out", str(steady))
    _, a = wavfile.read(changed)
    _, b = wavfile.read(steady)
    limit = np.max(np.abs(np.diff(b[48000:, 0].astype(float)))) * 1.05
    assert np.max(np.abs(np.diff(a[:, 0].astype(float)))) <= limit
    # the change really happened: the level after is that of the steady high setting
    assert np.std(a[-24000:, 0]) == pytest.approx(np.std(b[-24000:, 0]), rel=0.01)


def test_too_much_alpha_offers_the_achievable_alpha(tmp_path, capsys):
    code = main(["waves", "render", "--alpha-x", "0.3", "--alpha-y", "0.05", "--seconds", "1",
                 "--out", str(tmp_path / "x.wav")])
    assert code == 2 and "achievable α_x" in capsys.readouterr().err
    assert not (tmp_path / "x.wav").exists()


def test_check_frequencies(capsys):
    code, data = run(capsys, "waves", "check-frequencies", "197", "211", "223", "233", "241",
                     "--json")
    assert code == 0 and data["ok"] is True and data["relation"] is None
    code, data = run(capsys, "waves", "check-frequencies", "199", "211", "223", "--json")
    assert code == 1 and data["ok"] is False
    assert sorted(data["relation"]["coefficients"]) == [-2, 1, 1]


def test_bench(capsys):
    code, data = run(capsys, "waves", "bench", "--json")
    assert code == 0 and data["cpu_ms_per_s"] > 0
