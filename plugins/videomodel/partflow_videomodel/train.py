"""Training the video model on recorded clips, resumable: :func:`train`.

What a run writes into ``out_dir``:

* a training checkpoint every ``checkpoint_every`` steps and at the end: ``checkpoint.json`` naming a
  ``checkpoint-<step>-<token>.safetensors`` (:mod:`partflow_videomodel.train_state`: no pickle, and a kill never leaves
  half of one or a mismatched pair). The tensors file holds the model, its EMA copy, the optimiser's tensors and the
  torch generator's state; the JSON the step, numpy's generator state, the loss history, the model config, the
  training arguments and a fingerprint of the data. A run started on a folder that holds one continues from its step
  (a killed run loses at most ``checkpoint_every`` steps); the continued run draws the same batches and noise as an
  uninterrupted one. A checkpoint that is corrupt or was written for another model, other training arguments or other
  data is a :class:`~partflow_videomodel.checkpoint.CheckpointError` naming the file, and so is an old pickle
  ``checkpoint.pt`` in the folder, which is never opened.
* at the end: ``model.safetensors`` (the EMA weights, which inference uses) and ``config.json`` (``{"model":
  ModelConfig, "tasks": {name: sentence}, "crop_sides": {task: {camera: side}}, "image_sizes", "data": summary,
  "training": arguments, steps, wall time, final loss}``), ``loss.png`` and ``train_log.json``.

Determinism: the weights are initialised from ``config.seed``; batches (drawn with replacement) come from a numpy
generator and the diffusion noise and timesteps from a torch generator on the training device, both seeded with
``config.seed`` and saved in the checkpoint. EMA: ``ema_w <- d ema_w + (1 - d) w`` after every step with ``d = min(ema,
(1 + n) / (10 + n))`` after ``n`` updates (a warm-up, so short runs are not dominated by the initial weights).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from partflow_videomodel.checkpoint import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    CheckpointError,
    check_state_dict,
    save_checkpoint,
)
from partflow_videomodel.config import ModelConfig
from partflow_videomodel.data import CROP_BORDER, CROP_MARGIN, TrainingData, load_training_data
from partflow_videomodel.objectives import make_objective
from partflow_videomodel.train_state import (
    MANIFEST,
    load_optimizer,
    load_state,
    optimizer_parts,
    prefixed,
    refuse_legacy,
    save_state,
    unprefixed,
)
from partflow_videomodel.unet import UNet, count_parameters

TRAIN_CHECKPOINT = MANIFEST
"""The training checkpoint's manifest in ``out_dir`` (see :mod:`partflow_videomodel.train_state`)."""
TRAIN_LOG = "train_log.json"
LOSS_PLOT = "loss.png"
CHECKPOINT_FORMAT = "partflow-videomodel-train"
CHECKPOINT_VERSION = 2  # 1 was a torch.save pickle, no longer read
TASK_EMBEDDING = "task_embed."
"""Prefix of the task embedding's weights (:class:`~partflow_videomodel.unet.UNet`), the ones tied to the task list."""


@dataclass
class TrainResult:
    """What :func:`train` did."""

    out_dir: Path
    steps: int
    """Steps the model has been trained for in all (this run and the ones it resumed)."""
    resumed_from: int
    """The step this run started at (0 for a fresh run)."""
    loss_history: list[float]
    """The training loss of every step, from step 1."""
    wall_time_s: float
    """Time spent in the training loop, over every run that built this model."""
    config: ModelConfig
    device: str
    extra: dict[str, Any] = field(default_factory=dict)
    """The other keys of the written ``config.json``."""


def resolve_device(device: str | torch.device | None) -> torch.device:
    """``None``/``""``/``"auto"``: CUDA when available, else the CPU; else the named device (checked)."""
    if device is None or (isinstance(device, str) and device in ("", "auto")):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"unknown device {device!r} (use cpu, cuda, cuda:N or auto)") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} asked for but CUDA is not available here; use device=cpu or auto")
    return dev


