"""The kitchen model: gymnasium-robotics' MJCF loaded with MuJoCo directly, the suite's two cameras added through
MjSpec, and the load-time lookups (handle geoms by body and material, the robot's geoms, the coupled joints).

gymnasium's ``FrankaKitchen-v1`` is not used: its ``render`` takes ~1.1 s a frame and its reset ~0.6 s, and partflow
needs only the model, its physics step and its own fast renderer.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.util import find_spec
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must be set before mujoco is imported

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from partflow.errors import PluginError  # noqa: E402
from partflow_kitchen.tasks import TaskSpec  # noqa: E402

MODEL_RELPATH = "envs/assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml"
"""The kitchen MJCF inside the gymnasium_robotics package (found without importing it: its import is slow)."""

ROBOT_ROOT = "panda0_link0"
"""The resident Franka is the body subtree of this body."""

ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")

VISUAL_GROUPS = (0, 1, 2)
"""Geom groups perception draws (the kitchen's visuals are group 1, its collision geoms group 4)."""
HIDDEN_GROUP = 5
"""The robot's visual geoms are moved here, so that perception renders never draw it (physics ignores groups)."""

CAMERAS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], float]] = {
    "front-left": ((-1.4, -1.05, 2.6), (-0.42, 0.55, 2.1), 52.0),
    "left": ((-1.32, -0.75, 2.5), (-0.45, 0.5, 2.15), 60.0),
    "front": ((-0.75, -1.1, 2.65), (-0.4, 0.55, 2.1), 52.0),
}
"""Camera name -> (position, look-at point (world metres), vertical field of view (degrees)): left of and above the
robot, looking at the counter and the cabinets (the robot is hidden, so it occludes nothing); each sees all five
handles over their whole motion, at least 15 px from the image border. Both stand left of the hinge cabinet: the
microwave door (and the hinge cabinet's left door, no longer a task) swing open toward -x, so a camera on the right
sees their backs at the end (a front-right camera at (0.5, -1.05, 2.6) kept 14 of 300 left-door points visible
there, these keep 113 and 118); the right door's handle (opening-door) stays in view of both over its swing.
A camera must not sit inside a geom: the renderer culls back faces and shows nothing of it, while depth rays and
physics meet it (the side wall ``wall2`` fills x -1.54..-1.40 for y -0.83..1.33). ``front`` (not a default camera)
stands in front of the counter's middle: it sees the right door's handle face-on over its whole swing (347-537 mask
px), where ``left`` sees it turn away; measured on seeds 25-26 with the oracles, the door then succeeds from it and
the microwave does not (the detector's best grasp there takes the handle's top end from above)."""


def model_path() -> Path:
    """The kitchen MJCF of the installed gymnasium-robotics (a PluginError when it is not installed)."""
    spec = find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise PluginError("the kitchen suite needs gymnasium-robotics==1.4.2 (pip install -c constraints.txt "
                          "gymnasium-robotics==1.4.2)")
    path = Path(next(iter(spec.submodule_search_locations))) / MODEL_RELPATH
    if not path.is_file():
        raise PluginError(f"gymnasium-robotics has no kitchen model at {path}")
    return path


def look_at_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The MuJoCo camera quaternion ``(w, x, y, z)`` at ``pos`` looking at ``target`` with world +z up (a MuJoCo
    camera looks along its -z axis with +y up)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    mat = np.column_stack([right, up, -forward])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


def build_model(width: int, height: int) -> mujoco.MjModel:
    """The compiled kitchen with the suite's cameras, its offscreen buffer large enough and multisampling off."""
    spec = mujoco.MjSpec.from_file(str(model_path()))
    for name, (pos, target, fovy) in CAMERAS.items():
        spec.worldbody.add_camera(name=name, pos=list(pos), quat=list(look_at_quat(np.array(pos), np.array(target))),
                                  fovy=fovy)
    model = spec.compile()
    model.vis.quality.offsamples = 0  # ~3x faster offscreen renders on CPU
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    return model


