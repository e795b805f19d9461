"""The BRRDF planning tab's workflow (seed ch. 4, §4.3–4.7), Qt-free.

Sample and plan → estimate → spectral calibration → measurement → reconstruction → previews.
`BrrdfWorkflow` holds the state (`BrrdfState`), decides what each user action does in each
state, and runs the long work through its `Jobs` with the code the command line runs:

- *Estimate*: ``brrdf plan --material`` (`plan_with_prior`: the whole adaptive plan on a small
  virtual goniometer holding the chosen material, in memory) or ``brrdf plan --key-session``
  (`plan_from_key_session`); once a measurement starts, its own dry run (counts estimated);
- *Measure*: what ``simulate brrdf`` does — the Spectralon capture (`run_spectral_calibration`),
  then the adaptive plan ``brrdf`` (key angles, PCA, pairs, sparse angles) recorded into a new
  session of the sessions folder (`start_session(kind="brrdf")`), with the ground truth beside
  it on the virtual goniometer. An interrupted measurement resumes in its session
  (`resume_session`): nothing stored is measured again and the pairs chosen are the same;
- *Reconstruct*: ``brrdf reconstruct`` (`reconstruct_session`, the table written as
  ``BRRDF.zarr`` in the session folder) with the ground-truth errors, the key angles' PCA
  (`brrdf_results.session_pca`), the table against the truth at an intermediate angle, and the
  rendering previews of ``brrdf render`` (every representation under D65, 5600 K and a
  400 nm LED, with ΔE2000 to the bispectral one); *Export* is ``brrdf export``.

Which devices: the studio's when its camera is a goniometer camera (it describes the sample
sphere's geometry); otherwise — the studio's default profile is the FIRS rig — the virtual
goniometer's own devices (`resources/profiles/goniometer.toml`, in virtual time like
``simulate brrdf``, on a scene of their own), owned by this model while a run needs them.
"""
from __future__ import annotations

import copy
import enum
import functools
import threading
import tomllib
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from devices.acquisition import Acquisition, resume_session, start_session
from devices.errors import DeviceError
from devices.manager import DeviceManager
from devices.plans.steps import Capture, Decision, PlanAborted
from devices.workflows.brrdf_results import (TABLE_NAME, KeyProgress, ReconstructionOutcome,
                                             compare_angle, dry_run_estimate, export_matrix,
                                             key_progress, parse_export_angles,
                                             reconstruct_measurement, render_previews,
                                             session_pca)
from devices.workflows.events import Signal
from devices.workflows.jobs import Jobs
from devices.workflows.model import WorkflowModel
from devices.workflows.plan_run import LatestFrame, PlanRun, plan_job
from devices.workflows.studio import StudioState, capabilities
from processing.brrdf.errors import BrrdfError

OWNER = "BRRDF planning"
ROLES = ("camera", "turntable", "light_filter", "camera_filter", "light_selector")
VIRTUAL_GONIOMETER = "virtual-goniometer"
GONIOMETER_PROFILE = "goniometer.toml"
#: The scene of the tab's own virtual goniometer: apart from ``sim://goniometer``, which the
#: planning prior (`plan_with_prior`) and a studio started on goniometer.toml use.
OWN_SCENE = "brrdf-tab"
DEFAULT_RESOLUTION = (160, 120)
BIN_CHOICES = (16, 32, 64)
#: What the estimate can come from.
PRIOR, KEY_SESSION, DRY_RUN = "prior", "key session", "dry run"


class BrrdfState(enum.Enum):
    SETUP = "setup"                    # choose the sample and the plan
    PLANNING = "planning"              # the estimate runs
    PLANNED = "planned"                # an estimate to look at
    CALIBRATING = "calibrating"        # devices connect, the Spectralon is captured
    MEASURING = "measuring"            # the adaptive plan records into the session
    INTERRUPTED = "interrupted"        # cancelled or failed: it can resume
    RECONSTRUCTING = "reconstructing"  # table, PCA, ground-truth errors
    RENDERING = "rendering"            # the previews
    DONE = "done"                      # results to look at, export


#: In these states the model is busy: a new estimate, measurement or reconstruction is refused.
BUSY = frozenset({BrrdfState.PLANNING, BrrdfState.CALIBRATING, BrrdfState.MEASURING,
                  BrrdfState.RECONSTRUCTING, BrrdfState.RENDERING})


class BrrdfSetupError(ValueError):
    """A setting the plan cannot take (the message names it and what is expected)."""


@dataclass
class BrrdfSettings:
    """What the user chose on the sample & plan page (the ``brrdf plan`` options)."""

    material: str = "TEXTYELL"            # a shipped BFC name, glossy-red, or a BFC/CSV path
    angles: str = "0:150:5"               # START:STOP:STEP or degrees separated by commas
    key_angles: str = "0,70,150"
    pairs: int = 5
    target_error: float | None = None     # instead of ``pairs``
    method: str = "greedy"
    saturate: bool = False
    mask_highlight_deg: float = 0.0
    oversample: int = 0
    resolution: tuple[int, int] = DEFAULT_RESOLUTION   # the own virtual goniometer's camera
    seed: int = 0                         # its noise
    bins: int = 32


