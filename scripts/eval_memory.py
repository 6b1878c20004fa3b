"""Memory of a long `partflow eval`: does it stay flat over the tasks, or grow by one scene per task?

Runs ``partflow eval`` under ``/usr/bin/time -v`` (11 Meta-World tasks x 1 camera x 2 seeds by default, in one process:
``--workers 1``), then reads the resident memory each episode record carries (``rss_mb``, the worker's current RSS after
the episode) and reports it after each task, with the process's peak RSS. Writes ``OUT/memory.json`` and
``OUT/memory.md``; exits 1 when the RSS after the last task is more than 10% above its value after the third.

    python scripts/eval_memory.py --out results/eval-memory
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = 0.10


def run_eval(args: argparse.Namespace, eval_dir: Path) -> tuple[int, float | None, str]:
    """The eval under /usr/bin/time -v: its exit code, peak RSS in MB and stderr."""
    cmd = ["/usr/bin/time", "-v", str(Path(sys.executable).with_name("partflow")), "eval", "--config", args.config,
           "--cameras", args.camera, "--seeds", args.seeds, "--workers", "1", "--no-progress", "--out", str(eval_dir)]
    if args.tasks:
        cmd += ["--tasks", args.tasks]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "MUJOCO_GL": "egl"})
    peak = re.search(r"Maximum resident set size \(kbytes\): (\d+)", run.stderr)
    return run.returncode, int(peak.group(1)) / 1024 if peak else None, run.stderr


def rss_after_each_task(results: dict) -> list[tuple[str, float]]:
    """(task, RSS after the task's last episode) in the order the tasks ran (the in-process executor sorts them)."""
    last: dict[str, float] = {}
    for episode in sorted(results["episodes"], key=lambda e: (e["task"], e["camera"], e["seed"])):
        if episode.get("rss_mb") is not None:
            last[episode["task"]] = episode["rss_mb"]
    return list(last.items())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="examples/metaworld-oracle.toml")
    parser.add_argument("--tasks", default="", help="comma-separated tasks (default: all the suite's)")
    parser.add_argument("--camera", default="corner")
    parser.add_argument("--seeds", default="0-1")
    parser.add_argument("--out", default="results/eval-memory")
    args = parser.parse_args()
    out = ROOT / args.out
    out.mkdir(parents=True, exist_ok=True)
    code, peak_mb, stderr = run_eval(args, out / "eval")
    if code != 0:
        print(stderr[-3000:], file=sys.stderr)
        print(f"error: the eval exited {code}", file=sys.stderr)
        return 2
    per_task = rss_after_each_task(json.loads((out / "eval" / "results.json").read_text()))
    if len(per_task) < 4:
        print("error: need at least 4 tasks to compare the RSS after the last task with the third", file=sys.stderr)
        return 2
    third, last = per_task[2][1], per_task[-1][1]
    growth = last / third - 1
    report = {"command": " ".join(sys.argv), "peak_rss_mb": peak_mb, "rss_after_task_mb": dict(per_task),
              "rss_after_third_mb": third, "rss_after_last_mb": last, "growth_last_vs_third": growth,
              "tolerance": TOLERANCE, "flat": growth <= TOLERANCE}
    (out / "memory.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [f"# Memory of `partflow eval` over {len(per_task)} tasks ({args.camera}, seeds {args.seeds}, one process)",
             "", f"Peak RSS (`/usr/bin/time -v`): {peak_mb:.0f} MB. RSS after the last task is {100 * growth:+.1f}% "
             f"of its value after the third (limit +{100 * TOLERANCE:.0f}%).", "", "| after task | RSS (MB) |",
             "|---|---|"]
    lines += [f"| {i + 1}. {task} | {rss:.0f} |" for i, (task, rss) in enumerate(per_task)]
    (out / "memory.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if report["flat"] else 1


if __name__ == "__main__":
    sys.exit(main())
