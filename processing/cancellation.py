"""The one exception that means "stopped because the user asked" in every layer.

Device operations (`devices.errors.DeviceCancelled`), background tasks
(`widgets.common.tasks.TaskCancelled`) and long computations that poll a ``check()`` callback
raise a subclass of `Cancelled`; whoever ends the work recognises a cancellation by this base
class, never by a class name.
"""
from __future__ import annotations


class Cancelled(Exception):
    """Work stopped because it was cancelled (not a failure)."""
