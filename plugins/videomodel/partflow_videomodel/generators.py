"""The learned video generators ``regression`` and ``diffusion``: a model trained by ``partflow train``, run on one
observation.

``generate(observation, task, mask)``:

1. the task sentence names a task the model was trained on (``config.json``'s ``tasks``, name -> sentence; the task
   name itself is accepted too; a sentence shared by two tasks is settled by the bound scene's ``task_name``);
2. the crop side of that task x ``observation.camera`` (measured on the training clips) gives a square box centred on
   the frame-0 part ``mask.mask``, cropped and resized exactly as in training (:func:`~partflow_videomodel.data.encode_frames`);
3. a retrieval-conditioned model (``reference = "retrieval"``) first retrieves its reference from ``reference_data``
   (the nearest recorded demo moved onto the part, :mod:`partflow_videomodel.reference`), cropped alike; then
   the network (EMA weights, ``torch.inference_mode``) predicts the future frames in network channels, decoded with the
   frame-0 codec (depth relative to the part's median depth);
4. the crops are pasted back into the full frame (:func:`~partflow_videomodel.views.paste`): outside the box the future
   equals frame 0. Inside it, a pixel whose predicted depth saturates the depth channel (beyond ``depth_scale`` of the
   part) where frame 0's does too, on the same side, keeps frame 0's depth (the far background), instead of the
   codec's "no measurement". A residual retrieval-conditioned model with ``residual_resolution = "full"`` instead
   adds its correction, upsampled, to the full-resolution reference video
   (:func:`~partflow_videomodel.reference.refine_full_resolution`): outside the box the future is the reference's.

The video has frame 0 (the observation itself, mask = the given part mask) and the model's ``frames`` future frames,
full-frame intrinsics and pose, predicted per-frame part masks (none from a model trained without the mask channel,
``mask_channel = false``), ``oracle=False``. The checkpoint is loaded once, when
the backend is built (a missing, corrupt or mismatched one is a
:class:`~partflow_videomodel.checkpoint.CheckpointError` naming the file), and shared between backends of the same
folder and device.
"""

from __future__ import annotations

import json
import threading
from abc import abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from partflow.errors import ConfigError, InputError, PartflowError
from partflow.interfaces import VideoGenerator
from partflow.types import Observation, PartMask, RGBDVideo
from partflow_videomodel.checkpoint import CONFIG_FILE, WEIGHTS_FILE, CheckpointError, load_trained
from partflow_videomodel.config import ModelConfig
from partflow_videomodel.data import encode_frames
from partflow_videomodel.normalize import DEPTH_CHANNEL, saturated_alike
from partflow_videomodel.objectives import make_objective
from partflow_videomodel.params import DiffusionGeneratorParams, RegressionGeneratorParams
from partflow_videomodel.views import paste


@dataclass
class TrainedModel:
    """A loaded model folder: the network (EMA weights, eval mode), its config and what training measured."""

    path: Path
    model: torch.nn.Module
    config: ModelConfig
    device: torch.device
    sentences: dict[str, str]
    crop_sides: dict[str, dict[str, int]]
    image_sizes: dict[str, dict[str, list[int]]] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    other_sentences: dict[str, list[str]] = field(default_factory=dict)
    """Task name -> the other sentences its training clips were worded with (``config.json``'s ``other_sentences``)."""

    def task_name(self, task: str, scene_task_name: str | None = None) -> str:
        """The model's task name for the sentence (or name) ``task``; ConfigError listing the known ones otherwise."""
        names = list(self.config.task_names)
        matches = [n for n in names if task in (self.sentences.get(n), *self.other_sentences.get(n, ()))]
        if len(matches) == 1:
            return matches[0]
        if len(matches) > 1:
            if scene_task_name in matches:
                return scene_task_name
            raise ConfigError(f"task sentence {task!r} is shared by the model's tasks {', '.join(matches)}; bind the "
                              f"scene (its task_name settles it) or pass the task name")
        if task in names:
            return task
        known = "; ".join(f"{n} ({self.sentences[n]!r})" if self.sentences.get(n) else n for n in names)
        raise ConfigError(f"the video model {self.path} was not trained on the task {task!r}; it knows: {known}")

    def crop_side(self, task_name: str, camera: str, width: int, height: int) -> int:
        """The crop side measured in training for ``task_name`` x ``camera``, for frames of ``width x height``."""
        sides = self.crop_sides.get(task_name, {})
        if not camera and len(sides) == 1:
            camera = next(iter(sides))
        if camera not in sides:
            raise ConfigError(f"the video model {self.path} was not trained on camera {camera!r} for task "
                              f"{task_name!r}; it knows camera(s) {', '.join(sides) or 'none'} for that task")
        size = self.image_sizes.get(task_name, {}).get(camera)
        if size is not None and list(size) != [width, height]:
            raise ConfigError(f"the video model {self.path} was trained on {size[0]}x{size[1]} frames of "
                              f"{task_name}/{camera}; this observation is {width}x{height}")
        return int(sides[camera])


