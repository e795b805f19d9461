"""The wave-synthesis workflow (seed ch. 5, appendix A), Qt-free.

`WaveWorkflow` holds what the Wave-synthesis tab shows and decides what each user action does:

- the actuator profile (by default the one the profile's ``[audio_out]`` names, e.g.
  ``actuator = "tank"``; the user may choose another) and the request — Ward α per axis (the
  canonical form; σ = 2α and ρ = σ/√(2n) are accepted and shown too), terms per axis, level
  and optional custom frequencies;
- the synthesis plan (`processing.waves.synthesis.plan_synthesis`) with the checker's verdict,
  and the plan that is played: the requested one, or scaled down to full scale when it does not
  fit (`playable_plan`) — the output never clips;
- the audio stream (`StreamState`) on the profile's audio output (the simulated sink on the
  virtual rig) or on a sound card sounddevice reports; every change ramps through the engine;
- WAV export, presets, the previews, and the actuator characterisation (`CharacterisationState`):
  the plan ``actuator-characterisation`` recorded into a session like every acquisition, then
  G(f) from its frames merged into a user copy of the actuator profile.

Long work (starting and stopping the stream, frequency searches, previews, export, the plan,
the analysis) runs through the model's `Jobs`; callbacks and signals arrive on the caller's
thread.
"""
from __future__ import annotations

import enum
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from devices.acquisition import AcquisitionError, start_session
from devices.audio.engine import MultisineEngine, render_offline
from devices.errors import DeviceError
from devices.profile import DeviceProfile
from devices.workflows.events import Signal
from devices.workflows.jobs import Job, Jobs
from devices.workflows.plan_run import PlanRun, submit_plan_run
from devices.workflows.studio import StudioState
from processing.waves.actuators import (ActuatorProfile, ActuatorProfileError, actuator_names,
                                        load_actuator, save_actuator)
from processing.waves.physics import alpha_from_sigma, rho_from_sigma, sigma_from_alpha, \
    sigma_from_rho
from processing.waves.presets import MAX_TERMS, PresetError, check_preset, read_preset, \
    write_preset
from processing.waves.synthesis import SynthesisPlan, frequency_verdict, plan_synthesis

DEFAULT_ACTUATOR = "small"
ALPHA_MAX = 0.3                 # the largest Ward α the tab offers
BLOCKSIZE = 256                 # frames per render call of the stream
SAMPLERATE = 48000              # of a sound card stream and of WAV exports
ENGINE_TERMS = 16               # sine terms per channel the stream's engine is sized for
PROFILE_OUTPUT = "profile"      # output choice: the profile's audio_out device
SEED = 1                        # start phases of every plan


class StreamState(enum.Enum):
    STOPPED = "stopped"
    STARTING = "starting"
    PLAYING = "playing"
    STOPPING = "stopping"


class CharacterisationState(enum.Enum):
    IDLE = "idle"
    RUNNING = "running"          # the plan steps the tone and captures the spot
    CANCELLING = "cancelling"
    ANALYSING = "analysing"      # G(f) from the session's frames, merged and written
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


#: Characterisation states in which a new one may start.
CHARACTERISATION_FINISHED = {CharacterisationState.IDLE, CharacterisationState.DONE,
                             CharacterisationState.FAILED, CharacterisationState.CANCELLED}


class RequestUnit(enum.Enum):
    """How the user states the roughness per axis (the model keeps α)."""

    ALPHA = "alpha"              # Ward α
    SIGMA = "sigma"              # reflection-angle spread σ = 2α (rad)
    RHO = "rho"                  # roughness of each of the n terms ρ = σ/√(2n)

    @property
    def symbol(self) -> str:
        return {"alpha": "α", "sigma": "σ", "rho": "ρ"}[self.value]


def alpha_from_request(unit: RequestUnit, value: float, terms: int) -> float:
    """Ward α of ``value`` given as ``unit`` for an axis of ``terms`` sines (§5.3.3, Eq. A.14)."""
    if unit is RequestUnit.ALPHA:
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"alpha must be a finite number >= 0, got {value!r}")
        return value
    if unit is RequestUnit.SIGMA:
        return alpha_from_sigma(value)
    return alpha_from_sigma(sigma_from_rho(value, terms))


def request_from_alpha(unit: RequestUnit, alpha: float, terms: int) -> float:
    """``alpha`` expressed as ``unit`` for an axis of ``terms`` sines."""
    if unit is RequestUnit.ALPHA:
        return float(alpha)
    sigma = sigma_from_alpha(alpha)
    return sigma if unit is RequestUnit.SIGMA else rho_from_sigma(sigma, terms)


