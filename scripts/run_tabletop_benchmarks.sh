#!/usr/bin/env bash
# The cross-embodiment table's rows: 4 tabletop tasks x 2 cameras (front, side) x seeds 0-19 = 160 episodes per row,
# each row a `partflow eval` into results/tabletop-<embodiment>-<simulator>-<tracker>/. Resumable: rerunning it keeps
# finished episodes. The example embodiment is an outside package: it is installed into a temporary folder and put
# on PYTHONPATH for its row only, exactly as tests/test_example_plugin.py does. Then BENCHMARKS.md is regenerated.
#   bash scripts/run_tabletop_benchmarks.sh [workers]
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl
WORKERS=${1:-2}
PF=(.venv/bin/partflow eval --config examples/tabletop-oracle.toml --seeds 0-19 --workers "$WORKERS" --no-progress)

"${PF[@]}" --set embodiment.name=panda --set suite.simulator=pybullet --out results/tabletop-panda-pybullet-oracle
"${PF[@]}" --set embodiment.name=panda --set suite.simulator=mujoco --out results/tabletop-panda-mujoco-oracle
"${PF[@]}" --set embodiment.name=sawyer --set suite.simulator=mujoco --out results/tabletop-sawyer-mujoco-oracle

SITE=$(mktemp -d)
.venv/bin/python -m pip install --quiet --no-deps --no-build-isolation --target "$SITE" examples/partflow-example-embodiment
PYTHONPATH="$SITE${PYTHONPATH:+:$PYTHONPATH}" "${PF[@]}" --set embodiment.name=floating-gripper \
  --set suite.simulator=pybullet --out results/tabletop-floating-gripper-pybullet-oracle
rm -rf "$SITE"

# the non-oracle row: the part's tracks come from the RGB-D rigid tracker instead of the simulator
"${PF[@]}" --set embodiment.name=panda --set suite.simulator=pybullet --set tracker.name=rgbd-rigid \
  --out results/tabletop-panda-pybullet-rgbd-rigid

.venv/bin/partflow benchmarks --results results --out BENCHMARKS.md
