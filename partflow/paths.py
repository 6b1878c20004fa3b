"""Output folders: every command that takes ``--out DIR`` checks it here first, before anything slow runs."""

from __future__ import annotations

import os
from pathlib import Path

from partflow.errors import ConfigError


def prepare_out_dir(path: str | Path) -> Path:
    """Create the output folder ``path`` (and its parents) and return it.

    A path that is an existing file, that sits under a file, or that cannot be created or written (permissions, a
    read-only disk) is a :class:`~partflow.errors.ConfigError` that says which and what to pass instead.
    """
    out = Path(path)
    if str(path).strip() == "":
        raise ConfigError("--out is empty; pass an output directory, e.g. --out runs/demo")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is an existing file, not a directory; pass a directory path")
    for parent in out.parents:
        if parent.exists() and not parent.is_dir():
            raise ConfigError(f"--out {out} lies under {parent}, which is a file, not a directory; pass a directory "
                              "path")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except PermissionError:
        raise ConfigError(f"--out {out} cannot be created (permission denied); pass a directory you can write to") \
            from None
    except OSError as exc:
        raise ConfigError(f"--out {out} cannot be created: {exc.strerror or exc}; pass another directory") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out} is not writable (permission denied); pass a directory you can write to")
    return out
