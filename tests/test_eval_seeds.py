"""Held-out case sets (issue 19): `rollouts --seed S` and `eval graph --seed S` shift the scene seeds, and with
them the demonstration draws, into set S's own block; set 0, the default, is unchanged.

Only seed arithmetic is checked for sets at or above 6 (scene seeds 6000 and up): no such scene is built here.
"""

from __future__ import annotations

import pytest

from cli_run import exit_code  # tests/ is on sys.path under pytest
import artisg.eval.graph_suite as graph_suite
import artisg.eval.rollouts as rollouts
from artisg.errors import ArtisgError, InputError
from artisg.eval.graph_suite import case_set_seeds
from artisg.eval.rollouts import SCENE_SEEDS_PER_SET, rollout_cases, scene_seed_block

# rollout_cases(6, 0) as drawn before case sets had blocks (commit 133c92a): set 0 must stay these cases.
SET0_N6 = [("pantry", 175, "microwave_0/edge_0"), ("pantry", 175, "flip_box_0/handle_0"),
           ("pantry", 175, "cabinet_0/knob_0"), ("pantry", 175, "refrigerator_0/handle_1"),
           ("pantry", 175, "wall_cabinet_0/handle_0"), ("kitchen", 180, "dishwasher_0/handle_0")]


def test_rollout_set_0_is_unchanged_and_set_1_draws_its_own_block():
    dev = rollout_cases(6, 0)
    assert [(c.family, c.seed, c.element_id) for c in dev] == SET0_N6
    fresh = rollout_cases(6, 1)
    assert all(1000 <= c.seed <= 1999 for c in fresh)
    assert {c.seed for c in fresh}.isdisjoint(c.seed for c in dev)
    assert [c.group for c in fresh[:3]] == ["microwave", "flip_box", "cabinet_knob"]  # the deceptive ones still lead


def test_rollout_scene_seed_blocks():
    assert SCENE_SEEDS_PER_SET == 1000
    assert scene_seed_block(0) == (0, 999) and scene_seed_block(1) == (1000, 1999)
    assert scene_seed_block(7) == (7000, 7999)  # others' evaluation sets: allowed, only not built here
    assert scene_seed_block(rollouts.MAX_CASE_SET_SEED)[1] <= 2**32 - 1
    for bad in (-1, rollouts.MAX_CASE_SET_SEED + 1, 1.5, True):
        with pytest.raises(InputError, match="case-set seed"):
            scene_seed_block(bad)
    with pytest.raises(InputError, match="case-set seed"):
        rollout_cases(1, -1)


def test_a_rollout_set_that_needs_more_scenes_than_its_block_is_refused(monkeypatch):
    monkeypatch.setattr(rollouts, "SCENE_SEEDS_PER_SET", 2)  # a two-scene block: 100 cases cannot fit
    with pytest.raises(InputError, match=r"case set 0 ran out of scene seeds: 100 cases need more than its 0\.\.1 "):
        rollout_cases(100, 0)


def test_rollout_demonstrations_are_drawn_from_the_case_scene_seed(monkeypatch):
    import artisg.sim.memory_builder

    seen = []

    def no_memory(scene, *, seed, **kwargs):
        seen.append(seed)
        raise ArtisgError("not built in this test")

    monkeypatch.setattr(artisg.sim.memory_builder, "build_memory", no_memory)
    case = rollout_cases(1, 1)[0]
    row = rollouts.run_case(case, methods=("memory",))
    assert seen == [case.seed] and 1000 <= case.seed <= 1999 and "memory_error" in row


def test_rollout_report_records_its_scene_seed_block(monkeypatch):
    def fake_case(case, methods, scan_frames):
        return {"case": {"group": case.group, "deceptive": case.deceptive},
                "methods": {m: {"success": True} for m in methods}}

    monkeypatch.setattr(rollouts, "run_case", fake_case)
    report = rollouts.run_rollouts(1, methods=["pull"], seed=1, progress=False)
    assert report["settings"]["seed"] == 1 and report["settings"]["scene_seed_block"] == [1000, 1999]


