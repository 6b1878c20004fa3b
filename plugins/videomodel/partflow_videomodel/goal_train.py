"""Training the goal model (:mod:`partflow_videomodel.goal`) on recorded clips: ``partflow train-goal``.

Every frame t before a clip's last is one example: the input is frame t, the target the last frame's part centroid
(its projection into the image and its world height). Batches are shifted by a random whole number of pixels (the
target moves with them) so that the detector learns goals at positions the few recordings never showed. Training
keeps EMA weights, writes a training checkpoint every ``checkpoint_every`` steps (``checkpoint.json`` naming a
``checkpoint-*.safetensors``, :mod:`partflow_videomodel.train_state`: no pickle, atomic) and resumes from it; an old
pickle ``checkpoint.pt`` in the folder is refused unopened. The outputs are ``model.safetensors`` + ``config.json``
(EMA weights), ``loss.png``, ``train_log.json`` and, with held-out seeds, ``holdout.json``: the median error of the
predicted final position per task against the retrieval baseline's (the nearest training demo of the task and camera,
moved onto the part by one translation).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from partflow.dataset import list_clips, read_clip
from partflow.errors import DatasetError
from partflow.geometry.camera import project
from partflow_videomodel.checkpoint import CheckpointError
from partflow_videomodel.goal import (
    GoalConfig,
    GoalModel,
    GoalNet,
    cell_to_pixel,
    encode_goal_input,
    goal_loss,
    pixel_to_cell,
    ray_plane_point,
    save_goal_model,
    soft_readout,
)
from partflow_videomodel.train import (
    _atomic_write_text,
    _plot_loss,
    optimizer_step,
    resolve_device,
)
from partflow_videomodel.train_state import (
    MANIFEST,
    load_state,
    optimizer_parts,
    prefixed,
    refuse_legacy,
    restore_training,
    save_state,
)

CHECKPOINT = MANIFEST
CHECKPOINT_FORMAT = "partflow-goal-train"
CHECKPOINT_VERSION = 2  # 1 was a torch.save pickle, no longer read


@dataclass
class GoalClip:
    """One recorded clip reduced to what the goal model needs."""

    path: str
    task: str
    sentence: str
    camera: str
    seed: int
    inputs: np.ndarray
    """(T, 5, h, w) float16: frames 0 .. T-1 encoded."""
    centroids: np.ndarray
    """(T + 1, 3) world part centroids of every frame (NaN where the mask holds no depth)."""
    target_px: np.ndarray
    """(2,) the last centroid's projection, in heatmap cells."""
    intrinsics: Any = None
    world_from_camera: np.ndarray | None = None


def load_goal_clips(data_dir: str | Path, config: GoalConfig, tasks: Collection[str] = (),
                    progress: bool = True) -> list[GoalClip]:
    """The clips under ``data_dir`` (of ``tasks``, all when empty) encoded for the goal model."""
    from partflow_registration.retrieval import clip_centroids  # the same centroids as goal-retrieval bends onto

    paths = list_clips(Path(data_dir))
    if not paths:
        raise DatasetError(f"{data_dir} holds no recorded clip (<task>/<camera>/seed_*.h5); record some with "
                           f"`partflow record --suite SUITE --out {data_dir}`")
    out = []
    bar = paths
    if progress:
        from tqdm import tqdm

        bar = tqdm(paths, desc="read clips", unit="clip", dynamic_ncols=True)
    for path in bar:
        clip = read_clip(path)
        if tasks and clip.task not in tasks:
            continue
        cents = clip_centroids(clip)   # a part hidden at the end is placed by the clip's recorded part motion
        if not np.all(np.isfinite(cents[-1])):
            raise DatasetError(f"{path}: the part shows no valid depth in the last frame and the clip records no part "
                               "motion, so its goal is unknown")
        px, _ = project(cents[-1:], clip.intrinsics, clip.world_from_camera)
        target = pixel_to_cell(px[0], config)
        inputs = np.stack([encode_goal_input(clip.rgb[t], clip.depth[t], clip.masks[t], config)
                           for t in range(clip.num_frames - 1)]).astype(np.float16)
        out.append(GoalClip(str(path), clip.task, clip.sentence, clip.camera, int(clip.seed), inputs, cents, target,
                            clip.intrinsics, np.asarray(clip.world_from_camera, dtype=np.float64)))
    if not out:
        raise DatasetError(f"{data_dir} holds no clip of the tasks {', '.join(sorted(tasks))}")
    return out


