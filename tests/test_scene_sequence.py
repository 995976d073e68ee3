"""Sequential tasks in one scene (artisg.eval.scene_sequence, `artisg eval scene`) and `artisg open --save`."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from cli_run import exit_code  # tests/ is on sys.path under pytest
from test_opened_parts import _report, world_for  # noqa: E402
from test_executor_plan_scenes import kitchen  # noqa: E402

from artisg.errors import InputError
from artisg.eval.scene_sequence import (openers, run_scene_sequences, sequence_cases, sequence_table)


def test_sequence_cases_are_seeded_and_drawn_from_the_case_set():
    cases = sequence_cases(3, ("kitchen", "pantry"), 0)
    assert cases == sequence_cases(3, ("kitchen", "pantry"), 0)
    assert [(c.family, c.seed) for c in cases] == [("kitchen", 0), ("pantry", 1), ("kitchen", 2)]
    from artisg.sim.scene import build_scene

    for c in cases:
        ids = [e.id for _, e in openers(build_scene(c.family, seed=c.seed))]
        assert sorted(c.order) == sorted(ids) and len(ids) >= 5
        assert not any("knob" in e and "stove" in e for e in c.order)  # knobs turning in place open nothing
    assert len({c.order for c in cases}) == 3
    assert [c.seed for c in sequence_cases(2, ("pantry",), 1)] == [1000, 1001]
    with pytest.raises(InputError, match="number of scenes"):
        sequence_cases(0)
    with pytest.raises(InputError, match="attic"):
        sequence_cases(1, ("attic",))


def test_the_simulated_room_carries_its_joints_from_run_to_run():
    """run_open(scene_joints=...): the simulator side sets the scene's joints where an earlier run left them (clipped
    to their range) and reads them all back; the executor never sees them."""
    from artisg.eval.open_eval import scene_joint_positions, set_scene_joints
    from artisg.sim.franka_world import FrankaSimWorld
    from artisg.sim.scene import build_scene

    scene = build_scene("tabletop", seed=0)
    world = FrankaSimWorld(scene, np.eye(4))
    joints = {j.name: j for rec in scene.records for j in rec.joints}
    name = sorted(joints)[0]
    assert all(v == pytest.approx(joints[k].closed) for k, v in scene_joint_positions(world, scene).items())
    set_scene_joints(world, scene, {name: 0.5 * joints[name].open})
    assert scene_joint_positions(world, scene)[name] == pytest.approx(0.5 * joints[name].open)
    set_scene_joints(world, scene, {name: 10.0})
    assert scene_joint_positions(world, scene)[name] == pytest.approx(joints[name].open)
    with pytest.raises(InputError, match="no articulated joint"):
        set_scene_joints(world, scene, {"fridge_9/door_hinge": 0.1})
    with pytest.raises(InputError, match="finite"):
        set_scene_joints(world, scene, {name: float("nan")})


def test_a_sequence_runs_end_to_end_in_one_room():
    """The tabletop of case set 0 (its drawer, then its cabinet door): one memory with both demonstrated, the
    drawer opened and left open, then the cabinet with the drawer standing open in the simulated room and in the
    memory (the joint state the executor measured, within 15 % of the simulator's opening)."""
    report = run_scene_sequences(1, families=("tabletop",), seed=0, scan_frames=30, demo_fps=15, max_elements=2,
                                 progress=False)
    (scene,) = report["scenes"]
    first, second = scene["steps"]
    assert [first["element"], second["element"]] == ["drawer_0/handle_0", "cabinet_0/handle_0"]
    assert (first["position"], second["position"]) == (1, 2)
    assert first["open_before"] == [] and first["believed_open"] == []
    assert first["success"], first["reason"]
    assert first["disturbed"] == {} and first["room_after"]["drawer_0/drawer_0_slide"] == pytest.approx(
        first["opening"], abs=1e-3)
    assert first["joint_state"] == pytest.approx(first["opening"], rel=0.15)
    assert second["open_before"] == ["drawer_0/handle_0"] and second["believed_open"] == ["drawer_0/handle_0"]
    assert report["overall"]["n"] == 2 and set(report["by_position"]) == {"1", "2"}
    assert report["by_open_before"]["0"]["n"] == 1 and report["by_open_before"]["1"]["n"] == 1
    assert report["command"] == ("artisg eval scene --scenes tabletop --n-scenes 1 --seed 0 --workers 1 --frames 30 "
                                 "--demo-fps 15 --max-elements 2")
    table = sequence_table(report)
    assert "rerun: artisg eval scene" in table and "all" in table


def test_a_run_that_moves_another_part_of_the_room_is_no_success():
    """The simulated lift column of a base placed in an open door's way shuts it without any reflex (kitchen seed
    2, blind: a cabinet door 1.589 -> 0.013 rad while the wall cabinet above opened 99 %): the step is scored by
    what else it moved, beyond 5 % of a joint's range."""
    from artisg.eval.scene_sequence import _disturbed

    joints = {"cabinet_1/door_hinge": SimpleNamespace(range=(0.0, 1.6)), "drawer_0/drawer_0_slide": SimpleNamespace(
        range=(0.0, 0.4)), "wall_cabinet_2/door_hinge": SimpleNamespace(range=(0.0, 1.5))}
    before = {"cabinet_1/door_hinge": 1.589, "drawer_0/drawer_0_slide": 0.35}
    after = {"cabinet_1/door_hinge": 0.013, "drawer_0/drawer_0_slide": 0.345, "wall_cabinet_2/door_hinge": 1.446}
    assert _disturbed(joints, before, after, "wall_cabinet_2/door_hinge") == {"cabinet_1/door_hinge": [1.589, 0.013]}
    assert _disturbed(joints, {}, {"drawer_0/drawer_0_slide": 0.03}, "x") == {"drawer_0/drawer_0_slide": [0.0, 0.03]}
    assert _disturbed(joints, before, dict(before), "x") == {}


@pytest.mark.parametrize("argv, expected", [
    (["--scenes", "attic"], "unknown scene family 'attic'"),
    (["--n-scenes", "0"], "must be an integer in 1..1000"),
    (["--max-elements", "0"], "must be an integer in 1..1000"),
    (["--seed", "-1"], "must be an integer"),
])
def test_eval_scene_refuses_bad_arguments_at_once(argv, expected, capsys):
    assert exit_code(["eval", "scene", *argv]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1


# ---------------------------------------------------------------------------------------------- artisg open --save

@pytest.fixture(scope="module")
def drawer_open():
    """The synthetic kitchen's memory (with a collision world of its boxes) and what an executed open of its drawer
    reports: a plan and an ExecutionReport of it run exactly."""
    from executor.planner import plan_open

    g = kitchen(0)
    g.collision_world = world_for(g, lo=(-1.4, -2.6, -0.04), hi=(0.8, 2.0, 1.9))
    plan = plan_open(g, "drawer", element_id="drawer_0/handle_0")
    return g, plan, _report(plan.trajectory)


def _fake_run_open(plan, report, seen: list):
    """A stand-in for artisg.eval.open_eval.run_open that executes nothing: it notes the graph it was given and
    returns an OpenResult with the drawer plan's report."""
    from artisg.eval.open_eval import OpenResult
    from executor.stances import StancePlan

    def run_open(scene, graph, target, **kwargs):
        seen.append(graph)
        return OpenResult(True, target, kwargs.get("method", "memory"), element_id=plan.element_id, joint="j",
                          opening=0.3, opening_target=0.3, opening_fraction=1.0, peak_force_n=5.0, stances=1,
                          plan=StancePlan((plan,)), report=report)
    return run_open


def test_open_save_writes_the_joint_state_and_the_next_plan_sees_the_part_open(drawer_open, tmp_path, monkeypatch,
                                                                              capsys):
    import json

    from artisg.eval import open_eval
    from artisg.memory import load_graph, save_graph
    from artisg.memory.collision_world import VoxelState

    g, plan, report = drawer_open
    path = save_graph(g, tmp_path / "kitchen.npz")
    seen: list = []
    monkeypatch.setattr(open_eval, "run_open", _fake_run_open(plan, report, seen))
    base = ["open", "--scene", "tabletop", "--graph", str(path), "--json"]
    before = path.read_bytes()
    assert exit_code([*base, "drawer"]) == 0  # no --save: the memory is not touched
    assert path.read_bytes() == before and "memory" not in json.loads(capsys.readouterr().out)
    assert exit_code([*base, "drawer", "--save"]) == 0
    doc = json.loads(capsys.readouterr().out)
    saved = load_graph(path)
    state = saved.elements["drawer_0/handle_0"].joint_state
    assert state == pytest.approx(plan.expected_opening, abs=0.01) and state > 0.25
    assert doc["memory"]["saved"] == str(path) and doc["memory"]["joint_state"] == pytest.approx(state)
    assert all(e.joint_state == 0 for k, e in saved.elements.items() if k != "drawer_0/handle_0")
    np.testing.assert_array_equal(saved.collision_world.state_grid, g.collision_world.state_grid)  # as scanned
    # The next open is given the memory with the drawer standing 0.3 m out, as saved; plan_open plans round it (the
    # world it plans against: executor.opened_parts.with_opened_parts, the target excepted), the memory's world
    # stays as scanned. The recording shows the world the plan saw.
    from artisg.cli.open_cmd import _as_planned
    from executor.opened_parts import with_opened_parts

    assert exit_code([*base, "refrigerator"]) == 0
    given = seen[-1]
    assert given.elements["drawer_0/handle_0"].joint_state == pytest.approx(state)
    in_front = np.array([[-0.2, 0.6, 0.5], [-0.1, 0.4, 0.3]])
    planned, opened = with_opened_parts(given, exclude=("refrigerator_0/handle_0",))
    assert [p.element_id for p in opened.parts] == ["drawer_0/handle_0"]
    assert (planned.collision_world.state(in_front) == VoxelState.OCCUPIED).all()
    assert (given.collision_world.state(in_front) == VoxelState.FREE).all()
    assert (load_graph(path).collision_world.state(in_front) == VoxelState.FREE).all()
    args = SimpleNamespace(target="refrigerator", method="memory")
    assert _as_planned(given, args, "refrigerator_0/handle_0").collision_world is planned.collision_world
    assert _as_planned(given, args, "drawer_0/handle_0") is given  # the target's own part: nothing else open
    assert _as_planned(g, args, None) is g  # nothing open


def test_open_save_needs_the_memory_file(tmp_path, capsys):
    assert exit_code(["open", "drawer", "--save"]) == 2
    assert "--save writes the opened element's joint state into the memory given with --graph" in \
        capsys.readouterr().err
