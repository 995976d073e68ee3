"""Microwave: a box with a handle-less door hinged on the left (an "edge" element) and a push button."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import (CYLINDER, REVEAL, SHELL_DENSITY, TRIM_DENSITY, Y, ObjectBuilder,
                                          opening_axis, sample_dims)
from artisg.sim.catalogue import materials as mat

DEFAULT_DIMS = {"width": (0.45, 0.55), "depth": (0.34, 0.42), "height": (0.26, 0.32)}  # [m]
SHELL = 0.012  # sheet-metal shell, modelled as solid boards [m]
DOOR_THICKNESS = 0.03  # [m]
FOOT_HEIGHT = 0.012  # [m]


def build_microwave(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                    height: float | None = None) -> ObjectAsset:
    """Microwave oven: cavity and door on the left, control panel with display and button on the right [m]."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("microwave", "microwave", rng)
    finish, shell_rgb = mat.pick(rng, {k: mat.APPLIANCE[k] for k in ("white", "black", "silver", "stainless")})
    style = "metal" if finish in ("silver", "stainless") else "plastic"
    shell = b.surface("shell", style, shell_rgb)
    frame_rgb = mat.APPLIANCE["black"] if rng.uniform() < 0.6 else shell_rgb
    frame = b.surface("door_frame", "plastic", frame_rgb)
    panel = b.surface("panel", "plastic", (0.16, 0.16, 0.17) if rng.uniform() < 0.5 else shell_rgb)
    cavity = b.surface("cavity", "paint", (0.80, 0.80, 0.78))
    glass = b.surface("glass", "glass", (0.05, 0.06, 0.07))
    display = b.material("display", rgb=(0.1, 0.55, 0.75), emission=0.6)
    button = b.material("button", rgb=(0.55, 0.56, 0.58), specular=0.5, shininess=0.5)
    feet = b.material("feet", rgb=(0.05, 0.05, 0.05))

    xf, xb = D / 2, -D / 2
    xc = xf - DOOR_THICKNESS
    z0 = FOOT_HEIGHT
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        c = np.array([sx * (D / 2 - 0.04), sy * (W / 2 - 0.04), 0.0])
        b.rod(b.root, f"foot_{k}", c, c + [0, 0, FOOT_HEIGHT], 0.012, feet, shape=CYLINDER, density=SHELL_DENSITY)
    b.carcass(xb, xc, W, z0, H, shell, t=SHELL, density=SHELL_DENSITY)
    pw = float(rng.uniform(0.10, 0.14))  # control panel width [m]
    y_div = W / 2 - pw
    b.box(b.root, "divider", [xb + SHELL, y_div - SHELL, z0 + SHELL], [xc, y_div, H - SHELL], shell,
          density=SHELL_DENSITY)
    # Cavity liner (visual) and turntable.
    b.box(b.root, "liner", [xb + SHELL, -W / 2 + SHELL, z0 + SHELL], [xb + SHELL + 0.001, y_div - SHELL, H - SHELL],
          cavity, collide=False, density=TRIM_DENSITY)
    yc = (-W / 2 + y_div) / 2
    b.rod(b.root, "turntable", [(xb + xc) / 2, yc, z0 + SHELL], [(xb + xc) / 2, yc, z0 + SHELL + 0.004],
          0.4 * min(y_div + W / 2, xc - xb), glass, shape=CYLINDER, collide=False, density=TRIM_DENSITY)
    b.box(b.root, "control_panel", [xc, y_div, z0], [xf, W / 2, H], panel, density=SHELL_DENSITY)
    ph = H - z0
    b.box(b.root, "display", [xf, y_div + 0.015, z0 + 0.78 * ph], [xf + 0.001, W / 2 - 0.015, z0 + 0.9 * ph],
          display, collide=False, density=TRIM_DENSITY)
    b.push_button(b.root, [xf, (y_div + W / 2) / 2, z0 + float(rng.uniform(0.15, 0.3)) * ph],
                  float(rng.uniform(0.012, 0.017)), material=button, detail="door release push button")

    # Door: hinged on the left (-y) edge of the front face, no handle.
    y0, y1 = -W / 2 + REVEAL, y_div - REVEAL
    dz0, dz1 = z0 + REVEAL, H - REVEAL
    door = b.part("door", [xf, y0, (dz0 + dz1) / 2])
    b.box(door, "door", [xc, y0, dz0], [xf, y1, dz1], frame, density=SHELL_DENSITY)
    m = float(rng.uniform(0.035, 0.05))
    b.box(door, "window", [xf, y0 + m, dz0 + m], [xf + 0.001, y1 - m - 0.02, dz1 - m], glass, collide=False,
          density=TRIM_DENSITY)
    joint = b.hinge(door, "door_hinge", opening_axis((y1 - y0) * Y), float(rng.uniform(1.6, 1.85)))
    b.edge_strip(door, [xf, y1, (dz0 + dz1) / 2], joint=joint, height=min(0.12, 0.6 * (dz1 - dz0)), side=1.0,
                 detail="door edge pull")
    return b.finish((D, W, H))
