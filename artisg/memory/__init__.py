"""The scene-graph memory: nodes, articulations, the collision world, the graph and its on-disk store."""

from artisg.memory.articulation import Articulation, Trajectory
from artisg.memory.collision_world import CollisionWorld, VoxelState
from artisg.memory.nodes import ElementNode, ObjectNode
from artisg.memory.scene_graph import SceneGraph
from artisg.memory.store import FORMAT_VERSION, READABLE_VERSIONS, load_graph, save_graph

__all__ = [
    "Articulation",
    "CollisionWorld",
    "ElementNode",
    "FORMAT_VERSION",
    "ObjectNode",
    "READABLE_VERSIONS",
    "SceneGraph",
    "Trajectory",
    "VoxelState",
    "load_graph",
    "save_graph",
]
