"""The cases of the bad-input battery (``scripts/bad_inputs.py``): what to feed partflow, and how to tell it went wrong.

A :class:`Case` is one malformed (or, for ``expected="valid"``, one awkward but valid) input: a command line run as a
subprocess, with ``{name}`` placeholders the runner fills in (:data:`PLACEHOLDERS`), an optional ``setup`` that writes
the case's files into its own scratch folder, and an optional ``check`` that reads what the command left there and
says what is wrong with it (a typo'd key that vanished from config.toml, a pickle that was executed...).

Parameter cases are generated from the registry's parameter dataclasses (:func:`param_cases`): every backend and option
section gets an unknown key and a wrong type, and every numeric field an out-of-range value (NaN for a float, -4 for an
int: no partflow parameter means anything by a negative count, size, seed or tolerance).

Fixtures (:data:`FIXTURES`) are built once per battery with the CLI under test: a tiny testscene dataset and one short
Meta-World eval, from which the corrupt files are derived.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import shutil
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

Check = Callable[[Path], "str | None"]
Setup = Callable[[Path, "Paths"], None]

PLACEHOLDERS = ("pf", "py", "tmp", "fx", "ts", "mw", "ds", "cwd")
"""{pf}: the CLI under test; {py}: its Python; {tmp}: the case's scratch folder; {fx}: the fixtures folder; {ts}, {mw}:
examples/testscene.toml and examples/metaworld-oracle.toml of the checkout; {ds}: the clean testscene dataset;
{cwd}: the checkout."""


@dataclass(frozen=True)
class Paths:
    """Where a case's setup finds the checkout and the fixtures."""

    cwd: Path
    fx: Path

    @property
    def ds(self) -> Path:
        return self.fx / "ds"

    @property
    def mw_eval(self) -> Path:
        return self.fx / "mw_eval"


@dataclass(frozen=True)
class Case:
    """One input of the battery."""

    id: str
    group: str
    argv: tuple[str, ...]
    expected: Literal["error", "valid", "repair"] = "error"
    setup: Setup | None = None
    check: Check | None = None
    needs: tuple[str, ...] = ()
    timeout: float = 120.0
    note: str = ""


# ----------------------------------------------------------------------------------------------------------------------
# command lines

PF = "{pf}"
TS_PLAN = (PF, "plan", "--config", "{ts}", "--out", "{tmp}/out")
MW_RUN = (PF, "run", "--config", "{mw}", "--set", "run.task=faucet-open", "--set", "suite.max_steps=40",
          "--out", "{tmp}/out")
MW_EVAL_ARGS = ("--tasks", "faucet-open", "--cameras", "corner", "--seeds", "0", "--set", "suite.max_steps=60",
                "--no-progress")
MW_EVAL = (PF, "eval", "--config", "{mw}", *MW_EVAL_ARGS, "--out", "{tmp}/out")
TS_RECORD = (PF, "record", "--suite", "testscene", "--tasks", "hinge", "--cameras", "front", "--seeds", "0",
             "--frames", "4", "--no-progress", "--out", "{tmp}/out")
TRAIN_GOAL = (PF, "train-goal", "--data", "{ds}", "--steps", "1", "--batch-size", "2", "--no-progress")
TRAIN = (PF, "train", "--config", "plugins/videomodel/configs/train-regression.toml", "--data", "{ds}", "--steps", "1",
         "--no-progress")
REPORT = (PF, "video-report", "--config", "{ts}", "--tasks", "hinge", "--cameras", "front", "--no-progress",
          "--out", "{tmp}/out")

API_SNIPPET = """\
import json, sys
from partflow.config import resolve_config
from partflow.errors import PartflowError
from partflow.plugins import load_plugins
try:
    registry = load_plugins().registry
    config = resolve_config(json.loads(sys.argv[1]), registry, source="bad-inputs")
    for role in config.backends:
        config.build(registry, role)
except PartflowError as exc:
    print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
    sys.exit(2)
print("accepted")
"""
"""Resolve a raw config through the public API and build every configured backend, reporting like the CLI does."""

IMPORT_SNIPPET = "import partflow, partflow_opencv, partflow_sawyer; print(partflow.__file__); " \
                 "print(partflow_opencv.__file__); print(partflow_sawyer.__file__)"


def api(raw: dict[str, Any]) -> tuple[str, ...]:
    """A ``python -c`` case that resolves and builds ``raw`` (NaN survives: Python's json reads and writes it)."""
    return ("{py}", "-c", API_SNIPPET, json.dumps(raw))


