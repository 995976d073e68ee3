"""Sliding-door cabinet: one door slides sideways in front of a fixed panel; recessed or vertical bar handle."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import (PANEL, REVEAL, SLIDING_DOOR_JOINT, Y, Z, ObjectBuilder, sample_dims)
from artisg.sim.catalogue.style import furniture_look

DEFAULT_DIMS = {"width": (0.80, 1.20), "depth": (0.45, 0.60), "height": (0.80, 0.90)}  # [m]
PLINTH_HEIGHT = 0.10  # [m]
RAIL_GAP = 0.004  # between the fixed panel (back rail) and the door (front rail) [m]
OVERLAP = 0.01  # door and fixed panel overlap at the middle [m]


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
    b.box(door, "door", [x_door, dy0, z0], [xf, dy1, z1], look.front)
    travel = (dy1 - dy0) - 2 * OVERLAP
    joint = b.slide(door, "door_slide", side * Y, travel, SLIDING_DOOR_JOINT)
    y_h = -side * (outer - float(rng.uniform(0.04, 0.07)))
    z_h = z0 + float(rng.uniform(0.55, 0.75)) * (z1 - z0)
    if rng.uniform() < 0.5:
        b.bar_handle(door, [xf, y_h, z_h], Z, float(rng.uniform(0.12, 0.25)), joint=joint, material=look.handle)
    else:
        # Recessed pull: a dark finger groove plate flush with the door; pushed sideways, not pinched.
        name = b.next_name("handle")
        g = b.box(door, name, [xf - 0.001, y_h - 0.012, z_h - 0.08], [xf + 0.002, y_h + 0.012, z_h + 0.08],
                  recess_mat)
        b.add_element(name, "handle", "recessed handle", [g], True, joint)
    return b.finish((D, W, H))
