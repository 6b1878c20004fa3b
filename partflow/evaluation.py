"""The benchmark harness behind ``partflow eval``: tasks x cameras x seeds, resumable, with JSON, markdown and a plot.

``DIR/results.json`` is rewritten atomically after every episode, so an interrupted run loses at most the episode in
flight, and running the same command again skips every finished episode. The overall score is the mean of the
task-camera success rates, as in the paper.
"""

from __future__ import annotations

import json
import statistics
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from partflow.config import ResolvedConfig, atomic_write_text
from partflow.episodes import EpisodeKey
from partflow.errors import ConfigError, EpisodeError
from partflow.executors import EXECUTORS, Executor, InProcessExecutor, LocalPoolExecutor
from partflow.failures import failure_counts, failure_table
from partflow.guard import running
from partflow.params import SEED_MAX
from partflow.results import check_records, episode_status, load_results, run_labels
from partflow.session import Backends

MAX_SEEDS = 100_000
"""The most seeds one command takes (the paper's protocol uses 25)."""

PERCEPTION_EXCLUDED = ("generate", "execute", "transit")
"""Stages left out of the planning overhead: generation and execution, and transit planning (reported on its own)."""
"""Stages outside the 'planning overhead' budget: video generation and execution."""


def parse_seeds(text: str) -> list[int]:
    """'0-24' -> 0..24; '0,3,5-7' -> [0, 3, 5, 6, 7]. Seeds are 32-bit (the simulators' limit), at most
    ``MAX_SEEDS`` of them, checked before a range is expanded."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                if hi > SEED_MAX or hi - lo + 1 + len(seeds) > MAX_SEEDS:
                    raise ConfigError(f"bad seed list {text!r}: seeds go up to {SEED_MAX}, at most {MAX_SEEDS} of "
                                      "them in one command")
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
                if seeds[-1] > SEED_MAX or len(seeds) > MAX_SEEDS:
                    raise ConfigError(f"bad seed list {text!r}: seeds go up to {SEED_MAX}, at most {MAX_SEEDS} of "
                                      "them in one command")
        except ConfigError:
            raise
        except ValueError:
            raise ConfigError(f"bad seed list {text!r}: use e.g. 0-24 or 0,3,5-7") from None
    if not seeds or min(seeds) < 0:
        raise ConfigError(f"bad seed list {text!r}: needs non-negative seeds")
    return sorted(set(seeds))


# ----------------------------------------------------------------------------------------------------------------------
# running episodes


def _progress(total: int, initial: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="episode", dynamic_ncols=True)


def make_executor(kind: str, config: ResolvedConfig, raw_config: dict[str, Any], backends: Backends, workers: int,
                  out_dir: Path, address: str | None = None) -> Executor:
    """The executor ``partflow eval --executor KIND`` runs on (the local pool is in-process at one worker)."""
    if kind == "local":
        if address:
            raise ConfigError("--address names a Ray cluster; it needs --executor ray")
        if workers <= 1:
            return InProcessExecutor(config, backends)
        return LocalPoolExecutor(raw_config, config.overrides, workers)
    if kind == "ray":
        from partflow.ray_executor import RayExecutor

        return RayExecutor(raw_config, config.overrides, workers, address, out_dir / ".ray")
    raise ConfigError(f"unknown executor {kind!r}; executors: {', '.join(EXECUTORS)}")


def _episode_axes(backends: Backends, tasks: Sequence[str] | None,
                  cameras: Sequence[str] | None) -> tuple[list[str], list[str]]:
    """The tasks and cameras to run, checked against the suite's (named errors list the known ones)."""
    if backends.suite is None:
        raise ConfigError("partflow eval needs a [suite] in the config")
    if backends.embodiment is None:
        raise ConfigError("partflow eval runs closed-loop episodes: it needs an [embodiment] in the config")
    all_tasks = list(backends.suite.tasks)
    tasks = list(tasks or all_tasks)
    bad = [t for t in tasks if t not in all_tasks]
    if bad:
        raise ConfigError(f"unknown task(s) {', '.join(bad)}; the suite has {', '.join(all_tasks)}")
    with running(backends.suite):
        probe = backends.suite.make_scene(tasks[0])
        try:
            defaults, all_cameras = list(probe.cameras), list(probe.all_cameras)
        finally:
            probe.close()
    cameras = list(cameras or defaults)  # the protocol's cameras unless others the scene renders are named
    bad = [c for c in cameras if c not in all_cameras]
    if bad:
        raise ConfigError(f"unknown camera(s) {', '.join(bad)}; the suite has {', '.join(all_cameras)}")
    return tasks, cameras


