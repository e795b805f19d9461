"""The wave-synthesis workflow's model, without Qt: the virtual profile's simulated sink and the
virtual ripple tank, judged against the analytic relations and the tank's true response."""
from __future__ import annotations

import json
import math
import time
import tomllib

import numpy as np
import pytest
import tomli_w
from scipy.io import wavfile

from devices.audio.engine import MultisineEngine, render_offline
from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.sim.scene import reset_scenes
from devices.workflows.jobs import ThreadJobs
from devices.workflows.studio import StudioState
from devices.workflows.waves import (ALPHA_MAX, CharacterisationState, RequestUnit, StreamState,
                                     WaveWorkflow, alpha_from_request, playable_plan,
                                     profile_actuator, request_from_alpha)
from processing.io.session import open_session
from processing.waves.actuators import load_actuator
from processing.waves.synthesis import plan_synthesis
from resources import VIRTUAL_PROFILE, resource_path

RIPPLE_TANK_PROFILE = resource_path("profiles", "ripple-tank.toml")


@pytest.fixture
def studio_on(tmp_path):
    """Factory: ``studio_on(profile_path)`` → (studio, jobs) with every device connected."""
    made = []

    def factory(profile=VIRTUAL_PROFILE):
        reset_scenes()
        manager = DeviceManager(load_profile(profile))
        manager.connect_all()
        jobs = ThreadJobs()
        made.append((manager, jobs))
        return StudioState(manager), jobs

    yield factory
    for manager, jobs in made:
        assert jobs.shutdown(10.0)
        manager.close_all()
    reset_scenes()


def model_on(studio_on, tmp_path, profile=VIRTUAL_PROFILE, **kwargs):
    (tmp_path / "actuators").mkdir(exist_ok=True)
    studio, jobs = studio_on(profile)
    model = WaveWorkflow(studio, jobs, actuator_dir=tmp_path / "actuators",
                         sessions_root=tmp_path / "sessions", **kwargs)
    jobs.wait_idle()
    return model, jobs


def record(signal):
    seen = []
    signal.connect(lambda *args: seen.append(args))
    return seen


# -- the profile names the actuator ---------------------------------------------------------------

def test_the_default_actuator_is_the_profiles(studio_on, tmp_path):
    model, _ = model_on(studio_on, tmp_path, previews=False)
    assert model.actuator.key == "small"                      # virtual.toml: actuator = "small"
    model, _ = model_on(studio_on, tmp_path, RIPPLE_TANK_PROFILE, previews=False)
    assert model.actuator.key == "tank"
    assert model.plan.x.frequencies_hz.tolist() == list(model.actuator.default_x_hz)
    assert model.choose_actuator("small")                     # the user may still choose
    assert model.actuator.key == "small" and model.plan.x.frequencies_hz[0] >= 150


def test_a_profile_may_name_an_actuator_file_beside_it_and_a_bad_name_is_reported(
        studio_on, tmp_path):
    data = tomllib.loads(RIPPLE_TANK_PROFILE.read_text())
    custom = tomllib.loads(resource_path("actuators", "tank.toml").read_text())
    custom["actuator"]["key"] = "my-tank"
    (tmp_path / "my-tank.toml").write_text(tomli_w.dumps(custom))
    data["audio_out"]["actuator"] = "my-tank.toml"            # relative to the profile file
    path = tmp_path / "profile.toml"
    path.write_text(tomli_w.dumps(data))
    assert profile_actuator(load_profile(path)) == str(tmp_path / "my-tank.toml")
    model, _ = model_on(studio_on, tmp_path, path, previews=False)
    assert model.actuator.key == "my-tank"

    data["audio_out"]["actuator"] = "no-such-actuator"
    path.write_text(tomli_w.dumps(data))
    studio, jobs = studio_on(path)
    assert studio.manager.available("audio_out")              # the plugin accepts the setting
    model = WaveWorkflow(studio, jobs, previews=False)
    assert model.actuator.key == "small"
    [problem] = model.startup_problems
    assert "no-such-actuator" in problem and "using the 'small' actuator" in problem


