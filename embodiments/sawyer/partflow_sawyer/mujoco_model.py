"""Meta-World's own Sawyer, inserted into another MuJoCo world: loaded from its plain reach scene through MjSpec, the
scene stripped down to the robot (the body ``base``), its hand's mocap body and weld and its two finger actuators,
and attached to a host's world spec at the mount under the prefix ``sawyer/``.

What the conversion does (measured in mujoco 3.3.0): every other world body (table, walls, the reach puck), the floor,
the goal site, the scene cameras and lights are deleted; the finger actuators get names; the weld's relative pose
becomes the identity (an automatic relpose keeps the hand's qpos0 offset from the mocap, 0.29 m, and the hand does
not track it; Meta-World's ``reset_mocap_welds`` does the same). The attached robot steps with the host's options
(its timestep), not Meta-World's.

Frames: the Sawyer's kinematics work in Meta-World's world frame (the base at the origin, the table in front along
+y). A suite's mount is the world pose of a base frame that faces +x (see the tabletop suite), so the robot's base
frame is the mount turned by :data:`BASE_IN_MOUNT`: a quarter turn about z that takes the Sawyer's +y onto the
mount's +x.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import ConfigError

PREFIX = "sawyer/"
"""Name prefix of the inserted Sawyer's bodies, joints, geoms and actuators."""
ROBOT_ROOT, MOCAP_BODY = "base", "mocap"
"""The robot's root body and its hand's mocap body (the only world bodies kept)."""
FINGER_JOINTS = ("r_close", "l_close")
"""The two finger slide joints (0 is open)."""
FINGER_ACTUATORS = FINGER_JOINTS
"""Names given to Meta-World's two finger position actuators (each named after its joint)."""
IDENTITY_RELPOSE = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
"""The weld's relative pose (position, quaternion w x y z): the hand sits exactly on the mocap."""
BASE_IN_MOUNT = np.array([[0.0, 1.0, 0.0, 0.0],
                          [-1.0, 0.0, 0.0, 0.0],
                          [0.0, 0.0, 1.0, 0.0],
                          [0.0, 0.0, 0.0, 1.0]])
"""The Sawyer's base frame (Meta-World's world frame) in a mount frame that faces +x: its +y (toward Meta-World's
table) is the mount's +x, its +x the mount's -y."""


def base_pose(mount: np.ndarray) -> np.ndarray:
    """World pose of the Sawyer's base frame (the frame its kinematics work in) for a suite's ``mount``."""
    return np.asarray(mount, dtype=np.float64) @ BASE_IN_MOUNT


def reach_scene_path() -> Path:
    """Meta-World's plain reach scene, the source of the Sawyer's model."""
    import metaworld

    return Path(metaworld.__file__).parent / "assets" / "sawyer_xyz" / "sawyer_reach_v3.xml"


def sawyer_spec() -> mujoco.MjSpec:
    """The Sawyer of Meta-World's reach scene as its own MjSpec: robot, mocap, weld (identity relpose), finger
    actuators; nothing of the scene around it."""
    spec = mujoco.MjSpec.from_file(str(reach_scene_path()))
    world = spec.worldbody
    for body in list(world.bodies):
        if body.name not in (ROBOT_ROOT, MOCAP_BODY):
            spec.detach_body(body)
    for element in [*world.geoms, *world.sites, *world.cameras, *world.lights]:
        element.delete()
    welds = [e for e in spec.equalities if e.type == mujoco.mjtEq.mjEQ_WELD]
    if len(welds) != 1 or len(spec.actuators) != len(FINGER_ACTUATORS):
        raise ConfigError(f"Meta-World's reach scene ({reach_scene_path()}) no longer holds one hand weld and two "
                          f"finger actuators (found {len(welds)} welds, {len(spec.actuators)} actuators)")
    welds[0].data[3:10] = IDENTITY_RELPOSE
    for actuator, name in zip(spec.actuators, FINGER_ACTUATORS, strict=True):
        actuator.name = name
    return spec


def attach_sawyer(world: mujoco.MjSpec, mount: np.ndarray) -> None:
    """Attach the Sawyer to ``world`` (before it compiles) with its base frame at :func:`base_pose` of ``mount``,
    names under :data:`PREFIX`. The world must read angles in radians (``world.compiler.degree = False``)."""
    if world.compiler.degree:
        raise ConfigError("the host's MjSpec reads angles in degrees: set spec.compiler.degree = False before the "
                          "Sawyer is attached (its joint limits are radians)")
    pose = base_pose(mount)
    x, y, z, w = Rotation.from_matrix(pose[:3, :3]).as_quat()
    frame = world.worldbody.add_frame(pos=pose[:3, 3].tolist(), quat=[w, x, y, z])
    world.attach(sawyer_spec(), prefix=PREFIX, frame=frame)
