"""Cabinet: a carcass with one revolute door hinged left or right, with a vertical bar handle or a knob."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import PANEL, REVEAL, Y, Z, ObjectBuilder, opening_axis, sample_dims
from artisg.sim.catalogue.style import furniture_look

DEFAULT_DIMS = {"width": (0.40, 0.60), "depth": (0.55, 0.60), "height": (0.80, 0.90)}  # [m]
FLOOR_UNIT_MIN_HEIGHT = 0.6  # taller units stand on a toe-kick plinth [m]
PLINTH_HEIGHT = 0.10  # [m]


def build_cabinet(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                  height: float | None = None) -> ObjectAsset:
    """Cabinet with one door; dimensions [m] drawn from DEFAULT_DIMS unless given."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("cabinet", "cabinet", rng)
    look = furniture_look(b)
    xf, xb = D / 2, -D / 2
    xc = xf - PANEL  # carcass front = door back
    zb = PLINTH_HEIGHT if H >= FLOOR_UNIT_MIN_HEIGHT else 0.0
    if zb > 0:
        b.plinth(xb + 0.02, xc - 0.05, W, zb, look.body)
    b.carcass(xb, xc, W, zb, H, look.body)
    zs = zb + (H - zb) * float(rng.uniform(0.45, 0.55))
    b.box(b.root, "shelf", [xb + PANEL, -W / 2 + PANEL, zs - PANEL / 2], [xc - 0.02, W / 2 - PANEL, zs + PANEL / 2],
          look.body)

    hinge_side = 1.0 if rng.uniform() < 0.5 else -1.0  # +1: hinge on the +y (right) side
    y_hinge = hinge_side * (W / 2 - REVEAL)
    z0, z1 = zb + REVEAL, H - REVEAL
    door = b.part("door", [xf, y_hinge, (z0 + z1) / 2])
    b.box(door, "door", [xc, -W / 2 + REVEAL, z0], [xf, W / 2 - REVEAL, z1], look.front)
    lever = -hinge_side * (W - 2 * REVEAL) * Y
    joint = b.hinge(door, "door_hinge", opening_axis(lever), float(rng.uniform(np.pi / 2, 1.85)))

    y_free = -y_hinge
    y_h = y_free + hinge_side * float(rng.uniform(0.035, 0.06))
    frac = rng.uniform(0.62, 0.85) if zb > 0 else rng.uniform(0.45, 0.7)
    z_h = z0 + float(frac) * (z1 - z0)
    if rng.uniform() < 0.6:
        length = min(float(rng.uniform(0.10, 0.25)), 0.5 * (z1 - z0))
        z_h = float(np.clip(z_h, z0 + length / 2 + 0.02, z1 - length / 2 - 0.02))
        b.bar_handle(door, [xf, y_h, z_h], Z, length, joint=joint, material=look.handle)
    else:
        b.knob(door, [xf, y_h, z_h], joint=joint, material=look.handle)
    return b.finish((D, W, H))
