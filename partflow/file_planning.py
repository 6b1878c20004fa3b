"""Planning from files: ``partflow plan --observation FILE --task "..."``, with no suite and no simulator.

The observation comes from an observation file (:mod:`partflow.observation_files`); every backend must be a
non-oracle one (oracles read a simulator's ground truth, and there is none). Without ``--config`` the config is
:data:`FILE_DEFAULTS`: the file's own mask (``file-mask``), the future from a recorded video (``recorded``, whose
``path`` the user sets), the dense RGB-D tracker and the antipodal grasp detector. Without an embodiment the plan is the
part's motion and a grasp of :data:`GENERIC_GRIPPER` in the canonical gripper frame, carried along that motion.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from partflow.config import ResolvedConfig, resolve_config
from partflow.errors import ConfigError, InputError, InputFileError
from partflow.interfaces import GripperModel
from partflow.observation_files import ObservationFile
from partflow.planner import Planner
from partflow.registry import BackendRegistry
from partflow.session import Backends
from partflow.types import Plan

FILE_MASK = "file-mask"
FILE_DEFAULTS: dict[str, dict[str, Any]] = {
    "segmenter": {"name": FILE_MASK},
    "video_generator": {"name": "recorded"},
    "tracker": {"name": "rgbd-rigid"},
    "grasp_detector": {"name": "antipodal"},
}
"""The config of ``partflow plan --observation`` without ``--config`` (every role overridable with ``--set``)."""

_MAX_WIDTH = 0.08
GENERIC_GRIPPER = GripperModel(
    max_width=_MAX_WIDTH, finger_depth=0.045,
    finger_boxes=(((-(_MAX_WIDTH / 2 + 0.005), 0.0, -0.0225), (0.005, 0.01, 0.0225)),
                  ((_MAX_WIDTH / 2 + 0.005, 0.0, -0.0225), (0.005, 0.01, 0.0225))),
    palm_boxes=(((0.0, 0.0, -0.065), (_MAX_WIDTH / 2 + 0.015, 0.02, 0.02)),))
"""An 8 cm parallel-jaw gripper (fingers 1 x 2 x 4.5 cm, a palm behind them) that grasps are detected with when the
plan has no embodiment; an embodiment's own finger model replaces it."""
GENERIC_GRIPPER_LABEL = "generic 8 cm parallel-jaw gripper (no embodiment)"


def file_config(raw: dict[str, Any] | None, observation: str | Path, registry: BackendRegistry,
                overrides: list[str], source: str = "") -> ResolvedConfig:
    """The resolved config of a plan from ``observation``: ``raw`` (a config file's TOML, or :data:`FILE_DEFAULTS`)
    with the file-mask segmenter's ``path`` set to the observation file, then ``overrides``. A suite or an oracle
    backend is a ConfigError."""
    data = copy.deepcopy(FILE_DEFAULTS if raw is None else raw)
    if "suite" in data:
        raise ConfigError("partflow plan --observation plans without a suite; remove the [suite] table from the config "
                          "(or plan on the suite without --observation)")
    segmenter = data.setdefault("segmenter", {"name": FILE_MASK})
    if isinstance(segmenter, dict) and registry.accepts("segmenter", FILE_MASK):
        kept = segmenter.setdefault(FILE_MASK, {})
        if isinstance(kept, dict):
            kept.setdefault("path", str(observation))
    config = resolve_config(data, registry, overrides, source=source or "partflow plan --observation defaults")
    if "suite" in config.backends:
        raise ConfigError("partflow plan --observation plans without a suite; drop the suite.* override")
    if config.oracles():
        raise ConfigError(f"oracle backends read a simulator's ground truth and there is none when planning from a "
                          f"file: {', '.join(config.oracles())}; pick non-oracle ones (e.g. --set segmenter.name="
                          f"{FILE_MASK}, video_generator.name=recorded, tracker.name=rgbd-rigid; partflow backends "
                          "lists them)")
    return config


def uses_file_mask(config: ResolvedConfig) -> bool:
    """Whether the configured segmenter is ``file-mask`` (bare or ``distribution:file-mask``)."""
    return config.backends["segmenter"].name.split(":")[-1] == FILE_MASK


def plan_task(item: ObservationFile, task: str | None) -> str:
    """The task sentence: ``task``, else the file's ``sentence``; an InputError when neither says."""
    text = (task or "").strip() or item.sentence.strip()
    if not text:
        raise InputError(f"{item.path}: no task sentence: pass --task \"open the drawer\" (the file has no sentence)")
    return text


def plan_from_file(backends: Backends, config: ResolvedConfig, item: ObservationFile, task: str) -> Plan:
    """Plan ``task`` on the file's observation with no scene (the plan's grasp uses :data:`GENERIC_GRIPPER` when
    there is no embodiment)."""
    if uses_file_mask(config) and item.part_mask is None:
        raise InputFileError(str(item.path), "part_mask", "is not in the file, and the segmenter is 'file-mask' (it "
                                                          "returns the file's own mask): add part_mask (bool H x W) to "
                                                          "the file, or pick a segmenter that finds the part with "
                                                          "--set segmenter.name=... (partflow backends lists them)")
    backends.bind_scene(None)
    gripper = GENERIC_GRIPPER if backends.embodiment is None else None
    planner = Planner(backends.segmenter, backends.video_generator, backends.tracker, backends.grasp_detector,
                      backends.embodiment, config.planner, gripper=gripper)
    return planner.plan(item.observation, task)


def plan_record(plan: Plan, config: ResolvedConfig, backends: Backends, item: ObservationFile) -> dict[str, Any]:
    """plan.json of a plan from a file: the plan, the file it came from and the backends that made it."""
    record = plan.to_dict()
    record.update({"observation": str(item.path), "observation_source": item.source, "suite": None,
                   "camera": item.observation.camera, "oracles": config.oracles(), "hybrids": backends.hybrids(),
                   "backends": backends.provenance(),
                   "gripper": GENERIC_GRIPPER_LABEL if backends.embodiment is None else backends.embodiment.label})
    return record
