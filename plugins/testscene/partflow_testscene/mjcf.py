"""The MJCF model of the test scene: floor, table, back wall, two cameras and a textured part on a mocap body.

Built as a string (no simulator import), so it can be inspected or saved without MuJoCo.
"""

from __future__ import annotations

import numpy as np

from partflow_testscene.motion import PANEL_HALF_EXTENTS

TABLE_TOP_Z = 0.40
"""Height of the table top (metres)."""
PART_GAP_M = 0.025
"""Clearance between the table top and the bottom of the part at its nominal start pose."""
NOMINAL_PART_POS = np.array([0.0, 0.0, TABLE_TOP_Z + PART_GAP_M + PANEL_HALF_EXTENTS[2]])
"""Centre of the part's panel at the nominal (un-jittered) start pose; its front faces -y."""

CAMERA_TARGET = NOMINAL_PART_POS + np.array([-0.02, -0.08, 0.035])
"""Where the cameras look: the middle of the region the part sweeps in the three motions."""
CAMERAS: dict[str, tuple[float, float, float]] = {
    # name: (azimuth from -y towards +x in degrees, elevation in degrees, distance to the target in metres); both sit
    # to the left of the part, the side its door swings open to and its box turns to, so its front face stays in view
    "front": (-25.0, 25.0, 0.65),
    "side": (-60.0, 30.0, 0.80),
}
"""The scene's cameras, placed on a sphere around :data:`CAMERA_TARGET`."""


def _fmt(v: np.ndarray | list[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def camera_placement(azimuth_deg: float, elevation_deg: float, distance: float,
                     target: np.ndarray = CAMERA_TARGET) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position and MuJoCo ``xyaxes`` (camera x = image right, y = image up) of a camera looking at ``target``."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    offset = distance * np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    pos = target + offset
    forward = -offset / np.linalg.norm(offset)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)  # = z_cam x x_cam with z_cam = -forward
    return pos, right, up


def scene_xml(*, width: int = 320, height: int = 240, fovy_deg: float = 45.0) -> str:
    """The MJCF text of the scene, with an offscreen buffer of at least ``width x height``."""
    hx, hy, hz = PANEL_HALF_EXTENTS
    cams = []
    for name, (az, el, dist) in CAMERAS.items():
        pos, right, up = camera_placement(az, el, dist)
        cams.append(f'<camera name="{name}" pos="{_fmt(pos)}" xyaxes="{_fmt(right)} {_fmt(up)}" '
                    f'fovy="{fovy_deg:.6g}"/>')
    cameras = "\n    ".join(cams)
    return f"""<mujoco model="partflow-testscene">
  <compiler angle="radian"/>
  <option gravity="0 0 0"/>
  <statistic extent="2" center="0 0 0.5"/>
  <visual>
    <global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>
    <quality offsamples="0"/>
    <map znear="0.01" zfar="5"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.95 0.95 0.97"
             width="64" height="64"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.33 0.36" rgb2="0.45 0.46 0.5"
             width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="4 4" texuniform="true"/>
    <texture name="wall" type="2d" builtin="checker" mark="edge" rgb1="0.68 0.62 0.54" rgb2="0.6 0.55 0.48"
             markrgb="0.45 0.42 0.4" width="64" height="64"/>
    <material name="wall" texture="wall" texrepeat="3 3" texuniform="true"/>
    <texture name="table" type="cube" builtin="flat" mark="random" random="0.2" rgb1="0.56 0.42 0.28"
             markrgb="0.46 0.33 0.21" width="128" height="128"/>
    <material name="table" texture="table"/>
    <texture name="part" type="cube" builtin="flat" mark="random" random="0.5" rgb1="0.97 0.86 0.3"
             markrgb="0.08 0.14 0.5" width="20" height="20"/>
    <material name="part" texture="part"/>
    <material name="handle" rgba="0.18 0.18 0.2 1"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0.6 -1.2 2.5" dir="-0.25 0.45 -1" diffuse="0.55 0.55 0.55"
           specular="0.05 0.05 0.05" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="floor"/>
    <geom name="table" type="box" pos="0 0.1 {TABLE_TOP_Z / 2:.6g}" size="0.5 0.4 {TABLE_TOP_Z / 2:.6g}"
          material="table"/>
    <geom name="wall" type="plane" pos="0 0.9 1" euler="1.5707963 0 0" size="2.5 1 0.05" material="wall"/>
    {cameras}
    <body name="part" mocap="true" pos="{_fmt(NOMINAL_PART_POS)}">
      <geom name="part_panel" type="box" size="{hx:.6g} {hy:.6g} {hz:.6g}" material="part"/>
      <geom name="part_handle" type="box" pos="{0.65 * hx:.6g} {-(hy + 0.014):.6g} 0" size="0.008 0.014 0.032"
            material="handle"/>
    </body>
  </worldbody>
</mujoco>
"""
