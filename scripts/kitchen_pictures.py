"""Pictures of a plan and an execution for each kitchen task (issue 16): ``partflow run`` on one episode per task,
then the plan's and the execution's figures copied, palette-compressed, to ``--out`` as ``<task>-plan.png`` and
``<task>-execution.png``. A task that plans nothing (the knob with the learned configs: no collision-free grasp)
gets no picture and is named.

    MUJOCO_GL=egl python scripts/kitchen_pictures.py --config examples/kitchen-oracle.toml --seed 25 \\
        --out results/kitchen-pictures
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from PIL import Image

from partflow.cli import main as partflow_main

TASKS = ("sliding-door", "turning-light-on", "opening-door", "turning-knob", "opening-microwave")


def compress(src: Path, dst: Path) -> None:
    """A 128-colour copy of a matplotlib figure (a quarter of its size, the same to the eye)."""
    Image.open(src).convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(dst, optimize=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="examples/kitchen-oracle.toml")
    parser.add_argument("--camera", default="front-left")
    parser.add_argument("--seed", type=int, default=25, help="an episode seed (default 25, outside the eval seeds)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    missing = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in TASKS:
            run = Path(tmp) / task
            partflow_main(["run", "--config", args.config, "--set", f"run.task={task}", "--set",
                           f"run.camera={args.camera}", "--set", f"run.seed={args.seed}", "--out", str(run)])
            plans = sorted(run.glob("plan_*.png"))
            if not plans or not (run / "execution.png").exists():
                missing.append(task)
                continue
            compress(plans[0], out / f"{task}-plan.png")
            compress(run / "execution.png", out / f"{task}-execution.png")
    if missing:
        print(f"no plan to picture for: {', '.join(missing)} (see its episode.json: every plan failed)", file=sys.stderr)
    print(f"pictures in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
