"""Dishwasher: an under-counter appliance whose door flips down about its bottom edge, bar handle near the top."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import (FLAP_JOINT, REVEAL, SHELL_DENSITY, TRIM_DENSITY, Y, Z, ObjectBuilder,
                                          opening_axis, sample_dims)
from artisg.sim.catalogue.style import appliance_look

DEFAULT_DIMS = {"width": (0.45, 0.60), "depth": (0.55, 0.60), "height": (0.80, 0.90)}  # [m]
SHELL = 0.015  # [m]
DOOR_THICKNESS = 0.03  # [m]
PLINTH_HEIGHT = 0.10  # keeps the open door's handle off the floor [m]


def build_dishwasher(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                     height: float | None = None) -> ObjectAsset:
    """Dishwasher with a flip-down door (horizontal hinge at the bottom front edge) [m]."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("dishwasher", "dishwasher", rng)
    look = appliance_look(b, ("white", "stainless", "silver", "black"))
    tub = b.surface("tub", "metal", (0.70, 0.71, 0.72))
    strip = b.material("control_strip", rgb=(0.12, 0.12, 0.13), specular=0.5, shininess=0.6)
    rack = b.material("rack", rgb=(0.55, 0.56, 0.6))
    kick = b.material("kick", rgb=(0.15, 0.15, 0.15))
    xf, xb = D / 2, -D / 2
    xc = xf - DOOR_THICKNESS
    b.plinth(xb + 0.02, xc - 0.05, W, PLINTH_HEIGHT, kick)
    b.carcass(xb, xc, W, PLINTH_HEIGHT, H, tub, t=SHELL, density=SHELL_DENSITY)
    for k, frac in enumerate((0.3, 0.65)):
        zr = PLINTH_HEIGHT + frac * (H - PLINTH_HEIGHT)
        b.box(b.root, f"rack_{k}", [xb + 0.05, -W / 2 + 0.04, zr], [xc - 0.04, W / 2 - 0.04, zr + 0.012], rack,
              collide=False, density=TRIM_DENSITY)

    z0, z1 = PLINTH_HEIGHT + REVEAL, H - REVEAL
    door = b.part("door", [xf, 0.0, z0], gravcomp=True)
    b.box(door, "door", [xc, -W / 2 + REVEAL, z0], [xf, W / 2 - REVEAL, z1], look.front, density=SHELL_DENSITY)
    b.box(door, "control_strip", [xf, -W / 2 + REVEAL, z1 - 0.05], [xf + 0.001, W / 2 - REVEAL, z1], strip,
          collide=False, density=TRIM_DENSITY)
    joint = b.hinge(door, "door_hinge", opening_axis((z1 - z0) * Z), float(rng.uniform(1.45, 1.57)), FLAP_JOINT)
    length = min(float(rng.uniform(0.25, 0.4)), 0.7 * W)
    b.bar_handle(door, [xf, 0.0, z1 - float(rng.uniform(0.08, 0.11))], Y, length, joint=joint,
                 material=look.handle)
    return b.finish((D, W, H))