def task_sentences(clips: list[GoalClip]) -> tuple[dict[str, str], dict[str, list[str]]]:
    """Task name -> its first sentence (in clip order), and -> its other sentences (sorted; none: no entry). A task
    may be worded per seed (the tabletop's pour names a cup or a mug), and a generator is asked with the sentence."""
    first: dict[str, str] = {}
    others: dict[str, set[str]] = {}
    for c in clips:
        first.setdefault(c.task, c.sentence)
        if c.sentence != first[c.task]:
            others.setdefault(c.task, set()).add(c.sentence)
    return first, {task: sorted(v) for task, v in sorted(others.items())}


def _shift(x: torch.Tensor, target: torch.Tensor, max_shift: int, rng: np.random.Generator,
           cell: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """Each example moved by a random whole-pixel shift (edges replicated), its target (in cells of ``cell`` input
    pixels) with it."""
    b, _, h, w = x.shape
    if max_shift <= 0:
        return x, target
    padded = F.pad(x, (max_shift,) * 4, mode="replicate")
    shifts = rng.integers(-max_shift, max_shift + 1, size=(b, 2))
    out = torch.stack([padded[i, :, max_shift - dy: max_shift - dy + h, max_shift - dx: max_shift - dx + w]
                       for i, (dx, dy) in enumerate(shifts)])
    return out, target + torch.from_numpy(shifts).to(target) / cell


def _fingerprint(clips: list[GoalClip]) -> list[str]:
    return [c.path for c in clips]


def _resume(path: Path, document: dict[str, Any], tensors: dict[str, torch.Tensor], args: dict[str, Any],
            data: list[str], net: GoalNet, ema_net: GoalNet, opt: torch.optim.Optimizer,
            rng: np.random.Generator) -> tuple[int, list[float], float]:
    """Check that the checkpoint belongs to this run and load it; returns (step, loss history, elapsed seconds)."""
    hint = "use another --out folder, or delete its checkpoint.json and checkpoint-*.safetensors to start over"
    if document.get("format") != CHECKPOINT_FORMAT or document.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: not a goal-model training checkpoint of version {CHECKPOINT_VERSION} (format "
                              f"{document.get('format')!r}, version {document.get('version')!r}); {hint}")
    if document.get("args") != args or document.get("data") != data:
        what = "arguments" if document.get("args") != args else "data"
        raise CheckpointError(f"{path} belongs to another run (other {what}); {hint}")
    return restore_training(str(path), document, tensors, {"net": net, "ema": ema_net}, opt, rng, hint)


def train_goal(data_dir: str | Path, out_dir: str | Path, steps: int = 1500, batch_size: int = 16, lr: float = 1e-3,
               ema: float = 0.995, checkpoint_every: int = 100, max_shift: int = 24,
               holdout_seeds: Collection[int] = (), config: GoalConfig | None = None,
               device: str | None = None, progress: bool = True, init: str | Path | None = None) -> dict[str, Any]:
    """Train the goal model on the clips under ``data_dir`` (minus ``holdout_seeds``) into ``out_dir``; resumes from
    ``out_dir/checkpoint.json`` when it holds a run of the same data and arguments (a checkpoint of another run is a
    :class:`CheckpointError`). With ``init`` (a goal-model folder), a fresh run starts from that model's matching
    weights (:mod:`partflow_videomodel.goal_init`; its architecture and encoding unless ``config`` is given); a
    checkpoint to resume takes precedence. Returns the training log."""
    from partflow_videomodel.goal_init import init_config, initialise_from, recentre_height

    fallback = init_config(init) if init is not None and config is None else GoalConfig()
    config = dataclasses.replace(config) if config is not None else fallback  # the caller's stays as it was
    out_dir = Path(out_dir)
    refuse_legacy(out_dir)                    # before the data is read: an old pickle is never opened, and said so fast
    out_dir.mkdir(parents=True, exist_ok=True)
    t_data = time.perf_counter()
    every = load_goal_clips(data_dir, config, progress=progress)
    held = set(int(s) for s in holdout_seeds)
    clips = [c for c in every if c.seed not in held]
    test = [c for c in every if c.seed in held]
    if not clips:
        raise DatasetError(f"no training clip is left in {data_dir} once the seeds {sorted(held)} are held out")
    data_time = time.perf_counter() - t_data
    config.task_names = sorted({c.task for c in clips})
    config.sentences, config.other_sentences = task_sentences(clips)
    dev = resolve_device(device)

    x_all = torch.from_numpy(np.concatenate([c.inputs for c in clips]))
    t_all = torch.tensor(np.concatenate([[config.task_names.index(c.task)] * len(c.inputs) for c in clips]))
    px_all = torch.tensor(np.concatenate([np.repeat(c.target_px[None], len(c.inputs), 0) for c in clips]),
                          dtype=torch.float32)
    h_all = torch.tensor(np.concatenate([[c.centroids[-1, 2]] * len(c.inputs) for c in clips]), dtype=torch.float32)

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        net = GoalNet(config)
    loaded = load_state(out_dir)
    init_info: dict[str, Any] | None = None
    if loaded is not None:
        init_info = loaded[0].get("init")   # resume wins over --init: the run goes on from where it stopped
    elif init is not None:
        init_info = initialise_from(init, net)
        init_info["height_shift_m"] = round(recentre_height(net, x_all, t_all, h_all), 4)
    net.to(dev).train()
    ema_net = copy.deepcopy(net).eval()
    for p in ema_net.parameters():
        p.requires_grad_(False)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    rng = np.random.default_rng(config.seed)
    args = {"batch_size": batch_size, "lr": lr, "ema": ema, "max_shift": max_shift, "holdout_seeds": sorted(held),
            "config": config.to_dict()}
    args = json.loads(json.dumps(args))                    # as the checkpoint's JSON gives them back, to compare
    ckpt = out_dir / CHECKPOINT
    start, history, elapsed_before = 0, [], 0.0
    if loaded is not None:
        start, history, elapsed_before = _resume(ckpt, *loaded, args, _fingerprint(clips), net, ema_net, opt, rng)

    def save(step: int, elapsed: float) -> None:
        opt_tensors, opt_json = optimizer_parts(opt.state_dict())
        save_state(out_dir, {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "step": step, "args": args,
                             "data": _fingerprint(clips), "optimizer": opt_json, "rng": rng.bit_generator.state,
                             "history": history, "elapsed_s": elapsed, "init": init_info},
                   {**prefixed("net", net.state_dict()), **prefixed("ema", ema_net.state_dict()), **opt_tensors})

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, initial=min(start, steps), desc="train goal", unit="step", dynamic_ncols=True)
    t0 = time.perf_counter()
    step = start
    try:
        while step < steps:
            idx = torch.from_numpy(rng.integers(0, len(x_all), size=batch_size))
            x, target = _shift(x_all[idx].float(), px_all[idx], max_shift, rng, config.stem_stride)
            loss = goal_loss(net(x.to(dev), t_all[idx].to(dev)), target.to(dev), h_all[idx].to(dev), config)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"the goal-model loss became {loss.item()} at step {step + 1}; lower lr")
            history.append(optimizer_step(opt, loss, net, ema_net, ema, step))
            step += 1
            if step % checkpoint_every == 0 or step == steps:
                save(step, elapsed_before + time.perf_counter() - t0)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{history[-1]:.3f}", refresh=False)
    finally:
        if bar is not None:
            bar.close()
    wall = elapsed_before + time.perf_counter() - t0
    log: dict[str, Any] = {"data_dir": str(data_dir), "clips": len(clips), "examples": int(len(x_all)),
                           "tasks": config.task_names, "steps": step, **{k: v for k, v in args.items() if k != "config"},
                           "device": str(dev), "weights": "EMA", "wall_time_s": round(wall, 1),
                           "data_time_s": round(data_time, 1),
                           "parameters": sum(p.numel() for p in net.parameters()),
                           "final_loss_mean50": float(np.mean(history[-50:])) if history else None,
                           "initialised_from": init_info}
    save_goal_model(out_dir, ema_net.cpu(), config,
                    {"training": log, "data": {"data_dir": str(data_dir), "clips": len(clips),
                                               "seeds": sorted({c.seed for c in clips})}})
    _plot_loss(history, out_dir / "loss.png", f"goal model: {len(clips)} clips, {step} steps, batch {batch_size}")
    if test:
        report = evaluate_goal(GoalModel(ema_net.cpu(), config), test, clips)
        _atomic_write_text(out_dir / "holdout.json", json.dumps(report, indent=1) + "\n")
        log["holdout"] = report["all"]
    _atomic_write_text(out_dir / "train_log.json", json.dumps({**log, "loss": history}, indent=1) + "\n")
    return log


