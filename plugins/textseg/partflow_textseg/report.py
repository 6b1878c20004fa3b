"""``partflow seg-report``: text-seg's masks against the simulator's on held-out seeds.

Every task x camera x seed scene is reset and frame 0 rendered; the checkpoint segments it once per sentence of the
task: each training sentence ("seen") and each held-out paraphrase of ``sentences.toml`` ("heldout", never trained
on). Scores: the part mask's IoU with the ground-truth part (``Scene.part_ids``), the tracked-body mask's IoU with the
ground-truth body (``Scene.tracked_ids`` united with the part, as ``sim-mask`` returns it), and how many masks the
segmenter would refuse (``LowConfidenceMaskError``: too small or below ``min_confidence``). A refused mask still
counts with its IoU. Outputs: ``seg_report.json`` (every record + the summary), ``seg_report.md`` and ``grid.png``
(per task: the image, the predicted mask for a seen and for a held-out sentence, the true mask).
"""

from __future__ import annotations

import json
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from partflow.errors import ConfigError, DatasetError

REPORT_SEEDS = range(25, 30)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def _median(values: list[float]) -> float | None:
    return round(float(np.median(values)), 4) if values else None


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for split in ("seen", "heldout"):
        r = [x for x in rows if x["split"] == split]
        out[split] = {"masks": len(r), "median_iou": _median([x["iou"] for x in r]),
                      "mean_iou": round(float(np.mean([x["iou"] for x in r])), 4) if r else None,
                      "median_track_iou": _median([x["track_iou"] for x in r]),
                      "refused": sum(x["refused"] for x in r)}
    return out