def test_the_audio_plugins_accept_the_actuator_setting_and_still_refuse_typos():
    from devices.audio.sounddevice_out import SoundDeviceAudioOut
    from devices.sim.audio import SimAudioOut

    assert SoundDeviceAudioOut("default", actuator="tank").settings["actuator"] == "tank"
    assert SimAudioOut("sim://x", actuator="tank").settings["actuator"] == "tank"
    for plugin in (SoundDeviceAudioOut, SimAudioOut):
        with pytest.raises(ValueError, match="actuatr"):
            plugin("default", actuatr="tank")


# -- α, σ, ρ --------------------------------------------------------------------------------------

@pytest.mark.parametrize("terms", [1, 3, 5])
def test_sigma_and_rho_requests_follow_the_analytic_relations(terms):
    alpha = 0.0731
    sigma = request_from_alpha(RequestUnit.SIGMA, alpha, terms)
    rho = request_from_alpha(RequestUnit.RHO, alpha, terms)
    assert sigma == pytest.approx(2 * alpha, rel=1e-15)                 # σ = 2α
    assert rho == pytest.approx(2 * alpha / math.sqrt(2 * terms), rel=1e-15)   # ρ = σ/√(2n)
    assert 2 * terms * rho ** 2 == pytest.approx(4 * alpha ** 2, rel=1e-12)    # σ² = 2nρ²
    for unit, value in ((RequestUnit.ALPHA, alpha), (RequestUnit.SIGMA, sigma),
                        (RequestUnit.RHO, rho)):
        assert alpha_from_request(unit, value, terms) == pytest.approx(alpha, rel=1e-14)
    with pytest.raises(ValueError, match="rho"):
        alpha_from_request(RequestUnit.RHO, -0.1, terms)


def test_the_model_takes_sigma_and_rho_and_keeps_alpha(studio_on, tmp_path):
    model, _ = model_on(studio_on, tmp_path, previews=False)
    model.set_request_unit("sigma")
    assert model.set_request(0.24, 0.12)
    assert (model.request.alpha_x, model.request.alpha_y) == pytest.approx((0.12, 0.06))
    assert model.plan.x.sigma_rad == pytest.approx(0.24)
    model.set_request_unit(RequestUnit.RHO)
    assert model.set_request(0.05)                           # y unchanged
    n = model.request.terms
    assert model.request.alpha_x == pytest.approx(0.05 * math.sqrt(2 * n) / 2)
    assert model.plan.x.rho == pytest.approx(0.05) and model.plan.y.sigma_rad == pytest.approx(0.12)
    # custom sets of different sizes: ρ converts with each axis' own term count
    model.set_frequencies([150.0, 171.0, 199.0], [161.0, 183.0, 211.0, 238.0, 279.0, 293.0])
    assert model.set_request(0.04, 0.04)
    assert model.request.alpha_x == pytest.approx(0.04 * math.sqrt(6) / 2)
    assert model.request.alpha_y == pytest.approx(0.04 * math.sqrt(12) / 2)
    assert (model.plan.x.rho, model.plan.y.rho) == pytest.approx((0.04, 0.04))
    assert model.request_in(RequestUnit.ALPHA) == (model.request.alpha_x, model.request.alpha_y)
    assert model.request.maximum_in_unit(RequestUnit.RHO) == pytest.approx(
        (2 * ALPHA_MAX / math.sqrt(6), 2 * ALPHA_MAX / math.sqrt(12)))
    failures = record(model.failed)
    assert not model.set_request(float("nan"))
    assert failures and "ρ" in failures[0][0]
    assert model.plan.x.rho == pytest.approx(0.04)           # nothing changed


# -- the playable plan ------------------------------------------------------------------------------

@pytest.mark.parametrize("key", ["small", "tank"])
@pytest.mark.parametrize("alpha_x, alpha_y, terms", [(0.3, 0.05, 5), (0.3, 0.3, 1), (0.2, 0.25, 3),
                                                     (0.05, 0.02, 5)])
