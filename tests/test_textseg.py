"""The text-seg segmenter (plugins/textseg): the net's shapes, learning one image, its named errors, the low-confidence
planning error, the sentence file's split, the training run's resume, and that it never reads ground truth.

Fast and CPU only: tiny nets, and sentence embeddings handed in as caches so the MiniLM encoder is never loaded."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from partflow_textseg.checkpoint import EMBEDDINGS_FILE, WEIGHTS_FILE, TextSegCheckpointError, load_model, save_model
from partflow_textseg.data import Examples, check_training_seeds, make_example
from partflow_textseg.encoder import EMBED_DIM, SentenceEncoder
from partflow_textseg.model import SegConfig, TextSegNet, encode_image
from partflow_textseg.params import TextSegParams
from partflow_textseg.report import iou
from partflow_textseg.segmenter import TextSegSegmenter
from partflow_textseg.sentences import load_sentences, normalise
from partflow_textseg.train import draw_probabilities, gather_examples, seg_loss, soft_dice, suite_shares, train_seg

from partflow.errors import DatasetError, InputError, LowConfidenceMaskError, PlanningError
from partflow.interfaces import Segmenter
from partflow.planner import Planner, segmenter_view
from partflow.types import CameraIntrinsics, Observation, PartMask

TINY = dict(width=32, height=24, channels=[4, 8, 8, 8])
SENTENCE = "open the door"


def _vec(seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=EMBED_DIM).astype(np.float32)
    return v / np.linalg.norm(v)


def _scene(h: int = 48, w: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grey image with a red square on a nearer plane, and the square's mask."""
    rgb = np.full((h, w, 3), 90, np.uint8)
    mask = np.zeros((h, w), bool)
    mask[14:30, 20:40] = True
    rgb[mask] = (220, 30, 30)
    depth = np.full((h, w), 1.5, np.float32)
    depth[mask] = 1.2
    return rgb, depth, mask


def _observation(segmentation: bool = True) -> Observation:
    rgb, depth, mask = _scene()
    k = CameraIntrinsics.from_fovy(45, rgb.shape[1], rgb.shape[0])
    seg = mask.astype(np.int32) if segmentation else None
    return Observation(rgb=rgb, depth=depth, intrinsics=k, world_from_camera=np.eye(4), segmentation=seg, camera="c")


def _checkpoint(tmp_path, head_bias: float | None = None, sentences=(SENTENCE,)):
    net = TextSegNet(SegConfig(**TINY))
    if head_bias is not None:
        with torch.no_grad():
            net.head.weight.zero_()
            net.head.bias.fill_(head_bias)
    folder = tmp_path / "ckpt"
    save_model(folder, net, {"training": {}}, {s: _vec(i) for i, s in enumerate(sentences)})
    return folder


def test_net_shapes_and_dtypes():
    config = SegConfig(**TINY)
    net = TextSegNet(config)
    out = net(torch.zeros(2, 4, 24, 32), torch.zeros(2, EMBED_DIM))
    assert out.shape == (2, 2, 24, 32) and out.dtype == torch.float32
    rgb, depth, _ = _scene()
    x = encode_image(rgb, depth, config)
    assert x.shape == (4, 24, 32) and x.dtype == np.float32 and np.all(np.isfinite(x))
    assert encode_image(rgb, None, config)[3].max() == 0.0   # no depth: a zero channel


@pytest.mark.parametrize("x, e, what", [
    (torch.zeros(2, 3, 24, 32), torch.zeros(2, EMBED_DIM), "input"),
    (torch.zeros(2, 4, 20, 32), torch.zeros(2, EMBED_DIM), "input"),
    (torch.zeros(2, 4, 24, 32), torch.zeros(2, 100), "embedding"),
    (torch.zeros(2, 4, 24, 32), torch.zeros(3, EMBED_DIM), "embedding"),
])
def test_wrong_shapes_are_named(x, e, what):
    with pytest.raises(InputError, match=what):
        TextSegNet(SegConfig(**TINY))(x, e)


