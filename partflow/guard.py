"""Running a backend: what it raises is named with its role, its name and the distribution that provided it.

A planning outcome (:func:`~partflow.errors.is_planning_outcome`) keeps its type, so the closed loop still treats it as
an ordinary failure, and gains the prefix; anything else becomes a :class:`~partflow.errors.BackendError`, which the
closed loop records as an errored episode, never as a robot failure.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from partflow.errors import BackendError, is_planning_outcome
from partflow.interfaces import Backend


@contextmanager
def running(backend: Backend) -> Iterator[None]:
    """``with running(tracker): tracks = tracker.track(...)``: re-raise what the backend raised, named after it."""
    try:
        yield
    except BackendError:
        raise  # already named (a backend calling another one)
    except Exception as exc:  # noqa: BLE001 - every exception a backend raises is named, then sorted by type
        if not is_planning_outcome(exc):
            raise BackendError(backend.role, backend.backend_name or type(backend).__name__,
                               backend.backend_distribution, exc) from exc
        if str(exc).startswith(backend.label):
            raise
        try:
            named = type(exc)(f"{backend.label}: {exc}")
        except Exception:  # noqa: BLE001 - an outcome type with another constructor keeps its own message
            raise exc from None
        raise named from exc
