"""The ``text-seg`` segmenter: RGB(D) + task sentence -> the part's mask of frame 0, its tracked body and a
confidence. It reads only the image, the depth and the sentence: never ``Observation.segmentation`` (the planner
hands non-oracle segmenters observations without it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partflow.errors import InputError, LowConfidenceMaskError
from partflow.interfaces import Segmenter
from partflow.types import Observation, PartMask
from partflow_textseg.params import TextSegParams


@dataclass
class Prediction:
    """One image's thresholded masks (``H x W`` bool) and the part's confidence and peak probability."""

    part: np.ndarray
    track: np.ndarray
    confidence: float
    peak: float


class TextSegSegmenter(Segmenter):
    """A small FiLM U-Net on a frozen MiniLM sentence embedding (``partflow train-seg``)."""

    oracle = False

    def __init__(self, params: TextSegParams | None = None) -> None:
        super().__init__(params or TextSegParams())
        self._net = None
        self._encoder = None
        self.document: dict = {}
        """The checkpoint's config.json (once loaded)."""
        self.last_confidence: float | None = None
        """The confidence of the last mask (also on refused ones)."""

    def _load(self):
        if self._net is None:
            import torch

            from partflow_textseg.checkpoint import load_model
            from partflow_textseg.encoder import SentenceEncoder

            net, self.document, embeddings = load_model(self.params.checkpoint)
            self._net = net.to(torch.device(self.params.device))
            self._encoder = SentenceEncoder(cache=embeddings)
        return self._net, self._encoder

    def probabilities(self, rgb: np.ndarray, depth: np.ndarray | None, task: str) -> np.ndarray:
        """(2, H, W) float32 probabilities (part, tracked body) at the image's own size."""
        import torch
        from torch.nn import functional as F

        from partflow_textseg.model import encode_image

        if not isinstance(task, str) or not task.strip():
            raise InputError(f"text-seg needs a non-empty task sentence, got {task!r}")
        net, encoder = self._load()
        x = torch.from_numpy(encode_image(rgb, depth, net.config))[None]
        e = torch.from_numpy(encoder.encode_one(task))[None]
        dev = next(net.parameters()).device
        with torch.inference_mode():
            logits = net(x.to(dev), e.to(dev))
            logits = F.interpolate(logits, size=rgb.shape[:2], mode="bilinear", align_corners=False)
            return torch.sigmoid(logits)[0].cpu().numpy()

    def predict(self, rgb: np.ndarray, depth: np.ndarray | None, task: str) -> Prediction:
        """The thresholded part (largest region, far-side pixels dropped) and tracked-body masks and the confidence,
        never refused."""
        from scipy import ndimage

        p: TextSegParams = self.params
        prob = self.probabilities(rgb, depth, task)
        region = prob[0] > p.threshold
        if p.largest_component and region.any():
            labels, n = ndimage.label(region)
            if n > 1:
                sizes = ndimage.sum_labels(region, labels, index=np.arange(1, n + 1))
                region = labels == (1 + int(np.argmax(sizes)))
        part = region
        if depth is not None and p.far_side_m > 0 and region.any():
            d = np.where(np.isfinite(depth) & (depth > 0), depth, 1e6).astype(np.float32)   # no depth: far
            # the far side of a silhouette that also lies behind the part itself (a recessed button's cap, at the
            # part's own depth, is kept)
            far = (d - ndimage.minimum_filter(d, size=3) > p.far_side_m) & (d > np.median(d[region]) + p.far_side_m)
            if (region & ~far).any():
                part = region & ~far
        confidence = float(prob[0][part].mean()) if part.any() else float(prob[0].max())
        track = (prob[1] > p.threshold) | region
        if region.any():
            labels, n = ndimage.label(track)
            if n > 1:   # the tracked body is the region holding the part
                keep = np.unique(labels[region])
                track = np.isin(labels, keep[keep > 0])
        return Prediction(part, track | part, confidence, float(prob[0].max()))

    def segment(self, observation: Observation, task: str) -> PartMask:
        p: TextSegParams = self.params
        pred = self.predict(observation.rgb, observation.depth, task)
        self.last_confidence = pred.confidence
        area = int(pred.part.sum())
        if area < max(1, p.min_area_px):
            raise LowConfidenceMaskError(
                f"text-seg found no part for {task!r} in camera '{observation.camera}' ({area} pixels above "
                f"{p.threshold}; best probability {pred.peak:.2f})", pred.confidence, p.min_confidence)
        if pred.confidence < p.min_confidence:
            raise LowConfidenceMaskError(
                f"text-seg is not confident of its mask for {task!r} in camera '{observation.camera}' (confidence "
                f"{pred.confidence:.2f} < min_confidence {p.min_confidence})", pred.confidence, p.min_confidence)
        return PartMask(mask=pred.part, source=f"text-seg (confidence {pred.confidence:.2f})",
                        track_mask=pred.track if p.use_track else None)
