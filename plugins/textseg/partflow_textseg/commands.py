"""What ``partflow train-seg`` and ``partflow seg-report`` do once the core's CLI has parsed their arguments."""

from __future__ import annotations

import argparse
from pathlib import Path

from partflow.errors import ConfigError


def train_seg_command(args: argparse.Namespace) -> int:
    from partflow.evaluation import parse_seeds
    from partflow_textseg.data import check_training_seeds
    from partflow_textseg.model import SegConfig
    from partflow_textseg.train import gather_examples, train_seg

    seeds = parse_seeds(args.seeds) if args.seeds else []
    check_training_seeds(seeds)
    if not args.lr > 0:
        raise ConfigError(f"--lr must be positive, got {args.lr}")
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size must be WIDTHxHEIGHT, e.g. 160x120, got {args.size!r}") from None
    config = SegConfig(width=width, height=height, channels=[int(c) for c in args.channels.split(",")])
    out = Path(args.out)
    cache = Path(args.cache) if args.cache else out
    suites = _names(args.suite) or ["metaworld"]
    if args.clips_per_camera < 0 or not args.track_dice >= 0:
        raise ConfigError("--clips-per-camera and --track-dice must not be negative")
    try:
        frames = [int(t) for t in args.clip_frames.split(",") if t.strip()]
        weights = {k.strip(): float(v) for k, v in (w.split("=") for w in _names([args.suite_weights]))}
    except ValueError:
        raise ConfigError(f"--clip-frames must be integers (e.g. 4,8,12,16) and --suite-weights SUITE=WEIGHT pairs "
                          f"(e.g. metaworld=2,kitchen=1), got {args.clip_frames!r} / {args.suite_weights!r}") from None
    examples, meta = gather_examples(suites, seeds, [d for d in args.data if d], config, cache,
                                     progress=not args.no_progress, clips_per_camera=args.clips_per_camera,
                                     clip_frames=frames)
    log = train_seg(examples, out, steps=args.steps, batch_size=args.batch_size, lr=args.lr, config=config,
                    progress=not args.no_progress, data_summary=meta, track_dice=args.track_dice,
                    suite_weights=weights or None)
    per_suite = ", ".join(f"{s} {n['frame0']} frame-0 + {n['clip_frames']} clip" for s, n in meta["frames"].items())
    print(f"frames per suite: {per_suite}")
    print(f"trained text-seg for {log['steps']} steps on {log['examples']} frames ({log['with_track_mask']} with the "
          f"tracked body's mask) in {log['wall_time_s']:.1f} s; last loss {log['final_loss_mean50']:.4f}. Outputs: "
          f"{out}/model.safetensors, embeddings.safetensors, config.json, loss.png, train_log.json, checkpoint.json")
    return 0


def _names(values: list[str]) -> list[str]:
    """Comma-separated and repeated option values as one list (blanks dropped)."""
    return [v.strip() for value in values for v in value.split(",") if v.strip()]


def seg_report_command(args: argparse.Namespace) -> int:
    from partflow.evaluation import parse_seeds
    from partflow_textseg.report import seg_report

    split = args.tasks.split(",") if args.tasks else []
    cams = args.cameras.split(",") if args.cameras else []
    summary = seg_report(Path(args.checkpoint), args.suite, parse_seeds(args.seeds), Path(args.out),
                         tasks=[t for t in split if t], cameras=[c for c in cams if c], progress=not args.no_progress)
    o = summary["overall"]
    print(f"median mask IoU: seen sentences {o['seen']['median_iou']:.3f}, held-out paraphrases "
          f"{o['heldout']['median_iou']:.3f} (track mask {o['seen']['median_track_iou']:.3f}); outputs: "
          f"{args.out}/seg_report.json, seg_report.md, grid.png")
    return 0
