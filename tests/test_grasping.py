"""The antipodal grasp detector (plugins/grasping) on synthetic single-view scenes rendered by open3d ray casting."""

from __future__ import annotations

import subprocess
import sys

import fcl
import numpy as np
import open3d as o3d
import partflow_grasping  # noqa: F401
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from partflow_grasping import plugin as grasping_plugin  # noqa: E402
from partflow_grasping.antipodal import AntipodalGraspDetector  # noqa: E402
from partflow_grasping.collision import VoxelCollider, gripper_in_collision  # noqa: E402
from partflow_grasping.gripper import GripperGeometry  # noqa: E402
from partflow_grasping.motion import facing_fraction  # noqa: E402
from partflow_grasping.params import AntipodalParams  # noqa: E402
from scipy.spatial.transform import Rotation

from partflow.errors import ConfigError, InputError, PlanningError
from partflow.interfaces import GripperModel
from partflow.params import build_params
from partflow.plugins import load_plugins

# ----------------------------------------------------------------------------------------------------------------------
# a realistic parallel-jaw gripper: 8.5 cm opening, fingers 1 x 2 x 4.5 cm (tips at z = 0), a palm box behind them

MAX_WIDTH = 0.085
FINGER_HALF = (0.005, 0.01, 0.0225)
GRIPPER = GripperModel(
    max_width=MAX_WIDTH,
    finger_depth=0.045,
    finger_boxes=(((-(MAX_WIDTH / 2 + 0.005), 0.0, -0.0225), FINGER_HALF),
                  (((MAX_WIDTH / 2 + 0.005), 0.0, -0.0225), FINGER_HALF)),
    palm_boxes=(((0.0, 0.0, -0.065), (MAX_WIDTH / 2 + 0.015, 0.02, 0.02)),),
)


# ----------------------------------------------------------------------------------------------------------------------
# scenes: boxes and cylinders, seen by one pinhole camera (open3d ray casting), with 0.5 mm depth noise


def box(size: tuple[float, float, float], centre: tuple[float, float, float]) -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_box(*size)
    mesh.translate(np.asarray(centre) - np.asarray(size) / 2)
    return mesh


def cylinder(radius: float, height: float, centre: tuple[float, float, float],
             axis: tuple[float, float, float] = (0, 0, 1)) -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_cylinder(radius, height, resolution=64, split=1)
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    rot, _ = Rotation.align_vectors([axis], [[0, 0, 1]])
    mesh.rotate(rot.as_matrix(), center=(0, 0, 0))
    mesh.translate(centre)
    return mesh


