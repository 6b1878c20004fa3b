"""The same panda.urdf in MuJoCo: loaded through MjSpec, given what MuJoCo's URDF import leaves out, and attached to
a host's world spec at the mount under the prefix ``panda/``.

What the conversion does (see the shared notes, "One task layout in three simulators"): visuals are dropped (both
folders hold meshes of the same file stems and MuJoCo names meshes by stem, so the collision geoms would silently
take the visual meshes); ``package://`` paths become absolute; every collision geom is named; every arm joint gets
armature and damping and a position actuator, each finger its own position actuator (MuJoCo drops the mimic tag);
every robot body is gravity-compensated. Robot geoms collide with the scene and not with each other (as in
PyBullet, where self-collision is off by default).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import ConfigError
from partflow_panda import model

PREFIX = "panda/"
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
"""Collision bits of robot geoms: they touch geoms of contype 1 (MuJoCo's default) and not each other."""
ARM_KP = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
ARM_DAMPING = (60.0, 60.0, 40.0, 40.0, 8.0, 8.0, 8.0)
"""Joint damping (N m s/rad), not actuator kv: MuJoCo's default Euler integrator takes joint damping implicitly and
an actuator's velocity term explicitly, which goes unstable at these gains. Measured on a 25 cm move with a 23 deg
turn: 100/80/20 lagged 41 mm (damping ate the force limits), 20/20/2 rang for 30 steps, this lags 8 mm and settles
to 0.1 mm."""
ARMATURE = 0.1
FINGER_KP = 2000.0
FINGER_DAMPING = 20.0


def arm_actuator(i: int) -> str:
    return f"{PREFIX}arm{i + 1}"


def finger_actuator(i: int) -> str:
    return f"{PREFIX}finger{i + 1}"


def _urdf_for_mujoco() -> str:
    root = ET.parse(model.urdf_path()).getroot()
    folder = model.urdf_path().parent
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for k, collision in enumerate(link.findall("collision")):
            collision.set("name", f"{link.get('name')}_collision{k}")
            mesh = collision.find("geometry/mesh")
            if mesh is not None:
                mesh.set("filename", str(folder / mesh.get("filename").removeprefix("package://")))
    extension = ET.SubElement(root, "mujoco")
    ET.SubElement(extension, "compiler", fusestatic="false", discardvisual="true", strippath="false")
    return ET.tostring(root, encoding="unicode")


FINGER_BODIES = ("panda_leftfinger", "panda_rightfinger")
FINGER_CONDIM = 4
FINGER_FRICTION = (1.5, 0.01, 0.0001)
"""Finger pad contacts: sliding friction above MuJoCo's default 1.0, and torsional friction (condim 4), so a block
held between two pads does not slip out when the arm carries it."""


def _position_actuator(spec: mujoco.MjSpec, name: str, joint: str, kp: float, force: float,
                       ctrl: tuple[float, float]) -> None:
    act = spec.add_actuator()
    act.name, act.target, act.trntype = name, joint, mujoco.mjtTrn.mjTRN_JOINT
    act.gaintype, act.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_AFFINE
    act.gainprm[0] = kp
    act.biasprm[:3] = [0.0, -kp, 0.0]
    act.forcelimited, act.forcerange = mujoco.mjtLimited.mjLIMITED_TRUE, [-force, force]
    act.ctrllimited, act.ctrlrange = mujoco.mjtLimited.mjLIMITED_TRUE, list(ctrl)


def panda_spec(grip_force_n: float) -> mujoco.MjSpec:
    """The Panda as its own MjSpec (names unprefixed), actuated and gravity-compensated."""
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco())
    spec.compiler.degree = False
    for body in spec.bodies:
        if body.name.startswith("panda_"):
            body.gravcomp = 1.0
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
    for body in spec.bodies:
        if body.name in FINGER_BODIES:
            for geom in body.geoms:  # pads with torsional friction: a held part does not spin out when carried
                geom.condim, geom.friction = FINGER_CONDIM, list(FINGER_FRICTION)
    joints = {j.name: j for j in spec.joints}
    for i, name in enumerate(model.ARM_JOINTS):
        joint = joints[name]
        joint.armature, joint.damping = ARMATURE, ARM_DAMPING[i]
        _position_actuator(spec, f"arm{i + 1}", name, ARM_KP[i], model.joint_limit(name, "effort"), tuple(joint.range))
    for i, name in enumerate(model.FINGER_JOINTS):
        joints[name].damping = FINGER_DAMPING
        _position_actuator(spec, f"finger{i + 1}", name, FINGER_KP, grip_force_n, (0.0, model.FINGER_OPEN))
    return spec


def attach_panda(world: mujoco.MjSpec, mount: np.ndarray, grip_force_n: float = 40.0) -> None:
    """Attach the Panda to ``world`` (before it compiles) with its base frame at ``mount``, names under ``panda/``.

    The world spec must read angles in radians (``world.compiler.degree = False``): an attached URDF's joint limits
    are re-read in the world's unit."""
    if world.compiler.degree:
        raise ConfigError("the host's MjSpec reads angles in degrees: set spec.compiler.degree = False before the "
                         "Panda is attached (its joint limits are radians)")
    x, y, z, w = Rotation.from_matrix(mount[:3, :3]).as_quat()
    frame = world.worldbody.add_frame(pos=mount[:3, 3].tolist(), quat=[w, x, y, z])
    world.attach(panda_spec(grip_force_n), prefix=PREFIX, frame=frame)