def test_bad_images_and_configs_are_named():
    config = SegConfig(**TINY)
    rgb, depth, _ = _scene()
    with pytest.raises(InputError, match="uint8"):
        encode_image(rgb.astype(np.float32), depth, config)
    with pytest.raises(InputError, match="depth"):
        encode_image(rgb, depth[:10], config)
    with pytest.raises(InputError, match="multiples of 8"):
        SegConfig(width=30, height=24)
    with pytest.raises(InputError, match="unknown"):
        SegConfig.from_dict({**TINY, "depth": 3})


def test_track_dice_term_learns_a_thin_tracked_body():
    """On one image whose tracked body is a thin ring around the part, the track channel's soft Dice falls as the
    net overfits it, and ends lower with the Dice term than with BCE alone."""
    config = SegConfig(**TINY)
    rgb, depth, mask = _scene()
    ring = np.zeros_like(mask)
    ring[10:34, 16:44] = True
    ring[12:32, 18:42] = False
    ring |= mask
    rgb[ring & ~mask] = (40, 200, 40)
    small = make_example(rgb, depth, mask, ring, config.height, config.width)
    x = torch.from_numpy(encode_image(rgb, depth, config))[None]
    part, track = (torch.from_numpy(a.astype(np.float32) / 255)[None] for a in small[2:])
    e = torch.from_numpy(_vec(0))[None]
    final = {}
    for weight in (0.0, 1.0):
        torch.manual_seed(0)
        net = TextSegNet(config)
        opt = torch.optim.Adam(net.parameters(), lr=1e-2)
        with torch.no_grad():
            start = soft_dice(net(x, e)[:, 1], track).item()
        for _ in range(60):
            loss = seg_loss(net(x, e), part, track, torch.tensor([True]), track_dice=weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            final[weight] = soft_dice(net(x, e)[:, 1], track).item()
        assert final[weight] < start
    assert final[1.0] < final[0.0] - 0.02 and final[1.0] < 0.15


def test_suite_shares_and_draws():
    suites = ["metaworld"] * 400 + ["kitchen"] * 25 + ["tabletop"] * 100
    shares = suite_shares(suites)
    assert shares == pytest.approx({"metaworld": 20 / 35, "kitchen": 5 / 35, "tabletop": 10 / 35}, abs=1e-5)
    p = draw_probabilities(suites, shares)
    assert p.sum() == pytest.approx(1.0) and p[400:425].sum() == pytest.approx(shares["kitchen"])
    assert suite_shares(suites, {"metaworld": 2, "kitchen": 1, "tabletop": 1})["metaworld"] == pytest.approx(0.5)
    with pytest.raises(DatasetError, match="every suite"):
        suite_shares(suites, {"metaworld": 1, "kitchen": 1})


def test_dedupe_and_first_clips():
    from pathlib import Path

    from partflow_textseg.data import dedupe, first_clips

    rgb, depth, mask = _scene()
    row = make_example(rgb, depth, mask, mask, 24, 32)
    other = make_example(rgb, depth, ~mask, ~mask, 24, 32)
    ex = Examples(*(np.stack([a, a, b]) for a, b in zip(row, other)), np.ones(3, bool), ["kitchen"] * 3,
                  ["sliding-door"] * 3, ["seed 100", "seed 101", "seed 100 b"])
    kept = dedupe(ex)
    assert len(kept) == 2 and kept.sources == ["seed 100", "seed 100 b"]
    paths = [Path(f"d/{t}/{c}/seed_{s:05d}.h5") for t in ("a", "b") for c in ("x", "y") for s in (102, 100, 101)]
    first = first_clips(paths, 2)
    assert len(first) == 8 and all(p.name != "seed_00102.h5" for p in first)
    assert first_clips(paths, 0) == paths


def test_gather_examples_from_two_suites(tmp_path, monkeypatch):
    """train-seg's gathering on a tiny setting: two suites' frame 0 (part + tracked body) in one set, each suite's
    frames cached apart and read back without building the suite again; seeds 0-29 refused."""
    from partflow_textseg import train

    from partflow.errors import ConfigError

    cfg = SegConfig(**TINY)
    ex, meta = gather_examples(["testscene", "tabletop"], [100], [], cfg, tmp_path, progress=False)
    assert set(ex.suites) == {"testscene", "tabletop"} and ex.has_track.all() and ex.rgb.shape[1:] == (24, 32, 3)
    assert meta["suites"] == ["testscene", "tabletop"] and meta["seeds"] == [100]
    assert meta["frames"]["tabletop"] == {"frame0": 8, "clip_frames": 0}           # 4 tasks x 2 cameras
    assert len(list(tmp_path.glob("examples-cache-*.npz"))) == 2

    def no_build(*args, **kwargs):
        raise AssertionError("the cache was not used")

    monkeypatch.setattr(train, "suite_frames", no_build)
    again, _ = gather_examples(["testscene", "tabletop"], [100], [], cfg, tmp_path, progress=False)
    assert again.sources == ex.sources and np.array_equal(again.part, ex.part)
    with pytest.raises(ConfigError, match="never used"):
        gather_examples(["tabletop"], [29, 100], [], cfg, tmp_path, progress=False)


def test_overfits_one_image():
    """A few dozen steps learn one image's mask (the net, the loss and the gradients work together)."""
    torch.manual_seed(0)
    config = SegConfig(**TINY)
    net = TextSegNet(config)
    rgb, depth, mask = _scene()
    small = make_example(rgb, depth, mask, mask, config.height, config.width)
    x = torch.from_numpy(encode_image(rgb, depth, config))[None]
    part = torch.from_numpy(small[2].astype(np.float32) / 255)[None]
    e = torch.from_numpy(_vec(0))[None]
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    for _ in range(60):
        loss = seg_loss(net(x, e), part, part, torch.tensor([True]))
        opt.zero_grad()
        loss.backward()
        opt.step()
    pred = torch.sigmoid(net(x, e))[0, 0].detach().numpy() > 0.5
    assert iou(pred, part[0].numpy() > 0.5) > 0.85


def test_segmenter_confident_mask_and_no_encoder_load(tmp_path):
    seg = TextSegSegmenter(TextSegParams(checkpoint=str(_checkpoint(tmp_path, head_bias=5.0))))
    out = seg.segment(_observation(), "Open  the DOOR ")   # normalised: the cached training sentence
    assert isinstance(out, PartMask) and out.mask.shape == (48, 64) and out.mask.dtype == np.bool_
    assert out.track_mask is not None and out.track_mask.shape == (48, 64)
    assert seg.last_confidence > 0.99
    assert seg._encoder.loads == 0          # a cached sentence never loads the encoder


@pytest.mark.parametrize("bias, match", [(-10.0, "found no part"), (0.2, "not confident")])
def test_low_confidence_is_a_named_planning_error(tmp_path, bias, match):
    seg = TextSegSegmenter(TextSegParams(checkpoint=str(_checkpoint(tmp_path, head_bias=bias)), min_confidence=0.6))
    with pytest.raises(LowConfidenceMaskError, match=match) as info:
        seg.segment(_observation(), SENTENCE)
    assert isinstance(info.value, PlanningError) and info.value.threshold == 0.6


@pytest.mark.parametrize("sentence", ["", "   ", None])
def test_empty_sentence_is_named(tmp_path, sentence):
    seg = TextSegSegmenter(TextSegParams(checkpoint=str(_checkpoint(tmp_path))))
    with pytest.raises(InputError, match="sentence"):
        seg.segment(_observation(), sentence)
    with pytest.raises(InputError, match="sentence"):
        SentenceEncoder().encode([sentence])


def test_corrupt_or_missing_checkpoints_are_named(tmp_path):
    folder = _checkpoint(tmp_path)
    net, document, embeddings = load_model(folder)
    assert document["format"] == "partflow-textseg" and normalise(SENTENCE) in embeddings
    with pytest.raises(TextSegCheckpointError, match="does not exist"):
        load_model(tmp_path / "nowhere")
    (folder / WEIGHTS_FILE).write_bytes((folder / WEIGHTS_FILE).read_bytes()[:100])
    with pytest.raises(TextSegCheckpointError, match="cannot read"):
        load_model(folder)
    other = tmp_path / "other"
    save_model(other, TextSegNet(SegConfig(width=32, height=24, channels=[8, 8, 8, 8])), {}, {})
    doc = json.loads((other / "config.json").read_text())
    doc["model"] = SegConfig(**TINY).to_dict()
    (other / "config.json").write_text(json.dumps(doc))
    with pytest.raises(TextSegCheckpointError, match="do not match"):
        load_model(other)
    (other / "config.json").write_text("{not json")
    with pytest.raises(TextSegCheckpointError, match="corrupt"):
        load_model(other)


def test_a_pickle_in_place_of_the_weights_is_refused_unopened(tmp_path):
    import pickle

    folder = _checkpoint(tmp_path)
    (folder / EMBEDDINGS_FILE).write_bytes(pickle.dumps({"embeddings": [1, 2, 3]}))
    with pytest.raises(TextSegCheckpointError):
        load_model(folder)


class _NoGroundTruth(Observation):
    """An observation whose ``segmentation`` raises once armed: reading it is reading ground truth."""

    armed = False

    def __getattribute__(self, name):
        if name == "segmentation" and object.__getattribute__(self, "armed"):
            raise AssertionError("text-seg read Observation.segmentation")
        return super().__getattribute__(name)


def test_text_seg_never_reads_ground_truth(tmp_path):
    obs = _observation()
    spy = _NoGroundTruth(rgb=obs.rgb, depth=obs.depth, intrinsics=obs.intrinsics,
                         world_from_camera=obs.world_from_camera, segmentation=obs.segmentation, camera="c")
    spy.armed = True
    seg = TextSegSegmenter(TextSegParams(checkpoint=str(_checkpoint(tmp_path, head_bias=5.0))))
    assert seg.segment(spy, SENTENCE).mask.any()


class _Recorder(Segmenter):
    def __init__(self, oracle: bool) -> None:
        super().__init__(None)
        self.oracle = oracle
        self.seen = None

    def segment(self, observation, task):
        self.seen = observation
        raise PlanningError("stop here")


@pytest.mark.parametrize("oracle", [False, True])
def test_planner_hands_ground_truth_only_to_oracles(oracle):
    obs = _observation()
    rec = _Recorder(oracle)
    with pytest.raises(PlanningError, match="stop here"):
        Planner(rec, None, None).plan(obs, SENTENCE)
    assert (rec.seen.segmentation is not None) == oracle
    assert obs.segmentation is not None                 # the caller's observation is untouched
    np.testing.assert_array_equal(rec.seen.rgb, obs.rgb)
    assert segmenter_view(_observation(segmentation=False), rec).segmentation is None


def test_sentence_file_split():
    from partflow_kitchen.tasks import TASKS as KITCHEN
    from partflow_metaworld.tasks import TASKS
    from partflow_tabletop.layout import make_layout
    from partflow_tabletop.suite import TabletopSuite

    sentences = load_sentences()
    for name, spec in TASKS.items():
        entry = sentences[("metaworld", name)]
        assert entry.train[0] == normalise(spec.sentence), name
        assert entry.heldout, f"{name} has no held-out paraphrase"
    for name, spec in KITCHEN.items():                  # every kitchen task, its own sentence first
        entry = sentences[("kitchen", name)]
        assert entry.train[0] == normalise(spec.sentence) and len(entry.heldout) >= 2, name
    for name in TabletopSuite().tasks:                  # seed 0's sentence first, every seed's sentence trained on
        entry = sentences[("tabletop", name)]
        assert entry.train[0] == normalise(make_layout(name, 0).sentence) and len(entry.heldout) >= 2, name
        assert {normalise(make_layout(name, s).sentence) for s in range(100, 120)} <= set(entry.train), name
    every_train = {s for e in sentences.values() for s in e.train}
    leaked = {s for e in sentences.values() for s in e.heldout} & every_train
    assert not leaked, f"held-out paraphrases also trained on: {sorted(leaked)}"


def test_sentence_file_errors_are_named(tmp_path):
    bad = tmp_path / "s.toml"
    bad.write_text('[metaworld.door-open]\ntrain = ["open the door"]\nheldout = ["open the door"]\n')
    with pytest.raises(DatasetError, match="both"):
        load_sentences(bad)
    bad.write_text('[metaworld.door-open]\ntrain = []\n')
    with pytest.raises(DatasetError, match="at least one"):
        load_sentences(bad)


def test_evaluation_and_report_seeds_are_refused_for_training():
    from partflow.errors import ConfigError

    for seed in (0, 24, 25, 29):
        with pytest.raises(ConfigError, match="never used"):
            check_training_seeds([100, seed])
    check_training_seeds([30, 100])


def test_training_run_writes_and_resumes(tmp_path):
    """train-seg's loop: EMA weights + config + embeddings, a checkpoint, and a rerun resumes instead of restarting."""
    rgb, depth, mask = _scene()
    cfg = SegConfig(**TINY)
    rows = [make_example(rgb, depth, mask, mask, cfg.height, cfg.width)] * 3
    ex = Examples(*(np.stack([r[i] for r in rows]) for i in range(4)), np.array([True, False, True]),
                  ["metaworld"] * 3, ["door-open"] * 3, ["a", "b", "c"])
    sentences = {k: v for k, v in load_sentences().items() if k == ("metaworld", "door-open")}
    encoder = SentenceEncoder(cache={s: _vec(i) for i, s in enumerate(sentences["metaworld", "door-open"].train)})
    out = tmp_path / "run"
    kw = dict(steps=4, batch_size=2, checkpoint_every=2, config=cfg, sentences=sentences, progress=False,
              encoder=encoder)
    log = train_seg(ex, out, **kw)
    assert log["steps"] == 4 and encoder.loads == 0
    for name in ("model.safetensors", "embeddings.safetensors", "config.json", "checkpoint.json", "loss.png",
                 "train_log.json"):
        assert (out / name).is_file(), name
    again = train_seg(ex, out, **kw)
    assert again["steps"] == 4 and again["wall_time_s"] <= log["wall_time_s"] + 1.0
    from partflow_videomodel.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="another run"):
        train_seg(ex, out, **{**kw, "steps": 6, "lr": 1e-3})
    net, document, embeddings = load_model(out)
    assert document["sentences"]["metaworld/door-open"][0] == "open the door"
    assert "open up the door" not in embeddings        # held-out paraphrases are never embedded in training


