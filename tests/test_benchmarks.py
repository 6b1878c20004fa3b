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


def test_a_warm_started_checkpoint_counts_every_training_run(tmp_path):
    import json

    run = tmp_path / "results" / "warm"
    shutil.copytree(ROOT / "results" / "metaworld-regression", run)
    checkpoint = tmp_path / "ckpt"
    checkpoint.mkdir()
    first = {"steps": 1000, "wall_time_s": 1200.0}
    second = {"steps": 300, "wall_time_s": 600.0, "warm_start": {"init_from": "a", "init_training": first}}
    (checkpoint / "config.json").write_text(json.dumps({"training": second, "data": {"clips": 165}}))
    config = json.loads((run / "config.json").read_text())
    config["video_generator"] = {"name": "diffusion", "checkpoint": str(checkpoint)}
    (run / "config.json").write_text(json.dumps(config))
    text = render(tmp_path / "results", tmp_path / "BENCHMARKS.md")
    row = next(line for line in text.splitlines() if line.startswith("| warm | diffusion |"))
    cells = [cell.strip() for cell in row.split("|")]
    assert cells[4:7] == ["1300", "165", "30.0"]
    assert cells[7] == "300 steps (10.0 min) after 1000 steps (20.0 min)"
    # a retrieval-conditioned model says so beside its backend
    (checkpoint / "config.json").write_text(json.dumps({"training": second, "model": {"reference": "retrieval"}}))
    text = render(tmp_path / "results", tmp_path / "BENCHMARKS.md")
    assert "| warm | diffusion (refines the retrieval reference) |" in text


def test_video_reports_are_listed_with_their_overall_rows(tmp_path):
    import json

    folder = tmp_path / "results" / "video-report"
    folder.mkdir(parents=True)
    overall = {"episodes": 33, "pose_cm_median": 4.25, "pose_deg_median": 7.0, "depth_cm_median": 1.5,
               "mask_iou_median": 0.61, "failed": 0.25, "generate_s_median": 0.5}
    (folder / "video_report.json").write_text(json.dumps({"seeds": [30, 31], "tasks": ["door-open"],
                                                          "summary": {"regression": {"overall": overall}}}))
    text = render(tmp_path / "results", tmp_path / "BENCHMARKS.md")
    assert "| regression | 33 | 4.2 | 7.0 | 1.5 | 0.61 | 25% | 0.50 |" in text
    assert "seeds 30-31, tasks door-open" in text


def test_plan_time_counts_every_stage_but_execution():
    from partflow.evaluation import summarise

    def episode(*plans):
        return {"task": "t", "camera": "c", "success": True, "replans": 0, "steps": 1, "plan_timings": list(plans)}

    summary = summarise([episode({"generate": 1.0, "track": 0.5, "execute": 9.0}),
                         episode({"generate": 2.0, "track": 1.0, "execute": 0.1}, {"generate": 4.0, "execute": 1.0})])
    assert summary["median_plan_s"] == 3.0                   # plans of 1.5, 3.0 and 4.0 s
    assert summary["median_planning_overhead_s"] == 0.5      # 0.5, 1.0 and 0.0 s without generate


def test_the_cross_embodiment_table_sits_beside_the_papers_real_world_table(tmp_path):
    import json

    for embodiment in ("panda", "sawyer"):
        run = tmp_path / "results" / f"tabletop-{embodiment}"
        episodes = [{"task": t, "camera": "front", "seed": 0, "success": t != "pour", "replans": 0, "steps": 10,
                     "timings": {"grasp": 0.1}} for t in ("open-door", "open-drawer", "pick-place", "pour")]
        run.mkdir(parents=True)
        (run / "results.json").write_text(json.dumps({
            "suite": "tabletop", "oracles": [], "episodes": episodes,
            "config": {"embodiment": {"name": embodiment}, "suite": {"name": "tabletop", "simulator": "mujoco"}}}))
    text = render(tmp_path / "results", tmp_path / "BENCHMARKS.md")
    table = text[text.index("Cross-embodiment table"):]
    assert "| panda | mujoco | tabletop-panda |" in table and "| sawyer | mujoco | tabletop-sawyer |" in table
    # the paper's tasks first (open-drawer, pour, pick-place), then open-door, which it has not, nor an overall
    assert "| paper Table IV, real world, LEAP hand (published) | - | - | 80.0 | 50.0 | 90.0 | - | - |" in table
    assert "| BC, paper Table IV, real world (published) | - | - | 20.0 | 0.0 | 60.0 | - | - |" in table


