"""A trained model on disk: a folder with ``config.json`` and ``model.safetensors`` (weights).

``config.json`` is either a bare :class:`ModelConfig` (what :func:`save_checkpoint` writes without ``extra``) or, as
training writes it, an object ``{"model": <ModelConfig>, ...}`` whose other keys (crop sides per task x camera, task
sentences, a summary of the training data and of the run) are returned by :func:`load_trained`.

Every problem with a checkpoint folder -- a missing file, unreadable JSON, an invalid config, a truncated or corrupt
weights file, missing, unexpected or wrongly shaped tensors -- is a :class:`CheckpointError` whose message names the
file and what is wrong. (A missing folder or file is also a ``FileNotFoundError``.) Only JSON and safetensors are
parsed: no file here is ever unpickled, and nothing else in the folder (a ``*.pt`` beside the weights) is read.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from partflow.errors import DatasetError
from partflow_videomodel.config import ModelConfig

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
WEIGHTS_FORMAT = "partflow-videomodel"


class CheckpointError(DatasetError):
    """A video-model checkpoint (or training checkpoint) is missing, truncated, corrupt or does not match its reader."""


class MissingCheckpointError(CheckpointError, FileNotFoundError):
    """A checkpoint folder or one of its files does not exist."""


def atomic_replace(tmp: Path, path: Path) -> None:
    """Flush ``tmp`` to disk and rename it onto ``path`` (a crash leaves the old file or the new one, never half)."""
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_checkpoint(folder: str | Path, model: Any, config: ModelConfig, extra: dict[str, Any] | None = None) -> Path:
    """Write ``config`` and ``model``'s weights into ``folder`` (created if needed); returns the folder.

    With ``extra``, ``config.json`` is ``{"model": config, **extra}``. Both files are written through temporary siblings
    and renamed into place (weights first), so a crash never leaves half a file.
    """
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if extra is not None and "model" in extra:
        raise ValueError("extra must not hold a 'model' key (that is the model config)")
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    weights_tmp = folder / f".{WEIGHTS_FILE}.tmp"
    save_file(state, str(weights_tmp), metadata={"format": WEIGHTS_FORMAT, "objective": config.objective})
    atomic_replace(weights_tmp, folder / WEIGHTS_FILE)
    document: dict[str, Any] = config.to_dict() if extra is None else {"model": config.to_dict(), **extra}
    config_tmp = folder / f".{CONFIG_FILE}.tmp"
    config_tmp.write_text(json.dumps(document, indent=2) + "\n")
    atomic_replace(config_tmp, folder / CONFIG_FILE)
    return folder


def read_config(folder: str | Path) -> tuple[ModelConfig, dict[str, Any]]:
    """The :class:`ModelConfig` in ``folder/config.json`` and the file's other keys (empty for a bare config)."""
    folder = Path(folder)
    path = folder / CONFIG_FILE
    if not folder.is_dir():
        raise MissingCheckpointError(f"{folder} is not a video-model checkpoint: the folder does not exist")
    if not path.is_file():
        raise MissingCheckpointError(f"{folder} is not a video-model checkpoint: {CONFIG_FILE} is missing")
    try:
        document = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: cannot read the model config, it is truncated or corrupt ({exc})") from exc
    if not isinstance(document, dict):
        raise CheckpointError(f"{path}: the model config must be a JSON object, got {type(document).__name__}")
    if "model" in document:
        model_dict, extra = document["model"], {k: v for k, v in document.items() if k != "model"}
    else:
        model_dict, extra = document, {}
    try:
        config = ModelConfig.from_dict(model_dict)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid model config: {exc}") from exc
    return config, extra


def check_state_dict(where: str, expected: dict[str, Any], found: dict[str, Any]) -> None:
    """Raise :class:`CheckpointError` naming ``where`` unless ``found`` has exactly ``expected``'s tensor names and shapes."""
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    problems = []
    if missing:
        problems.append(f"missing tensors {', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}")
    if unexpected:
        problems.append(f"unexpected tensors {', '.join(unexpected[:5])}{', ...' if len(unexpected) > 5 else ''}")
    shapes = [f"{k} is {tuple(found[k].shape)}, the config makes {tuple(expected[k].shape)}"
              for k in sorted(set(expected) & set(found)) if tuple(found[k].shape) != tuple(expected[k].shape)]
    if shapes:
        problems.append("wrong shapes: " + "; ".join(shapes[:3]) + ("; ..." if len(shapes) > 3 else ""))
    if problems:
        raise CheckpointError(f"{where}: the weights do not match the model config ({'; '.join(problems)}); was the "
                              f"folder's config.json or model.safetensors replaced by another model's?")


def load_trained(folder: str | Path, device: Any = "cpu") -> tuple[Any, ModelConfig, dict[str, Any]]:
    """The model (eval mode, on ``device``), its config and the other keys of ``config.json`` (see the module)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from partflow_videomodel.unet import UNet

    folder = Path(folder)
    config, extra = read_config(folder)
    weights = folder / WEIGHTS_FILE
    if not weights.is_file():
        raise MissingCheckpointError(f"{folder} is not a video-model checkpoint: {WEIGHTS_FILE} is missing"
                                     + (" (training has not finished? a training checkpoint is there)"
                                        if (folder / "checkpoint.json").is_file() else ""))
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{weights}: cannot read the weights, the file is truncated or corrupt "
                              f"({type(exc).__name__}: {exc})") from exc
    model = UNet.from_config(config)
    check_state_dict(str(weights), model.state_dict(), state)
    model.load_state_dict(state, strict=True)
    return model.to(device).eval(), config, extra


def load_checkpoint(folder: str | Path) -> tuple[Any, ModelConfig]:
    """The model (in eval mode, on the CPU) and config saved in ``folder`` by :func:`save_checkpoint`."""
    model, config, _ = load_trained(folder)
    return model, config
