"""What the BRRDF command line and tab share: measurement parameters from the goniometer's
camera, the spectral calibration run, planning before anything moves, and the time a
measurement took or will take.

- `goniometer_params`: the plan parameters a goniometer's camera implies (the sphere in its
  image, its sensor);
- `run_spectral_calibration`: the Spectralon capture (``brrdf_spectralon``) and its decision
  s(λ_o, λ_i) — on the virtual goniometer the Spectralon is mounted and the sample put back;
- `plan_with_prior`: the whole adaptive plan run on a small virtual goniometer holding a prior
  material (a BFC file), in memory: the pairs it would choose, the captures and hours it would
  take (``brrdf plan --material``);
- `plan_from_key_session`: the same decided from the key-angle captures of a recorded session
  (``brrdf plan --key-session``);
- `schedule_hours`: hours of a list of steps on the goniometer's time model.
"""
from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from contextlib import closing
from dataclasses import dataclass
from typing import Any

from devices.plans.library import (DeviceTiming, PlanSpec, dry_result, dry_run, make_plan,
                                   normalize_spec, walk_plan)
from devices.plans.steps import Capture, Decision, Step

GONIOMETER_PROFILE = "goniometer.toml"
SPECTRALON = "spectralon"
#: The goniometer's time model as step timings (processing.brrdf.timing.GoniometerTiming).
PRIOR_RESOLUTION = (64, 48)


def goniometer_timing() -> DeviceTiming:
    """The goniometer's devices as the dry run times them (filters settle together)."""
    from processing.brrdf.timing import GoniometerTiming

    timing = GoniometerTiming()
    return DeviceTiming(turntable_speed_rad_per_s=math.radians(timing.turntable_speed_deg_per_s),
                        filter_settle_s=timing.filter_settle_s / 2.0,
                        light_switch_s=timing.source_switch_s, readout_s=timing.readout_s)


def schedule_hours(steps: Iterable[Step]) -> float:
    """Hours the steps take on the goniometer (exposures, readouts, filters, sources, moves)."""
    return dry_run(list(steps), goniometer_timing()).estimated_s / 3600.0


def goniometer_params(camera) -> dict[str, Any]:
    """The ``geometry``, ``sensor`` and ``dark_current_e_per_s`` plan parameters of a goniometer
    camera (the virtual one's settings; a real bench's camera must offer the same)."""
    setup = getattr(camera, "setup", None)
    if setup is None or not hasattr(setup, "geometry_dict"):
        raise ValueError(f"{getattr(camera, 'plugin_name', 'the camera')} does not describe the "
                         "sample sphere's geometry: it is not a goniometer camera")
    return {"geometry": setup.geometry_dict(),
            "sensor": {"bit_depth": setup.sensor.bit_depth,
                       "full_well_e": setup.sensor.full_well_e,
                       "read_noise_e": setup.sensor.read_noise_e},
            "dark_current_e_per_s": float(setup.dark_current_e_per_s)}


def run_spectral_calibration(devices: dict[str, Any], params: dict[str, Any], *,
                             beta_deg: float = 30.0, on_runner=None) -> dict[str, Any]:
    """Capture the Spectralon at every pair and return the spectral calibration (a dict).

    On the virtual goniometer the Spectralon sphere is mounted for it and the sample is put
    back afterwards. ``on_runner(runner)`` gets the runner first (to cancel it from elsewhere).
    """
    from devices.plans.runner import PlanRunner
    from processing.io.memory import MemorySink

    camera = devices["camera"]
    virtual = "virtual-goniometer" in getattr(camera, "capabilities", ())
    sample = camera.material_settings() if virtual else None
    sink = MemorySink()
    if virtual:
        camera.mount_material(SPECTRALON)
    try:
        runner = PlanRunner(devices, sink)
        if on_runner is not None:
            on_runner(runner)
        outcome = runner.run(make_plan({"name": "brrdf_spectralon",
                                        "params": {**params, "beta_deg": beta_deg}}))
    finally:
        if virtual:
            material = sample.pop("material")
            camera.mount_material(material, **sample)
    if not outcome.completed:
        raise RuntimeError("the spectral calibration was cancelled")
    return sink.decisions["spectral_calibration"]


@dataclass
class PlanEstimate:
    """What ``brrdf plan`` reports (JSON keys are a contract)."""

    pairs: list[list[float]]
    components: int
    captures_full: int
    captures_planned: int
    hours_full: float
    hours_planned: float
    predicted_error: float
    counts_estimated: bool = False
    residual_curve: list[float] | None = None
    energy: list[float] | None = None

    @property
    def speedup(self) -> float:
        return self.hours_full / self.hours_planned if self.hours_planned else math.inf

    def to_json(self) -> dict[str, Any]:
        return {"pairs": self.pairs, "components": self.components,
                "captures_full": self.captures_full, "captures_planned": self.captures_planned,
                "hours_full": round(self.hours_full, 3),
                "hours_planned": round(self.hours_planned, 3),
                "speedup": round(self.speedup, 2), "predicted_error": self.predicted_error,
                "counts_estimated": self.counts_estimated,
                **({"residual_curve": self.residual_curve} if self.residual_curve else {}),
                **({"energy": self.energy} if self.energy else {})}


