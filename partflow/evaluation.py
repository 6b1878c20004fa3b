"""The benchmark harness behind ``partflow eval``: tasks x cameras x seeds, resumable, with JSON, markdown and a plot.

``DIR/results.json`` is rewritten atomically after every episode, so an interrupted run loses at most the episode in
flight, and running the same command again skips every finished episode. The overall score is the mean of the
task-camera success rates, as in the paper.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import statistics
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from partflow.config import ResolvedConfig, atomic_write_text, resolve_config
from partflow.errors import ConfigError

PERCEPTION_EXCLUDED = ("generate", "execute")
"""Stages outside the 'planning overhead' budget: video generation and execution."""


@dataclass(frozen=True)
class EpisodeKey:
    task: str
    camera: str
    seed: int


def parse_seeds(text: str) -> list[int]:
    """'0-24' -> 0..24; '0,3,5-7' -> [0, 3, 5, 6, 7]."""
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
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise ConfigError(f"bad seed list {text!r}: use e.g. 0-24 or 0,3,5-7") from None
    if not seeds or min(seeds) < 0:
        raise ConfigError(f"bad seed list {text!r}: needs non-negative seeds")
    return sorted(set(seeds))


# ----------------------------------------------------------------------------------------------------------------------
# running episodes (in this process or in worker processes)

_WORKER: dict[str, Any] = {}


def _worker_init(raw_config: dict[str, Any], overrides: list[str], threads: int | None = None) -> None:
    if threads is not None:  # before any backend imports a numeric library: N workers share the cores, not N x all
        for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(name, str(threads))
    from partflow.plugins import load_plugins
    from partflow.session import build_backends

    plugins = load_plugins()
    config = resolve_config(raw_config, plugins.registry, overrides)
    _WORKER.update(config=config, backends=build_backends(config, plugins.registry), scenes={})


def _run_one(key: EpisodeKey, max_replans: int) -> dict[str, Any]:
    from partflow.closed_loop import run_episode

    config: ResolvedConfig = _WORKER["config"]
    backends = _WORKER["backends"]
    scenes: dict[str, Any] = _WORKER["scenes"]
    if key.task not in scenes:
        scenes[key.task] = backends.suite.make_scene(key.task)
    scene = scenes[key.task]
    scene.reset(key.seed)
    return run_episode(backends, config, scene, key.task, key.camera, key.seed, max_replans=max_replans).to_dict()


def _progress(total: int, initial: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="episode", dynamic_ncols=True)


def evaluate(config: ResolvedConfig, raw_config: dict[str, Any], tasks: Sequence[str] | None,
             cameras: Sequence[str] | None, seeds: Sequence[int], out_dir: Path, *, max_replans: int = 10,
             workers: int = 1, progress: bool = True) -> dict[str, Any]:
    """Run every (task, camera, seed) not already in ``out_dir/results.json`` and rewrite the outputs."""
    from partflow.plugins import load_plugins
    from partflow.session import build_backends

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plugins = load_plugins()
    backends = build_backends(config, plugins.registry)
    if backends.suite is None:
        raise ConfigError("partflow eval needs a [suite] in the config")
    all_tasks = list(backends.suite.tasks)
    tasks = list(tasks or all_tasks)
    bad = [t for t in tasks if t not in all_tasks]
    if bad:
        raise ConfigError(f"unknown task(s) {', '.join(bad)}; the suite has {', '.join(all_tasks)}")
    probe = backends.suite.make_scene(tasks[0])
    all_cameras = list(probe.cameras)
    probe.close()
    cameras = list(cameras or all_cameras)
    bad = [c for c in cameras if c not in all_cameras]
    if bad:
        raise ConfigError(f"unknown camera(s) {', '.join(bad)}; the suite has {', '.join(all_cameras)}")

    results_path = out_dir / "results.json"
    episodes: list[dict[str, Any]] = []
    if results_path.exists():
        previous = load_results(results_path)
        if _without_run(previous.get("config")) != _without_run(config.to_dict()):
            raise ConfigError(f"{results_path} holds results of a different config; use another --out directory "
                              "(or delete it) to evaluate this one")
        episodes = previous["episodes"]
    done = {EpisodeKey(e["task"], e["camera"], e["seed"]) for e in episodes}
    todo = [EpisodeKey(t, c, s) for t in tasks for c in cameras for s in seeds if EpisodeKey(t, c, s) not in done]
    config.write(out_dir)

    meta = {"suite": config.backends["suite"].name, "oracles": config.oracles(), "max_replans": max_replans}

    def save() -> None:
        write_outputs(out_dir, {"config": config.to_dict(), **meta, "episodes": sort_episodes(episodes)})

    initial = len(done & set(_keys(tasks, cameras, seeds)))
    bar = _progress(initial + len(todo), initial, f"eval {out_dir.name}") if progress else None
    try:
        if workers <= 1:
            _WORKER.update(config=config, backends=backends, scenes={})
            for key in todo:
                episodes.append(_run_one(key, max_replans))
                save()
                _tick(bar, episodes)
        else:
            # spawn, not fork: a forked child inherits the parent's OpenGL/EGL context and hangs when it renders
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, mp_context=context,
                                     initargs=(raw_config, config.overrides,
                                               max(1, (os.cpu_count() or 1) // workers))) as pool:
                futures = [pool.submit(_run_one, key, max_replans) for key in todo]
                for future in as_completed(futures):
                    episodes.append(future.result())
                    save()
                    _tick(bar, episodes)
    finally:
        if bar is not None:
            bar.close()
        for scene in _WORKER.get("scenes", {}).values():
            scene.close()
        _WORKER.clear()
    save()
    return summarise(episodes)


def _without_run(config: dict[str, Any] | None) -> dict[str, Any]:
    """The part of a config that decides episode outcomes (the [run] section only names `plan`/`run`'s episode)."""
    return {k: v for k, v in (config or {}).items() if k != "run"}


def _keys(tasks: Iterable[str], cameras: Iterable[str], seeds: Iterable[int]) -> list[EpisodeKey]:
    return [EpisodeKey(t, c, s) for t in tasks for c in cameras for s in seeds]


def _tick(bar, episodes: list[dict[str, Any]]) -> None:
    if bar is None:
        return
    wins = sum(e["success"] for e in episodes)
    bar.set_postfix_str(f"success {wins}/{len(episodes)}")
    bar.update(1)


def sort_episodes(episodes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(episodes, key=lambda e: (e["task"], e["camera"], e["seed"]))


def load_results(path: Path) -> dict[str, Any]:
    """Read a results.json, with a clear error for a broken file."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read {path}: {exc}") from exc
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise ConfigError(f"{path} is not a partflow results file (no 'episodes' list)")
    return data


# ----------------------------------------------------------------------------------------------------------------------
# summaries and outputs


def summarise(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Success per task x camera, per task, overall (mean of task-camera rates), and median stage timings per plan."""
    cells: dict[tuple[str, str], list[bool]] = {}
    for e in episodes:
        cells.setdefault((e["task"], e["camera"]), []).append(bool(e["success"]))
    rates = {k: 100.0 * sum(v) / len(v) for k, v in cells.items()}
    tasks = sorted({t for t, _ in cells})
    cameras = sorted({c for _, c in cells})
    per_task = {t: statistics.fmean([rates[(t, c)] for c in cameras if (t, c) in rates]) for t in tasks}
    plans = [p for e in episodes for p in e.get("plan_timings", []) if p]
    stages = sorted({k for p in plans for k in p})
    median_stage = {s: statistics.median([p[s] for p in plans if s in p]) for s in stages}
    overhead = [sum(v for k, v in p.items() if not any(x in k for x in PERCEPTION_EXCLUDED)) for p in plans]
    plan_time = [sum(v for k, v in p.items() if "execute" not in k) for p in plans]
    return {
        "episodes": len(episodes),
        "successes": sum(bool(e["success"]) for e in episodes),
        "overall": statistics.fmean(rates.values()) if rates else 0.0,
        "per_task": per_task,
        "per_cell": {f"{t}/{c}": r for (t, c), r in sorted(rates.items())},
        "cameras": cameras,
        "plans": len(plans),
        "median_stage_s": median_stage,
        "median_planning_overhead_s": statistics.median(overhead) if overhead else None,
        "median_plan_s": statistics.median(plan_time) if plan_time else None,
        "median_replans": statistics.median([e["replans"] for e in episodes]) if episodes else None,
        "median_steps": statistics.median([e["steps"] for e in episodes]) if episodes else None,
    }


def ordered_tasks(tasks: Iterable[str], refs: dict[str, dict[str, float]]) -> list[str]:
    """Tasks in the order of the published tables (then alphabetical for tasks they do not list)."""
    order = list(next(iter(refs.values()), {}))
    return sorted(tasks, key=lambda t: (order.index(t) if t in order else len(order), t))


def write_outputs(out_dir: Path, results: dict[str, Any]) -> None:
    """results.json (atomic), results.md and success.png from the episode records."""
    from partflow.references import REFERENCES_BY_SUITE

    summary = summarise(results["episodes"])
    results = {**results, "summary": summary}
    atomic_write_text(out_dir / "results.json", json.dumps(results, indent=1) + "\n")
    refs = REFERENCES_BY_SUITE.get(results.get("suite", ""), {})
    atomic_write_text(out_dir / "results.md", render_markdown(results, summary, refs, out_dir.name))
    if summary["episodes"]:
        plot_success(out_dir / "success.png", summary, refs, out_dir.name)


def render_markdown(results: dict[str, Any], summary: dict[str, Any], refs: dict[str, dict[str, float]],
                    label: str) -> str:
    tasks = ordered_tasks(summary["per_task"], refs)
    cams = summary["cameras"]
    oracle = f" (ORACLE backends: {', '.join(results['oracles'])})" if results.get("oracles") else ""
    lines = [f"# {label}: {results.get('suite', '')} success rates (%){oracle}", "",
             f"{summary['episodes']} episodes, {summary['successes']} successes; overall = mean of the "
             f"{len(summary['per_cell'])} task-camera success rates; up to {results.get('max_replans')} replans.", ""]
    header = "| method | " + " | ".join(tasks) + " | overall |"
    lines += [header, "|" + "---|" * (len(tasks) + 2)]
    row = [f"{summary['per_task'][t]:.1f}" for t in tasks]
    lines.append(f"| **partflow ({label})** | " + " | ".join(row) + f" | **{summary['overall']:.1f}** |")
    for cam in cams:
        vals = [summary["per_cell"].get(f"{t}/{cam}") for t in tasks]
        cells = ["-" if v is None else f"{v:.1f}" for v in vals]
        lines.append(f"| &nbsp;&nbsp;camera {cam} | " + " | ".join(cells) + " | |")
    for name, ref in refs.items():
        cells = [f"{ref[t]:.1f}" if t in ref else "-" for t in tasks]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {ref.get('overall', float('nan')):.1f} |")
    lines += ["", "Median seconds per plan, by stage: "
              + ", ".join(f"{k} {v:.3f}" for k, v in summary["median_stage_s"].items()),
              "", "Median planning overhead per plan (all stages but video generation and execution): "
              + (f"{summary['median_planning_overhead_s']:.3f} s" if summary["median_planning_overhead_s"] is not None
                 else "n/a"),
              "Median plan time per plan (every stage but execution, video generation included): "
              + (f"{summary['median_plan_s']:.3f} s" if summary.get("median_plan_s") is not None else "n/a"),
              f"Median replans per episode: {summary['median_replans']}; median environment steps: "
              f"{summary['median_steps']}.", ""]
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
