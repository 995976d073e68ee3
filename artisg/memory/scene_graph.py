"""The functional 3D scene graph G = {N_obj, N_ele, E}: the robot's memory of a room."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from artisg.errors import GraphError
from artisg.memory.collision_world import CollisionWorld
from artisg.memory.nodes import ElementNode, ObjectNode

# Metadata values longer than this (and nested ones) are left out of the summary; --json has them all.
SUMMARY_META_MAX_CHARS = 80
# A build's error about the collision world is cut to this many characters in the summary's one line.
SUMMARY_ERROR_MAX_CHARS = 200


@dataclass
class SceneGraph:
    """Object nodes, element nodes, and the edges element -> parent object.

    Each element has exactly one parent (``ElementNode.parent_id``); an object may have
    many elements. All feature vectors in one graph share one dimension (or are empty).

    Attributes:
        objects: object nodes by id, in insertion order.
        elements: element nodes by id, in insertion order.
        meta: free-form JSON-serialisable metadata (scene name, encoder name, build settings).
        collision_world: the occupancy grid and distance field of everything the scan saw, in the world frame
            (docs/collision_world.md), or None: a version-1 memory, or a build without one.
    """

    objects: dict[str, ObjectNode] = field(default_factory=dict)
    elements: dict[str, ElementNode] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    collision_world: CollisionWorld | None = None

    def add_object(self, node: ObjectNode) -> ObjectNode:
        if node.id in self.objects or node.id in self.elements:
            raise GraphError(f"duplicate node id {node.id!r}")
        self._check_feature_dim(node.id, node.feature)
        self.objects[node.id] = node
        return node

    def add_element(self, node: ElementNode) -> ElementNode:
        if node.id in self.objects or node.id in self.elements:
            raise GraphError(f"duplicate node id {node.id!r}")
        if node.parent_id not in self.objects:
            raise GraphError(f"element {node.id!r} points to a missing parent object {node.parent_id!r}")
        self._check_feature_dim(node.id, node.feature)
        self.elements[node.id] = node
        return node

    @property
    def edges(self) -> list[tuple[str, str]]:
        """Edges as (element id, parent object id) pairs."""
        return [(e.id, e.parent_id) for e in self.elements.values()]

    @property
    def feature_dim(self) -> int:
        """Dimension D shared by all non-empty feature vectors (0 if none has one)."""
        for node in (*self.objects.values(), *self.elements.values()):
            if node.feature.size:
                return int(node.feature.size)
        return 0

    def children(self, object_id: str) -> list[ElementNode]:
        """Elements whose parent is ``object_id``."""
        if object_id not in self.objects:
            raise GraphError(f"no object node {object_id!r}")
        return [e for e in self.elements.values() if e.parent_id == object_id]

    def node(self, node_id: str) -> ObjectNode | ElementNode:
        if node_id in self.objects:
            return self.objects[node_id]
        if node_id in self.elements:
            return self.elements[node_id]
        raise GraphError(f"no node {node_id!r} in the graph")

    def validate(self) -> "SceneGraph":
        """Check every invariant of the whole graph; raise GraphError on the first violation."""
        ids = list(self.objects) + list(self.elements)
        if len(set(ids)) != len(ids):
            raise GraphError("an id is used by both an object and an element")
        dims = {n.feature.size for n in (*self.objects.values(), *self.elements.values()) if n.feature.size}
        if len(dims) > 1:
            raise GraphError(f"feature vectors have different dimensions {sorted(dims)}")
        for key, obj in self.objects.items():
            if key != obj.id:
                raise GraphError(f"object stored under {key!r} has id {obj.id!r}")
        for key, el in self.elements.items():
            if key != el.id:
                raise GraphError(f"element stored under {key!r} has id {el.id!r}")
            if el.parent_id not in self.objects:
                raise GraphError(f"element {el.id!r} points to a missing parent object {el.parent_id!r}")
        if self.collision_world is not None and not isinstance(self.collision_world, CollisionWorld):
            raise GraphError(f"collision_world must be a CollisionWorld or None, got "
                             f"{type(self.collision_world).__name__}")
        return self

    def _check_feature_dim(self, node_id: str, feature: np.ndarray) -> None:
        d = self.feature_dim
        if feature.size and d and feature.size != d:
            raise GraphError(f"node {node_id!r}: feature dimension {feature.size} differs from the graph's {d}")

    def summary(self) -> str:
        """A readable multi-line summary: nodes, elements per object, articulations."""
        n_art = sum(e.articulation is not None for e in self.elements.values())
        n_int = sum(e.source == "interaction" for e in self.elements.values())
        lines = [
            f"scene graph: {len(self.objects)} objects, {len(self.elements)} elements "
            f"({n_art} articulated, {n_int} discovered by interaction), feature dim {self.feature_dim}"
        ]
        lines.append(f"  {collision_world_line(self.collision_world, self.meta.get('collision_world'))}")
        for key in sorted(self.meta):
            value = self.meta[key]
            if isinstance(value, (str, int, float, bool)) and len(str(value)) <= SUMMARY_META_MAX_CHARS:
                lines.append(f"  {key}: {value}")
        for obj in self.objects.values():
            kids = self.children(obj.id)
            lines.append(f"- {obj.id} [{obj.label}] {len(obj.points)} points, {len(kids)} elements")
            for el in kids:
                tag = "seen" if el.source == "seen" else "discovered by interaction"
                lines.append(f"    - {el.id} [{el.label}] {len(el.points)} points, {tag}")
                if el.articulation is not None:
                    a = el.articulation
                    unit = "m" if a.type == "prismatic" else "rad"
                    p = ", ".join(f"{v:.3f}" for v in a.axis_point)
                    d = ", ".join(f"{v:.3f}" for v in a.axis_direction)
                    lines.append(
                        f"        {a.type}: axis point ({p}) m, direction ({d}), "
                        f"range {a.range:.3f} {unit}, residual {a.residual * 1000:.1f} mm"
                    )
                if el.trajectory is not None:
                    tr = el.trajectory
                    lines.append(
                        f"        trajectory: {len(tr)} poses over {tr.duration:.2f} s, "
                        f"mean quality {tr.quality.mean():.2f}, from {el.n_demonstrations} demonstration(s)"
                    )
        return "\n".join(lines)


def collision_world_line(world: CollisionWorld | None, built: dict | None = None) -> str:
    """One line on a graph's collision world: grid shape, voxel size and the shares of each voxel state; without
    one, why not (the build's ``meta["collision_world"]`` entry `built` records an error where it failed)."""
    error = built.get("error") if isinstance(built, dict) else None
    if world is None and isinstance(error, str):
        text = " ".join(error.split())
        if len(text) > SUMMARY_ERROR_MAX_CHARS:
            text = text[:SUMMARY_ERROR_MAX_CHARS] + "..."
        return f"no collision world: the build could not carve the scan ({text})"
    if world is None:
        return ("no collision world (a version-1 memory or a build without one: rebuild it to plan against the "
                "whole scan)")
    nx, ny, nz = world.shape
    shares = world.fractions()
    return (f"collision world: {nx} x {ny} x {nz} voxels of {world.voxel_size_m * 100:g} cm, occupied "
            f"{shares['occupied']:.3f}, free {shares['free']:.3f}, unknown {shares['unknown']:.3f}"
            + (" (unknown counts as an obstacle)" if world.unknown_is_occupied else " (unknown counts as free)"))
