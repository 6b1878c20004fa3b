"""The TOML file of ``partflow train``: which objective, the model, the training run (a light module: no torch).

```toml
[video_generator]
name = "regression"            # or "diffusion": the objective, and the backend that will run the model

[model]                        # ModelConfig fields (partflow_videomodel/config.py); all optional
size = 64                      # side of the part-centred crop the network sees (pixels)
frames = 8                     # future frames T (taken evenly from each clip's N future frames; T <= N)
channels = [32, 64, 128]       # U-Net level widths
depth_scale = 0.3              # metres either side of the frame-0 part depth that the depth channel resolves
part_weight = 5.0              # loss weight of the part's pixels
loss_weighting = "union"       # which pixels are the part's: "union" (over the clip) or "frame" (each frame's own mask)
train_timesteps = 100          # diffusion only
prediction = "v"               # diffusion only: "v" or "x0" (what the network predicts)
view = "part"                  # "part" (crop around the part) or "scene" (the whole frame; an ablation)
target = "change"              # "change" (from frame 0) or "frames" (the frames themselves; an ablation)
reference = "none"             # regression only: "none" or "retrieval" (refine the retrieved demonstration of --data)
reference_residual = false     # with a reference: the output is added to the reference's change (the correction)
reference_align = "translation"  # with a reference: how its demo is moved onto the part ("yaw": turned first)
reference_hinge_bend = false   # with a reference: bend a hinge demo about its hinge (with a goal)
reference_scene_goal = false   # with a reference: find a carried part's target again in the scene
reference_appearance = "demo"  # with a reference: splat the demo's part points or the "current" part's
reference_hinge_from_scene = false  # with a reference: turn a door about its own edge (needs appearance "current")
reference_scene_goal_refine = false  # with a reference: centre a scene goal on its target
mask_channel = true            # false: no part-mask channel in or out (an ablation; track with rgbd-rigid)
seed = 0                       # weights, batches and noise
task_names = []                # tasks to train on; empty: every task in --data

[train]                        # all optional
steps = 2000                   # total steps (a rerun on the same --out resumes; --steps overrides)
batch_size = 4
lr = 3e-4                      # AdamW
ema = 0.995                    # EMA decay of the weights inference uses
checkpoint_every = 100         # steps between training checkpoints
device = "auto"                # auto (CUDA when available), cpu, cuda, cuda:N
crop_margin = 1.1              # crop side = this x the part's largest extent per task x camera
init_from = ""                 # a trained model folder to start from (same architecture and tasks); "" = from scratch
```

Overrides (``--set``) are ``section.key=value`` (``model.size=32``, ``train.lr=1e-3``, ``video_generator.name=diffusion``)
or a bare ``key=value`` for a key of ``[model]`` or ``[train]`` (``size=32``); values are TOML literals.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from partflow.errors import ConfigError
from partflow.params import parse_value
from partflow_videomodel.config import OBJECTIVES, ModelConfig

SECTIONS = ("video_generator", "model", "train")


@dataclass
class TrainArgs:
    """The ``[train]`` table: the arguments of :func:`partflow_videomodel.train.train` besides the model and folders."""

    steps: int = 2000
    batch_size: int = 4
    lr: float = 3e-4
    ema: float = 0.995
    checkpoint_every: int = 100
    device: str = "auto"
    crop_margin: float = 1.1
    init_from: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.init_from, str):
            raise ConfigError(f"train.init_from must be a model folder path (a string), got {self.init_from!r}")
        for key in ("steps", "batch_size", "checkpoint_every"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"train.{key} must be a positive integer, got {value!r}")
        for key in ("lr", "ema", "crop_margin"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"train.{key} must be a number, got {value!r}")
            setattr(self, key, float(value))
        if not self.lr > 0:
            raise ConfigError(f"train.lr must be positive, got {self.lr}")
        if not 0 <= self.ema < 1:
            raise ConfigError(f"train.ema must be in [0, 1), got {self.ema}")
        if not self.crop_margin >= 1:
            raise ConfigError(f"train.crop_margin must be >= 1, got {self.crop_margin}")
        if not isinstance(self.device, str) or not (self.device in ("auto", "", "cpu", "cuda")
                                                    or self.device.startswith("cuda:")):
            raise ConfigError(f"train.device must be auto, cpu, cuda or cuda:N, got {self.device!r}")


@dataclass
class TrainConfig:
    """A resolved ``partflow train`` config."""

    model: ModelConfig
    train: TrainArgs

    def to_dict(self) -> dict[str, dict[str, Any]]:
        model = self.model.to_dict()
        objective = model.pop("objective")
        model.pop("num_tasks")                       # follows task_names / the data
        return {"video_generator": {"name": objective}, "model": model, "train": dataclasses.asdict(self.train)}


_MODEL_KEYS = [f.name for f in dataclasses.fields(ModelConfig) if f.name not in ("objective", "num_tasks")]
_TRAIN_KEYS = [f.name for f in dataclasses.fields(TrainArgs)]


def _apply_override(data: dict[str, Any], text: str) -> None:
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like key=value or section.key=value (e.g. train.steps=500)")
    lhs, value = (part.strip() for part in text.split("=", 1))
    if "." in lhs:
        section, key = lhs.split(".", 1)
    elif lhs in _MODEL_KEYS:
        section, key = "model", lhs
    elif lhs in _TRAIN_KEYS:
        section, key = "train", lhs
    elif lhs in ("name", "objective"):
        section, key = "video_generator", "name"
    else:
        raise ConfigError(f"override {text!r}: unknown key {lhs!r}; [model] keys: {', '.join(_MODEL_KEYS)}; [train] "
                          f"keys: {', '.join(_TRAIN_KEYS)}; or video_generator.name")
    if section not in SECTIONS:
        raise ConfigError(f"override {text!r}: unknown section {section!r}; sections are {', '.join(SECTIONS)}")
    data.setdefault(section, {})[key] = parse_value(value)


def resolve_train_config(raw: dict[str, Any], overrides: list[str] | None = None, steps: int | None = None,
                         source: str = "train config") -> TrainConfig:
    """Check the TOML tables ``raw`` (after ``overrides``; ``steps`` replaces ``train.steps``) and build the config."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in raw.items()}
    for text in overrides or []:
        _apply_override(data, text)
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"{source}: unknown section(s) {', '.join(unknown)}; sections are {', '.join(SECTIONS)}")
    for section in SECTIONS:
        if not isinstance(data.get(section, {}), dict):
            raise ConfigError(f"{source}: [{section}] must be a table")
    vg = data.get("video_generator", {})
    bad = sorted(set(vg) - {"name"})
    if bad:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(bad)} in [video_generator]; it holds only name "
                          f"(model keys go in [model], training keys in [train])")
    if "name" not in vg:
        raise ConfigError(f"{source}: [video_generator] must name the objective: name = \"regression\" or \"diffusion\"")
    name = vg["name"]
    if name not in OBJECTIVES:
        raise ConfigError(f"{source}: video_generator.name must be one of {', '.join(OBJECTIVES)}, got {name!r}")
    model = dict(data.get("model", {}))
    for key in ("objective", "num_tasks"):
        if key in model:
            raise ConfigError(f"{source}: model.{key} is not set here ("
                              + ("video_generator.name is the objective)" if key == "objective"
                                 else "it follows task_names, or the tasks in --data)"))
    bad = sorted(set(model) - set(_MODEL_KEYS))
    if bad:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(bad)} in [model]; valid keys: {', '.join(_MODEL_KEYS)}")
    names = model.get("task_names", [])
    if not isinstance(names, list | tuple):
        raise ConfigError(f"{source}: model.task_names must be a list of task names, got {names!r}")
    try:
        config = ModelConfig.from_dict({**model, "objective": name, "num_tasks": max(1, len(names))})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: invalid [model]: {exc}") from exc
    train = dict(data.get("train", {}))
    if steps is not None:
        train["steps"] = steps
    bad = sorted(set(train) - set(_TRAIN_KEYS))
    if bad:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(bad)} in [train]; valid keys: {', '.join(_TRAIN_KEYS)}")
    try:
        args = TrainArgs(**train)
    except TypeError as exc:
        raise ConfigError(f"{source}: invalid [train]: {exc}") from exc
    return TrainConfig(model=config, train=args)


def load_train_config(path: str | Path, overrides: list[str] | None = None, steps: int | None = None) -> TrainConfig:
    """Read the TOML file at ``path`` and resolve it (see :func:`resolve_train_config`)."""
    from partflow.config import load_config_file  # the run configs' reader: the same named errors for bad files

    return resolve_train_config(load_config_file(path), overrides, steps, source=str(path))


def dump_train_config(config: TrainConfig) -> str:
    """The resolved config as TOML (what ``partflow train`` writes to ``DIR/train_config.toml``)."""
    from partflow.config import dump_toml

    return dump_toml(config.to_dict())