def _estimate(params: dict[str, Any], steps: list[Step], decision: dict[str, Any],
              estimated: bool) -> PlanEstimate:
    from processing.brrdf.grid import BispectralGrid, default_grid
    from processing.brrdf.timing import full_measurement_hours

    grid = BispectralGrid.from_dict(params["grid"]) if params.get("grid") else default_grid()
    angles = params["angles_deg"]
    captures = {m.metadata.get("capture") for m in steps if isinstance(m, Capture)}
    return PlanEstimate(decision.get("wavelength_pairs_nm")
                        or [[float(v) for v in grid.pairs[k]] for k in decision["pairs"]],
                        int(decision["components"]), len(angles) * grid.n_pairs, len(captures),
                        full_measurement_hours(angles, grid.n_pairs), schedule_hours(steps),
                        float(decision.get("predicted_error", math.nan)), estimated,
                        decision.get("residual_curve"), decision.get("energy"))


def plan_with_prior(material: str, options: dict[str, Any], *,
                    resolution: tuple[int, int] = PRIOR_RESOLUTION, seed: int = 0,
                    on_runner=None) -> PlanEstimate:
    """Run the whole ``brrdf`` plan (``options``: its parameters besides the calibration and the
    camera's) on a small virtual goniometer holding ``material``, in memory.

    ``on_runner(runner)`` gets each runner (the calibration's, the plan's) before it runs, to
    cancel it from elsewhere; a cancelled estimate raises `RuntimeError`.
    """
    import tomllib

    from devices.manager import DeviceManager
    from devices.plans.runner import PlanRunner, StepStarted
    from devices.profile import parse_profile
    from processing.io.memory import MemorySink
    from resources import resource_path

    data = tomllib.loads(resource_path("profiles", GONIOMETER_PROFILE).read_text("utf-8"))
    data["camera"].update(width=int(resolution[0]), height=int(resolution[1]),
                          material=str(material), seed=int(seed))
    for role in ("light_filter", "camera_filter"):
        data[role]["settle_s"] = 0.0                  # virtual time: the model counts it
    data["turntable"]["speed_deg_per_s"] = 36000.0
    data["profile"]["name"] = "Virtual goniometer (planning prior)"
    manager = DeviceManager(parse_profile(data, "brrdf plan prior"))
    try:
        for role in ("camera", "turntable", "light_filter", "camera_filter", "light_selector"):
            slot = manager.connect(role)
            if slot.state != "connected":
                raise ValueError(f"the virtual goniometer's {role} did not connect: {slot.error}")
        devices = manager.devices()
        base = goniometer_params(devices["camera"])
        calibration = run_spectral_calibration(devices, base, on_runner=on_runner)
        spec = normalize_spec({"name": "brrdf", "params": {**options, **base,
                                                           "calibration": calibration}})
        steps: list[Step] = []
        sink = MemorySink()
        runner = PlanRunner(devices, sink)
        if on_runner is not None:
            on_runner(runner)
        outcome = runner.run(make_plan(spec), on_event=lambda e: steps.append(e.step)
                             if isinstance(e, StepStarted) else None)
        if not outcome.completed:
            raise RuntimeError("the estimate was cancelled")
    finally:
        manager.close_all()
    return _estimate(spec.params, steps, sink.decisions["pca"], False)


def plan_from_key_session(reader) -> PlanEstimate:
    """The pairs and the time of a recorded session's plan, decided from its key angles.

    The logged steps are replayed into the plan (frames from the store); the rest of the plan
    is counted with a dry run's stand-in readings (its exposures are the key angles'
    predictions, so only their number is estimated).

    Raises
    ------
    ValueError
        Not a ``brrdf`` session, or the key angles are not all measured yet.
    """
    from devices.plans.replay import StepReplay

    spec = PlanSpec.from_json(reader.plan, f"{reader.path} attribute 'plan'")
    if spec.name != "brrdf" or spec.params.get("mode", "pca") != "pca":
        raise ValueError(f"{reader.path}: not a PCA-steered BRRDF measurement (plan "
                         f"{spec.name!r})")
    replay = StepReplay.from_session(reader)

    def result_of(index: int, step: Step, captures: int):
        if index < len(replay):
            replay.check(index, step)
            return replay.result(index, step)
        return dry_result(step, captures)

    steps: list[Step] = []
    decision = None
    with closing(walk_plan(make_plan(spec), result_of)) as walk:
        for step in walk:
            steps.append(step)
            if isinstance(step, Decision) and step.name == "pca":
                if step.estimated:
                    raise ValueError(f"{reader.path}: the key angles are not all measured "
                                     f"({len(replay)} steps logged): measure them first "
                                     "(session resume)")
                decision = step.value
    if decision is None:
        raise ValueError(f"{reader.path}: the session has no key-angle captures to plan from")
    return _estimate(spec.params, steps, decision, True)


def measurement_spec(base: dict[str, Any], calibration: dict[str, Any],
                     options: dict[str, Any]) -> dict[str, Any]:
    """The ``brrdf`` plan spec from the camera's parameters, the calibration and the user's."""
    return {"name": "brrdf", "params": {**copy.deepcopy(options), **base,
                                        "calibration": calibration}}