def subtree_bodies(model: mujoco.MjModel, root: int, *, rigid_only: bool = False) -> set[int]:
    """Bodies at or below ``root`` (through jointless bodies only, with ``rigid_only``)."""
    out = set()
    for body in range(model.nbody):
        b = body
        while b not in (0, root):
            if rigid_only and model.body_jntnum[b] > 0:
                break
            b = int(model.body_parentid[b])
        if b == root:
            out.add(body)
    return out


def visual_geoms(model: mujoco.MjModel, bodies: set[int]) -> np.ndarray:
    """The geoms of ``bodies`` that perception draws (int32, sorted)."""
    return np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies
                     and model.geom_group[g] in VISUAL_GROUPS], dtype=np.int32)


@dataclass(frozen=True)
class TaskParts:
    """A task's handles in one compiled model: part geoms, the rigid body's geoms, the joint's qpos address."""

    body: int
    part_geoms: np.ndarray
    tracked_geoms: np.ndarray
    qpos_adr: int
    joint: int


def find_parts(model: mujoco.MjModel, task: TaskSpec) -> TaskParts:
    """The handle of ``task``: the visual geoms of its body with its material (they must surround the task's site)."""
    try:
        body = model.body(task.body).id
        joint = model.joint(task.joint).id
        site = model.site(task.site).id
    except KeyError as exc:
        raise PluginError(f"kitchen task {task.name}: the model lacks {exc}") from exc
    rigid = subtree_bodies(model, body, rigid_only=True)
    tracked = visual_geoms(model, rigid)
    part = np.array([g for g in tracked if model.geom_bodyid[g] == body and model.geom_matid[g] >= 0
                     and model.material(model.geom_matid[g]).name == task.material], dtype=np.int32)
    if part.size == 0:
        raise PluginError(f"kitchen task {task.name}: body {task.body!r} has no visual geom of material "
                          f"{task.material!r}")
    if model.site_bodyid[site] != body:
        raise PluginError(f"kitchen task {task.name}: site {task.site!r} is not on body {task.body!r}")
    return TaskParts(body=body, part_geoms=part, tracked_geoms=tracked, qpos_adr=int(model.jnt_qposadr[joint]),
                     joint=joint)


def robot_visual_geoms(model: mujoco.MjModel) -> np.ndarray:
    """The resident Franka's drawn geoms (what :func:`hide_robot` moves out of the perception groups)."""
    return visual_geoms(model, subtree_bodies(model, model.body(ROBOT_ROOT).id))


def hide_robot(model: mujoco.MjModel) -> np.ndarray:
    """Move the robot's drawn geoms to :data:`HIDDEN_GROUP`; returns their ids."""
    geoms = robot_visual_geoms(model)
    model.geom_group[geoms] = HIDDEN_GROUP
    return geoms


def apply_joint_couplings(model: mujoco.MjModel, qpos: np.ndarray, joint: int) -> None:
    """Set the joints tied to ``joint`` by a joint equality (the light to its switch, each burner to its knob) from
    ``joint``'s value in ``qpos``, as the constraint ``y - y0 = a0 + a1 (x - x0) + ...`` holds them (``y`` is the
    equality's first joint). Kinematic replays (the oracle future) move one joint and would otherwise leave its
    partner behind. The kitchen's couplings are linear (the knob is 174 x its burner, the switch 14 x its light),
    so a first joint is inverted through ``a1``; higher terms are not inverted."""
    for eq in range(model.neq):
        if model.eq_type[eq] != mujoco.mjtEq.mjEQ_JOINT or model.eq_obj2id[eq] < 0:
            continue
        y_adr = model.jnt_qposadr[model.eq_obj1id[eq]]
        x_adr = model.jnt_qposadr[model.eq_obj2id[eq]]
        coef = model.eq_data[eq][:5]
        if model.eq_obj2id[eq] == joint:
            dx = qpos[x_adr] - model.qpos0[x_adr]
            qpos[y_adr] = model.qpos0[y_adr] + sum(c * dx ** k for k, c in enumerate(coef))
        elif model.eq_obj1id[eq] == joint and coef[1] != 0 and not np.any(coef[2:]):
            qpos[x_adr] = model.qpos0[x_adr] + (qpos[y_adr] - model.qpos0[y_adr] - coef[0]) / coef[1]
