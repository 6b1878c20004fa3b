"""``partflow train-seg``: train the text-seg net on labelled frames (:mod:`partflow_textseg.data`).

Each step draws examples (each suite its share of the draws, :func:`suite_shares`: by default in proportion to the
square root of its frame count, so a small suite is not drowned by a big one), a random *training* sentence of each
example's task (``sentences.toml``; held-out paraphrases are never embedded here), shifts each frame by a few pixels
and jitters its colours, and minimises a soft-target BCE on both channels plus a soft Dice (soft IoU) loss on each
(the track channel's terms only where the example knows the tracked body; its Dice weighted ``track_dice``, so a thin
or small tracked body, the assembly's ring, is not left out for the sake of the background). EMA weights, a
training checkpoint every ``checkpoint_every`` steps (``checkpoint.json`` + ``checkpoint-*.safetensors`` through
partflow-videomodel's :mod:`~partflow_videomodel.train_state`: atomic, no pickle) and resume come from the same
helpers ``partflow train`` and ``partflow train-goal`` use. The labelled frames are cached per source (each suite's
frame-0 scenes, each clip folder) in ``examples-cache-<key>.npz`` + ``.json`` beside the run (numbers and JSON; read
with ``allow_pickle=False``), so a resumed run, or one adding a suite, does not render them again.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from partflow_videomodel.checkpoint import CheckpointError
from partflow_videomodel.train import _atomic_write_text, _plot_loss, optimizer_step
from partflow_videomodel.train_state import (
    MANIFEST,
    load_state,
    optimizer_parts,
    prefixed,
    restore_training,
    save_state,
)
from torch.nn import functional as F

from partflow.errors import DatasetError
from partflow_textseg.checkpoint import save_model
from partflow_textseg.data import Examples
from partflow_textseg.encoder import SentenceEncoder
from partflow_textseg.model import SegConfig, TextSegNet, normalise_input
from partflow_textseg.sentences import TaskSentences, load_sentences

CHECKPOINT_FORMAT = "partflow-textseg-train"
CHECKPOINT_VERSION = 1
CACHE = "examples-cache"


def save_examples(out_dir: Path, ex: Examples, meta: dict[str, Any], name: str = CACHE) -> None:
    """Write ``ex`` as ``name.npz`` (arrays) + ``name.json`` (``meta``, suites, tasks, sources), each atomically."""
    tmp = out_dir / f".{name}.npz.tmp"
    with open(tmp, "wb") as fh:
        np.savez(fh, rgb=ex.rgb, depth=ex.depth, part=ex.part, track=ex.track, has_track=ex.has_track)
    tmp.replace(out_dir / f"{name}.npz")
    _atomic_write_text(out_dir / f"{name}.json", json.dumps({**meta, "suites": ex.suites, "tasks": ex.tasks,
                                                             "sources": ex.sources}) + "\n")


def load_examples(out_dir: Path, meta: dict[str, Any], name: str = CACHE) -> Examples | None:
    """The cached examples ``name`` when they were made with the same ``meta`` (else ``None``)."""
    try:
        doc = json.loads((out_dir / f"{name}.json").read_text())
        if {k: doc.get(k) for k in meta} != meta:
            return None
        with np.load(out_dir / f"{name}.npz", allow_pickle=False) as z:
            arrays = [z[k] for k in ("rgb", "depth", "part", "track", "has_track")]
    except (OSError, ValueError, KeyError):
        return None
    ex = Examples(*arrays, doc["suites"], doc["tasks"], doc["sources"])
    return ex if len(ex) == len(ex.rgb) else None


def _fingerprint(ex: Examples) -> str:
    return hashlib.sha256("\n".join(ex.sources).encode()).hexdigest()


def soft_dice(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image soft Dice loss ``1 - (2 |p t| + 1) / (|p| + |t| + 1)`` of ``(N, H, W)`` logits against soft targets
    in [0, 1]: the IoU-like term, which weighs a small mask as much as a big one."""
    p = torch.sigmoid(logits)
    inter = (p * target).sum(dim=(1, 2))
    return 1 - (2 * inter + 1) / (p.sum(dim=(1, 2)) + target.sum(dim=(1, 2)) + 1)


def seg_loss(logits: torch.Tensor, part: torch.Tensor, track: torch.Tensor, has_track: torch.Tensor,
             track_dice: float = 1.0) -> torch.Tensor:
    """Soft BCE + soft Dice on the part channel, and on the track channel, where the tracked body is known, soft BCE
    (weight 0.5) + ``track_dice`` x soft Dice."""
    bce_part = F.binary_cross_entropy_with_logits(logits[:, 0], part)
    per = F.binary_cross_entropy_with_logits(logits[:, 1], track, reduction="none").mean(dim=(1, 2))
    w = has_track.float()
    per = 0.5 * per + (track_dice * soft_dice(logits[:, 1], track) if track_dice else 0.0)
    return bce_part + soft_dice(logits[:, 0], part).mean() + (per * w).sum() / w.sum().clamp(min=1.0)