_CACHE: dict[tuple[Any, ...], Any] = {}
_CACHE_LOCK = threading.Lock()


def _device(name: str) -> torch.device:
    if name in ("", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} asked for but CUDA is not available here; use device = \"auto\" or \"cpu\"")
    return dev


def cached_load(folder: str | Path, device: str, load: Callable[[Path, torch.device], Any]) -> Any:
    """``load(folder, device)``, once per folder, device and version of its config and weights files (the evaluation
    builds a generator per episode; a folder retrained since is loaded again)."""
    folder = Path(folder).expanduser().resolve()
    dev = _device(device)
    stamp = []
    for name in (CONFIG_FILE, WEIGHTS_FILE):
        try:
            st = (folder / name).stat()
            stamp.append((st.st_mtime_ns, st.st_size))
        except OSError:
            stamp.append(None)
    key = (str(folder), str(dev), tuple(stamp))
    with _CACHE_LOCK:
        if key in _CACHE:
            return _CACHE[key]
    loaded = load(folder, dev)
    with _CACHE_LOCK:
        for old in [k for k in _CACHE if k[:2] == key[:2]]:                 # a folder retrained since: drop the old one
            del _CACHE[old]
        _CACHE[key] = loaded
    return loaded


def load_model(folder: str | Path, device: str = "auto") -> TrainedModel:
    """The trained model in ``folder`` on ``device``, loaded once per folder, file version and device."""
    return cached_load(folder, device, _load_trained_model)