def plan_options(settings: BrrdfSettings) -> dict[str, Any]:
    """The ``brrdf`` plan parameters of ``settings`` (those of ``brrdf plan``'s options).

    Raises
    ------
    BrrdfSetupError
        Angles that do not parse, key angles not among them, more pairs than the grid has, a
        target error outside (0, 1), an unknown method.
    """
    from processing.brrdf.grid import default_grid
    from processing.brrdf.pairs import METHODS
    from processing.brrdf.timing import parse_angle_range

    try:
        angles = parse_angle_range(settings.angles)
        keys = parse_angle_range(settings.key_angles)
    except BrrdfError as exc:
        raise BrrdfSetupError(str(exc)) from None
    if not all(0.0 <= a <= 180.0 for a in angles):
        raise BrrdfSetupError(f"angles {settings.angles!r}: the turntable angle β must be "
                              "0 … 180°")
    missing = [k for k in keys if not any(abs(k - a) < 1e-9 for a in angles)]
    if missing:
        raise BrrdfSetupError(f"key angle(s) {', '.join(f'{m:g}°' for m in missing)} are not "
                              f"among the angles {settings.angles}")
    if settings.method not in METHODS:
        raise BrrdfSetupError(f"method {settings.method!r}: expected one of {', '.join(METHODS)}")
    n_pairs = default_grid().n_pairs
    options: dict[str, Any] = {"angles_deg": angles, "key_angles_deg": keys,
                               "method": settings.method, "saturate": bool(settings.saturate),
                               "mask_highlight_deg": float(settings.mask_highlight_deg),
                               "oversample": int(settings.oversample)}
    if settings.target_error is not None:
        if not 0.0 < settings.target_error < 1.0:
            raise BrrdfSetupError(f"target error {settings.target_error!r}: expected a "
                                  "relative error within 0 … 1, e.g. 0.01")
        options.update(target_error=float(settings.target_error), pairs=None)
    else:
        pairs = int(settings.pairs)
        if not 1 <= pairs <= n_pairs:
            raise BrrdfSetupError(f"pairs {pairs}: the plan can measure 1 … {n_pairs} pairs "
                                  f"(the grid has {n_pairs})")
        if pairs - options["oversample"] < 1:
            raise BrrdfSetupError(f"oversample {options['oversample']}: leaves no PCA "
                                  f"component for {pairs} pairs")
        options["pairs"] = pairs
    return options


@functools.cache
def _shipped_goniometer() -> dict[str, Any]:
    """``resources/profiles/goniometer.toml``, parsed once (callers copy before changing)."""
    from resources import resource_path
    return tomllib.loads(resource_path("profiles", GONIOMETER_PROFILE).read_text("utf-8"))


def virtual_goniometer_profile(material: str, resolution: tuple[int, int], seed: int,
                               base: dict[str, Any] | None = None) -> dict[str, Any]:
    """The tab's own virtual goniometer: ``base`` (default ``resources/profiles/
    goniometer.toml``) with the sample, the image size and the noise seed, on a scene of its
    own, in virtual time (filters and turntable do not wait: the time model counts their
    seconds, as in ``simulate brrdf``)."""
    data = _own_scene(copy.deepcopy(_shipped_goniometer() if base is None else base))
    data["profile"] = {"name": "Virtual goniometer (BRRDF tab)",
                       "source": f"resources/profiles/{GONIOMETER_PROFILE}"}
    data["camera"].update(width=int(resolution[0]), height=int(resolution[1]),
                          material=str(material), seed=int(seed))
    for role in ("light_filter", "camera_filter"):
        data[role]["settle_s"] = 0.0
    data["turntable"]["speed_deg_per_s"] = 36000.0
    return data


def checked_material(spec: str):
    """The goniometer material ``spec`` names, refused in one line when its file is garbled or
    its matrix does not cover the bispectral grid (another wavelength range).

    Raises
    ------
    BrrdfError
        An unknown name, an unreadable file, a matrix on another range.
    """
    from processing.brrdf.grid import default_grid
    from processing.brrdf.materials import load_material

    material = load_material(spec)
    try:
        material.pair_terms(default_grid())
    except BrrdfError as exc:           # "material X: X (diffuse): covers …" → "spec: covers …"
        text = str(exc)
        reason = text[text.index("covers"):] if "covers" in text else text.rsplit(": ", 1)[-1]
        raise BrrdfError(f"{spec}: {reason}") from None
    return material


