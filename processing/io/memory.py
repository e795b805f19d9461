"""In-memory stand-in for the session writer (no files): frames and metadata in lists."""
from __future__ import annotations

from typing import Any

import numpy as np


class MemorySink:
    """A session sink that keeps frames in memory: for short plans analysed right after the run.

    It offers what `devices.plans.runner.PlanRunner` needs from a session writer.
    """

    def __init__(self) -> None:
        self.images: list[np.ndarray] = []
        self.metadata: list[dict[str, Any]] = []
        self.decisions: dict[str, Any] = {}

    @property
    def frames_written(self) -> int:
        return len(self.images)

    def append_frame(self, image, *, step_index: int, metadata) -> int:
        self.images.append(np.asarray(image))
        self.metadata.append(dict(metadata))
        return len(self.images) - 1

    def log_step(self, step_index, kind, params=None, result=None) -> None:
        pass

    def record_decision(self, name: str, value: Any) -> None:
        self.decisions[name] = value

    def finish(self, steps: int) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass
