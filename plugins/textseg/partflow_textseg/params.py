"""Parameters of the text-seg segmenter."""

from __future__ import annotations

from dataclasses import dataclass

from partflow.params import check_fields, fraction, nonnegative


@dataclass
class TextSegParams:
    """A trained text-seg checkpoint and how its output becomes a mask."""

    checkpoint: str = "checkpoints/textseg"
    """A folder written by ``partflow train-seg`` (config.json, model.safetensors, embeddings.safetensors)."""
    threshold: float = fraction(0.5)
    """A pixel belongs to the part (and to the tracked body) where the net's probability is above this."""
    min_confidence: float = fraction(0.6)
    """Below this confidence (mean probability over the predicted part pixels) the mask is refused with a
    LowConfidenceMaskError, a planning outcome."""
    min_area_px: int = nonnegative(4, hi=10_000_000)
    """A predicted part smaller than this many pixels counts as no part (LowConfidenceMaskError)."""
    largest_component: bool = True
    """Keep only the largest connected region of the part mask (a stray blob elsewhere is not the part)."""
    far_side_m: float = nonnegative(0.02, hi=10.0)
    """Drop part pixels on the far side of a depth edge (more than this behind a neighbour in their 3x3 window) that
    also lie more than this behind the part's median depth: the background a low-resolution mask bleeds onto around
    a thin part's silhouette; 0 keeps them. The tracked-body mask is not cleaned."""
    use_track: bool = True
    """Return the net's tracked-body channel as the PartMask's track_mask (else the part alone is tracked)."""
    device: str = "cpu"

    def __post_init__(self) -> None:
        check_fields(self)
        if not isinstance(self.checkpoint, str) or not self.checkpoint:
            raise ValueError("checkpoint must name a text-seg checkpoint folder (partflow train-seg --out DIR)")