def evaluate_goal(model: GoalModel, test: list[GoalClip], reference: list[GoalClip],
                  frames: Collection[int] = (0, 4, 8, 12)) -> dict[str, Any]:
    """Median 3D error (cm) of the final part position predicted from frames ``frames`` of the ``test`` clips: the
    goal model's, and retrieval's (the ``reference`` clip of the task and camera whose frame-0 centroid is nearest,
    its final centroid moved by the offset between the two)."""
    rows: dict[str, dict[str, list[float]]] = {}
    for c in test:
        demos = [r for r in reference if r.task == c.task and r.camera == c.camera]
        for t in frames:
            if t >= len(c.inputs) or not np.all(np.isfinite(c.centroids[t])):
                continue
            truth = c.centroids[-1]
            x = torch.from_numpy(c.inputs[t].astype(np.float32))[None]
            with torch.inference_mode():
                px, height, _ = soft_readout(model.net(x, torch.tensor([model.task_index(c.task)])))
            pixel = cell_to_pixel(px[0].numpy(), model.config)
            row = rows.setdefault(c.task, {"goal": [], "retrieval": [], "unplaced": []})
            if demos:
                dist = [np.linalg.norm(r.centroids[0] - c.centroids[t]) for r in demos]
                r = demos[int(np.nanargmin(dist))]
                row["retrieval"].append(float(np.linalg.norm(r.centroids[-1] + c.centroids[t] - r.centroids[0] - truth))
                                        * 100)
            try:
                pred = ray_plane_point(pixel, float(height[0]), c.intrinsics, c.world_from_camera)
            except ValueError:       # a height plane behind the camera: no 3D goal, counted, not in the medians
                row["unplaced"].append(1.0)
                continue
            row["goal"].append(float(np.linalg.norm(pred - truth)) * 100)
    report: dict[str, Any] = {"frames": list(frames), "clips": len(test), "unit": "cm", "tasks": {}}
    for task, row in sorted(rows.items()):
        report["tasks"][task] = {k: round(float(np.median(row[k])), 2) if row[k] else None
                                 for k in ("goal", "retrieval")}
        if row["unplaced"]:
            report["tasks"][task]["unplaced"] = len(row["unplaced"])
    every = {k: [v for row in rows.values() for v in row[k]] for k in ("goal", "retrieval", "unplaced")}
    report["all"] = {k: round(float(np.median(every[k])), 2) if every[k] else None for k in ("goal", "retrieval")}
    if every["unplaced"]:
        report["all"]["unplaced"] = len(every["unplaced"])
    return report
