"""``partflow eval --executor ray``: episodes on Ray actors, on this machine or on a cluster (``--address``).

Each actor holds an :class:`~partflow.episodes.EpisodeRunner` (backends built once, one open scene reused per task), so
its records are the same as the local executors'. The driver keeps the queue: an idle actor gets the next episode of
the task it already has open, and only when that task is used up does it move on (to a task nobody holds yet, else it
shares the task with the most episodes left), so a scene is built about once per task and actor.

``ray`` is imported here only when a :class:`RayExecutor` is made: the core imports without it.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
import tempfile
from collections import deque
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from partflow.episodes import EpisodeKey, EpisodeRunner
from partflow.errors import ConfigError, PluginError
from partflow.executors import Executor

SOCKET_LIMIT = 107
"""Longest AF_UNIX socket path on Linux, in bytes (Ray refuses longer ones)."""
SOCKET_SUFFIX = 64
"""The most Ray appends to its temp dir for a socket: ``/session_2026-12-17_16-22-55_880967_<pid, up to 7
digits>/sockets/plasma_store``."""
ANSI = re.compile(r"\x1b\[[0-9;]*m")
"""Ray colours the names in its messages; a PluginError's message is plain text."""
OBJECT_STORE_BYTES = 128 * 2**20
"""A local Ray's shared-memory object store: records are a few kB, so the default (30% of RAM) would only be wasted."""


class _EpisodeActor:
    """A Ray actor's body: one :class:`EpisodeRunner`, built in the actor's own process."""

    def __init__(self, raw_config: dict[str, Any], overrides: list[str], threads: int) -> None:
        # Ray reports an exception of an actor's __init__ only as text inside its "actor died" error: keep it and
        # raise it from run(), where Ray hands the driver the exception itself
        self.runner: EpisodeRunner | None = None
        self.build_error: Exception | None = None
        try:
            self.runner = EpisodeRunner.from_raw(raw_config, overrides, threads)
        except Exception as exc:  # noqa: BLE001 - re-raised by run()
            self.build_error = exc

    def run(self, key: EpisodeKey, max_replans: int) -> dict[str, Any]:
        if self.runner is None:
            raise self.build_error
        return self.runner.run(key, max_replans)


def ray_temp_dir(temp_dir: Path) -> tuple[Path, bool]:
    """Where a local Ray puts its sessions, sockets and logs: ``temp_dir`` if its socket paths fit, else a new short
    folder in the system temp folder (or /tmp). Returns the folder and whether it is a fresh one to delete at close."""
    temp_dir = Path(temp_dir).expanduser().resolve()
    if len(os.fsencode(temp_dir)) + SOCKET_SUFFIX <= SOCKET_LIMIT:
        temp_dir.mkdir(parents=True, exist_ok=True)
        return temp_dir, False
    base = tempfile.gettempdir()
    if len(os.fsencode(base)) + 16 + SOCKET_SUFFIX > SOCKET_LIMIT:  # a deep TMPDIR would not fit either
        base = "/tmp"
    return Path(tempfile.mkdtemp(prefix="pf-ray-", dir=base)), True


def _local_ray_environment() -> None:
    """Environment for a Ray this process starts, set before ``ray.init`` so Ray's own processes inherit it.

    Ray's token authentication would otherwise write a new token into ~/.ray/auth_token; a token in the environment
    keeps the home folder untouched. Ray's C++ side caches the first token it reads, so it is made once per process
    (``setdefault``: a token or token file the user set wins). Usage statistics stay off: nothing here reports home.
    Ray runs its workers at niceness 15, which on a shared machine puts every episode behind the other users'
    processes (the local pool runs at 0): its workers here run at 0 too.
    """
    if "RAY_AUTH_TOKEN_PATH" not in os.environ:
        os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_worker_niceness", "0")


def _error_text(exc: BaseException) -> str:
    """The actionable part of a Ray exception, without its traceback: the worker's own exception for a task error,
    the exception line for an actor whose ``__init__`` failed, else the reason Ray gives for the death."""
    from ray.exceptions import RayActorError, RayTaskError

    if isinstance(exc, RayTaskError) and isinstance(exc.cause, BaseException):
        return f"{type(exc.cause).__name__}: {exc.cause}"
    lines = [line for line in ANSI.sub("", str(exc)).splitlines() if line.strip()]
    if isinstance(exc, RayActorError) and exc.actor_init_failed and lines:
        # the creation task's traceback ends with its exception; an import error here is a node without partflow
        return f"the actor could not be created: {lines[-1].strip()} (is partflow installed alike on every Ray node?)"
    # an actor death reads "The actor died ...", tab-indented ids, then the reason (worker exit type, OOM ...)
    return " ".join(line.strip() for line in lines if line[0] != "\t") or type(exc).__name__