def _load_trained_model(folder: Path, dev: torch.device) -> TrainedModel:
    model, config, extra = load_trained(folder, device=dev)
    config_path = folder / CONFIG_FILE
    sides = extra.get("crop_sides")
    if not isinstance(sides, dict) or not sides:
        raise CheckpointError(f"{config_path}: no crop_sides (task -> camera -> pixels); it was not written by "
                              f"`partflow train`, which the generators need to crop as in training")
    try:
        sides = {str(t): {str(c): int(s) for c, s in cams.items()} for t, cams in sides.items()}
    except (AttributeError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{config_path}: crop_sides must map task -> camera -> pixels ({exc})") from exc
    unknown = [t for t in sides if t not in config.task_names]
    if not config.task_names or unknown:
        raise CheckpointError(f"{config_path}: crop_sides name task(s) {', '.join(unknown) or '(any)'} that the model's "
                              f"task_names {list(config.task_names)} lack")
    sentences = extra.get("tasks") or {}
    if not isinstance(sentences, dict):
        raise CheckpointError(f"{config_path}: tasks must map task name -> sentence")
    others = extra.get("other_sentences") or {}
    if not isinstance(others, dict) or not all(isinstance(v, list) for v in others.values()):
        raise CheckpointError(f"{config_path}: other_sentences must map task name -> a list of sentences")
    return TrainedModel(path=folder, model=model, config=config, device=dev,
                        sentences={str(k): str(v) for k, v in sentences.items()}, crop_sides=sides,
                        image_sizes=extra.get("image_sizes") or {}, extra=extra,
                        other_sentences={str(k): [str(x) for x in v] for k, v in others.items()})


def reference_options(trained: TrainedModel, params: RegressionGeneratorParams | None) -> dict[str, Any]:
    """The retrieval options of a retrieval-conditioned model's reference: the ones it was trained with (its
    config's ``reference_*``). A generator parameter that names another value is a ConfigError: the network learned
    to correct references made one way, and one made another way (a demo not turned onto a turned layout) is not what
    it refines."""
    options = trained.config.retrieval_options()
    if params is None:
        return options
    asked = {key: getattr(params, f"reference_{key}") for key in options}
    asked = {key: (None if value == "" else value) for key, value in asked.items()}   # "" / None: the model's
    wrong = [f"reference_{k} = {v!r} here, {options[k]!r} in training" for k, v in asked.items()
             if v is not None and v != options[k]]
    if wrong:
        raise ConfigError(f"the video model {trained.path} was trained on references retrieved otherwise "
                          f"({'; '.join(wrong)}); leave those parameters unset to take the model's, or train a model "
                          f"with them (model.reference_* in the training config)")
    return options


class LearnedVideoGenerator(VideoGenerator):
    """Common part of the learned generators (see the module); subclasses name their objective."""

    objective: ClassVar[str] = ""
    label: ClassVar[str] = ""

    def __init__(self, params: Any) -> None:
        super().__init__(params)
        self.trained = load_model(params.checkpoint, params.device)
        config = self.trained.config
        if config.objective != self.objective:
            raise CheckpointError(f"{self.trained.path / CONFIG_FILE}: the model was trained with the "
                                  f"{config.objective!r} objective; use the video_generator '{config.objective}' "
                                  f"for it, not '{self.objective}'")
        regression = params if isinstance(params, RegressionGeneratorParams) else None  # only they set references
        full = config.reference_residual and regression is not None and regression.residual_resolution == "full"
        self._full_resolution = bool(full)
        """The correction is added to the full-resolution reference (a residual model, ``residual_resolution``)."""
        self._time_factor = 1
        """Output frames per network frame: > 1 for a residual model refining a denser reference (see ``num_frames``)."""
        if params.num_frames not in (0, config.frames):
            if not (full and params.num_frames % config.frames == 0):
                also = (f", or a multiple of {config.frames} (the reference is then retrieved at that many frames and "
                        "the correction interpolated in time)") if full else ""
                raise ConfigError(f"num_frames = {params.num_frames}, but the video model {self.trained.path} makes "
                                  f"{config.frames} future frames; leave num_frames at 0 or set it to "
                                  f"{config.frames}{also}")
            self._time_factor = params.num_frames // config.frames
        self._objective = make_objective(config)
        self._retriever = None
        if config.reference == "retrieval":
            from partflow_videomodel.reference import make_retriever

            folder = (regression.reference_data if regression is not None else "") or \
                (self.trained.extra.get("data") or {}).get("data_dir", "")
            if not folder or not Path(folder).expanduser().is_dir():
                raise ConfigError(f"the video model {self.trained.path} refines a retrieved demonstration, but its "
                                  f"demonstrations folder {folder or '(none recorded)'!r} is missing; record it "
                                  f"(`partflow record --suite metaworld --seeds 100-104 --out {folder or 'DIR'}`) or set "
                                  "video_generator.reference_data")
            self._retriever = make_retriever(folder, config.frames * self._time_factor,
                                             reference_options(self.trained, regression))
        self._goal_model = None
        if regression is not None and regression.reference_goal:
            if config.reference != "retrieval":
                raise ConfigError(f"reference_goal bends a retrieved reference, but the video model {self.trained.path} "
                                  "is not retrieval-conditioned (its config has reference = 'none')")
            from partflow_videomodel.goal import load_goal_model

            self._goal_model = cached_load(regression.reference_goal, params.device, load_goal_model)

    def reads_demonstrations(self) -> bool:
        """A retrieval-conditioned model reads recorded demonstrations at inference (its reference): HYBRID; a
        plain model reads only its weights."""
        return self._retriever is not None

    @classmethod
    def reads_demonstrations_with(cls, params: Mapping[str, Any]) -> bool:
        """Whether the checkpoint ``params["checkpoint"]`` names is retrieval-conditioned (its ``config.json``'s
        ``model.reference``); False when that file cannot be read (the model could not be built either)."""
        try:
            document = json.loads((Path(str(params.get("checkpoint", ""))) / CONFIG_FILE).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError):
            return False
        model = document.get("model") if isinstance(document, dict) else None
        return isinstance(model, dict) and model.get("reference") == "retrieval"

    @property
    def num_frames(self) -> int:
        """Future frames N of every generated video (it holds N + 1 with frame 0)."""
        return self.trained.config.frames * self._time_factor

    @abstractmethod
    def _sample(self, cond: torch.Tensor, task: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        """The predicted future (1, 5, T, S, S) in normalised channels for one condition frame, task id and (for a
        retrieval-conditioned model) reference."""

    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo:
        trained, config = self.trained, self.trained.config
        if mask.mask.shape != observation.shape:
            raise ConfigError(f"the part mask is {mask.mask.shape}, the observation {observation.shape}")
        scene_task = self.scene.task_name if self.scene is not None else ""
        name = trained.task_name(task, scene_task or None)
        h, w = observation.shape
        side = trained.crop_side(name, observation.camera, w, h)
        depth0 = np.asarray(observation.depth, dtype=np.float32)
        try:
            example = encode_frames(observation.rgb[None], depth0[None], mask.mask[None], observation.intrinsics, side,
                                    config)
        except InputError:
            raise
        except ValueError as exc:
            raise InputError(f"cannot crop the observation for the video model {trained.path}: {exc}") from exc
        cond = example.cond[None].to(trained.device)
        task_row = torch.tensor([config.task_index(name)], dtype=torch.long, device=trained.device)
        reference, reference_video = None, None
        info: dict[str, Any] = {}
        if self._retriever is not None:
            from partflow_videomodel.reference import encode_reference, retrieve_reference

            goal, goal_info = self._reference_goal(observation, depth0, mask.mask, name)
            reference_video = retrieve_reference(self._retriever, observation, name, mask.mask, config,
                                                 factor=self._time_factor, goal=goal)
            reference = encode_reference(reference_video, mask.mask, side, config,
                                         every=self._time_factor)[None].to(trained.device)
            info["reference"] = {**reference_video.info, **goal_info}
        with torch.inference_mode():
            out = self._sample(cond, task_row, reference)[0].float().cpu()      # (5, T, S, S)
        box = example.box
        if reference_video is not None and self._full_resolution:
            from partflow_videomodel.reference import interpolate_in_time, refine_full_resolution

            assert reference is not None
            correction = interpolate_in_time((out - reference[0].float().cpu()).numpy(), self._time_factor)
            future = refine_full_resolution(reference_video, correction, box, example.codec)
            future_rgb, future_depth, future_mask = future.rgb, future.depth, future.mask
        else:
            frames = example.codec.decode(out)
            future_rgb = paste(frames.rgb, observation.rgb, box)
            future_depth = paste(frames.depth.astype(np.float32), depth0, box)
            future_mask = paste(frames.mask, mask.mask, box)
            # beyond the depth channel's range (decoded as "no measurement") where frame 0 is too: frame 0's depth
            static = saturated_alike(out[DEPTH_CHANNEL].numpy(), example.cond[DEPTH_CHANNEL].numpy()[None])
            static_full = paste(static, np.ones(observation.shape, dtype=bool), box)
            future_depth = np.where(static_full & (future_depth == 0), depth0[None], future_depth)
        # a model without a mask channel (the ablation) predicts none: the video carries no masks rather than empty ones
        masks = np.concatenate([mask.mask[None], future_mask]) if config.mask_channel else None
        return RGBDVideo(rgb=np.concatenate([observation.rgb[None], future_rgb]),
                         depth=np.concatenate([depth0[None], future_depth.astype(np.float32)]),
                         intrinsics=observation.intrinsics, world_from_camera=observation.world_from_camera,
                         masks=masks, source=self._source(info), oracle=False, info=info)

    def _reference_goal(self, observation: Observation, depth0: np.ndarray, mask: np.ndarray,
                        name: str) -> tuple[np.ndarray | None, dict[str, Any]]:
        """Where ``reference_goal``'s model puts the part (None without one, or when its heatmap is more spread out
        than ``reference_max_spread_px``), and what it predicted, for the video's info."""
        if self._goal_model is None:
            return None, {}
        try:
            goal = self._goal_model.predict(observation.rgb, depth0, mask, name, observation.intrinsics,
                                            observation.world_from_camera)
        except ValueError as exc:
            if isinstance(exc, PartflowError):
                raise
            raise InputError(f"the reference's goal cannot be placed in 3D: {exc}") from exc
        limit = self.params.reference_max_spread_px
        used = limit is None or goal.spread_px <= limit
        return (goal.point if used else None), {"goal_point": goal.point.tolist(), "goal_spread_px": goal.spread_px,
                                                 "goal_used": used}

    def _source(self, info: dict[str, Any]) -> str:
        if self._retriever is None:
            return self.label
        demo = Path(str(info.get("reference", {}).get("demo", "?")))
        return f"{self.label}, refining retrieval of {'/'.join(demo.parts[-3:])}"


class RegressionVideoGenerator(LearnedVideoGenerator):
    """A regression-trained video model: one deterministic forward pass."""

    objective = "regression"
    label = "regression (learned)"

    def __init__(self, params: RegressionGeneratorParams | None = None) -> None:
        super().__init__(params or RegressionGeneratorParams())

    def _sample(self, cond: torch.Tensor, task: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        return self._objective.generate(self.trained.model, cond, task, reference=reference)


class DiffusionVideoGenerator(LearnedVideoGenerator):
    """A diffusion-trained video model, sampled with ``ddim_steps`` deterministic DDIM steps from seeded noise."""

    objective = "diffusion"
    label = "diffusion (learned)"

    def __init__(self, params: DiffusionGeneratorParams | None = None) -> None:
        super().__init__(params or DiffusionGeneratorParams())
        if params is not None and params.ddim_steps > self.trained.config.train_timesteps:
            raise ConfigError(f"ddim_steps = {params.ddim_steps} exceeds the model's {self.trained.config.train_timesteps} "
                              f"training timesteps")

    def _sample(self, cond: torch.Tensor, task: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        generator = torch.Generator(device=self.trained.device).manual_seed(self.params.seed)
        return self._objective.generate(self.trained.model, cond, task, steps=self.params.ddim_steps, generator=generator)
