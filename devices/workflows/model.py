"""What the session workflows' models share (calibration wizard, BRRDF tab), Qt-free.

A `WorkflowModel` holds the model's state and the signals that announce it, says and reports
failures through one channel, and knows the plan run it records a session with: whether it is
busy, whether an interrupted run can resume, how a run is cancelled and how it stops.
"""
from __future__ import annotations

import enum
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

from devices.workflows.events import Signal
from devices.workflows.jobs import Jobs
from devices.workflows.plan_run import PlanRun
from devices.workflows.studio import StudioState


class WorkflowModel:
    """State, messages and the session's plan run of a workflow model.

    Signals: ``state_changed(state)``, ``message(text, is_error)``, ``failed(stage, text)``,
    ``progress(fraction or None, text)``.

    Parameters
    ----------
    name
        The signals' name prefix (``"brrdf"``: ``brrdf.state_changed``, …).
    state
        The initial state.
    studio, jobs
        What the tabs share (`StudioState`), and how long work runs (`Jobs`).
    sessions_root
        Where new sessions go (default: the user's sessions folder).

    Subclasses set `BUSY_STATES` (a new run is refused in them) and `INTERRUPTED_STATE` (a
    stopped run rests there and can resume in `session`).
    """

    BUSY_STATES: ClassVar[frozenset[enum.Enum]] = frozenset()
    INTERRUPTED_STATE: ClassVar[enum.Enum | None] = None

    def __init__(self, name: str, state: enum.Enum, studio: StudioState, jobs: Jobs, *,
                 sessions_root: str | None = None):
        self.studio = studio
        self.jobs = jobs
        self.sessions_root = sessions_root                # None: the user's sessions folder
        self.state = state
        self.state_changed = Signal(f"{name}.state_changed")
        self.message = Signal(f"{name}.message")
        self.failed = Signal(f"{name}.failed")      # (stage, text): what failed, why
        self.progress = Signal(f"{name}.progress")  # (fraction or None, text)
        self.session: Path | None = None            # the run's session (for resume)
        self._run: PlanRun | None = None

    # state -------------------------------------------------------------------------------------
    def _set_state(self, state: enum.Enum) -> None:
        if state is not self.state:
            self.state = state
            self.state_changed.emit(state)

    def _say(self, text: str, error: bool = False) -> None:
        self.message.emit(text, error)

    def _fail(self, text: str, state: enum.Enum | None = None, *, stage: str = "setup"
              ) -> None:
        if state is not None:
            self._set_state(state)
        self._say(text, True)
        self.failed.emit(stage, text)

    @property
    def busy(self) -> bool:
        return self.state in self.BUSY_STATES

    @property
    def can_resume(self) -> bool:
        return self.state is self.INTERRUPTED_STATE and self.session is not None

    @property
    def run(self) -> PlanRun | None:
        return self._run

    # the run -----------------------------------------------------------------------------------
    def _cancel_run(self, running: enum.Enum) -> None:
        """Stop the run at its next step, if one records in state ``running``."""
        if self._run is not None and self.state is running:
            self._run.cancel()

    def _run_completed(self, outcome, stopped: Callable[[str], None]) -> bool:
        """The run ended with ``outcome`` (a `RunOutcome`): whether it completed; if not,
        ``stopped(outcome.status)`` has said how it stopped."""
        self._run = None
        if outcome.completed:
            return True
        stopped(outcome.status)
        return False

    def _run_stopped(self, what: str, how: str, reason: str, advice: str, *, stage: str
                     ) -> None:
        """The run stopped before its end: rest in `INTERRUPTED_STATE` and say ``what`` (the
        run's name) ``how`` it stopped and why, then ``advice`` (where its frames are kept)."""
        self._run = None
        self._set_state(self.INTERRUPTED_STATE)
        detail = f" ({reason})" if reason else ""
        self._fail(f"{what} {how}{detail}: {advice}", stage=stage)