def suite_shares(suites: Sequence[str], weights: dict[str, float] | None = None) -> dict[str, float]:
    """Each suite's share of the training draws (summing to 1): ``weights`` (every suite of ``suites`` named, > 0)
    normalised, or by default in proportion to the square root of the suite's frame count."""
    counts = {s: suites.count(s) for s in sorted(set(suites))}
    if weights:
        missing = sorted(set(counts) - set(weights))
        if missing or any(not weights[s] > 0 for s in counts):
            raise DatasetError(f"suite weights {weights} must give every suite of the data ({', '.join(counts)}) a "
                               "positive weight")
        raw = {s: float(weights[s]) for s in counts}
    else:
        raw = {s: float(np.sqrt(n)) for s, n in counts.items()}
    total = sum(raw.values())
    return {s: round(v / total, 6) for s, v in raw.items()}


def draw_probabilities(suites: Sequence[str], shares: dict[str, float]) -> np.ndarray:
    """Per example, the probability of drawing it: its suite's share split evenly over the suite's examples."""
    counts = {s: suites.count(s) for s in set(suites)}
    p = np.asarray([shares[s] / counts[s] for s in suites], np.float64)
    return p / p.sum()


def _augment(x: np.ndarray, masks: np.ndarray, rng: np.random.Generator, max_shift: int) -> tuple[np.ndarray, ...]:
    """A random whole-pixel shift (edges replicated) of image and masks together, and a colour jitter."""
    if max_shift > 0:
        dx, dy = rng.integers(-max_shift, max_shift + 1, size=2)
        pad = ((0, 0), (max_shift, max_shift), (max_shift, max_shift))
        h, w = x.shape[1:]
        xs, ms = np.pad(x, pad, mode="edge"), np.pad(masks, pad, mode="edge")
        sl = (slice(None), slice(max_shift - dy, max_shift - dy + h), slice(max_shift - dx, max_shift - dx + w))
        x, masks = xs[sl], ms[sl]
    x = x.copy()
    gain = rng.uniform(0.8, 1.2, size=(3, 1, 1)) * rng.uniform(0.85, 1.15)
    x[:3] = np.clip((x[:3] + 0.5) * gain + rng.uniform(-0.06, 0.06), 0, 1) - 0.5
    return x, masks


def lr_factor(step: int, steps: int, warmup: int = 100) -> float:
    """Linear warm-up over ``warmup`` steps, then a cosine from 1 down to 0.1 at ``steps``."""
    return min(1.0, (step + 1) / warmup) * (0.1 + 0.45 * (1 + np.cos(np.pi * min(step, steps) / steps)))


def _training_sentences(examples: Examples, sentences: dict[tuple[str, str], TaskSentences] | None,
                        encoder: SentenceEncoder | None,
                        ) -> tuple[list[tuple[str, str]], dict[tuple[str, str], list[str]], dict[str, np.ndarray]]:
    """The examples' (suite, task) keys, each key's training sentences, and every training sentence's embedding; a
    task without sentences is a named DatasetError."""
    sentences = sentences if sentences is not None else load_sentences()
    keys = sorted({(s, t) for s, t in zip(examples.suites, examples.tasks)})
    missing = [f"{s}/{t}" for s, t in keys if (s, t) not in sentences]
    if missing:
        raise DatasetError(f"no sentences for {', '.join(missing)} in the sentence file; add them to "
                           "plugins/textseg/partflow_textseg/sentences.toml")
    train_sentences = {k: list(sentences[k].train) for k in keys}
    encoder = encoder or SentenceEncoder()
    all_train = sorted({s for v in train_sentences.values() for s in v})
    return keys, train_sentences, dict(zip(all_train, encoder.encode(all_train)))


def _resume(out_dir: Path, args: dict[str, Any], data_id: str, net: torch.nn.Module, ema_net: torch.nn.Module,
            opt: torch.optim.Optimizer, rng: np.random.Generator) -> tuple[int, list[float], float]:
    """Load ``out_dir``'s checkpoint into the nets, optimiser and ``rng`` when it is of this run (same ``args`` and
    data); returns the step, the loss history and the seconds trained so far (0, [], 0.0 without a checkpoint)."""
    loaded = load_state(out_dir)
    if loaded is None:
        return 0, [], 0.0
    ckpt = out_dir / MANIFEST
    document, tensors = loaded
    hint = "use another --out folder, or delete its checkpoint.json and checkpoint-*.safetensors to start over"
    if document.get("format") != CHECKPOINT_FORMAT or document.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{ckpt}: not a text-seg training checkpoint; {hint}")
    if document.get("args") != args or document.get("data") != data_id:
        raise CheckpointError(f"{ckpt} belongs to another run (other arguments or data); {hint}")
    return restore_training(str(ckpt), document, tensors, {"net": net, "ema": ema_net}, opt, rng, hint)