@dataclass(frozen=True)
class WaveRequest:
    """What the user asks for: α per axis, terms, level and optional custom frequencies."""

    alpha_x: float = 0.10
    alpha_y: float = 0.05
    terms: int = 5
    level: float = 1.0
    frequencies_x_hz: tuple[float, ...] | None = None
    frequencies_y_hz: tuple[float, ...] | None = None

    @property
    def custom(self) -> bool:
        return self.frequencies_x_hz is not None and self.frequencies_y_hz is not None

    @property
    def terms_per_axis(self) -> tuple[int, int]:
        """Sines per axis: those of the custom sets, else ``terms`` on both."""
        if self.custom:
            return len(self.frequencies_x_hz), len(self.frequencies_y_hz)
        return self.terms, self.terms

    def in_unit(self, unit: RequestUnit) -> tuple[float, float]:
        nx, ny = self.terms_per_axis
        return (request_from_alpha(unit, self.alpha_x, nx),
                request_from_alpha(unit, self.alpha_y, ny))

    def maximum_in_unit(self, unit: RequestUnit) -> tuple[float, float]:
        """The largest value per axis the tab offers (α ≤ `ALPHA_MAX`), in ``unit``."""
        nx, ny = self.terms_per_axis
        return (request_from_alpha(unit, ALPHA_MAX, nx), request_from_alpha(unit, ALPHA_MAX, ny))


def playable_plan(plan: SynthesisPlan, actuator: ActuatorProfile) -> SynthesisPlan:
    """The plan to play: ``plan`` if it fits full scale, else the same frequencies and phases
    at the achievable α (scaled down, never clipped)."""
    if plan.fits:
        return plan
    ax, ay = plan.achievable_alpha
    # a hair below the achievable α, so rounding cannot put the peak bound above full scale
    return plan_synthesis(ax * (1 - 1e-9), ay * (1 - 1e-9), actuator=actuator,
                          frequencies_x_hz=plan.x.frequencies_hz,
                          frequencies_y_hz=plan.y.frequencies_hz, level=plan.level,
                          phases_x_rad=plan.x.phases_rad, phases_y_rad=plan.y.phases_rad)


def channel_arrays(plan: SynthesisPlan, channels: int):
    """The plan's (frequencies, amplitudes, phases) for an output of ``channels`` channels:
    x on the left (0), y on the right (1), further channels silent; a mono output plays x."""
    arrays = []
    for values in plan.channel_arrays():
        out = np.zeros((channels, values.shape[1]))
        out[:min(channels, 2)] = values[:channels]
        arrays.append(out)
    return tuple(arrays)


def profile_actuator(profile: DeviceProfile) -> str | None:
    """The actuator the profile's ``[audio_out]`` names (``actuator = "tank"``), or ``None``.

    A relative .toml path is taken relative to the profile file, like its ``rig``.

    Raises
    ------
    ActuatorProfileError
        The setting is not a non-empty string.
    """
    config = profile.roles.get("audio_out")
    value = None if config is None else config.settings.get("actuator")
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise ActuatorProfileError(f"{profile.source}: [audio_out].actuator must be an "
                                   f"actuator profile name or .toml file, got {value!r}")
    path = Path(value)
    looks_like_path = value.endswith(".toml") or "/" in value
    source = Path(profile.source)
    if looks_like_path and not path.is_absolute() and source.is_file():
        return str(source.resolve().parent / path)
    return value


@dataclass(frozen=True)
class StreamStatus:
    """What the stream label shows."""

    state: StreamState
    running: bool | None = None          # None: no device yet
    underflows: int | None = None

    def describe(self) -> str:
        if self.running is None:
            return self.state.value
        running = "running" if self.running else "not running"
        return f"{self.state.value} ({running}), underflows: {self.underflows}"


