"""Scene registry and entry point: ``build_scene`` for a family name or a user MJCF path, seeded and reproducible."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from artisg.errors import SceneError
from artisg.sim import families
from artisg.sim.catalogue import kind_names
from artisg.sim.layout import Layout, assemble
from artisg.sim.sim_scene import SimScene

DEFAULT_SCENE = "kitchen"

SCENE_FAMILIES: dict[str, Callable[[np.random.Generator], Layout]] = dict(families.FAMILIES)


def scene_names() -> list[str]:
    """Names of the built-in scene families, the default first."""
    return [DEFAULT_SCENE] + sorted(n for n in SCENE_FAMILIES if n != DEFAULT_SCENE)


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SceneError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def build_scene(name: str = DEFAULT_SCENE, seed: int = 0) -> SimScene:
    """Build a scene family (see `scene_names()`) with `seed`, or load a user MJCF file.

    A name ending in ".xml" (or naming an existing file) is read as a user MJCF with its
    "<stem>.artisg.json" sidecar; `seed` is then ignored.
    """
    if name in SCENE_FAMILIES:
        seed = _check_seed(seed)
        rng = np.random.default_rng(seed)
        return assemble(SCENE_FAMILIES[name](rng), name, seed, rng)
    if str(name).endswith(".xml") or Path(str(name)).is_file():
        from artisg.sim.user_scene import load_user_scene

        return load_user_scene(name)
    raise SceneError(f"unknown scene {name!r}; valid scenes: {', '.join(scene_names())}, "
                     "or a path to an MJCF .xml file with a .artisg.json sidecar")


def build_object_scene(kind: str, seed: int = 0, **dims) -> SimScene:
    """One catalogue object of `kind` alone in a small room, e.g. for joint and grasp tests.

    `dims` (width, depth, height [m], ...) go to the kind's builder. Valid kinds:
    see `artisg.sim.catalogue.kind_names()`.
    """
    seed = _check_seed(seed)
    if kind not in kind_names():
        raise SceneError(f"unknown object kind {kind!r}; valid kinds: {', '.join(kind_names())}")
    rng = np.random.default_rng(seed)
    return assemble(families.single_object(kind, rng, **dims), f"object:{kind}", seed, rng)