def _batch(examples: Examples, idx: np.ndarray, sentence_rows: list[np.ndarray], rng: np.random.Generator,
           max_shift: int, embed_noise: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Inputs, (part, track) masks and noisy unit sentence embeddings of examples ``idx``, augmented; each example's
    sentence is drawn from its ``sentence_rows`` (its task's training-sentence embeddings)."""
    xs, ms, es = [], [], []
    for i, rows in zip(idx, sentence_rows):
        x = normalise_input(examples.rgb[i], examples.depth[i].astype(np.float32))
        masks = np.stack([examples.part[i], examples.track[i]]).astype(np.float32) / 255.0
        x, masks = _augment(x, masks, rng, max_shift)
        xs.append(x)
        ms.append(masks)
        e = rows[rng.integers(len(rows))] + rng.normal(0, embed_noise, size=rows.shape[1])
        es.append(e / np.linalg.norm(e))
    return (torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ms)),
            torch.from_numpy(np.stack(es).astype(np.float32)))


def train_seg(examples: Examples, out_dir: str | Path, steps: int = 2000, batch_size: int = 8, lr: float = 2e-3,
              ema: float = 0.995, checkpoint_every: int = 100, max_shift: int = 6, embed_noise: float = 0.05,
              config: SegConfig | None = None, sentences: dict[tuple[str, str], TaskSentences] | None = None,
              seed: int = 0, progress: bool = True, data_summary: dict[str, Any] | None = None,
              encoder: SentenceEncoder | None = None, track_dice: float = 1.0,
              suite_weights: dict[str, float] | None = None) -> dict[str, Any]:
    """Train on ``examples`` into ``out_dir`` (resuming its checkpoint when it is of the same run); returns the log.
    ``encoder`` embeds the training sentences (default: the MiniLM encoder, loaded once here); ``track_dice`` weighs
    the track channel's Dice term; ``suite_weights`` set the suites' shares of the draws (:func:`suite_shares`)."""
    config = config or SegConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys, train_sentences, vectors = _training_sentences(examples, sentences, encoder)
    table = {k: np.stack([vectors[s] for s in v]) for k, v in train_sentences.items()}
    ex_key = [(s, t) for s, t in zip(examples.suites, examples.tasks)]
    shares = suite_shares(examples.suites, suite_weights)
    draw = draw_probabilities(examples.suites, shares)

    torch.manual_seed(seed)
    net = TextSegNet(config).train()
    ema_net = copy.deepcopy(net).eval()
    for p in ema_net.parameters():
        p.requires_grad_(False)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    rng = np.random.default_rng(seed)
    args = json.loads(json.dumps({"steps": steps, "batch_size": batch_size, "lr": lr, "ema": ema,
                                  "max_shift": max_shift, "embed_noise": embed_noise, "seed": seed,
                                  "track_dice": track_dice, "suite_shares": shares,
                                  "config": config.to_dict(), "sentences": {f"{s}/{t}": v for (s, t), v in
                                                                           train_sentences.items()}}))
    data_id = _fingerprint(examples)
    start, history, elapsed_before = _resume(out_dir, args, data_id, net, ema_net, opt, rng)

    def save(step: int, elapsed: float) -> None:
        opt_tensors, opt_json = optimizer_parts(opt.state_dict())
        save_state(out_dir, {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "step": step, "args": args,
                             "data": data_id, "optimizer": opt_json, "rng": rng.bit_generator.state,
                             "history": history, "elapsed_s": elapsed},
                   {**prefixed("net", net.state_dict()), **prefixed("ema", ema_net.state_dict()), **opt_tensors})

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, initial=min(start, steps), desc="train text-seg", unit="step", dynamic_ncols=True)
    t0 = time.perf_counter()
    step = start
    try:
        while step < steps:
            idx = rng.choice(len(examples), size=batch_size, p=draw)
            x, m, e = _batch(examples, idx, [table[ex_key[i]] for i in idx], rng, max_shift, embed_noise)
            loss = seg_loss(net(x, e), m[:, 0], m[:, 1], torch.from_numpy(examples.has_track[idx]), track_dice)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"the text-seg loss became {loss.item()} at step {step + 1}; lower --lr")
            for group in opt.param_groups:
                group["lr"] = lr * lr_factor(step, steps)
            history.append(optimizer_step(opt, loss, net, ema_net, ema, step))
            step += 1
            if step % checkpoint_every == 0 or step == steps:
                save(step, elapsed_before + time.perf_counter() - t0)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{np.mean(history[-20:]):.3f}", refresh=False)
    finally:
        if bar is not None:
            bar.close()
    wall = elapsed_before + time.perf_counter() - t0
    log = {"examples": len(examples), "with_track_mask": int(examples.has_track.sum()),
           "examples_per_suite": {s: examples.suites.count(s) for s in shares},
           "tasks": [f"{s}/{t}" for s, t in keys], "steps": step,
           **{k: v for k, v in args.items() if k not in ("config", "sentences")},
           "weights": "EMA", "wall_time_s": round(wall, 1), "parameters": sum(p.numel() for p in net.parameters()),
           "final_loss_mean50": float(np.mean(history[-50:])) if history else None, "data": data_summary or {}}
    extra = {"sentences": {f"{s}/{t}": v for (s, t), v in train_sentences.items()}, "training": log}
    save_model(out_dir, ema_net, extra, vectors)
    _plot_loss(history, out_dir / "loss.png", f"text-seg: {len(examples)} frames, {step} steps, batch {batch_size}")
    _atomic_write_text(out_dir / "train_log.json", json.dumps({**log, "loss": history}, indent=1) + "\n")
    return log


