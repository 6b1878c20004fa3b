"""A training run's state on disk without pickle: ``checkpoint.json`` naming a ``checkpoint-*.safetensors`` file.

``partflow train`` and ``partflow train-goal`` resume from what this module writes into their ``--out`` folder:

* ``checkpoint-<step>-<token>.safetensors``: every tensor of the state under a flat name (``model/<key>``,
  ``ema/<key>``, ``optimizer/<param>/<key>``, ``rng/torch``, ...);
* ``checkpoint.json``: the manifest, written last: ``{"format", "version", "tensors": <that file's name>, "sha256":
  <its digest>, "bytes": <its size>, ...}`` and the rest of the state as JSON (step, loss history, the run's arguments
  and data, numpy's generator state, the optimiser's hyper-parameters and non-tensor state).

A save writes a new tensors file, then renames the manifest over the old one, then deletes the tensors files the
manifest no longer names; each file goes through a temporary sibling and a rename. A kill at any point leaves the
previous manifest naming its own complete tensors file (or no manifest at all), never a mismatched pair. Reading checks
the digest before parsing the tensors, and only JSON and safetensors are parsed: neither can run code.

A ``checkpoint.pt`` in the folder (the pickle format of earlier versions) is refused by :func:`refuse_legacy` without
being opened: loading a pickle runs whatever code it names.
"""

from __future__ import annotations

import hashlib
import json
import re
import secrets
from pathlib import Path
from typing import Any

import torch

from partflow_videomodel.checkpoint import CheckpointError, check_state_dict
from partflow_videomodel.checkpoint import atomic_replace as _replace

MANIFEST = "checkpoint.json"
"""The training checkpoint's manifest (the file a resuming run looks for)."""
LEGACY_CHECKPOINT = "checkpoint.pt"
"""The pickle checkpoint of earlier versions: refused, never loaded."""
_TENSORS = re.compile(r"checkpoint-\d+-[0-9a-f]+\.safetensors")


def refuse_legacy(out_dir: str | Path) -> None:
    """Raise :class:`CheckpointError` when ``out_dir`` holds an old pickle ``checkpoint.pt`` (it is not opened)."""
    path = Path(out_dir) / LEGACY_CHECKPOINT
    if path.exists():
        raise CheckpointError(f"{path}: an old training checkpoint in the pickle format (torch.save), which partflow no "
                              f"longer loads because unpickling a file can run any code in it; it was not opened. "
                              f"Delete it to train this folder from step 0 (the new checkpoint is {MANIFEST} + its "
                              f"safetensors file), or train into another --out folder")


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_state(out_dir: str | Path, document: dict[str, Any], tensors: dict[str, torch.Tensor]) -> Path:
    """Write ``tensors`` and the JSON ``document`` as the folder's training checkpoint (see the module); returns the
    manifest's path. ``document`` must not use the manifest's own keys (``tensors``, ``sha256``, ``bytes``)."""
    from safetensors.torch import save_file

    out_dir = Path(out_dir)
    clash = {"tensors", "sha256", "bytes"} & set(document)
    if clash:
        raise ValueError(f"the training state must not hold the manifest keys {sorted(clash)}")
    step = int(document.get("step", 0))
    name = f"checkpoint-{step:07d}-{secrets.token_hex(4)}.safetensors"   # a fresh name: never the one in use
    target = out_dir / name
    tmp = out_dir / f".{name}.tmp"
    manifest_tmp = out_dir / f".{MANIFEST}.tmp"
    try:
        save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp))
        _replace(tmp, target)
        text = json.dumps({**document, "tensors": name, "sha256": _digest(target), "bytes": target.stat().st_size},
                          allow_nan=False)
        manifest_tmp.write_text(text + "\n")
        _replace(manifest_tmp, out_dir / MANIFEST)
    except BaseException:
        tmp.unlink(missing_ok=True)
        manifest_tmp.unlink(missing_ok=True)
        if _named(out_dir) != name:
            target.unlink(missing_ok=True)
        raise
    for old in out_dir.glob("checkpoint-*.safetensors"):    # what the manifest no longer names, killed saves' too
        if old.name != name and _TENSORS.fullmatch(old.name):
            old.unlink(missing_ok=True)
    return out_dir / MANIFEST


def _named(out_dir: Path) -> str | None:
    try:
        return json.loads((out_dir / MANIFEST).read_text()).get("tensors")
    except (OSError, ValueError, AttributeError):
        return None