def test_the_playable_plan_never_clips(key, alpha_x, alpha_y, terms):
    actuator = load_actuator(key)
    plan = plan_synthesis(alpha_x, alpha_y, actuator=actuator, terms=terms)
    played = playable_plan(plan, actuator)
    assert max(played.peak_bound) <= actuator.max_drive
    if plan.fits:
        assert played is plan
    else:
        np.testing.assert_allclose([a.alpha for a in played.axes], plan.achievable_alpha,
                                   rtol=1e-8)
        for a, b in zip(played.axes, plan.axes):           # same sines, only smaller
            assert a.frequencies_hz.tolist() == b.frequencies_hz.tolist()
            assert a.phases_rad.tolist() == b.phases_rad.tolist()
        # at full scale: the loudest axis' bound is the full scale itself
        assert max(played.peak_bound) == pytest.approx(actuator.max_drive, rel=1e-8)
    rate = 4800 if key == "tank" else 9600
    engine = MultisineEngine(rate, max_terms=terms)
    engine.reset(*played.channel_arrays())
    engine.fade_in()
    audio = render_offline(engine, 4 * rate)
    assert np.max(np.abs(audio)) <= actuator.max_drive * (1 + 1e-6)


def test_too_much_alpha_plays_the_achievable_alpha_and_offers_it(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, previews=False)
    model.set_alpha(0.3)
    assert not model.plan.fits and "achievable α_x" in model.plan.headroom_message()
    assert model.playable.fits and model.playable.x.alpha == pytest.approx(
        model.plan.achievable_alpha[0], rel=1e-8)
    job = model.export_wav(tmp_path / "loud.wav", 1.0)
    jobs.wait_idle()
    assert job.error is None
    rate, audio = wavfile.read(tmp_path / "loud.wav")
    assert rate == 48000 and audio.shape == (48000, 2)
    assert np.max(np.abs(audio)) <= model.actuator.max_drive
    model.use_achievable_alpha()
    assert model.plan.fits
    assert model.request.alpha_x == pytest.approx(model.playable.x.alpha, abs=1e-4)


# -- presets ----------------------------------------------------------------------------------------

def test_presets_round_trip_and_a_bad_one_changes_nothing(studio_on, tmp_path):
    model, _ = model_on(studio_on, tmp_path, previews=False)
    model.set_alpha(0.081, 0.033)
    model.set_level(0.8)
    model.set_frequencies([172.0, 182.0, 202.0, 233.0], [181.0, 188.0, 215.0, 275.0])
    path = model.save_preset(tmp_path / "p.json")
    assert json.loads(path.read_text())["format"] == 1
    other, _ = model_on(studio_on, tmp_path, RIPPLE_TANK_PROFILE, previews=False)
    assert other.actuator.key == "tank"
    assert other.load_preset(path)
    assert other.actuator.key == "small"                    # the preset's actuator
    assert other.request == model.request
    assert other.plan.x.frequencies_hz.tolist() == [172.0, 182.0, 202.0, 233.0]
    assert other.preset_data() == model.preset_data()

    before = other.request
    failures = record(other.failed)
    (tmp_path / "bad.json").write_text('{"format": 1, "alpha_x": -1}')
    assert not other.load_preset(tmp_path / "bad.json")
    data = json.loads(path.read_text())
    (tmp_path / "unknown.json").write_text(json.dumps({**data, "actuator": "no-such"}))
    assert not other.load_preset(tmp_path / "unknown.json")
    tank_preset = resource_path("presets", "waves", "isotropic-tank.json")
    (tmp_path / "mismatch.json").write_text(json.dumps(
        {**json.loads(tank_preset.read_text()), "actuator": "small"}))
    assert not other.load_preset(tmp_path / "mismatch.json")   # 15–30 Hz on a 150–300 Hz arm
    assert [f[0].split(":")[0] for f in failures] == [str(tmp_path / n) for n in
                                                      ("bad.json", "unknown.json", "mismatch.json")]
    assert "alpha_x" in failures[0][0] and "no-such" in failures[1][0]
    assert other.request == before and other.actuator.key == "small"