def _own_scene(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with every ``sim://`` URL moved to the tab's own scene (same parts)."""
    from urllib.parse import urlsplit

    for role, table in data.items():
        if role == "profile" or not isinstance(table, dict):
            continue
        url = str(table.get("url", ""))
        if url.startswith("sim://"):
            table["url"] = f"sim://{OWN_SCENE}{urlsplit(url).path}"
    return data


@dataclass(frozen=True)
class DeviceSource:
    """Where a measurement runs: the studio's devices, or the model's own virtual goniometer
    (``text`` says which and why, ``short`` in a few words)."""

    own: bool
    text: str
    short: str


@dataclass(frozen=True)
class RunProgress:
    """A running measurement at a glance: pairs done per key angle, sparse captures, the PCA
    decision once taken."""

    key_angles: tuple[tuple[float, int, int], ...]     # (β, pairs stored, pairs)
    sparse_done: int
    sparse_total: int | None
    decision: dict[str, Any] | None
    phase: str


class MeasurementProgress:
    """Follows a measurement's captures and decisions (`PlanRun` ``on_step``, any thread)."""

    def __init__(self, options: dict[str, Any], n_pairs: int, stored: KeyProgress,
                 decision: dict[str, Any] | None):
        self._lock = threading.Lock()
        self.keys = [float(k) for k in options["key_angles_deg"]]
        self.n_pairs = n_pairs
        self.sparse_angles = len(options["angles_deg"]) - len(self.keys)
        # the stored captures count once, also the one a resumed run completes
        self._key_pairs = {k: set(stored.key_pairs.get(k, ())) for k in self.keys}
        self._sparse: set[int] = set(stored.sparse_captures)
        self._decision = decision
        self._new_decision = False

    def on_step(self, _index: int, step) -> None:
        """A finished step of the run (the run's thread)."""
        with self._lock:
            if isinstance(step, Capture):
                meta = step.metadata
                if meta.get("role") == "key":
                    beta = float(meta["beta_deg"])
                    self._key_pairs.setdefault(beta, set()).add(int(meta["pair"]))
                elif meta.get("role") == "sparse":
                    self._sparse.add(int(meta["capture"]))
            elif isinstance(step, Decision) and step.name == "pca" and not step.estimated:
                self._decision, self._new_decision = dict(step.value), True

    def take_new_decision(self) -> dict[str, Any] | None:
        """The PCA decision if it arrived since the last call."""
        with self._lock:
            if not self._new_decision:
                return None
            self._new_decision = False
            return self._decision

    def snapshot(self) -> RunProgress:
        with self._lock:
            keys = tuple((k, len(self._key_pairs.get(k, ())), self.n_pairs) for k in self.keys)
            sparse = len(self._sparse)
            decision = self._decision
        total = None if decision is None else self.sparse_angles * len(decision["pairs"])
        if decision is None:
            phase = "key angles: every pair at each key angle"
        elif total and sparse < total:
            phase = "sparse angles: the chosen pairs at the other angles"
        else:
            phase = "all captures stored"
        return RunProgress(keys, sparse, total, decision, phase)


@dataclass(frozen=True)
class Prepared:
    """A measurement ready to run: its session, its devices and whether they are the model's."""

    acquisition: Acquisition
    manager: DeviceManager
    own: bool
    estimate: Any = None


class BrrdfWorkflow(WorkflowModel):
    """The BRRDF tab's model: state, decisions and background work (module docstring).

    Signals: ``state_changed(state)``, ``message(text, is_error)``, ``failed(stage, text)``
    (stage: material, estimate, measurement, session, reconstruction, previews, export),
    ``progress(fraction, text)``, ``material_changed(info)``, ``estimated(estimate, source)``,
    ``pairs_decided(decision)`` (the plan chose its pairs, during the run), ``pca_ready(view)``,
    ``reconstructed(outcome)``, ``compared(comparison)``, ``previews_ready(previews)``,
    ``exported(path)``, ``source_changed()`` (the live image's frame source changed).
    """

    BUSY_STATES = BUSY
    INTERRUPTED_STATE = BrrdfState.INTERRUPTED

    def __init__(self, studio: StudioState, jobs: Jobs, *, sessions_root: str | None = None,
                 virtual_profile: dict[str, Any] | None = None):
        super().__init__("brrdf", BrrdfState.SETUP, studio, jobs, sessions_root=sessions_root)
        self.virtual_profile = virtual_profile          # the own goniometer's base profile
        self.settings = BrrdfSettings()
        self.material_changed = Signal("brrdf.material_changed")
        self.estimated = Signal("brrdf.estimated")
        self.pairs_decided = Signal("brrdf.pairs_decided")
        self.pca_ready = Signal("brrdf.pca_ready")
        self.reconstructed = Signal("brrdf.reconstructed")
        self.compared = Signal("brrdf.compared")
        self.previews_ready = Signal("brrdf.previews_ready")
        self.exported = Signal("brrdf.exported")
        self.source_changed = Signal("brrdf.source_changed")
        self.estimate = None                  # PlanEstimate
        self.estimate_source = ""
        self.pca = None
        self.outcome: ReconstructionOutcome | None = None
        self.table = None                     # the BrrdfTable shown (measured or opened)
        self.table_source = ""
        self.comparison = None
        self.previews = None
        self.frame_source: LatestFrame = LatestFrame()
        self._progress: MeasurementProgress | None = None

    # state -------------------------------------------------------------------------------------
    def _idle_state(self) -> BrrdfState:
        """Where the model rests when nothing runs: with results, an estimate, or none."""
        if self.table is not None:
            return BrrdfState.DONE
        return BrrdfState.PLANNED if self.estimate is not None else BrrdfState.SETUP

    def run_progress(self) -> RunProgress | None:
        """The running (or last) measurement's progress (cheap; the view's timer asks)."""
        return None if self._progress is None else self._progress.snapshot()

    def waiting_text(self) -> str | None:
        """What the live image waits for (a device's activity while a step runs), or None."""
        run = self._run
        return None if run is None else run.activity

    def _plan_options(self, stage: str) -> dict[str, Any] | None:
        """The ``brrdf`` plan options of the settings, or None: the failure of ``stage`` said
        which setting the plan cannot take."""
        try:
            return plan_options(self.settings)
        except BrrdfSetupError as exc:
            self._fail(str(exc), stage=stage)
            return None

    def _submit(self, work, name: str, on_done, *, what: str, stage: str, prefix: str = "",
                state: BrrdfState | None = None, cancelled: str | None = None,
                **options: Any) -> None:
        """Run ``work`` as the job ``name``. Its failure is reported once, in one line:
        ``prefix`` and the error (`_one_line` ``what``) for ``stage``, resting in ``state``
        (``None``: where the model is); a cancel says ``cancelled`` the same way, if given."""
        if cancelled is not None:
            options["on_cancelled"] = lambda: self._fail(cancelled, state, stage=stage)
        self.jobs.submit(work, name=name, on_done=on_done,
                         on_error=lambda exc: self._fail(f"{prefix}{_one_line(exc, what)}",
                                                         state, stage=stage),
                         report_errors=False, **options)

    # devices -------------------------------------------------------------------------------------
    def _studio_goniometer_camera(self):
        """The studio's camera if it is a connected goniometer camera, else None."""
        from devices.workflows.brrdf_measurement import goniometer_params

        manager = self.studio.manager
        if not manager.available("camera"):
            return None
        camera = manager.device("camera")
        try:
            goniometer_params(camera)
        except ValueError:
            return None
        return camera

    def device_source(self) -> DeviceSource:
        """The devices a measurement runs on now (see the module docstring)."""
        profile = self.studio.manager.profile.name
        if self._studio_goniometer_camera() is not None:
            return DeviceSource(False, f"the studio's devices (profile {profile!r})",
                                f"the studio's devices (profile {profile!r})")
        return DeviceSource(True, "the virtual goniometer's own devices (resources/profiles/"
                                  f"{GONIOMETER_PROFILE}, virtual time): the studio's profile "
                                  f"{profile!r} has no goniometer camera",
                            "the virtual goniometer's own devices (the studio's profile has no "
                            "goniometer camera)")

    def own_plugins(self) -> dict[str, str]:
        """Role → plugin of the own virtual goniometer (what a measurement here connects)."""
        base = _shipped_goniometer() if self.virtual_profile is None else self.virtual_profile
        return {role: str(base[role]["plugin"]) for role in ROLES}

    def _own_manager(self, mapping: dict[str, Any]) -> DeviceManager:
        """Connect the own goniometer of ``mapping`` (raises `BrrdfError` naming a role)."""
        from devices.profile import parse_profile

        manager = DeviceManager(parse_profile(mapping, "the BRRDF tab's virtual goniometer"))
        for role in ROLES:
            slot = manager.connect(role)
            if slot.state != "connected":
                manager.close_all()
                raise BrrdfError(f"the virtual goniometer's {role.replace('_', ' ')} did not "
                                 f"connect: {slot.error}")
        return manager

    def _devices(self, manager: DeviceManager) -> dict[str, Any]:
        missing = [r for r in ROLES if not manager.available(r)]
        if missing:
            raise BrrdfError(f"connect the {', '.join(r.replace('_', ' ') for r in missing)} "
                             "first")
        return {role: manager.device(role) for role in ROLES}

    # sample --------------------------------------------------------------------------------------
    def choose_material(self, spec: str) -> None:
        """Make ``spec`` (a shipped name, glossy-red or a BFC/CSV path) the sample, once it is
        read and found to cover the bispectral grid; a bad file keeps the current one."""
        if self.busy:
            return
        spec = str(spec).strip()

        def check() -> dict[str, Any]:
            return checked_material(spec).to_dict()

        def chosen(info: dict[str, Any]) -> None:
            self.settings.material = spec
            kind = "fluorescent" if info["fluorescent"] else "not fluorescent"
            self._say(f"sample: {info['name']} ({kind}; λ_o {info['emission_nm'][0]:g}–"
                      f"{info['emission_nm'][1]:g} nm, λ_i {info['excitation_nm'][0]:g}–"
                      f"{info['excitation_nm'][1]:g} nm)")
            self.material_changed.emit({**info, "spec": spec})

        self._submit(check, "BRRDF: read the material", chosen, what="material",
                     stage="material")

    # estimate ------------------------------------------------------------------------------------
    def start_estimate(self, key_session: str | Path | None = None) -> None:
        """Estimate the plan: from the chosen material as a prior on a small virtual goniometer,
        or from the key angles of a recorded session (``key_session``)."""
        options = None if self.busy else self._plan_options("estimate")
        if options is None:
            return
        material, seed = self.settings.material, int(self.settings.seed)

        runners: list = []
        steps = ("the Spectralon on a small virtual goniometer", "the adaptive plan on the prior")

        def from_prior(control):
            from devices.workflows.brrdf_measurement import plan_with_prior

            def keep(runner) -> None:
                runners.append(runner)
                control.progress(None, f"estimating: {steps[min(len(runners), 2) - 1]}")
                if control.cancelled:
                    runner.cancel()

            checked_material(material)          # a clean one-line reason for a bad file
            try:
                return plan_with_prior(material, options, seed=seed, on_runner=keep)
            except RuntimeError:
                control.raise_if_cancelled()
                raise

        def from_session(control):
            from devices.workflows.brrdf_measurement import plan_from_key_session
            from processing.io.session import open_session

            return plan_from_key_session(open_session(key_session))

        source = (f"{PRIOR}: {Path(material).name} on the virtual goniometer"
                  if key_session is None else f"{KEY_SESSION}: {key_session}")
        previous = self.state

        def done(estimate) -> None:
            self.estimate, self.estimate_source = estimate, source
            # results and an interrupted session stay what they were
            self._set_state(previous if previous in (BrrdfState.DONE, BrrdfState.INTERRUPTED)
                            else BrrdfState.PLANNED)
            self._say(f"estimate ({source}): {estimate.captures_planned} captures, "
                      f"{estimate.hours_planned:.2f} h instead of {estimate.hours_full:.1f} h "
                      f"({estimate.speedup:.1f} : 1)")
            self.estimated.emit(estimate, source)

        self._set_state(BrrdfState.PLANNING)
        self._say(f"estimating the plan ({source}) …")
        self._submit(from_prior if key_session is None else from_session,
                     "BRRDF: estimate the plan", done, what="estimate", stage="estimate",
                     state=previous, cancelled="estimate cancelled", with_control=True,
                     cancel_hook=lambda: [runner.cancel() for runner in runners],
                     on_progress=self._forward_progress)

    # measurement ---------------------------------------------------------------------------------
    def start_measurement(self) -> None:
        """Capture the Spectralon, then record the adaptive plan into a new session."""
        options = None if self.busy else self._plan_options("measurement")
        if options is None:
            return
        source = self.device_source()
        settings = self.settings
        mapping = (virtual_goniometer_profile(settings.material, settings.resolution,
                                              settings.seed, self.virtual_profile)
                   if source.own else None)
        previous = self._idle_state()
        runner: dict[str, Any] = {}

        def prepare(control) -> Prepared:
            return self._prepare(control, source, settings.material, mapping, options, runner)

        def cancel_calibration() -> None:
            if "runner" in runner:
                runner["runner"].cancel()

        self._clear_results()
        self._set_state(BrrdfState.CALIBRATING)
        self._say(f"spectral calibration on {source.text}: the Spectralon at every pair …")
        self._submit(prepare, "BRRDF: spectral calibration", self._prepared,
                     what="calibration", prefix="measurement not started: ",
                     stage="measurement", state=previous,
                     cancelled="spectral calibration cancelled; nothing was recorded",
                     with_control=True, on_progress=self._forward_progress,
                     cancel_hook=cancel_calibration)

    def _prepare(self, control, source: DeviceSource, sample: str, mapping, options, runner
                 ) -> Prepared:
        """On a worker: devices, the Spectralon, the session (ground truth on the virtual
        goniometer) — the steps of ``simulate brrdf``."""
        from devices.workflows.brrdf_measurement import (goniometer_params, measurement_spec,
                                                         run_spectral_calibration)
        from processing.brrdf.ground_truth import ground_truth_attributes, write_ground_truth

        checked_material(sample)
        manager = self._own_manager(mapping) if source.own else self.studio.manager
        try:
            devices = self._devices(manager)
            camera = devices["camera"]
            virtual = VIRTUAL_GONIOMETER in capabilities(camera)
            if virtual and not source.own:
                camera.mount_material(sample)
            base = goniometer_params(camera)

            def keep(runner_) -> None:
                runner["runner"] = runner_
                if control.cancelled:
                    runner_.cancel()

            control.progress(None, "spectral calibration: the Spectralon at every pair")
            with nullcontext() if source.own else self.studio.streams.claimed(OWNER):
                try:
                    calibration = run_spectral_calibration(devices, base, on_runner=keep)
                except RuntimeError:
                    control.raise_if_cancelled()
                    raise
            control.raise_if_cancelled()
            spec = measurement_spec(base, calibration, options)
            attributes, write_truth = {}, None
            if virtual:
                material = camera.material
                attributes = {"ground_truth": ground_truth_attributes(
                    material, camera.setup, angles_deg=options["angles_deg"],
                    material_settings=camera.material_settings())}

                def write_truth(folder):
                    write_ground_truth(folder, material)
            stored = dict(mapping) if source.own else self.studio.session_profile()
            if virtual and not source.own:
                stored["camera"] = {**stored["camera"], **camera.material_settings()}
            acquisition = start_session(spec, stored, kind="brrdf", root=self.sessions_root,
                                        attributes=attributes, prepare=write_truth)
            try:
                estimate = dry_run_estimate(acquisition.spec.to_json())
            except (BrrdfError, ValueError):
                estimate = None                 # the estimate is a courtesy, not a condition
            return Prepared(acquisition, manager, source.own, estimate)
        except BaseException:
            if source.own:
                manager.close_all()
            raise

    def _prepared(self, prepared: Prepared) -> None:
        if prepared.estimate is not None:
            self.estimate, self.estimate_source = prepared.estimate, DRY_RUN
            self.estimated.emit(prepared.estimate, f"{DRY_RUN} of {prepared.acquisition.path.name}"
                                                   " (counts estimated)")
        self._start_run(prepared, f"measuring into {prepared.acquisition.path}")

    def _start_run(self, prepared: Prepared, text: str) -> None:
        from processing.brrdf.grid import default_grid
        from processing.io.session import open_session

        acquisition, manager = prepared.acquisition, prepared.manager
        self.session = acquisition.path
        params = acquisition.spec.params
        stored, decision = KeyProgress(), None
        if acquisition.resumed:
            reader = open_session(acquisition.path)
            stored, decision = key_progress(reader.frame_records), reader.plan.get("pca")
        self._progress = MeasurementProgress(params, default_grid().n_pairs, stored, decision)
        try:
            run = PlanRun(manager, acquisition, on_step=self._progress.on_step)
        except DeviceError as exc:                 # a device went away since it was prepared
            acquisition.close()
            if prepared.own:
                manager.close_all()
            self._interrupted("not started", _one_line(exc, "devices"))
            return
        self._run = run
        self.frame_source = run.latest_frame
        self.source_changed.emit()
        self._set_state(BrrdfState.MEASURING)
        self._say(text)
        claims = StudioState(manager) if prepared.own else self.studio
        execute = plan_job(claims, run, "BRRDF measurement")

        def measure(control=None):
            try:
                return execute(control)
            finally:
                if prepared.own:
                    manager.close_all()

        self.jobs.submit(measure, name="BRRDF measurement", with_control=True,
                         on_done=self._measured, on_error=self._measurement_failed,
                         on_cancelled=lambda: self._interrupted("cancelled"),
                         on_progress=self._run_progress, cancel_hook=run.cancel,
                         pause_hooks=(run.pause, run.resume), report_errors=False)

    def _forward_progress(self, fraction, text: str) -> None:
        self.progress.emit(fraction, text)

    def _run_progress(self, fraction, text: str) -> None:
        self.progress.emit(fraction, text)
        decision = self._progress.take_new_decision() if self._progress is not None else None
        if decision is not None:
            pairs = ", ".join(f"({o:g}, {i:g})" for o, i in decision["wavelength_pairs_nm"])
            self._say(f"the key angles chose {len(decision['pairs'])} pairs: {pairs} nm "
                      f"(predicted error {decision['predicted_error']:.4f}); measuring them at "
                      "the other angles")
            self.pairs_decided.emit(decision)

    def pause(self) -> None:
        if self._run is not None and self.state is BrrdfState.MEASURING:
            self._run.pause()
            self._say("paused: press Pause again (or Resume in the task panel) to go on")

    def unpause(self) -> None:
        if self._run is not None:
            self._run.resume()
            self._say("measuring again")

    @property
    def paused(self) -> bool:
        return self._run is not None and self._run.paused

    def cancel(self) -> None:
        """Stop the measurement at its next step (the frames so far stay in the session)."""
        self._cancel_run(BrrdfState.MEASURING)

    def _measured(self, outcome) -> None:
        if not self._run_completed(outcome, self._interrupted):
            return
        self._say(f"measurement complete: {self.session}; reconstructing …")
        self._reconstruct(self.session)

    def _measurement_failed(self, exc: BaseException) -> None:
        from devices.plans.replay import PlanReplayError

        self._run = None
        if isinstance(exc, (PlanAborted, PlanReplayError)):
            # the plan cannot go on from what it measured: resuming would stop there again
            self._fail(f"measurement stopped: {_one_line(exc, 'measurement')} (frames so far "
                       f"are kept in {self.session})", self._idle_state(), stage="measurement")
            return
        self._interrupted("failed", _one_line(exc, "measurement"))

    def _interrupted(self, how: str, reason: str = "") -> None:
        self._run_stopped("measurement", how, reason, f"the captures so far are kept in "
                          f"{self.session}; press Resume to continue it", stage="measurement")
        self._show_session_pca(self.session)

    def resume_measurement(self) -> None:
        """Continue the interrupted measurement in its session, after its last stored step."""
        if not self.can_resume or self.busy:
            return
        path = self.session
        source = self.device_source()

        def prepare() -> Prepared:
            acquisition = resume_session(path)
            try:
                stored = acquisition.profile
                if source.own:
                    if (stored.get("camera") or {}).get("plugin") != "sim-gonio-camera":
                        raise BrrdfError(f"{path}: recorded with camera plugin "
                                         f"{(stored.get('camera') or {}).get('plugin')!r}; "
                                         "connect that goniometer to resume it")
                    manager = self._own_manager(_own_scene(copy.deepcopy(dict(stored))))
                else:
                    manager = self.studio.manager
                    camera = self._devices(manager)["camera"]
                    if VIRTUAL_GONIOMETER in capabilities(camera):
                        settings = {k: v for k, v in (stored.get("camera") or {}).items()
                                    if k in ("material", "specular", "roughness", "ior",
                                             "fluorescence_directionality")}
                        camera.mount_material(settings.pop("material", self.settings.material),
                                              **settings)
            except BaseException:
                acquisition.close()
                raise
            return Prepared(acquisition, manager, source.own)

        def prepared(ready: Prepared) -> None:
            done = len(ready.acquisition.replay or ())
            self._start_run(ready, f"resuming {path} after step {done}")

        self._set_state(BrrdfState.CALIBRATING)
        self._say(f"resuming {path} on {source.text} …")
        self._submit(prepare, "BRRDF: resume the measurement", prepared, what="resume",
                     prefix=f"cannot resume {path}: ", stage="measurement",
                     state=BrrdfState.INTERRUPTED)

    # sessions ------------------------------------------------------------------------------------
    def open_session(self, path: str | Path) -> None:
        """Look at a recorded measurement: reconstruct it when complete, else offer Resume."""
        if self.busy:
            return
        path = Path(path)

        def check():
            from processing.io.session import open_session

            reader = open_session(path)
            if reader.plan.get("name") != "brrdf":
                raise BrrdfError(f"{path}: not a BRRDF measurement (plan "
                                 f"{reader.plan.get('name')!r})")
            return reader.complete, len(reader.records)

        def opened(result) -> None:
            complete, steps = result
            self.session = path
            self._clear_results()
            if complete:
                self._reconstruct(path)
                return
            self._set_state(BrrdfState.INTERRUPTED)
            self._say(f"{path}: interrupted after {steps} steps; press Resume to continue it")
            self._show_session_pca(path)

        self._submit(check, "BRRDF: open the session", opened, what="session",
                     stage="session", state=self.state)

    def _show_session_pca(self, path: Path | None) -> None:
        """The key angles' PCA of an interrupted session, if the plan got that far."""
        if path is None:
            return

        def compute():
            from processing.io.session import open_session

            reader = open_session(path)
            return session_pca(reader) if isinstance(reader.plan.get("pca"), dict) else None

        def done(view) -> None:
            if view is not None:
                self.pca = view
                self.pca_ready.emit(view)

        self.jobs.submit(compute, name="BRRDF: PCA of the key angles", on_done=done,
                         on_error=lambda exc: self._say(
                             f"no PCA to show: {_one_line(exc, 'PCA')}", True),
                         report_errors=False)

    # reconstruction ------------------------------------------------------------------------------
    def reconstruct(self) -> None:
        """Reconstruct the current (complete) session again (e.g. with other bins)."""
        if self.busy or self.session is None:
            return
        self._reconstruct(self.session)

    def _reconstruct(self, path: Path) -> None:
        bins = int(self.settings.bins)
        previous = self._idle_state()

        def work(control) -> ReconstructionOutcome:
            return reconstruct_measurement(path, bins, control)

        self._set_state(BrrdfState.RECONSTRUCTING)
        self._say(f"reconstructing {path} ({bins}³ bins) …")
        self._submit(work, "BRRDF: reconstruction", self._reconstructed,
                     what="reconstruction", prefix="reconstruction failed: ",
                     stage="reconstruction", state=previous,
                     cancelled="reconstruction cancelled", with_control=True,
                     on_progress=self._forward_progress)

    def _reconstructed(self, outcome: ReconstructionOutcome) -> None:
        self.outcome = outcome
        self.table = outcome.reconstruction.table
        self.table_source = str(outcome.table_path or self.session)
        self.comparison = outcome.comparison
        if outcome.pca is not None:
            self.pca = outcome.pca
            self.pca_ready.emit(outcome.pca)
        result = outcome.reconstruction
        text = (f"reconstructed {'×'.join(map(str, result.table.bins))} bins from "
                f"{result.captures} captures")
        if result.ground_truth is not None:
            truth = result.ground_truth
            text += (f"; against the ground truth: relative RMS {truth.relative_rms_error:.4f}, "
                     f"outside the highlight {truth.relative_rms_error_diffuse:.4f}")
        if outcome.table_error:
            self._fail(f"{text}; not saved: {outcome.table_error}", stage="reconstruction")
        else:
            self._say(f"{text}; saved as {outcome.table_path}")
        self.reconstructed.emit(outcome)
        if outcome.comparison is not None:
            self.compared.emit(outcome.comparison)
        self._render(self.table, f"the measured BRRDF ({Path(self.table_source).name})")

    def compare_at(self, beta_deg: float) -> None:
        """The reconstruction against the ground truth at another turntable angle."""
        outcome = self.outcome
        if outcome is None or self.busy:
            return
        table, params, material = self.table, outcome.params, outcome.material

        def done(comparison) -> None:
            self.comparison = comparison
            self.compared.emit(comparison)

        self._submit(lambda: compare_angle(params, table, float(beta_deg), material),
                     "BRRDF: compare with the truth", done, what="comparison",
                     stage="reconstruction")

    def open_table(self, path: str | Path) -> None:
        """Show a ``BRRDF.zarr`` (previews, export)."""
        if self.busy:
            return
        path = Path(path)

        def read():
            from processing.brrdf.store import read_brrdf
            return read_brrdf(path)

        def opened(table) -> None:
            self.table, self.table_source, self.outcome = table, str(path), None
            self.comparison = None
            self._say(f"{path}: {'×'.join(map(str, table.bins))} bins, {table.grid.n_pairs} "
                      "pairs; rendering previews …")
            self._render(table, f"the BRRDF table {path.name}")

        self._submit(read, "BRRDF: open the table", opened, what="table", stage="session",
                     state=self.state)

    # previews and export -------------------------------------------------------------------------
    def preview_material(self) -> None:
        """Previews of the chosen sample itself (the virtual goniometer's material: its truth)."""
        if self.busy:
            return
        spec = self.settings.material

        def load():
            from processing.brrdf.materials import load_material
            return load_material(spec)

        self._render(None, f"the sample {Path(spec).name} (the virtual material)", load=load)

    def _render(self, material, source: str, *, load=None) -> None:
        after = (BrrdfState.INTERRUPTED if self.state is BrrdfState.INTERRUPTED
                 else self._idle_state())

        def work(control):
            shown = load() if load is not None else material
            return render_previews(shown, source, check=control.raise_if_cancelled,
                                   progress=control.progress)

        def done(previews) -> None:
            self.previews = previews
            self._set_state(after)
            self.previews_ready.emit(previews)

        self._set_state(BrrdfState.RENDERING)
        self._submit(work, "BRRDF: rendering previews", done, what="previews",
                     prefix="previews failed: ", stage="previews", state=after,
                     cancelled="previews cancelled", with_control=True,
                     on_progress=self._forward_progress)

    def export(self, angles: str, path: str | Path) -> None:
        """Write the table's reradiation matrix at ``angles`` ("θ_o,θ_i,φ_d" degrees) to
        ``path`` (.BFC or .csv)."""
        if self.table is None:
            self._fail("nothing to export: reconstruct a measurement or open a BRRDF.zarr",
                       stage="export")
            return
        try:
            radians = parse_export_angles(angles)
        except BrrdfError as exc:
            self._fail(str(exc), stage="export")
            return
        table, source = self.table, Path(self.table_source).name

        def done(written) -> None:
            self._say(f"reradiation matrix at θ_o, θ_i, φ_d = {angles} ° written to {written}")
            self.exported.emit(str(written))

        self._submit(lambda: export_matrix(table, radians, path, source=source),
                     "BRRDF: export a reradiation matrix", done, what="export",
                     prefix="not exported: ", stage="export")

    # lifetime ------------------------------------------------------------------------------------
    def _clear_results(self) -> None:
        self.pca = self.outcome = self.table = self.comparison = None
        self.table_source = ""

    def close(self) -> None:
        """Stop a running measurement (its job releases the devices it owns)."""
        if self._run is not None:
            self._run.cancel()


def _one_line(exc: BaseException, what: str) -> str:
    """The user-facing one-line reason of ``exc``: its message on one line (the studio's
    errors say what failed and why), else what failed and the kind of error."""
    text = " ".join(str(exc).split())
    return text or f"{what}: {type(exc).__name__}"