def test_a_results_table_shows_a_paper_row_without_an_overall_as_a_dash():
    from partflow.evaluation import render_markdown, summarise
    from partflow.references import TABLETOP_REFERENCES

    episodes = [{"task": t, "camera": "front", "seed": 0, "success": True, "replans": 0, "steps": 10,
                 "timings": {"grasp": 0.1}} for t in ("open-drawer", "pour", "pick-place", "open-door")]
    results = {"suite": "tabletop", "oracles": [], "episodes": episodes, "max_replans": 10}
    text = render_markdown(results, summarise(episodes), TABLETOP_REFERENCES, "run")
    assert "| paper Table IV, real world, LEAP hand (published) | 80.0 | 50.0 | 90.0 | - | - | |" in text
    assert "nan" not in text


def test_failed_episodes_are_counted_by_how_they_ended(tmp_path):
    from partflow.evaluation import write_outputs
    from partflow.failures import ERROR, failure_counts

    def episode(task, success, outcomes, status=None):
        return {"task": task, "camera": "front", "seed": len(outcomes), "success": success, "replans": 0, "steps": 9,
                "timings": {"grasp": 0.1}, "attempts": [{"outcome": o} for o in outcomes],
                **({"status": status} if status else {})}

    episodes = [episode("pour", True, ["plan finished"]), episode("pour", False, ["stalled", "step budget"]),
                episode("pour", False, ["stalled"]), episode("open-door", False, ["stalled", "stalled", "stalled"]),
                episode("open-door", False, [], status="error")]
    counts = failure_counts(episodes)
    assert counts["pour"] == {"step budget": 1, "stalled": 1} and counts["open-door"] == {"stalled": 1, ERROR: 1}
    write_outputs(tmp_path, {"suite": "tabletop", "oracles": [], "episodes": episodes, "max_replans": 10})
    text = (tmp_path / "results.md").read_text()
    assert "| ending | pour | open-door | all |" in text  # the tasks it ran, the paper's order first
    lines = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| ")}
    assert lines["stalled"].replace(" ", "") == "|stalled|1|1|2|"
    assert lines[ERROR].replace(" ", "") == f"|{ERROR.replace(' ', '')}|0|1|1|"
    assert (tmp_path / "failures.png").stat().st_size > 1000


def test_the_kitchen_overall_leaves_the_knob_out_as_the_papers_table_ii_does(tmp_path):
    import json

    from partflow.evaluation import summarise

    tasks = ("sliding-door", "turning-light-on", "opening-door", "turning-knob", "opening-microwave")
    episodes = [{"task": t, "camera": c, "seed": s, "success": t != "turning-knob" and (t, c) != ("opening-door", "left"),
                 "replans": 0, "steps": 10, "timings": {"grasp": 0.1}}
                for t in tasks for c in ("front-left", "left") for s in (0, 1)]
    summary = summarise(episodes, ("turning-knob",))
    assert summary["overall"] == 70.0                         # 7 of the 10 task-camera cells succeed
    assert summary["overall_without"] == 87.5                 # 7 of the 8 cells without the knob
    assert summarise(episodes)["overall_without"] is None     # no protocol named: no second overall
    run = tmp_path / "results" / "kitchen-oracle"
    run.mkdir(parents=True)
    (run / "results.json").write_text(json.dumps({"suite": "kitchen", "oracles": [], "episodes": episodes}))
    text = render(tmp_path / "results", tmp_path / "BENCHMARKS.md")
    assert "| overall | overall without turning-knob |" in text
    assert "| **70.0** | **87.5** |" in text
    assert "| paper Table II/III (full) (published) | - | 82.0 | 60.0 | 90.5 | 58.2 | 76.1 | 73.4 | 77.2 |" in text
