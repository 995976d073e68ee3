"""Sliding-door cabinet: one door slides sideways in front of a fixed panel; recessed pull or vertical bar handle.

The recessed pull is a finger pocket cut into the door's front: the door panel is a thin
back slab plus a frame of four boxes around the pocket, and a dark insert plate lines the
pocket bottom (the element's geom, so its centre, the grasp point, lies in the pocket).
One opens it by hooking fingertips into the pocket and pushing sideways against its wall.
"""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import (PANEL, REVEAL, SLIDING_DOOR_JOINT, Y, Z, ObjectBuilder, sample_dims)
from artisg.sim.catalogue.style import furniture_look

DEFAULT_DIMS = {"width": (0.80, 1.20), "depth": (0.45, 0.60), "height": (0.80, 0.90)}  # [m]
PLINTH_HEIGHT = 0.10  # [m]
RAIL_GAP = 0.004  # between the fixed panel (back rail) and the door (front rail) [m]
OVERLAP = 0.01  # door and fixed panel overlap at the middle [m]
# Recessed pull: a finger pocket in the PANEL (18 mm) thick door, sized like a furniture-catalogue flush pull
# (pockets 20-40 mm wide, 10-15 mm deep). 30 mm along the slide leaves a closed Panda fingertip (17.6 mm
# across its pads) 6 mm each side; 13 mm open depth takes 9 mm of fingertip and leaves a 3 mm back wall.
POCKET_WIDTH = 0.030  # along the slide [m]
POCKET_HEIGHT = 0.160  # [m]
POCKET_DEPTH = 0.013  # door front to the insert plate's face [m]
POCKET_PLATE = 0.002  # dark insert lining the pocket bottom [m]


def build_sliding_door(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                       height: float | None = None) -> ObjectAsset:
    """Cabinet closed by a fixed panel on one half and a sliding door on the other [m]."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("sliding_door", "sliding door cabinet", rng)
    look = furniture_look(b)
    recess_mat = b.material("recess", rgb=(0.08, 0.08, 0.08))
    xf, xb = D / 2, -D / 2
    x_door = xf - PANEL  # door back
    x_fixed = x_door - RAIL_GAP  # fixed panel front
    xc = x_fixed - PANEL  # carcass front
    b.plinth(xb + 0.02, xc - 0.05, W, PLINTH_HEIGHT, look.body)
    b.carcass(xb, xc, W, PLINTH_HEIGHT, H, look.body)
    b.box(b.root, "shelf", [xb + PANEL, -W / 2 + PANEL, (PLINTH_HEIGHT + H) / 2 - PANEL / 2],
          [xc - 0.02, W / 2 - PANEL, (PLINTH_HEIGHT + H) / 2 + PANEL / 2], look.body)
    z0, z1 = PLINTH_HEIGHT + REVEAL, H - REVEAL
    side = 1.0 if rng.uniform() < 0.5 else -1.0  # fixed panel on the +y half when +1; the door slides towards it
    outer = W / 2 - REVEAL
    fy0, fy1 = sorted((-side * OVERLAP, side * outer))
    b.box(b.root, "fixed_panel", [xc, fy0, z0], [x_fixed, fy1, z1], look.front)
    dy0, dy1 = sorted((side * OVERLAP, -side * outer))
    door = b.part("door", [xf, (dy0 + dy1) / 2, (z0 + z1) / 2])
    travel = (dy1 - dy0) - 2 * OVERLAP
    joint = b.slide(door, "door_slide", side * Y, travel, SLIDING_DOOR_JOINT)
    y_h = -side * (outer - float(rng.uniform(0.04, 0.07)))
    z_h = z0 + float(rng.uniform(0.55, 0.75)) * (z1 - z0)
    if rng.uniform() < 0.5:
        b.box(door, "door", [x_door, dy0, z0], [xf, dy1, z1], look.front)
        b.bar_handle(door, [xf, y_h, z_h], Z, float(rng.uniform(0.12, 0.25)), joint=joint, material=look.handle)
    else:
        _recessed_pull(b, door, joint, (x_door, xf), (dy0, dy1), (z0, z1), (y_h, z_h), look.front, recess_mat)
    return b.finish((D, W, H))


def _recessed_pull(b: ObjectBuilder, door, joint: str, x_span, y_span, z_span, centre, front: str,
                   recess: str) -> None:
    """The door panel with a finger pocket at `centre` = (y, z), and the pocket's insert plate as the element.

    x_span = (door back, door front), y_span, z_span: the door panel's extent, object frame [m].
    Pushed sideways by fingertips hooked into the pocket, not pinched.
    """
    (xb, xf), (y0, y1), (z0, z1), (yc, zc) = x_span, y_span, z_span, centre
    py0, py1 = yc - POCKET_WIDTH / 2, yc + POCKET_WIDTH / 2
    pz0, pz1 = zc - POCKET_HEIGHT / 2, zc + POCKET_HEIGHT / 2
    x_bottom = xf - POCKET_DEPTH - POCKET_PLATE  # the back slab's front, under the insert
    # The insert first: an element's first geom is its grasp geom (ElementSpec), its centre the grasp point.
    name = b.next_name("handle")
    plate = b.box(door, name, [x_bottom, py0, pz0], [x_bottom + POCKET_PLATE, py1, pz1], recess)
    b.box(door, "door", [xb, y0, z0], [x_bottom, y1, z1], front)  # back slab
    b.box(door, "door_stile_0", [x_bottom, y0, z0], [xf, py0, z1], front)
    b.box(door, "door_stile_1", [x_bottom, py1, z0], [xf, y1, z1], front)
    b.box(door, "door_rail_0", [x_bottom, py0, z0], [xf, py1, pz0], front)
    b.box(door, "door_rail_1", [x_bottom, py0, pz1], [xf, py1, z1], front)
    b.add_element(name, "handle", "recessed handle", [plate], True, joint)
