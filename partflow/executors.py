"""Where ``partflow eval`` runs its episodes: in this process, in a local process pool, or on Ray.

An executor takes the episodes still to run and yields their records as they finish; only the driver writes
results.json. Every executor runs episodes through :class:`~partflow.episodes.EpisodeRunner`, so the records are the
same wherever they ran. Stopping early (the driver stops iterating, then calls :meth:`Executor.close`) cancels the
episodes not yet started.
"""

from __future__ import annotations

import multiprocessing
import os
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from partflow.config import ResolvedConfig
from partflow.episodes import EpisodeKey, EpisodeRunner
from partflow.session import Backends

EXECUTORS = ("local", "ray")
"""``partflow eval --executor`` choices: the local pool (``--workers N``; in-process at 1) and Ray."""


class Executor(ABC):
    """Runs episodes and yields their results.json records as they finish (in any order)."""

    @abstractmethod
    def run(self, todo: Sequence[EpisodeKey], max_replans: int) -> Iterator[dict[str, Any]]: ...

    @abstractmethod
    def close(self) -> None:
        """Release workers and scenes; episodes not yet started are cancelled (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InProcessExecutor(Executor):
    """Episodes one after another in this process, on backends the driver already built."""

    def __init__(self, config: ResolvedConfig, backends: Backends) -> None:
        self.runner = EpisodeRunner(config, backends)

    def run(self, todo: Sequence[EpisodeKey], max_replans: int) -> Iterator[dict[str, Any]]:
        for key in sorted(todo):
            yield self.runner.run(key, max_replans)

    def close(self) -> None:
        self.runner.close()


_RUNNER: EpisodeRunner | None = None
"""The worker process's runner (a pool initializer builds it once per process)."""


def _pool_init(raw_config: dict[str, Any], overrides: list[str], threads: int) -> None:
    global _RUNNER
    _RUNNER = EpisodeRunner.from_raw(raw_config, overrides, threads)


def _pool_run(key: EpisodeKey, max_replans: int) -> dict[str, Any]:
    return _RUNNER.run(key, max_replans)


class LocalPoolExecutor(Executor):
    """``workers`` spawned processes on this machine, each with its own backends and one open scene at a time."""

    def __init__(self, raw_config: dict[str, Any], overrides: list[str], workers: int) -> None:
        # spawn, not fork: a forked child inherits the parent's OpenGL/EGL context and hangs when it renders
        context = multiprocessing.get_context("spawn")
        threads = max(1, (os.cpu_count() or 1) // workers)
        self.pool = ProcessPoolExecutor(max_workers=workers, initializer=_pool_init, mp_context=context,
                                        initargs=(raw_config, list(overrides), threads))

    def run(self, todo: Sequence[EpisodeKey], max_replans: int) -> Iterator[dict[str, Any]]:
        # sorted by task: the workers move through the tasks together, each closing a task's scene as it moves on
        futures = [self.pool.submit(_pool_run, key, max_replans) for key in sorted(todo)]
        for future in as_completed(futures):
            yield future.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