def cached_examples(cache_dir: Path, meta: dict[str, Any], make: Callable[[], Examples]) -> Examples:
    """``make()``'s examples, kept in ``cache_dir`` under a name derived from ``meta`` (reused when ``meta`` is
    the same; written atomically)."""
    key = hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()[:12]
    name = f"{CACHE}-{key}"
    found = load_examples(cache_dir, meta, name)
    if found is not None:
        return found
    ex = make()
    cache_dir.mkdir(parents=True, exist_ok=True)
    save_examples(cache_dir, ex, meta, name)
    return ex


def suite_frames(suite_name: str, seeds: Sequence[int], config: SegConfig, progress: bool = True) -> Examples:
    """Frame 0 of ``suite_name``'s tasks x cameras x ``seeds`` (part + tracked body), from a freshly built suite."""
    from partflow.config import resolve_config
    from partflow.plugins import load_plugins
    from partflow_textseg.data import suite_examples

    plugins = load_plugins()
    resolved = resolve_config({"suite": {"name": suite_name}}, plugins.registry, [], source="partflow train-seg")
    suite = resolved.build(plugins.registry, "suite")
    try:
        return suite_examples(suite, suite_name, sorted(seeds), config.height, config.width, progress=progress)
    finally:
        suite.close()


def gather_examples(suite_names: Sequence[str] | str, seeds: Collection[int], data_dirs: Collection[str | Path],
                    config: SegConfig, cache_dir: Path, progress: bool = True, clips_per_camera: int = 0,
                    clip_frames: Sequence[int] = (4, 8, 12, 16)) -> tuple[Examples, dict[str, Any]]:
    """Labelled frames of each suite of ``suite_names`` on ``seeds`` (frame 0, part + tracked body) and of the clips
    under ``data_dirs`` (frames ``clip_frames``, part only; at most ``clips_per_camera`` clips per task x camera when
    > 0), each source from ``cache_dir``'s cache when it was made from the same request, repeated frames dropped.
    Returns the examples and a summary (suites, seeds, folders, frames per suite)."""
    from partflow_textseg.data import check_training_seeds, clip_examples, dedupe

    names = [suite_names] if isinstance(suite_names, str) else list(suite_names)
    check_training_seeds(seeds)
    seeds = sorted(int(s) for s in seeds)
    size = [config.width, config.height]
    frames = [int(t) for t in clip_frames]
    parts = []
    if seeds:
        for name in names:
            meta = {"source": "suite", "suite": name, "seeds": seeds, "size": size}
            parts.append(cached_examples(cache_dir, meta, lambda n=name: dedupe(suite_frames(n, seeds, config, progress))))
    for d in data_dirs:
        meta = {"source": "clips", "data": str(d), "per_camera": clips_per_camera, "frames": frames, "size": size}
        parts.append(cached_examples(cache_dir, meta, lambda d=d: dedupe(clip_examples(
            d, config.height, config.width, frames=frames, progress=progress, per_camera=clips_per_camera))))
    ex = dedupe(Examples.concat(parts))
    per_suite = {s: {"frame0": int(sum(h for x, h in zip(ex.suites, ex.has_track) if x == s)),
                     "clip_frames": int(sum(not h for x, h in zip(ex.suites, ex.has_track) if x == s))}
                 for s in sorted(set(ex.suites))}
    summary = {"suites": names, "seeds": seeds, "data": [str(d) for d in data_dirs],
               "clips_per_camera": clips_per_camera, "clip_frames": frames, "size": size, "frames": per_suite}
    return ex, summary
