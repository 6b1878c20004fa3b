"""Named errors. Every failure a user can cause has a class here and a message that says what to fix."""

from __future__ import annotations


class PartflowError(Exception):
    """Base class of every error partflow raises on purpose."""


class InputError(PartflowError, ValueError):
    """Data handed to partflow has the wrong shape, dtype or values (NaN, zero depth, empty mask...)."""


class ConfigError(PartflowError, ValueError):
    """A config file or a ``--set`` override is malformed or names something that does not exist."""


class UnknownBackendError(ConfigError, KeyError):
    """A backend name that no installed plugin registered; the message lists the known names."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class PluginError(PartflowError, RuntimeError):
    """A plugin failed to import, to register, or raised while building or running a backend."""


class PlanningError(PartflowError, RuntimeError):
    """The planner could not produce a plan (for example no point survived tracking and lifting).

    A planning error is an *outcome* the method can legitimately meet (a part that leaves the frame, too few tracks, no
    grasp): the closed loop records it as an ordinary failure and may replan. Faults of data, config or code are any
    other exception: see :func:`is_planning_outcome`.
    """


class PartLeftFrameError(PlanningError):
    """The tracked part left the image, so its motion cannot be followed."""


class UnreachableError(PlanningError):
    """An embodiment cannot reach a requested pose (inverse kinematics failed): a planning outcome."""


class LowConfidenceMaskError(PlanningError):
    """A learned segmenter found no pixel of the part, or a mask it is not confident of (below its threshold): a
    planning outcome, never a silent empty plan. ``confidence`` is the segmenter's score, ``threshold`` its bar."""

    def __init__(self, message: str, confidence: float = 0.0, threshold: float = 0.0) -> None:
        super().__init__(message)
        self.confidence = float(confidence)
        self.threshold = float(threshold)


class DatasetError(PartflowError, ValueError):
    """A dataset or checkpoint file is missing, truncated, corrupt or does not match what reads it."""


class BackendError(PartflowError, RuntimeError):
    """A backend raised something other than a planning outcome while it ran: a fault of data, config or code.

    The message is prefixed with the role, the backend and the distribution (with its version) that provided it; the
    original exception is ``cause`` (and ``__cause__``).
    """

    def __init__(self, role: str, backend: str, distribution: str, cause: BaseException) -> None:
        self.role = role
        self.backend = backend
        self.distribution = distribution
        self.cause = cause
        super().__init__(f"{backend_label(role, backend, distribution)}: {type(cause).__name__}: {cause}")


class EpisodeError(PartflowError, RuntimeError):
    """An evaluation stopped because an episode errored (a backend fault, not a robot failure)."""


def backend_label(role: str, backend: str, distribution: str) -> str:
    """``tracker 'lucas-kanade' (partflow-opencv 0.1.0)``: how errors and records name a backend."""
    return f"{role} '{backend}'" + (f" ({distribution})" if distribution else "")


def is_planning_outcome(exc: BaseException) -> bool:
    """True for what the method can legitimately meet (a failure, the loop may replan); False for an error.

    The split is by exception type only, never by message text: :class:`PlanningError` and its subclasses
    (:class:`PartLeftFrameError`, :class:`UnreachableError`) are outcomes; a :class:`BackendError` wrapping one is one too.
    """
    if isinstance(exc, BackendError):
        return is_planning_outcome(exc.cause)
    return isinstance(exc, PlanningError)


class SceneClosedError(PartflowError, RuntimeError):
    """A simulator scene was used after :meth:`~partflow.interfaces.Scene.close`: a fault of the caller, not a planning
    outcome. Make a new scene with the suite's ``make_scene`` (or keep it open until its last use)."""


class BackendConflictError(UnknownBackendError):
    """Several distributions registered the same backend name of a role: the bare name picks none of them.

    Each stays usable under its qualified name ``distribution:name``; the message names every distribution (with its
    version) and says how to pick one in a config or with ``--set``.
    """

    def __init__(self, role: str, name: str, providers: list[str], qualified: list[str] | None = None) -> None:
        self.role = role
        self.name = name
        self.providers = list(providers)
        qualified = list(qualified or [])
        example = f" (e.g. [{role}] name = \"{qualified[0]}\" or --set {role}.name={qualified[-1]})" if qualified else ""
        super().__init__(f"{role} '{name}' is registered by {len(self.providers)} distributions: "
                         f"{', '.join(self.providers)}; pick one as distribution:name{example}")


class InputFileError(InputError):
    """An observation or video file (``partflow plan --observation``, the ``recorded`` generator) is missing,
    unreadable, or holds a field of the wrong name, dtype, shape or value. ``path`` and ``field`` name the culprit
    (``field`` is ``""`` for the file as a whole); the message says how to fix it (docs/observation-files.md)."""

    def __init__(self, path: str, field: str, problem: str) -> None:
        self.path = str(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}: field '{field}'" if field else self.path
        super().__init__(f"{where}: {problem}")


class DepthUnitsError(InputFileError):
    """A file's depth looks like millimetres (an integer image, or a median far beyond a tabletop's range); partflow
    reads metres. The message says to divide by 1000."""
