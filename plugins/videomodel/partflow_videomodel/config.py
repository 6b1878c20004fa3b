"""``ModelConfig``: everything that defines a video model, serialisable to and from JSON (a light module: no torch)."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

OBJECTIVES: tuple[str, ...] = ("regression", "diffusion")
LOSS_WEIGHTINGS: tuple[str, ...] = ("union", "frame")
PREDICTIONS: tuple[str, ...] = ("v", "x0")
VIEWS: tuple[str, ...] = ("part", "scene")
TARGETS: tuple[str, ...] = ("change", "frames")
REFERENCES: tuple[str, ...] = ("none", "retrieval")
REFERENCE_ALIGNS: tuple[str, ...] = ("translation", "yaw")
REFERENCE_APPEARANCES: tuple[str, ...] = ("demo", "current")
RETRIEVAL_DEFAULTS: dict[str, Any] = {"align": "translation", "hinge_bend": False, "scene_goal": False,
                                      "appearance": "demo", "hinge_from_scene": False, "scene_goal_refine": False}
"""The reference's retrieval options of a model that does not set them (every model trained before they existed):
the retrieval generator's own defaults."""


@dataclass
class ModelConfig:
    """The architecture, the channels and the objective of a video model (the weights are stored beside it)."""

    size: int = 64
    """Side (pixels) of the square part-centred view the network sees."""
    frames: int = 8
    """Future frames T the network generates (the video is frame 0 plus these)."""
    channels: tuple[int, ...] = (32, 64, 128)
    """U-Net level widths; every level after the first halves the resolution."""
    num_tasks: int = 1
    """Rows of the learned task embedding."""
    task_names: tuple[str, ...] = ()
    """Task sentences (or names), one per embedding row, in row order; empty when tasks are indexed directly."""
    depth_scale: float = 0.3
    """Metres either side of the frame-0 part's median depth at which the depth channel saturates at +-1."""
    objective: str = "regression"
    """'regression' (one deterministic pass) or 'diffusion' (DDPM, v-prediction, DDIM sampling)."""
    seed: int = 0
    """Seed of the weight initialisation (and of training, for whoever trains the model)."""
    part_weight: float = 5.0
    """Loss weight of the part's pixels (the union of its masks over the clip) against the others' 1."""
    train_timesteps: int = 100
    """Diffusion training timesteps (diffusion only)."""
    loss_weighting: str = "union"
    """Which pixels get ``part_weight``: 'union' (the part's masks over the whole clip, in every frame: a symmetric
    loss, whose optimum under doubt about where a small part went is "nowhere") or 'frame' (each frame's own part
    mask: an asymmetric, quantile-like loss whose optimum keeps the part wherever it is at least 1 / (1 + part_weight)
    likely, so a small moving part does not dissolve)."""
    view: str = "part"
    """What the network sees: 'part' (a square crop around the frame-0 part, its side per task x camera from the part's
    extent over the training clips) or 'scene' (the whole frame: a box of the image's longer side, resized to ``size``;
    the design ablation)."""
    target: str = "change"
    """What the network predicts: 'change' (each future frame minus frame 0: the static scene costs nothing) or
    'frames' (the future frames themselves; the design ablation)."""
    prediction: str = "v"
    """What a diffusion network predicts: 'v' (v-prediction) or 'x0' (the clean change itself; a regression network
    is then a valid starting point, see ``init_from`` in the training config). Diffusion only."""
    reference: str = "none"
    """What a regression network refines: 'none' (it starts from nothing: its per-frame input is zeros) or
    'retrieval' (the change of the recorded demonstration of the same task and camera whose part starts nearest,
    moved onto the current part, as the ``retrieval`` generator makes it: the network sees a sharp motion that is
    right where the goal never moves, and learns where to correct it; in training each clip's reference comes from
    the other clips of its task and camera). Regression only."""
    reference_residual: bool = False
    """With a reference: False, the network's output is the change itself (the reference is only an input); True, it
    is added to the reference's change (the network predicts the correction; its zero-initialised head makes an
    untrained network return the reference exactly, and under doubt the optimum stays near the sharp reference instead
    of an average of the motions the network has seen)."""
    reference_align: str = RETRIEVAL_DEFAULTS["align"]
    """How the retrieved reference's demo is moved onto the current part (the retrieval generator's ``align``):
    'translation' (the default, as every Meta-World model was trained) or 'yaw' (turned about the vertical first: the
    tabletop, whose layouts turn per seed). With a reference only; inference retrieves with the same options."""
    reference_hinge_bend: bool = RETRIEVAL_DEFAULTS["hinge_bend"]
    """With a goal, bend a hinge demo by its angle about the hinge (the retrieval generator's ``hinge_bend``)."""
    reference_scene_goal: bool = RETRIEVAL_DEFAULTS["scene_goal"]
    """Without a goal, find a carried part's target again in the scene (the retrieval generator's ``scene_goal``)."""
    reference_appearance: str = RETRIEVAL_DEFAULTS["appearance"]
    """Splat the demo's part points ('demo') or the current part's frame-0 points carried by the demo's motion
    ('current'; the retrieval generator's ``appearance``)."""
    reference_hinge_from_scene: bool = RETRIEVAL_DEFAULTS["hinge_from_scene"]
    """Turn a door about its own edge, the demo's hinge moved across it (the retrieval generator's
    ``hinge_from_scene``; needs ``reference_appearance = 'current'``)."""
    reference_scene_goal_refine: bool = RETRIEVAL_DEFAULTS["scene_goal_refine"]
    """Centre a scene goal found again on its target by a mean shift (the retrieval generator's
    ``scene_goal_refine``)."""
    mask_channel: bool = True
    """True: the part mask is a channel beside RGB and depth, in the condition, the reference and the output (the
    generated video carries per-frame part masks). False (the design ablation): the network never sees a mask (those
    channels are held at "no part" in its inputs and targets) and the generated video has none, so it needs a tracker
    that follows the image (``rgbd-rigid``, ``lk-robust``) instead of ``registration``. The loss still weights the
    part's pixels by the recorded masks."""

    def __post_init__(self) -> None:
        self.channels = tuple(self.channels)
        self.task_names = tuple(self.task_names)
        for key in ("size", "frames", "num_tasks", "seed", "train_timesteps"):
            value = getattr(self, key)
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{key} must be an integer, got {value!r}")
        if not self.channels or any(not isinstance(c, int) or isinstance(c, bool) or c < 1 for c in self.channels):
            raise ValueError(f"channels must be a non-empty list of positive integers, got {list(self.channels)}")
        multiple = 2 ** (len(self.channels) - 1)
        if self.size < multiple or self.size % multiple:
            raise ValueError(f"size must be a positive multiple of {multiple} (2 ** (levels - 1)) for {len(self.channels)} "
                             f"levels, got {self.size}")
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if self.num_tasks < 1:
            raise ValueError(f"num_tasks must be >= 1, got {self.num_tasks}")
        if self.task_names:
            if any(not isinstance(n, str) or not n for n in self.task_names):
                raise ValueError(f"task_names must be non-empty strings, got {list(self.task_names)}")
            if len(set(self.task_names)) != len(self.task_names):
                raise ValueError(f"task_names must be unique, got {list(self.task_names)}")
            if len(self.task_names) != self.num_tasks:
                raise ValueError(f"num_tasks is {self.num_tasks} but {len(self.task_names)} task_names are given")
        if not isinstance(self.depth_scale, int | float) or not self.depth_scale > 0:
            raise ValueError(f"depth_scale must be a positive number of metres, got {self.depth_scale!r}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        if not isinstance(self.part_weight, int | float) or not self.part_weight >= 1:
            raise ValueError(f"part_weight must be a number >= 1, got {self.part_weight!r}")
        if self.loss_weighting not in LOSS_WEIGHTINGS:
            raise ValueError(f"loss_weighting must be one of {', '.join(LOSS_WEIGHTINGS)}, got {self.loss_weighting!r}")
        if self.view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}, got {self.view!r}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {', '.join(TARGETS)}, got {self.target!r}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {', '.join(PREDICTIONS)}, got {self.prediction!r}")
        if self.reference not in REFERENCES:
            raise ValueError(f"reference must be one of {', '.join(REFERENCES)}, got {self.reference!r}")
        if self.reference != "none" and self.objective != "regression":
            raise ValueError(f"reference = {self.reference!r} needs objective = 'regression' (a diffusion network's "
                             "per-frame input is the noisy sample)")
        if not isinstance(self.reference_residual, bool):
            raise ValueError(f"reference_residual must be true or false, got {self.reference_residual!r}")
        if not isinstance(self.mask_channel, bool):
            raise ValueError(f"mask_channel must be true or false, got {self.mask_channel!r}")
        if self.reference_residual and self.reference == "none":
            raise ValueError("reference_residual = true needs a reference (reference = 'retrieval')")
        self._check_retrieval_options()
        if self.train_timesteps < 2:
            raise ValueError(f"train_timesteps must be >= 2, got {self.train_timesteps}")

    def _check_retrieval_options(self) -> None:
        if self.reference_align not in REFERENCE_ALIGNS:
            raise ValueError(f"reference_align must be one of {', '.join(REFERENCE_ALIGNS)}, got "
                             f"{self.reference_align!r}")
        if self.reference_appearance not in REFERENCE_APPEARANCES:
            raise ValueError(f"reference_appearance must be one of {', '.join(REFERENCE_APPEARANCES)}, got "
                             f"{self.reference_appearance!r}")
        for key in ("reference_hinge_bend", "reference_scene_goal", "reference_hinge_from_scene",
                    "reference_scene_goal_refine"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"{key} must be true or false, got {getattr(self, key)!r}")
        if self.reference_hinge_from_scene and self.reference_appearance != "current":
            raise ValueError("reference_hinge_from_scene turns the current part about the door's own hinge, so it "
                             "needs reference_appearance = 'current'")
        changed = [k for k, v in self.retrieval_options().items() if v != RETRIEVAL_DEFAULTS[k]]
        if changed and self.reference == "none":
            raise ValueError(f"reference_{changed[0]} configures the retrieved reference, but reference = 'none' "
                             "(set reference = 'retrieval')")

    def retrieval_options(self) -> dict[str, Any]:
        """The retrieval generator's options the reference is made with (``RetrievalParams`` keys)."""
        return {key: getattr(self, f"reference_{key}") for key in RETRIEVAL_DEFAULTS}

    def task_index(self, task: str) -> int:
        """The embedding row of ``task`` (one of ``task_names``)."""
        try:
            return self.task_names.index(task)
        except ValueError:
            known = ", ".join(repr(n) for n in self.task_names) or "none (this model indexes tasks directly)"
            raise KeyError(f"unknown task {task!r}; the model knows {known}") from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (tuples as lists)."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Build from a dict such as :meth:`to_dict` gives; an unknown key is a ValueError that names it."""
        if not isinstance(data, dict):
            raise ValueError(f"a model config must be a JSON object, got {type(data).__name__}")
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"unknown model config key(s) {', '.join(map(repr, unknown))}; valid keys: {', '.join(known)}")
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_json(cls, text: str) -> ModelConfig:
        return cls.from_dict(json.loads(text))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | Path) -> ModelConfig:
        return cls.from_json(Path(path).read_text())
