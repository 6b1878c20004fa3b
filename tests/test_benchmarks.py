"""BENCHMARKS.md is rendered from result folders, with the training facts of any learned generator they used."""

from __future__ import annotations

import shutil
from pathlib import Path

from partflow.benchmarks import render

ROOT = Path(__file__).resolve().parents[1]


def test_a_run_with_a_trained_generator_lists_its_checkpoint_and_training_time(tmp_path, monkeypatch):
    shutil.copytree(ROOT / "results" / "metaworld-regression", tmp_path / "results" / "learned")
    monkeypatch.chdir(ROOT)  # checkpoint paths in configs are relative to the repository
    text = render(tmp_path / "results", tmp_path / "BENCHMARKS.md")
    row = next(line for line in text.splitlines() if line.startswith("| learned | regression |"))
    assert "`checkpoints/metaworld-regression`" in row
    steps, clips, minutes = (cell.strip() for cell in row.split("|")[4:7])
    assert int(steps) > 0 and int(clips) > 0 and float(minutes) > 0
    assert "| [learned](" in text  # and its success row