def test_terms_without_a_default_set_are_searched_in_the_background(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, previews=False)
    assert model.set_terms(6)
    assert model.plan.x.terms == 5                          # still the old plan: searching
    jobs.wait_idle()
    assert model.plan.x.terms == model.plan.y.terms == 6
    assert model.verdict.ok
    # an actuator of a 2 Hz band has no room for 2 × 2 sines 0.375 Hz apart from relations
    narrow = tomllib.loads(resource_path("actuators", "small.toml").read_text())
    narrow["actuator"].update(key="narrow", band_hz=[150.0, 152.0], frequencies_x_hz=[150.5],
                              frequencies_y_hz=[151.5])
    (tmp_path / "actuators" / "narrow.toml").write_text(tomli_w.dumps(narrow))
    assert "narrow" in model.actuator_names()
    assert model.choose_actuator("narrow") and model.set_terms(1)
    assert model.plan.x.frequencies_hz.tolist() == [150.5]
    failures = record(model.failed)
    model.set_terms(2)
    jobs.wait_idle()
    assert len(failures) == 1 and "2 terms" in failures[0][0]
    assert model.plan.x.terms == 1                          # the last plan that could be made


# -- the stream -------------------------------------------------------------------------------------

def test_stream_states_and_live_changes_on_the_simulated_sink(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, previews=False)
    states = record(model.stream_state_changed)
    audio = model.studio.manager.device("audio_out")
    assert model.start_stream()
    assert not model.start_stream()                         # already starting
    jobs.wait_until(lambda: model.stream_state is StreamState.PLAYING, 10)
    assert audio.running
    assert not model.start_characterisation(), "the stream uses the audio output"
    time.sleep(0.8)
    rms_low = float(np.std(audio.recent_samples(24000)[:, 0]))
    model.set_alpha(0.15)                                   # 0.10 → 0.15: ramped into the stream
    start = audio.frames_rendered
    while audio.frames_rendered - start < 36000:
        time.sleep(0.05)
    rms_high = float(np.std(audio.recent_samples(24000)[:, 0]))
    assert rms_high == pytest.approx(1.5 * rms_low, rel=0.05)
    status = model.stream_status()
    assert status.running and status.underflows == 0, status.describe()
    assert model.stop_stream()
    jobs.wait_until(lambda: model.stream_state is StreamState.STOPPED, 10)
    assert not audio.running
    assert [s for (s,) in states] == [StreamState.STARTING, StreamState.PLAYING,
                                      StreamState.STOPPING, StreamState.STOPPED]


def test_stop_while_starting_stops_once_started(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, previews=False)
    states = record(model.stream_state_changed)
    model.toggle_stream()
    model.toggle_stream()                                   # pressed again at once
    jobs.wait_until(lambda: len(states) == 4, 10)
    assert [s for (s,) in states] == [StreamState.STARTING, StreamState.PLAYING,
                                      StreamState.STOPPING, StreamState.STOPPED]
    assert not model.studio.manager.device("audio_out").running


def test_a_stream_that_ends_by_itself_is_reported(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, previews=False)
    model.start_stream()
    jobs.wait_until(lambda: model.stream_state is StreamState.PLAYING, 10)
    failures = record(model.failed)
    model.studio.manager.device("audio_out").stop()        # e.g. another tab's plan ended it
    assert model.stream_status().state is StreamState.STOPPED
    assert len(failures) == 1 and "stopped by itself" in failures[0][0]
    assert model.start_stream()                             # and it can start again
    jobs.wait_until(lambda: model.stream_state is StreamState.PLAYING, 10)
    model.close()
    assert model.stream_state is StreamState.STOPPED


def test_a_stream_on_a_missing_output_fails_with_the_reason(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, previews=False)
    model.studio.manager.disconnect("audio_out")
    failures = record(model.failed)
    model.start_stream()
    jobs.wait_idle()
    assert model.stream_state is StreamState.STOPPED
    assert len(failures) == 1 and "audio_out is not available" in failures[0][0]


def test_previews_follow_the_plan(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path)
    assert model.preview is not None
    shown = record(model.preview_ready)
    model.set_alpha(0.15)
    model.set_alpha(0.12)                                   # while the first one computes
    jobs.wait_idle()
    assert model.preview.x.measured_variance == pytest.approx(0.24 ** 2, rel=0.05)
    assert 1 <= len(shown) <= 2


# -- characterisation -------------------------------------------------------------------------------

