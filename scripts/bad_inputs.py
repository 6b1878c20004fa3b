"""The bad-input battery: run partflow on malformed inputs, classify how each ended, write the counts.

    .venv/bin/python scripts/bad_inputs.py --out results/bad-inputs/after
    .venv/bin/python scripts/bad_inputs.py --before-tree /tmp/pf-before --out results/bad-inputs/before

Each case (scripts/bad_inputs_cases.py) runs as a subprocess, the CLI or a ``python -c`` snippet through the public
API, in its own scratch folder, with a timeout. Classes:

* ``named``: exit code != 0 and a one-line ``error: <Name>Error: ...`` (or argparse's ``error:`` line) on stderr;
* ``traceback``: "Traceback" or "Exception ignored" on stderr (whatever the exit code);
* ``silent``: exit 0 although the input is bad, or the case's own check of the outputs failed;
* ``timeout``: the case ran past its timeout;
* ``crash``: exit code != 0 without a named error or a traceback (a signal, a bare message);
* for the valid inputs of the battery: ``ok`` (accepted, outputs right) or ``refused-valid``;
* for a broken record of a results file (``expected="repair"``) a named error, or ``repaired``: exit 0 with a warning
  that names the dropped record, and the case's check of the repaired outputs passes.

``--before-tree DIR`` tests another checkout of partflow with this venv: DIR and each DIR/plugins/* and
DIR/embodiments/* folder go first on PYTHONPATH (the venv's editable installs point at /work/main), for this process
(which reads the registry's parameter dataclasses) and for every case; the ``sanity-imports`` case proves it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bad_inputs_cases as cases_mod  # noqa: E402 - the case list lives beside this script
from bad_inputs_cases import FIXTURE_OUTPUT, FIXTURES, Case, Paths, case_needs  # noqa: E402

NAMED = re.compile(r"^(error: [A-Za-z_][\w.]*Error: .+|[\w.\- ]+: error: .+)$", re.MULTILINE)
"""partflow's own ``error: ConfigError: ...`` line, or argparse's ``partflow eval: error: ...`` usage line."""
BROKEN = ("Traceback", "Exception ignored")
EXIT_NOISE = re.compile(r"^Exception ignored in: .*\n(?:Traceback \(most recent call last\):\n(?:[ \t].*\n)*)?"
                        r"(?:\S.*\n?)?", re.MULTILINE)
"""One "Exception ignored in: ..." block: its header, its traceback and the exception's line."""
REPAIRED = re.compile(r"^warning: .*(dropped|left out) record", re.MULTILINE)
"""The warning of a command that repaired a bad results file: it says which record it dropped and why."""
GOOD = ("named", "repaired", "ok")
CLASSES = ("named", "repaired", "ok", "traceback", "silent", "timeout", "crash", "refused-valid")


@dataclass
class Outcome:
    """How one case ended."""

    id: str
    group: str
    command: list[str]
    expected: str
    cls: str
    exit_code: int | None
    last_stderr: str
    reason: str
    seconds: float
    without_exit_noise: str = ""
    """The class once "Exception ignored in ..." blocks (a __del__ failing at interpreter exit) are left out: what
    the command itself did with the input."""
    last_stderr_without_exit_noise: str = ""

    def to_dict(self) -> dict:
        return {"id": self.id, "group": self.group, "command": self.command, "expected": self.expected,
                "class": self.cls, "exit_code": self.exit_code, "last_stderr_line": self.last_stderr,
                "check": self.reason, "seconds": round(self.seconds, 1),
                "class_without_exit_noise": self.without_exit_noise,
                "last_stderr_line_without_exit_noise": self.last_stderr_without_exit_noise}


def tree_pythonpath(tree: Path) -> list[str]:
    """The source folders of a partflow checkout: the core, then every plugin and embodiment distribution."""
    folders = [tree, *sorted((tree / "plugins").glob("*/")), *sorted((tree / "embodiments").glob("*/"))]
    return [str(f) for f in folders if f.is_dir()]


def substitute(text: str, values: dict[str, str]) -> str:
    """Fill ``{name}`` placeholders (plain replacement, so the JSON of API cases keeps its braces)."""
    for key, value in values.items():
        text = text.replace("{" + key + "}", value)
    return text


def last_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1].strip()[:400] if lines else ""


def classify(case: Case, code: int | None, stderr: str, timed_out: bool, reason: str | None) -> str:
    """The class of one finished case (see the module docstring)."""
    if timed_out:
        return "timeout"
    if any(marker in stderr for marker in BROKEN):
        return "traceback"
    if case.expected == "valid":
        if code == 0:
            return "silent" if reason else "ok"
        return "refused-valid"
    if case.expected == "repair" and code == 0:
        return "repaired" if not reason and REPAIRED.search(stderr) else "silent"
    if reason:
        return "silent"
    if code == 0:
        return "silent"
    return "named" if NAMED.search(stderr) else "crash"


