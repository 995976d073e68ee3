"""Refrigerator: a tall appliance with one door, or a fridge door under a freezer door, long vertical bar handles."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import (HEAVY_DOOR_JOINT, REVEAL, SHELL_DENSITY, TRIM_DENSITY, Y, Z,
                                          ObjectBuilder, opening_axis, sample_dims)
from artisg.sim.catalogue.style import appliance_look

DEFAULT_DIMS = {"width": (0.60, 0.75), "depth": (0.62, 0.72), "height": (1.70, 1.90)}  # [m]
WALL = 0.03  # insulated shell [m]
DOOR_THICKNESS = 0.06  # [m]
KICK_HEIGHT = 0.03  # ventilation grille under the doors [m]


def build_refrigerator(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                       height: float | None = None) -> ObjectAsset:
    """Refrigerator, optionally with a top freezer door; both doors hinged on the same side [m]."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("refrigerator", "refrigerator", rng)
    look = appliance_look(b)
    liner = b.surface("liner", "plastic", (0.93, 0.94, 0.95))
    shelf = b.surface("shelf", "glass", (0.75, 0.82, 0.85))
    grille = b.material("grille", rgb=(0.1, 0.1, 0.1))
    xf, xb = D / 2, -D / 2
    xc = xf - DOOR_THICKNESS
    b.carcass(xb, xc, W, 0.0, H, look.body, t=WALL, density=SHELL_DENSITY)
    b.box(b.root, "grille", [xc, -W / 2 + 0.01, 0.0], [xf - 0.01, W / 2 - 0.01, KICK_HEIGHT - REVEAL], grille,
          density=SHELL_DENSITY)
    b.box(b.root, "liner", [xb + WALL, -W / 2 + WALL, WALL], [xb + WALL + 0.001, W / 2 - WALL, H - WALL], liner,
          collide=False, density=TRIM_DENSITY)

    freezer = rng.uniform() < 0.5
    z_split = H - float(rng.uniform(0.28, 0.34)) * H if freezer else H
    n_shelves = 3
    for k in range(n_shelves):
        zk = WALL + (k + 1) * (z_split - WALL) / (n_shelves + 1)
        b.box(b.root, f"shelf_{k}", [xb + WALL, -W / 2 + WALL, zk - 0.004], [xc - 0.04, W / 2 - WALL, zk + 0.004],
              shelf, density=TRIM_DENSITY)
    if freezer:
        b.box(b.root, "divider", [xb + WALL, -W / 2 + WALL, z_split - WALL / 2], [xc, W / 2 - WALL, z_split + WALL / 2],
              look.body, density=SHELL_DENSITY)

    hinge_side = 1.0 if rng.uniform() < 0.5 else -1.0
    y_hinge = hinge_side * (W / 2 - REVEAL)
    lever = -hinge_side * (W - 2 * REVEAL) * Y
    axis = opening_axis(lever)
    y_handle = -y_hinge + hinge_side * float(rng.uniform(0.04, 0.07))
    doors = [("door", KICK_HEIGHT, z_split - REVEAL)]
    if freezer:
        doors.append(("freezer_door", z_split + REVEAL, H - REVEAL))
    for name, z0, z1 in doors:
        part = b.part(name, [xf, y_hinge, (z0 + z1) / 2])
        b.box(part, name, [xc, -W / 2 + REVEAL, z0], [xf, W / 2 - REVEAL, z1], look.front, density=SHELL_DENSITY)
        joint = b.hinge(part, f"{name}_hinge", axis, float(rng.uniform(np.pi / 2, 1.9)), HEAVY_DOOR_JOINT)
        if name == "door":
            length = min(float(rng.uniform(0.35, 0.6)), 0.6 * (z1 - z0))
            z_h = (z1 - 0.06 - length / 2) if freezer else float(rng.uniform(0.95, 1.15))
        else:
            length = min(float(rng.uniform(0.15, 0.28)), 0.6 * (z1 - z0))
            z_h = z0 + 0.05 + length / 2
        b.bar_handle(part, [xf, y_handle, z_h], Z, length, joint=joint, material=look.handle,
                     radius=float(rng.uniform(0.008, 0.01)), detail="long bar handle")
    return b.finish((D, W, H))
