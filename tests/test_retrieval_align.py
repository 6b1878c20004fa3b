"""Rigid alignment of a retrieved demo onto the current part (partflow_registration.align, and the retrieval generator
that uses it): the yaw of the surface a handle is mounted on, a demo recorded at yaw 0 turned onto a part at yaw 30
degrees, and the hinge bend that keeps a door's points on their arc."""

from __future__ import annotations

import numpy as np
import pytest
from partflow_registration.align import (
    YawAlignment,
    hinge_bend,
    hinge_of,
    hinge_scale,
    is_horizontal,
    moved_hinge,
    normal_yaw,
    rot_z,
    support_normal,
    support_yaw,
    travel_yaw,
)
from partflow_registration.params import RetrievalParams

from partflow.types import CameraIntrinsics, Observation, PartMask

K = CameraIntrinsics(fx=260.0, fy=260.0, cx=79.5, cy=59.5, width=160, height=120)
EYE = np.array([0.0, 0.0, 0.55])
WALL_CENTRE = np.array([0.6, 0.0, 0.55])
"""Where the cabinet front stands (world, z up), seen by a camera at :data:`EYE` looking along +x."""
HANDLE_OUT = 0.03
"""How far the handle's centre stands in front of the wall."""


def _camera() -> np.ndarray:
    wfc = np.eye(4)
    wfc[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # x right, y down, z forward
    wfc[:3, 3] = EYE
    return wfc


def _hit_box(camera_from_body: np.ndarray, half: np.ndarray, rays: np.ndarray) -> np.ndarray:
    o, db = camera_from_body[:3, :3].T @ -camera_from_body[:3, 3], rays @ camera_from_body[:3, :3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o) / db, (half - o) / db
    near = np.nanmax(np.minimum(t1, t2), axis=-1)
    far = np.nanmin(np.maximum(t1, t2), axis=-1)
    return np.where((far >= near) & (near > 0), near, np.inf)


def _box_pose(yaw: float, centre: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rot_z(yaw)
    out[:3, 3] = centre
    return out


def _render(boxes: list[tuple[np.ndarray, np.ndarray]], part: int,
            world_from_camera: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB, depth and the mask of box ``part`` for (world pose, half size) boxes, seen by ``world_from_camera``
    (default :func:`_camera`); the background is far away."""
    v, u = np.mgrid[0:K.height, 0:K.width].astype(np.float64)
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1)
    camera_from_world = np.linalg.inv(_camera() if world_from_camera is None else world_from_camera)
    zs = np.stack([_hit_box(camera_from_world @ pose, half, rays) for pose, half in boxes])
    nearest = np.argmin(zs, axis=0)
    depth = np.min(zs, axis=0)
    depth = np.where(np.isfinite(depth), depth, 3.0).astype(np.float32)
    rgb = np.full(depth.shape + (3,), 90, dtype=np.uint8)
    rgb[nearest == part] = (200, 60, 40)
    return rgb, depth, (nearest == part) & (zs[part] < np.inf)


def _drawer(yaw: float, pulled: float) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """A drawer front turned by ``yaw`` (its outward normal points at the camera when yaw is 0), pulled out by
    ``pulled`` m along that normal, with a handle on it; also the drawer's world pose."""
    normal = rot_z(yaw) @ np.array([-1.0, 0.0, 0.0])
    centre = WALL_CENTRE + pulled * normal
    wall = _box_pose(yaw, centre)
    handle = _box_pose(yaw, centre + HANDLE_OUT * normal)
    return [(wall, np.array([0.01, 0.16, 0.12])), (handle, np.array([0.012, 0.05, 0.012]))], wall


def test_the_yaw_of_the_surface_behind_a_handle():
    for yaw in (0.0, np.radians(25.0), np.radians(-30.0)):
        rgb, depth, mask = _render(_drawer(yaw, 0.0)[0], part=1)
        got = support_yaw(depth, mask, K, _camera())
        assert got is not None
        # the outward normal (toward the camera) is the drawer's -x turned by the yaw
        assert abs(np.degrees(np.angle(np.exp(1j * (got - (yaw + np.pi)))))) < 1.0, (yaw, got)
    # a part standing on a horizontal plate: no yaw, but a horizontal support
    plate = (_box_pose(0.0, np.array([0.6, 0.0, 0.44])), np.array([0.3, 0.3, 0.01]))
    block = (_box_pose(0.4, np.array([0.6, 0.0, 0.47])), np.array([0.02, 0.02, 0.02]))
    rgb, depth, mask = _render([plate, block], part=1)
    normal = support_normal(depth, mask, K, _camera())
    assert normal_yaw(normal) is None and is_horizontal(normal)
    # nothing around the part (it floats in front of the far background): no support at all
    rgb, depth, mask = _render([block], part=0)
    assert support_normal(depth, mask, K, _camera()) is None


def test_an_alignment_turns_a_demo_motion_by_the_yaw():
    centre, here = np.array([0.6, 0.0, 0.5]), np.array([0.7, 0.1, 0.5])
    align = YawAlignment(np.radians(30.0), centre, here)
    pull = np.eye(4)
    pull[:3, 3] = (-0.15, 0.0, 0.0)                       # the demo's drawer comes 15 cm toward -x
    moved = align.matrix @ pull @ np.linalg.inv(align.matrix)  # T' = A T A^-1
    np.testing.assert_allclose(moved[:3, 3], rot_z(np.radians(30.0)) @ pull[:3, 3], atol=1e-12)
    np.testing.assert_allclose(align.apply(centre[None])[0], here, atol=1e-12)
    np.testing.assert_allclose(align.apply((centre + pull[:3, 3])[None])[0], transform(moved, here), atol=1e-12)
    # a free part turned so that the demo's travel points at the goal
    yaw = travel_yaw(np.zeros(3), np.array([0.0, 0.2, 0.0]), here, here + np.array([0.2, 0.0, 0.1]))
    assert yaw == pytest.approx(-np.pi / 2)
    assert travel_yaw(np.zeros(3), np.array([0.01, 0.0, 0.2]), here, here + 0.3) == 0.0  # a lift has no direction


def transform(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    return t[:3, :3] @ p + t[:3, 3]


def _door(angles_deg, axis_point=(0.7, 0.2, 0.0)) -> np.ndarray:
    out = []
    for a in angles_deg:
        pose = np.eye(4)
        pose[:3, :3] = rot_z(np.radians(a))
        pose[:3, 3] = np.asarray(axis_point) - pose[:3, :3] @ np.asarray(axis_point)
        out.append(pose @ _box_pose(0.1, np.array([0.7, -0.1, 0.5])))
    return np.stack(out)


def test_a_hinge_is_found_and_its_bend_keeps_points_on_the_arc():
    angles = np.linspace(0.0, 70.0, 8)
    hinge = hinge_of(_door(angles))
    assert hinge is not None and abs(hinge.axis[2]) > 0.999
    np.testing.assert_allclose(hinge.point[:2], (0.7, 0.2), atol=1e-9)
    np.testing.assert_allclose(np.degrees(hinge.angles) * np.sign(hinge.axis[2]), angles, atol=1e-6)
    # motions that are not one fixed axis
    slide = np.stack([_box_pose(0.0, np.array([0.7 - 0.02 * k, 0.0, 0.5])) for k in range(8)])
    assert hinge_of(slide) is None
    lift_then_tilt = np.concatenate([slide[:4], _door(np.linspace(10, 90, 4), axis_point=(0.62, 0.0, 0.0))])
    assert hinge_of(lift_then_tilt) is None

    # a handle at frame 0, the door turned by 70 degrees at the end; the goal lies at 50 degrees, a bit off the arc
    start = np.array([[0.66, -0.1, 0.5], [0.67, -0.12, 0.52], [0.66, -0.08, 0.48]])
    pivot = hinge.point

    def turn(deg: float, p: np.ndarray) -> np.ndarray:
        return (p - pivot) @ rot_z(np.radians(deg) * np.sign(hinge.axis[2])).T + pivot

    last = turn(70.0, start)
    goal = turn(50.0, start.mean(axis=0)[None])[0] + np.array([0.01, 0.0, 0.0])
    scale = hinge_scale(hinge, start.mean(axis=0), goal)
    assert scale == pytest.approx(50.0 / 70.0, abs=0.03)
    bent = hinge_bend(last, hinge, len(angles) - 1, scale)
    np.testing.assert_allclose(np.linalg.norm((bent - pivot)[:, :2], axis=1),
                               np.linalg.norm((last - pivot)[:, :2], axis=1), atol=1e-9)  # still on the arc
    np.testing.assert_allclose(bent[:, 2], last[:, 2], atol=1e-9)
    assert np.linalg.norm(bent.mean(axis=0) - goal) < 0.02 < np.linalg.norm(last.mean(axis=0) - goal)
    assert hinge_scale(hinge, start.mean(axis=0), turn(200.0, start.mean(axis=0)[None])[0]) == 1.5  # clipped
    # carried by an alignment, the hinge turns and moves with the demo
    align = YawAlignment(np.radians(30.0), np.array([0.7, -0.1, 0.5]), np.array([0.6, 0.0, 0.5]))
    moved = moved_hinge(hinge, align)
    np.testing.assert_allclose(moved.point, align.apply(hinge.point[None])[0])
    np.testing.assert_allclose(moved.axis, hinge.axis, atol=1e-12)  # a vertical axis stays vertical


@pytest.fixture()
def yawed_demo(tmp_path):
    """One recorded 'slide' clip of a drawer at yaw 0 pulled 15 cm in 4 frames."""
    from partflow.dataset import Clip, write_clip

    frames = [_drawer(0.0, 0.05 * k) for k in range(4)]
    rendered = [_render(boxes, part=1) for boxes, _ in frames]
    clip = Clip(rgb=np.stack([r[0] for r in rendered]), depth=np.stack([r[1] for r in rendered]),
                masks=np.stack([r[2] for r in rendered]), world_from_camera=_camera(), intrinsics=K, suite="test",
                task="slide", sentence="pull the drawer", camera="front", seed=100, source="ray-cast drawer",
                part_poses=np.stack([pose for _, pose in frames]))
    write_clip(tmp_path / "slide" / "front" / "seed_00100.h5", clip)
    return tmp_path


@pytest.mark.parametrize("align", ["yaw", "translation"])
def test_a_demo_at_yaw_0_pulls_a_drawer_at_yaw_30_along_its_own_normal(yawed_demo, align):
    from partflow_registration.retrieval import RetrievalGenerator, part_centroid

    yaw = np.radians(30.0)
    rgb, depth, mask = _render(_drawer(yaw, 0.0)[0], part=1)
    obs = Observation(rgb=rgb, depth=depth, intrinsics=K, world_from_camera=_camera(), camera="front")
    video = RetrievalGenerator(RetrievalParams(data=str(yawed_demo), align=align)).generate(
        obs, "pull the drawer", PartMask(mask=mask, source="test"))
    start = part_centroid(video.depth[0], video.masks[0], K, _camera())
    end = part_centroid(video.depth[-1], video.masks[-1], K, _camera())
    pulled = end - start
    direction = np.degrees(np.arctan2(pulled[1], pulled[0]))
    want = np.degrees(yaw) + 180.0 if align == "yaw" else 180.0  # the turned normal, or the demo's own -x
    assert abs((direction - want + 180.0) % 360.0 - 180.0) < 3.0, (align, direction)
    assert np.linalg.norm(pulled[:2]) == pytest.approx(0.15, abs=0.01)
    assert video.info["yaw_from"] == ("surface" if align == "yaw" else "none")
    assert video.info["yaw_deg"] == pytest.approx(30.0 if align == "yaw" else 0.0, abs=1.0)


def _tabletop(block_xy, target_xy) -> tuple[np.ndarray, np.ndarray]:
    """Depth and block mask of a block and a target box standing on a horizontal plate."""
    plate = (_box_pose(0.0, np.array([0.7, 0.0, 0.44])), np.array([0.4, 0.4, 0.01]))
    block = (_box_pose(0.3, np.array([*block_xy, 0.47])), np.array([0.02, 0.02, 0.02]))
    target = (_box_pose(0.0, np.array([*target_xy, 0.48])), np.array([0.03, 0.05, 0.03]))
    _, depth, mask = _render([plate, block, target], part=1)
    return depth, mask


def test_a_demos_target_is_found_again_in_the_current_scene():
    from partflow_registration.scene_goal import SceneView, scene_goal, support_height

    def view(depth, mask):
        return SceneView(depth, mask, K, _camera(), support_height(depth, mask, K, _camera()))

    demo = view(*_tabletop((0.62, 0.10), (0.66, -0.08)))
    assert demo.support_height == pytest.approx(0.45, abs=0.015)
    demo_end = np.array([0.66, -0.08, 0.52])                    # the demo's block ended on its target
    here = view(*_tabletop((0.64, -0.12), (0.70, 0.09)))         # the target now stands elsewhere
    goal, fit = scene_goal(demo, demo_end, here)
    assert fit > 0.8
    np.testing.assert_allclose(goal, [0.70, 0.09, 0.52], atol=0.015)
    # no target in the current scene: the best shift lays few of the demo's target cells on anything
    depth, mask = _tabletop((0.64, -0.12), (2.0, 2.0))
    _, fit = scene_goal(demo, demo_end, view(depth, mask))
    assert fit < 0.5


def _carry_scene(block: np.ndarray, target_xy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    plate = (_box_pose(0.0, np.array([0.7, 0.0, 0.44])), np.array([0.4, 0.4, 0.01]))
    target = (_box_pose(0.0, np.array([*target_xy, 0.48])), np.array([0.03, 0.05, 0.03]))
    return _render([plate, (block, np.array([0.02, 0.02, 0.02])), target], part=1)


@pytest.mark.parametrize("use_scene", [True, False])
def test_retrieval_carries_a_block_to_where_the_demos_target_stands_now(tmp_path, use_scene):
    from partflow_registration.retrieval import RetrievalGenerator, part_centroid

    from partflow.dataset import Clip, write_clip

    path = np.linspace([0.62, 0.10, 0.47], [0.66, -0.08, 0.53], 4)  # onto the target's top
    poses = np.stack([_box_pose(0.3, p) for p in path])
    frames = [_carry_scene(pose, (0.66, -0.08)) for pose in poses]
    clip = Clip(rgb=np.stack([f[0] for f in frames]), depth=np.stack([f[1] for f in frames]),
                masks=np.stack([f[2] for f in frames]), world_from_camera=_camera(), intrinsics=K, suite="test",
                task="carry", sentence="put the block on the box", camera="front", seed=100, source="ray-cast carry",
                part_poses=poses)
    write_clip(tmp_path / "carry" / "front" / "seed_00100.h5", clip)
    rgb, depth, mask = _carry_scene(_box_pose(0.3, np.array([0.64, -0.12, 0.47])), (0.70, 0.09))
    obs = Observation(rgb=rgb, depth=depth, intrinsics=K, world_from_camera=_camera(), camera="front")
    video = RetrievalGenerator(RetrievalParams(data=str(tmp_path), scene_goal=use_scene)).generate(
        obs, "carry", PartMask(mask=mask, source="test"))
    end = part_centroid(video.depth[-1], video.masks[-1], K, _camera())
    demo_end = part_centroid(clip.depth[-1], clip.masks[-1], K, _camera())
    on_target = demo_end + np.array([0.04, 0.17, 0.0])  # the demo's end, moved with its target
    if use_scene:
        assert video.info["scene_fit"] > 0.8 and video.info["yaw_from"] == "none"
        np.testing.assert_allclose(end, on_target, atol=0.015)
    else:
        # shifted by the start offset alone, the demo's block leaves the view, far from the target
        assert "scene_fit" not in video.info and not video.masks[-1].any()


def _wide_handle(pulled: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The drawer of :func:`_drawer` at yaw 0 with a handle twice as wide as the demo's."""
    boxes, _ = _drawer(0.0, pulled)
    (wall, wall_half), (handle, _) = boxes
    return [(wall, wall_half), (handle, np.array([0.012, 0.10, 0.012]))]


@pytest.mark.parametrize("appearance", ["demo", "current"])
def test_appearance_current_moves_this_part_by_the_demos_motion(yawed_demo, appearance):
    from partflow_registration.retrieval import RetrievalGenerator, part_centroid

    rgb, depth, mask = _render(_wide_handle(0.0), part=1)
    obs = Observation(rgb=rgb, depth=depth, intrinsics=K, world_from_camera=_camera(), camera="front")
    video = RetrievalGenerator(RetrievalParams(data=str(yawed_demo), appearance=appearance)).generate(
        obs, "pull the drawer", PartMask(mask=mask, source="test"))
    pulled = part_centroid(video.depth[-1], video.masks[-1], K, _camera()) - part_centroid(depth, mask, K, _camera())
    np.testing.assert_allclose(pulled, [-0.15, 0.0, 0.0], atol=0.01)
    # the last frame shows this (wide) handle where the demo's motion took it, or the demo's narrow one
    _, truth_depth, truth_mask = _render(_wide_handle(0.15), part=1)
    _, _, demo_mask = _render(_drawer(0.0, 0.15)[0], part=1)
    want = truth_mask if appearance == "current" else demo_mask

    def extent(m: np.ndarray) -> tuple[int, int, int, int]:   # a splat nearing the camera has holes: compare boxes
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        return rows[0], rows[-1], cols[0], cols[-1]

    np.testing.assert_allclose(extent(video.masks[-1]), extent(want), atol=2)
    assert extent(truth_mask)[3] - extent(truth_mask)[2] > 1.5 * (extent(demo_mask)[3] - extent(demo_mask)[2])
    if appearance == "current":
        on = truth_mask & video.masks[-1]
        assert np.median(np.abs(video.depth[-1][on] - truth_depth[on])) < 0.005


@pytest.mark.parametrize("carry", [True, False])
def test_carry_tracked_moves_the_drawer_front_with_its_handle(yawed_demo, carry):
    """The demo's masks hold the handle alone; with carry_tracked the drawer front around it (the tracked region)
    is moved by the demo's recorded motion too, so the last frame's front stands where the pulled drawer's does."""
    from partflow_registration.retrieval import RetrievalGenerator

    rgb, depth, mask = _render(_drawer(0.0, 0.0)[0], part=1)
    front = _render(_drawer(0.0, 0.0)[0], part=0)[2]
    obs = Observation(rgb=rgb, depth=depth, intrinsics=K, world_from_camera=_camera(), camera="front")
    video = RetrievalGenerator(RetrievalParams(data=str(yawed_demo), carry_tracked=carry)).generate(
        obs, "pull the drawer", PartMask(mask=mask, source="test", track_mask=front | mask))
    _, truth_depth, truth_front = _render(_drawer(0.0, 0.15)[0], part=0)
    on = truth_front & ~video.masks[-1]
    error = np.median(np.abs(video.depth[-1][on] - truth_depth[on]))
    assert (error < 0.005) if carry else (error > 0.1)
    np.testing.assert_array_equal(video.masks[-1].any(), True)  # the mask stays the handle's
    assert video.masks[-1].sum() < 0.2 * truth_front.sum()


@pytest.mark.parametrize("option", [{"appearance": "current"}, {"carry_tracked": True}])
def test_appearance_current_and_carry_tracked_need_recorded_part_poses(tmp_path, option):
    from partflow_registration.retrieval import RetrievalGenerator

    from partflow.dataset import Clip, write_clip
    from partflow.errors import DatasetError

    rendered = [_render(_drawer(0.0, 0.05 * k)[0], part=1) for k in range(3)]
    clip = Clip(rgb=np.stack([r[0] for r in rendered]), depth=np.stack([r[1] for r in rendered]),
                masks=np.stack([r[2] for r in rendered]), world_from_camera=_camera(), intrinsics=K, suite="test",
                task="slide", sentence="pull the drawer", camera="front", seed=100, source="ray-cast drawer")
    write_clip(tmp_path / "slide" / "front" / "seed_00100.h5", clip)
    rgb, depth, mask = rendered[0]
    obs = Observation(rgb=rgb, depth=depth, intrinsics=K, world_from_camera=_camera(), camera="front")
    front = _render(_drawer(0.0, 0.0)[0], part=0)[2]
    with pytest.raises(DatasetError, match=f"{next(iter(option))}.*holds no part poses"):
        RetrievalGenerator(RetrievalParams(data=str(tmp_path), **option)).generate(
            obs, "pull the drawer", PartMask(mask=mask, source="test", track_mask=front | mask))


def _door_front(width: float, handle_y: float = -0.08) -> tuple[np.ndarray, np.ndarray]:
    """Depth and handle mask of a door panel facing the camera, its left edge (-y side) 5 cm past the handle and its
    hinge edge (+y) ``width`` from that one; the room behind is far away."""
    left = handle_y - 0.05
    panel = (_box_pose(0.0, np.array([0.62, left + width / 2, 0.55])), np.array([0.01, width / 2, 0.12]))
    handle = (_box_pose(0.0, np.array([0.62 - 0.03, handle_y, 0.55])), np.array([0.012, 0.01, 0.05]))
    _, depth, mask = _render([panel, handle], part=1)
    return depth, mask


@pytest.mark.parametrize("width", [0.22, 0.26])
def test_the_handle_to_hinge_edge_distance_is_measured_along_the_door(width):
    from partflow_registration.hinge_edge import edge_distance

    depth, mask = _door_front(width)
    normal = np.array([-1.0, 0.0, 0.0])
    handle = np.array([0.59, -0.08, 0.55])
    toward_hinge = edge_distance(depth, mask, K, _camera(), normal, handle + [0.0, 1.0, 0.0])
    toward_left = edge_distance(depth, mask, K, _camera(), normal, handle - [0.0, 1.0, 0.0])
    assert toward_hinge == pytest.approx(width - 0.05, abs=0.006)
    assert toward_left == pytest.approx(0.05, abs=0.006)


def test_a_demos_hinge_moves_across_a_wider_door_by_the_width_difference():
    from partflow_registration.align import Hinge
    from partflow_registration.hinge_edge import scene_hinge

    hinge = Hinge(np.array([0.0, 0.0, 1.0]), np.array([0.63, 0.09, 0.0]), np.linspace(0.0, 1.2, 5))
    normal, here = np.array([-1.0, 0.0, 0.0]), np.array([0.59, -0.08, 0.55])
    moved, shift = scene_hinge(hinge, 0.17, 0.21, normal, here)
    assert shift == pytest.approx(0.04)
    np.testing.assert_allclose(moved.point, [0.63, 0.13, 0.0], atol=1e-12)   # away from the handle, along the door
    np.testing.assert_allclose(moved.angles, hinge.angles)
    for demo_edge, here_edge in ((None, 0.2), (0.17, None), (0.05, 0.30)):      # unknown, or a mismeasured edge
        same, none = scene_hinge(hinge, demo_edge, here_edge, normal, here)
        assert none == 0.0 and same is hinge


def test_hinge_from_scene_needs_the_current_parts_appearance():
    with pytest.raises(ValueError, match="needs appearance = 'current'"):
        RetrievalParams(data="d", hinge_from_scene=True)
    assert RetrievalParams(data="d", hinge_from_scene=True, appearance="current").hinge_from_scene


def test_hinge_turns_are_the_recorded_door_motion():
    from partflow_registration.align import hinge_turns

    poses = _door(np.linspace(0.0, 70.0, 6))
    hinge = hinge_of(poses)
    np.testing.assert_allclose(hinge_turns(hinge), poses @ np.linalg.inv(poses[0]), atol=1e-9)


def _ring_scene(centre_xy, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Depth and block mask: a block on a plate and a ring of 10 wall boxes (a bowl) of ``radius`` around
    ``centre_xy``."""
    plate = (_box_pose(0.0, np.array([0.7, 0.0, 0.14])), np.array([0.4, 0.4, 0.01]))  # seen from 40 cm above
    block = (_box_pose(0.3, np.array([0.62, 0.12, 0.17])), np.array([0.02, 0.02, 0.02]))
    walls = []
    for a in np.linspace(0.0, 2 * np.pi, 10, endpoint=False):
        at = np.array([centre_xy[0] + radius * np.cos(a), centre_xy[1] + radius * np.sin(a), 0.17])
        walls.append((_box_pose(a, at), np.array([0.004, radius * np.tan(np.pi / 10), 0.02])))
    _, depth, mask = _render([plate, block, *walls], part=1, world_from_camera=_down_camera())
    return depth, mask


def _down_camera() -> np.ndarray:
    """:func:`_camera` pitched 40 degrees down, looking at the plate from 40 cm above its far side."""
    pitch = np.radians(40.0)
    down = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(pitch), -np.sin(pitch)], [0.0, np.sin(pitch), np.cos(pitch)]])
    wfc = _camera()
    wfc[:3, :3] = wfc[:3, :3] @ down.T
    wfc[:3, 3] = [0.28, 0.0, 0.55]
    return wfc


def test_the_refined_scene_goal_centres_a_bowl_of_another_size():
    from partflow_registration.scene_goal import SceneView, scene_goal, support_height

    def view(depth, mask):
        return SceneView(depth, mask, K, _down_camera(), support_height(depth, mask, K, _down_camera()))

    demo = view(*_ring_scene((0.70, -0.08), 0.05))
    here = view(*_ring_scene((0.74, -0.02), 0.075))          # a wider bowl, elsewhere
    demo_end = np.array([0.70, -0.08, 0.17])                 # the demo's block ended in its bowl's centre
    errors = {}
    for refine in (False, True):
        goal, fit = scene_goal(demo, demo_end, here, refine)
        assert fit > 0.3
        errors[refine] = float(np.linalg.norm(goal[:2] - [0.74, -0.02]))
    assert errors[True] < 0.01 and errors[True] < errors[False], errors
