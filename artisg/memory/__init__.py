"""The scene-graph memory: nodes, articulations, the graph and its on-disk store."""

from artisg.memory.articulation import Articulation, Trajectory
from artisg.memory.nodes import ElementNode, ObjectNode
from artisg.memory.scene_graph import SceneGraph
from artisg.memory.store import FORMAT_VERSION, load_graph, save_graph

__all__ = [
    "Articulation",
    "ElementNode",
    "FORMAT_VERSION",
    "ObjectNode",
    "SceneGraph",
    "Trajectory",
    "load_graph",
    "save_graph",
]
