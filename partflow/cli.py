"""The ``partflow`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from partflow.errors import EpisodeError, PartflowError
from partflow.executors import EXECUTORS
from partflow.paths import prepare_out_dir
from partflow.plugins import PluginSet, load_plugins


def _print_failures(plugins: PluginSet) -> None:
    """Warn (on stderr) about every plugin that failed and every backend name that several distributions claim."""
    for failure in plugins.failures:
        print(f"warning: {failure}", file=sys.stderr)
    for conflict in plugins.conflict_warnings():
        print(f"warning: {conflict}", file=sys.stderr)


def cmd_backends(args: argparse.Namespace) -> int:
    plugins = load_plugins()
    _print_failures(plugins)
    listing = plugins.registry.by_role()
    if args.json:
        out = {"roles": listing, "conflicts": plugins.registry.conflicts(),
               "failures": [vars(f) for f in plugins.failures]}
        print(json.dumps(out, indent=2))
        return 0
    width = max([18, *(len(b["use"]) + 2 for backends in listing.values() for b in backends)])
    for role, backends in listing.items():
        print(f"{role}:")
        if not backends:
            print("  (none installed)")
        for b in backends:
            tag = " [ORACLE]" if b["oracle"] else ""
            source = " ".join(x for x in (b["distribution"] or b["plugin"], b["version"]) if x)
            print(f"  {b['use']:<{width}}{tag:<9} from {source}: {b['description']}")
            if b["runs_on"]:
                verb = "runs on" if role == "embodiment" else "robots meet its scenes in"
                print(f"  {'':<{width}}{'':<9} {verb}: {', '.join(b['runs_on'])}")
    _print_pairings(listing)
    return 0


def _print_pairings(listing: dict) -> None:
    """Which embodiment runs in which suite, and on which simulator (the supports both sides declare)."""
    suites = [(s["use"], set(s["runs_on"])) for s in listing.get("suite", []) if s["runs_on"]]
    rows = [(e["use"], set(e["runs_on"])) for e in listing.get("embodiment", [])]
    if not suites or not rows:
        return
    print("where embodiments run (embodiment x suite: simulators):")
    for name, supports in rows:
        cells = [f"{suite}: {', '.join(sorted(supports & offered)) or '-'}" for suite, offered in suites]
        print(f"  {name}: " + "; ".join(cells))


def _open_episode(args: argparse.Namespace):
    """Plugins, the resolved config (written to --out), the built backends and the reset scene of a plan/run."""
    from partflow.config import load_config
    from partflow.session import build_backends, open_scene

    prepare_out_dir(args.out)
    plugins = load_plugins()
    _print_failures(plugins)
    config = load_config(args.config, plugins.registry, args.set)
    out = Path(args.out)
    config.write(out)
    backends = build_backends(config, plugins.registry)
    return config, out, backends, open_scene(backends, config)


def cmd_plan(args: argparse.Namespace) -> int:
    from partflow.config import atomic_write_text
    from partflow.errors import ConfigError
    from partflow.session import plan_on_scene
    from partflow.viz import save_plan_figure

    if args.observation:
        return cmd_plan_file(args)
    if not args.config:
        raise ConfigError("partflow plan needs --config FILE (a suite's episode) or --observation FILE (an RGBD "
                          "observation file, docs/observation-files.md)")
    if args.task:
        raise ConfigError("--task goes with --observation; on a suite, pick the task with --set run.task=NAME")
    config, out, backends, scene = _open_episode(args)
    try:
        plan, observation = plan_on_scene(backends, config, scene)
        record = plan.to_dict()
        record.update({"suite": config.backends["suite"].name, "scene_task": config.run.task or scene.task,
                       "camera": observation.camera, "seed": config.run.seed, "oracles": config.oracles(),
                       "hybrids": backends.hybrids()})
        atomic_write_text(out / "plan.json", json.dumps(record, indent=2) + "\n")
        save_plan_figure(plan, out / "plan.png")
    finally:
        scene.close()
    status = "reliable" if plan.reliable else "UNRELIABLE: " + "; ".join(plan.warnings)
    timings = ", ".join(f"{k} {v:.3f}s" for k, v in plan.timings.items())
    print(f"plan written to {out}/plan.json and {out}/plan.png ({status})\nstage times: {timings}")
    return 0


def cmd_plan_file(args: argparse.Namespace) -> int:
    """``partflow plan --observation FILE --task "..."``: plan on an observation file, no suite (docs/observation-files.md)."""
    from partflow.config import atomic_write_text, load_config_file
    from partflow.file_planning import file_config, plan_from_file, plan_record, plan_task
    from partflow.observation_files import read_observation_file
    from partflow.session import build_backends
    from partflow.viz import save_plan_figure

    item = read_observation_file(args.observation)  # before the out folder: a bad file leaves nothing behind
    task = plan_task(item, args.task)
    plugins = load_plugins()
    _print_failures(plugins)
    raw = load_config_file(args.config) if args.config else None
    config = file_config(raw, args.observation, plugins.registry, args.set, source=args.config or "")
    prepare_out_dir(args.out)
    out = Path(args.out)
    config.write(out)
    backends = build_backends(config, plugins.registry)
    plan = plan_from_file(backends, config, item, task)
    atomic_write_text(out / "plan.json", json.dumps(plan_record(plan, config, backends, item), indent=2) + "\n")
    save_plan_figure(plan, out / "plan.png", title=f"{task} / {Path(args.observation).name}")
    status = "reliable" if plan.reliable else "UNRELIABLE: " + "; ".join(plan.warnings)
    timings = ", ".join(f"{k} {v:.3f}s" for k, v in plan.timings.items())
    print(f"plan written to {out}/plan.json and {out}/plan.png ({status})\nstage times: {timings}")
    return 0


def _split(text: str) -> list[str] | None:
    return [t.strip() for t in text.split(",") if t.strip()] or None


def cmd_eval(args: argparse.Namespace) -> int:
    from partflow.config import load_config_file, resolve_config
    from partflow.evaluation import evaluate, parse_seeds

    prepare_out_dir(args.out)
    plugins = load_plugins()
    _print_failures(plugins)
    raw = load_config_file(args.config)
    config = resolve_config(raw, plugins.registry, args.set, source=args.config)
    summary = evaluate(config, raw, _split(args.tasks), _split(args.cameras), parse_seeds(args.seeds), Path(args.out),
                       max_replans=args.max_replans, workers=args.workers, progress=not args.no_progress,
                       keep_going=args.keep_going, executor=args.executor, address=args.address or None)
    print(f"{summary['successes']}/{summary['episodes']} episodes succeeded; overall {summary['overall']:.1f}% "
          f"(mean of task-camera rates). Outputs: {args.out}/results.json, results.md, success.png")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from partflow.config import parse_override, resolve_config
    from partflow.dataset import check_record_memory, check_seeds, record
    from partflow.errors import ConfigError
    from partflow.evaluation import parse_seeds

    seeds = parse_seeds(args.seeds)
    check_seeds(args.suite, seeds)  # before the (slow) suite is built
    for text in args.set:
        if parse_override(text)[0] != "suite":
            raise ConfigError(f"override {text!r}: partflow record takes only suite.key=value overrides")
    prepare_out_dir(args.out)  # after the cheap checks: a refused command leaves no folder behind
    plugins = load_plugins()
    _print_failures(plugins)
    config = resolve_config({"suite": {"name": args.suite}}, plugins.registry, args.set, source="partflow record")
    check_record_memory(args.frames, config.backends["suite"].params)  # before a clip too big for memory is rendered
    suite = config.build(plugins.registry, "suite")
    try:
        summary = record(suite, Path(args.out), tasks=_split(args.tasks), cameras=_split(args.cameras), seeds=seeds,
                         num_frames=args.frames, suite_name=config.backends["suite"].name,
                         progress=not args.no_progress)
    finally:
        suite.close()
    if summary.failed:
        names = ", ".join(p.relative_to(Path(args.out)).as_posix() for p in summary.failed)
        print(f"the scripted expert failed in {len(summary.failed)} episode(s), recorded as no demonstration "
              f"('expert-failed' in the manifest): {names}")
    print(f"{len(summary.recorded)} clips recorded, {len(summary.skipped)} skipped (already valid) in "
          f"{summary.wall_time_s:.1f} s. Outputs: {args.out}/<task>/<camera>/seed_NNNNN.h5, {summary.manifest}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from partflow.closed_loop import run_episode
    from partflow.config import atomic_write_text
    from partflow.viz import ExecutionRecorder, save_plan_figure

    config, out, backends, scene = _open_episode(args)
    camera = config.run.camera or scene.cameras[0]
    task = config.run.task or backends.suite.tasks[0]
    recorder = ExecutionRecorder(scene, camera, every=args.film_every)
    try:
        result = run_episode(backends, config, scene, task, camera, config.run.seed, max_replans=args.max_replans,
                             on_step=recorder.on_step, on_plan=lambda k, plan: save_plan_figure(plan, out / f"plan_{k}.png",
                                                                     title=f"{task} / {camera} / seed {config.run.seed}"
                                                                           f": plan {k}"))
        film = recorder.save(out / "execution.png", title=f"{task} / {camera} / seed {config.run.seed}: "
                                                        f"{'SUCCESS' if result.success else 'failure'}")
    finally:
        recorder.detach()
        scene.close()
    record = {**result.to_dict(), "oracles": config.oracles(), "hybrids": backends.hybrids(),
              "backends": backends.provenance()}
    atomic_write_text(out / "episode.json", json.dumps(record, indent=2) + "\n")
    if result.status == "error":
        print(f"error: {task} / {camera} / seed {config.run.seed} stopped on a backend error (not a robot failure): "
              f"{result.error['message']}. Wrote {out}/episode.json", file=sys.stderr)
        return 1
    print(f"{task} / {camera} / seed {config.run.seed}: {'SUCCESS' if result.success else 'FAILURE'} after "
          f"{result.replans} replans and {result.steps} env steps. Wrote {out}/episode.json, {out}/plan_*.png"
          + (f", {film}" if film else ""))
    return 0


def cmd_train_goal(args: argparse.Namespace) -> int:
    from partflow.errors import ConfigError
    from partflow.evaluation import parse_seeds

    try:
        from partflow_videomodel.goal_train import train_goal
    except ImportError as exc:
        raise ConfigError(f"partflow train-goal needs the partflow-videomodel plugin ({exc}); install it with "
                          f"pip install -e plugins/videomodel") from exc
    prepare_out_dir(args.out)
    if args.steps < 1 or args.batch_size < 1:
        raise ConfigError(f"--steps and --batch-size must be positive, got {args.steps} and {args.batch_size}")
    held = parse_seeds(args.holdout_seeds) if args.holdout_seeds else []
    if args.max_shift < 0:
        raise ConfigError(f"--max-shift must be 0 or more input pixels, got {args.max_shift}")
    if not args.lr > 0:
        raise ConfigError(f"--lr must be positive, got {args.lr}")
    log = train_goal(Path(args.data), Path(args.out), steps=args.steps, batch_size=args.batch_size,
                     max_shift=args.max_shift, holdout_seeds=held, lr=args.lr,
                     init=Path(args.init) if args.init else None, progress=not args.no_progress)
    out = Path(args.out)
    held_text = f"; held-out median final-position error (cm): {log['holdout']}" if "holdout" in log else ""
    if log.get("initialised_from"):
        init = log["initialised_from"]
        held_text += (f"; initialised from {init['path']} (sha256 {init['sha256'][:12]}, new tasks: "
                      f"{', '.join(init['tasks_new']) or 'none'})")
    print(f"trained the goal model for {log['steps']} steps on {log['clips']} clips ({log['wall_time_s']:.1f} s)"
          f"{held_text}. Outputs: {out}/model.safetensors, config.json, loss.png, train_log.json, checkpoint.json "
          f"(+ checkpoint-*.safetensors)"
          + (", holdout.json" if held else ""))
    return 0


def _textseg_commands():
    """The text-seg plugin's command module (plugins/textseg), or a ConfigError saying how to install it."""
    from partflow.errors import ConfigError

    try:
        from partflow_textseg import commands
    except ImportError as exc:
        raise ConfigError(f"this command needs the partflow-textseg plugin ({exc}); install it with "
                          f"pip install -c constraints.txt -e plugins/textseg") from exc
    return commands