# Parameters a backend cannot be built without (the validity of the others is what a case tests).
REQUIRED: dict[tuple[str, str], dict[str, Any]] = {
    ("video_generator", "retrieval"): {"data": "{ds}"},
    ("video_generator", "regression"): {"checkpoint": "{cwd}/checkpoints/metaworld-regression"},
    ("video_generator", "diffusion"): {"checkpoint": "{cwd}/checkpoints/metaworld-diffusion"},
    ("video_generator", "goal-retrieval"): {"checkpoint": "{cwd}/checkpoints/metaworld-goal", "data": "{ds}"},
}


def _needs(role: str, name: str) -> tuple[str, ...]:
    return ("ds",) if "{ds}" in json.dumps(REQUIRED.get((role, name), {})) else ()


# ----------------------------------------------------------------------------------------------------------------------
# setups and checks


def write(name: str, text: str | bytes) -> Setup:
    """A setup that writes ``text`` to ``{tmp}/name``."""
    def setup(tmp: Path, paths: Paths) -> None:
        path = tmp / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
    return setup


def testscene_config(extra: str = "", top: str = "") -> str:
    """examples/testscene.toml's essentials plus ``extra`` TOML (``top``: top-level keys, before the first table)."""
    return (top + '[suite]\nname = "testscene"\nnum_frames = 8\n[run]\ntask = "hinge"\n[segmenter]\nname = "sim-mask"\n'
            '[video_generator]\nname = "oracle-rollout"\nnum_frames = 8\n' + extra)


def config_lacks(text: str) -> Check:
    """The resolved config.toml must keep ``text`` (a key the user wrote must not silently vanish)."""
    def check(tmp: Path) -> str | None:
        path = tmp / "out" / "config.toml"
        if path.is_file() and text not in path.read_text():
            return f"'{text}' vanished from the resolved config.toml"
        return None
    return check


def copy_dataset(truncate: str | None = None, size: int = 20000, replace: bytes | None = None) -> Setup:
    """``{tmp}/ds``: the fixture dataset, with one clip truncated to ``size`` bytes or replaced."""
    def setup(tmp: Path, paths: Paths) -> None:
        shutil.copytree(paths.ds, tmp / "ds")
        if truncate:
            with open(tmp / "ds" / truncate, "r+b") as f:
                f.truncate(size)
        if replace is not None:
            (tmp / "ds" / "hinge/front/seed_00000.h5").write_bytes(replace)
    return setup


