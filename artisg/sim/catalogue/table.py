"""Table: a static top on four legs, the support of the tabletop scene (no joints, no elements)."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import ObjectBuilder, sample_dims
from artisg.sim.catalogue import materials as mat

DEFAULT_DIMS = {"width": (1.20, 1.60), "depth": (0.70, 0.90), "height": (0.72, 0.76)}  # [m]
TOP = 0.035  # [m]
LEG = 0.05  # [m]


def build_table(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                height: float | None = None) -> ObjectAsset:
    """Wooden or painted table; its top surface is at `height` [m]."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("table", "table", rng)
    _, rgb = mat.pick(rng, mat.WOODS)
    top = b.surface("top", "wood", rgb)
    _, leg_rgb = mat.pick(rng, {"black": (0.1, 0.1, 0.1), "wood": rgb, "white": (0.9, 0.9, 0.9)})
    legs = b.material("legs", rgb=leg_rgb)
    b.box(b.root, "top", [-D / 2, -W / 2, H - TOP], [D / 2, W / 2, H], top)
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        cx, cy = sx * (D / 2 - 0.06), sy * (W / 2 - 0.06)
        b.box(b.root, f"leg_{k}", [cx - LEG / 2, cy - LEG / 2, 0.0], [cx + LEG / 2, cy + LEG / 2, H - TOP], legs)
    return b.finish((D, W, H))