def cmd_train_seg(args: argparse.Namespace) -> int:
    commands = _textseg_commands()
    prepare_out_dir(args.out)
    return commands.train_seg_command(args)


def cmd_seg_report(args: argparse.Namespace) -> int:
    commands = _textseg_commands()
    prepare_out_dir(args.out)
    return commands.seg_report_command(args)


def cmd_train(args: argparse.Namespace) -> int:
    from partflow.errors import ConfigError

    try:
        from partflow_videomodel.train import train
        from partflow_videomodel.trainconfig import dump_train_config, load_train_config
    except ImportError as exc:
        raise ConfigError(f"partflow train needs the partflow-videomodel plugin ({exc}); install it with "
                          f"pip install -e plugins/videomodel") from exc
    from partflow.config import atomic_write_text

    prepare_out_dir(args.out)

    config = load_train_config(args.config, args.set, args.steps)
    out = Path(args.out)
    t = config.train
    try:
        result = train(config.model, Path(args.data), out, t.steps, batch_size=t.batch_size, lr=t.lr, ema=t.ema,
                       checkpoint_every=t.checkpoint_every, device=t.device, progress=not args.no_progress,
                       crop_margin=t.crop_margin, init_from=t.init_from or None)
    except ValueError as exc:
        if isinstance(exc, PartflowError):
            raise
        raise ConfigError(str(exc)) from exc
    atomic_write_text(out / "train_config.toml", f"# resolved from {args.config}\n" + dump_train_config(config))
    resumed = f", resumed at step {result.resumed_from}" if result.resumed_from else ""
    loss = f"{result.loss_history[-1]:.4f}" if result.loss_history else "n/a"
    print(f"trained {result.config.objective} for {result.steps} steps{resumed} on {result.device} "
          f"({result.wall_time_s:.1f} s); last loss {loss}. Outputs: {out}/model.safetensors, config.json, loss.png, "
          f"train_log.json, checkpoint.json (+ checkpoint-*.safetensors)")
    return 0