def run_command(argv: list[str], cwd: Path, env: dict[str, str], timeout: float, stdout_path: Path
                ) -> tuple[int | None, str, bool]:
    """Run one command in its own process group; a timeout kills the whole group."""
    with open(stdout_path, "w") as out:
        proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=subprocess.PIPE, text=True,
                                errors="replace", start_new_session=True)
        try:
            _, stderr = proc.communicate(timeout=timeout)
            return proc.returncode, stderr, False
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            _, stderr = proc.communicate()
            return None, stderr, True


class Battery:
    """The runner: fixtures, then every case in parallel (``jobs`` processes at most)."""

    def __init__(self, partflow: Path, python: Path, cwd: Path, env: dict[str, str], scratch: Path) -> None:
        self.partflow, self.python, self.cwd, self.env, self.scratch = partflow, python, cwd, env, scratch
        self.paths = Paths(cwd=cwd, fx=scratch / "fixtures")
        self.values = {"pf": str(partflow), "py": str(python), "fx": str(self.paths.fx), "cwd": str(cwd),
                       "ts": str(cwd / "examples/testscene.toml"), "mw": str(cwd / "examples/metaworld-oracle.toml"),
                       "ds": str(self.paths.ds)}
        self.broken_fixtures: dict[str, str] = {}

    def build_fixtures(self, names: set[str]) -> None:
        self.paths.fx.mkdir(parents=True, exist_ok=True)
        for name in sorted(names):
            argv = [substitute(a, self.values) for a in FIXTURES[name]]
            print(f"fixture {name}: {' '.join(argv)}", file=sys.stderr, flush=True)
            code, stderr, timed_out = run_command(argv, self.cwd, self.env, 600, self.paths.fx / f"{name}.stdout")
            if not (self.paths.fx / FIXTURE_OUTPUT[name]).is_file():
                self.broken_fixtures[name] = f"fixture {name} failed (exit {code}): {last_line(stderr)}"
                print(self.broken_fixtures[name], file=sys.stderr, flush=True)

    def run(self, case: Case) -> Outcome:
        tmp = self.scratch / "cases" / case.id.replace("/", "_")
        tmp.mkdir(parents=True)
        values = {**self.values, "tmp": str(tmp)}
        argv = [substitute(a, values) for a in case.argv]
        broken = [self.broken_fixtures[n] for n in case_needs(case) if n in self.broken_fixtures]
        if broken:
            return Outcome(case.id, case.group, argv, case.expected, "crash", None, broken[0], "fixture", 0.0)
        start = time.perf_counter()
        try:
            if case.setup:
                case.setup(tmp, self.paths)
        except Exception as exc:  # noqa: BLE001 - a battery bug must not stop the other cases
            return Outcome(case.id, case.group, argv, case.expected, "crash", None, f"setup failed: {exc!r}",
                           "setup", 0.0)
        code, stderr, timed_out = run_command(argv, self.cwd, self.env, case.timeout, tmp / "stdout.txt")
        (tmp / "stderr.txt").write_text(stderr)
        checked = case.check and not timed_out and (code == 0 or case.expected == "error")
        try:
            reason = case.check(tmp) if checked else None
        except Exception as exc:  # noqa: BLE001 - an output the check cannot read is itself a wrong output
            reason = f"the check could not read the outputs ({type(exc).__name__}: {exc})"
        cls = classify(case, code, stderr, timed_out, reason)
        quiet = EXIT_NOISE.sub("", stderr)
        core = classify(case, code, quiet, timed_out, reason)
        return Outcome(case.id, case.group, argv, case.expected, cls, code, last_line(stderr), reason or "",
                       time.perf_counter() - start, core, last_line(quiet))


def load_cases(cwd: Path) -> list[Case]:
    """Every case, with the parameter cases generated from the registry of the code under test."""
    from partflow.plugins import load_plugins

    try:
        from partflow.config import OPTION_SECTIONS
    except ImportError:  # an older or newer core: the two option sections every version has
        from partflow.config import PlannerOptions, RunOptions
        OPTION_SECTIONS = {"planner": PlannerOptions, "run": RunOptions}
    specs = [{"role": s.role, "name": s.name, "params": s.params} for s in load_plugins().registry.specs()]
    return cases_mod.all_cases(cwd, specs, OPTION_SECTIONS)


