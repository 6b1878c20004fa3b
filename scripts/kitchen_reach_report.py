"""Does IK make moving the robot's base unnecessary? (issue 16; the paper moved the kitchen Franka's base "due to the
lack of support for inverse kinematics".) For each kitchen task and camera, the first plan of one episode with the
Panda adopting the kitchen's Franka at its default base: how many of the trajectory's waypoints the arm reaches, how
many grasp candidates were checked, and the IK failure that ends the reachable part. Writes ``--out``/reach.json and
reach.md.

    MUJOCO_GL=egl python scripts/kitchen_reach_report.py --config examples/kitchen-oracle.toml --seed 25 \\
        --out results/kitchen-reach
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from partflow.config import atomic_write_text, load_config
from partflow.errors import PartflowError
from partflow.plugins import load_plugins
from partflow.session import build_backends, open_scene, plan_on_scene


def reach_row(config_path: str, task: str, camera: str, seed: int) -> dict:
    """The first plan's reach on one episode (or the planning error that stopped it)."""
    plugins = load_plugins()
    config = load_config(config_path, plugins.registry, [f"run.task={task}", f"run.camera={camera}",
                                                        f"run.seed={seed}"])
    backends = build_backends(config, plugins.registry)
    scene = open_scene(backends, config)
    try:
        plan, _ = plan_on_scene(backends, config, scene)
    except PartflowError as exc:
        return {"task": task, "camera": camera, "seed": seed, "error": f"{type(exc).__name__}: {exc}"}
    finally:
        scene.close()
    reach = plan.reach
    stops = [n for n in plan.evidence.notes if "leave the embodiment's reach" in n] + [
        w for w in plan.warnings if "leaves the embodiment's reach" in w]
    return {"task": task, "camera": camera, "seed": seed, "waypoints_planned": len(plan.part_poses),
            "waypoints_reached": reach.reachable_waypoints, "frames_in_video": plan.video.num_frames,
            "candidates_checked": reach.candidates_tried, "ik_s": round(plan.timings.get("ik", 0.0), 3),
            "max_error_mm": round(reach.max_error_mm, 2), "reach_limit": stops[0] if stops else ""}


def markdown(rows: list[dict], config: str) -> str:
    lines = [f"# Kitchen reach from the default base ({config})", "",
             "First plan of one episode per task and camera; the plan keeps the waypoints up to the first one the "
             "arm cannot reach (the closed loop replans from there).", "",
             "| task | camera | waypoints reached / in the video | grasps checked | IK s | what limits it |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['task']} | {r['camera']} | no plan | - | - | {r['error'][:160]} |")
            continue
        limit = r["reach_limit"][:200].replace("|", "/") or "-"
        lines.append(f"| {r['task']} | {r['camera']} | {r['waypoints_reached']} / {r['frames_in_video']} | "
                     f"{r['candidates_checked']} | {r['ik_s']:.2f} | {limit} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="examples/kitchen-oracle.toml")
    parser.add_argument("--seed", type=int, default=25, help="episode seed (default 25, outside the eval seeds)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    from partflow_kitchen.params import CAMERAS
    from partflow_kitchen.tasks import TASKS

    rows = [reach_row(args.config, task, camera, args.seed) for task in TASKS for camera in CAMERAS]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "reach.json", json.dumps({"config": args.config, "rows": rows}, indent=1) + "\n")
    atomic_write_text(out / "reach.md", markdown(rows, args.config))
    print(markdown(rows, args.config))
    return 0


if __name__ == "__main__":
    sys.exit(main())
