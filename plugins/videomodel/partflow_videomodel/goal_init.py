"""Starting a goal model from another trained one: ``partflow train-goal --init DIR``.

The paper pre-trains on Meta-World and fine-tunes on the kitchen: the convolutions that find a part and its goal in
an RGBD frame carry over, the task embedding does not (the kitchen's tasks are others). So every tensor of the new
network whose name and shape match the init model's is copied; the task embedding is copied row by row for the tasks
both know (by name) and the rows of the data's new tasks keep their fresh initialisation. Any other tensor that is
missing from the init model or has another shape means another architecture (channels, task dimensions): a
:class:`~partflow.errors.ConfigError` naming the tensors.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import torch

from partflow.errors import ConfigError
from partflow_videomodel.goal import GoalConfig, GoalNet, load_goal_model

EMBED = "embed.weight"

# GoalConfig fields that are the data's, not the init model's (the rest -- architecture and input encoding -- follow
# the init model when the caller gives no config of its own)
_DATA_FIELDS = ("task_names", "sentences", "other_sentences")


def file_sha256(path: Path) -> str:
    """The hex sha256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def init_config(folder: str | Path) -> GoalConfig:
    """The init model's config with its tasks cleared: its architecture and input encoding, for the new network."""
    config = load_goal_model(folder).config
    return dataclasses.replace(config, **{f: type(getattr(config, f))() for f in _DATA_FIELDS})


def initialise_from(folder: str | Path, net: GoalNet) -> dict[str, Any]:
    """Copy the init model's matching tensors into ``net`` (in place; see the module); returns what was done, for
    ``config.json`` / ``train_log.json``: the init model's path and weights' sha256, the tensors copied, the tasks whose
    embedding rows were copied and the new ones. A :class:`ConfigError` lists the tensors that differ."""
    from partflow_videomodel.checkpoint import WEIGHTS_FILE

    folder = Path(folder)
    init = load_goal_model(folder)            # a missing or corrupt folder is a CheckpointError naming the file
    theirs = init.net.state_dict()
    ours = net.state_dict()
    differ = [f"{k} (missing)" for k in sorted(ours) if k not in theirs and k != EMBED]
    differ += [f"{k} {tuple(theirs[k].shape)} -> {tuple(v.shape)}" for k, v in sorted(ours.items())
               if k in theirs and k != EMBED and theirs[k].shape != v.shape]
    if theirs[EMBED].shape[1] != ours[EMBED].shape[1]:
        differ.append(f"{EMBED} task_dims {theirs[EMBED].shape[1]} -> {ours[EMBED].shape[1]}")
    if differ:
        raise ConfigError(f"--init {folder}: its goal network has another architecture than the one being trained "
                          f"({len(differ)} tensor(s) differ: {'; '.join(differ[:6])}{'; ...' if len(differ) > 6 else ''}"
                          "); train with the init model's channels / task_dims, or without --init")
    state = {k: theirs[k] if k != EMBED else v.clone() for k, v in ours.items()}
    kept = [t for t in net.config.task_names if t in init.config.task_names]
    for task in kept:
        state[EMBED][net.config.task_names.index(task)] = theirs[EMBED][init.config.task_names.index(task)]
    with torch.no_grad():
        net.load_state_dict(state, strict=True)
    return {"path": str(folder), "sha256": file_sha256(folder / WEIGHTS_FILE), "tensors_loaded": len(ours) - 1,
            "tasks_kept": kept, "tasks_new": [t for t in net.config.task_names if t not in kept],
            "init_tasks": list(init.config.task_names)}


def recentre_height(net: GoalNet, x: torch.Tensor, task: torch.Tensor, height: torch.Tensor,
                    sample: int = 64) -> float:
    """Shift the height map's bias so that ``net``'s mean predicted goal height on ``sample`` evenly spaced examples
    is the targets' mean; returns the shift (metres). Another suite's world stands at another height (Meta-World's
    parts at 0-0.3 m, the kitchen's near 2 m): the bias would take thousands of steps to walk there, and until it does
    the predicted height plane can lie behind the camera. The soft readout's height is the heatmap-weighted mean of
    the height map, so one bias shift moves it exactly."""
    from partflow_videomodel.goal import soft_readout

    idx = torch.linspace(0, len(x) - 1, min(sample, len(x))).long()
    with torch.no_grad():
        _, predicted, _ = soft_readout(net(x[idx].float(), task[idx]))
        shift = float((height[idx] - predicted).mean())
        net.head.bias[1] += shift
    return shift
