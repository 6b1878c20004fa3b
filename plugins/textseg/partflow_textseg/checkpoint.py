"""A trained text-seg model on disk: ``config.json`` (architecture, sentences, training log), ``model.safetensors``
(the EMA weights) and ``embeddings.safetensors`` (the sentence embeddings of the training sentences, so a segmenter
asked one of them plans without loading the encoder). Only JSON and safetensors are parsed, never a pickle; every
problem is a :class:`TextSegCheckpointError` naming the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from partflow_videomodel.checkpoint import atomic_replace as _replace

from partflow.errors import DatasetError

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
EMBEDDINGS_FILE = "embeddings.safetensors"
FORMAT = "partflow-textseg"


class TextSegCheckpointError(DatasetError):
    """A text-seg checkpoint folder is missing, truncated, corrupt or does not match the net."""


def save_model(folder: str | Path, net: Any, extra: dict[str, Any], embeddings: dict[str, np.ndarray]) -> Path:
    """Write the net's weights, its config (+ ``extra``) and the sentence embeddings into ``folder`` atomically."""
    import torch
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    tmp = folder / f".{WEIGHTS_FILE}.tmp"
    save_file(state, str(tmp), metadata={"format": FORMAT})
    _replace(tmp, folder / WEIGHTS_FILE)
    sentences = sorted(embeddings)
    tmp = folder / f".{EMBEDDINGS_FILE}.tmp"
    vectors = np.stack([embeddings[s] for s in sentences]).astype(np.float32) if sentences else np.zeros((0, 384),
                                                                                                          np.float32)
    save_file({"embeddings": torch.from_numpy(vectors)}, str(tmp), metadata={"format": FORMAT})
    _replace(tmp, folder / EMBEDDINGS_FILE)
    document = {"format": FORMAT, "model": net.config.to_dict(), "embedded_sentences": sentences, **extra}
    tmp = folder / f".{CONFIG_FILE}.tmp"
    tmp.write_text(json.dumps(document, indent=1) + "\n")
    _replace(tmp, folder / CONFIG_FILE)
    return folder


def load_model(folder: str | Path) -> tuple[Any, dict[str, Any], dict[str, np.ndarray]]:
    """(net in eval mode, config.json's document, sentence -> embedding) from ``folder``."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from partflow_textseg.model import SegConfig, TextSegNet

    folder = Path(folder)
    if not folder.is_dir():
        raise TextSegCheckpointError(f"{folder} is not a text-seg checkpoint: the folder does not exist (train one "
                                     "with partflow train-seg)")
    path = folder / CONFIG_FILE
    try:
        document = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise TextSegCheckpointError(f"{folder} is not a text-seg checkpoint: {CONFIG_FILE} is missing") from exc
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise TextSegCheckpointError(f"{path}: cannot read the config, it is truncated or corrupt ({exc})") from exc
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        found = document.get("format") if isinstance(document, dict) else None
        raise TextSegCheckpointError(f"{path}: not a text-seg config (format {found!r}, expected {FORMAT!r})")
    try:
        config = SegConfig.from_dict(document["model"])
    except (KeyError, TypeError, ValueError) as exc:
        raise TextSegCheckpointError(f"{path}: invalid model config ({exc})") from exc
    net = TextSegNet(config)
    try:
        state = load_file(str(folder / WEIGHTS_FILE))
        vectors = load_file(str(folder / EMBEDDINGS_FILE))["embeddings"].numpy()
    except (SafetensorError, OSError, ValueError, RuntimeError, KeyError) as exc:
        raise TextSegCheckpointError(f"{folder}: cannot read the weights or embeddings ({type(exc).__name__}: "
                                     f"{exc})") from exc
    expected = net.state_dict()
    bad = sorted(set(expected) ^ set(state)) + sorted(k for k in set(expected) & set(state)
                                                      if tuple(expected[k].shape) != tuple(state[k].shape))
    if bad:
        raise TextSegCheckpointError(f"{folder / WEIGHTS_FILE}: the weights do not match the model config (tensors "
                                     f"{', '.join(bad[:4])}{', ...' if len(bad) > 4 else ''})")
    net.load_state_dict(state)
    net.eval()
    sentences = document.get("embedded_sentences", [])
    if not isinstance(sentences, list) or len(sentences) != len(vectors) or (len(vectors) and vectors.shape[1] != 384):
        raise TextSegCheckpointError(f"{folder / EMBEDDINGS_FILE}: {len(vectors)} embeddings for "
                                     f"{len(sentences) if isinstance(sentences, list) else '?'} sentences")
    return net, document, dict(zip(sentences, vectors))
