"""Gripper-versus-point-cloud collision checks with python-fcl.

The cloud becomes one axis-aligned cube per occupied voxel, centred on the centroid of the voxel's points, in an fcl
dynamic AABB tree; each gripper box (:class:`~partflow_grasping.gripper.GripperGeometry`) is an ``fcl.Box`` placed at
the candidate pose. A cube reaches at most sqrt(3)/2 voxel beyond the points it stands for (its half diagonal; half a
voxel along the grid axes), which is why the detector's clearance (``collision_margin``) must be at least that: the
part's own points between the fingers then never touch the fingers, while part points in the way of a finger or of
the palm do.
"""

from __future__ import annotations

import fcl
import numpy as np
from scipy.spatial import cKDTree

from partflow.interfaces import GripperModel
from partflow_grasping.gripper import GripperGeometry


def _stop_at_first_hit(o1: fcl.CollisionObject, o2: fcl.CollisionObject, data: fcl.CollisionData) -> bool:
    """Broad-phase callback: narrow-phase test of one pair, done as soon as anything collides."""
    if not data.done:
        fcl.collide(o1, o2, data.request, data.result)
        data.done = bool(data.result.is_collision)
    return data.done


def voxel_centroids(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Centroid of the points in each occupied cell of a world-aligned grid of ``voxel_size`` (K, 3)."""
    if len(points) == 0:
        return np.zeros((0, 3))
    cells = np.floor(points / voxel_size).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, points)
    return sums / counts[:, None]


class VoxelCollider:
    """A point cloud as voxel cubes in an fcl broad-phase tree, queried with gripper boxes.

    ``bounds`` (lo, hi) crops the cloud to an axis-aligned box first; points outside it cannot be reached by the
    candidates being checked, and leaving them out keeps the tree small.
    """

    def __init__(self, points: np.ndarray, voxel_size: float,
                 bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if bounds is not None:
            lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
            points = points[np.all((points >= lo) & (points <= hi), axis=1)]
        self.voxel_size = float(voxel_size)
        self.centres = voxel_centroids(points, self.voxel_size)
        self._manager: fcl.DynamicAABBTreeCollisionManager | None = None
        if len(self.centres):
            cube = fcl.Box(self.voxel_size, self.voxel_size, self.voxel_size)  # one shared geometry for all voxels
            self._objects = [fcl.CollisionObject(cube, fcl.Transform(c)) for c in self.centres]
            self._manager = fcl.DynamicAABBTreeCollisionManager()
            self._manager.registerObjects(self._objects)
            self._manager.setup()
        self._request = fcl.CollisionRequest()
        self._boxes: dict[tuple[float, float, float], fcl.CollisionObject] = {}
        self._tree: cKDTree | None = None

    @property
    def num_voxels(self) -> int:
        """Number of occupied voxels (cubes in the tree)."""
        return len(self.centres)

    @property
    def tree(self) -> cKDTree:
        """A k-d tree over the voxel centres (built on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.centres if len(self.centres) else np.zeros((0, 3)))
        return self._tree

    def box_collides(self, rotation: np.ndarray, centre: np.ndarray, half_extents: np.ndarray) -> bool:
        """Whether a box (world ``rotation`` and ``centre``, ``half_extents``) overlaps any voxel cube."""
        if self._manager is None:
            return False
        key = tuple(float(v) for v in half_extents)
        box = self._boxes.get(key)
        if box is None:
            box = self._boxes[key] = fcl.CollisionObject(fcl.Box(*(2 * np.asarray(key))), fcl.Transform())
        box.setTransform(fcl.Transform(np.asarray(rotation, np.float64), np.asarray(centre, np.float64)))
        data = fcl.CollisionData(request=self._request)
        self._manager.collide(box, data, _stop_at_first_hit)
        return bool(data.result.is_collision)

    def gripper_collides(self, pose: np.ndarray, width: float, gripper: GripperGeometry) -> bool:
        """Whether any finger (at opening ``width``) or palm box of ``gripper`` placed at ``pose`` hits the cloud
        (a finger only where it presses deeper than the gripper's compliance margin).

        The palm boxes are tested first: they are the largest and the likeliest to hit, and the test stops at the
        first box that does.
        """
        rotation, origin = pose[:3, :3], pose[:3, 3]
        centres, halves = gripper.collision_boxes(width)
        order = np.argsort(-np.prod(halves, axis=1), kind="stable")
        return any(self.box_collides(rotation, origin + rotation @ centres[i], halves[i]) for i in order)

    def certain_hits(self, poses: np.ndarray, widths: np.ndarray, gripper: GripperGeometry) -> np.ndarray:
        """A fast partial test for many poses at once: True where a voxel centre lies inside a box for sure.

        Balls inscribed in each box are probed with a k-d tree; a voxel centre inside such a ball is inside the box,
        so its cube overlaps the box and :meth:`gripper_collides` would say True as well. False means "unknown".
        """
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        hits = np.zeros(len(poses), dtype=bool)
        if self._manager is None or len(poses) == 0:
            return hits
        balls, radii, moves = gripper.inscribed_balls()
        closing = gripper.max_width - np.asarray(widths, dtype=np.float64)  # (P,)
        local = np.broadcast_to(balls, (len(poses), *balls.shape)).copy()
        local[..., 0] += moves[None, :] * closing[:, None]
        world = np.einsum("pij,pbj->pbi", poses[:, :3, :3], local) + poses[:, None, :3, 3]
        for r in np.unique(radii):
            sel = radii == r
            dist, _ = self.tree.query(world[:, sel].reshape(-1, 3), k=1, distance_upper_bound=r)
            hits |= np.isfinite(dist).reshape(len(poses), -1).any(axis=1)
        return hits


def gripper_in_collision(pose: np.ndarray, width: float, gripper: GripperModel | GripperGeometry,
                         scene_points: np.ndarray | None = None, *, collider: VoxelCollider | None = None,
                         voxel_size: float = 0.005) -> bool:
    """The detector's collision check: does ``gripper`` at world ``pose`` with opening ``width`` hit the cloud?

    Give either ``scene_points`` (voxelised at ``voxel_size``, as the detector does with ``collision_voxel_size``) or
    a prebuilt ``collider``. The detector checks grasps against the scene *with* the part's points: only the points
    strictly between the fingers are free.
    """
    geometry = gripper if isinstance(gripper, GripperGeometry) else GripperGeometry.from_model(gripper)
    if collider is None:
        if scene_points is None:
            raise ValueError("gripper_in_collision needs scene_points or a collider")
        collider = VoxelCollider(scene_points, voxel_size)
    return collider.gripper_collides(np.asarray(pose, dtype=np.float64), float(width), geometry)