def _previous_episodes(results_path: Path, config: ResolvedConfig) -> list[dict[str, Any]]:
    """The checked records of an earlier run of the same config in this folder (bad ones dropped with a warning)."""
    if not results_path.exists():
        return []
    previous = load_results(results_path)
    if _without_run(previous.get("config")) != _without_run(config.to_dict()):
        raise ConfigError(f"{results_path} holds results of a different config; use another --out directory "
                          "(or delete it) to evaluate this one")
    checked = check_records(previous["episodes"])
    for message in checked.dropped:
        warn(f"warning: {results_path}: dropped {message}; the episode will be rerun")
    return checked.episodes


def warn(message: str) -> None:
    """A line on stderr that does not break a progress bar."""
    from tqdm import tqdm

    tqdm.write(message, file=sys.stderr)


def evaluate(config: ResolvedConfig, raw_config: dict[str, Any], tasks: Sequence[str] | None,
             cameras: Sequence[str] | None, seeds: Sequence[int], out_dir: Path, *, max_replans: int = 10,
             workers: int = 1, progress: bool = True, keep_going: bool = False, executor: str = "local",
             address: str | None = None) -> dict[str, Any]:
    """Run every (task, camera, seed) not already done in ``out_dir/results.json`` and rewrite the outputs.

    An episode that errors (a backend fault, see :mod:`partflow.closed_loop`) is printed on stderr when it happens and
    recorded with ``status = "error"``; the evaluation stops there with :class:`~partflow.errors.EpisodeError` unless
    ``keep_going``, in which case it runs the rest and raises at the end. A resume reruns errored episodes, never
    failed ones.
    """
    from partflow.plugins import load_plugins
    from partflow.session import build_backends

    if max_replans < 0 or workers < 1:
        raise ConfigError(f"max_replans must be >= 0 and workers >= 1, got {max_replans} and {workers}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    backends = build_backends(config, load_plugins().registry)
    backends.check_pairing()  # an embodiment that cannot run in this suite fails here, before any episode
    tasks, cameras = _episode_axes(backends, tasks, cameras)
    episodes = _previous_episodes(out_dir / "results.json", config)
    done = {_key(e) for e in episodes if episode_status(e) != "error"}
    wanted = _keys(tasks, cameras, seeds)
    todo = [key for key in wanted if key not in done]
    rerun = set(todo)
    episodes = [e for e in episodes if _key(e) not in rerun]  # an errored record is replaced by its rerun
    config.write(out_dir)
    meta = {"suite": config.backends["suite"].name, "oracles": config.oracles(), "hybrids": backends.hybrids(),
            "max_replans": max_replans}

    def save() -> None:
        write_outputs(out_dir, {"config": config.to_dict(), **meta, "episodes": sort_episodes(episodes)})

    errors: list[dict[str, Any]] = []
    bar = _progress(len(wanted), len(wanted) - len(todo), f"eval {out_dir.name}") if progress else None
    try:
        with make_executor(executor, config, raw_config, backends, workers, out_dir, address) as pool:
            for record in pool.run(todo, max_replans):
                episodes.append(record)
                save()
                _tick(bar, episodes)
                if episode_status(record) == "error":
                    errors.append(record)
                    warn(f"error: {_episode_name(record)}: {record['error']['message']}")
                    if not keep_going:
                        break
    finally:
        if bar is not None:
            bar.close()
    save()
    if errors:
        first = errors[0]
        more = "" if keep_going else " (stopped there; --keep-going records errors and runs the rest)"
        raise EpisodeError(f"{len(errors)} episode(s) errored{more}; first: {_episode_name(first)}: "
                           f"{first['error']['message']}. A backend error is not a robot failure: fix it and rerun the "
                           "same command, which reruns the errored episodes.")
    return summarise(episodes)


def _key(record: dict[str, Any]) -> EpisodeKey:
    return EpisodeKey(record["task"], record["camera"], record["seed"])


def _episode_name(record: dict[str, Any]) -> str:
    return f"{record['task']}/{record['camera']}/seed {record['seed']}"


def _without_run(config: dict[str, Any] | None) -> dict[str, Any]:
    """The part of a config that decides episode outcomes (the [run] section only names `plan`/`run`'s episode, and
    the sub-tables kept for unselected backends are not used)."""
    return {k: {key: x for key, x in v.items() if not isinstance(x, dict)} if isinstance(v, dict) else v
            for k, v in (config or {}).items() if k != "run"}


def _keys(tasks: Iterable[str], cameras: Iterable[str], seeds: Iterable[int]) -> list[EpisodeKey]:
    return [EpisodeKey(t, c, s) for t in tasks for c in cameras for s in seeds]


def _tick(bar, episodes: list[dict[str, Any]]) -> None:
    if bar is None:
        return
    wins = sum(e["success"] for e in episodes)
    errored = sum(episode_status(e) == "error" for e in episodes)
    bar.set_postfix_str(f"success {wins}/{len(episodes)}" + (f", ERRORS {errored}" if errored else ""))
    bar.update(1)


def sort_episodes(episodes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(episodes, key=lambda e: (e["task"], e["camera"], e["seed"]))


# ----------------------------------------------------------------------------------------------------------------------
# summaries and outputs


def summarise(episodes: list[dict[str, Any]], separate: Iterable[str] = ()) -> dict[str, Any]:
    """Success per task x camera, per task, overall (mean of task-camera rates), errored episodes (they count as no
    success: a crash is not a success), and median stage timings per plan. With ``separate`` (tasks a published
    protocol leaves out of its overall), also ``overall_without``: the overall of the other tasks' cells."""
    cells: dict[tuple[str, str], list[bool]] = {}
    for e in episodes:
        cells.setdefault((e["task"], e["camera"]), []).append(bool(e["success"]))
    rates = {k: 100.0 * sum(v) / len(v) for k, v in cells.items()}
    left_out = sorted(set(separate))  # a run may leave them out itself: its overall is then this one
    kept = [r for (t, _), r in rates.items() if t not in left_out]
    tasks = sorted({t for t, _ in cells})
    cameras = sorted({c for _, c in cells})
    per_task = {t: statistics.fmean([rates[(t, c)] for c in cameras if (t, c) in rates]) for t in tasks}
    plans = [p for e in episodes for p in e.get("plan_timings", []) if p]
    stages = sorted({k for p in plans for k in p})
    median_stage = {s: statistics.median([p[s] for p in plans if s in p]) for s in stages}
    overhead = [sum(v for k, v in p.items() if not any(x in k for x in PERCEPTION_EXCLUDED)) for p in plans]
    plan_time = [sum(v for k, v in p.items() if k not in ("execute", "transit")) for p in plans]
    transit = [p["transit"] for p in plans if "transit" in p]
    errors_per_task: dict[str, int] = {}
    for e in episodes:
        if episode_status(e) == "error":
            errors_per_task[e["task"]] = errors_per_task.get(e["task"], 0) + 1
    return {
        "episodes": len(episodes),
        "successes": sum(bool(e["success"]) for e in episodes),
        "errors": sum(errors_per_task.values()),
        "errors_per_task": errors_per_task,
        "overall": statistics.fmean(rates.values()) if rates else 0.0,
        "reported_separately": left_out,
        "overall_without": statistics.fmean(kept) if left_out and kept else None,
        "per_task": per_task,
        "per_cell": {f"{t}/{c}": r for (t, c), r in sorted(rates.items())},
        "cameras": cameras,
        "plans": len(plans),
        "median_stage_s": median_stage,
        "median_planning_overhead_s": statistics.median(overhead) if overhead else None,
        "transits": len(transit),
        "median_transit_planning_s": statistics.median(transit) if transit else None,
        "median_plan_s": statistics.median(plan_time) if plan_time else None,
        "median_replans": statistics.median([e["replans"] for e in episodes]) if episodes else None,
        "median_steps": statistics.median([e["steps"] for e in episodes]) if episodes else None,
    }


def ordered_tasks(tasks: Iterable[str], refs: dict[str, dict[str, float]]) -> list[str]:
    """Tasks in the order of the published tables (then alphabetical for tasks they do not list)."""
    order = list(next(iter(refs.values()), {}))
    return sorted(tasks, key=lambda t: (order.index(t) if t in order else len(order), t))


def write_outputs(out_dir: Path, results: dict[str, Any]) -> None:
    """results.json (atomic), results.md, success.png and (when any failed) failures.png from the episode records."""
    from partflow.failures import plot_failures
    from partflow.references import REFERENCES_BY_SUITE, REPORTED_SEPARATELY

    summary = summarise(results["episodes"], REPORTED_SEPARATELY.get(results.get("suite", ""), ()))
    results = {**results, "summary": summary}
    atomic_write_text(out_dir / "results.json", json.dumps(results, indent=1) + "\n")
    refs = REFERENCES_BY_SUITE.get(results.get("suite", ""), {})
    atomic_write_text(out_dir / "results.md", render_markdown(results, summary, refs, out_dir.name))
    if summary["episodes"]:
        plot_success(out_dir / "success.png", summary, refs, out_dir.name)
    counts = failure_counts(results["episodes"])
    if counts:
        plot_failures(out_dir / "failures.png", counts, ordered_tasks(summary["per_task"], refs), out_dir.name)


def render_markdown(results: dict[str, Any], summary: dict[str, Any], refs: dict[str, dict[str, float]],
                    label: str) -> str:
    tasks = ordered_tasks(summary["per_task"], refs)
    cams = summary["cameras"]
    lines = [f"# {label}: {results.get('suite', '')} success rates (%){run_labels(results, 'ORACLE backends')}", "",
             f"{summary['episodes']} episodes, {summary['successes']} successes, {summary.get('errors', 0)} errored "
             f"(a backend error, counted as no success); overall = mean of the {len(summary['per_cell'])} task-camera "
             f"success rates; up to {results.get('max_replans')} replans.", ""]
    header = "| method | " + " | ".join(tasks) + " | overall | errored episodes |"
    lines += [header, "|" + "---|" * (len(tasks) + 3)]
    row = [f"{summary['per_task'][t]:.1f}" for t in tasks]
    lines.append(f"| **partflow ({label})** | " + " | ".join(row) + f" | **{summary['overall']:.1f}** | "
                 f"{summary.get('errors', 0)} |")
    if summary.get("overall_without") is not None:
        ran = "" if any(t in summary["per_task"] for t in summary["reported_separately"]) else " (not run)"
        lines.append(f"| **overall without {', '.join(summary['reported_separately'])}**{ran} (the published "
                     "protocol) | " + " | ".join("(left out)" if t in summary["reported_separately"] else "" for t in tasks)
                     + f" | **{summary['overall_without']:.1f}** | |")
    for cam in cams:
        vals = [summary["per_cell"].get(f"{t}/{cam}") for t in tasks]
        cells = ["-" if v is None else f"{v:.1f}" for v in vals]
        lines.append(f"| &nbsp;&nbsp;camera {cam} | " + " | ".join(cells) + " | | |")
    errors = summary.get("errors_per_task", {})
    if errors:
        lines.append("| &nbsp;&nbsp;errored episodes | " + " | ".join(str(errors.get(t, 0)) for t in tasks) + " | | |")
    for name, ref in refs.items():
        cells = [f"{ref[t]:.1f}" if t in ref else "-" for t in tasks]
        overall = f"{ref['overall']:.1f}" if "overall" in ref else "-"  # a paper may give per-task rates only
        if "overall_without" in ref:
            overall += f" ({ref['overall_without']:.1f} without {', '.join(summary['reported_separately'])})"
        lines.append(f"| {name} (published) | " + " | ".join(cells) + f" | {overall} | |")
    lines += ["", "Median seconds per plan, by stage: "
              + ", ".join(f"{k} {v:.3f}" for k, v in summary["median_stage_s"].items()),
              "", "Median planning overhead per plan (all stages but video generation and execution): "
              + (f"{summary['median_planning_overhead_s']:.3f} s" if summary["median_planning_overhead_s"] is not None
                 else "n/a"),
              "Median plan time per plan (every stage but execution, video generation included): "
              + (f"{summary['median_plan_s']:.3f} s" if summary.get("median_plan_s") is not None else "n/a"),
              f"Median replans per episode: {summary['median_replans']}; median environment steps: "
              f"{summary['median_steps']}.", ""]
    lines += failure_table(failure_counts(results["episodes"]), tasks)
    return "\n".join(lines)


def plot_success(path: Path, summary: dict[str, Any], refs: dict[str, dict[str, float]], label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from partflow.viz import save_figure

    tasks = ordered_tasks(summary["per_task"], refs)
    series = [(f"partflow ({label})", [summary["per_task"][t] for t in tasks])]
    series += [(name, [ref.get(t, np.nan) for t in tasks]) for name, ref in refs.items()]
    x = np.arange(len(tasks))
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(tasks) + 2), 4), dpi=90)
    for i, (name, vals) in enumerate(series):
        ax.bar(x + (i - (len(series) - 1) / 2) * width, vals, width, label=name)
    ax.set_xticks(x, tasks, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"{label}: overall {summary['overall']:.1f}% over {summary['episodes']} episodes", fontsize=10)
    ax.legend(fontsize=7, ncols=2)
    save_figure(fig, path)