def test_plugin_registers_text_seg():
    from partflow.plugins import load_plugins

    listing = load_plugins().registry.by_role()["segmenter"]
    entry = next(b for b in listing if b["name"] == "text-seg")
    assert not entry["oracle"] and entry["distribution"] == "partflow-textseg"


def test_iou():
    a = np.zeros((4, 4), bool)
    a[:2] = True
    b = np.zeros((4, 4), bool)
    b[1:3] = True
    assert iou(a, b) == pytest.approx(1 / 3) and iou(a, a) == 1.0 and iou(~a & a, ~a & a) == 1.0


def test_seg_report_on_one_metaworld_scene(tmp_path):
    """partflow seg-report's pipeline on one task x camera x held-out seed: JSON + markdown + grid, seen and held-out
    rows, and a checkpoint trained on a seed it is asked to report on is refused."""
    from partflow_textseg.report import seg_report

    from partflow.errors import ConfigError

    entry = load_sentences()["metaworld", "button-press"]
    folder = _checkpoint(tmp_path, head_bias=5.0, sentences=entry.train + entry.heldout)
    summary = seg_report(folder, "metaworld", [25], tmp_path / "report", tasks=["button-press"], cameras=["corner"],
                         progress=False)
    rows = json.loads((tmp_path / "report" / "seg_report.json").read_text())["records"]
    assert {r["split"] for r in rows} == {"seen", "heldout"}
    assert len(rows) == len(entry.train) + len(entry.heldout)
    assert 0 <= summary["overall"]["heldout"]["median_iou"] < 0.2    # an all-true mask: the part is a small share
    assert summary["encoder_loads"] == 0
    assert (tmp_path / "report" / "grid.png").stat().st_size > 1000
    assert "held-out median IoU" in (tmp_path / "report" / "seg_report.md").read_text()
    doc = json.loads((folder / "config.json").read_text())
    doc["training"] = {"data": {"seeds": [25, 100]}}
    (folder / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="used to train"):
        seg_report(folder, "metaworld", [25], tmp_path / "again", tasks=["button-press"], progress=False)