def cmd_benchmarks(args: argparse.Namespace) -> int:
    from partflow.benchmarks import write_benchmarks
    from partflow.errors import ConfigError

    out, results = Path(args.out), Path(args.results)
    if out.is_dir():
        raise ConfigError(f"--out {out} is a directory; pass the markdown file to write, e.g. --out BENCHMARKS.md")
    blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ConfigError(f"--out {out} lies under {blocking}, which is a file, not a directory")
    prepare_out_dir(out.parent)
    if not results.is_dir():
        raise ConfigError(f"--results {results} is not a directory of partflow eval output folders")
    path = write_benchmarks(results, out, load_plugins().registry)  # labels results written before `hybrids`
    print(f"wrote {path} from {args.results}/*/results.json")
    return 0


def parse_report_config(spec: str) -> tuple[str | None, str, list[str]]:
    """``[LABEL=]FILE[:KEY=VALUE,KEY=VALUE...]`` -> (label or None, file, overrides) for ``video-report --config``."""
    label, sep, rest = spec.partition("=")
    if not sep or "/" in label or label.endswith(".toml"):
        label, rest = None, spec
    path, sep, tail = rest.partition(".toml:")
    if sep:
        path += ".toml"
    overrides = [item for item in tail.split(",") if item] if sep else []
    return label, path, overrides


