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
    """The planner could not produce a plan (for example no point survived tracking and lifting)."""


class PartLeftFrameError(PlanningError):
    """The tracked part left the image, so its motion cannot be followed."""


class UnreachableError(PartflowError, RuntimeError):
    """An embodiment cannot reach a requested pose (inverse kinematics failed)."""


class DatasetError(PartflowError, ValueError):
    """A dataset or checkpoint file is missing, truncated, corrupt or does not match what reads it."""
