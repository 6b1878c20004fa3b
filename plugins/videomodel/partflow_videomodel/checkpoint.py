"""A trained model on disk: a folder with ``config.json`` (a :class:`ModelConfig`) and ``model.safetensors`` (weights)."""

from __future__ import annotations

from pathlib import Path

from safetensors.torch import load_file, save_file

from partflow_videomodel.config import ModelConfig
from partflow_videomodel.unet import UNet

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


def save_checkpoint(folder: str | Path, model: UNet, config: ModelConfig) -> Path:
    """Write ``config`` and ``model``'s weights into ``folder`` (created if needed); returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    config.save(folder / CONFIG_FILE)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(folder / WEIGHTS_FILE), metadata={"format": "partflow-videomodel", "objective": config.objective})
    return folder


def load_checkpoint(folder: str | Path) -> tuple[UNet, ModelConfig]:
    """The model (in eval mode, on the CPU) and config saved in ``folder`` by :func:`save_checkpoint`."""
    folder = Path(folder)
    for name in (CONFIG_FILE, WEIGHTS_FILE):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"{folder} is not a video-model checkpoint: {name} is missing")
    config = ModelConfig.load(folder / CONFIG_FILE)
    model = UNet.from_config(config)
    model.load_state_dict(load_file(str(folder / WEIGHTS_FILE)), strict=True)
    return model.eval(), config