def render(parts: list, others: list, eye: tuple[float, float, float], target: tuple[float, float, float],
           *, size: tuple[int, int] = (240, 180), fov: float = 50.0, noise: float = 0.0005,
           seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Part points and scene points (the scene includes the part) seen from ``eye``."""
    scene = o3d.t.geometry.RaycastingScene()
    part_ids = {scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m)) for m in parts}
    for m in others:
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    rays = scene.create_rays_pinhole(fov_deg=fov, center=list(target), eye=list(eye), up=[0, 0, 1],
                                     width_px=size[0], height_px=size[1])
    hit = scene.cast_rays(rays)
    rays = rays.numpy().reshape(-1, 6)
    t = hit["t_hit"].numpy().reshape(-1)
    ids = hit["geometry_ids"].numpy().reshape(-1)
    ok = np.isfinite(t)
    direction = rays[ok, 3:] / np.linalg.norm(rays[ok, 3:], axis=1, keepdims=True)
    depth = t[ok] * np.linalg.norm(rays[ok, 3:], axis=1)
    depth += np.random.default_rng(seed).normal(0, noise, len(depth))
    points = rays[ok, :3] + direction * depth[:, None]
    is_part = np.isin(ids[ok], list(part_ids))
    return points[is_part], points


BAR_CENTRE = np.array([0.0, -0.05, 0.0])  # a 14 cm bar along x, 2 x 2 cm, 4 cm in front of a door at y = 0
BAR_AXIS = np.array([1.0, 0.0, 0.0])


def handle_scene() -> tuple[np.ndarray, np.ndarray]:
    bar = box((0.14, 0.02, 0.02), tuple(BAR_CENTRE))
    standoffs = [box((0.02, 0.04, 0.02), (x, -0.02, 0.0)) for x in (-0.06, 0.06)]
    door = box((0.5, 0.03, 0.5), (0.0, 0.015, 0.0))
    return render([bar, *standoffs], [door], eye=(0.15, -0.45, 0.2), target=(0.0, -0.03, 0.0))


CYL_RADIUS, CYL_HEIGHT = 0.03, 0.12


def cylinder_scene() -> tuple[np.ndarray, np.ndarray]:
    can = cylinder(CYL_RADIUS, CYL_HEIGHT, (0.0, 0.0, CYL_HEIGHT / 2))
    table = box((0.6, 0.6, 0.02), (0.0, 0.0, -0.01))
    return render([can], [table], eye=(0.3, -0.35, 0.35), target=(0.0, 0.0, 0.05))


BUTTON_FACE = np.array([0.0, -0.01, 0.0])  # a 3 cm disc, 1 cm proud of a wall at y = 0


def button_scene() -> tuple[np.ndarray, np.ndarray]:
    button = cylinder(0.015, 0.01, (0.0, -0.005, 0.0), axis=(0, 1, 0))
    wall = box((0.4, 0.03, 0.4), (0.0, 0.015, 0.0))
    return render([button], [wall], eye=(0.15, -0.35, 0.12), target=(0.0, 0.0, 0.0))


def translation(direction: np.ndarray, distance: float, frames: int = 9) -> np.ndarray:
    motion = np.tile(np.eye(4), (frames, 1, 1))
    motion[:, :3, 3] = np.linspace(0, distance, frames)[:, None] * np.asarray(direction, dtype=float)
    return motion


def points_in_gripper(points: np.ndarray, pose: np.ndarray, width: float) -> int:
    """Independent of fcl: how many points lie inside the gripper's boxes at ``pose`` (exact point-in-box)."""
    centres, halves = GripperGeometry.from_model(GRIPPER).boxes(width)
    local = (points - pose[:3, 3]) @ pose[:3, :3]
    inside = np.zeros(len(points), dtype=bool)
    for c, h in zip(centres, halves):
        inside |= np.all(np.abs(local - c) <= h, axis=1)
    return int(inside.sum())


def finger_region_centre(grasp) -> np.ndarray:
    """The middle of the volume between the fingers (half the finger depth behind the tips)."""
    return grasp.pose[:3, 3] - grasp.pose[:3, 2] * GRIPPER.finger_depth / 2


def assert_bar_grasp(grasp, scene: np.ndarray) -> None:
    """Fingers close across the bar, around its axis, wholly on it, without touching the scene."""
    assert grasp.kind == "grasp" and grasp.source == "antipodal"
    x, z = grasp.pose[:3, 0], grasp.pose[:3, 2]
    assert abs(x @ BAR_AXIS) < 0.26, "the fingers must close across the bar"
    assert abs(z @ BAR_AXIS) < 0.5, "the approach must not run along the bar"
    # the fingers sit wholly on the bar (14 cm long), and its axis passes between them, within the finger depth
    along_bar = (finger_region_centre(grasp) - BAR_CENTRE) @ BAR_AXIS
    assert abs(along_bar) < 0.07 - FINGER_HALF[1], "grasp the bar, not a standoff"
    rel = BAR_CENTRE + along_bar * BAR_AXIS - grasp.pose[:3, 3]
    along_x, along_z = rel @ x, rel @ z
    assert abs(along_x) < 0.006
    assert -GRIPPER.finger_depth < along_z < 0
    assert 0.02 <= grasp.width <= 0.04
    assert points_in_gripper(scene, grasp.pose, grasp.width) == 0


# ----------------------------------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def detector() -> AntipodalGraspDetector:
    return AntipodalGraspDetector(AntipodalParams())


@pytest.fixture(scope="module")
def handle() -> tuple[np.ndarray, np.ndarray]:
    return handle_scene()


@pytest.fixture(scope="module")
def can() -> tuple[np.ndarray, np.ndarray]:
    return cylinder_scene()


@pytest.fixture(scope="module")
def button() -> tuple[np.ndarray, np.ndarray]:
    return button_scene()


# ----------------------------------------------------------------------------------------------------------------------
# grasps


def test_box_handle_grasp_closes_across_the_bar(detector, handle) -> None:
    part, scene = handle
    grasps = detector.detect(part, scene, GRIPPER)
    assert grasps and grasps == sorted(grasps, key=lambda g: -g.score)
    assert_bar_grasp(grasps[0], scene)


def test_cylinder_grasp_closes_horizontally_through_the_axis(detector, can) -> None:
    part, scene = can
    grasps = detector.detect(part, scene, GRIPPER)
    best = grasps[0]
    x = best.pose[:3, 0]
    assert abs(x[2]) < 0.2, "the closing axis must be horizontal"
    assert 2 * CYL_RADIUS <= best.width <= 2 * CYL_RADIUS + 0.02
    # the can's axis runs between the fingers, centred between them
    centre = finger_region_centre(best)
    on_axis = np.array([0.0, 0.0, np.clip(centre[2], 0.0, CYL_HEIGHT)])
    rel = (on_axis - best.pose[:3, 3]) @ best.pose[:3, :3]
    assert abs(rel[0]) < 0.006
    assert abs(rel[1]) <= 0.012
    assert -GRIPPER.finger_depth <= rel[2] <= -0.005, "held by the pads, not pinched at the fingertips"
    assert points_in_gripper(scene, best.pose, best.width) == 0


def test_every_returned_grasp_passes_the_exposed_collision_check(detector, can) -> None:
    part, scene = can
    report = detector.detect_with_report(part, scene, GRIPPER)
    grasps = report.grasps
    collider = VoxelCollider(np.vstack([scene, part]), detector.params.collision_voxel_size)
    for g in grasps:
        assert 0 < g.width <= MAX_WIDTH
        assert not gripper_in_collision(g.pose, g.width, GRIPPER, collider=collider)
    diag = report.info
    assert diag["mode"] == "grasp" and diag["checked"] >= len(grasps)
    assert [g.pose.tolist() for g in detector.detect(part, scene, GRIPPER)] == [g.pose.tolist() for g in grasps]


def _top_down(origin: tuple[float, float, float]) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down, close along world x
    pose[:3, 3] = origin
    return pose


def test_hand_built_candidate_in_the_table_is_rejected(can) -> None:
    part, scene = can
    # fingertips 5 mm into the table, beside the can: the check the detector uses says "collides"
    assert gripper_in_collision(_top_down((0.0, 0.0, -0.005)), 0.075, GRIPPER, scene)
    # fingertips 2.5 cm below the can's top: free, the can's own points between the fingers do not count...
    assert not gripper_in_collision(_top_down((0.0, 0.0, CYL_HEIGHT - 0.025)), 0.075, GRIPPER, scene)
    # ...but the can's points where a finger would be do
    assert gripper_in_collision(_top_down((0.0, 0.0, CYL_HEIGHT - 0.025)), 0.04, GRIPPER, scene)
    # and so do those where the palm would be: fingertips 6 cm below the top bring the palm down on the can
    assert gripper_in_collision(_top_down((0.0, 0.0, CYL_HEIGHT - 0.06)), MAX_WIDTH, GRIPPER, scene)


@settings(max_examples=25, deadline=None)
@given(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-0.02, 0.15),
       st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       st.floats(0.0, MAX_WIDTH))