def _check_args(steps: int, batch_size: int, lr: float, ema: float, checkpoint_every: int) -> None:
    for name, value in (("steps", steps), ("batch_size", batch_size), ("checkpoint_every", checkpoint_every)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if isinstance(lr, bool) or not isinstance(lr, int | float) or not (math.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be a positive number, got {lr!r}")
    if isinstance(ema, bool) or not isinstance(ema, int | float) or not 0 <= ema < 1:
        raise ValueError(f"ema must be a decay in [0, 1), got {ema!r}")


def ema_decay(ema: float, updates: int) -> float:
    """The EMA decay after ``updates`` updates: ``min(ema, (1 + n) / (10 + n))``."""
    return min(float(ema), (1.0 + updates) / (10.0 + updates))


@torch.no_grad()
def _ema_update(ema_model: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    for e, p in zip(ema_model.parameters(), model.parameters()):
        e.lerp_(p.detach(), 1.0 - decay)
    for e, b in zip(ema_model.buffers(), model.buffers()):
        e.copy_(b)


def optimizer_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, model: torch.nn.Module,
                   ema_model: torch.nn.Module, ema: float, step: int) -> float:
    """One update from ``loss`` (the step-th, from 0), then the EMA copy follows the model; the loss value."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    _ema_update(ema_model, model, ema_decay(ema, step))
    return float(loss.detach())


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _fingerprint(data: TrainingData) -> dict[str, Any]:
    """What must not change between a checkpoint and the run that resumes it."""
    return {"files": [c.path for c in data.clips], "crop_sides": data.crop_sides, "crop_margin": data.margin}


def read_train_checkpoint(out_dir: str | Path) -> dict[str, Any] | None:
    """The training state in ``out_dir`` (validated for format), ``None`` when there is none: the JSON document's keys,
    with ``model`` and ``ema`` (state dicts), ``optimizer`` (``(tensors, JSON)`` for
    :func:`~partflow_videomodel.train_state.load_optimizer`) and ``rng`` (``{"numpy": state dict, "torch": uint8
    tensor}``). A corrupt one, or an old pickle ``checkpoint.pt``, is a :class:`CheckpointError` naming the file."""
    loaded = load_state(out_dir)
    if loaded is None:
        return None
    document, tensors = loaded
    path = Path(out_dir) / TRAIN_CHECKPOINT
    keys = ("format", "version", "step", "config", "train_args", "data", "optimizer", "rng_numpy", "loss_history",
            "elapsed_s")
    if document.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a partflow video-model training checkpoint (format "
                              f"{document.get('format')!r}); is it a train-goal folder?")
    if document.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: training checkpoint version {document.get('version')!r}, this code reads "
                              f"{CHECKPOINT_VERSION}")
    missing = [k for k in keys if k not in document] + [k for k in ("rng/torch",) if k not in tensors]
    if missing:
        raise CheckpointError(f"{path}: the training checkpoint lacks {', '.join(missing)}")
    step = document["step"]
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise CheckpointError(f"{path}: the step must be a non-negative integer, got {step!r}")
    if not isinstance(document["loss_history"], list) or len(document["loss_history"]) != step:
        raise CheckpointError(f"{path}: the loss history does not match the step ({step})")
    return {**document, "model": unprefixed("model", tensors), "ema": unprefixed("ema", tensors),
            "optimizer": (tensors, document["optimizer"]),
            "rng": {"numpy": document["rng_numpy"], "torch": tensors["rng/torch"]}}


def _differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    return [f"{k}: {a.get(k)!r} there, {b.get(k)!r} here" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def _resume(path: Path, state: dict[str, Any], config: ModelConfig, train_args: dict[str, Any],
            fingerprint: dict[str, Any], model: torch.nn.Module, ema_model: torch.nn.Module,
            optimizer: torch.optim.Optimizer) -> None:
    """Check that ``state`` belongs to this run and load it into the model, its EMA copy and the optimiser."""
    hint = "; train into another --out folder, or delete it to start over"
    try:  # a checkpoint written before a config field existed holds that field's default
        saved = ModelConfig.from_dict(state["config"]).to_dict()
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: its model config is not valid here ({exc}){hint}") from exc
    diff = _differences(saved, config.to_dict())
    if diff:
        raise CheckpointError(f"{path}: written for another model config ({'; '.join(diff)}){hint}")
    diff = _differences(state["train_args"], train_args)
    if diff:
        raise CheckpointError(f"{path}: written with other training arguments ({'; '.join(diff)}){hint}")
    if state["data"] != fingerprint:
        old, new = state["data"], fingerprint
        what = []
        if old.get("files") != new.get("files"):
            gone = sorted(set(old.get("files", [])) - set(new["files"]))
            added = sorted(set(new["files"]) - set(old.get("files", [])))
            what.append(f"clips added: {', '.join(added[:3]) or 'none'}, clips gone: {', '.join(gone[:3]) or 'none'}")
        if old.get("crop_sides") != new.get("crop_sides") or old.get("crop_margin") != new.get("crop_margin"):
            what.append(f"crop sides {old.get('crop_sides')} there, {new.get('crop_sides')} here")
        raise CheckpointError(f"{path}: written for other training data ({'; '.join(what) or 'it changed'}){hint}")
    for name, module in (("model", model), ("ema", ema_model)):
        check_state_dict(f"{path} ({name})", module.state_dict(), state[name])
        module.load_state_dict(state[name])
    load_optimizer(optimizer, *state["optimizer"], where=str(path))


def _input_kind(config: ModelConfig) -> str:
    """What the network's per-frame input holds: ``"noisy"`` (diffusion's x_t), ``"zeros"`` (plain regression) or the
    reference a regression network refines."""
    return "noisy" if config.objective == "diffusion" else ("zeros" if config.reference == "none" else config.reference)


def warm_start(model: torch.nn.Module, config: ModelConfig, folder: str | Path) -> dict[str, Any]:
    """Load the trained model in ``folder`` (``model.safetensors`` + ``config.json``) into ``model`` as its starting
    weights; returns what was loaded, for the training log.

    The architecture (size, frames, channels) must match. A model of other tasks (another suite's) gives every weight
    but the task embedding, which starts fresh (its rows name other tasks); ``init_tasks`` in the result names them.
    A regression model may start a diffusion model:
    the diffusion network's extra timestep MLP starts with a zero output layer, and the stem's weights on the noisy
    input ``x_t`` (which a regression network always sees as zeros, so never learned) start at zero, so that at step 0
    the diffusion network returns the regression's prediction at every timestep — with ``prediction = "x0"`` exactly
    the clean change a diffusion network must estimate — and training then teaches it to use ``x_t``. A regression
    model may start a retrieval-conditioned one (``reference = "retrieval"``) the same way: the stem's weights on the
    per-frame input (zeros for the plain model, the reference's change here) start at zero; a residual one
    (``reference_residual``) also starts with a zero output layer, so that at step 0 it returns the reference exactly
    and training, on the plain model's features, learns the correction.
    """
    from safetensors.torch import load_file

    from partflow_videomodel.checkpoint import read_config

    folder = Path(folder)
    source_config, _ = read_config(folder)
    keys = ("size", "frames", "channels")
    mismatch = [f"{k}: {getattr(source_config, k)!r} there, {getattr(config, k)!r} here" for k in keys
                if getattr(source_config, k) != getattr(config, k)]
    if mismatch:
        raise CheckpointError(f"{folder}: init_from needs a model of the same architecture "
                              f"({'; '.join(mismatch)})")
    try:
        state = load_file(str(folder / WEIGHTS_FILE))
    except (OSError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{folder / WEIGHTS_FILE}: cannot read the weights to start from ({exc})") from exc
    other_tasks = (source_config.num_tasks, source_config.task_names) != (config.num_tasks, config.task_names)
    if other_tasks:  # another suite's tasks: every weight but the task embedding carries over, that one starts fresh
        state = {k: v for k, v in state.items() if not k.startswith(TASK_EMBEDDING)}
    own = model.state_dict()
    shared = {k: v for k, v in state.items() if k in own}
    check_state_dict(f"{folder / WEIGHTS_FILE} (init_from)", {k: own[k] for k in shared}, shared)
    unknown = sorted(set(state) - set(own))
    if unknown:
        raise CheckpointError(f"{folder / WEIGHTS_FILE}: holds weights this network lacks ({', '.join(unknown[:3])})")
    fresh = sorted(set(own) - set(state))
    with torch.no_grad():
        model.load_state_dict(shared, strict=False)
        time_mlp = getattr(model, "time_mlp", None)
        if _input_kind(source_config) != _input_kind(config):   # zeros, a reference, x_t: what was learned is moot
            model.stem.weight[:, :model.frame_channels].zero_()
            if time_mlp is not None:
                time_mlp[-1].weight.zero_()
                time_mlp[-1].bias.zero_()
        if config.reference_residual and not source_config.reference_residual:  # step 0 returns the reference itself
            model.head.weight.zero_()
            model.head.bias.zero_()
    source_training = read_config(folder)[1].get("training") or {}
    return {"init_from": str(folder), "init_objective": source_config.objective, "loaded": len(shared),
            "fresh": fresh, "init_training": source_training,
            **({"init_tasks": list(source_config.task_names)} if other_tasks else {})}


def _plot_loss(history: list[float], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    steps = np.arange(1, len(history) + 1)
    loss = np.asarray(history, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    try:
        ax.plot(steps, loss, color="tab:blue", alpha=0.3, lw=0.8, label="loss per step")
        window = max(1, min(100, len(loss) // 10))
        if window > 1:
            smooth = np.convolve(loss, np.ones(window) / window, mode="valid")
            ax.plot(steps[window - 1:], smooth, color="tab:blue", lw=1.8, label=f"mean of {window} steps")
        if np.all(loss > 0):
            ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_ylabel("training loss")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
        fig.savefig(tmp)
        os.replace(tmp, path)
    finally:
        plt.close(fig)


def train(config: ModelConfig, data_dir: str | Path, out_dir: str | Path, steps: int, batch_size: int = 4,
          lr: float = 3e-4, ema: float = 0.995, checkpoint_every: int = 100, seed: int | None = None,
          device: str | torch.device | None = None, progress: bool = True, crop_margin: float = CROP_MARGIN,
          on_step: Callable[[int, float], None] | None = None, init_from: str | Path | None = None) -> TrainResult:
    """Train ``config``'s network on the clips under ``data_dir`` for ``steps`` steps in all, into ``out_dir``.

    ``config.task_names`` empty trains on every task found (the written config names them); ``config.objective`` picks
    regression or diffusion. ``seed`` (default ``config.seed``) seeds the initialisation, the batches and the noise;
    ``device`` ``None`` is CUDA when available, else the CPU; ``crop_margin`` scales the crop side over the part's
    largest extent; ``on_step(step, loss)`` is called after every step (an exception there stops the run, leaving the
    last checkpoint); ``init_from`` names a trained model folder whose weights a fresh run starts from
    (:func:`warm_start`; its training time is not counted in this run's wall time, but recorded beside it). If
    ``out_dir`` holds a training checkpoint of the same model, arguments and data, training
    continues from its step (a checkpoint at or past ``steps`` only rewrites the final outputs). See the module for
    what is written.
    """
    _check_args(steps, batch_size, lr, ema, checkpoint_every)
    refuse_legacy(out_dir)                    # before the data is read: an old pickle is never opened, and said so fast
    if seed is not None:
        config = dataclasses.replace(config, seed=int(seed))
    out_dir = Path(out_dir)
    t_data = time.perf_counter()
    data = load_training_data(data_dir, config, margin=crop_margin, progress=progress)
    data_time = time.perf_counter() - t_data
    config = data.config
    dev = resolve_device(device)

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        model = UNet.from_config(config)
    model.to(dev).train()
    ema_model = copy.deepcopy(model).eval()
    for p in ema_model.parameters():
        p.requires_grad_(False)
    init = warm_start(model, config, init_from) if init_from else None
    ema_model.load_state_dict(model.state_dict())
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr)
    objective = make_objective(config)
    batch_rng = np.random.default_rng(config.seed)
    noise_gen = torch.Generator(device=dev).manual_seed(config.seed)

    train_args = {"batch_size": batch_size, "lr": float(lr), "ema": float(ema), "seed": config.seed}
    if init_from:
        train_args["init_from"] = str(init_from)
    train_args = json.loads(json.dumps(train_args))       # as the checkpoint's JSON gives them back, to compare
    fingerprint = json.loads(json.dumps(_fingerprint(data)))
    ckpt_path = out_dir / TRAIN_CHECKPOINT
    start, history, elapsed_before, resumes = 0, [], 0.0, []
    state = read_train_checkpoint(out_dir)
    if state is not None:
        _resume(ckpt_path, state, config, train_args, fingerprint, model, ema_model, optimizer)
        start, history = int(state["step"]), [float(v) for v in state["loss_history"]]
        elapsed_before = float(state["elapsed_s"])
        resumes = [int(s) for s in state.get("resumes", [])] + [start]
        try:
            batch_rng.bit_generator.state = state["rng"]["numpy"]
            noise_gen.set_state(state["rng"]["torch"])
        except (TypeError, ValueError, KeyError, RuntimeError) as exc:
            raise CheckpointError(f"{ckpt_path}: the saved random generator states are not valid here ({exc}); "
                                  "delete the checkpoint to start over") from exc
    out_dir.mkdir(parents=True, exist_ok=True)

    cond_all, frames_all, task_all = data.cond.to(dev), data.frames.to(dev), data.task.to(dev)
    reference_all = data.reference.to(dev) if data.reference is not None else None
    n_examples = len(data)

    def save(step: int, elapsed: float) -> None:
        opt_tensors, opt_json = optimizer_parts(optimizer.state_dict())
        tensors = {**prefixed("model", model.state_dict()), **prefixed("ema", ema_model.state_dict()), **opt_tensors,
                   "rng/torch": noise_gen.get_state()}
        save_state(out_dir, {
            "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "step": step, "config": config.to_dict(),
            "train_args": train_args, "data": fingerprint, "optimizer": opt_json,
            "rng_numpy": batch_rng.bit_generator.state, "loss_history": list(history), "elapsed_s": elapsed,
            "resumes": resumes}, tensors)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, initial=min(start, steps), desc=f"train {config.objective}", unit="step",
                   dynamic_ncols=True)
    t0 = time.perf_counter()
    step = start
    try:
        while step < steps:
            idx = torch.from_numpy(batch_rng.integers(0, n_examples, size=batch_size)).to(dev)
            loss = objective.loss(model, cond_all[idx], frames_all[idx], task_all[idx], generator=noise_gen,
                                  reference=reference_all[idx] if reference_all is not None else None)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"the training loss became {loss.item()} at step {step + 1}; lower lr")
            value = optimizer_step(optimizer, loss, model, ema_model, ema, step)
            step += 1
            history.append(value)
            if step % checkpoint_every == 0 or step == steps:
                save(step, elapsed_before + time.perf_counter() - t0)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{value:.4f}", refresh=False)
            if on_step is not None:
                on_step(step, value)
    finally:
        if bar is not None:
            bar.close()
    session = time.perf_counter() - t0
    wall = elapsed_before + session

    tail = history[-max(1, min(50, len(history))):]
    training = {"steps": step, "batch_size": batch_size, "lr": float(lr), "ema": float(ema), "seed": config.seed,
                "checkpoint_every": checkpoint_every, "device": str(dev), "weights": "EMA",
                "wall_time_s": round(wall, 3), "data_time_s": round(data_time, 3),
                "steps_per_s": round((step - start) / session, 3) if session > 0 and step > start else None,
                "final_loss": history[-1] if history else None, "final_loss_mean50": float(np.mean(tail)) if history else None,
                "resumed_at": resumes, "parameters": count_parameters(model)}
    if init is not None:
        training["warm_start"] = init
    extra = {"format": "partflow-videomodel", "tasks": data.sentences, "crop_sides": data.crop_sides,
             "crop_margin": data.margin, "crop_border": CROP_BORDER, "image_sizes": data.image_sizes,
             "data": data.summary(), "training": training}
    if data.other_sentences:
        extra["other_sentences"] = data.other_sentences
    save_checkpoint(out_dir, ema_model, config, extra=extra)
    _plot_loss(history, out_dir / LOSS_PLOT, f"{config.objective}: {len(data)} clips, {step} steps, batch {batch_size}")
    log = {**training, "model": config.to_dict(), "data_dir": str(data_dir), "clips": len(data), "loss": history,
           "outputs": [WEIGHTS_FILE, CONFIG_FILE, LOSS_PLOT, TRAIN_LOG, TRAIN_CHECKPOINT,
                       "checkpoint-*.safetensors"]}
    _atomic_write_text(out_dir / TRAIN_LOG, json.dumps(log, indent=1) + "\n")
    return TrainResult(out_dir=out_dir, steps=step, resumed_from=start, loss_history=history, wall_time_s=wall,
                       config=config, device=str(dev), extra=extra)