class RayExecutor(Executor):
    """``workers`` Ray actors, each with its own backends and one open scene per task.

    With ``address`` it connects to a running cluster (``ray start --head`` on the head node); without it, it starts a
    local Ray of ``workers`` CPUs whose sessions and logs go to ``temp_dir`` (a short folder under /tmp instead when
    ``temp_dir`` is too deep for Ray's Unix sockets). Worker output goes to Ray's log files, not to this terminal.
    """

    def __init__(self, raw_config: dict[str, Any], overrides: list[str], workers: int, address: str | None,
                 temp_dir: Path) -> None:
        if workers < 1:
            raise ConfigError(f"--workers must be at least 1 for the Ray executor, got {workers}")
        import ray

        self._ray = ray
        self._started = False
        self.temp_dir: Path | None = None
        """The local Ray's sessions and logs (None on a cluster); kept after a worker failure, to read its logs."""
        self._delete_temp_dir = False
        self._actors: list[Any] = []
        self._in_flight: dict[Any, tuple[int, EpisodeKey]] = {}
        if ray.is_initialized():  # a Ray this process already runs (a notebook, a test): use it, leave it running
            threads = 1
        elif address:
            try:
                ray.init(address=address, log_to_driver=False, logging_level="ERROR")
            except Exception as exc:  # noqa: BLE001 - unreachable, refused, a wrong token: all say "check the address"
                raise ConfigError(f"cannot connect to the Ray cluster at {address!r} ({_error_text(exc)}); start it "
                                  "with `ray start --head` on the head node and pass its <host>:6379") from None
            self._started = True
            threads = 1  # a cluster's worker runs one episode per CPU: scale with --workers, not with threads
        else:
            self.temp_dir, self._delete_temp_dir = ray_temp_dir(temp_dir)
            _local_ray_environment()
            try:
                ray.init(num_cpus=workers, include_dashboard=False, _temp_dir=str(self.temp_dir),
                         object_store_memory=OBJECT_STORE_BYTES, log_to_driver=False, logging_level="ERROR")
            except Exception as exc:  # noqa: BLE001 - whatever stops Ray from starting is reported as Ray's failure
                raise PluginError(f"Ray did not start locally ({_error_text(exc)}); its logs are under "
                                  f"{self.temp_dir}") from None
            self._started = True
            threads = max(1, (os.cpu_count() or 1) // workers)
        try:
            self._check_cpus(workers)
            # Ray sets OMP_NUM_THREADS=1 in an actor of one CPU; the runner's thread limit only fills unset variables,
            # so the local executors' cores-per-worker share is passed through the actor's environment
            env = {name: str(threads) for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
            actor = ray.remote(_EpisodeActor).options(num_cpus=1, max_restarts=0, runtime_env={"env_vars": env})
            self._actors = [actor.remote(raw_config, list(overrides), threads) for _ in range(workers)]
        except BaseException:
            self.close()
            raise

    def _check_cpus(self, workers: int) -> None:
        """Each actor holds one CPU: a cluster with fewer would leave actors waiting forever."""
        cpus = int(self._ray.cluster_resources().get("CPU", 0))
        if cpus < workers:
            raise ConfigError(f"the Ray cluster has {cpus} CPU(s) but --workers {workers} needs one per worker; "
                              f"use --workers {max(cpus, 1)} or add nodes with `ray start --address=<head>:6379`")

    def run(self, todo: Sequence[EpisodeKey], max_replans: int) -> Iterator[dict[str, Any]]:
        """Yield each episode's record as its actor finishes it; an actor that dies or raises is a PluginError."""
        ray = self._ray
        queues: dict[str, deque[EpisodeKey]] = {}
        for key in sorted(todo):
            queues.setdefault(key.task, deque()).append(key)
        holding: dict[int, str] = {}  # actor -> the task whose scene it has open

        def dispatch(index: int) -> None:
            task = holding.get(index)
            if task not in queues:
                left = [t for t in queues if t not in holding.values()] or sorted(queues, key=lambda t: -len(queues[t]))
                if not left:
                    return
                task = holding[index] = left[0]
            key = queues[task].popleft()
            if not queues[task]:
                del queues[task]
            self._in_flight[self._actors[index].run.remote(key, max_replans)] = (index, key)

        for index in range(len(self._actors)):
            dispatch(index)
        while self._in_flight:
            (ref,), _ = ray.wait(list(self._in_flight), num_returns=1)
            index, key = self._in_flight.pop(ref)
            try:
                record = ray.get(ref)
            except ray.exceptions.RayError as exc:
                raise self._failure(index, key, exc) from None
            dispatch(index)
            yield record

    def _failure(self, index: int, key: EpisodeKey, exc: BaseException) -> PluginError:
        what = "died" if isinstance(exc, self._ray.exceptions.RayActorError) else "raised"
        logs = f"; Ray's logs are under {self.temp_dir / 'session_latest' / 'logs'}" if self.temp_dir else ""
        self._delete_temp_dir = False  # keep the logs that explain it
        return PluginError(f"Ray worker {index} {what} while running {key.task} / {key.camera} / seed {key.seed}: "
                           f"{_error_text(exc)}{logs}")

    def close(self) -> None:
        """Cancel the episodes in flight, end the actors, and stop Ray if this executor started it (idempotent)."""
        ray = self._ray
        # an actor that is already dead refuses both: nothing to end, and close() must not hide the error that ended it
        for ref in self._in_flight:
            with contextlib.suppress(ray.exceptions.RayError, ValueError):
                ray.cancel(ref, force=False)
        self._in_flight.clear()
        for actor in self._actors:
            with contextlib.suppress(ray.exceptions.RayError, ValueError):
                ray.kill(actor)  # ends the actor's process, its scene and renderer with it
        self._actors = []
        if self._started:
            ray.shutdown()
            self._started = False
        self._remove_temp_dir()

    def _remove_temp_dir(self) -> None:
        if self._delete_temp_dir and self.temp_dir is not None:
            shutil.rmtree(self.temp_dir, ignore_errors=True)
            self._delete_temp_dir = False
