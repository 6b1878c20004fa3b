"""The Sawyer embodiment: IK round trip on random reachable poses, clear errors for unreachable poses, grasp offsets."""

from __future__ import annotations

import metaworld  # noqa: F401
import numpy as np
import pytest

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


def test_the_weld_lead_brings_a_stretched_hand_onto_its_target(registry):
    """Far out and low, the soft mocap weld leaves the hand ~2 cm short of a commanded pose; leading the mocap by the
    integral of the hand's error closes the gap (Meta-World's experts do the same by commanding deltas)."""
    from partflow_sawyer.embodiment import SawyerEmbodiment, _pose_from_mocap, _Run
    from partflow_sawyer.params import SawyerParams

    scene = registry.get("suite", "metaworld").build().make_scene("assembly")
    target = _pose_from_mocap(np.array([0.19, 0.83, 0.09]), np.array([1.0, 0.0, 1.0, 0.0]))
    errors = {}
    try:
        for gain in (0.0, SawyerParams().weld_gain):
            scene.reset(0)
            run = _Run(SawyerEmbodiment(SawyerParams(weld_gain=gain)), scene, plan=None, max_steps=80)
            for _ in range(80):
                run._step(target)
            errors[gain] = float(np.linalg.norm(scene.hand_pose()[:3, 3] - target[:3, 3]))
    finally:
        scene.close()
    assert errors[0.0] > 0.01, errors
    assert errors[SawyerParams().weld_gain] < 0.005, errors


class _HandOnRails:
    """A stand-in scene whose hand moves by a fixed step along x each time it is read."""

    def __init__(self, step: float):
        self.x, self.step = 0.0, step

    def hand_pose(self) -> np.ndarray:
        self.x += self.step
        pose = np.eye(4)
        pose[0, 3] = self.x
        return pose


@pytest.mark.parametrize(("speed", "stalls"), [(0.0, True), (0.005, False)])
def test_a_lagging_hand_stalls_only_when_it_stops_moving(speed, stalls):
    from partflow_sawyer.embodiment import SawyerEmbodiment, _Run

    embodiment = SawyerEmbodiment()
    scene = _HandOnRails(speed)
    run = _Run(embodiment, scene, plan=None, max_steps=100)
    command = np.eye(4)
    results = []
    for _ in range(2 * embodiment.params.stall_steps):
        command[0, 3] = scene.x + 0.05  # always 5 cm ahead of the hand (> stall_distance_m)
        results.append(run._stalled(command))
    assert any(results) is stalls
