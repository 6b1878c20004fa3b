"""Parameters of the learned video generators (a light module: no torch import)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from partflow.params import check_fields, count, nonnegative, seed_field

MAX_FRAMES = 256
"""Most future frames a generator is asked for (the retrieval baseline's bound too)."""


def _check_common(checkpoint: str, num_frames: int, device: str) -> None:
    if not isinstance(checkpoint, str) or not checkpoint:
        raise ValueError("checkpoint must name a trained model folder (config.json + model.safetensors, as "
                         "`partflow train --out DIR` writes it), e.g. checkpoint = \"runs/vm-regression\"")
    if isinstance(num_frames, bool) or not isinstance(num_frames, int) or num_frames < 0:
        raise ValueError(f"num_frames must be 0 (the model's own) or the model's number of future frames, got {num_frames!r}")
    if not isinstance(device, str) or not (device in ("", "auto", "cpu", "cuda") or (device.startswith("cuda:")
                                                                                and device[5:].isdigit())):
        raise ValueError(f"device must be auto, cpu, cuda or cuda:N, got {device!r}")


@dataclass
class RegressionGeneratorParams:
    """A trained regression video model: one deterministic forward pass per video."""

    checkpoint: str = ""
    """Folder of the trained model (``partflow train --out DIR``): ``config.json`` + ``model.safetensors``."""
    num_frames: int = nonnegative(0, hi=MAX_FRAMES)
    """Future frames N; 0 takes the model's (``frames`` in its config); any other value must equal it."""
    device: str = "auto"
    """auto (CUDA when available, else CPU), cpu, cuda or cuda:N."""
    reference_data: str = ""
    """For a retrieval-conditioned model (``reference = "retrieval"`` in its config): the folder of recorded
    demonstrations its references are retrieved from; empty takes the folder it was trained on (``data.data_dir`` in
    its ``config.json``). Ignored by other models."""
    reference_goal: str = ""
    """For a retrieval-conditioned model: a goal-model folder (``partflow train-goal``); when set, the retrieved
    reference is bent to end where that model puts the part (as ``goal-retrieval`` renders it) before the network
    refines it. Empty: the plain retrieved demo."""
    reference_max_spread_px: float | None = nonnegative(None)
    """With ``reference_goal``: bend the reference onto the goal only when the goal heatmap's spread (full-resolution
    pixels) is at most this, as ``goal-retrieval``'s ``max_spread_px`` (None, the default: always bend)."""
    reference_align: str = ""
    """For a retrieval-conditioned model: how its reference's demo is moved onto the part ('yaw' or 'translation',
    the retrieval generator's ``align``). Empty takes the model's (``reference_align`` in its ``config.json``, what it
    was trained with); any other value must equal it (a ConfigError otherwise: the network refines the reference it
    was trained on)."""
    reference_hinge_bend: bool | None = None
    """For a retrieval-conditioned model: bend a hinge reference about its hinge (``hinge_bend``); unset takes the
    model's, a set value must equal it."""
    reference_scene_goal: bool | None = None
    """For a retrieval-conditioned model: find a carried part's target again in the scene (``scene_goal``); unset
    takes the model's, a set value must equal it."""
    reference_appearance: str = ""
    """For a retrieval-conditioned model: 'demo' or 'current' part points splatted (``appearance``); empty takes the
    model's, a set value must equal it."""
    reference_hinge_from_scene: bool | None = None
    """For a retrieval-conditioned model: turn a door about its own edge (``hinge_from_scene``); unset takes the
    model's, a set value must equal it."""
    reference_scene_goal_refine: bool | None = None
    """For a retrieval-conditioned model: centre a scene goal on its target (``scene_goal_refine``); unset takes the
    model's, a set value must equal it."""
    residual_resolution: str = "crop"
    """For a residual retrieval-conditioned model (``reference_residual = true``): ``"crop"`` rebuilds the future from
    the 64-pixel crop like any other model and pastes it back; ``"full"`` adds the network's correction, upsampled, to
    the full-resolution reference video (where it corrects nothing the video is the retrieved demo itself). Ignored by
    other models."""

    def __post_init__(self) -> None:
        check_fields(self)
        _check_common(self.checkpoint, self.num_frames, self.device)
        if not isinstance(self.reference_data, str):
            raise ValueError(f"reference_data must be a folder path (a string), got {self.reference_data!r}")
        if not isinstance(self.reference_goal, str):
            raise ValueError(f"reference_goal must be a goal-model folder path (a string), got {self.reference_goal!r}")
        if self.reference_align not in ("", "yaw", "translation"):
            raise ValueError(f"reference_align must be 'yaw', 'translation' or empty (the model's), got "
                             f"{self.reference_align!r}")
        if self.reference_appearance not in ("", "demo", "current"):
            raise ValueError(f"reference_appearance must be 'demo', 'current' or empty (the model's), got "
                             f"{self.reference_appearance!r}")
        for key in ("reference_hinge_bend", "reference_scene_goal", "reference_hinge_from_scene",
                    "reference_scene_goal_refine"):
            if getattr(self, key) is not None and not isinstance(getattr(self, key), bool):
                raise ValueError(f"{key} must be true or false (or unset: the model's), got {getattr(self, key)!r}")
        if self.residual_resolution not in ("full", "crop"):
            raise ValueError(f"residual_resolution must be 'full' or 'crop', got {self.residual_resolution!r}")


@dataclass
class DiffusionGeneratorParams:
    """A trained diffusion video model, sampled with deterministic DDIM."""

    checkpoint: str = ""
    """Folder of the trained model (``partflow train --out DIR``): ``config.json`` + ``model.safetensors``."""
    num_frames: int = nonnegative(0, hi=MAX_FRAMES)
    """Future frames N; 0 takes the model's (``frames`` in its config); any other value must equal it."""
    ddim_steps: int = count(10, hi=10_000)
    """DDIM sampling steps (1 .. the model's train_timesteps)."""
    seed: int = seed_field()
    """Seed of the sampling noise (the same observation and seed give the same video)."""
    device: str = "auto"
    """auto (CUDA when available, else CPU), cpu, cuda or cuda:N."""

    def __post_init__(self) -> None:
        check_fields(self)
        _check_common(self.checkpoint, self.num_frames, self.device)


@dataclass
class GoalRetrievalGeneratorParams:
    """``goal-retrieval``: the retrieval baseline's demo, its motion bent to end where a learned goal model
    (``partflow train-goal``) predicts the part's final position."""

    checkpoint: str = ""
    """Folder of the trained goal model: ``config.json`` + ``model.safetensors``."""
    data: str = ""
    """Folder of recorded demonstrations (``partflow record``) the demo is retrieved from."""
    num_frames: int = nonnegative(0, hi=MAX_FRAMES)
    """Future frames; 0 takes the demo's own."""
    device: str = "auto"
    """auto (CUDA when available, else CPU), cpu, cuda or cuda:N."""
    max_spread_px: float | None = nonnegative(None)
    """Bend the demo onto the goal only when the goal heatmap's spread (full-resolution pixels) is at most this; a
    less sure prediction leaves the aligned demo's own motion (0: never bend; None, the default: always bend, as on
    Meta-World)."""
    max_goal_shift_m: float | None = nonnegative(None)
    """Bend the demo onto the goal only when the goal lies at most this far (metres) from the unbent demo's own last
    part centroid (None, the default: no such check). Where every scene is the same model in the same place (the
    kitchen), the retrieved demo already ends near the goal, and a prediction far from it is a miss (a part near the
    camera's height, whose goal plane runs nearly along the rays)."""
    align: Literal["yaw", "translation"] = "translation"
    """How the retrieved demo is moved onto the current part (the retrieval generator's ``align``)."""
    scene_goal: bool = False
    """Without a goal used, find the demo's target again in the scene (the retrieval generator's ``scene_goal``)."""
    hinge_bend: bool = False
    """Bend a hinge demo by its angle about the hinge (the retrieval generator's ``hinge_bend``)."""
    appearance: Literal["demo", "current"] = "demo"
    """Splat the demo's part points or the current part's, carried by the demo's motion (the retrieval generator's
    ``appearance``)."""
    hinge_from_scene: bool = False
    """Move a door demo's hinge onto the current door's edge (the retrieval generator's ``hinge_from_scene``)."""
    scene_goal_refine: bool = False
    """Refine the scene goal by the target's centroid (the retrieval generator's ``scene_goal_refine``)."""
    carry_tracked: bool = False
    """Move the rest of the tracked region (the door around its handle) with the part (the retrieval generator's
    ``carry_tracked``)."""

    def __post_init__(self) -> None:
        check_fields(self)
        if not isinstance(self.checkpoint, str) or not self.checkpoint:
            raise ValueError("checkpoint must name a trained goal-model folder (`partflow train-goal --out DIR`), "
                             "e.g. checkpoint = \"checkpoints/metaworld-goal\"")
        _check_common(self.checkpoint, self.num_frames, self.device)
        if not isinstance(self.data, str) or not self.data:
            raise ValueError("data must name the folder of recorded demonstrations (`partflow record --out DIR`), "
                             "e.g. data = \"data/metaworld-demos-20\"")
