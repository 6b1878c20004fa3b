"""One worker's episodes: backends built once, one scene per task reused, the scene closed when the task is done.

Every executor of ``partflow eval`` (in-process, the local process pool, Ray) runs episodes through an
:class:`EpisodeRunner`, so a record never depends on where it ran.
"""

from __future__ import annotations

import ctypes
import gc
import os
from dataclasses import dataclass
from typing import Any

from partflow.config import ResolvedConfig, resolve_config
from partflow.interfaces import Scene
from partflow.session import Backends, build_backends

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass(frozen=True, order=True)
class EpisodeKey:
    """Which episode: a task of the suite, a camera, a seed."""

    task: str
    camera: str
    seed: int


def limit_threads(threads: int | None) -> None:
    """Before any backend imports a numeric library: N workers share the cores, not N x all of them."""
    if threads is not None:
        for name in THREAD_VARIABLES:
            os.environ.setdefault(name, str(threads))


def release_memory() -> None:
    """Collect garbage and hand freed heap back to the OS (glibc's ``malloc_trim``; a no-op elsewhere).

    A closed simulator scene frees its memory inside the process, but glibc keeps the freed pages: without the trim a
    worker's resident memory still creeps up task after task (measured by ``scripts/eval_memory.py``).
    """
    gc.collect()
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    trim = getattr(libc, "malloc_trim", None)
    if trim is not None:
        trim(0)


def current_rss_mb() -> float | None:
    """This process's resident memory now (not its peak), in MB; None where /proc is not available."""
    try:
        with open("/proc/self/statm") as f:
            resident_pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class EpisodeRunner:
    """Runs episodes of one config; holds one open scene at a time, the current task's, and reuses it.

    Executors hand a worker its episodes sorted by task, so a task's scene is closed as soon as the worker moves on to
    the next task: memory stays flat over a long evaluation instead of growing by one scene per task.
    """

    def __init__(self, config: ResolvedConfig, backends: Backends) -> None:
        self.config = config
        self.backends = backends
        self._task: str | None = None
        self._scene: Scene | None = None

    @classmethod
    def from_raw(cls, raw_config: dict[str, Any], overrides: list[str], threads: int | None = None) -> EpisodeRunner:
        """Load the plugins and build the backends in this (worker) process."""
        limit_threads(threads)
        from partflow.plugins import load_plugins

        plugins = load_plugins()
        config = resolve_config(raw_config, plugins.registry, overrides)
        return cls(config, build_backends(config, plugins.registry))

    def scene(self, task: str) -> Scene:
        """The scene of ``task``: the open one when it is the same task, else the previous is closed and a new made."""
        if self._task != task:
            self.close()
            self._scene = self.backends.suite.make_scene(task, self.backends.embodiment)
            self._task = task
        return self._scene

    def run(self, key: EpisodeKey, max_replans: int) -> dict[str, Any]:
        """Reset the task's scene with the seed and run one closed-loop episode; returns its results.json record.

        A backend error is inside the record (``status = "error"``), never raised: the caller decides whether to stop.
        """
        from partflow.closed_loop import EpisodeResult, run_episode
        from partflow.guard import running

        try:
            with running(self.backends.suite):
                scene = self.scene(key.task)
                scene.reset(key.seed)
        except Exception as exc:  # noqa: BLE001 - a suite that cannot make or reset the scene errs the episode
            self.close()
            result = EpisodeResult.errored(key.task, key.camera, key.seed, exc)
        else:
            result = run_episode(self.backends, self.config, scene, key.task, key.camera, key.seed,
                                 max_replans=max_replans)
        record = result.to_dict()
        record["backends"] = self.backends.provenance()
        record["rss_mb"] = current_rss_mb()
        return record

    def close(self) -> None:
        """Close the open scene (idempotent)."""
        scene, self._scene, self._task = self._scene, None, None
        if scene is not None:
            scene.close()
            del scene
            release_memory()