def test_fcl_check_agrees_with_exact_voxel_tests(x, y, z, quat, width) -> None:
    q = np.asarray(quat)
    if np.linalg.norm(q) < 1e-3:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    pose[:3, 3] = (x, y, z)
    collider = _can_collider()
    hit = gripper_in_collision(pose, width, GRIPPER, collider=collider)
    centres, halves = GripperGeometry.from_model(GRIPPER).boxes(width)
    local = (collider.centres - pose[:3, 3]) @ pose[:3, :3]
    v = collider.voxel_size
    inside = any(np.all(np.abs(local - c) <= h, axis=1).any() for c, h in zip(centres, halves))
    near = any(np.all(np.abs(local - c) <= h + v * np.sqrt(3) / 2, axis=1).any() for c, h in zip(centres, halves))
    if inside:
        assert hit, "a voxel centre inside a box must collide"
    if hit:
        assert near, "a collision needs a voxel cube touching a box"
    geometry = GripperGeometry.from_model(GRIPPER)
    if collider.certain_hits(pose[None], np.array([width]), geometry)[0]:
        assert hit, "the k-d tree pre-test may only claim collisions that fcl confirms"


_CAN_COLLIDER: list[VoxelCollider] = []


def _can_collider() -> VoxelCollider:
    if not _CAN_COLLIDER:
        part, scene = cylinder_scene()
        _CAN_COLLIDER.append(VoxelCollider(np.vstack([scene, part]), 0.005))
    return _CAN_COLLIDER[0]


