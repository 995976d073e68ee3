"""`open` end to end on a small simulated case, the rollout case set and its statistics, CLI errors."""

from __future__ import annotations

import pytest

from artisg.cli.main import main
from cli_run import exit_code  # tests/ is on sys.path under pytest
from artisg.eval.rollouts import DECEPTIVE, rollout_cases, wilson_interval

SUCCESS_FRACTION_MIN = 0.8
FORCE_MAX_N = 30.0  # the executor's hand-force reflex


@pytest.fixture(scope="module")
def drawer_memory():
    from artisg.sim.memory_builder import build_memory
    from artisg.sim.scene import build_object_scene

    scene = build_object_scene("drawer", 1)
    handle = sorted(e.id for e in scene.truth.elements if e.joint)[0]
    built = build_memory(scene, seed=1, n_frames=30, elements=[handle], demo_fps=10, open_duration_s=1.5,
                         progress=False)
    return scene, built.graph, handle


def test_memory_opens_the_demonstrated_drawer(drawer_memory):
    from artisg.eval.open_eval import run_open

    scene, graph, handle = drawer_memory
    truth = {e.id: e for e in scene.truth.elements}[handle]
    result = run_open(scene, graph, "drawer", method="memory", seed=0, intended_element=truth)
    assert result.success, result.reason
    assert result.opening_fraction >= SUCCESS_FRACTION_MIN
    assert result.peak_force_n < FORCE_MAX_N
    doc = result.as_dict()
    for key in ("success", "target", "method", "opening", "opening_fraction", "peak_force_n", "reason", "timings_s"):
        assert key in doc
    assert doc["timings_s"]["plan"] > 0 and doc["timings_s"]["execute_sim"] > 0


def test_an_unknown_target_is_reported_not_guessed(drawer_memory):
    from artisg.eval.open_eval import run_open

    scene, graph, _ = drawer_memory
    result = run_open(scene, graph, "the toaster", method="memory")
    assert not result.success and result.reason.startswith("planning: TargetNotFound")
    assert result.opening != result.opening  # NaN: nothing moved


def test_rollout_cases_start_with_the_deceptive_ones_and_are_seeded():
    cases = rollout_cases(4, seed=3)
    assert cases == rollout_cases(4, seed=3)
    assert [c.group for c in cases[:3]] == ["microwave", "flip_box", "cabinet_knob"]
    assert all(c.deceptive == DECEPTIVE[c.group] for c in cases[:3])
    assert cases[0].element_label == "edge" and cases[2].element_label == "knob"


def test_wilson_interval_brackets_the_rate():
    lo, hi = wilson_interval(95, 100)
    assert lo < 0.95 < hi and 0.88 < lo < 0.90 and 0.97 < hi < 0.99
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and 0.69 < lo < 0.73


@pytest.mark.parametrize("argv, message", [
    (["open", " "], "the target is empty"),
    (["open", "microwave", "--seed", "-1"], "argument --seed: must be an integer in 0..4294967295, got '-1'"),
    (["rollouts", "--n", "0"], "argument --n: must be an integer in 1..100000"),
    (["rollouts", "--methods", "memory,magic"], "unknown magic"),
])
def test_bad_arguments_exit_2(argv, message, capsys):
    assert exit_code(argv) == 2
    assert message in capsys.readouterr().err


def test_an_unknown_method_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["open", "microwave", "--method", "magic"])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_a_graph_of_another_scene_is_refused(drawer_memory, tmp_path, capsys):
    from artisg.memory import save_graph

    _, graph, _ = drawer_memory
    path = save_graph(graph, tmp_path / "drawer.npz")
    assert main(["open", "drawer", "--scene", "kitchen", "--graph", str(path)]) == 2
    assert "not of --scene 'kitchen'" in capsys.readouterr().err
