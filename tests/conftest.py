"""Shared fixtures: a small, fully populated scene graph."""

import numpy as np
import pytest

from artisg.memory import Articulation, ElementNode, ObjectNode, SceneGraph, Trajectory

FEATURE_DIM = 16


@pytest.fixture(autouse=True)
def _no_run_recordings(monkeypatch):
    """Commands run by tests write no run folders into ./logs (tests of recording opt back in)."""
    monkeypatch.setenv("ARTISG_NO_RECORD", "1")


def make_graph(seed: int = 0) -> SceneGraph:
    """A graph with two objects, a seen handle with a demonstrated revolute articulation,
    a seen prismatic drawer handle without trajectory, and an element discovered by interaction."""
    rng = np.random.default_rng(seed)
    g = SceneGraph(meta={"scene": "kitchen", "seed": seed})
    g.add_object(ObjectNode("cabinet_0", "cabinet", rng.normal(size=FEATURE_DIM), rng.normal(size=(50, 3))))
    g.add_object(ObjectNode("microwave_0", "microwave", rng.normal(size=FEATURE_DIM), rng.normal(size=(40, 3))))
    n = 30
    t = np.linspace(0.0, 3.0, n)
    angle = np.linspace(0.0, 1.2, n)
    poses = np.zeros((n, 7))
    poses[:, 0] = 0.4 * np.cos(angle)
    poses[:, 1] = 0.4 * np.sin(angle)
    poses[:, 2] = 0.9
    poses[:, 5] = np.sin(angle / 2)  # qz
    poses[:, 6] = np.cos(angle / 2)  # qw
    traj = Trajectory(t, poses, rng.uniform(0.5, 1.0, n))
    g.add_element(
        ElementNode(
            "cabinet_0/handle_0", "handle", "cabinet_0", rng.normal(size=FEATURE_DIM), rng.normal(size=(12, 3)),
            articulation=Articulation("revolute", [0.0, 0.0, 0.9], [0, 0, 2.0], range=1.2, residual=0.002),
            trajectory=traj, n_demonstrations=1,
        )
    )
    g.add_element(
        ElementNode(
            "cabinet_0/handle_1", "handle", "cabinet_0", rng.normal(size=FEATURE_DIM), rng.normal(size=(8, 3)),
            articulation=Articulation("prismatic", [0.1, 0.2, 0.5], [1.0, 0, 0], range=0.3),
        )
    )
    g.add_element(
        ElementNode(
            "microwave_0/edge_0", "edge", "microwave_0", rng.normal(size=FEATURE_DIM),
            trajectory=traj, source="interaction", n_demonstrations=2,
            articulation=Articulation("revolute", [1.0, 0.0, 0.9], [0, 0, -1.0], range=1.5),
        )
    )
    return g


@pytest.fixture
def graph() -> SceneGraph:
    return make_graph()
