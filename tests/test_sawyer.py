"""The Sawyer embodiment: IK round trip on random reachable poses, clear errors for unreachable poses, grasp offsets."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("metaworld")

from partflow.errors import InputError, UnreachableError  # noqa: E402
from partflow.geometry.rigid import pose_error  # noqa: E402


@pytest.fixture(scope="module")
def sawyer(registry):
    return registry.get("embodiment", "sawyer").build()


def test_fk_of_ik_is_within_2mm_and_1deg_over_random_reachable_poses(sawyer):
    kin = sawyer.kinematics
    home = kin.data.qpos[kin.qpos_adr].copy()
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(25):
        joints = np.clip(home + rng.normal(scale=0.4, size=7), kin.lower, kin.upper)
        target = sawyer.forward_kinematics(joints)
        kin.data.qpos[kin.qpos_adr] = home  # solve from the home pose, not from the answer
        solution = sawyer.solve_ik(target)
        errors.append(pose_error(sawyer.forward_kinematics(solution), target))
        assert np.all(solution >= kin.lower - 1e-9) and np.all(solution <= kin.upper + 1e-9)
    errors = np.array(errors)
    assert errors[:, 0].max() < 0.002
    assert errors[:, 1].max() < 1.0


def test_unreachable_pose_is_a_clear_error(sawyer):
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]  # 3 m from a 1 m arm
    with pytest.raises(UnreachableError, match=r"no joint solution for the hand at \[3.0, 0.0, 0.5\]"):
        sawyer.solve_ik(far)
    with pytest.raises(InputError, match="4x4"):
        sawyer.solve_ik(np.eye(3))


def test_mocap_bounds_of_a_bound_scene_limit_reach(registry, sawyer):
    scene = registry.get("suite", "metaworld").build().make_scene("door-open")
    try:
        sawyer.bind_scene(scene)
        low_pose = scene.hand_pose()
        low_pose[2, 3] = 0.01  # below Meta-World's mocap floor
        with pytest.raises(UnreachableError, match="mocap box"):
            sawyer.solve_ik(low_pose)
    finally:
        sawyer.bind_scene(None)
        scene.close()


def test_grasp_offset_puts_the_canonical_origin_between_the_fingertips(registry, sawyer):
    """The canonical frame mapped through the offset lands on Meta-World's own TCP, approaching along the fingers."""
    scene = registry.get("suite", "metaworld").build().make_scene("door-open")
    try:
        hand = scene.hand_pose()
        canonical = hand @ sawyer.flange_from_gripper()
        np.testing.assert_allclose(canonical[:3, 3], scene.tcp_center(), atol=0.003)
        # pointing down at reset: the approach (+z) is world -z
        assert canonical[:3, 2] @ np.array([0, 0, -1.0]) > 0.99
        model = sawyer.gripper_model()
        assert 0.08 < model.max_width < 0.095 and len(model.finger_boxes) == 2
    finally:
        scene.close()