def cmd_video_report(args: argparse.Namespace) -> int:
    from partflow.config import load_config_file, resolve_config
    from partflow.evaluation import parse_seeds
    from partflow.video_report import Generator, video_report

    prepare_out_dir(args.out)
    plugins = load_plugins()
    _print_failures(plugins)
    generators = []
    for spec in args.config:
        label, path, overrides = parse_report_config(spec)
        config = resolve_config(load_config_file(path), plugins.registry, [*args.set, *overrides], source=path)
        generators.append(Generator(label or config.backends["video_generator"].name, config))
    results = video_report(generators, plugins.registry, _split(args.tasks), _split(args.cameras),
                           parse_seeds(args.seeds), Path(args.out), progress=not args.no_progress)
    for label, s in results["summary"].items():
        o = s["overall"]
        pose = "-" if o["pose_cm_median"] is None else f"{o['pose_cm_median']:.1f} cm / {o['pose_deg_median']:.1f} deg"
        depth = "-" if o["depth_cm_median"] is None else f"{o['depth_cm_median']:.1f} cm"
        print(f"{label}: median final pose error {pose}, depth error {depth}, failed {100 * o['failed']:.0f}%")
    print(f"Outputs: {args.out}/video_report.json, video_report.md, grid_<task>.png")
    return 0


def _add_episode_args(p: argparse.ArgumentParser, seeds: str) -> None:
    """--tasks, --cameras and --seeds: which episodes of a suite a command runs."""
    p.add_argument("--tasks", default="", help="comma-separated task names (default: all of the suite's)")
    p.add_argument("--cameras", default="", help="comma-separated camera names (default: all of the suite's)")
    p.add_argument("--seeds", default=seeds, help=f"seeds, e.g. {seeds} or 0,3,5-7 (default {seeds})")


