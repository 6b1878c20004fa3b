"""One episode's layout, drawn from its seed: which objects, their sizes, colours, handle shape and pose on the table,
and the robot's mount. The same seed gives the same layout, whatever simulator runs it.

World frame: the floor is z = 0, the table top is at :data:`TABLE_TOP`; the robot stands on a pedestal at the origin
(its base at table height) and faces +x, where the objects are. Object fronts (handles, drawers) face the robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from partflow_tabletop import builders
from partflow_tabletop.objects import ObjectModel, pose

TABLE_TOP = 0.40
TABLE_CENTRE = (0.55, 0.0)
TABLE_HALF = (0.40, 0.50, TABLE_TOP / 2)
PEDESTAL_HALF = (0.12, 0.12, TABLE_TOP / 2)
MOUNT = pose((0.0, 0.0, TABLE_TOP))
"""The robot base's world pose: on the pedestal, at table height, 0.15 m behind the table's near edge."""

TASK_NAMES = ("open-drawer", "pick-place", "pour", "open-door")
DOOR_SETBACK = 0.08
"""How much farther (m) a door cabinet stands than a drawer cabinet: an opening door swings its handle toward the
robot by about its width."""
CUP_RADIUS = 0.027
"""Nominal inner radius (m) of the cup: at +20 % its outside (7.3 cm) still fits a 8 cm opening."""
PLINTH = {False: 0.12, True: 0.08}
"""Nominal plinth height (m) under a drawer cabinet (False) and a door cabinet (True): it lifts the handle about 0.2 m
above the table, so that a hand holding it horizontally keeps its palm clear of the table."""


@dataclass(frozen=True)
class Placed:
    """An object and the world pose of its root link at the start of the episode."""

    model: ObjectModel
    pose: np.ndarray
    texture: int = 0
    """Which speckle texture perception draws it with (:data:`partflow_tabletop.twin.TEXTURES`)."""


@dataclass(frozen=True)
class Layout:
    """Everything a simulator needs to build one episode, and what the task points at."""

    task: str
    seed: int
    sentence: str
    objects: tuple[Placed, ...]
    part: tuple[str, str, str]
    """(object, link, geom role) of the part to hold; role "" means every geom of the link."""
    tracked: tuple[str, str]
    """(object, link) of the rigid body that carries the part."""
    mount: np.ndarray = field(default_factory=lambda: MOUNT.copy())
    goal: str = ""
    """The object the part is brought to (the bowl), "" for articulated tasks."""

    def placed(self, name: str) -> Placed:
        for p in self.objects:
            if p.model.name == name:
                return p
        raise KeyError(name)


def _colour(rng: np.random.Generator, low: float = 0.15, high: float = 0.9) -> tuple[float, float, float, float]:
    r, g, b = rng.uniform(low, high, 3)
    return (float(r), float(g), float(b), 1.0)


def _scale(rng: np.random.Generator, nominal: float, spread: float = 0.2) -> float:
    return float(nominal * rng.uniform(1 - spread, 1 + spread))


def _statics(rng: np.random.Generator) -> tuple[Placed, ...]:
    wood = (0.55 + 0.2 * rng.uniform(), 0.42 + 0.15 * rng.uniform(), 0.3, 1.0)
    return (Placed(builders.table(TABLE_HALF, wood), pose((*TABLE_CENTRE, 0.0))),
            Placed(builders.pedestal(PEDESTAL_HALF, (0.25, 0.25, 0.28, 1.0)), pose((0.0, 0.0, 0.0))))


def _cabinet(rng: np.random.Generator, door: bool) -> Placed:
    depth, width, height = _scale(rng, 0.26), _scale(rng, 0.30), _scale(rng, 0.20 if not door else 0.24)
    plinth = _scale(rng, PLINTH[door])
    shape = builders.HANDLE_SHAPES[int(rng.integers(len(builders.HANDLE_SHAPES)))]
    colours = (_colour(rng), _colour(rng), _colour(rng, 0.05, 0.35))
    make = builders.door_cabinet if door else builders.drawer_cabinet
    model = make(depth, width, height, plinth, shape, *colours)
    x = float(rng.uniform(0.56, 0.64)) + depth / 2 - 0.13 + (DOOR_SETBACK if door else 0.0)
    return Placed(model, pose((x, float(rng.uniform(-0.10, 0.10)), TABLE_TOP), float(rng.uniform(-0.3, 0.3))))


def _two_spots(rng: np.random.Generator, gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Two table spots at least ``gap`` apart, one each side of y = 0 (which side is random)."""
    a = np.array([rng.uniform(0.42, 0.58), rng.uniform(0.06, 0.20)])
    b = np.array([rng.uniform(0.42, 0.58), -rng.uniform(0.06, 0.20)])
    if np.linalg.norm(a - b) < gap:
        b[1] = a[1] - gap
    return (a, b) if rng.uniform() < 0.5 else (b, a)


def make_layout(task: str, seed: int) -> Layout:
    """The layout of ``task`` for ``seed`` (a task name of :data:`TASK_NAMES`): objects, sizes, colours, handle
    shape, poses and each object's texture."""
    if task not in TASK_NAMES:
        raise ValueError(f"unknown task {task!r}; tasks: {list(TASK_NAMES)}")
    rng = np.random.default_rng([int(seed), TASK_NAMES.index(task)])
    layout = _draw(task, int(seed), rng)
    textured = tuple(replace(p, texture=int(rng.integers(3))) for p in layout.objects)
    return replace(layout, objects=textured)


def _draw(task: str, seed: int, rng: np.random.Generator) -> Layout:
    statics = _statics(rng)
    if task in ("open-drawer", "open-door"):
        door = task == "open-door"
        cab = _cabinet(rng, door)
        link = "door" if door else "drawer"
        sentence = "open the cabinet door" if door else "open the drawer"
        return Layout(task, seed, sentence, statics + (cab,), ("cabinet", link, "handle"), ("cabinet", link))
    if task == "pick-place":
        spot_obj, spot_bowl = _two_spots(rng, 0.22)
        blk = builders.block(_scale(rng, 0.022), _colour(rng))
        bwl = builders.bowl(_scale(rng, 0.075), _scale(rng, 0.04), _colour(rng))
        objects = (Placed(blk, pose((*spot_obj, TABLE_TOP), float(rng.uniform(-np.pi, np.pi)))),
                   Placed(bwl, pose((*spot_bowl, TABLE_TOP), float(rng.uniform(-np.pi, np.pi)))))
        return Layout(task, seed, "put the block in the bowl", statics + objects, ("block", "block", ""),
                      ("block", "block"), goal="bowl")
    if task == "pour":
        spot_cup, spot_bowl = _two_spots(rng, 0.24)
        mug = bool(rng.uniform() < 0.5)
        cp = builders.cup(_scale(rng, CUP_RADIUS), _scale(rng, 0.09), _colour(rng), handle=mug)
        bwl = builders.bowl(_scale(rng, 0.085), _scale(rng, 0.045), _colour(rng))
        objects = (Placed(cp, pose((*spot_cup, TABLE_TOP), float(rng.uniform(-np.pi, np.pi)))),
                   Placed(bwl, pose((*spot_bowl, TABLE_TOP), float(rng.uniform(-np.pi, np.pi)))))
        what = "mug" if mug else "cup"
        return Layout(task, seed, f"pour the {what} into the bowl", statics + objects, ("cup", "cup", ""),
                      ("cup", "cup"), goal="bowl")
    raise ValueError(f"unknown task {task!r}; tasks: {list(TASK_NAMES)}")