def copy_checkpoint(name: str, truncate: str | None = None, text: tuple[str, str] | None = None,
                    remove: str | None = None) -> Setup:
    """``{tmp}/ckpt``: a shipped checkpoint folder, with one file truncated to half, rewritten or removed."""
    def setup(tmp: Path, paths: Paths) -> None:
        shutil.copytree(paths.cwd / "checkpoints" / name, tmp / "ckpt")
        if truncate:
            path = tmp / "ckpt" / truncate
            with open(path, "r+b") as f:
                f.truncate(path.stat().st_size // 2)
        if text:
            (tmp / "ckpt" / text[0]).write_text(text[1])
        if remove:
            (tmp / "ckpt" / remove).unlink()
    return setup


class _Touch:
    """Unpickling this creates a marker file: proof that a loader executed a pickle."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def pickle_checkpoint(name: str) -> Setup:
    """``{tmp}/out/name``: a pickle whose loading touches ``{tmp}/PICKLE_RAN``."""
    def setup(tmp: Path, paths: Paths) -> None:
        (tmp / "out").mkdir()
        (tmp / "out" / name).write_bytes(pickle.dumps({"step": 0, "payload": _Touch(tmp / "PICKLE_RAN")}))
    return setup


def pickle_not_run(tmp: Path) -> str | None:
    return "the pickle was executed (it touched PICKLE_RAN)" if (tmp / "PICKLE_RAN").exists() else None


def results_variant(edit: Callable[[dict[str, Any]], Any] | None = None, text: str | None = None,
                    folder: str = "out") -> Setup:
    """``{tmp}/<folder>/results.json``: the fixture eval's results edited in place by ``edit`` (or ``text``)."""
    def setup(tmp: Path, paths: Paths) -> None:
        out = tmp / folder
        out.mkdir(parents=True)
        source = paths.mw_eval / "results.json"
        if text is not None:
            (out / "results.json").write_text(text)
            return
        data = json.loads(source.read_text())
        if edit:
            edit(data)  # edits in place (what it returns, e.g. a popped value, is no results file)
        (out / "results.json").write_text(json.dumps(data, indent=1))
    return setup


def _first(data: dict[str, Any]) -> dict[str, Any]:
    return data["episodes"][0]


def drop(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda data: _first(data).pop(key)


def set_key(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    return lambda data: _first(data).__setitem__(key, value)


def duplicate(data: dict[str, Any]) -> None:
    data["episodes"].append(dict(_first(data)))


def no_episode_stored(tmp: Path) -> str | None:
    """A bad input is refused before any episode: results.json must not store an episode run with it (as a failure
    or at all)."""
    path = tmp / "out" / "results.json"
    data = json.loads(path.read_text()) if path.is_file() else {}
    if isinstance(data, dict) and data.get("episodes"):
        return "results.json stores an episode run with the bad input"
    return None


def results_whole(tmp: Path) -> str | None:
    """A repaired resume: results.json again holds exactly the fixture's one episode, every record well formed."""
    path = tmp / "out" / "results.json"
    try:
        episodes = json.loads(path.read_text())["episodes"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"results.json unreadable after the resume: {exc}"
    fields = {"task": str, "camera": str, "seed": int, "success": bool}
    bad = [e for e in episodes if not isinstance(e, dict)
           or any(type(e.get(k)) is not t for k, t in fields.items())]
    if bad or len(episodes) != 1:
        return f"results.json holds {len(episodes)} episodes ({len(bad)} malformed) after the resume, expected 1"
    return None


def benchmarks_written(tmp: Path) -> str | None:
    """A repaired benchmarks run: the markdown was written."""
    return None if (tmp / "B.md").is_file() else "B.md was not written"


def clips_written(count: int) -> Check:
    def check(tmp: Path) -> str | None:
        clips = sorted((tmp / "out").glob("*/*/seed_*.h5"))
        return None if len(clips) == count else f"{len(clips)} clips written, expected {count}"
    return check


def clip_repaired(tmp: Path) -> str | None:
    """A resumed record must re-record a truncated clip (it reads as invalid), not keep it."""
    clip = tmp / "ds" / "hinge/front/seed_00000.h5"
    return "the truncated clip was kept as it was" if clip.stat().st_size <= 20000 else None


def plan_written(tmp: Path) -> str | None:
    return None if (tmp / "out" / "plan.json").is_file() else "no plan.json written"


def imports_from_cwd(cwd: Path) -> Check:
    """The sanity case: every module printed must come from the checkout under test."""
    def check(tmp: Path) -> str | None:
        lines = (tmp / "stdout.txt").read_text().split()
        wrong = [line for line in lines if not line.startswith(str(cwd))]
        return f"imported from outside {cwd}: {wrong}" if wrong or not lines else None
    return check


# ----------------------------------------------------------------------------------------------------------------------
# the generated parameter cases


def _bad_value(hint: Any) -> Any:
    """NaN for a float field, -4 for an int field, None for anything else."""
    options = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    if float in options:
        return math.nan
    if int in options and bool not in options:
        return -4
    return None


def param_cases(specs: list[dict[str, Any]], option_sections: dict[str, type]) -> list[Case]:
    """Unknown key, wrong type and an out-of-range value per numeric field, for every backend and option section.

    ``specs`` are ``(role, name, params_cls)`` dicts from the registry of the code under test.
    """
    cases: list[Case] = []
    sections = [(s["role"], s["name"], s["params"]) for s in specs]
    sections += [(section, "", cls) for section, cls in option_sections.items()]
    for role, name, cls in sections:
        base: dict[str, Any] = {"name": name, **REQUIRED.get((role, name), {})} if name else {}
        label = f"{role}.{name}" if name else role
        needs = _needs(role, name)
        cases.append(Case(f"unknown-key-{label}", "unknown-key", api({role: {**base, "bogus_key": 1}}), needs=needs))
        if cls is None:
            continue
        hints = typing.get_type_hints(cls)
        numeric = [f.name for f in dataclasses.fields(cls) if f.init and _bad_value(hints[f.name]) is not None]
        if numeric:
            cases.append(Case(f"wrong-type-{label}.{numeric[0]}", "wrong-type",
                              api({role: {**base, numeric[0]: "abc"}}), needs=needs))
        for key in numeric:
            value = _bad_value(hints[key])
            cases.append(Case(f"range-{label}.{key}={value}", "range", api({role: {**base, key: value}}),
                              needs=needs))
    return cases


# ----------------------------------------------------------------------------------------------------------------------
# the hand-written cases


def sanity_cases(cwd: Path) -> list[Case]:
    return [
        Case("sanity-imports", "sanity", ("{py}", "-c", IMPORT_SNIPPET), expected="valid", check=imports_from_cwd(cwd),
             note="the battery tests the checkout it was pointed at"),
        Case("sanity-plan", "sanity", TS_PLAN, expected="valid", check=plan_written),
    ]


ROLES_AND_CONFIG = (("segmenter", "ts"), ("video_generator", "ts"), ("tracker", "ts"), ("grasp_detector", "mw"),
                    ("embodiment", "mw"), ("suite", "ts"))


def backend_name_cases() -> list[Case]:
    cases = [Case(f"backend-unknown-{role}", "backend-name",
                  (PF, "plan", "--config", "{" + cfg + "}", "--set", f"{role}.name=nosuch", "--out", "{tmp}/out"))
             for role, cfg in ROLES_AND_CONFIG]
    cases += [
        Case("backend-typo-lucas-kanad", "backend-name", (*TS_PLAN, "--set", "tracker.name=lucas-kanad")),
        Case("backend-name-int", "backend-name", (*TS_PLAN, "--set", "tracker.name=3")),
        Case("backend-name-empty", "backend-name", (*TS_PLAN, "--set", "tracker.name=")),
        Case("record-suite-unknown", "backend-name", (PF, "record", "--suite", "nosuch", "--out", "{tmp}/out")),
        Case("record-suite-not-suite", "backend-name", (PF, "record", "--suite", "oracle", "--out", "{tmp}/out")),
    ]
    return cases


def kept_table_cases() -> list[Case]:
    lk_oracle = testscene_config('[tracker]\nname = "oracle"\n[tracker.lucas-kanade]\nlevls = 3\n')
    return [
        Case("kept-typo-unselected", "kept-table", (*TS_PLAN[:3], "{tmp}/c.toml", *TS_PLAN[4:]),
             setup=write("c.toml", lk_oracle), check=config_lacks("levls"),
             note="[tracker.lucas-kanade] levls = 3 while tracker.name = oracle"),
        Case("kept-typo-selected", "kept-table", (*TS_PLAN, "--set", "tracker.lucas-kanade.levls=3")),
        Case("kept-typo-via-set-unselected", "kept-table",
             (*TS_PLAN, "--set", "tracker.name=oracle", "--set", "tracker.lucas-kanade.levls=3"),
             check=config_lacks("levls")),
        Case("kept-wrong-type-unselected", "kept-table",
             (*TS_PLAN, "--set", "tracker.name=oracle", "--set", "tracker.lucas-kanade.levels=abc"),
             check=config_lacks("abc")),
        Case("kept-unknown-backend-table", "kept-table", (*TS_PLAN, "--set", "tracker.nosuch.window=3")),
        Case("kept-table-not-table", "kept-table", (*TS_PLAN[:3], "{tmp}/c.toml", *TS_PLAN[4:]),
             setup=write("c.toml", testscene_config('[tracker]\nname = "oracle"\nlucas-kanade = 3\n'))),
        Case("direct-key-other-backend", "kept-table", (*TS_PLAN, "--set", "tracker.occlusion_tolerance_m=0.1")),
    ]


def planner_cases() -> list[Case]:
    """Out-of-range planner options and backend params through the CLI, where the plan itself would use them."""
    sets = ["planner.scene_cloud_stride=0", "planner.grasp_candidates=0", "planner.seed=-4", "planner.num_queries=inf",
            "planner.num_queries=1000000000000", "planner.reach_budget_s=nan", "planner.max_step_rotation_deg=-1",
            "planner.border_margin_px=inf", "planner.min_plan_frames=0", "planner.query_edge_margin_px=-1",
            "planner.rotation_evidence_fraction=-1", "planner.edge_threshold_m=inf", "run.seed=-4", "run.seed=1.5",
            "run.seed=true", "video_generator.num_frames=0", "video_generator.num_frames=-3",
            "video_generator.spacing=0", "tracker.window=0", "tracker.levels=-1",
            "tracker.lucas-kanade.window=1000000", "suite.num_frames=0", "suite.width=0", "suite.fovy_deg=inf",
            "suite.jitter_yaw_deg=nan", "suite.seed=-4",
            "planner.grasp_rank_offset=2"]  # a planning argument of the closed loop now, no longer a config key
    return [Case(f"plan-{text}", "planner-options", (*TS_PLAN, "--set", text), timeout=90) for text in sets]


def cli_count_cases() -> list[Case]:
    bad_seeds = ["5-1", "a", "-3", "", "0-", "1,,x", "0-100000000000"]
    cases = [
        Case("run-max-replans-neg", "cli-counts", (*MW_RUN, "--max-replans", "-1")),
        Case("run-film-every-0", "cli-counts", (*MW_RUN, "--film-every", "0")),
        Case("run-film-every-neg", "cli-counts", (*MW_RUN, "--film-every", "-5")),
        Case("eval-workers-neg", "cli-counts", (*MW_EVAL, "--workers", "-3"), check=no_episode_stored),
        Case("eval-max-replans-neg", "cli-counts", (*MW_EVAL, "--max-replans", "-2"), check=no_episode_stored),
        Case("record-frames-huge", "cli-counts", (*TS_RECORD, "--frames", "100000"), timeout=60),
        Case("record-frames-0", "cli-counts", (*TS_RECORD, "--frames", "0")),
        Case("record-frames-neg", "cli-counts", (*TS_RECORD, "--frames", "-2")),
        Case("record-frames-text", "cli-counts", (*TS_RECORD, "--frames", "many")),
        Case("train-goal-steps-0", "cli-counts", (*TRAIN_GOAL, "--steps", "0", "--out", "{tmp}/out")),
        Case("train-goal-batch-0", "cli-counts", (*TRAIN_GOAL, "--batch-size", "0", "--out", "{tmp}/out")),
        Case("train-goal-shift-neg", "cli-counts", (*TRAIN_GOAL, "--max-shift", "-1", "--out", "{tmp}/out")),
        Case("train-goal-holdout-bad", "cli-counts", (*TRAIN_GOAL, "--holdout-seeds", "a", "--out", "{tmp}/out")),
        Case("train-steps-0", "cli-counts", (*TRAIN, "--steps", "0", "--out", "{tmp}/out")),
        Case("train-steps-neg", "cli-counts", (*TRAIN, "--steps", "-5", "--out", "{tmp}/out")),
        Case("train-set-unknown", "cli-counts", (*TRAIN, "--set", "train.bogus=1", "--out", "{tmp}/out")),
        Case("train-set-lr-neg", "cli-counts", (*TRAIN, "--set", "train.lr=-1", "--out", "{tmp}/out")),
        Case("train-set-size-0", "cli-counts", (*TRAIN, "--set", "model.size=0", "--out", "{tmp}/out")),
    ]
    for text in bad_seeds:
        cases.append(Case(f"eval-seeds-{text or 'empty'}", "seeds",
                          (PF, "eval", "--config", "{mw}", "--tasks", "faucet-open", "--cameras", "corner",
                           "--set", "suite.max_steps=60", "--no-progress", f"--seeds={text}", "--out", "{tmp}/out")))
        cases.append(Case(f"record-seeds-{text or 'empty'}", "seeds",
                          (*TS_RECORD, f"--seeds={text}")))
    cases += [
        Case("record-seeds-eval-metaworld", "seeds", (PF, "record", "--suite", "metaworld", "--tasks", "faucet-open",
                                                      "--cameras", "corner", "--seeds", "3", "--out", "{tmp}/out")),
        Case("video-report-seeds-eval", "seeds", (PF, "video-report", "--config", "{mw}", "--seeds", "0-3",
                                                  "--tasks", "faucet-open", "--cameras", "corner", "--no-progress",
                                                  "--out", "{tmp}/out")),
        Case("video-report-seeds-bad", "seeds", (*REPORT, "--seeds", "9-2")),
    ]
    return cases


def episode_cases() -> list[Case]:
    return [
        Case("eval-tasks-unknown", "tasks-cameras", (*MW_EVAL, "--tasks", "faucet-open,nosuch")),
        Case("eval-cameras-unknown", "tasks-cameras", (*MW_EVAL, "--cameras", "corner,nosuch")),
        Case("record-tasks-unknown", "tasks-cameras", (*TS_RECORD, "--tasks", "hinge,nosuch")),
        Case("record-cameras-unknown", "tasks-cameras", (*TS_RECORD, "--cameras", "nosuch")),
        Case("plan-run-task-unknown", "tasks-cameras", (*TS_PLAN, "--set", "run.task=nosuch")),
        Case("plan-run-camera-unknown", "tasks-cameras", (*TS_PLAN, "--set", "run.camera=nosuch")),
        Case("video-report-task-unknown", "tasks-cameras", (*REPORT, "--tasks", "nosuch")),
        Case("video-report-camera-unknown", "tasks-cameras", (*REPORT, "--cameras", "nosuch")),
    ]


def out_cases() -> list[Case]:
    file_here = write("file", "not a folder\n")
    return [
        Case("plan-out-is-file", "out-path", (*TS_PLAN[:-1], "{tmp}/file"), setup=file_here),
        Case("plan-out-under-file", "out-path", (*TS_PLAN[:-1], "{tmp}/file/sub"), setup=file_here),
        Case("record-out-is-file", "out-path", (*TS_RECORD[:-1], "{tmp}/file"), setup=file_here),
        Case("eval-out-is-file", "out-path", (*MW_EVAL[:-1], "{tmp}/file"), setup=file_here),
        Case("train-goal-out-is-file", "out-path", (*TRAIN_GOAL, "--out", "{tmp}/file"), setup=file_here),
        Case("video-report-out-under-file", "out-path", (*REPORT[:-1], "{tmp}/file/sub"), setup=file_here),
        Case("benchmarks-out-under-file", "out-path", (PF, "benchmarks", "--results", "{cwd}/results", "--out",
                                                       "{tmp}/file/B.md"), setup=file_here),
    ]


def config_file_cases() -> list[Case]:
    plan_c = (PF, "plan", "--config", "{tmp}/c.toml", "--out", "{tmp}/out")
    texts = {
        "invalid-toml": "[suite\nname = testscene\n",
        "section-not-table": 'tracker = "lucas-kanade"\n',
        "planner-not-table": testscene_config(top="planner = 3\n"),
        "run-not-table": testscene_config(top="run = [1, 2]\n"),
        "tracker-no-name": testscene_config("[tracker]\nwindow = 21\n"),
        "name-not-string": testscene_config("[tracker]\nname = 3\n"),
        "name-table": testscene_config('[tracker.name]\nx = 1\n'),
        "unknown-section": testscene_config("[trackers]\nname = \"oracle\"\n"),
        "empty": "",
        "no-suite": '[tracker]\nname = "oracle"\n',
        "duplicate-key": '[suite]\nname = "testscene"\nname = "metaworld"\n',
    }
    cases = [Case(f"config-{key}", "config-file", plan_c, setup=write("c.toml", text)) for key, text in texts.items()]
    cases += [
        Case("config-missing", "config-file", (PF, "plan", "--config", "{tmp}/missing.toml", "--out", "{tmp}/out")),
        Case("config-directory", "config-file", (PF, "plan", "--config", "{tmp}", "--out", "{tmp}/out")),
        Case("config-non-utf8", "config-file", plan_c, setup=write("c.toml", b'[suite]\nname = "test\xff\xfescene"\n')),
        Case("config-binary", "config-file", plan_c, setup=write("c.toml", bytes(range(256)))),
        Case("eval-config-missing", "config-file", (PF, "eval", "--config", "{tmp}/missing.toml", "--out", "{tmp}/o")),
        Case("eval-config-non-utf8", "config-file", (PF, "eval", "--config", "{tmp}/c.toml", "--out", "{tmp}/o"),
             setup=write("c.toml", b"[suite]\nname = \"meta\xffworld\"\n")),
        Case("report-config-missing", "config-file", (*REPORT[:3], "{tmp}/missing.toml", *REPORT[4:])),
        Case("report-config-directory", "config-file", (*REPORT[:3], "{tmp}", *REPORT[4:])),
        Case("report-config-bad-override", "config-file", (*REPORT[:3], "{ts}:tracker.name", *REPORT[4:])),
        Case("train-config-missing", "config-file", (*TRAIN[:3], "{tmp}/missing.toml", *TRAIN[4:], "--out",
                                                     "{tmp}/out")),
        Case("train-config-invalid", "config-file", (*TRAIN[:3], "{tmp}/c.toml", *TRAIN[4:], "--out", "{tmp}/out"),
             setup=write("c.toml", "[model\n")),
        Case("train-config-non-utf8", "config-file", (*TRAIN[:3], "{tmp}/c.toml", *TRAIN[4:], "--out", "{tmp}/out"),
             setup=write("c.toml", b"[video_generator]\nname = \"regr\xffession\"\n")),
    ]
    return cases


def set_cases() -> list[Case]:
    texts = ["foo", "=3", "tracker.=x", ".name=x", "tracker..name=x", "tracker", "tracker.name.x=1",
             "planner.num_queries.x=1", "run.seed=[1,2]", "planner.fit_reference=sideways", "suite.num_frames=\"8\"",
             "planner.drop_depth_edges=1", "nosuch.key=1"]
    cases = [Case(f"set-{text}", "set-syntax", (*TS_PLAN, "--set", text)) for text in texts]
    cases += [
        Case("record-set-not-suite", "set-syntax", (*TS_RECORD, "--set", "tracker.name=oracle")),
        Case("record-set-malformed", "set-syntax", (*TS_RECORD, "--set", "suite")),
        Case("record-set-bad-value", "set-syntax", (*TS_RECORD, "--set", "suite.width=abc")),
        Case("train-set-malformed", "set-syntax", (*TRAIN, "--set", "=3", "--out", "{tmp}/out")),
    ]
    return cases


def comma_list_cases() -> list[Case]:
    """Valid inputs that a careless parser refuses: refusing one is a failure (``refused-valid``)."""
    return [
        Case("set-cameras-comma-list", "comma-list",
             (PF, "plan", "--config", "{mw}", "--set", "run.task=faucet-open", "--set", "suite.cameras=corner,corner4",
              "--set", "run.camera=corner4", "--out", "{tmp}/out"), expected="valid", check=plan_written),
        Case("set-cameras-toml-list", "comma-list",
             (PF, "plan", "--config", "{mw}", "--set", "run.task=faucet-open",
              "--set", 'suite.cameras=["corner","corner2"]', "--out", "{tmp}/out"), expected="valid",
             check=plan_written),
        Case("record-tasks-comma-list", "comma-list", (*TS_RECORD, "--tasks", "hinge, lift"),
             expected="valid", check=clips_written(2)),
    ]


def dataset_cases() -> list[Case]:
    retrieval = (*TS_PLAN, "--set", "video_generator.name=retrieval", "--set", "video_generator.data={tmp}/ds")
    clip = "hinge/front/seed_00000.h5"
    ds = ("ds",)
    cases = [
        Case("retrieval-truncated-clip", "dataset", retrieval, setup=copy_dataset(truncate=clip), needs=ds),
        Case("retrieval-truncated-clip-tiny", "dataset", retrieval, setup=copy_dataset(truncate=clip, size=100),
             needs=ds),
        Case("retrieval-clip-is-text", "dataset", retrieval, setup=copy_dataset(replace=b"not hdf5\n"), needs=ds),
        Case("retrieval-clip-empty", "dataset", retrieval, setup=copy_dataset(replace=b""), needs=ds),
        Case("retrieval-data-missing", "dataset", (*TS_PLAN, "--set", "video_generator.name=retrieval",
                                                   "--set", "video_generator.data={tmp}/none")),
        Case("retrieval-data-is-file", "dataset", (*TS_PLAN, "--set", "video_generator.name=retrieval",
                                                   "--set", "video_generator.data={tmp}/file"),
             setup=write("file", "x\n")),
        Case("retrieval-data-empty-folder", "dataset", (*TS_PLAN, "--set", "video_generator.name=retrieval",
                                                        "--set", "video_generator.data={tmp}/empty"),
             setup=write("empty/.keep", "")),
        Case("record-resume-truncated-clip", "dataset",
             (PF, "record", "--suite", "testscene", "--tasks", "hinge", "--cameras", "front", "--seeds", "0",
              "--frames", "8", "--no-progress", "--out", "{tmp}/ds"), expected="valid",
             setup=copy_dataset(truncate=clip), check=clip_repaired, needs=ds),
        Case("train-goal-truncated-clip", "dataset", (*TRAIN_GOAL[:3], "{tmp}/ds", *TRAIN_GOAL[4:], "--out",
                                                      "{tmp}/out"), setup=copy_dataset(truncate=clip), needs=ds),
        Case("train-truncated-clip", "dataset", (*TRAIN[:5], "{tmp}/ds", *TRAIN[6:], "--out", "{tmp}/out"),
             setup=copy_dataset(truncate=clip), needs=ds),
        Case("train-goal-data-missing", "dataset", (*TRAIN_GOAL[:3], "{tmp}/none", *TRAIN_GOAL[4:], "--out",
                                                    "{tmp}/out")),
    ]
    reg = {"video_generator": {"name": "regression", "checkpoint": "{tmp}/ckpt"}}
    goal = {"video_generator": {"name": "goal-retrieval", "checkpoint": "{tmp}/ckpt", "data": "{ds}"}}
    cases += [
        Case("regression-truncated-safetensors", "checkpoint", api(reg),
             setup=copy_checkpoint("metaworld-regression", truncate="model.safetensors")),
        Case("regression-config-json-corrupt", "checkpoint", api(reg),
             setup=copy_checkpoint("metaworld-regression", text=("config.json", "{not json"))),
        Case("regression-no-weights", "checkpoint", api(reg),
             setup=copy_checkpoint("metaworld-regression", remove="model.safetensors")),
        Case("goal-truncated-safetensors", "checkpoint", api(goal), needs=ds,
             setup=copy_checkpoint("metaworld-goal", truncate="model.safetensors")),
        Case("goal-config-json-wrong", "checkpoint", api(goal), needs=ds,
             setup=copy_checkpoint("metaworld-goal", text=("config.json", "[1, 2, 3]"))),
        Case("regression-checkpoint-missing", "checkpoint",
             api({"video_generator": {"name": "regression", "checkpoint": "{tmp}/none"}})),
        Case("train-goal-pickle-checkpoint", "checkpoint", (*TRAIN_GOAL, "--out", "{tmp}/out"), needs=ds,
             setup=pickle_checkpoint("checkpoint.pt"), check=pickle_not_run),
        Case("train-pickle-checkpoint", "checkpoint", (*TRAIN, "--out", "{tmp}/out"), needs=ds,
             setup=pickle_checkpoint("checkpoint.pt"), check=pickle_not_run, timeout=180),
    ]
    return cases


def results_cases() -> list[Case]:
    mw = ("mw_eval",)
    variants: dict[str, Setup] = {
        "missing-task": results_variant(drop("task")),
        "missing-success": results_variant(drop("success")),
        "seed-string": results_variant(set_key("seed", "0")),
        "success-string": results_variant(set_key("success", "false")),
        "duplicate-records": results_variant(duplicate),
        "corrupt-json": results_variant(text='{"episodes": [{"task": '),
        "episodes-not-list": results_variant(lambda d: d.__setitem__("episodes", {"a": 1})),
        "record-not-object": results_variant(lambda d: d["episodes"].__setitem__(0, 3)),
    }
    repairable = {"missing-task", "missing-success", "seed-string", "success-string", "duplicate-records",
                  "record-not-object"}
    cases = []
    for name, setup in variants.items():
        expected = "repair" if name in repairable else "error"
        cases.append(Case(f"eval-resume-{name}", "results", MW_EVAL, expected=expected, setup=setup, needs=mw,
                          check=results_whole if expected == "repair" else None, timeout=150))
        cases.append(Case(f"benchmarks-{name}", "results",
                          (PF, "benchmarks", "--results", "{tmp}/res", "--out", "{tmp}/B.md"), expected=expected,
                          setup=_in_folder(setup), needs=mw,
                          check=benchmarks_written if expected == "repair" else None))
    cases.append(Case("eval-planner-seed-neg", "results", (*MW_EVAL, "--set", "planner.seed=-4"),
                      check=no_episode_stored, timeout=150,
                      note="must exit non-zero, not store a failed episode"))
    return cases


def _in_folder(setup: Setup) -> Setup:
    """The same results.json placed at ``{tmp}/res/run/results.json`` (what ``partflow benchmarks`` reads)."""
    def moved(tmp: Path, paths: Paths) -> None:
        setup(tmp, paths)
        (tmp / "res").mkdir()
        (tmp / "out").rename(tmp / "res" / "run")
    return moved


# ----------------------------------------------------------------------------------------------------------------------
# fixtures and the whole battery

FIXTURES: dict[str, tuple[str, ...]] = {
    "ds": (PF, "record", "--suite", "testscene", "--tasks", "hinge", "--seeds", "0-1", "--frames", "8",
           "--no-progress", "--out", "{fx}/ds"),
    "mw_eval": (PF, "eval", "--config", "{mw}", *MW_EVAL_ARGS, "--out", "{fx}/mw_eval"),
}
"""Built once, with the CLI under test, before the cases that need them."""
FIXTURE_OUTPUT = {"ds": "ds/manifest.json", "mw_eval": "mw_eval/results.json"}


def case_needs(case: Case) -> set[str]:
    """The fixtures a case uses: those it declares, and the dataset wherever its command names {ds}."""
    return set(case.needs) | ({"ds"} if any("{ds}" in a for a in case.argv) else set())


def all_cases(cwd: Path, specs: list[dict[str, Any]], option_sections: dict[str, type]) -> list[Case]:
    """Every case, in a stable order (ids are unique)."""
    cases = [*sanity_cases(cwd), *backend_name_cases(), *param_cases(specs, option_sections), *kept_table_cases(),
             *planner_cases(), *cli_count_cases(), *episode_cases(), *out_cases(), *config_file_cases(), *set_cases(),
             *comma_list_cases(), *dataset_cases(), *results_cases()]
    ids = [c.id for c in cases]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        raise ValueError(f"duplicate case ids: {duplicates}")
    return cases