# ----------------------------------------------------------------------------------------------------------------------
# asymmetric closing and compliant fingers (GripperModel.finger_travel, compliance_m)

THUMB = GripperModel(max_width=GRIPPER.max_width, finger_depth=GRIPPER.finger_depth,
                     finger_boxes=GRIPPER.finger_boxes, palm_boxes=GRIPPER.palm_boxes, finger_travel=(1.0, 0.0))
"""GRIPPER with its +x finger fixed: the -x finger does all the closing (a thumb against fixed fingers)."""


def test_a_one_sided_gripper_closes_only_its_moving_finger() -> None:
    thumb, jaw = GripperGeometry.from_model(THUMB), GripperGeometry.from_model(GRIPPER)
    plus = thumb.finger_side > 0
    for width in (MAX_WIDTH, 0.05, 0.0):
        centres, _ = thumb.boxes(width)
        np.testing.assert_allclose(centres[:2][plus], thumb.finger_centres[plus])  # the fixed finger stays
        np.testing.assert_allclose(centres[:2][~plus, 0], thumb.finger_centres[~plus, 0] + (MAX_WIDTH - width))
        assert thumb.gap(width)[1] == pytest.approx(thumb.gap(MAX_WIDTH)[1])
        assert thumb.gap(width)[1] - thumb.gap(width)[0] == pytest.approx(jaw.gap(width)[1] - jaw.gap(width)[0])
        jaw_centres, _ = jaw.boxes(width)  # the parallel jaw: each finger moves by half
        np.testing.assert_allclose(np.abs(jaw_centres[:2, 0] - jaw.finger_centres[:, 0]), (MAX_WIDTH - width) / 2)


def test_a_one_sided_grasp_puts_the_fixed_finger_against_the_part(detector, can) -> None:
    part, scene = can
    best = detector.detect(part, scene, THUMB)[0]
    thumb = GripperGeometry.from_model(THUMB)
    centre = finger_region_centre(best)
    on_axis = np.array([0.0, 0.0, np.clip(centre[2], 0.0, CYL_HEIGHT)])
    rel = (on_axis - best.pose[:3, 3]) @ best.pose[:3, :3]
    fixed_face = thumb.gap(MAX_WIDTH)[1]  # the fixed finger's inner face, the same at every opening
    clearance = fixed_face - rel[0] - CYL_RADIUS
    assert 0.0 <= clearance <= detector.params.collision_margin + 0.006, "the fixed finger waits beside the can"
    assert rel[0] > 0.005, "the parallel jaw's centring would put the can's axis at x = 0"
    centres, halves = thumb.boxes(best.width)
    local = (scene - best.pose[:3, 3]) @ best.pose[:3, :3]
    assert not any(np.all(np.abs(local - c) <= h, axis=1).any() for c, h in zip(centres, halves))


_SLAB = np.random.default_rng(7).uniform((-0.1, -0.1, -0.02), (0.1, 0.1, 0.02), (3000, 3))
_SLAB_COLLIDER: list[VoxelCollider] = []


def _broad_phase_reference(collider: VoxelCollider, rotation: np.ndarray, centre: np.ndarray,
                           half: np.ndarray) -> bool:
    """fcl's own answer: the box against every voxel cube, in fcl's broad-phase tree."""
    cube = fcl.Box(*[collider.voxel_size] * 3)
    manager = fcl.DynamicAABBTreeCollisionManager()
    manager.registerObjects([fcl.CollisionObject(cube, fcl.Transform(c)) for c in collider.centres])
    manager.setup()
    data = fcl.CollisionData(request=fcl.CollisionRequest())
    manager.collide(fcl.CollisionObject(fcl.Box(*(2 * half)), fcl.Transform(rotation, centre)), data,
                    fcl.defaultCollisionCallback)
    return bool(data.result.is_collision)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.floats(-0.12, 0.12), st.floats(-0.12, 0.12), st.floats(-0.05, 0.05),
       st.floats(0.0005, 0.03), st.floats(0.0005, 0.03), st.floats(0.0005, 0.03))
