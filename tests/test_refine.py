"""Interaction-augmented refinement (paper IV-C): attach within the threshold, discover beyond it, one node per element."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artisg.errors import InputError
from artisg.features import HashingEncoder, element_text, embed_graph
from artisg.memory import Articulation, ElementNode, ObjectNode, SceneGraph, Trajectory, load_graph, save_graph
from artisg.memory.refine import (ATTACH_DISTANCE_M, CONTACT_WINDOW_S, DemonstrationEvidence, RefineParams,
                                  grasp_region, refine_graph)

# A margin on either side of the threshold that tracking noise cannot cross [m].
BOUNDARY_MARGIN_M = 0.005
# Points of a discovered node lie within the grasp region's half diagonal of p_1 [m].
REGION_REACH_M = float(np.linalg.norm([0.01, 0.011, 0.025]))
AXIS_TOL = 1e-9  # closed-form fusion vs the code [-]
HINGE = np.array([1.0, 0.0, 0.9])  # the cabinet door's hinge [m]
HANDLE = np.array([1.04, 0.45, 0.68])  # the bar handle's centre [m]
EDGE_CONTACT = np.array([1.03, 1.02, 1.15])  # the microwave's hidden door edge: first contact [m]
BUTTON = np.array([1.01, 1.45, 1.2])  # the microwave's push button [m]


def _plane(x, y0, y1, z0, z1, step=0.02):
    y, z = np.meshgrid(np.arange(y0, y1, step), np.arange(z0, z1, step), indexing="ij")
    return np.column_stack([np.full(y.size, x), y.ravel(), z.ravel()])


def make_scene_graph() -> SceneGraph:
    """A cabinet with a seen bar handle and a microwave with a seen button; its door edge is hidden."""
    g = SceneGraph(meta={"scene": "synthetic"})
    g.add_object(ObjectNode("cabinet_0", "cabinet", points=_plane(1.0, 0.0, 0.5, 0.4, 0.9)))
    g.add_object(ObjectNode("microwave_0", "microwave", points=_plane(1.0, 1.0, 1.5, 1.0, 1.3)))
    bar = HANDLE + np.column_stack([np.zeros(15), np.zeros(15), np.linspace(-0.075, 0.075, 15)])  # centre included
    g.add_element(ElementNode("cabinet_0/handle_0", "handle", "cabinet_0", points=bar))
    g.add_element(ElementNode("microwave_0/button_0", "button", "microwave_0",
                              points=BUTTON + np.random.default_rng(0).normal(0, 0.004, (10, 3))))
    return g


def swing(p1: np.ndarray, hinge: np.ndarray, *, angle=1.2, n=40, seed=0, noise_m=0.0005, hold=5) -> Trajectory:
    """A tip holding still at p1 for `hold` poses (0.077 s apart), then swinging about a vertical hinge;
    approach -x (into the door); quality in [0.5, 1]."""
    rng = np.random.default_rng(seed)
    theta = np.concatenate([np.zeros(hold), np.linspace(0.0, angle, n - hold)])
    R0 = np.column_stack([[0, -1, 0], [0, 0, 1], [-1, 0, 0]]).astype(float)  # tip x, y, z in the world
    Rz = Rotation.from_euler("z", theta[:, None])
    pos = hinge + Rz.apply(p1 - hinge) + rng.normal(0, noise_m, (n, 3))
    pos[:hold] = p1
    quat = (Rz * Rotation.from_matrix(R0)).as_quat()
    return Trajectory(np.linspace(0, 3, n), np.column_stack([pos, quat]), rng.uniform(0.5, 1.0, n))


def revolute(hinge, direction=(0, 0, 1), residual=0.002, angle=1.2) -> Articulation:
    return Articulation("revolute", hinge, direction, range=angle, residual=residual)


def test_attach_within_threshold():
    g = make_scene_graph()
    p1 = HANDLE + [0.02, 0.0, 0.01]
    demo = DemonstrationEvidence(swing(p1, HINGE), revolute(HINGE), "handle demo")
    out, (d,) = refine_graph(g, [demo])
    assert d.action == "attached" and d.node_id == "cabinet_0/handle_0" and d.nearest_id == d.node_id
    assert d.distance_m < ATTACH_DISTANCE_M and d.demo == "handle demo"
    node = out.elements["cabinet_0/handle_0"]
    assert node.source == "seen" and node.n_demonstrations == 1 and node.label == "handle"
    assert node.articulation.type == "revolute" and node.trajectory is demo.trajectory
    assert len(out.elements) == len(g.elements)
    assert g.elements["cabinet_0/handle_0"].articulation is None  # the input graph is not modified


def test_create_beyond_threshold_links_nearest_object():
    g = make_scene_graph()
    hinge = np.array([1.0, 1.5, 1.15])
    demo = DemonstrationEvidence(swing(EDGE_CONTACT, hinge, angle=-1.4), revolute(hinge, (0, 0, -1), angle=1.4))
    out, (d,) = refine_graph(g, [demo])
    assert d.action == "created" and d.nearest_id == "microwave_0/button_0"
    assert d.distance_m > ATTACH_DISTANCE_M
    node = out.elements[d.node_id]
    assert node.source == "interaction" and node.parent_id == "microwave_0" == d.parent_id
    assert node.label == "edge" and node.n_demonstrations == 1
    assert node.articulation.type == "revolute" and node.trajectory is demo.trajectory
    assert len(node.points) and np.linalg.norm(node.points - EDGE_CONTACT, axis=1).max() <= REGION_REACH_M + 1e-6
    assert "found by demonstration" in element_text(node, out.objects["microwave_0"])


@pytest.mark.parametrize("offset, action", [(ATTACH_DISTANCE_M - BOUNDARY_MARGIN_M, "attached"),
                                            (ATTACH_DISTANCE_M + BOUNDARY_MARGIN_M, "created")])
def test_threshold_boundary(offset, action):
    g = make_scene_graph()
    p1 = HANDLE + [offset, 0.0, 0.0]  # straight out of the bar's centre point
    _, (d,) = refine_graph(g, [DemonstrationEvidence(swing(p1, HINGE), revolute(HINGE))])
    assert d.action == action
    assert d.distance_m == pytest.approx(offset, abs=1e-6)


def test_custom_threshold():
    g = make_scene_graph()
    p1 = HANDLE + [0.03, 0.0, 0.0]
    demo = DemonstrationEvidence(swing(p1, HINGE), revolute(HINGE))
    assert refine_graph(g, [demo], RefineParams(attach_distance_m=0.02))[1][0].action == "created"
    assert refine_graph(g, [demo], RefineParams(attach_distance_m=0.05))[1][0].action == "attached"


def _edge_demos(n):
    hinge = np.array([1.0, 1.5, 1.15])
    return [DemonstrationEvidence(swing(EDGE_CONTACT + [0, 0, 0.01 * i], hinge, angle=-1.4, seed=i),
                                  revolute(hinge + [0, 0.002 * i, 0], (0, 0, -1), residual=0.002 * (i + 1),
                                           angle=1.4 - 0.1 * i), f"edge {i}") for i in range(n)]


def test_repeated_demos_refine_one_node():
    g = make_scene_graph()
    out, decisions = refine_graph(g, _edge_demos(2))
    assert [d.action for d in decisions] == ["created", "attached"]
    assert decisions[0].node_id == decisions[1].node_id
    assert len(out.elements) == len(g.elements) + 1
    node = out.elements[decisions[0].node_id]
    assert node.n_demonstrations == 2 and node.source == "interaction"
    # The same evidence in two refine calls gives the same single node.
    once, _ = refine_graph(g, _edge_demos(2)[:1])
    twice, (d,) = refine_graph(once, _edge_demos(2)[1:])
    assert d.action == "attached" and len(twice.elements) == len(out.elements)
    assert twice.elements[d.node_id].n_demonstrations == 2


def test_fusion_is_weighted_by_quality_over_residual_squared():
    g = make_scene_graph()
    tilt = np.radians(4.0)
    dirs = [np.array([np.sin(tilt), 0, np.cos(tilt)]), np.array([-np.sin(tilt), 0, np.cos(tilt)])]
    residuals = [0.001, 0.003]
    demos = [DemonstrationEvidence(swing(HANDLE + [0.02, 0, 0.01 * i], HINGE, seed=i),
                                   Articulation("revolute", HINGE, dirs[i], range=1.0 + 0.1 * i, residual=residuals[i]))
             for i in range(2)]
    # A prismatic misfit with a large residual is outvoted.
    demos.append(DemonstrationEvidence(swing(HANDLE + [0.02, 0, 0.0], HINGE, seed=5),
                                       Articulation("prismatic", HANDLE, [1, 0, 0], range=0.3, residual=0.05)))
    out, decisions = refine_graph(g, demos)
    assert {d.node_id for d in decisions} == {"cabinet_0/handle_0"}
    node = out.elements["cabinet_0/handle_0"]
    w = np.array([d.trajectory.quality.mean() / r ** 2 for d, r in zip(demos, residuals)])
    expected = (w[:, None] * np.array(dirs)).sum(axis=0)
    expected /= np.linalg.norm(expected)
    assert node.articulation.type == "revolute" and node.n_demonstrations == 3
    np.testing.assert_allclose(node.articulation.axis_direction, expected, atol=AXIS_TOL)
    assert node.articulation.range == pytest.approx(1.0)  # range and trajectory of the best-weighted demo
    assert node.trajectory is demos[0].trajectory


def test_deterministic():
    enc = HashingEncoder(dim=64)
    runs = []
    for _ in range(2):
        g = make_scene_graph()
        embed_graph(g, enc)
        runs.append(refine_graph(g, _edge_demos(2) + [DemonstrationEvidence(swing(HANDLE + [0.02, 0, 0], HINGE),
                                                                                revolute(HINGE))], encoder=enc))
    (a, da), (b, db) = runs
    assert da == db and list(a.elements) == list(b.elements)
    for k in a.elements:
        np.testing.assert_array_equal(a.elements[k].points, b.elements[k].points)
        np.testing.assert_array_equal(a.elements[k].feature, b.elements[k].feature)


def test_features_use_the_graphs_encoder():
    enc = HashingEncoder(dim=64)
    g = make_scene_graph()
    embed_graph(g, enc)
    out, decisions = refine_graph(g, _edge_demos(1), encoder=enc)
    node = out.elements[decisions[0].node_id]
    assert node.feature.shape == (64,)
    np.testing.assert_allclose(node.feature, enc.encode([element_text(node, out.objects["microwave_0"])])[0])
    with pytest.raises(InputError, match="hashing"):
        g.meta["feature_encoder"] = "minilm"
        refine_graph(g, _edge_demos(1), encoder=enc)


def test_graph_saves_and_loads(tmp_path):
    out, decisions = refine_graph(make_scene_graph(), _edge_demos(2))
    loaded = load_graph(save_graph(out, tmp_path / "refined.npz"))
    node = loaded.elements[decisions[0].node_id]
    assert node.source == "interaction" and node.n_demonstrations == 2 and node.label == "edge"
    np.testing.assert_allclose(node.articulation.axis_direction, out.elements[node.id].articulation.axis_direction)
    assert loaded.edges == out.edges


def test_untracked_contact_is_rejected_not_guessed():
    g = make_scene_graph()
    traj = swing(EDGE_CONTACT, np.array([1.0, 1.5, 1.15]), angle=-1.4)
    q = traj.quality.copy()
    q[traj.t - traj.t[0] <= CONTACT_WINDOW_S] = 0.0  # the sphere unseen while the hand holds the edge
    demo = DemonstrationEvidence(Trajectory(traj.t, traj.poses, q), revolute(HINGE))
    out, (d,) = refine_graph(g, [demo])
    assert d.action == "rejected" and d.node_id is None and d.contact_quality == 0.0
    assert len(out.elements) == len(g.elements)
    assert refine_graph(g, [demo], RefineParams(min_contact_quality=0.0))[1][0].action == "created"


def test_first_contact_is_the_quality_weighted_hold():
    n = 10
    t = np.linspace(0.0, 0.45, n)  # 0.05 s apart: the first 6 poses lie in the 0.25 s window
    poses = np.tile([0.0, 0.0, 0.0, 0, 0, 0, 1.0], (n, 1))
    poses[:, 0] = np.arange(n) * 0.01
    quality = np.array([0.0, 1.0, 0.5, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 1.0])
    pose, q = DemonstrationEvidence(Trajectory(t, poses, quality)).first_contact()
    in_window = t <= CONTACT_WINDOW_S
    expected = (quality[in_window] * poses[in_window, 0]).sum() / quality[in_window].sum()
    assert q == 1.0 and pose[0] == pytest.approx(expected)


def test_bad_inputs_raise():
    g = SceneGraph()
    with pytest.raises(InputError, match="no object"):
        refine_graph(g, _edge_demos(1))
    with pytest.raises(InputError, match="Trajectory"):
        DemonstrationEvidence(np.zeros((3, 7)))
    with pytest.raises(InputError, match="attach_distance_m"):
        RefineParams(attach_distance_m=-1.0)
    with pytest.raises(InputError, match="DemonstrationEvidence"):
        refine_graph(make_scene_graph(), ["not evidence"])


def test_grasp_region_follows_the_tip():
    pose = np.array([1.0, 2.0, 3.0, *Rotation.from_euler("z", 90, degrees=True).as_quat()])
    pts = grasp_region(pose)
    box = np.array(RefineParams().grasp_region_tip_m)
    local = Rotation.from_quat(pose[3:]).inv().apply(pts - pose[:3])
    assert np.all(local >= box[:, 0] - 1e-6) and np.all(local <= box[:, 1] + 1e-6)


# --------------------------------------------------------------------------- the CLI and a rendered demo

def artisg(*args):
    return subprocess.run([sys.executable, "-m", "artisg", *args], capture_output=True, text=True)


def test_cli_bad_inputs_exit_2_and_write_nothing(tmp_path):
    graph = save_graph(make_scene_graph(), tmp_path / "g.npz")
    out = tmp_path / "out.npz"
    not_a_demo = tmp_path / "empty"
    not_a_demo.mkdir()
    res = artisg("refine", str(graph), str(not_a_demo), str(tmp_path / "missing"), "--out", str(out))
    assert res.returncode == 2 and not out.exists()
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 2 and "empty" in lines[0] and "missing" in lines[1] and "Traceback" not in res.stderr
    bad_graph = tmp_path / "bad.npz"
    bad_graph.write_bytes(b"garbage")
    res = artisg("refine", str(bad_graph), str(not_a_demo), "--out", str(out))
    assert res.returncode == 2 and not out.exists() and res.stderr.count("\n") == 1
    res = artisg("refine", str(graph), str(not_a_demo), "--out", str(tmp_path / "nofolder" / "o.npz"))
    assert res.returncode == 2 and "does not exist" in res.stderr


def test_cli_memory_bad_selection_exit_2(tmp_path):
    out = tmp_path / "m.npz"
    res = artisg("memory", "kitchen", "--elements", "frobnicator", "--out", str(out))
    assert res.returncode == 2 and not out.exists()
    assert res.stderr.count("\n") == 1 and "frobnicator" in res.stderr and "microwave" in res.stderr


MICROWAVE_SEED = 0
SCAN_FRAMES = 30
DEMO_FPS = 12.0
DEMO_OPEN_S = 1.0


@pytest.fixture(scope="module")
def microwave_memory(tmp_path_factory):
    """A microwave alone: a short scan, its static graph, one rendered demonstration of its hidden door edge."""
    from artisg.sim.memory_builder import build_memory
    from artisg.sim.scene import build_object_scene

    scene = build_object_scene("microwave", MICROWAVE_SEED)
    work = tmp_path_factory.mktemp("microwave")
    result = build_memory(scene, seed=MICROWAVE_SEED, n_frames=SCAN_FRAMES, work_dir=work / "work",
                          encoder="hashing", demo_fps=DEMO_FPS, open_duration_s=DEMO_OPEN_S, progress=False)
    static = save_graph(result.static_graph, work / "static.npz")
    return scene, result, static


def test_memory_builder_discovers_the_hidden_edge(microwave_memory):
    from artisg.eval.graph_suite import _match_hidden, hidden_element_points

    scene, result, _ = microwave_memory
    (d,) = result.decisions
    assert d.action == "created" and result.demos[0]["element"].endswith("edge_0")
    node = result.graph.elements[d.node_id]
    assert node.source == "interaction" and node.label == "edge" and node.articulation.type == "revolute"
    assert result.graph.objects[node.parent_id].label == "microwave"
    # The evaluator's test: the discovered node shares a 1 cm voxel with the hidden strip.
    assert set(_match_hidden(result.graph, hidden_element_points(scene), set()).values()) == \
        {e.id for e in scene.truth.elements if not e.visible}
    assert (result.work_dir / "scan" / "scan.json").is_file()


def test_cli_refine_end_to_end_repeated_demo(microwave_memory, tmp_path):
    _, result, static = microwave_memory
    demo = result.demos[0]["folder"]
    out = tmp_path / "refined.npz"
    res = artisg("refine", str(static), demo, demo, "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert [d["action"] for d in doc["decisions"]] == ["created", "attached"]
    assert doc["n_created"] == 1 and doc["n_elements"] == len(result.static_graph.elements) + 1
    node = load_graph(out).elements[doc["decisions"][0]["node_id"]]
    assert node.n_demonstrations == 2 and node.source == "interaction"
