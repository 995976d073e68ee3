"""The collision world and the contact marks in recordings (issue 19, "say what was hit"), read back with Rerun."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import make_graph

from artisg.memory import CollisionWorld, VoxelState
from artisg.recording import SIM_TIME, Recorder
from artisg.recording import world as world_rec
from artisg.recording.execution import record_execution, record_open
from artisg.recording.graph import record_graph
from artisg.recording.readback import component_rows, read_recording, recording_values, static_component
from artisg.recording.world import frontier, record_clearance, thinned_voxels

SEED = 19
VOXEL_M = 0.05
ORIGIN_M = (-0.6, -0.4, 0.0)
SHAPE = (24, 16, 12)
# Positions come back as float32: a voxel centre a few metres out is exact to well below this [m].
POSITION_TOL_M = 1e-5
# Stop times come back as integer nanoseconds.
TIME_TOL_NS = 1
# A sphere's clearance as the recording colours it and as the planner's closest approach gives it [m].
CLEARANCE_TOL_M = 1e-9
CLEARANCE_COLOR_SPLIT_M = 0.05  # the synthetic shelf puts the arm's spheres on both sides of this [m]
SMALL_CAP = 40  # a cap below the synthetic world's occupied voxels, to make the recorder thin them


def synthetic_world(seed: int = SEED) -> CollisionWorld:
    """A box room: free inside, a floor slab and a wall occupied, a shelf of random occupied voxels, unknown
    beyond the wall and under the shelf."""
    rng = np.random.default_rng(seed)
    s = np.full(SHAPE, VoxelState.FREE, np.uint8)
    s[:, :, 0] = VoxelState.OCCUPIED  # floor
    s[-3, :, :] = VoxelState.OCCUPIED  # a wall at x index 21
    s[-2:, :, :] = VoxelState.UNKNOWN  # behind it, never seen
    shelf = rng.random((10, 8)) < 0.6
    s[4:14, 4:12, 6][shelf] = VoxelState.OCCUPIED
    s[4:14, 4:12, 5] = VoxelState.UNKNOWN  # the shelf's shadow
    return CollisionWorld.from_states(np.array(ORIGIN_M), VOXEL_M, s)


def _record(path, fn, *args, **kwargs):
    with Recorder.to_file(path, "test") as rec:
        fn(rec, *args, **kwargs)
    return read_recording(path)


def _as_set(points) -> np.ndarray:
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p[np.lexsort(p.T[::-1])]


def _graph_with_world(world):
    g = make_graph(seed=SEED)
    g.collision_world = world
    return g


def test_graph_recording_holds_the_occupied_voxels_at_their_centres(tmp_path):
    world = synthetic_world()
    occupied = np.argwhere(world.state_grid == VoxelState.OCCUPIED)
    assert len(occupied) <= world_rec.MAX_OCCUPIED_POINTS  # small enough to be drawn whole
    c = _record(tmp_path / "g.rrd", record_graph, _graph_with_world(world))
    assert c["/world/graph/collision/occupied"].static_rows == 1 and c["/graph/collision"].static_rows == 1
    pos = static_component(tmp_path / "g.rrd", "/world/graph/collision/occupied", "Points3D:positions")
    assert len(pos) == len(occupied)
    assert np.allclose(_as_set(pos), _as_set(world.voxel_centres(occupied)), atol=POSITION_TOL_M)
    radii = static_component(tmp_path / "g.rrd", "/world/graph/collision/occupied", "Points3D:radii")
    assert np.allclose(radii, VOXEL_M / 2)
    # the unknown frontier: unknown voxels with a free neighbour (behind the wall: none; the shelf's shadow: all)
    front = np.argwhere(frontier(world.state_grid))
    assert len(front) and not np.any(front[:, 0] >= SHAPE[0] - 2)
    pos = static_component(tmp_path / "g.rrd", "/world/graph/collision/unknown", "Points3D:positions")
    assert np.allclose(_as_set(pos), _as_set(world.voxel_centres(front)), atol=POSITION_TOL_M)
    # the same world, the same recording
    _record(tmp_path / "again.rrd", record_graph, _graph_with_world(synthetic_world()))
    assert recording_values(tmp_path / "g.rrd") == recording_values(tmp_path / "again.rrd")
    # a graph without a world records none
    c = _record(tmp_path / "n.rrd", record_graph, make_graph(seed=SEED))
    assert not any("collision" in k for k in c)


def test_a_large_world_is_thinned_to_the_cap_one_voxel_per_block(tmp_path, monkeypatch):
    world = synthetic_world()
    mask = world.state_grid == VoxelState.OCCUPIED
    ijk, block, total = thinned_voxels(mask, SMALL_CAP)
    assert total == int(mask.sum()) and len(ijk) <= SMALL_CAP < total and block > 1
    assert np.all(mask[tuple(ijk.T)])  # every drawn point is an occupied voxel
    # every block holding an occupied voxel keeps one: none is left empty, none drawn twice
    blocks = {tuple(b) for b in np.argwhere(mask) // block}
    assert sorted(blocks) == sorted(tuple(b) for b in ijk // block)
    assert np.array_equal(thinned_voxels(mask, SMALL_CAP)[0], ijk)  # deterministic
    monkeypatch.setattr(world_rec, "MAX_OCCUPIED_POINTS", SMALL_CAP)
    _record(tmp_path / "g.rrd", record_graph, _graph_with_world(world))
    pos = static_component(tmp_path / "g.rrd", "/world/graph/collision/occupied", "Points3D:positions")
    assert len(pos) == len(ijk) <= SMALL_CAP
    assert np.allclose(_as_set(pos), _as_set(world.voxel_centres(ijk)), atol=POSITION_TOL_M)
    radii = static_component(tmp_path / "g.rrd", "/world/graph/collision/occupied", "Points3D:radii")
    assert np.allclose(radii, block * VOXEL_M / 2)


def test_the_same_world_under_two_graphs_is_logged_once(tmp_path):
    world = synthetic_world()

    def both(rec):
        record_graph(rec, _graph_with_world(world), root="graph_built")
        record_graph(rec, _graph_with_world(world))

    c = _record(tmp_path / "m.rrd", both)
    assert c["/world/graph_built/collision/occupied"].static_rows == 1
    assert "/world/graph/collision/occupied" not in c
    (text,) = static_component(tmp_path / "m.rrd", "/graph/collision", "TextDocument:text")
    assert "world/graph_built/collision" in text


def _stopped_execution(n: int = 400, stop: int = 300):
    """A trajectory and the report of its execution stopped by the contact reflex after `stop` periods."""
    from executor.joint_trajectory import JointTrajectory
    from robots.panda import Q_HOME

    s = np.linspace(0.0, 1.0, n)[:, None]
    q = Q_HOME + s * np.array([0.3, 0.2, 0.0, 0.2, 0.0, 0.1, 0.0])
    stage = (np.arange(n) >= n // 2).astype(int)
    T = np.eye(4)
    T[:3, 3] = [-0.5, 0.2, 0.0]
    traj = JointTrajectory(0.001, q, np.gradient(q, 0.001, axis=0), np.zeros_like(q), np.full(n, 0.08), stage,
                           ("approach", "pull"), T)
    k = slice(0, stop)
    report = SimpleNamespace(t_s=3.0 + np.arange(stop) * 0.001, q=q[k], qd=traj.qd[k], q_ref=q[k],
                             force_n=np.linspace(0, 40, stop), gripper_width_m=np.full(stop, 0.08), stage=stage[k],
                             stage_names=("approach", "pull", "settle"), completed=False, reason="contact_force",
                             detail="hand force 40.0 N > 30.0 N")
    return traj, report


CONTACTS = ["panda_hand_c -> microwave_0/door (microwave_0)", "panda_link7_c -> counter (world)"]


def _tcp_world(traj, q):
    from robots.panda import load_pinocchio

    pin = load_pinocchio()
    return (np.asarray(traj.T_world_base) @ pin.tcp_pose(np.r_[q, 0.04, 0.04]))[:3, 3]


def test_a_reflex_stop_is_marked_at_its_time_with_the_contacts_and_the_tcp(tmp_path):
    traj, report = _stopped_execution()
    t_stop_ns = round((report.t_s[-1] - report.t_s[0]) * 1e9)
    c = _record(tmp_path / "e.rrd", record_execution, traj, report, contacts=CONTACTS)
    assert c["/execution/contact"].rows == {SIM_TIME: 1} and c["/world/contact"].rows == {SIM_TIME: 1}
    (t, (text,)), = component_rows(tmp_path / "e.rrd", "/execution/contact", "TextLog:text", SIM_TIME).items()
    assert abs(t - t_stop_ns) <= TIME_TOL_NS
    assert all(contact in text for contact in CONTACTS) and "in the pull" in text and report.detail in text
    (t, pos), = component_rows(tmp_path / "e.rrd", "/world/contact", "Points3D:positions", SIM_TIME).items()
    assert abs(t - t_stop_ns) <= TIME_TOL_NS
    assert np.allclose(pos[0], _tcp_world(traj, report.q[-1]), atol=POSITION_TOL_M)
    # through record_open: the result document's contacts
    plan = SimpleNamespace(target="microwave", method="memory", element_id="microwave_0/edge_0",
                           object_id="microwave_0", opening_fraction=1.0, T_world_base=traj.T_world_base,
                           tip_path=SimpleNamespace(SEGMENTS=()), trajectory=traj, retrieval=None, timings_s={})
    result = {"success": False, "reason": "execution: contact_force: ...", "contacts": CONTACTS}
    _record(tmp_path / "o.rrd", record_open, plan, report, result)
    (t, (text,)), = component_rows(tmp_path / "o.rrd", "/execution/contact", "TextLog:text", SIM_TIME).items()
    assert abs(t - t_stop_ns) <= TIME_TOL_NS and CONTACTS[0] in text
    # a completed run, or one stopped for another reason, has no contact mark
    report.reason = "tracking_error"
    c = _record(tmp_path / "t.rrd", record_execution, traj, report, contacts=CONTACTS)
    assert "/execution/contact" not in c and "/world/contact" not in c


def test_a_planning_failure_in_the_scene_is_marked_where_it_hit(tmp_path):
    from executor.errors import SceneCollisionError

    where = "panda_link6 is 12.0 mm inside the scanned scene at (0.40, -0.10, 0.95) m, on no object node"
    err = SceneCollisionError("pull", -0.012, "panda_link6", where, point_world=np.array([0.4, -0.1, 0.95]))
    result = {"success": False, "reason": f"planning: SceneCollisionError: {err}"}
    _record(tmp_path / "p.rrd", record_open, None, None, result, error=err)
    (t, (text,)), = component_rows(tmp_path / "p.rrd", "/plan/scene_collision", "TextLog:text", SIM_TIME).items()
    assert t == 0 and where in text and "pull" in text
    (t, pos), = component_rows(tmp_path / "p.rrd", "/world/plan/scene_collision", "Points3D:positions",
                               SIM_TIME).items()
    assert t == 0 and np.allclose(pos[0], [0.4, -0.1, 0.95], atol=POSITION_TOL_M)
    # without the error object the reason is logged as it is, and no place
    c = _record(tmp_path / "r.rrd", record_open, None, None, result)
    assert c["/plan/scene_collision"].rows == {SIM_TIME: 1} and "/world/plan/scene_collision" not in c
    # another planning failure: no mark
    c = _record(tmp_path / "i.rrd", record_open, None, None, {"success": False, "reason": "planning: IKFailed: x"})
    assert "/plan/scene_collision" not in c


def test_the_planned_moves_are_drawn_as_spheres_coloured_by_their_clearance(tmp_path):
    from executor.scene_collision import bodies_for

    traj, _ = _stopped_execution()
    world = synthetic_world()
    graph = _graph_with_world(world)
    plan = SimpleNamespace(T_world_base=traj.T_world_base, trajectory=traj,
                           clearance_m={"approach": 0.05, "pull": 0.04})
    _record(tmp_path / "c.rrd", record_clearance, [plan], graph)
    from executor.planner import Planner

    scene = Planner().scene(graph)
    scene.set_base(traj.T_world_base)
    for move in ("approach", "pull"):
        path = f"/world/plan/clearance/{move}"
        pos = np.asarray(static_component(tmp_path / "c.rrd", path, "Points3D:positions"))
        assert len(pos) == len(scene.index(bodies_for(move)))  # approach: the hand too
        got = world_rec.move_closest_spheres(scene, traj, move)
        # The planner's figure is the hulls' (its narrow phase); the spheres drawn reach past the hulls, never short.
        assert np.nanmin(got[4]) <= got[0].clearance_m + CLEARANCE_TOL_M
        assert np.nanmin(got[4]) < CLEARANCE_COLOR_SPLIT_M < np.nanmax(got[4])  # the colours tell them apart
        assert np.allclose(pos, got[1], atol=POSITION_TOL_M)
        colors = static_component(tmp_path / "c.rrd", path, "Points3D:colors")
        expected = world_rec.clearance_colors(got[4])
        packed = [(int(r) << 24) | (int(g) << 16) | (int(b) << 8) | 255 for r, g, b in expected]
        assert list(colors) == packed
        label = static_component(tmp_path / "c.rrd", f"{path}/closest", "Points3D:labels")
        assert label[0].startswith(f"{move}: {got[0].body}")
    assert len(pos) < len(scene.index(bodies_for("approach")))
    (text,) = static_component(tmp_path / "c.rrd", "/plan/clearance", "TextDocument:text")
    assert "| approach | 50.0 |" in text and "| pull | 40.0 |" in text


@pytest.mark.parametrize("clearance,rgb", [(-0.01, (255, 20, 20)), (0.05, (255, 255, 20)), (0.2, (20, 255, 20))])
def test_clearance_colours_run_red_yellow_green(clearance, rgb):
    assert tuple(world_rec.clearance_colors([clearance])[0]) == rgb
