"""Nothing partflow reads is unpickled (issue 13, item 1).

A pickle payload -- an object whose ``__reduce__`` touches a marker file when it is unpickled -- is put where each
loader reads: the training checkpoint of ``partflow train`` and of ``partflow train-goal`` (an old ``checkpoint.pt``,
and a pickle in place of the tensors file the new ``checkpoint.json`` names), the model folders of the
``regression``, ``diffusion`` and ``goal-retrieval`` generators (``model.safetensors`` replaced by a pickle; a ``.pt``
beside it), a recorded clip (object/opaque datasets, pickled attributes) read by ``read_clip``, the training data
loader and the ``retrieval`` generator, and the tracking benchmark's ``.npz`` cache. Each one must be refused with a
named partflow error, and the marker must never appear. The data is synthetic (64 x 48 frames, no simulator) and the
networks are tiny and never trained, so the whole file runs in seconds.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import pickle
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from partflow.dataset import Clip, clip_path, read_clip, write_clip  # noqa: E402
from partflow.errors import DatasetError, PartflowError, PluginError  # noqa: E402
from partflow.types import CameraIntrinsics, Observation, PartMask  # noqa: E402

K = CameraIntrinsics(fx=60.0, fy=60.0, cx=31.5, cy=23.5, width=64, height=48)
SENTENCES = {"slide": "pull the drawer", "lift": "lift the box"}
REPO = Path(__file__).resolve().parents[1]


class Payload:
    """Unpickling this touches ``marker``: proof that a loader ran code from a file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.fixture
def marker(tmp_path) -> Path:
    path = tmp_path / "PAYLOAD_RAN"
    yield path
    assert not path.exists(), "a loader unpickled the payload"


def pickled(marker: Path, protocol: int = pickle.HIGHEST_PROTOCOL) -> bytes:
    return pickle.dumps({"weights": Payload(marker)}, protocol=protocol)


def test_the_payload_runs_when_unpickled(tmp_path):
    """The payload is live: any loader that unpickled it would leave the marker (so the tests below can fail)."""
    other = tmp_path / "ran"
    pickle.loads(pickled(other))
    assert other.exists()
    import torch

    again = tmp_path / "ran-too"
    torch.save({"model": Payload(again)}, tmp_path / "checkpoint.pt")
    torch.load(tmp_path / "checkpoint.pt", weights_only=False)       # what train-goal's resume used to do
    assert again.exists()


# ----------------------------------------------------------------------------------------------------------------------
# synthetic clips