def test_box_collisions_agree_with_fcl_broad_phase(seed, x, y, z, hx, hy, hz) -> None:
    """The k-d tree + face-axis shortcut settles most cubes without fcl: it must give fcl's answer every time."""
    if not _SLAB_COLLIDER:
        _SLAB_COLLIDER.append(VoxelCollider(_SLAB, 0.005))
    collider = _SLAB_COLLIDER[0]
    rotation = Rotation.random(random_state=seed).as_matrix()
    centre, half = np.array([x, y, z]), np.array([hx, hy, hz])
    assert collider.box_collides(rotation, centre, half) == _broad_phase_reference(collider, rotation, centre, half)


def _pressed_into_a_table(depth: float) -> np.ndarray:
    """A top-down pose whose fingertips are ``depth`` below a table's points at z = 0 (palm far above)."""
    return _top_down((0.0, 0.0, -depth))


def test_a_compliance_margin_admits_a_grasp_that_touches_a_surface_by_less_than_it() -> None:
    xs = np.arange(-0.1, 0.1, 0.001)
    table = np.stack(np.meshgrid(xs, xs, [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    voxel = 0.002
    collider = VoxelCollider(table, voxel)
    soft = GripperModel(max_width=GRIPPER.max_width, finger_depth=GRIPPER.finger_depth,
                        finger_boxes=GRIPPER.finger_boxes, palm_boxes=GRIPPER.palm_boxes, compliance_m=0.004)
    touch = _pressed_into_a_table(0.002)  # the fingertips overlap the table's voxel cubes by 2 mm + half a voxel
    assert gripper_in_collision(touch, MAX_WIDTH, GRIPPER, collider=collider), "a rigid finger touching collides"
    assert not gripper_in_collision(touch, MAX_WIDTH, soft, collider=collider), "3 mm < the 4 mm margin"
    deep = _pressed_into_a_table(0.008)
    assert gripper_in_collision(deep, MAX_WIDTH, soft, collider=collider), "9 mm > the 4 mm margin"
    geometry = GripperGeometry.from_model(soft)  # the k-d tree pre-test honours the margin too
    assert not collider.certain_hits(touch[None], np.array([MAX_WIDTH]), geometry)[0]
    assert collider.certain_hits(_pressed_into_a_table(0.02)[None], np.array([MAX_WIDTH]), geometry)[0]


# ----------------------------------------------------------------------------------------------------------------------
# pushes and contacts


def test_pushed_button_gives_a_contact_along_the_push(detector, button) -> None:
    part, scene = button
    push = np.array([0.0, 1.0, 0.0])  # 2 cm into the wall
    report = detector.detect_with_report(part, scene, GRIPPER, translation(push, 0.02))
    grasps = report.grasps
    assert len(grasps) == 1
    contact = grasps[0]
    assert contact.kind == "contact" and contact.width == 0.0 and contact.source == "antipodal"
    assert contact.pose[:3, 2] @ push > np.cos(np.radians(3))
    assert np.linalg.norm(contact.pose[:3, 3] - BUTTON_FACE) < 0.003, "robust centre of the button's face"
    assert report.info["mode"] == "push" and report.info["contact_face_points"] > 0


def test_handle_pushed_down_gives_a_contact_on_the_middle_of_the_bar(detector, handle) -> None:
    part, scene = handle
    down = np.array([0.0, 0.0, -1.0])
    contact = detector.detect(part, scene, GRIPPER, translation(down, 0.03))[0]
    assert contact.kind == "contact"
    assert contact.pose[:3, 2] @ down > np.cos(np.radians(3))
    origin = contact.pose[:3, 3]
    assert abs(origin[2] - 0.01) < 0.003, "on the bar's top face"
    # the top face (bar and standoff tops) is T-shaped: its box centre lies off the bar, the contact must not
    assert abs(origin[0]) < 0.02 and abs(origin[1] - BAR_CENTRE[1]) < 0.006


def test_moving_away_from_the_surface_or_far_is_not_a_push(detector, button) -> None:
    part, scene = button
    for motion in (translation([0.0, -1.0, 0.0], 0.02), translation([0.0, 1.0, 0.0], 0.15)):
        # pulled out, or pressed 15 cm: no push (a push's error is about the contact), and the button (1 cm proud
        # of the wall) cannot be grasped
        with pytest.raises(PlanningError, match="no collision-free grasp.*collided"):
            detector.detect(part, scene, GRIPPER, motion)


def test_lifted_block_is_grasped_not_pushed(detector) -> None:
    block = box((0.04, 0.04, 0.06), (0.0, 0.0, 0.03))
    table = box((0.6, 0.6, 0.02), (0.0, 0.0, -0.01))
    part, scene = render([block], [table], eye=(0.3, -0.3, 0.4), target=(0.0, 0.0, 0.03))
    grasps = detector.detect(part, scene, GRIPPER, translation([0.0, 0.0, 1.0], 0.05))
    assert grasps[0].kind == "grasp"
    assert 0.04 <= grasps[0].width <= 0.06
    assert points_in_gripper(scene, grasps[0].pose, grasps[0].width) == 0


def test_rotating_part_is_grasped_not_pushed(detector, handle) -> None:
    part, scene = handle
    # the door swings 30 degrees about a hinge at x = -0.3 (vertical axis): short travel at first, but it rotates
    angles = np.radians(np.linspace(0, 30, 7))
    motion = np.tile(np.eye(4), (len(angles), 1, 1))
    hinge = np.array([-0.3, 0.0, 0.0])
    for n, a in enumerate(angles):
        rot = Rotation.from_rotvec([0.0, 0.0, -a]).as_matrix()
        motion[n, :3, :3] = rot
        motion[n, :3, 3] = hinge - rot @ hinge
    grasps = detector.detect(part, scene, GRIPPER, motion)
    assert grasps[0].kind == "grasp"


def test_flat_wide_panel_is_pushed_into_its_face(detector) -> None:
    panel = box((0.25, 0.01, 0.25), (0.0, -0.005, 0.0))  # flush on a wall at y = 0
    wall = box((0.6, 0.03, 0.6), (0.0, 0.015, 0.0))
    part, scene = render([panel], [wall], eye=(0.05, -0.5, 0.1), target=(0.0, 0.0, 0.0))
    report = detector.detect_with_report(part, scene, GRIPPER)
    grasps = report.grasps
    assert grasps[0].kind == "contact"
    assert grasps[0].pose[:3, 2] @ np.array([0.0, 1.0, 0.0]) > np.cos(np.radians(5))
    assert np.linalg.norm(grasps[0].pose[:3, 3] - np.array([0.0, -0.01, 0.0])) < 0.01
    assert report.info["mode"] == "contact-fallback"


# ----------------------------------------------------------------------------------------------------------------------
# invariance: a rigidly moved scene gives the moved grasp


def _random_transform(rotvec: tuple[float, float, float], shift: tuple[float, float, float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    t[:3, 3] = shift
    return t


_rotvecs = st.tuples(*[st.floats(-np.pi, np.pi)] * 3)
_shifts = st.tuples(*[st.floats(-1.0, 1.0)] * 3)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(_rotvecs, _shifts)
def test_handle_grasp_moves_with_the_scene(handle, rotvec, shift) -> None:
    part, scene = handle
    t = _random_transform(rotvec, shift)
    rot = t[:3, :3]
    params = AntipodalParams(approach_direction=tuple(rot @ np.array([0.0, 0.0, -1.0])))
    moved = AntipodalGraspDetector(params).detect(part @ rot.T + t[:3, 3], scene @ rot.T + t[:3, 3], GRIPPER)
    back = np.linalg.inv(t) @ moved[0].pose
    best = moved[0]
    best.pose = back
    assert_bar_grasp(best, scene)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(_rotvecs, _shifts)
def test_button_contact_moves_with_the_scene(button, rotvec, shift) -> None:
    part, scene = button
    t = _random_transform(rotvec, shift)
    rot = t[:3, :3]
    push = rot @ np.array([0.0, 1.0, 0.0])
    motion = translation(push, 0.02)
    contact = AntipodalGraspDetector().detect(part @ rot.T + t[:3, 3], scene @ rot.T + t[:3, 3], GRIPPER, motion)[0]
    assert contact.kind == "contact"
    assert contact.pose[:3, 2] @ push > np.cos(np.radians(3))
    assert np.linalg.norm(contact.pose[:3, 3] - (rot @ BUTTON_FACE + t[:3, 3])) < 0.003


# ----------------------------------------------------------------------------------------------------------------------
# errors


def test_bad_clouds_raise_input_errors(detector, can) -> None:
    part, scene = can
    with pytest.raises(InputError, match="part_points is empty"):
        detector.detect(np.zeros((0, 3)), scene, GRIPPER)
    with pytest.raises(InputError, match="scene_points is empty"):
        detector.detect(part, np.zeros((0, 3)), GRIPPER)
    bad = part.copy()
    bad[3] = np.nan
    with pytest.raises(InputError, match="NaN or infinite"):
        detector.detect(bad, scene, GRIPPER)
    bad_scene = scene.copy()
    bad_scene[0, 1] = np.inf
    with pytest.raises(InputError, match="scene_points has 1 of"):
        detector.detect(part, bad_scene, GRIPPER)
    with pytest.raises(InputError, match=r"shape \(M, 3\)"):
        detector.detect(part[:, :2], scene, GRIPPER)
    with pytest.raises(InputError, match="fewer than 3 distinct points"):
        detector.detect(np.repeat(part[:1], 20, axis=0), scene, GRIPPER)


def test_bad_motion_and_gripper_raise_input_errors(detector, can) -> None:
    part, scene = can
    with pytest.raises(InputError, match=r"part_motion must have shape \(N\+1, 4, 4\)"):
        detector.detect(part, scene, GRIPPER, np.eye(4))
    motion = translation([0.0, 0.0, 1.0], 0.02)
    motion[2, :3, :3] *= 2.0
    with pytest.raises(InputError, match=r"part_motion\[2\] rotation"):
        detector.detect(part, scene, GRIPPER, motion)
    one_finger = GripperModel(max_width=0.08, finger_depth=0.045, finger_boxes=(((0.045, 0, -0.02), FINGER_HALF),))
    with pytest.raises(InputError, match="both sides"):
        detector.detect(part, scene, one_finger)


def test_no_collision_free_grasp_is_a_planning_error_with_counts(detector) -> None:
    rng = np.random.default_rng(1)
    cube = rng.uniform(-0.015, 0.015, (3000, 3))
    axis = rng.integers(0, 3, len(cube))
    cube[np.arange(len(cube)), axis] = np.sign(cube[np.arange(len(cube)), axis]) * 0.015  # on the cube's faces
    clutter = rng.uniform(-0.12, 0.12, (40000, 3))
    clutter = clutter[np.abs(clutter).max(axis=1) > 0.022]  # a solid block of clutter 7 mm from every face
    with pytest.raises(PlanningError, match=r"sampled \d+ candidates .*; all \d+ checked collided with the scene"):
        detector.detect(cube, np.vstack([cube, clutter]), GRIPPER)


# ----------------------------------------------------------------------------------------------------------------------
# parameters and plugin


def test_params_are_validated() -> None:
    with pytest.raises(ValueError, match="num_samples"):
        AntipodalParams(num_samples=0)
    with pytest.raises(ValueError, match="collision_margin"):
        AntipodalParams(collision_margin=0.001, collision_voxel_size=0.005)
    with pytest.raises(ValueError, match="friction_cone_deg"):
        AntipodalParams(friction_cone_deg=95.0)
    with pytest.raises(ValueError, match="depths"):
        AntipodalParams(depths=())
    with pytest.raises(ValueError, match="approach_direction"):
        AntipodalParams(approach_direction=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="push_min_travel"):
        AntipodalParams(push_min_travel=0.1, push_max_travel=0.05)
    with pytest.raises(ConfigError, match="num_approaches"):
        build_params("grasp_detector 'antipodal'", AntipodalParams, {"num_approaches": -1})
    params = build_params("grasp_detector 'antipodal'", AntipodalParams,
                          {"depths": [0.01, 0.02], "viewpoint": [0, -1, 1], "friction_cone_deg": 15})
    assert params.depths == (0.01, 0.02) and params.viewpoint == (0.0, -1.0, 1.0)


def test_plugin_registers_the_detector_lazily() -> None:
    plugins = load_plugins(extra=[grasping_plugin], autoload=False)
    assert not plugins.failures
    spec = plugins.registry.get("grasp_detector", "antipodal")
    assert spec.params is AntipodalParams
    backend = spec.build({"num_samples": 32})
    assert isinstance(backend, AntipodalGraspDetector) and backend.params.num_samples == 32
    code = ("import sys, partflow_grasping.plugin; heavy = [m for m in ('open3d', 'fcl') if m in sys.modules]; "
            "sys.exit(f'imported {heavy}' if heavy else 0)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_viewpoint_orients_normals_toward_the_camera(can) -> None:
    part, scene = can
    eye = np.array([0.3, -0.35, 0.35])
    surface = AntipodalGraspDetector().estimate_surface(part, None, eye)
    assert np.all(np.einsum("ij,ij->i", surface.normals, eye - surface.points) >= 0)
    grasps = AntipodalGraspDetector(AntipodalParams(viewpoint=tuple(eye))).detect(part, scene, GRIPPER)
    assert abs(grasps[0].pose[2, 0]) < 0.2


def stem_scene() -> tuple[np.ndarray, np.ndarray]:
    """A button stem (2 cm across, 6 cm long along y) that sinks into its housing at y = 0, seen from the side, so
    that the stem's front face (the one a finger pushes) is seen edge-on: too few points face the push."""
    stem = cylinder(0.01, 0.06, (0.0, -0.03, 0.0), axis=(0, 1, 0))
    housing = box((0.2, 0.1, 0.2), (0.0, 0.05, 0.0))
    return render([stem], [housing], eye=(0.45, -0.15, 0.25), target=(0.0, -0.03, 0.0))


def test_a_stroke_into_the_housing_is_a_push_although_the_pushed_face_is_unseen(detector) -> None:
    part, scene = stem_scene()
    surface = detector.estimate_surface(part)
    assert facing_fraction(surface.normals, np.array([0.0, 1.0, 0.0]), 35.0).mean() < 0.15  # the face rule alone fails
    push = translation(np.array([0.0, 1.0, 0.0]), 0.03)
    contact = detector.detect(part, scene, GRIPPER, push)[0]
    assert contact.kind == "contact"
    assert contact.pose[:3, 2] @ np.array([0.0, 1.0, 0.0]) > 0.9  # it presses along the stroke
    # the same stem drawn away from the housing (pulled out) runs into nothing: it is held, not pushed
    pulled = detector.detect(part, scene, GRIPPER, translation(np.array([0.0, -1.0, 0.0]), 0.03))[0]
    assert pulled.kind == "grasp"


@pytest.mark.parametrize("min_neighbours", [0, 5])
def test_a_cloud_sampled_8mm_apart_gets_its_normals_only_with_a_grown_radius(min_neighbours) -> None:
    """A wall seen from afar (points 8.5 mm apart, normal +-x): the fixed 8 mm radius holds each point alone and
    open3d leaves the default +z; min_normal_neighbours grows the radius to twice the spacing."""
    ys, zs = np.meshgrid(np.arange(12) * 0.0085, np.arange(12) * 0.0085)
    wall = np.stack([np.full(ys.size, 0.5), ys.ravel(), zs.ravel() + 1.0], axis=1)
    detector = AntipodalGraspDetector(AntipodalParams(min_normal_neighbours=min_neighbours))
    surface = detector.estimate_surface(wall, viewpoint=np.array([-1.0, 0.05, 1.05]))
    along_x = np.abs(surface.normals[:, 0])
    if min_neighbours:
        assert np.median(along_x) > 0.99 and np.all(surface.normals[:, 0] < 0)  # toward the viewpoint
    else:
        assert np.median(along_x) < 0.01
