"""Registers the text-seg segmenter (cheap to import: torch loads when the segmenter first runs)."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_textseg.params import TextSegParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("segmenter", "text-seg", "partflow_textseg.segmenter:TextSegSegmenter", params=TextSegParams,
                 description="the part's mask from RGB-D + the task sentence: a FiLM U-Net on a frozen MiniLM "
                             "sentence embedding, trained by partflow train-seg (no ground truth at plan time)")