class WaveWorkflow:
    """The Wave-synthesis tab's model (see the module docstring).

    Signals: ``request_changed(request)``, ``plan_changed(plan)`` (also ``verdict`` and
    ``playable`` are new), ``preview_ready(preview)``, ``actuator_changed(actuator)``,
    ``outputs_changed(outputs, message)``, ``stream_state_changed(state)``,
    ``characterisation_changed(state)``, ``characterisation_progress(fraction, text)``,
    ``gain_table_written(path)``, ``exported(path)``,
    ``message(text, is_error)`` (one line for a status label) and ``failed(text)`` (every
    error, once, for the notification panel; those found while the model was built are in
    ``startup_problems``).

    Parameters
    ----------
    studio, jobs
        The studio's shared state (its device manager) and the background-work port.
    actuator_dir
        The user's actuator folder: searched before the shipped profiles, and where the
        characterisation writes its user copy of a profile.
    sessions_root
        Where characterisation sessions go (default: the user's sessions folder).
    previews
        Compute the previews after every change of the plan (off for headless use).
    """

    def __init__(self, studio: StudioState, jobs: Jobs, *, actuator_dir: str | Path | None = None,
                 sessions_root: str | Path | None = None, previews: bool = True):
        self.studio, self.jobs = studio, jobs
        self.actuator_dir = Path(actuator_dir) if actuator_dir is not None else None
        self.sessions_root = sessions_root
        self.previews = previews
        self.request_changed = Signal("waves.request_changed")
        self.plan_changed = Signal("waves.plan_changed")
        self.preview_ready = Signal("waves.preview_ready")
        self.actuator_changed = Signal("waves.actuator_changed")
        self.outputs_changed = Signal("waves.outputs_changed")
        self.stream_state_changed = Signal("waves.stream_state_changed")
        self.characterisation_changed = Signal("waves.characterisation_changed")
        self.characterisation_progress = Signal("waves.characterisation_progress")
        self.gain_table_written = Signal("waves.gain_table_written")
        self.exported = Signal("waves.exported")
        self.message = Signal("waves.message")
        self.failed = Signal("waves.failed")

        self.request = WaveRequest()
        self.request_unit = RequestUnit.ALPHA
        self.plan: SynthesisPlan | None = None        # the requested plan
        self.playable: SynthesisPlan | None = None    # what the stream plays
        self.verdict = None                           # the checker's verdict on the plan
        self.preview = None
        self.stream_state = StreamState.STOPPED
        self.characterisation_state = CharacterisationState.IDLE
        self.characterisation_session: Path | None = None
        self.output: str | int = PROFILE_OUTPUT
        self.outputs: list[tuple[str | int, str]] = [(PROFILE_OUTPUT, self.profile_output_label())]
        self.outputs_message: str | None = None
        self._device: Any = None
        self._engine: MultisineEngine | None = None
        self._stop_when_started = False
        self._defaults: dict[tuple, tuple[list[float], list[float]]] = {}
        self._searching: set[tuple] = set()
        self._preview_job: Job | None = None
        self._preview_again = False
        self._characterisation_job: Job | None = None
        self._run: PlanRun | None = None
        #: errors found while the model was built, before a view could connect to ``failed``
        self.startup_problems: list[str] = []
        self._built = False
        self.actuator = self._initial_actuator()
        self._replan()
        self._built = True

    # -- signals helpers ---------------------------------------------------------------------
    def _say(self, text: str, error: bool = False) -> None:
        self.message.emit(text, error)

    def _fail(self, text: str) -> None:
        if not self._built:
            self.startup_problems.append(text)
        self.message.emit(text, True)
        self.failed.emit(text)

    def _set_stream_state(self, state: StreamState) -> None:
        if state is not self.stream_state:
            self.stream_state = state
            self.stream_state_changed.emit(state)

    def _set_characterisation_state(self, state: CharacterisationState) -> None:
        if state is not self.characterisation_state:
            self.characterisation_state = state
            self.characterisation_changed.emit(state)

    # -- actuator ------------------------------------------------------------------------------
    @property
    def search_dirs(self) -> tuple[Path, ...]:
        return (self.actuator_dir,) if self.actuator_dir is not None else ()

    def actuator_names(self) -> list[str]:
        """Keys of the shipped and the user's actuator profiles."""
        return actuator_names(self.search_dirs)

    def _initial_actuator(self) -> ActuatorProfile:
        """The profile's actuator, else `DEFAULT_ACTUATOR` (a bad setting is reported)."""
        try:
            named = profile_actuator(self.studio.manager.profile)
            if named is not None:
                return load_actuator(named, search_dirs=self.search_dirs)
        except ActuatorProfileError as exc:
            self._fail(f"{exc} — using the {DEFAULT_ACTUATOR!r} actuator")
        return load_actuator(DEFAULT_ACTUATOR, search_dirs=self.search_dirs)

    def choose_actuator(self, name_or_path: str | Path) -> bool:
        """Use another actuator profile (a key or a .toml file); custom frequencies are dropped.

        Returns False (and reports why) when the profile cannot be loaded; the current one
        stays.
        """
        try:
            actuator = load_actuator(name_or_path, search_dirs=self.search_dirs)
        except ActuatorProfileError as exc:
            self._fail(str(exc))
            return False
        return self._use_actuator(actuator, replace(self.request, frequencies_x_hz=None,
                                                    frequencies_y_hz=None))

    def _use_actuator(self, actuator: ActuatorProfile, request: WaveRequest) -> bool:
        previous, self.actuator = self.actuator, actuator
        if not self._set_request(request):
            self.actuator = previous
            return False
        self.actuator_changed.emit(actuator)
        return True

    # -- the request ---------------------------------------------------------------------------
    def request_in(self, unit: RequestUnit | None = None) -> tuple[float, float]:
        """The requested roughness per axis as ``unit`` (default: the chosen request unit)."""
        return self.request.in_unit(unit or self.request_unit)

    def set_request_unit(self, unit: RequestUnit | str) -> None:
        """Show and take the request as α, σ or ρ (the request itself does not change)."""
        self.request_unit = RequestUnit(unit)
        self.request_changed.emit(self.request)

    def set_request(self, x: float | None = None, y: float | None = None, *,
                    unit: RequestUnit | str | None = None) -> bool:
        """Ask for ``x``, ``y`` (either may be ``None``: unchanged) in ``unit`` (default: the
        chosen one), converted to α with the axis' term count. False on a bad value."""
        unit = RequestUnit(unit) if unit is not None else self.request_unit
        nx, ny = self.request.terms_per_axis
        try:
            ax = self.request.alpha_x if x is None else alpha_from_request(unit, x, nx)
            ay = self.request.alpha_y if y is None else alpha_from_request(unit, y, ny)
        except ValueError as exc:
            self._fail(f"{unit.symbol}: {exc}")
            return False
        return self._set_request(replace(self.request, alpha_x=ax, alpha_y=ay))

    def set_alpha(self, alpha_x: float | None = None, alpha_y: float | None = None) -> bool:
        return self.set_request(alpha_x, alpha_y, unit=RequestUnit.ALPHA)

    def set_terms(self, terms: int) -> bool:
        """Sines per axis (1 … `MAX_TERMS`); that count's default sets replace custom ones."""
        if isinstance(terms, bool) or not isinstance(terms, (int, float)) \
                or int(terms) != terms or not 1 <= terms <= MAX_TERMS:
            self._fail(f"terms must be an integer 1 … {MAX_TERMS}, got {terms!r}")
            return False
        return self._set_request(replace(self.request, terms=int(terms), frequencies_x_hz=None,
                                         frequencies_y_hz=None))

    def set_level(self, level: float) -> bool:
        """Output level, a fraction of full scale (0 … 1)."""
        if isinstance(level, bool) or not (isinstance(level, (int, float)) and 0 <= level <= 1):
            self._fail(f"level must be within 0 … 1, got {level!r}")
            return False
        return self._set_request(replace(self.request, level=float(level)))

    def set_frequencies(self, frequencies_x_hz: Sequence[float],
                        frequencies_y_hz: Sequence[float]) -> bool:
        """Use a custom frequency set per axis (positive, at most `MAX_TERMS` each)."""
        sets = []
        for name, values in (("x", frequencies_x_hz), ("y", frequencies_y_hz)):
            values = [float(v) for v in values]
            if not values or len(values) > MAX_TERMS or not all(
                    math.isfinite(v) and v > 0 for v in values):
                self._fail(f"frequencies {name}: give 1 … {MAX_TERMS} positive frequencies, "
                           f"got {values!r}")
                return False
            sets.append(tuple(values))
        return self._set_request(replace(self.request, frequencies_x_hz=sets[0],
                                         frequencies_y_hz=sets[1]))

    def use_default_frequencies(self) -> None:
        """Back to the actuator's default (or a searched) set for the term count."""
        self._set_request(replace(self.request, frequencies_x_hz=None, frequencies_y_hz=None))

    def use_achievable_alpha(self) -> None:
        """Ask for the α that fits full scale (rounded down to 1e-4, as the fields show)."""
        if self.plan is None or self.plan.fits:
            return
        ax, ay = self.plan.achievable_alpha
        self.set_alpha(math.floor(ax * 1e4) / 1e4, math.floor(ay * 1e4) / 1e4)

    def _set_request(self, request: WaveRequest) -> bool:
        """Make ``request`` the current one if it can be planned (or once its frequency search
        ends); a request that cannot be planned is refused and the views shown the old one."""
        frequencies = self._frequencies(request)
        planned = None
        if frequencies is not None:
            try:
                planned = self._plan(request, frequencies)
            except ValueError as exc:
                self._fail(f"cannot plan the synthesis: {exc}")
                self.request_changed.emit(self.request)
                return False
        self.request = request
        self.request_changed.emit(request)
        if planned is not None:
            self._take_plan(*planned)
        return True

    # -- the plan ------------------------------------------------------------------------------
    def _defaults_key(self, terms: int) -> tuple:
        a = self.actuator
        return (a.key, a.band_hz, a.averaging_time_s, a.default_x_hz, a.default_y_hz, terms)

    def _frequencies(self, request: WaveRequest) -> tuple[list[float], list[float]] | None:
        """The sets to plan with; ``None`` while a search for them runs (then it replans)."""
        if request.custom:
            return list(request.frequencies_x_hz), list(request.frequencies_y_hz)
        a = self.actuator
        if request.terms == len(a.default_x_hz) == len(a.default_y_hz):
            return list(a.default_x_hz), list(a.default_y_hz)
        key = self._defaults_key(request.terms)
        if key in self._defaults:
            return self._defaults[key]
        if key not in self._searching:
            self._search_frequencies(key, request.terms)
        return None

    def _search_frequencies(self, key: tuple, terms: int) -> None:
        from processing.waves.synthesis import default_frequencies

        actuator = self.actuator
        self._searching.add(key)
        self._say(f"searching a frequency set of {terms} terms per axis for {actuator.key} …")

        def found(sets) -> None:
            self._searching.discard(key)
            self._defaults[key] = sets
            self._replan()

        def failed(exc: BaseException) -> None:
            self._searching.discard(key)
            wanted = not self.request.custom and self._defaults_key(self.request.terms) == key
            if wanted:                      # a search the user has moved on from says nothing
                self._fail(f"no default frequencies for {terms} terms: {exc}")

        self.jobs.submit(lambda: default_frequencies(actuator, terms),
                         name="Search a frequency set", on_done=found, on_error=failed,
                         report_errors=False)

    def _plan(self, request: WaveRequest, frequencies) -> tuple[SynthesisPlan, SynthesisPlan]:
        """(requested plan, playable plan); `ValueError` when it cannot be planned."""
        plan = plan_synthesis(request.alpha_x, request.alpha_y, actuator=self.actuator,
                              terms=request.terms, frequencies_x_hz=frequencies[0],
                              frequencies_y_hz=frequencies[1], level=request.level, seed=SEED)
        return plan, playable_plan(plan, self.actuator)

    def _replan(self) -> None:
        """Plan the current request again (its frequency search ended)."""
        frequencies = self._frequencies(self.request)
        if frequencies is None:
            return
        try:
            planned = self._plan(self.request, frequencies)
        except ValueError as exc:
            self._fail(f"cannot plan the synthesis: {exc}")
            return
        self._take_plan(*planned)

    def _take_plan(self, plan: SynthesisPlan, playable: SynthesisPlan) -> None:
        self.plan, self.playable = plan, playable
        self.verdict = frequency_verdict(plan, self.actuator)
        self.plan_changed.emit(plan)
        self._apply_to_stream()
        if self.previews:
            self._start_preview()

    @property
    def warnings(self) -> list[str]:
        """The plan's warnings other than the headroom verdict (shown apart)."""
        return [w for w in (self.plan.warnings if self.plan else ()) if not w.startswith("α_")]

    # -- previews ------------------------------------------------------------------------------
    def _start_preview(self) -> None:
        if self._preview_job is not None and self._preview_job.running:
            self._preview_again = True           # one more, with the newest plan, afterwards
            return
        from processing.waves.preview import compute_preview

        plan, actuator = self.playable, self.actuator
        self._preview_again = False

        def shown(preview) -> None:
            self._preview_job = None
            self.preview = preview
            self.preview_ready.emit(preview)
            if self._preview_again:
                self._start_preview()

        def failed(exc: BaseException) -> None:
            self._preview_job = None
            self._fail(f"the preview failed: {exc}")

        self._preview_job = self.jobs.submit(
            lambda: compute_preview(plan, checker_pitch_mm=actuator.checker_pitch_mm,
                                    checker_distance_mm=actuator.checker_distance_mm),
            name="Wave preview", on_done=shown, on_error=failed, report_errors=False)

    # -- outputs -------------------------------------------------------------------------------
    def profile_output_label(self) -> str:
        config = self.studio.manager.profile.roles.get("audio_out")
        if config is None:
            return "Profile's audio output (none configured)"
        if config.plugin == "sim-audio":
            return "Simulated sink (virtual ripple tank)"
        return f"Profile's audio output ({config.plugin} {config.url})"

    def find_outputs(self) -> None:
        """List the sound cards sounddevice reports (in the background)."""
        from devices.audio.sounddevice_out import list_output_devices

        def found(result) -> None:
            cards, reason = result
            self.outputs = [(PROFILE_OUTPUT, self.profile_output_label())] + [
                (index, f"Sound card #{index}: {name}") for index, name in cards]
            self.outputs_message = (f"{reason} — use the simulated sink or WAV export."
                                    if reason else f"{len(cards)} sound card output(s) found.")
            self.outputs_changed.emit(self.outputs, self.outputs_message)

        self.jobs.submit(list_output_devices, name="List audio outputs", on_done=found,
                         on_error=lambda exc: self._fail(f"listing audio outputs failed: {exc}"),
                         report_errors=False)

    def choose_output(self, choice: str | int) -> bool:
        """Play on the profile's output (`PROFILE_OUTPUT`) or a listed sound card (its index)."""
        if choice not in [key for key, _ in self.outputs]:
            self._fail(f"no audio output {choice!r}; choose one of the listed outputs")
            return False
        self.output = choice
        return True

    def _open_output(self, choice: str | int):
        """The device to play on (a job: it may connect a sound card)."""
        if choice == PROFILE_OUTPUT:
            return self.studio.manager.device("audio_out")
        from devices.audio.sounddevice_out import SoundDeviceAudioOut

        device = SoundDeviceAudioOut(str(choice), samplerate=SAMPLERATE, channels=2)
        device.connect()
        return device

    def _own_device(self, device) -> bool:
        """Whether ``device`` was opened for the stream (a sound card), not the profile's."""
        manager = self.studio.manager
        return not (manager.available("audio_out") and device is manager.device("audio_out"))

    # -- the stream ----------------------------------------------------------------------------
    def toggle_stream(self) -> None:
        if self.stream_state in (StreamState.PLAYING, StreamState.STARTING):
            self.stop_stream()
        elif self.stream_state is StreamState.STOPPED:
            self.start_stream()

    def start_stream(self) -> bool:
        """Play the playable plan (fading in); False when it cannot start now."""
        if self.stream_state is not StreamState.STOPPED:
            return False
        if self.characterisation_state not in CHARACTERISATION_FINISHED:
            self._fail("the characterisation is using the audio output: wait for it to end")
            return False
        if self.playable is None:
            self._fail("nothing to play yet: the synthesis is not planned")
            return False
        plan, choice = self.playable, self.output
        self._stop_when_started = False

        def start():
            device = self._open_output(choice)
            try:
                engine = MultisineEngine(device.samplerate, channels=device.channels,
                                         max_terms=max(plan.x.terms, plan.y.terms, ENGINE_TERMS))
                engine.reset(*channel_arrays(plan, device.channels))
                engine.fade_in()
                device.start(engine, BLOCKSIZE)
            except BaseException:
                if self._own_device(device):
                    device.close()
                raise
            return device, engine

        def started(result) -> None:
            self._device, self._engine = result
            self._set_stream_state(StreamState.PLAYING)
            self._say(f"playing on {self._output_label(choice)}")
            self._apply_to_stream()              # the plan may have changed meanwhile
            if self._stop_when_started:
                self.stop_stream()

        def failed(exc: BaseException) -> None:
            self._set_stream_state(StreamState.STOPPED)
            self._fail(f"the audio stream did not start: {exc}")

        self._set_stream_state(StreamState.STARTING)
        self.jobs.submit(start, name="Start wave audio", on_done=started, on_error=failed,
                         report_errors=False)
        return True

    def _output_label(self, choice) -> str:
        return dict(self.outputs).get(choice, str(choice))

    def stop_stream(self) -> bool:
        """Fade out and stop (a stream still starting stops once it has started)."""
        if self.stream_state is StreamState.STARTING:
            self._stop_when_started = True
            return True
        if self.stream_state is not StreamState.PLAYING:
            return False
        device, engine, own = self._device, self._engine, self._own_device(self._device)

        def stop() -> None:
            engine.fade_out()
            deadline = time.monotonic() + engine.fade_s * 3 + 0.5
            while engine.playing and device.running and time.monotonic() < deadline:
                time.sleep(0.01)             # a worker: wait for the fade to be rendered
            device.stop()
            if own:
                device.close()

        def stopped(_result=None) -> None:
            self._device, self._engine = None, None
            self._set_stream_state(StreamState.STOPPED)

        def failed(exc: BaseException) -> None:
            stopped()
            self._fail(f"stopping the audio stream failed: {exc}")

        self._set_stream_state(StreamState.STOPPING)
        self.jobs.submit(stop, name="Stop wave audio", on_done=stopped, on_error=failed,
                         report_errors=False)
        return True

    def stream_status(self) -> StreamStatus:
        """The stream's state, running flag and underflows, for a display timer to pull.

        A stream whose device stopped by itself (its render failed, another plan stopped the
        output) is noticed here: the state becomes STOPPED and the reason is reported.
        """
        device = self._device
        if device is None:
            return StreamStatus(self.stream_state)
        running, underflows = bool(device.running), int(device.underflows)
        if self.stream_state is StreamState.PLAYING and not running:
            error = getattr(device, "error", None)
            own = self._own_device(device)
            self._device, self._engine = None, None
            if own:
                self.jobs.submit(device.close, name="Close audio output", report_errors=False)
            self._set_stream_state(StreamState.STOPPED)
            self._fail("the audio output stopped by itself"
                       + (f": {error}" if error is not None else
                          " (another plan may have used it)"))
        return StreamStatus(self.stream_state, running, underflows)

    def _apply_to_stream(self) -> None:
        """Ramp the playing stream to the playable plan."""
        engine = self._engine
        if engine is None or self.stream_state is not StreamState.PLAYING or self.playable is None:
            return
        plan = self.playable
        if max(plan.x.terms, plan.y.terms) > engine.max_terms:
            self._fail(f"the stream plays at most {engine.max_terms} terms per axis: stop and "
                       "start it again for more")
            return
        freqs, amps, _ = channel_arrays(plan, engine.channels)
        engine.set_terms(freqs, amps)

    # -- WAV export ----------------------------------------------------------------------------
    def export_wav(self, path: str | Path, seconds: float, samplerate: int = SAMPLERATE
                   ) -> Job | None:
        """Render ``seconds`` of the playable plan to ``path`` (atomically, in the background)."""
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
            self._fail(f"export: seconds must be > 0, got {seconds!r}")
            return None
        if self.playable is None:
            self._fail("export: the synthesis is not planned yet")
            return None
        plan, target = self.playable, Path(path)

        def render() -> Path:
            from scipy.io import wavfile

            from processing.io.atomic import atomic_path

            engine = MultisineEngine(samplerate, max_terms=max(plan.x.terms, plan.y.terms))
            engine.reset(*plan.channel_arrays())
            engine.fade_in()
            audio = render_offline(engine, int(round(seconds * samplerate)), blocksize=BLOCKSIZE)
            with atomic_path(target) as temporary:
                wavfile.write(temporary, samplerate, audio)
            return target

        def written(result: Path) -> None:
            self._say(f"wrote {result}")
            self.exported.emit(result)

        return self.jobs.submit(render, name=f"Export {target.name}", on_done=written,
                                on_error=lambda exc: self._fail(f"export failed: {exc}"),
                                report_errors=False)

    # -- presets -------------------------------------------------------------------------------
    def preset_data(self) -> dict[str, Any]:
        """The request as a preset (with the plan's frequencies, so it plays the same set)."""
        request, plan = self.request, self.plan
        data: dict[str, Any] = {"alpha_x": request.alpha_x, "alpha_y": request.alpha_y,
                                "terms": request.terms, "level": request.level,
                                "actuator": self.actuator.key}
        if plan is not None:
            data["frequencies_x_hz"] = [float(v) for v in plan.x.frequencies_hz]
            data["frequencies_y_hz"] = [float(v) for v in plan.y.frequencies_hz]
        return data

    def save_preset(self, path: str | Path) -> Path | None:
        """Write the request as a preset file (atomically); ``None`` (reported) on failure."""
        try:
            written = write_preset(path, self.preset_data())
        except (PresetError, OSError) as exc:
            self._fail(f"{path}: the preset was not saved ({exc})" if isinstance(exc, OSError)
                       else str(exc))
            return None
        self._say(f"preset saved to {written}")
        return written

    def load_preset(self, path: str | Path) -> bool:
        """Load a preset file; a bad one is refused (reported) and nothing changes."""
        try:
            data = read_preset(path)
        except PresetError as exc:
            self._fail(str(exc))
            return False
        return self.apply_preset(data, source=str(path))

    def apply_preset(self, data: dict[str, Any], *, source: str = "preset") -> bool:
        """Take a preset mapping (as `preset_data` gives); refused whole if any part is bad."""
        try:
            check_preset({**data, "format": data.get("format", 1)}, source)
            actuator = self.actuator
            if data.get("actuator") and data["actuator"] != actuator.key:
                actuator = load_actuator(data["actuator"], search_dirs=self.search_dirs)
            fx, fy = data.get("frequencies_x_hz"), data.get("frequencies_y_hz")
            custom = bool(fx) and bool(fy)
            request = WaveRequest(float(data["alpha_x"]), float(data["alpha_y"]),
                                  int(data["terms"]), min(float(data["level"]), 1.0),
                                  tuple(map(float, fx)) if custom else None,
                                  tuple(map(float, fy)) if custom else None)
            if custom:        # refuse a set the actuator cannot play before changing anything
                plan_synthesis(request.alpha_x, request.alpha_y, actuator=actuator,
                               frequencies_x_hz=fx, frequencies_y_hz=fy, level=request.level)
        except PresetError as exc:
            self._fail(str(exc))
            return False
        except ActuatorProfileError as exc:
            self._fail(f"{source}: field actuator: {exc}")
            return False
        except ValueError as exc:
            self._fail(f"{source}: the preset does not fit actuator {actuator.key!r}: {exc}")
            return False
        if actuator is not self.actuator:
            return self._use_actuator(actuator, request)
        return self._set_request(request)

    # -- characterisation ----------------------------------------------------------------------
    def characterisation_target(self) -> Path | None:
        """Where G(f) goes by default: the user's copy of the current actuator profile."""
        if self.actuator_dir is None:
            return None
        return self.actuator_dir / f"{self.actuator.key}.toml"

    def start_characterisation(self, *, start_hz: float | None = None,
                               stop_hz: float | None = None, channel: int = 0,
                               step_hz: float = 1.0, settle_s: float = 0.8,
                               output: str | Path | None = None) -> Job | None:
        """Record the actuator-characterisation plan into a new session, then write G(f).

        The gain measured at each frequency replaces the actuator's table over the measured
        band (`processing.waves.characterisation.merge_gain_table`); the result goes to
        ``output`` (default `characterisation_target`: a user copy that shadows the shipped
        profile of that key) and becomes the current actuator. Returns the plan's job.
        """
        if self.characterisation_state not in CHARACTERISATION_FINISHED:
            return self._characterisation_job
        if self.stream_state is not StreamState.STOPPED:
            self._fail("stop the wave stream before characterising: the plan drives the "
                       "audio output itself")
            return None
        target = Path(output) if output is not None else self.characterisation_target()
        if target is None:
            self._fail("characterisation: no folder for the user's actuator profiles; give "
                       "the output file")
            return None
        manager = self.studio.manager
        missing = [r for r in ("camera", "audio_out") if not manager.available(r)]
        if missing:
            roles = " and the ".join(role.replace("_", " ") for role in missing)
            self._fail(f"characterisation needs the {roles} connected (run it on "
                       "resources/profiles/ripple-tank.toml on the virtual rig)")
            return None
        low, high = self.actuator.band_hz
        spec = {"name": "actuator-characterisation",
                "params": {"start_hz": float(low if start_hz is None else start_hz),
                           "stop_hz": float(high if stop_hz is None else stop_hz),
                           "step_hz": float(step_hz), "channel": int(channel),
                           "settle_s": float(settle_s)}}
        try:
            acquisition = start_session(spec, self.studio.session_profile(),
                                        kind="characterisation", root=self.sessions_root,
                                        plan_extra={"actuator": self.actuator.key})
        except AcquisitionError as exc:
            self._fail(f"characterisation: {exc}")
            return None
        try:
            run = PlanRun(manager, acquisition)
        except DeviceError as exc:
            acquisition.close()
            self._fail(f"characterisation: {exc}")
            return None
        actuator = self.actuator
        self._run, self.characterisation_session = run, acquisition.path

        def recorded(outcome) -> None:
            self._run = None
            if not outcome.completed:
                cancelled()
                return
            self._analyse(acquisition.path, actuator, target)

        def cancelled() -> None:
            self._run = None
            self._set_characterisation_state(CharacterisationState.CANCELLED)
            self._say(f"characterisation cancelled (frames so far in {acquisition.path})")

        def failed(exc: BaseException) -> None:
            self._run = None
            self._set_characterisation_state(CharacterisationState.FAILED)
            self._fail(f"characterisation failed: {exc}")

        self._set_characterisation_state(CharacterisationState.RUNNING)
        self._say(f"characterising {actuator.key} {spec['params']['start_hz']:g}–"
                  f"{spec['params']['stop_hz']:g} Hz into {acquisition.path}")
        self._characterisation_job = submit_plan_run(
            self.jobs, self.studio, run, "Actuator characterisation", on_done=recorded,
            on_error=failed, on_cancelled=cancelled,
            on_progress=lambda fraction, text: self.characterisation_progress.emit(fraction,
                                                                                  text),
            report_errors=False)
        return self._characterisation_job

    def cancel_characterisation(self) -> None:
        if self.characterisation_state is CharacterisationState.RUNNING and \
                self._characterisation_job is not None:
            self._set_characterisation_state(CharacterisationState.CANCELLING)
            self._characterisation_job.cancel()

    def _analyse(self, session: Path, actuator: ActuatorProfile, target: Path) -> None:
        from processing.io.session import SessionError, open_session
        from processing.waves.characterisation import gain_table, merge_gain_table

        def analyse() -> tuple[Path, ActuatorProfile]:
            reader = open_session(session)
            images = reader.read_frames(0, reader.frames_written)
            metadata = [record["metadata"] for record in reader.frame_records]
            measured = gain_table(list(images), metadata, depth_m=actuator.water_depth_m)
            updated = merge_gain_table(actuator, measured)
            return save_actuator(updated, target), updated

        def written(result) -> None:
            path, updated = result
            self._use_actuator(replace(updated, path=Path(path)), self.request)
            self._say(f"G(f) written to {path}")
            self.gain_table_written.emit(path)
            self._set_characterisation_state(CharacterisationState.DONE)

        def failed(exc: BaseException) -> None:
            self._set_characterisation_state(CharacterisationState.FAILED)
            hint = ("; run it on a profile whose camera watches the laser spot "
                    "(resources/profiles/ripple-tank.toml)"
                    if "camera geometry" in str(exc) else "")
            kind = "" if isinstance(exc, (SessionError, ValueError, OSError)) else \
                f"{type(exc).__name__}: "
            self._fail(f"characterisation analysis of {session} failed: {kind}{exc}{hint}")

        self._set_characterisation_state(CharacterisationState.ANALYSING)
        self._say(f"measuring G(f) from the frames of {session} …")
        self.jobs.submit(analyse, name="Actuator gain table", on_done=written, on_error=failed,
                         report_errors=False)

    # -- ending --------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the stream at once (no fade; the studio is closing) and cancel the plan."""
        device, self._device, self._engine = self._device, None, None
        if device is not None:
            device.stop()
            if self._own_device(device):
                device.close()
        self._set_stream_state(StreamState.STOPPED)
        if self._run is not None:
            self._run.cancel()