def test_graph_case_set_seed_arithmetic():
    assert case_set_seeds([0, 1]) == (0, 1)  # set 0: the seeds as given, as before
    assert case_set_seeds([7000, 7001], 0) == (7000, 7001)  # scene seeds given directly stay reachable
    assert case_set_seeds([0, 1], 2) == (2000, 2001)
    assert case_set_seeds([999], 3) == (3999,)
    assert case_set_seeds([0], graph_suite.MAX_CASE_SET_SEED)[0] + 999 <= 2**32 - 1
    with pytest.raises(InputError, match=r"offsets in its scene seeds 1000\.\.1999\), got 1000"):
        case_set_seeds([1000], 1)  # set 2's scene
    for bad in (-1, graph_suite.MAX_CASE_SET_SEED + 1, 1.5):
        with pytest.raises(InputError, match="case-set seed"):
            case_set_seeds([0], bad)


def test_graph_suite_scans_and_demonstrates_the_shifted_scene_seeds(monkeypatch, tmp_path):
    built = []

    class Stop(Exception):
        pass

    def no_scene(name, seed):
        built.append(seed)
        raise Stop

    monkeypatch.setattr(graph_suite, "build_scene", no_scene)
    with pytest.raises(Stop):
        graph_suite.run_graph_suite(["kitchen"], [3], variants=["artisg"], encoder="hashing", case_set=2,
                                    progress=False)
    assert built == [2003]

    drawn = []
    monkeypatch.setattr(graph_suite, "articulated_elements", lambda scene: [])
    monkeypatch.setattr(graph_suite, "record_demonstrations",
                        lambda scene, root, elements, *, seed, **kw: drawn.append(seed) or [])
    monkeypatch.setattr(graph_suite, "refine_with_demos", lambda graph, folders, encoder: (graph, [], []))
    graph_suite._with_human(None, "graph", tmp_path, 2003, "none", 30.0, None, None, False)
    assert drawn == [2003]


def test_cli_takes_the_case_set_seed(monkeypatch):
    from artisg.cli import eval_cmd, rollouts_cmd

    monkeypatch.setenv("ARTISG_NO_RECORD", "1")
    assert rollouts_cmd.ROLLOUT_CASE_SETS_MAX == rollouts.MAX_CASE_SET_SEED
    assert eval_cmd.GRAPH_CASE_SETS_MAX == graph_suite.MAX_CASE_SET_SEED
    calls = []

    def fake_rollouts(n, **kwargs):
        calls.append(kwargs["seed"])
        return {"settings": {}, "methods": {}, "cases": []}

    def fake_graph(scenes, seeds, **kwargs):
        calls.append((list(seeds), kwargs["case_set"]))
        raise InputError("stopped by the test")

    monkeypatch.setattr(rollouts, "run_rollouts", fake_rollouts)
    monkeypatch.setattr(graph_suite, "run_graph_suite", fake_graph)
    assert exit_code(["rollouts", "--n", "1", "--seed", "7", "--json"]) == 0  # not refused: others use them
    assert exit_code(["rollouts", "--n", "1", "--json"]) == 0
    assert exit_code(["eval", "graph", "--seed", "2", "--seeds", "0", "5", "--json"]) == 2
    assert exit_code(["eval", "graph", "--json"]) == 2
    assert calls == [7, 0, ([0, 5], 2), ([0, 1], 0)]
    for verb in (["rollouts", "--n", "1"], ["eval", "graph"]):
        for bad in ("-1", "1.5", "x", str(rollouts.MAX_CASE_SET_SEED + 1)):
            assert exit_code([*verb, "--seed", bad, "--json"]) == 2
    assert exit_code(["eval", "graph", "--seed", "1", "--seeds", "1000", "--json"]) == 2  # another set's scene
    assert len(calls) == 4  # nothing refused reached the suite
