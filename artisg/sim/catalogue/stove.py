"""Stove: cooktop with burners, revolute knobs on a front control strip, and an oven door that flips down."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import (CYLINDER, FLAP_JOINT, KNOB_JOINT, REVEAL, SHELL_DENSITY, TRIM_DENSITY, X,
                                          Y, Z, ObjectBuilder, opening_axis, sample_dims)
from artisg.sim.catalogue.style import appliance_look

DEFAULT_DIMS = {"width": (0.58, 0.76), "depth": (0.58, 0.62), "height": (0.86, 0.92)}  # [m]
SHELL = 0.015  # [m]
DOOR_THICKNESS = 0.035  # [m]
PLINTH_HEIGHT = 0.10  # [m]
COOKTOP = 0.04  # slab thickness [m]
STRIP = 0.10  # height of the knob strip [m]


def build_stove(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                height: float | None = None, n_knobs: int = 4) -> ObjectAsset:
    """Free-standing stove; `height` includes the cooktop [m].

    Knobs turn counter-clockwise, as seen from the front, when their joint value grows.
    """
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("stove", "stove", rng)
    look = appliance_look(b, ("white", "stainless", "black"))
    ceramic = b.surface("cooktop", "glass", (0.04, 0.04, 0.045))
    ring = b.material("burner_ring", rgb=(0.45, 0.45, 0.47), specular=0.3)
    zone = b.material("burner_zone", rgb=(0.16, 0.05, 0.04), specular=0.6, shininess=0.7)
    glass = b.surface("oven_glass", "glass", (0.05, 0.05, 0.06))
    knob_mat = b.material("knob", rgb=(0.12, 0.12, 0.13) if rng.uniform() < 0.5 else (0.78, 0.79, 0.8),
                          specular=0.6, shininess=0.6)
    pointer = b.material("knob_pointer", rgb=(0.9, 0.9, 0.9))
    kick = b.material("kick", rgb=(0.15, 0.15, 0.15))

    xf, xb = D / 2, -D / 2
    xc = xf - DOOR_THICKNESS
    z_top = H - COOKTOP
    z_strip = z_top - STRIP
    b.plinth(xb + 0.02, xc - 0.05, W, PLINTH_HEIGHT, kick)
    b.carcass(xb, xc, W, PLINTH_HEIGHT, z_top, look.body, t=SHELL, density=SHELL_DENSITY)
    b.box(b.root, "cooktop", [xb, -W / 2, z_top], [xf + 0.005, W / 2, H], ceramic, density=SHELL_DENSITY)
    for k, (fx, fy) in enumerate(((-0.22, -0.24), (-0.22, 0.24), (0.2, -0.24), (0.2, 0.24))):
        c = np.array([fx * D, fy * W, H])
        r = float(rng.uniform(0.065, 0.09)) if k % 3 == 0 else float(rng.uniform(0.05, 0.07))
        b.rod(b.root, f"burner_{k}", c, c + 0.0008 * Z, r, ring, shape=CYLINDER, collide=False, density=TRIM_DENSITY)
        b.rod(b.root, f"burner_{k}_zone", c, c + 0.0012 * Z, r - 0.012, zone, shape=CYLINDER, collide=False,
              density=TRIM_DENSITY)
    b.box(b.root, "control_strip", [xc, -W / 2, z_strip], [xf, W / 2, z_top], look.body, density=SHELL_DENSITY)
    z_knob = (z_strip + z_top) / 2
    knob_range = float(rng.uniform(np.pi / 2, np.pi))
    radius = float(rng.uniform(0.017, 0.022))
    pitch = (W - 0.12) / n_knobs
    for k in range(n_knobs):
        y = -W / 2 + 0.06 + (k + 0.5) * pitch
        name = f"knob_{k}"
        part = b.part(name, [xf, y, z_knob])
        joint = b.hinge(part, f"{name}_hinge", X, knob_range, KNOB_JOINT)
        b.knob(part, [xf + 0.001, y, z_knob], joint=joint, material=knob_mat, radius=radius,
               depth=float(rng.uniform(0.02, 0.025)), detail="stove knob", pointer_material=pointer, stem=False)

    z0, z1 = PLINTH_HEIGHT + REVEAL, z_strip - REVEAL
    door = b.part("oven_door", [xf, 0.0, z0], gravcomp=True)
    b.box(door, "oven_door", [xc, -W / 2 + REVEAL, z0], [xf, W / 2 - REVEAL, z1], look.front, density=SHELL_DENSITY)
    m = 0.07
    b.box(door, "oven_window", [xf, -W / 2 + m, z0 + m], [xf + 0.001, W / 2 - m, z1 - 1.6 * m], glass, collide=False,
          density=TRIM_DENSITY)
    joint = b.hinge(door, "oven_door_hinge", opening_axis((z1 - z0) * Z), float(rng.uniform(1.45, 1.57)), FLAP_JOINT)
    b.bar_handle(door, [xf, 0.0, z1 - 0.045], Y, min(float(rng.uniform(0.35, 0.5)), W - 0.12), joint=joint,
                 material=look.handle)
    return b.finish((D, W, H))
