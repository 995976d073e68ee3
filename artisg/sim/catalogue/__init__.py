"""Catalogue of procedural articulated objects: a registry from kind name to builder.

A builder takes a seeded ``np.random.Generator`` and optional dimensions
(width, depth, height [m]) and returns an ``ObjectAsset``; all randomness comes
from the passed generator.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from artisg.errors import SceneError
from artisg.sim.catalogue.asset import ElementSpec, JointSpec, ObjectAsset
from artisg.sim.catalogue.cabinet import build_cabinet
from artisg.sim.catalogue.dishwasher import build_dishwasher
from artisg.sim.catalogue.drawer import build_drawer
from artisg.sim.catalogue.flip_box import build_flip_box
from artisg.sim.catalogue.microwave import build_microwave
from artisg.sim.catalogue.refrigerator import build_refrigerator
from artisg.sim.catalogue.sliding_door import build_sliding_door
from artisg.sim.catalogue.stove import build_stove
from artisg.sim.catalogue.table import build_table
from artisg.sim.catalogue.wall_cabinet import build_wall_cabinet

Builder = Callable[..., ObjectAsset]

KINDS: dict[str, Builder] = {
    "cabinet": build_cabinet,
    "drawer": build_drawer,
    "microwave": build_microwave,
    "refrigerator": build_refrigerator,
    "dishwasher": build_dishwasher,
    "flip_box": build_flip_box,
    "wall_cabinet": build_wall_cabinet,
    "sliding_door": build_sliding_door,
    "stove": build_stove,
    "table": build_table,
}


def kind_names() -> list[str]:
    """Names of all catalogue kinds, sorted."""
    return sorted(KINDS)


def build_object(kind: str, rng: np.random.Generator, **dims) -> ObjectAsset:
    """Build one object of `kind`; `dims` are passed to its builder (width, depth, height [m], ...)."""
    if kind not in KINDS:
        raise SceneError(f"unknown object kind {kind!r}; valid kinds: {', '.join(kind_names())}")
    return KINDS[kind](rng, **dims)


__all__ = ["KINDS", "ElementSpec", "JointSpec", "ObjectAsset", "build_object", "kind_names"]
