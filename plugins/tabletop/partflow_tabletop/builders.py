"""The tabletop's objects, generated from a few sizes: table, pedestal, cabinets (drawer or hinged door), bowl, block,
cup. Every moving part keeps :data:`CLEARANCE` from anything it could touch (MuJoCo sticks on touching parts)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from partflow_tabletop.objects import Geom, Joint, Link, ObjectModel

CLEARANCE = 0.004
"""Gap (m) between a moving part and the body it moves in, and between a door and the table."""
WALL = 0.006
"""Half thickness (m) of cabinet panels."""
HANDLE_SHAPES = ("bar", "rod", "block")
DOOR_HANDLE_INSET = 0.065
"""Distance (m) from a door's free edge to its handle: a hand open around the handle keeps both fingers over the door
(at 3.5 cm the outer finger reached past the edge into the carcass)."""
"""Handle shapes a cabinet's drawer or door is drawn with."""

RGBA = tuple[float, float, float, float]


def box(half: tuple[float, float, float], pos: tuple[float, float, float], rgba: RGBA, role: str = "",
        rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Geom:
    """A box geom (half extents ``half``)."""
    return Geom("box", tuple(float(h) for h in half), tuple(float(p) for p in pos), rpy, rgba, role)


def table(half: tuple[float, float, float], rgba: RGBA) -> ObjectModel:
    """A solid table (its frame on the floor under the top's centre)."""
    return ObjectModel("table", (Link("top", (box(half, (0.0, 0.0, half[2]), rgba),)),))


def pedestal(half: tuple[float, float, float], rgba: RGBA) -> ObjectModel:
    """The robot's pedestal (frame on the floor; its top is the mount)."""
    return ObjectModel("pedestal", (Link("block", (box(half, (0.0, 0.0, half[2]), rgba),)),))


def raised(geoms: tuple[Geom, ...], dz: float) -> tuple[Geom, ...]:
    """``geoms`` moved up by ``dz``."""
    return tuple(replace(g, pos=(g.pos[0], g.pos[1], g.pos[2] + dz)) for g in geoms)


def _carcass(depth: float, width: float, height: float, plinth: float, rgba: RGBA) -> Link:
    """A solid plinth ``plinth`` high, on it bottom, top, two sides and a back; open at the front (local -x).
    Frame: the plinth's bottom centre on the table."""
    d, w, h, t = depth / 2, width / 2, height, WALL
    return Link("body", (box((d, w, plinth / 2), (0, 0, plinth / 2), rgba),) + raised((
        box((d, w, t), (0, 0, t), rgba), box((d, w, t), (0, 0, h - t), rgba),
        box((d, t, h / 2 - 2 * t), (0, -(w - t), h / 2), rgba), box((d, t, h / 2 - 2 * t), (0, w - t, h / 2), rgba),
        box((t, w - 2 * t, h / 2 - 2 * t), (d - t, 0, h / 2), rgba)), plinth))


def handle_geoms(shape: str, front_x: float, centre: tuple[float, float], length: float, vertical: bool,
                 rgba: RGBA) -> tuple[Geom, ...]:
    """A handle standing out of a front face at ``front_x`` (toward -x), centred at (y, z) = ``centre``."""
    y, z = centre
    reach = 0.035
    along = (0.0, 0.0, 1.0) if vertical else (0.0, 1.0, 0.0)

    def at(s: float, x: float) -> tuple[float, float, float]:
        return (x, y + along[1] * s, z + along[2] * s)

    posts = tuple(box((reach / 2, 0.006, 0.006), at(sign * 0.38 * length, front_x - reach / 2), rgba, "handle")
                  for sign in (-1, 1))
    if shape == "bar":
        bar_half = (0.008, length / 2, 0.008) if not vertical else (0.008, 0.008, length / 2)
        return (box(bar_half, at(0.0, front_x - reach), rgba, "handle"),) + posts
    if shape == "rod":
        rpy = (0.0, 0.0, 0.0) if vertical else (np.pi / 2, 0.0, 0.0)
        rod = Geom("cylinder", (0.008, length / 2), at(0.0, front_x - reach), rpy, rgba, "handle")
        return (rod,) + posts
    if shape == "block":  # one solid pull: a thick bar on the face, no posts
        thick = (0.016, length / 2, 0.011) if not vertical else (0.016, 0.011, length / 2)
        return (box(thick, at(0.0, front_x - 0.016), rgba, "handle"),)
    raise ValueError(f"unknown handle shape {shape!r}; shapes: {list(HANDLE_SHAPES)}")


def drawer_cabinet(depth: float, width: float, height: float, plinth: float, shape: str, body_rgba: RGBA,
                   front_rgba: RGBA, handle_rgba: RGBA) -> ObjectModel:
    """A cabinet on a plinth whose drawer slides out toward local -x on joint ``slide`` (travel 70 % of the
    depth)."""
    d, w, h, t, c = depth / 2, width / 2, height, WALL, CLEARANCE
    inner_w = w - 2 * t - c                       # half width of the drawer box
    tray_d = (depth - 4 * t - c) / 2              # half depth behind the front panel
    tray_x = -d + 2 * t + tray_d
    side_h = (h - 4 * t - 2 * c) / 4
    bottom_z = 2 * t + c + t
    drawer = Link("drawer", raised((
        box((t, inner_w, h / 2 - 2 * t - c), (-d + t, 0, h / 2), front_rgba),
        box((tray_d, inner_w, t), (tray_x, 0, bottom_z), front_rgba),
        box((tray_d, t, side_h), (tray_x, -(inner_w - t), bottom_z + t + side_h), front_rgba),
        box((tray_d, t, side_h), (tray_x, inner_w - t, bottom_z + t + side_h), front_rgba),
        box((t, inner_w - 2 * t, side_h), (tray_x + tray_d - t, 0, bottom_z + t + side_h), front_rgba),
    ) + handle_geoms(shape, -d, (0.0, h / 2), min(0.6 * width, 0.14), False, handle_rgba), plinth))
    travel = 0.7 * depth
    joint = Joint("slide", "prismatic", "body", "drawer", (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), 0.0, travel,
                  damping=5.0)
    return ObjectModel("cabinet", (_carcass(depth, width, height, plinth, body_rgba), drawer), (joint,),
                       meta={"travel": travel, "depth": depth, "width": width, "height": plinth + height})


def door_cabinet(depth: float, width: float, height: float, plinth: float, shape: str, body_rgba: RGBA,
                 door_rgba: RGBA, handle_rgba: RGBA) -> ObjectModel:
    """A cabinet on a plinth with an overlay door hinged at its -y front edge (joint ``hinge``, opens toward local
    -x); the door covers the carcass, clear of the plinth."""
    d, w, h, t, c = depth / 2, width / 2, height, WALL, CLEARANCE
    bottom = c + 0.006
    door_half = (t, w, (h - bottom) / 2)
    door = Link("door", raised((box(door_half, (-t, w, (h + bottom) / 2), door_rgba),)
                + handle_geoms(shape, -2 * t, (2 * w - DOOR_HANDLE_INSET, h / 2), min(0.6 * height, 0.12), True,
                               handle_rgba),
                plinth))
    hinge = Joint("hinge", "revolute", "body", "door", (-d - c, -w, 0.0), (0.0, 0.0, 1.0), 0.0, 2.0, damping=0.5)
    return ObjectModel("cabinet", (_carcass(depth, width, height, plinth, body_rgba), door), (hinge,),
                       meta={"depth": depth, "width": width, "height": plinth + height, "max_angle": 2.0})


def ring(name: str, radius: float, height: float, wall: float, pieces: int, rgba: RGBA,
         handle: bool = False) -> Link:
    """A round container: a disc bottom and ``pieces`` wall boxes on a circle (frame: bottom centre)."""
    half_w = radius * np.tan(np.pi / pieces) + wall
    # the bottom is two squares turned 45 degrees (PyBullet rests cylinders 1 mm high on their collision margin)
    half_sq = (radius + wall) / np.sqrt(2.0)
    geoms = [box((half_sq, half_sq, wall), (0.0, 0.0, wall), rgba, rpy=(0.0, 0.0, a)) for a in (0.0, np.pi / 4)]
    for k in range(pieces):
        a = 2 * np.pi * k / pieces
        geoms.append(box((wall, half_w, height / 2), (radius * np.cos(a), radius * np.sin(a), height / 2), rgba,
                         rpy=(0.0, 0.0, a)))
    if handle:  # a loop on the +y side, clear of the table
        geoms.append(box((0.006, 0.018, 0.006), (0.0, radius + wall + 0.018, height * 0.8), rgba, "handle"))
        geoms.append(box((0.006, 0.018, 0.006), (0.0, radius + wall + 0.018, height * 0.3), rgba, "handle"))
        geoms.append(box((0.006, 0.006, height * 0.25 + 0.006), (0.0, radius + wall + 0.030, height * 0.55), rgba,
                         "handle"))
    return Link(name, tuple(geoms))


def bowl(radius: float, height: float, rgba: RGBA) -> ObjectModel:
    """A loose bowl (inner radius ``radius``, wall height ``height``)."""
    return ObjectModel("bowl", (ring("bowl", radius, height, 0.004, 16, rgba),), fixed=False,
                       meta={"radius": radius, "height": height})


def block(half: float, rgba: RGBA) -> ObjectModel:
    """A loose cube of half size ``half`` (frame at its bottom centre)."""
    return ObjectModel("block", (Link("block", (box((half, half, half), (0, 0, half), rgba),)),), fixed=False,
                       meta={"half": half})


def cup(radius: float, height: float, rgba: RGBA, handle: bool) -> ObjectModel:
    """A loose cup (or a mug, with a handle), frame at its bottom centre; its mouth is at ``height``."""
    return ObjectModel("cup", (ring("cup", radius, height, 0.004, 12, rgba, handle),), fixed=False,
                       meta={"radius": radius, "height": height})