def _int_at_least(minimum: int, what: str):
    """An argparse ``type=`` that reads an integer >= ``minimum`` (argparse then exits 2 naming the option)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be {what} (>= {minimum}), got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"  # argparse names the type in some messages
    return parse


positive_int = _int_at_least(1, "a positive integer")
nonnegative_int = _int_at_least(0, "0 or more")


def build_parser() -> argparse.ArgumentParser:
    """The ``partflow`` argument parser: one sub-command per job."""
    parser = argparse.ArgumentParser(prog="partflow", description="Plan robot actions from object-part scene flow.")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_planning_commands(sub)
    _add_data_commands(sub)
    _add_textseg_commands(sub)
    _add_report_commands(sub)
    return parser


def _add_planning_commands(sub: argparse._SubParsersAction) -> None:
    """The sub-commands ``backends``, ``plan``, ``run`` and ``eval``."""
    p = sub.add_parser("backends", help="list every installed backend of every role",
                       description="List every backend of every role, with the distribution that provided it.")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_backends)

    p = sub.add_parser("plan", help="plan on one episode of the config's suite, or on an observation file, and "
                                     "write plan.json + plan.png",
                       description="Plan on one episode of the configured suite (run.task, run.camera, run.seed), or "
                                   "with --observation FILE --task \"...\" on an RGBD observation file with no suite "
                                   "(docs/observation-files.md; default backends: file-mask, recorded, rgbd-rigid, "
                                   "antipodal; set the video with --set video_generator.path=FILE), and write "
                                   "DIR/plan.json, DIR/plan.png and the resolved DIR/config.toml.")
    _add_config_args(p, required=False)
    p.add_argument("--observation", default="", metavar="FILE",
                   help="plan on this observation file (npz or HDF5: rgb, depth in metres, intrinsics, "
                        "world_from_camera, optional part_mask) instead of a suite; --config is then optional")
    p.add_argument("--task", default="", help="the task sentence for --observation (default: the file's sentence)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("run", help="plan and execute one closed-loop episode and write its pictures",
                       description="Plan and execute one episode of the configured suite (run.task, run.camera, "
                                   "run.seed) in closed loop; write DIR/episode.json, one DIR/plan_K.png per plan "
                                   "(frames with the tracked part, scene flow, grasp, trajectory) and DIR/execution.png "
                                   "(the robot executing, where the suite can show it).")
    _add_config_args(p)
    p.add_argument("--max-replans", type=nonnegative_int, default=10, help="replans after the first plan (default 10)")
    p.add_argument("--film-every", type=positive_int, default=10, help="env steps between execution frames (default 10)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("eval", help="closed-loop benchmark over tasks x cameras x seeds (resumable)",
                       description="Run the suite's tasks x cameras x seeds in closed loop and write DIR/results.json "
                                   "(one record per episode), DIR/results.md and DIR/success.png. Running it again on "
                                   "the same DIR keeps finished episodes and runs only the rest.")
    _add_config_args(p)
    _add_episode_args(p, "0-24")
    p.add_argument("--max-replans", type=nonnegative_int, default=10, help="replans after the first plan (default 10)")
    p.add_argument("--workers", type=positive_int, default=1, help="worker processes (default 1; timings are cleanest at 1)")
    p.add_argument("--executor", choices=EXECUTORS, default="local",
                   help="where episodes run: local (a process pool of --workers; in-process at 1) or ray (--workers "
                        "Ray actors, on this machine or on the cluster at --address)")
    p.add_argument("--address", default="", help="a running Ray cluster's address, e.g. 10.0.0.1:6379 (--executor ray)")
    p.add_argument("--keep-going", action="store_true",
                   help="record an errored episode (a backend error, not a robot failure) and go on; exit 1 at the end")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_eval)


def _add_data_commands(sub: argparse._SubParsersAction) -> None:
    """The sub-commands ``record``, ``train`` and ``train-goal``: demonstrations and the video models trained on them."""
    p = sub.add_parser("record", help="record robot-less RGBD demonstration clips (oracle futures) to HDF5 (resumable)",
                       description="Record one clip per task x camera x seed of a suite: the scene's oracle robot-less "
                                   "future (frames 0..N: RGB, depth, part masks, part poses, calibration), one HDF5 "
                                   "file each at DIR/<task>/<camera>/seed_NNNNN.h5, and DIR/manifest.json (format: "
                                   "docs/dataset.md). Running it again keeps valid clips and records only the rest. "
                                   "The evaluation seeds (Meta-World and kitchen 0-24, tabletop 0-19) are refused.")
    p.add_argument("--suite", required=True, help="suite backend, e.g. metaworld or testscene")
    p.add_argument("--set", action="append", default=[], metavar="suite.KEY=VALUE",
                   help="override a suite parameter (repeatable), e.g. --set suite.width=640")
    _add_episode_args(p, "100-104")
    p.add_argument("--frames", type=positive_int, default=16, help="future frames N per clip (default 16; N+1 are stored)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("train", help="train the learned video model on recorded clips (resumable)",
                       description="Train the part-centred video model (plugins/videomodel) on the clips `partflow "
                                   "record` wrote to --data. The TOML config has [video_generator] name = \"regression\" "
                                   "or \"diffusion\", optional [model] and [train] tables (documented in "
                                   "plugins/videomodel/partflow_videomodel/trainconfig.py; examples in "
                                   "plugins/videomodel/configs/). Writes DIR/model.safetensors (EMA weights), "
                                   "DIR/config.json, DIR/loss.png, DIR/train_log.json, DIR/train_config.toml and a "
                                   "training checkpoint DIR/checkpoint.json (+ checkpoint-*.safetensors); running it "
                                   "again on the same DIR resumes.")
    p.add_argument("--config", required=True, help="TOML training config")
    p.add_argument("--data", required=True, help="dataset folder written by partflow record")
    p.add_argument("--out", required=True, help="output directory (the trained model)")
    p.add_argument("--steps", type=positive_int, default=None, help="total training steps (overrides train.steps)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value (repeatable): model.size=32, train.lr=1e-3, or a bare key, size=32")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("train-goal", help="train the goal model of the goal-retrieval generator (resumable)",
                       description="Train the goal network (plugins/videomodel/partflow_videomodel/goal.py): from any "
                                   "frame of a recorded clip, where the part ends up (its last centroid's pixel and "
                                   "height). Writes DIR/model.safetensors (EMA weights), DIR/config.json, DIR/loss.png, "
                                   "DIR/train_log.json and DIR/checkpoint.json + checkpoint-*.safetensors (running it "
                                   "again resumes, and a checkpoint to resume wins over --init); with "
                                   "--holdout-seeds, DIR/holdout.json compares its error on those clips with "
                                   "retrieval's. With --init, training starts from another goal model (fine-tuning: "
                                   "every tensor of matching name and shape is copied, the embedding rows of tasks "
                                   "it does not know start fresh).")
    p.add_argument("--data", required=True, help="dataset folder written by partflow record")
    p.add_argument("--out", required=True, help="output directory (the trained goal model)")
    p.add_argument("--steps", type=positive_int, default=2000, help="training steps (default 2000)")
    p.add_argument("--batch-size", type=positive_int, default=16, help="frames per step (default 16)")
    p.add_argument("--holdout-seeds", default="", help="seeds left out of training and measured, e.g. 115-119")
    p.add_argument("--max-shift", type=nonnegative_int, default=24, help="largest random shift of a frame, input pixels (24)")
    p.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate (default 1e-3)")
    p.add_argument("--init", default="", metavar="DIR",
                   help="start from this trained goal model (e.g. checkpoints/metaworld-goal): its architecture, "
                        "its matching weights; its path and sha256 go into config.json / train_log.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train_goal)


def _add_textseg_commands(sub: argparse._SubParsersAction) -> None:
    """The sub-commands ``train-seg`` and ``seg-report``: the text-seg segmenter (plugins/textseg)."""
    p = sub.add_parser("train-seg", help="train the text-seg segmenter (plugins/textseg) on labelled frames (resumable)",
                       description="Train text-seg: frame 0 of each suite's tasks x cameras x --seeds, labelled "
                                   "with the part's and the tracked body's masks from the simulator, and later frames "
                                   "of the clips under --data (part masks), each with a training sentence of its task "
                                   "(plugins/textseg/partflow_textseg/sentences.toml); each suite gets a share of the "
                                   "draws (--suite-weights). Seeds 0-29 are refused. Writes "
                                   "DIR/model.safetensors (EMA), embeddings.safetensors, config.json, loss.png, "
                                   "train_log.json and checkpoint.json + checkpoint-*.safetensors (rerun resumes).")
    p.add_argument("--suite", action="append", default=[],
                   help="suite(s) whose scenes are labelled: comma-separated and/or repeatable, e.g. "
                        "metaworld,kitchen,tabletop (default metaworld)")
    p.add_argument("--seeds", default="100-159", help="seeds of the labelled frame-0 scenes (default 100-159)")
    p.add_argument("--data", action="append", default=[], help="a folder of recorded clips (repeatable)")
    p.add_argument("--clips-per-camera", type=int, default=0, metavar="N",
                   help="read only the first N clips (lowest seeds) of each task x camera of every --data folder "
                        "(default 0: all)")
    p.add_argument("--clip-frames", default="4,8,12,16", help="frames of each clip to train on (default 4,8,12,16)")
    p.add_argument("--suite-weights", default="",
                   help="each suite's share of the draws, e.g. metaworld=2,kitchen=1,tabletop=1 (default: in "
                        "proportion to the square root of its frame count)")
    p.add_argument("--track-dice", type=float, default=1.0,
                   help="weight of the tracked body's soft Dice loss term (default 1.0; 0 = BCE only)")
    p.add_argument("--steps", type=positive_int, default=2000, help="training steps (default 2000)")
    p.add_argument("--batch-size", type=positive_int, default=8, help="frames per step (default 8)")
    p.add_argument("--lr", type=float, default=2e-3, help="AdamW learning rate (default 2e-3)")
    p.add_argument("--size", default="160x120", help="the net's input size WIDTHxHEIGHT (default 160x120)")
    p.add_argument("--channels", default="12,24,48,64", help="the U-Net's four widths (default 12,24,48,64)")
    p.add_argument("--cache", default="", help="folder of the labelled-frame cache (default: --out)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output directory (the trained segmenter)")
    p.set_defaults(func=cmd_train_seg)

    p = sub.add_parser("seg-report", help="text-seg's mask IoU on held-out seeds, seen sentences vs held-out "
                                          "paraphrases, with a picture grid",
                       description="Segment frame 0 of each task x camera x seed with a text-seg checkpoint, once per "
                                   "sentence of the task (the training sentences and the held-out paraphrases of "
                                   "sentences.toml), and score the masks against the simulator's. Writes "
                                   "DIR/seg_report.json, DIR/seg_report.md and DIR/grid.png.")
    p.add_argument("--checkpoint", required=True, help="a text-seg checkpoint folder")
    p.add_argument("--suite", default="metaworld", help="suite (default metaworld)")
    _add_episode_args(p, "25-29")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_seg_report)


def _add_report_commands(sub: argparse._SubParsersAction) -> None:
    """The sub-commands ``video-report`` and ``benchmarks``."""
    p = sub.add_parser("video-report", help="generated futures against the oracle future: pose and depth errors, "
                                            "picture grids",
                       description="For each config's video generator and each task x camera x seed (never the "
                                   "evaluation seeds 0-24): the part's pose error at the last generated frame against "
                                   "the simulator's (oracle) future, the depth error on the part, the mask IoU, and a "
                                   "picture grid per task (condition, generated, oracle). Writes DIR/video_report.json, "
                                   "DIR/video_report.md and DIR/grid_<task>.png. See partflow/video_report.py.")
    p.add_argument("--config", action="append", required=True, metavar="[LABEL=]FILE[:KEY=VALUE,...]",
                   help="a config whose segmenter, video generator, tracker and planner options make one row "
                        "(repeatable); e.g. union=examples/metaworld-regression.toml:video_generator.checkpoint=runs/x")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a value of every config (repeatable)")
    _add_episode_args(p, "30-32")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=cmd_video_report)

    p = sub.add_parser("benchmarks", help="regenerate BENCHMARKS.md from results/*/results.json",
                       description="Regenerate BENCHMARKS.md from the results.json files that partflow eval wrote.")
    p.add_argument("--results", default="results", help="folder of eval output folders (default: results)")
    p.add_argument("--out", default="BENCHMARKS.md", help="file to write (default: BENCHMARKS.md)")
    p.set_defaults(func=cmd_benchmarks)


def _add_config_args(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--config", required=required, default="",
                   help="TOML config file" + ("" if required else " (required without --observation)"))
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value (repeatable), e.g. --set tracker.name=lucas-kanade")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except EpisodeError as exc:  # the evaluation ran, and an episode's backend failed
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except PartflowError as exc:
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
