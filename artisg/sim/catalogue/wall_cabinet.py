"""Wall cabinet: hung on a wall, its door lifts up about a horizontal axis at the top; handle near the bottom edge."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import FLAP_JOINT, PANEL, REVEAL, Y, Z, ObjectBuilder, opening_axis, sample_dims
from artisg.sim.catalogue.style import furniture_look

DEFAULT_DIMS = {"width": (0.40, 0.80), "depth": (0.30, 0.36), "height": (0.35, 0.60)}  # [m]


def build_wall_cabinet(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                       height: float | None = None) -> ObjectAsset:
    """Wall cabinet with a lift-up door [m]; the object frame origin is at its bottom face, the mounting height."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("wall_cabinet", "wall cabinet", rng)
    look = furniture_look(b)
    xf, xb = D / 2, -D / 2
    xc = xf - PANEL
    b.carcass(xb, xc, W, 0.0, H, look.body)
    b.box(b.root, "shelf", [xb + PANEL, -W / 2 + PANEL, H / 2 - PANEL / 2],
          [xc - 0.02, W / 2 - PANEL, H / 2 + PANEL / 2], look.body)
    z0, z1 = REVEAL, H - REVEAL
    door = b.part("door", [xf, 0.0, z1], gravcomp=True)
    b.box(door, "door", [xc, -W / 2 + REVEAL, z0], [xf, W / 2 - REVEAL, z1], look.front)
    joint = b.hinge(door, "door_hinge", opening_axis(-(z1 - z0) * Z), float(rng.uniform(1.3, 1.7)), FLAP_JOINT)
    length = min(float(rng.uniform(0.15, 0.35)), 0.6 * W)
    b.bar_handle(door, [xf, 0.0, z0 + float(rng.uniform(0.035, 0.055))], Y, length, joint=joint,
                 material=look.handle)
    return b.finish((D, W, H))