def synthetic_clip(task: str, seed: int, frames: int = 5) -> Clip:
    """A part (a 12 x 10 px patch 0.1 m in front of a wall 1 m away) sliding right by 3 px per frame."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, size=(frames, 48, 64, 3), dtype=np.uint8)
    depth = np.full((frames, 48, 64), 1.0, dtype=np.float32)
    masks = np.zeros((frames, 48, 64), dtype=bool)
    for t in range(frames):
        x = 12 + seed % 3 + 3 * t
        masks[t, 18:28, x:x + 12] = True
        depth[t][masks[t]] = 0.9
    wfc = np.eye(4)
    wfc[2, 3] = 1.5
    return Clip(rgb=rgb, depth=depth, masks=masks, world_from_camera=wfc, intrinsics=K, suite="synthetic", task=task,
                sentence=SENTENCES[task], camera="front", seed=seed, source="synthetic (test)",
                part_poses=np.repeat(np.eye(4)[None], frames, axis=0))


def write_demos(root: Path, tasks=("slide", "lift"), seeds=(100, 101)) -> Path:
    for task in tasks:
        for seed in seeds:
            write_clip(clip_path(root, task, "front", seed), synthetic_clip(task, seed))
    return root


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    return write_demos(tmp_path_factory.mktemp("demos"))


def _poison_tensors(out: Path, payload: bytes, document: dict) -> Path:
    """A training checkpoint whose manifest names a pickle as its tensors file, with the right size and digest (so
    the tensors parser itself is reached)."""
    out.mkdir(parents=True, exist_ok=True)
    name = "checkpoint-0000002-0badf00d.safetensors"
    (out / name).write_bytes(payload)
    (out / "checkpoint.json").write_text(json.dumps({**document, "tensors": name, "bytes": len(payload),
                                                     "sha256": hashlib.sha256(payload).hexdigest()}))
    return out / name


# ----------------------------------------------------------------------------------------------------------------------
# training checkpoints


@pytest.fixture
def torch(one_torch_thread):
    import partflow_videomodel  # noqa: F401
    import torch

    return torch


def _tiny_train(data: Path, out: Path):
    from partflow_videomodel.config import ModelConfig
    from partflow_videomodel.train import train

    return train(ModelConfig(size=16, frames=4, channels=(8, 16)), data, out, steps=2, lr=1e-3, progress=False)


def _tiny_train_goal(data: Path, out: Path):
    from partflow_videomodel.goal import GoalConfig
    from partflow_videomodel.goal_train import train_goal

    return train_goal(data, out, steps=2, batch_size=2, max_shift=2, config=GoalConfig(channels=[8, 16]),
                      progress=False)


@pytest.mark.parametrize("run", [_tiny_train, _tiny_train_goal], ids=["train", "train-goal"])
def test_an_old_pickle_checkpoint_is_refused_unopened(torch, demos, tmp_path, marker, run):
    from partflow_videomodel.checkpoint import CheckpointError

    out = tmp_path / "out"
    out.mkdir()
    torch.save({"step": 1, "net": Payload(marker)}, out / "checkpoint.pt")      # the pickle format of before
    with pytest.raises(CheckpointError, match=r"checkpoint\.pt: an old training checkpoint in the pickle format.*"
                                              r"not opened") as info:
        run(demos, out)
    assert isinstance(info.value, DatasetError)
    assert not (out / "model.safetensors").exists() and not (out / "checkpoint.json").exists()


@pytest.mark.parametrize("run", [_tiny_train, _tiny_train_goal], ids=["train", "train-goal"])
def test_a_pickle_in_place_of_the_tensors_file_is_refused(torch, demos, tmp_path, marker, run):
    from partflow_videomodel.checkpoint import CheckpointError

    out = tmp_path / "out"
    fake = _poison_tensors(out, pickled(marker), {"format": "whatever", "version": 2, "step": 2})
    with pytest.raises(CheckpointError, match=r"checkpoint-0000002-0badf00d\.safetensors: cannot read the training "
                                              r"state's tensors"):
        run(demos, out)
    fake.write_bytes(pickled(marker, protocol=0))                        # the manifest's digest no longer matches
    with pytest.raises(CheckpointError, match=r"its size or SHA-256 is not the one checkpoint\.json records"):
        run(demos, out)


@pytest.mark.parametrize("run", [_tiny_train, _tiny_train_goal], ids=["train", "train-goal"])
def test_a_real_checkpoint_round_trips_without_pickle(torch, demos, tmp_path, marker, run):
    """The control: what a run writes is JSON + safetensors only, and a second run resumes from it."""
    out = tmp_path / "out"
    run(demos, out)
    (tensors,) = out.glob("checkpoint-*.safetensors")
    assert tensors.read_bytes()[:2] != b"\x80\x04" and json.loads((out / "checkpoint.json").read_text())["step"] == 2
    assert not list(out.glob("*.pt")) and not list(out.glob(".*.tmp"))
    run(demos, out)                                                     # at its step already: it reads it and stops


# ----------------------------------------------------------------------------------------------------------------------
# generators' model folders


def _model_folder(kind: str, folder: Path) -> Path:
    """A tiny untrained model folder of a generator kind, as training writes it."""
    if kind == "goal-retrieval":
        from partflow_videomodel.goal import GoalConfig, GoalNet, save_goal_model

        config = GoalConfig(task_names=["slide"], sentences={"slide": SENTENCES["slide"]}, channels=[8, 16])
        return save_goal_model(folder, GoalNet(config), config, {"training": {"steps": 0}})
    from partflow_videomodel.checkpoint import save_checkpoint
    from partflow_videomodel.config import ModelConfig
    from partflow_videomodel.unet import UNet

    config = ModelConfig(size=16, frames=4, channels=(8, 16), num_tasks=1, task_names=("slide",), objective=kind,
                         **({"train_timesteps": 20} if kind == "diffusion" else {}))
    return save_checkpoint(folder, UNet.from_config(config), config,
                           extra={"tasks": {"slide": SENTENCES["slide"]}, "crop_sides": {"slide": {"front": 32}},
                                  "image_sizes": {"slide": {"front": [64, 48]}}})


def _load(kind: str, folder: Path):
    if kind == "goal-retrieval":
        from partflow_videomodel.goal import load_goal_model

        return load_goal_model(folder)
    from partflow_videomodel.checkpoint import load_trained

    return load_trained(folder)


def _build(kind: str, folder: Path, data: Path):
    from partflow.plugins import load_plugins

    params = {"checkpoint": str(folder), **({"data": str(data)} if kind == "goal-retrieval" else {})}
    return load_plugins().registry.get("video_generator", kind).build(params)


KINDS = ["regression", "diffusion", "goal-retrieval"]


@pytest.mark.parametrize("kind", KINDS)
def test_a_pickle_in_place_of_a_generators_weights_is_refused(torch, demos, tmp_path, marker, kind):
    from partflow_videomodel.checkpoint import CheckpointError

    if kind == "goal-retrieval":
        import partflow_registration  # noqa: F401
    folder = _model_folder(kind, tmp_path / kind)
    _load(kind, folder)                                                  # the control: the folder itself loads
    (folder / "model.safetensors").write_bytes(pickled(marker))
    with pytest.raises(CheckpointError, match=r"model\.safetensors: cannot read the weights"):
        _load(kind, folder)
    with pytest.raises(PluginError, match=r"model\.safetensors: cannot read the weights"):
        _build(kind, folder, demos)
    torch.save({"state_dict": Payload(marker)}, folder / "model.safetensors")   # torch.save's zip of a pickle too
    with pytest.raises(CheckpointError, match=r"model\.safetensors: cannot read the weights"):
        _load(kind, folder)


@pytest.mark.parametrize("kind", KINDS)
def test_a_pt_file_beside_a_generators_weights_is_never_read(torch, demos, tmp_path, marker, kind):
    from partflow_videomodel.checkpoint import MissingCheckpointError

    folder = _model_folder(kind, tmp_path / kind)
    for name in ("model.pt", "checkpoint.pt", "pytorch_model.bin"):
        torch.save({"model": Payload(marker)}, folder / name)
    _load(kind, folder)                                                  # the safetensors weights; the rest ignored
    (folder / "model.safetensors").unlink()                              # and no fallback to a pickle beside them
    with pytest.raises(MissingCheckpointError, match=r"model\.safetensors is missing"):
        _load(kind, folder)


# ----------------------------------------------------------------------------------------------------------------------
# recorded clips


def _replace_dataset(f, name: str, data, dtype=None) -> None:
    del f[name]
    f.create_dataset(name, data=data, dtype=dtype)


def _vlen_bytes(payload: bytes) -> np.ndarray:
    """A one-element numpy object array holding ``payload`` as a variable-length uint8 row."""
    out = np.empty(1, dtype=object)
    out[0] = np.frombuffer(payload, dtype=np.uint8)
    return out


def _set_attr(f, name: str, value) -> None:
    del f.attrs[name]
    f.attrs[name] = value


def _poison(path: Path, how: str, payload: bytes) -> None:
    with h5py.File(path, "r+") as f:
        if how == "object part_poses":          # a variable-length (numpy object) dataset holding the pickle
            _replace_dataset(f, "part_poses", np.array([payload], dtype=object), dtype=h5py.string_dtype("ascii"))
        elif how == "vlen rgb":
            _replace_dataset(f, "rgb", _vlen_bytes(payload), dtype=h5py.vlen_dtype(np.uint8))
        elif how == "opaque extra dataset":      # a member the reader never needs still holds only numbers
            f.create_dataset("extra", data=np.void(payload))
        elif how == "opaque attribute":
            _set_attr(f, "sentence", np.void(payload))
        elif how == "binary string attribute":
            _set_attr(f, "task", np.bytes_(payload))
        elif how == "pickle text attribute":     # protocol 0 is ASCII, but not one line
            _set_attr(f, "source", payload.decode("ascii"))
        elif how == "opaque number attribute":
            _set_attr(f, "fx", np.void(payload))
        else:
            raise AssertionError(how)


CLIP_POISONS = {
    "object part_poses": (0, r"part_poses: must hold numbers, it is stored as an HDF5 variable-length"),
    "vlen rgb": (None, r"rgb: must hold numbers, it is stored as an HDF5 variable-length"),
    "opaque extra dataset": (None, r"extra: must hold numbers, it is stored as an opaque"),
    "opaque attribute": (None, r"sentence: attribute must be a string, it is stored as an opaque"),
    "binary string attribute": (None, r"task: attribute is not UTF-8 text"),
    "pickle text attribute": (0, r"source: attribute must be one line of text"),
    "opaque number attribute": (None, r"fx: attribute must be a number, it is stored as an opaque"),
}


@pytest.mark.parametrize("how", list(CLIP_POISONS))
def test_a_clip_with_a_pickle_inside_is_refused_by_its_stored_type(tmp_path, marker, how):
    protocol, message = CLIP_POISONS[how]
    path = write_clip(tmp_path / "slide" / "front" / "seed_00100.h5", synthetic_clip("slide", 100))
    read_clip(path)                                                      # the control
    _poison(path, how, pickled(marker, protocol=pickle.HIGHEST_PROTOCOL if protocol is None else protocol))
    with pytest.raises(DatasetError, match=f"seed_00100.h5: {message}"):
        read_clip(path)


def test_the_clip_loaders_of_training_and_retrieval_refuse_it_too(tmp_path, marker, one_torch_thread):
    import torch  # noqa: F401
    from partflow_registration.params import RetrievalParams
    from partflow_registration.retrieval import RetrievalGenerator
    from partflow_videomodel.config import ModelConfig
    from partflow_videomodel.data import load_training_data

    root = write_demos(tmp_path / "demos", tasks=("slide",))
    clip = synthetic_clip("slide", 100)
    obs = Observation(rgb=clip.rgb[0], depth=clip.depth[0], intrinsics=K, world_from_camera=clip.world_from_camera,
                      camera="front")
    part = PartMask(mask=clip.masks[0], source="test")
    assert RetrievalGenerator(RetrievalParams(data=str(root))).generate(obs, "slide", part).num_frames == 5  # control
    victim = clip_path(root, "slide", "front", 101)
    _poison(victim, "opaque attribute", pickled(marker))
    with pytest.raises(DatasetError, match=r"seed_00101.h5: sentence: attribute must be a string"):
        load_training_data(root, ModelConfig(size=16, frames=4, channels=(8, 16)), progress=False)
    with pytest.raises(DatasetError, match=r"seed_00101.h5: sentence: attribute must be a string"):
        RetrievalGenerator(RetrievalParams(data=str(root))).generate(obs, "slide", part)
    write_clip(victim, synthetic_clip("slide", 101))
    with h5py.File(victim, "r+") as f:                  # frame 0 of depth, which retrieval reads on its own
        _replace_dataset(f, "depth", _vlen_bytes(pickled(marker)), dtype=h5py.vlen_dtype(np.uint8))
    with pytest.raises(DatasetError, match=r"seed_00101.h5: depth: must hold numbers"):
        RetrievalGenerator(RetrievalParams(data=str(root))).generate(obs, "slide", part)


# ----------------------------------------------------------------------------------------------------------------------
# the tracking benchmark's .npz cache


def test_the_tracking_benchmarks_npz_cache_never_unpickles(tmp_path, marker, monkeypatch):
    spec = importlib.util.spec_from_file_location(
        "tracking_metaworld_under_test", REPO / "plugins" / "opencv" / "benchmarks" / "tracking_metaworld.py")
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, bench)                   # its dataclasses look themselves up there
    spec.loader.exec_module(bench)
    path = tmp_path / "door-open_corner_30_4.npz"
    obj = np.empty((), dtype=object)
    obj[()] = Payload(marker)
    np.savez(path, sentence="open the door", intrinsics=obj)        # the first array the loader reads
    with pytest.raises(DatasetError, match=r"door-open_corner_30_4\.npz: not a readable cache file") as info:
        bench._load_episode(path, "door-open", "corner", 30)
    assert isinstance(info.value, PartflowError)


# ----------------------------------------------------------------------------------------------------------------------
# the training state's two files


def test_a_save_killed_between_its_two_files_leaves_the_previous_checkpoint_whole(torch, tmp_path, monkeypatch):
    from partflow_videomodel import train_state

    train_state.save_state(tmp_path, {"step": 1, "note": "first"}, {"model/w": torch.ones(3)})
    real = train_state._replace

    def killed_at_the_manifest(tmp: Path, path: Path) -> None:
        if path.name == train_state.MANIFEST:
            raise KeyboardInterrupt                                     # the tensors file is in place, the JSON not
        real(tmp, path)

    monkeypatch.setattr(train_state, "_replace", killed_at_the_manifest)
    with pytest.raises(KeyboardInterrupt):
        train_state.save_state(tmp_path, {"step": 2, "note": "second"}, {"model/w": torch.zeros(3)})
    monkeypatch.setattr(train_state, "_replace", real)
    document, tensors = train_state.load_state(tmp_path)
    assert document["step"] == 1 and torch.equal(tensors["model/w"], torch.ones(3))    # a matching pair, the old one
    assert len(list(tmp_path.glob("checkpoint-*.safetensors"))) == 1 and not list(tmp_path.glob(".*.tmp"))
    train_state.save_state(tmp_path, {"step": 2, "note": "second"}, {"model/w": torch.zeros(3)})
    document, tensors = train_state.load_state(tmp_path)
    assert document["step"] == 2 and torch.equal(tensors["model/w"], torch.zeros(3))
    assert [p.name[:18] for p in tmp_path.glob("checkpoint-*.safetensors")] == ["checkpoint-0000002"]