def write_report(out: Path, outcomes: list[Outcome], meta: dict) -> None:
    """``bad_inputs.json`` (one record per case) and ``bad_inputs.md`` (counts, then every case that went wrong)."""
    from partflow.config import atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    records = [o.to_dict() for o in outcomes]
    counts = Counter(o.cls for o in outcomes)
    atomic_write_text(out / "bad_inputs.json", json.dumps({**meta, "counts": dict(counts), "cases": records},
                                                          indent=1) + "\n")
    good = sum(counts[c] for c in GOOD)
    lines = [f"# Bad-input battery: {meta['tree']}", "",
             f"`{meta['command']}`", "",
             f"{len(outcomes)} cases in {meta['wall_s']:.0f} s: **{good} handled** ({counts['named']} named errors, "
             f"{counts['repaired']} repaired with a warning, {counts['ok']} valid inputs accepted), "
             f"**{len(outcomes) - good} not** "
             f"({', '.join(f'{counts[c]} {c}' for c in CLASSES if c not in GOOD)}).", "",
             "| group | cases | " + " | ".join(CLASSES) + " |", "|---|---:|" + "---:|" * len(CLASSES)]
    groups = sorted({o.group for o in outcomes}, key=[o.group for o in outcomes].index)
    for group in [*groups, "all"]:
        chosen = [o for o in outcomes if group in ("all", o.group)]
        c = Counter(o.cls for o in chosen)
        name = "**all**" if group == "all" else group
        lines.append(f"| {name} | {len(chosen)} | " + " | ".join(str(c[k] or "") for k in CLASSES) + " |")
    noise = Counter(o.without_exit_noise for o in outcomes if o.cls == "traceback" and o.without_exit_noise != o.cls)
    if noise:
        lines += ["", f"Of the {counts['traceback']} `traceback` cases, {sum(noise.values())} show a traceback only in "
                  "an \"Exception ignored in ...\" block (a `__del__` failing at interpreter exit); without it they "
                  "would be: " + ", ".join(f"{n} {c}" for c, n in noise.most_common()) + " (column *without exit "
                  "noise* below)."]
    lines += ["", "## Cases not handled", "",
              "| case | class | without exit noise | exit | the check that failed; last stderr line (without exit noise) |",
              "|---|---|---|---:|---|"]
    for o in outcomes:
        if o.cls not in GOOD:
            text = (o.reason + "; " if o.reason else "") + (o.last_stderr_without_exit_noise or o.last_stderr)
            text = text.replace("|", "\\|").replace("\n", " ")
            code = "" if o.exit_code is None else o.exit_code
            lines.append(f"| `{o.id}` | {o.cls} | {o.without_exit_noise} | {code} | {text[:300]} |")
    atomic_write_text(out / "bad_inputs.md", "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="folder for bad_inputs.json and bad_inputs.md")
    parser.add_argument("--partflow", default=str(Path(sys.executable).parent / "partflow"),
                        help="the partflow CLI to test (default: the one beside this Python)")
    parser.add_argument("--cwd", default=None, help="the checkout to run in (default: the repository of this script)")
    parser.add_argument("--before-tree", default=None, metavar="DIR",
                        help="test the partflow sources of another checkout DIR with this venv (sets --cwd DIR and "
                             "puts DIR, DIR/plugins/* and DIR/embodiments/* first on PYTHONPATH)")
    parser.add_argument("--only", action="append", default=[], metavar="GROUP", help="run only this group (repeatable)")
    parser.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    parser.add_argument("--keep", action="store_true", help="keep the scratch folder of the cases")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")

    tree = Path(args.before_tree).resolve() if args.before_tree else None
    cwd = Path(args.cwd).resolve() if args.cwd else (tree or Path(__file__).resolve().parent.parent)
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    if tree:
        extra = tree_pythonpath(tree)
        env["PYTHONPATH"] = os.pathsep.join([*extra, *filter(None, [os.environ.get("PYTHONPATH")])])
        sys.path[:0] = extra
    partflow = Path(args.partflow).absolute()
    python = partflow.parent / "python"
    scratch = Path(tempfile.mkdtemp(prefix="bad-inputs-"))
    cases = load_cases(cwd)
    if args.only:
        cases = [c for c in cases if c.group in args.only]
    if not cases:
        parser.error(f"no case in group(s) {args.only}")

    from tqdm import tqdm

    battery = Battery(partflow, python, cwd, env, scratch)
    start = time.perf_counter()
    battery.build_fixtures({n for c in cases for n in case_needs(c)})
    outcomes: dict[str, Outcome] = {}
    with ThreadPoolExecutor(max_workers=args.jobs) as pool, tqdm(total=len(cases), desc="bad inputs") as bar:
        futures = {pool.submit(battery.run, case): case for case in cases}
        for future in as_completed(futures):
            outcome = future.result()
            outcomes[outcome.id] = outcome
            bar.set_postfix_str(f"{outcome.id}: {outcome.cls}"[:60])
            bar.update(1)
    ordered = [outcomes[c.id] for c in cases]
    shown = " ".join(["scripts/bad_inputs.py", *(argv if argv is not None else sys.argv[1:])])
    meta = {"tree": str(tree or cwd), "command": shown, "partflow": str(partflow),
            "pythonpath": env.get("PYTHONPATH", ""), "wall_s": time.perf_counter() - start}
    write_report(Path(args.out), ordered, meta)
    counts = Counter(o.cls for o in ordered)
    print(f"{len(ordered)} cases: " + ", ".join(f"{counts[c]} {c}" for c in CLASSES) + f". Outputs: {args.out}/"
          "bad_inputs.json, bad_inputs.md")
    if args.keep:
        print(f"scratch kept at {scratch}")
    else:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