def seg_report(checkpoint: Path, suite_name: str, seeds: Sequence[int], out_dir: Path, tasks: Collection[str] = (),
               cameras: Collection[str] = (), progress: bool = True) -> dict[str, Any]:
    """Score ``checkpoint`` on ``suite_name``'s ``seeds`` (held-out: 25-29 or above 29, never the training
    seeds the checkpoint names) and write the report into ``out_dir``; returns the summary."""
    from partflow.config import resolve_config
    from partflow.plugins import load_plugins
    from partflow_textseg.data import ground_truth
    from partflow_textseg.params import TextSegParams
    from partflow_textseg.segmenter import TextSegSegmenter
    from partflow_textseg.sentences import load_sentences

    seeds = [int(s) for s in seeds]
    segmenter = TextSegSegmenter(TextSegParams(checkpoint=str(checkpoint)))
    segmenter._load()
    trained = set(segmenter.document.get("training", {}).get("data", {}).get("seeds", []))
    overlap = sorted(set(seeds) & trained)
    if overlap:
        raise ConfigError(f"seeds {overlap} were used to train {checkpoint}; report on held-out seeds (e.g. 25-29)")
    sentences = load_sentences()
    plugins = load_plugins()
    resolved = resolve_config({"suite": {"name": suite_name}}, plugins.registry, [], source="partflow seg-report")
    suite = resolved.build(plugins.registry, "suite")
    todo = [t for t in suite.tasks if not tasks or t in tasks]
    unknown = sorted(set(tasks) - set(suite.tasks))
    if unknown:
        raise ConfigError(f"unknown tasks {unknown}; {suite_name} has {', '.join(suite.tasks)}")
    rows: list[dict[str, Any]] = []
    pictures: dict[str, dict[str, Any]] = {}
    min_conf, min_area = segmenter.params.min_confidence, segmenter.params.min_area_px
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo) * len(seeds), desc="seg-report", unit="scene", dynamic_ncols=True)
    try:
        for task in todo:
            entry = sentences.get((suite_name, task))
            if entry is None:
                raise DatasetError(f"no sentences for {suite_name}/{task} in the sentence file")
            scene = suite.make_scene(task)
            try:
                for seed in seeds:
                    scene.reset(seed)
                    for camera in scene.cameras:
                        if cameras and camera not in cameras:
                            continue
                        obs = scene.observe(camera)
                        part, track = ground_truth(scene, obs)
                        for split, group in (("seen", entry.train), ("heldout", entry.heldout)):
                            for sentence in group:
                                pred = segmenter.predict(obs.rgb, obs.depth, sentence)
                                refused = bool(pred.part.sum() < max(1, min_area) or pred.confidence < min_conf)
                                rows.append({"task": task, "camera": camera, "seed": seed, "split": split,
                                             "sentence": sentence, "iou": round(iou(pred.part, part), 4),
                                             "track_iou": round(iou(pred.track, track), 4),
                                             "confidence": round(pred.confidence, 4), "refused": refused,
                                             "true_px": int(part.sum()), "pred_px": int(pred.part.sum())})
                                pic = pictures.setdefault(task, {"rgb": obs.rgb, "truth": part, "camera": camera,
                                                                 "seed": seed})
                                if pic["seed"] == seed and pic["camera"] == camera and split not in pic:
                                    pic[split] = (sentence, pred.part, rows[-1]["iou"])
                    if bar is not None:
                        bar.update(1)
            finally:
                scene.close()
    finally:
        if bar is not None:
            bar.close()
        suite.close()
    summary = {"checkpoint": str(checkpoint), "suite": suite_name, "seeds": seeds, "overall": _summary(rows),
               "tasks": {t: _summary([r for r in rows if r["task"] == t]) for t in todo},
               "thresholds": {"threshold": segmenter.params.threshold, "min_confidence": min_conf,
                              "min_area_px": min_area},
               "encoder_loads": segmenter._encoder.loads if segmenter._encoder is not None else 0}
    from partflow.config import atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "seg_report.json", json.dumps({**summary, "records": rows}, indent=1) + "\n")
    atomic_write_text(out_dir / "seg_report.md", _markdown(summary))
    _grid(pictures, todo, out_dir / "grid.png")
    return summary


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _markdown(summary: dict[str, Any]) -> str:
    o = summary["overall"]
    lines = [f"# text-seg mask IoU: {summary['suite']}, seeds {summary['seeds'][0]}-{summary['seeds'][-1]}", "",
             f"Checkpoint `{summary['checkpoint']}`. Frame 0 of each task x camera x seed, segmented once per "
             "sentence: **seen** = the training sentences, **held-out** = paraphrases never used in training "
             "(plugins/textseg/partflow_textseg/sentences.toml). IoU of the part mask with the simulator's; track IoU "
             "of the tracked-body mask; refused = masks text-seg would refuse (LowConfidenceMaskError, "
             f"min_confidence {summary['thresholds']['min_confidence']}). Written by `partflow seg-report`.", "",
             "| task | seen median IoU | held-out median IoU | seen mean | held-out mean | track IoU (seen) "
             "| refused seen / held-out |", "|---|---|---|---|---|---|---|"]
    for task, s in summary["tasks"].items():
        lines.append(f"| {task} | {_fmt(s['seen']['median_iou'])} | {_fmt(s['heldout']['median_iou'])} | "
                     f"{_fmt(s['seen']['mean_iou'])} | {_fmt(s['heldout']['mean_iou'])} | "
                     f"{_fmt(s['seen']['median_track_iou'])} | {s['seen']['refused']}/{s['seen']['masks']} / "
                     f"{s['heldout']['refused']}/{s['heldout']['masks']} |")
    lines.append(f"| **all** | **{_fmt(o['seen']['median_iou'])}** | **{_fmt(o['heldout']['median_iou'])}** | "
                 f"{_fmt(o['seen']['mean_iou'])} | {_fmt(o['heldout']['mean_iou'])} | "
                 f"{_fmt(o['seen']['median_track_iou'])} | {o['seen']['refused']}/{o['seen']['masks']} / "
                 f"{o['heldout']['refused']}/{o['heldout']['masks']} |")
    return "\n".join(lines) + "\n\n![grid](grid.png)\n"


def _overlay(rgb: np.ndarray, mask: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    out = rgb.astype(np.float32).copy()
    out[mask] = 0.45 * out[mask] + 0.55 * np.asarray(colour, np.float32)
    return out.astype(np.uint8)


def _grid(pictures: dict[str, dict[str, Any]], tasks: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    tasks = [t for t in tasks if t in pictures]
    if not tasks:
        return
    fig, axes = plt.subplots(len(tasks), 4, figsize=(12, 2.5 * len(tasks)), dpi=70, squeeze=False)
    try:
        for row, task in zip(axes, tasks):
            pic = pictures[task]
            row[0].imshow(pic["rgb"])
            row[0].set_title(f"{task} / {pic['camera']} / seed {pic['seed']}", fontsize=8)
            for ax, split, colour in ((row[1], "seen", (255, 40, 40)), (row[2], "heldout", (255, 160, 0))):
                if split in pic:
                    sentence, mask, score = pic[split]
                    ax.imshow(_overlay(pic["rgb"], mask, colour))
                    ax.set_title(f"{split}: \"{sentence}\"\nIoU {score:.2f}", fontsize=8)
            row[3].imshow(_overlay(pic["rgb"], pic["truth"], (40, 220, 40)))
            row[3].set_title("true mask", fontsize=8)
            for ax in row:
                ax.axis("off")
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)
    from PIL import Image

    with Image.open(path) as im:   # a palette PNG: a tenth of the size, for a picture kept in the repository
        small = im.convert("RGB").quantize(colors=128)
    small.save(path, optimize=True)
