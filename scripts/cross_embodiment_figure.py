"""One scene, one predicted part motion, each embodiment's execution: the picture of partflow's claim.

For one tabletop task, seed and camera, the first plan's predicted future (the part's motion) is drawn once, and
each (embodiment, simulator) pair then executes its own closed-loop episode of that same scene; a row of snapshots
shows each execution. It also writes the first plan's part motion of every pair (JSON) so the figure's claim can be
checked: the part motion is the same whatever robot executes it.

    python scripts/cross_embodiment_figure.py --task open-drawer --seed 0 --camera front \
        --pairs panda:pybullet,panda:mujoco,sawyer:mujoco,leap-hand:sapien,soft-gripper:mujoco \
        --out results/tabletop-cross-embodiment
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from partflow.closed_loop import run_episode  # noqa: E402
from partflow.config import atomic_write_text, load_config  # noqa: E402
from partflow.errors import ConfigError  # noqa: E402
from partflow.paths import prepare_out_dir  # noqa: E402
from partflow.plugins import load_plugins  # noqa: E402
from partflow.session import build_backends, open_scene  # noqa: E402
from partflow.types import Plan  # noqa: E402
from partflow.viz import ExecutionRecorder, save_figure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SNAPSHOTS = 6


def parse_pairs(text: str) -> list[tuple[str, str]]:
    pairs = []
    for item in filter(None, (p.strip() for p in text.split(","))):
        embodiment, sep, simulator = item.partition(":")
        if not sep or not embodiment or not simulator:
            raise ConfigError(f"--pairs takes embodiment:simulator items (panda:pybullet), got {item!r}")
        pairs.append((embodiment, simulator))
    if not pairs:
        raise ConfigError("--pairs names no embodiment:simulator pair")
    return pairs


def run_pair(config_path: Path, embodiment: str, simulator: str, args: argparse.Namespace) -> dict:
    """One episode of the pair on the task/seed/camera; returns its record, first plan and execution snapshots."""
    plugins = load_plugins()
    overrides = [f"embodiment.name={embodiment}", f"suite.simulator={simulator}", f"run.task={args.task}",
                 f"run.seed={args.seed}", f"run.camera={args.camera}", *args.set]
    config = load_config(config_path, plugins.registry, overrides)
    backends = build_backends(config, plugins.registry)
    scene = open_scene(backends, config)
    plans: list[Plan] = []
    recorder = ExecutionRecorder(scene, args.camera, every=args.film_every)
    try:
        result = run_episode(backends, config, scene, args.task, args.camera, args.seed, max_replans=args.max_replans,
                             on_plan=lambda k, plan: plans.append(plan), on_step=recorder.on_step)
        recorder.snapshot()  # the final state
    finally:
        scene.close()
    return {"result": result, "plan": plans[0] if plans else None, "frames": recorder.frames,
            "oracles": config.oracles(), "hybrids": backends.hybrids()}


def perception_label(run: dict) -> str:
    """What the figure's title says of the run's backends: its ORACLE and HYBRID ones, by role."""
    parts = [f"ORACLE: {', '.join(run['oracles'])}"] if run["oracles"] else []
    parts += [f"HYBRID (recorded demos at inference): {', '.join(run['hybrids'])}"] if run["hybrids"] else []
    return "; ".join(parts) or "no oracle or hybrid backend"


def draw(out: Path, args: argparse.Namespace, runs: dict[tuple[str, str], dict]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = next((r["plan"] for r in runs.values() if r["plan"] is not None), None)
    if first is None:
        raise SystemExit("no pair produced a plan: nothing to draw")
    video = first.video
    picks = np.unique(np.linspace(0, video.num_frames - 1, SNAPSHOTS).round().astype(int))
    rows = 1 + len(runs)
    fig, axes = plt.subplots(rows, SNAPSHOTS, figsize=(2.4 * SNAPSHOTS, 2.0 * rows + 0.6), dpi=60, squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, i in zip(axes[0], picks):
        ax.imshow(video.rgb[i])
        if video.masks is not None:
            ax.contour(video.masks[i], levels=[0.5], colors="red", linewidths=0.7)
        ax.set_title(f"predicted frame {i}", fontsize=8)
    axes[0, 0].text(-0.1, 0.5, "predicted part motion\n(" + video.source + ")", transform=axes[0, 0].transAxes,
                    ha="right", va="center", fontsize=8)
    for row, ((embodiment, simulator), run) in enumerate(runs.items(), start=1):
        frames = run["frames"]
        chosen = np.unique(np.linspace(0, len(frames) - 1, min(SNAPSHOTS, len(frames))).round().astype(int))
        for ax, k in zip(axes[row], chosen):
            step, image = frames[k]
            ax.imshow(image)
            ax.set_title(f"step {step}", fontsize=8)
        outcome = "SUCCESS" if run["result"].success else run["result"].status.upper()
        axes[row, 0].text(-0.1, 0.5, f"{embodiment}\n{simulator}\n{outcome}", transform=axes[row, 0].transAxes,
                          ha="right", va="center", fontsize=8)
    fig.suptitle(f"tabletop {args.task}, seed {args.seed}, camera {args.camera}: one predicted part motion, "
                 f"each embodiment's execution\n({perception_label(next(iter(runs.values())))})", fontsize=10)
    return save_figure(fig, out / "cross_embodiment.png")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=ROOT / "examples" / "tabletop-oracle.toml")
    parser.add_argument("--task", default="open-drawer")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--camera", default="front")
    parser.add_argument("--pairs", default="panda:pybullet,panda:mujoco,sawyer:mujoco,leap-hand:sapien,soft-gripper:mujoco")
    parser.add_argument("--max-replans", type=int, default=3)
    parser.add_argument("--film-every", type=int, default=15)
    parser.add_argument("--set", action="append", default=[], help="extra section.key=value overrides")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        pairs = parse_pairs(args.pairs)
        prepare_out_dir(args.out)
        runs = {pair: run_pair(args.config, *pair, args) for pair in pairs}
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    path = draw(args.out, args, runs)
    motion = {f"{e}:{s}": None if r["plan"] is None else r["plan"].part_poses.tolist() for (e, s), r in runs.items()}
    record = {"task": args.task, "seed": args.seed, "camera": args.camera, "first_plan_part_poses": motion,
              "episodes": {f"{e}:{s}": r["result"].to_dict() for (e, s), r in runs.items()}}
    atomic_write_text(args.out / "cross_embodiment.json", json.dumps(record) + "\n")
    for (e, s), r in runs.items():
        print(f"{e} in {s}: {'SUCCESS' if r['result'].success else r['result'].status} "
              f"({r['result'].steps} steps, {r['result'].replans} replans)")
    print(f"wrote {path} and {args.out / 'cross_embodiment.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
