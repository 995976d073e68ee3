"""Flip box: a small chest whose front looks exactly like a drawer front but flips down about its bottom edge."""

from __future__ import annotations

import numpy as np

from artisg.sim.catalogue.asset import ObjectAsset
from artisg.sim.catalogue.builder import FLAP_JOINT, PANEL, REVEAL, Y, Z, ObjectBuilder, opening_axis, sample_dims
from artisg.sim.catalogue.drawer import SMALL_BASE_HEIGHT
from artisg.sim.catalogue.style import furniture_look

DEFAULT_DIMS = {"width": (0.30, 0.50), "depth": (0.30, 0.40), "height": (0.26, 0.38)}  # base included [m]


def build_flip_box(rng: np.random.Generator, *, width: float | None = None, depth: float | None = None,
                   height: float | None = None) -> ObjectAsset:
    """Flip-down box on a low base, styled like the small drawer chest (visual ambiguity) [m]."""
    d = sample_dims(rng, DEFAULT_DIMS, width=width, depth=depth, height=height)
    W, D, H = d["width"], d["depth"], d["height"]
    b = ObjectBuilder("flip_box", "box", rng)
    look = furniture_look(b)
    xf, xb = D / 2, -D / 2
    xc = xf - PANEL
    zb = SMALL_BASE_HEIGHT  # the base keeps the open front's handle off the support
    b.plinth(xb + 0.02, xc - 0.02, W, zb, look.body)
    b.carcass(xb, xc, W, zb, H, look.body)
    z0, z1 = zb + REVEAL, H - REVEAL
    front = b.part("front", [xf, 0.0, z0], gravcomp=True)
    b.box(front, "front", [xc, -W / 2 + REVEAL, z0], [xf, W / 2 - REVEAL, z1], look.front)
    joint = b.hinge(front, "front_hinge", opening_axis((z1 - z0) * Z), float(rng.uniform(1.4, 1.57)), FLAP_JOINT)
    length = min(float(rng.uniform(0.12, 0.30)), 0.6 * W)
    b.bar_handle(front, [xf, 0.0, (z0 + z1) / 2], Y, length, joint=joint, material=look.handle)
    return b.finish((D, W, H))