def test_characterisation_recovers_the_true_gain_into_a_user_copy(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, RIPPLE_TANK_PROFILE, previews=False)
    states = record(model.characterisation_changed)
    shipped = load_actuator("tank")
    job = model.start_characterisation(start_hz=18.0, stop_hz=22.0, step_hz=2.0, settle_s=0.6)
    assert job is not None and model.characterisation_state is CharacterisationState.RUNNING
    assert not model.start_stream(), "the plan drives the audio output"
    jobs.wait_until(lambda: model.characterisation_state in (CharacterisationState.DONE,
                                                             CharacterisationState.FAILED), 120)
    assert [s for (s,) in states] == [CharacterisationState.RUNNING,
                                      CharacterisationState.ANALYSING, CharacterisationState.DONE]
    target = tmp_path / "actuators" / "tank.toml"
    written = load_actuator(target)
    truth = written.simulation                             # the virtual tank's true response
    for f in (18.0, 20.0, 22.0):
        assert written.gain(f) == pytest.approx(float(truth.gain(f)), rel=0.04)
    assert written.gain_source == "characterised 18–22 Hz"
    # outside the measured band the shipped table stays
    assert written.gain(15.0) == pytest.approx(float(shipped.gain(15.0)), rel=1e-12)
    assert model.actuator.path == target and model.actuator.gain(20.0) == written.gain(20.0)
    assert "tank" in model.actuator_names()
    # the frames are kept in a session like every acquisition
    session = open_session(model.characterisation_session)
    assert session.complete and session.frames_written == 3
    from devices.acquisition import sessions_root
    assert session.path.parent == sessions_root(tmp_path / "sessions")   # (the tests' own folder)
    assert session.path.name.startswith("characterisation-")
    assert [r["metadata"]["frequency_hz"] for r in session.frame_records] == [18.0, 20.0, 22.0]


def test_characterisation_without_the_spot_camera_says_why(studio_on, tmp_path):
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=160, height=120)                     # the FIRS rig's camera
    path = tmp_path / "small-rig.toml"
    path.write_text(tomli_w.dumps(data))
    model, jobs = model_on(studio_on, tmp_path, path, previews=False)
    failures = record(model.failed)
    model.start_characterisation(start_hz=150.0, stop_hz=150.0, settle_s=0.0)
    jobs.wait_until(lambda: model.characterisation_state is CharacterisationState.FAILED, 60)
    assert len(failures) == 1 and "camera geometry" in failures[0][0]
    assert "ripple-tank.toml" in failures[0][0]
    assert not (tmp_path / "actuators" / "small.toml").exists()


def test_characterisation_can_be_cancelled(studio_on, tmp_path):
    model, jobs = model_on(studio_on, tmp_path, RIPPLE_TANK_PROFILE, previews=False)
    model.start_characterisation(start_hz=15.0, stop_hz=30.0, settle_s=0.8)
    jobs.wait_until(lambda: open_session(model.characterisation_session).frames_written >= 1,
                    60)
    model.cancel_characterisation()
    assert model.characterisation_state is CharacterisationState.CANCELLING
    jobs.wait_until(lambda: model.characterisation_state is CharacterisationState.CANCELLED, 60)
    assert not (tmp_path / "actuators" / "tank.toml").exists()
    assert not model.studio.manager.device("audio_out").running


def test_a_set_the_actuator_cannot_play_is_refused_and_the_request_stays(studio_on, tmp_path):
    model, _ = model_on(studio_on, tmp_path, previews=False)
    before, plan = model.request, model.plan
    shown = record(model.request_changed)
    failures = record(model.failed)
    assert not model.set_frequencies([20.0, 25.0], [22.0, 27.0])    # below the 150 Hz table
    assert model.request == before and model.plan is plan
    assert shown == [(before,)]                # the views are told to show the old request
    assert len(failures) == 1 and "outside the gain table" in failures[0][0]


def test_channel_arrays_put_x_left_y_right_and_silence_elsewhere():
    from devices.workflows.waves import channel_arrays

    plan = plan_synthesis(0.1, 0.05, actuator=load_actuator("small"))
    freqs, amps, phases = plan.channel_arrays()
    for channels in (1, 2, 4):
        f, a, p = channel_arrays(plan, channels)
        assert f.shape == a.shape == p.shape == (channels, freqs.shape[1])
        np.testing.assert_array_equal(f[:2], freqs[:channels])
        np.testing.assert_array_equal(a[:2], amps[:channels])
        assert not np.any(a[2:])