def test_train_seg_cli_refuses_evaluation_seeds(tmp_path, capsys):
    from partflow.cli import main

    assert main(["train-seg", "--seeds", "20-30", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "never used" in capsys.readouterr().err
    assert main(["train-seg", "--seeds", "100", "--size", "160by120", "--out", str(tmp_path / "y")]) == 2


def test_shipped_checkpoint_segments_a_held_out_scene():
    """checkpoints/textseg finds the button on a seg-report seed (25), from its training sentence (whose
    embedding it ships: the encoder is not loaded), and the planner-facing mask carries the tracked body."""
    from pathlib import Path

    from partflow_textseg.data import ground_truth
    from partflow_textseg.params import TextSegParams

    from partflow.plugins import load_plugins

    root = Path(__file__).resolve().parents[1]
    registry = load_plugins().registry
    suite = registry.get("suite", "metaworld").build()
    seg = TextSegSegmenter(TextSegParams(checkpoint=str(root / "checkpoints" / "textseg")))
    try:
        scene = suite.make_scene("button-press")
        try:
            scene.reset(25)
            obs = scene.observe("corner")
            part, track = ground_truth(scene, obs)
            mask = seg.segment(segmenter_view(obs, seg), "press the button")
        finally:
            scene.close()
    finally:
        suite.close()
    assert iou(mask.mask, part) > 0.7 and iou(mask.tracked, track) > 0.4
    assert seg.last_confidence >= seg.params.min_confidence and seg._encoder.loads == 0


def test_shipped_checkpoint_tells_the_kitchen_parts_apart():
    """In the one kitchen scene that holds all five parts, checkpoints/textseg's mask follows the sentence: each
    task's own sentence finds that task's part (seg-report seed 25, camera left) and the five masks barely overlap."""
    from pathlib import Path

    from partflow_kitchen.tasks import TASKS
    from partflow_textseg.data import ground_truth
    from partflow_textseg.params import TextSegParams

    from partflow.plugins import load_plugins

    root = Path(__file__).resolve().parents[1]
    suite = load_plugins().registry.get("suite", "kitchen").build()
    seg = TextSegSegmenter(TextSegParams(checkpoint=str(root / "checkpoints" / "textseg")))
    masks = []
    try:
        for name, spec in TASKS.items():
            scene = suite.make_scene(name)
            try:
                scene.reset(25)
                obs = scene.observe("left")
                part, _ = ground_truth(scene, obs)
                masks.append(seg.segment(segmenter_view(obs, seg), spec.sentence).mask)
            finally:
                scene.close()
            assert iou(masks[-1], part) > 0.7, name
    finally:
        suite.close()
    assert max(iou(a, b) for i, a in enumerate(masks) for b in masks[i + 1:]) < 0.05
    assert seg._encoder.loads == 0


def test_far_side_pixels_of_a_bleeding_mask_are_dropped(tmp_path):
    """A part mask that bleeds past a part's silhouette onto the farther background loses the background ring (the
    ``far_side_m`` cleanup; the tracked body keeps it); with 0 it keeps everything."""
    from scipy import ndimage

    near = np.zeros((48, 64), bool)
    near[4:44, 4:60] = True                                   # the part: most of the image, nearer
    depth = np.where(near, 1.2, 1.5).astype(np.float32)
    rgb = np.full((48, 64, 3), 90, np.uint8)
    ring = ndimage.binary_dilation(near) & ~near              # background pixels touching the part
    folder = str(_checkpoint(tmp_path, head_bias=5.0))       # an all-true mask
    cleaned = TextSegSegmenter(TextSegParams(checkpoint=folder)).predict(rgb, depth, SENTENCE)
    assert not (cleaned.part & ring).any() and cleaned.part[near].all() and cleaned.track.all()
    kept = TextSegSegmenter(TextSegParams(checkpoint=folder, far_side_m=0)).predict(rgb, depth, SENTENCE)
    assert kept.part.all()
