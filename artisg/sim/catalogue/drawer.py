"""Drawer chest: a carcass with one or more prismatic drawers, horizontal bar handles or knobs."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import DRAWER_JOINT, PANEL, REVEAL, X, Y, ObjectBuilder, sample_dims
from artisg.sim.catalogue.style import furniture_look

DEFAULT_DIMS = {"width": (0.40, 0.80), "depth": (0.50, 0.60), "height": (0.70, 0.90)}  # [m]
FLOOR_UNIT_MIN_HEIGHT = 0.6  # [m]
PLINTH_HEIGHT = 0.10  # floor units [m]
SMALL_BASE_HEIGHT = 0.075  # small chests stand on a low base, like flip boxes [m]
BOX_WALL = 0.012  # drawer box board [m]


def build_drawer(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                 height: float | None = None, n_drawers: int | None = None) -> ObjectAsset:
    """Chest of `n_drawers` stacked drawers (drawn from the height unless given); dimensions [m]."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("drawer", "drawer", rng)
    look = furniture_look(b)
    xf, xb = D / 2, -D / 2
    xc = xf - PANEL
    floor_unit = H >= FLOOR_UNIT_MIN_HEIGHT
    zb = PLINTH_HEIGHT if floor_unit else SMALL_BASE_HEIGHT
    b.plinth(xb + 0.02, xc - (0.05 if floor_unit else 0.02), W, zb, look.body)
    b.carcass(xb, xc, W, zb, H, look.body)
    if n_drawers is None:
        n_drawers = int(rng.integers(2, 5)) if floor_unit else (1 if H < 0.25 else int(rng.integers(1, 3)))

    use_bar = rng.uniform() < 0.6
    bar_len = min(float(rng.uniform(0.12, 0.30)), 0.6 * W)
    pitch = (H - zb) / n_drawers
    box_d = (xc - (xb + PANEL)) - 0.02
    y0, y1 = -W / 2 + PANEL + 0.006, W / 2 - PANEL - 0.006
    travel = float(rng.uniform(0.65, 0.8)) * box_d
    for i in range(n_drawers):
        z0, z1 = zb + i * pitch + REVEAL, zb + (i + 1) * pitch - REVEAL
        name = f"drawer_{i}"
        part = b.part(name, [xf, 0.0, (z0 + z1) / 2])
        b.box(part, name, [xc, -W / 2 + REVEAL, z0], [xf, W / 2 - REVEAL, z1], look.front)
        bz0, bz1 = z0 + 0.022, z1 - 0.02
        xbk = xc - box_d
        b.box(part, f"{name}_bottom", [xbk, y0, bz0], [xc, y1, bz0 + BOX_WALL], look.body)
        b.box(part, f"{name}_side_left", [xbk, y0, bz0 + BOX_WALL], [xc, y0 + BOX_WALL, bz1], look.body)
        b.box(part, f"{name}_side_right", [xbk, y1 - BOX_WALL, bz0 + BOX_WALL], [xc, y1, bz1], look.body)
        b.box(part, f"{name}_back", [xbk, y0 + BOX_WALL, bz0 + BOX_WALL], [xbk + BOX_WALL, y1 - BOX_WALL, bz1],
              look.body)
        joint = b.slide(part, f"{name}_slide", X, travel, DRAWER_JOINT)
        z_h = (z0 + z1) / 2
        if use_bar:
            b.bar_handle(part, [xf, 0.0, z_h], Y, bar_len, joint=joint, material=look.handle)
        else:
            b.knob(part, [xf, 0.0, z_h], joint=joint, material=look.handle)
    return b.finish((D, W, H))
