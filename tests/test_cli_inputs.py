"""The CLI refuses bad inputs with a named error and exit code 2, never a traceback: planner options out of range,
negative counts, an --out that is (or sits under) a file, record --frames beyond memory."""

from __future__ import annotations

from pathlib import Path

import pytest

from partflow import dataset
from partflow.cli import main
from partflow.errors import ConfigError
from partflow.paths import prepare_out_dir

ROOT = Path(__file__).resolve().parents[1]
TESTSCENE = str(ROOT / "examples" / "testscene.toml")
TRAIN = str(ROOT / "plugins" / "videomodel" / "configs" / "train-regression.toml")


@pytest.mark.parametrize(("override", "key"), [
    ("planner.scene_cloud_stride=0", "planner.scene_cloud_stride"),
    ("planner.grasp_candidates=0", "planner.grasp_candidates"),
    ("planner.seed=-4", "planner.seed"),
])
def test_plan_refuses_a_bad_planner_option_naming_the_key(tmp_path, capsys, override, key):
    rc = main(["plan", "--config", TESTSCENE, "--set", override, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"ConfigError: {key}" in err and "Traceback" not in err


@pytest.mark.parametrize(("argv", "option"), [
    (["run", "--config", TESTSCENE, "--max-replans", "-1"], "--max-replans"),
    (["run", "--config", TESTSCENE, "--film-every", "0"], "--film-every"),
    (["eval", "--config", TESTSCENE, "--workers", "-3"], "--workers"),
    (["eval", "--config", TESTSCENE, "--max-replans", "-2"], "--max-replans"),
    (["record", "--suite", "testscene", "--frames", "0"], "--frames"),
    (["train", "--config", TRAIN, "--data", "d", "--steps", "0"], "--steps"),
    (["train-goal", "--data", "d", "--batch-size", "0"], "--batch-size"),
    (["train-goal", "--data", "d", "--steps", "-5"], "--steps"),
])
def test_counts_are_checked_by_argparse(tmp_path, capsys, argv, option):
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and "Traceback" not in err


COMMANDS = {
    "plan": ["plan", "--config", TESTSCENE],
    "run": ["run", "--config", TESTSCENE],
    "eval": ["eval", "--config", TESTSCENE],
    "record": ["record", "--suite", "testscene"],
    "train": ["train", "--config", TRAIN, "--data", "nowhere"],
    "train-goal": ["train-goal", "--data", "nowhere"],
    "video-report": ["video-report", "--config", TESTSCENE],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_out_command_refuses_a_file_as_out(tmp_path, capsys, command):
    if command in ("train", "train-goal"):
        import partflow_videomodel  # noqa: F401
    taken = tmp_path / "results.txt"
    taken.write_text("not a folder")
    assert main([*COMMANDS[command], "--out", str(taken)]) == 2
    err = capsys.readouterr().err
    assert "is an existing file, not a directory" in err and "Traceback" not in err
    assert taken.read_text() == "not a folder"
    assert main([*COMMANDS[command], "--out", str(taken / "sub")]) == 2
    assert f"lies under {taken}, which is a file" in capsys.readouterr().err


def test_prepare_out_dir_creates_the_folder_and_names_permission_errors(tmp_path, monkeypatch):
    out = prepare_out_dir(tmp_path / "a" / "b")
    assert out.is_dir()

    def denied(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", denied)
    with pytest.raises(ConfigError, match=r"cannot be created \(permission denied\)"):
        prepare_out_dir(tmp_path / "c")


def test_record_refuses_frames_beyond_memory_before_rendering(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(dataset, "available_memory_bytes", lambda: 2**30)  # 1 GiB: the limit is 0.5 GiB
    out = tmp_path / "clips"
    assert main(["record", "--suite", "testscene", "--frames", "100000", "--no-progress", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--frames 100000 needs about 85.8 GiB for one 320x240 clip" in err
    assert "limit of 0.5 GiB" in err and "Traceback" not in err
    assert not list(out.rglob("*.h5"))


def test_record_memory_estimate():
    from partflow_testscene.params import TestSceneParams

    params = TestSceneParams(width=320, height=240)
    assert dataset.check_record_memory(16, params, available=2**34) == 17 * 320 * 240 * dataset.CLIP_BYTES_PER_PIXEL
    with pytest.raises(ConfigError, match=r"use --frames \d+ or fewer"):
        dataset.check_record_memory(100_000, params, available=2**34)
    assert dataset.available_memory_bytes() > 0


@pytest.mark.parametrize("seeds", ["0-100000000000", "4294967296", "0-4294967296"])
def test_a_seed_list_too_long_or_beyond_32_bits_is_refused_before_it_is_expanded(seeds, tmp_path, capsys):
    rc = main(["eval", "--config", TESTSCENE, "--seeds", seeds, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "ConfigError: bad seed list" in err and "at most 100000" in err, err


def test_the_planner_refuses_a_query_count_it_could_not_sample(tmp_path, capsys):
    rc = main(["plan", "--config", TESTSCENE, "--set", "planner.num_queries=1000000000000", "--out", str(tmp_path)])
    assert rc == 2 and "ConfigError: planner.num_queries" in capsys.readouterr().err


def test_a_train_config_that_is_not_utf8_is_a_named_error(tmp_path, capsys):
    config = tmp_path / "train.toml"
    config.write_bytes(b'[video_generator]\nname = "regression"\n# \xff\xfe\n')
    rc = main(["train", "--config", str(config), "--data", str(tmp_path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "ConfigError" in err and "UTF-8" in err and "Traceback" not in err, err


def _results(folder: Path, episodes: list) -> None:
    import json

    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps({"suite": "metaworld", "oracles": [], "episodes": episodes}))


def test_benchmarks_leaves_out_broken_records_with_a_warning(tmp_path, capsys):
    good = {"task": "door-open", "camera": "corner", "seed": 0, "success": True, "replans": 0, "steps": 50}
    _results(tmp_path / "res" / "run", [good, {**good, "seed": "1"}, dict(good), {"camera": "corner"}, 3])
    rc = main(["benchmarks", "--results", str(tmp_path / "res"), "--out", str(tmp_path / "B.md")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert err.count("left out record") == 4 and "duplicate" in err and "not an integer" in err
    assert "| 1 (1-1) |" in (tmp_path / "B.md").read_text(), "only the one good record is counted"


def test_benchmarks_refuses_an_out_under_a_file(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    _results(tmp_path / "res" / "run", [])
    rc = main(["benchmarks", "--results", str(tmp_path / "res"), "--out", str(tmp_path / "file" / "B.md")])
    assert rc == 2 and "which is a file" in capsys.readouterr().err