def load_state(out_dir: str | Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]] | None:
    """The folder's training checkpoint as (JSON document, tensors), ``None`` when it has none; a corrupt or mismatched
    one is a :class:`CheckpointError` naming the file. An old ``checkpoint.pt`` is refused first (:func:`refuse_legacy`)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    out_dir = Path(out_dir)
    refuse_legacy(out_dir)
    path = out_dir / MANIFEST
    if not path.exists():
        return None
    hint = "delete it and its checkpoint-*.safetensors to start the run over"
    try:
        document = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CheckpointError(f"{path}: cannot read the training checkpoint, it is truncated or corrupt ({exc}); "
                              f"{hint}") from exc
    if not isinstance(document, dict):
        raise CheckpointError(f"{path}: the training checkpoint must be a JSON object, got {type(document).__name__}; "
                              f"{hint}")
    name = document.get("tensors")
    if not isinstance(name, str) or not _TENSORS.fullmatch(name):   # a bare file name of ours, never a path
        raise CheckpointError(f"{path}: 'tensors' must name a checkpoint-<step>-<token>.safetensors file beside it, "
                              f"got {name!r}; {hint}")
    tensors_path = out_dir / name
    if not tensors_path.is_file():
        raise CheckpointError(f"{path}: names {name}, which is missing; {hint}")
    if tensors_path.stat().st_size != document.get("bytes") or _digest(tensors_path) != document.get("sha256"):
        raise CheckpointError(f"{tensors_path}: its size or SHA-256 is not the one {MANIFEST} records (the file was "
                              f"changed or replaced since); {hint}")
    try:
        tensors = load_file(str(tensors_path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{tensors_path}: cannot read the training state's tensors ({type(exc).__name__}: "
                              f"{exc}); {hint}") from exc
    return document, tensors


def prefixed(prefix: str, state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``state``'s tensors named ``<prefix>/<key>``."""
    return {f"{prefix}/{k}": v for k, v in state.items()}


def unprefixed(prefix: str, tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The tensors named ``<prefix>/<key>``, keyed by ``<key>``."""
    head = f"{prefix}/"
    return {k[len(head):]: v for k, v in tensors.items() if k.startswith(head)}


def optimizer_parts(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """An optimiser's ``state_dict()`` as tensors (``optimizer/<param>/<key>``) and JSON (its param groups, the
    non-tensor per-parameter values and which keys each parameter had)."""
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, values in state["state"].items():
        for key, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer/{int(pid)}/{key}"] = value
            else:
                scalars.setdefault(str(int(pid)), {})[key] = value
    keys = {str(int(pid)): sorted(values) for pid, values in state["state"].items()}
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars, "keys": keys}


def load_optimizer(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], saved: Any,
                   where: str) -> None:
    """Load the state :func:`optimizer_parts` split into ``optimizer``; :class:`CheckpointError` naming ``where`` when it
    does not fit. Values the live optimiser holds as tuples (Adam's ``betas``) come back as tuples, not JSON lists."""
    try:
        groups = [dict(g) for g in saved["param_groups"]]
        for group, live in zip(groups, optimizer.param_groups):
            for key, value in group.items():
                if isinstance(live.get(key), tuple) and isinstance(value, list):
                    group[key] = tuple(value)
        state: dict[int, dict[str, Any]] = {}
        for pid, keys in saved["keys"].items():
            scalars = saved["scalars"].get(pid, {})
            state[int(pid)] = {k: scalars[k] if k in scalars else tensors[f"optimizer/{pid}/{k}"] for k in keys}
        optimizer.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError, TypeError, RuntimeError, AttributeError) as exc:
        raise CheckpointError(f"{where}: the optimiser state does not fit the model ({type(exc).__name__}: {exc}); "
                              f"train into another --out folder, or delete the checkpoint to start over") from exc


def restore_training(where: str, document: dict[str, Any], tensors: dict[str, torch.Tensor],
                     modules: dict[str, torch.nn.Module], optimizer: torch.optim.Optimizer, rng: Any,
                     hint: str) -> tuple[int, list[float], float]:
    """Load a checkpoint :func:`load_state` read (of this run: the caller checked its format and arguments) into
    ``modules`` (by their tensor prefix), ``optimizer`` and the numpy generator ``rng``; returns (step, loss history,
    elapsed seconds). A step that does not match the history, or a bad generator state or time, is a
    :class:`CheckpointError` naming ``where``, ending with ``hint``."""
    step, history = document.get("step"), document.get("history")
    if (isinstance(step, bool) or not isinstance(step, int) or step < 0 or not isinstance(history, list)
            or len(history) != step):
        raise CheckpointError(f"{where}: its step {step!r} and loss history do not match; {hint}")
    for name, module in modules.items():
        state = unprefixed(name, tensors)
        check_state_dict(f"{where} ({name})", module.state_dict(), state)
        module.load_state_dict(state)
    load_optimizer(optimizer, tensors, document.get("optimizer"), where=where)
    try:
        rng.bit_generator.state = document["rng"]
        elapsed = float(document["elapsed_s"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{where}: the saved generator state or time is not valid ({exc}); {hint}") from exc
    return step, [float(v) for v in history], elapsed
