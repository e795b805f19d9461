"""Replaying a session's step log into a plan, so an interrupted adaptive plan resumes.

The runner feeds each logged step's recorded result back into a fresh plan generator — a
capture's frame (read from the session store only if the plan looks at it) and metadata, a
move's reported angle, a filter's reported wavelength — without touching a device, and checks
that the plan yields exactly the steps that were logged. A plan that decides from its data
therefore takes the same decisions again and continues at its first unfinished step.
"""
from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from devices.plans.steps import (
    Capture, CaptureResult, FilterResult, Home, MoveResult, MoveTurntable, SetFilter, Step,
    StepResult, step_params,
)

CAPTURE_KIND = "capture"
END_KIND = "end"


class PlanReplayError(RuntimeError):
    """The plan no longer yields the logged steps: resuming would mix two different plans."""


def _json(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


class StepReplay:
    """The finished steps of an interrupted run, as the runner feeds them back into the plan.

    Parameters
    ----------
    records
        The step log's records (``{"step", "kind", "params" | "frame", "metadata", …}``), in
        order, without the final ``end`` line.
    read_frame
        Reads frame ``i`` from the session store (for captures whose image the plan uses);
        ``None``: captures replay without an image.
    source
        Named in error messages (the session folder).
    """

    def __init__(self, records: Sequence[dict[str, Any]],
                 read_frame: Callable[[int], np.ndarray] | None = None, *,
                 source: str = "the step log"):
        self.records = [r for r in records if r.get("kind") != END_KIND]
        self.read_frame = read_frame
        self.source = source
        self._blind = False

    @classmethod
    def blind(cls, steps: int) -> StepReplay:
        """Skip ``steps`` steps without knowing their results (plans that do not use them)."""
        replay = cls([{"step": i, "kind": None} for i in range(int(steps))])
        replay._blind = True
        return replay

    @classmethod
    def from_session(cls, reader) -> StepReplay:
        """The replay of a `processing.io.session.SessionReader` (frames read on demand)."""
        return cls(reader.records, reader.read_frame, source=str(reader.path))

    def __len__(self) -> int:
        return len(self.records)

    @property
    def frames(self) -> int:
        return sum(1 for r in self.records if r.get("kind") == CAPTURE_KIND)

    def check(self, index: int, step: Step) -> None:
        """Raise `PlanReplayError` unless ``step`` is what the log recorded at ``index``."""
        if self._blind:
            return
        record = self.records[index]
        if record.get("kind") != step.kind:
            raise PlanReplayError(f"{self.source}: step {index} was logged as "
                                  f"{record.get('kind')!r} but the plan now yields "
                                  f"{step.kind!r}; the plan or the software changed, so the "
                                  "session cannot be resumed safely")
        if isinstance(step, Capture):
            metadata = record.get("metadata") or {}
            wanted = _json({"label": step.label, **step.metadata})
            differs = {k: v for k, v in wanted.items() if metadata.get(k) != v}
            if differs:
                raise PlanReplayError(f"{self.source}: capture step {index} was logged with "
                                      f"other metadata than the plan now gives "
                                      f"({', '.join(sorted(differs))}); it cannot be resumed "
                                      "safely")
            return
        logged = record.get("params", {})
        wanted = _json(step_params(step))
        if logged != wanted:
            what = "decided" if step.kind == "decision" else "yields"
            raise PlanReplayError(f"{self.source}: step {index} ({step.kind}) was logged as "
                                  f"{json.dumps(logged, sort_keys=True)} but the plan now "
                                  f"{what} {json.dumps(wanted, sort_keys=True)}; the plan is "
                                  "not reproducible from its data, so it cannot be resumed "
                                  "safely")

    def result(self, index: int, step: Step) -> StepResult:
        """The result the plan got for logged step ``index``."""
        record = self.records[index]
        if self._blind:
            return None
        result = record.get("result") or {}
        if isinstance(step, Capture):
            frame = int(record["frame"])
            load = (None if self.read_frame is None
                    else (lambda reader=self.read_frame, i=frame: np.asarray(reader(i))))
            return CaptureResult(frame, record.get("metadata") or {}, load=load, replayed=True)
        if isinstance(step, MoveTurntable):
            return MoveResult(float(result.get("angle_rad", step.angle_rad)), step.angle_rad)
        if isinstance(step, Home):
            return MoveResult(float(result.get("angle_rad", 0.0)), 0.0)
        if isinstance(step, SetFilter):
            return FilterResult(step.role, float(result.get("wavelength_nm",
                                                            step.wavelength_nm)),
                                step.wavelength_nm)
        return None
