"""The local process pool against Ray: wall time of the same `partflow eval`, and whether the records agree.

Runs ``partflow eval`` twice from empty folders, with ``--executor local`` and ``--executor ray`` at the same
``--workers`` (11 Meta-World tasks x camera corner x seeds 0-1 = 22 oracle episodes by default), and compares every
episode's (success, steps, replans, status). Writes ``OUT/executors.json`` and ``OUT/executors.md`` with the wall
times (the whole command: Ray's start-up is part of Ray's), the load average before and after each run (CPU timings
swing when other processes share the cores), and the episodes that differ. Exits 1 when the records differ.

    python scripts/compare_executors.py --set planner.reach_budget_s=600 --out results/eval-executors
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from partflow.config import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]

EXECUTORS = ("local", "ray")
COMPARED = ("success", "steps", "replans", "status")


def run_eval(args: argparse.Namespace, executor: str, eval_dir: Path) -> dict[str, Any]:
    """One ``partflow eval`` from an empty folder: its exit code, wall seconds, load averages and records."""
    if eval_dir.exists():  # a leftover would be resumed, not rerun, and the wall time would mean nothing
        shutil.rmtree(eval_dir)
    cmd = [str(Path(sys.executable).with_name("partflow")), "eval", "--config", args.config, "--cameras", args.camera,
           "--seeds", args.seeds, "--workers", str(args.workers), "--executor", executor, "--no-progress",
           "--out", str(eval_dir)]
    if args.tasks:
        cmd += ["--tasks", args.tasks]
    for override in args.set:
        cmd += ["--set", override]
    load_before = os.getloadavg()
    start = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "MUJOCO_GL": "egl"})
    wall = time.perf_counter() - start
    load_after = os.getloadavg()
    shutil.rmtree(eval_dir / ".ray", ignore_errors=True)  # Ray's session logs: not results
    results = eval_dir / "results.json"
    episodes = json.loads(results.read_text())["episodes"] if results.exists() else []
    report = {"executor": executor, "workers": args.workers, "command": " ".join(cmd[1:]),
              "exit_code": run.returncode, "wall_s": round(wall, 1), "episodes": len(episodes),
              "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in load_after],
              "records": {_name(e): {k: e.get(k) for k in COMPARED} for e in episodes}}
    if run.returncode:
        report["stderr_tail"] = run.stderr[-2000:]
    return report


def _name(record: dict[str, Any]) -> str:
    return f"{record['task']}/{record['camera']}/{record['seed']}"


def render_markdown(report: dict[str, Any]) -> str:
    lines = ["# partflow eval: local process pool vs Ray", "",
             f"`{report['runs'][0]['command']}` and the same with `--executor ray`, each from an empty folder. Wall "
             "time is the whole command (backends built, Ray started and stopped for Ray). Other processes may have "
             "shared the machine's cores: see the load averages (1, 5, 15 min).", "",
             "| executor | workers | episodes | wall (s) | s / episode | load before | load after | exit |",
             "|---|---|---|---|---|---|---|---|"]
    for r in report["runs"]:
        per = f"{r['wall_s'] / r['episodes']:.1f}" if r["episodes"] else "-"
        lines.append(f"| {r['executor']} | {r['workers']} | {r['episodes']} | {r['wall_s']:.1f} | {per} | "
                     f"{' '.join(map(str, r['load_before']))} | {' '.join(map(str, r['load_after']))} | "
                     f"{r['exit_code']} |")
    lines += ["", f"Identical records ({', '.join(COMPARED)} per episode): **{'yes' if report['identical'] else 'no'}**"
              f" ({report['compared']} episodes compared).", ""]
    for name, pair in report["differences"].items():
        lines.append(f"- {name}: local {pair['local']}, ray {pair['ray']}")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="examples/metaworld-oracle.toml")
    parser.add_argument("--tasks", default="", help="comma-separated tasks (default: all the suite's, 11 on Meta-World)")
    parser.add_argument("--camera", default="corner")
    parser.add_argument("--seeds", default="0-1")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="a config override for both runs, e.g. planner.reach_budget_s=600: the reach check's "
                             "default 4 s wall-clock budget lets the machine's load, not the executor, change records")
    parser.add_argument("--out", default="results/eval-executors")
    args = parser.parse_args()
    out = ROOT / args.out
    out.mkdir(parents=True, exist_ok=True)
    runs = [run_eval(args, executor, out / executor) for executor in EXECUTORS]
    local, ray = (r.pop("records") for r in runs)
    differences = {name: {"local": local.get(name), "ray": ray.get(name)} for name in sorted(set(local) | set(ray))
                   if local.get(name) != ray.get(name)}
    report = {"runs": runs, "compared": len(set(local) | set(ray)), "identical": not differences and bool(local),
              "differences": differences}
    atomic_write_text(out / "executors.json", json.dumps(report, indent=1) + "\n")
    atomic_write_text(out / "executors.md", render_markdown(report))
    print(render_markdown(report))
    failed = [r for r in runs if r["exit_code"] != 0]
    for r in failed:
        print(f"error: {r['executor']} exited {r['exit_code']}:\n{r['stderr_tail']}", file=sys.stderr)
    return 2 if failed else 0 if report["identical"] else 1


if __name__ == "__main__":
    sys.exit(main())
