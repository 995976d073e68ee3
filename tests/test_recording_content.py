"""What each recorder logs, read back with Rerun's RrdReader: entities, timelines, rows; same input, same values."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import make_graph

from artisg.recording import CASE, FRAME, SIM_TIME, Recorder
from artisg.recording.execution import LINK_FRAMES, record_execution, record_open
from artisg.recording.graph import record_graph
from artisg.recording.readback import component_rows, read_recording, recording_values
from artisg.recording.rollouts import record_rollouts
from artisg.recording.scan import record_scan
from artisg.recording.tracking import record_tracking

N_SCAN = 6


def _record(path, fn, *args, **kwargs):
    with Recorder.to_file(path, "test") as rec:
        fn(rec, *args, **kwargs)
    return read_recording(path)


def _tiny_scan(folder):
    from artisg.scan import load_scan
    from artisg.sim.scanner import scan_scene
    from artisg.sim.scene import build_object_scene

    out = scan_scene(build_object_scene("drawer", 0), folder / "scan", n_frames=N_SCAN, rng=np.random.default_rng(0),
                     progress=False, width=160, height=120)
    return load_scan(out)


@pytest.fixture(scope="module")
def tiny_scan(tmp_path_factory):
    return _tiny_scan(tmp_path_factory.mktemp("scan"))


def test_scan_recording_holds_images_poses_and_the_fused_cloud(tiny_scan, tmp_path):
    c = _record(tmp_path / "scan.rrd", record_scan, tiny_scan)
    assert c["/world/scan/camera"].rows == {FRAME: N_SCAN}
    assert c["/world/scan/camera/image"].rows == {FRAME: N_SCAN}
    assert "EncodedImage:blob" in c["/world/scan/camera/image"].components
    assert "Pinhole:image_from_camera" in c["/world/scan/camera/image"].components
    assert c["/world/scan/camera/depth"].rows == {FRAME: N_SCAN}
    assert "DepthImage:buffer" in c["/world/scan/camera/depth"].components
    assert c["/world/scan/cloud"].static_rows == 1 and c["/scan/info"].static_rows == 1
    # the same seed gives the same scan and the same recording
    rescanned = _tiny_scan(tmp_path)
    assert recording_values(tmp_path / "scan.rrd") == recording_values(_again(tmp_path, record_scan, rescanned))


def _again(tmp_path, fn, *args, **kwargs):
    path = tmp_path / "again.rrd"
    _record(path, fn, *args, **kwargs)
    return path


def test_disabled_recorders_return_at_once(tiny_scan):
    from artisg.recording.demo import record_demo
    from artisg.recording.eval import record_graph_eval, record_tracking_eval
    from artisg.recording.refine import record_refinement

    rec = Recorder.disabled()
    record_scan(rec, tiny_scan)
    record_graph(rec, make_graph())
    record_rollouts(rec, {"cases": []})
    record_demo(rec, None)  # would fail on None if it did any work
    record_refinement(rec, None)
    record_graph_eval(rec, None)
    record_tracking_eval(rec, None)


def test_graph_recording_holds_nodes_edges_axes_and_trajectories(tmp_path):
    g = make_graph(seed=3)
    c = _record(tmp_path / "g.rrd", record_graph, g)
    for oid in g.objects:
        assert c[f"/world/graph/objects/{oid}"].static_rows == 1
    seen = ["/world/graph/elements/cabinet_0/handle_0", "/world/graph/elements/cabinet_0/handle_1"]
    for path in seen:
        assert {"Points3D:positions", "Boxes3D:centers"} <= c[path].components
    # the element discovered by interaction has no points: a box only
    assert c["/world/graph/elements/microwave_0/edge_0"].components == {"Boxes3D:centers", "Boxes3D:colors",
                                                                        "Boxes3D:half_sizes", "Boxes3D:radii"}
    for path in ("/world/graph/edges", "/world/graph/axes", "/world/graph/trajectories", "/world/graph/labels",
                 "/graph/summary"):
        assert c[path].static_rows == 1, path
    assert not any(e.rows for e in c.values())  # a graph is static
    # the same seed gives the same recording
    assert recording_values(tmp_path / "g.rrd") == recording_values(_again(tmp_path, record_graph, make_graph(seed=3)))
    assert recording_values(tmp_path / "g.rrd") != recording_values(_again(tmp_path, record_graph, make_graph(seed=4)))


def test_graph_recording_under_another_root_keeps_the_layout(tmp_path):
    c = _record(tmp_path / "g.rrd", record_graph, make_graph(), root="graph_built")
    assert c["/world/graph_built/elements/cabinet_0/handle_0"].static_rows >= 1
    assert c["/world/graph_built/axes"].static_rows == 1 and c["/graph_built/summary"].static_rows == 1
    assert not any(p.startswith(("/world/graph/", "/graph/")) for p in c)
    with pytest.raises(ValueError, match="one plain entity name"):
        _record(tmp_path / "bad.rrd", record_graph, make_graph(), root="graph/before")


def test_graph_recording_marks_top_k_frames(tiny_scan, tmp_path):
    g = make_graph()
    g.meta["selected_frames"] = {"cabinet_0": [0, 2], "microwave_0": [2, 5]}
    c = _record(tmp_path / "g.rrd", record_graph, g, scan=tiny_scan)
    assert c["/world/graph/topk/cabinet_0"].static_rows == 1
    assert c["/graph/topk"].rows == {FRAME: 3}  # frames 0, 2 and 5


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    from test_tracking import _render_demo

    from artisg.demo import load_demo
    from artisg.tracking import track_demo

    root, _ = _render_demo(tmp_path_factory.mktemp("demo") / "demo", 10, seed=7, hide=slice(4, 6))
    demo = load_demo(root)
    return demo, track_demo(demo)


def test_tracking_recording_holds_images_markers_tips_and_scalars(tracked, tmp_path):
    demo, result = tracked
    measured = int(np.isfinite(result.reprojection_rms_px).sum())
    assert 0 < measured < 10
    axis = {"type": "revolute", "axis": {"point": [0, 0, 0], "direction": [0, 0, 2]}, "range": 1.0}
    c = _record(tmp_path / "t.rrd", record_tracking, demo, result, articulation=axis, image_stride=2)
    assert c["/world/demo/camera"].rows == {FRAME: 10}
    assert c["/world/demo/camera/image"].rows == {FRAME: 5}
    assert c["/world/demo/tip/filtered"].rows == {FRAME: 10}
    assert c["/world/demo/tip/raw"].rows == {FRAME: measured}
    assert "LineStrips2D:strips" in c["/world/demo/camera/image/reprojected"].components
    assert c["/world/demo/camera/image/detected/corners"].rows == {FRAME: 5}
    assert c["/world/demo/camera/image/detected/outlines"].rows == {FRAME: 5}
    assert c["/tracking/reprojection_rms_px"].rows == {FRAME: measured}
    assert c["/tracking/quality"].rows == {FRAME: 10}
    assert c["/tracking/status"].rows[FRAME] >= 3  # measured -> predicted -> measured
    assert c["/world/demo/axis"].static_rows == 1
    assert c["/world/demo/path/filtered"].static_rows == 1


def test_demo_recording_holds_only_the_folder_and_is_reproducible(tracked, tmp_path):
    from artisg.recording.demo import record_demo

    demo, _ = tracked
    c = _record(tmp_path / "d.rrd", record_demo, demo, image_stride=3)
    assert c["/demo_slam/camera"].rows == {FRAME: 10} and c["/demo_slam/camera/image"].rows == {FRAME: 4}
    assert c["/demo/grasped"].rows == {FRAME: 10} and c["/demo_slam/camera_path"].static_rows == 1
    assert recording_values(tmp_path / "d.rrd") == recording_values(_again(tmp_path, record_demo, demo, image_stride=3))


CORNER_TOL_PX = 1e-3  # logged corners are the detected ones, only rescaled to the logged image


def test_tracker_keeps_the_detected_corners_of_each_frame(tracked):
    demo, result = tracked
    corners = result.detected_corners_px
    assert len(corners) == len(demo.frames)
    measured = np.isfinite(result.reprojection_rms_px)
    for k in range(len(demo.frames)):
        if measured[k]:  # the PnP used every matched marker's four corners
            assert corners[k].shape == (4 * result.n_markers[k], 2)
    assert all(len(corners[k]) == 0 for k in (4, 5))  # the sphere is hidden in frames 4 and 5
    w, h = demo.intrinsics.width, demo.intrinsics.height
    seen = np.concatenate(corners)
    assert np.all((seen >= 0) & (seen < [w, h]))


def test_tracking_recording_draws_the_detected_corners_on_the_images(tracked, tmp_path):
    demo, result = tracked
    path = tmp_path / "t.rrd"
    _record(path, record_tracking, demo, result, image_stride=2, downsample=2)
    drawn = component_rows(path, "/world/demo/camera/image/detected/corners", "Points2D:positions", FRAME)
    assert sorted(drawn) == list(range(0, 10, 2))
    for k, points in drawn.items():
        expected = (result.detected_corners_px[k] + 0.5) / 2 - 0.5  # half-size image pixels
        assert np.allclose(np.reshape(points, (-1, 2)), expected, atol=CORNER_TOL_PX), k
    assert drawn[4] == [] and len(drawn[0]) > 0  # hidden sphere: the frame's overlay is cleared
    outlines = component_rows(path, "/world/demo/camera/image/detected/outlines", "LineStrips2D:strips", FRAME)
    assert all(len(outlines[k]) == len(drawn[k]) // 4 for k in drawn)


def _execution(n: int = 500):
    from executor.joint_trajectory import JointTrajectory
    from robots.panda import Q_HOME

    s = np.linspace(0.0, 1.0, n)[:, None]
    q = Q_HOME + s * np.array([0.3, 0.2, 0.0, 0.2, 0.0, 0.1, 0.0])
    stage = (np.arange(n) >= n // 2).astype(int)
    T = np.eye(4)
    T[:3, 3] = [-0.5, 0.2, 0.0]
    traj = JointTrajectory(0.001, q, np.gradient(q, 0.001, axis=0), np.zeros_like(q), np.full(n, 0.08), stage,
                           ("approach", "pregrasp"), T)
    report = SimpleNamespace(t_s=10.0 + np.arange(n) * 0.001, q=q + 1e-3, qd=traj.qd, q_ref=q,
                             force_n=np.linspace(0, 5, n), gripper_width_m=np.full(n, 0.08), stage=stage,
                             stage_names=("approach", "pregrasp", "settle"), completed=True, reason=None, detail="",
                             joint_opening=np.linspace(0.0, 0.25, n))
    return traj, report


def test_execution_recording_holds_robot_paths_joints_and_stages(tmp_path):
    traj, report = _execution()
    c = _record(tmp_path / "e.rrd", record_execution, traj, report)
    for link in LINK_FRAMES:
        assert c[f"/world/robot/{link}"].rows == {SIM_TIME: 26}  # 50 Hz over 0.5 s, and the last period
        assert "Asset3D:blob" in c[f"/world/robot/{link}/mesh"].components
    assert c["/world/robot/tcp_planned"].static_rows == 1 and c["/world/robot/tcp_executed"].static_rows == 1
    for j in range(1, 8):
        assert c[f"/execution/q/j{j}/measured"].rows == {SIM_TIME: 100}  # 200 Hz
        assert c[f"/execution/q/j{j}/min"].rows == {SIM_TIME: 2}
        assert c[f"/execution/qd/j{j}/max"].rows == {SIM_TIME: 2}
    assert c["/execution/force_n/measured"].rows == {SIM_TIME: 500}  # full rate: no contact spike lost
    assert c["/execution/stage"].rows == {SIM_TIME: 2}
    assert c["/execution/outcome"].rows == {SIM_TIME: 1}
    assert c["/execution/opening/joint"].rows == {SIM_TIME: 100}  # 200 Hz, like the joints
    opening = component_rows(tmp_path / "e.rrd", "/execution/opening/joint", "Scalars:scalars", SIM_TIME)
    assert np.allclose([v[0] for v in opening.values()], report.joint_opening[::5])
    assert np.allclose(np.array(list(opening)) * 1e-9, (report.t_s - report.t_s[0])[::5])  # durations [ns]
    assert recording_values(tmp_path / "e.rrd") == recording_values(_again(tmp_path, record_execution, traj, report))
    del report.joint_opening  # a report without the evaluator's probe (a real robot): no opening series
    c = _record(tmp_path / "e2.rrd", record_execution, traj, report)
    assert "/execution/opening/joint" not in c and c["/execution/force_n/measured"].rows == {SIM_TIME: 500}


def test_opening_probe_forwards_the_robot_and_reads_the_joint_per_period():
    from artisg.eval.open_eval import OpeningProbe

    class World:  # a stand-in simulated robot: each command opens the joint by 0.01
        control_period_s = 0.001

        def __init__(self):
            self.position, self.commands = 0.5, []

        def send_command(self, command):
            self.commands.append(command)
            self.position += 0.01
            return f"state {len(self.commands)}"

        def joint_position(self, name):
            assert name == "drawer_0/slide"
            return self.position

    world = World()
    probe = OpeningProbe(world, "drawer_0/slide", closed=0.5)
    assert [probe.send_command(c) for c in "abc"] == ["state 1", "state 2", "state 3"]
    assert world.commands == ["a", "b", "c"] and probe.control_period_s == 0.001
    assert np.allclose(probe.series(3), [0.01, 0.02, 0.03]) and len(probe.series(2)) == 2
    with pytest.raises(ValueError, match="3 control periods"):
        probe.series(4)


def test_open_recording_adds_plan_graph_and_result(tmp_path):
    from executor.retarget import TipPath

    traj, report = _execution(200)
    line = np.tile(np.eye(4), (5, 1, 1))
    line[:, 0, 3] = np.linspace(0, 0.1, 5)
    plan = SimpleNamespace(target="microwave", method="memory", element_id="microwave_0/edge_0",
                           object_id="microwave_0", opening_fraction=1.0, T_world_base=traj.T_world_base,
                           tip_path=TipPath(line, line, line), trajectory=traj, retrieval=None,
                           timings_s={"total": 1.0})
    result = {"success": True, "opening": 1.2, "opening_target": 1.3, "reason": None}
    c = _record(tmp_path / "o.rrd", record_open, plan, report, result, graph=make_graph())
    for seg in ("pregrasp", "pull", "retreat"):
        assert c[f"/world/plan/tip_path/{seg}"].static_rows == 1
    assert c["/execution/result"].static_rows == 1 and c["/plan/summary"].static_rows == 1
    assert c["/execution/opening/reached"].rows == {SIM_TIME: 1}
    assert c["/world/graph/axes"].static_rows == 1
    # planning failed: the result only
    c = _record(tmp_path / "f.rrd", record_open, None, None, {"success": False, "reason": "planning: IKFailed"})
    assert c["/execution/result"].static_rows == 1 and "/world/robot" not in c


def test_rollouts_recording_has_success_per_case(tmp_path):
    cases = [{"case": {"index": i, "kind": "drawer", "element_id": f"e{i}", "target": "drawer"},
              "methods": {"memory": {"success": True, "opening_fraction": 0.9},
                          "pull": {"success": i == 0, "opening_fraction": None, "reason": "contact_force"}}}
             for i in range(3)]
    report = {"settings": {"n": 3}, "cases": cases,
              "methods": {"memory": {"n": 3, "successes": 3, "success_rate": 1.0, "ci95": [0.4, 1.0]},
                          "pull": {"n": 3, "successes": 1, "success_rate": 0.33, "ci95": [0.06, 0.8]}}}
    c = _record(tmp_path / "r.rrd", record_rollouts, report)
    for m in ("memory", "pull"):
        assert c[f"/rollouts/success/{m}"].rows == {CASE: 3}
        assert c[f"/rollouts/success_rate/{m}"].rows == {CASE: 3}
    assert c["/rollouts/opening_fraction/memory"].rows == {CASE: 3}
    assert "/rollouts/opening_fraction/pull" not in c
    assert c["/rollouts/case"].rows == {CASE: 3} and c["/rollouts/summary"].static_rows == 1


def test_build_command_records_the_graph_on_the_scan_frames(tiny_scan, tmp_path, monkeypatch, capsys):
    from artisg.cli.main import main
    from artisg.recording import list_runs

    monkeypatch.setenv("ARTISG_LOGS", str(tmp_path / "logs"))
    monkeypatch.delenv("ARTISG_NO_RECORD", raising=False)
    assert main(["build", str(tiny_scan.root), "--out", str(tmp_path / "g.npz"), "--encoder", "none", "--json"]) == 0
    [run] = list_runs()
    assert run.command == "build" and "objects" in run.read_result()["summary"]
    c = read_recording(run.recording_path)
    assert c["/world/scan/camera"].rows == {FRAME: N_SCAN}
    assert "/world/scan/camera/image" in c and "/world/scan/cloud" not in c  # images and cloud: the scan's run
    assert any(path.startswith("/world/graph/objects/") for path in c)
    assert c["/graph/summary"].static_rows == 1


OPENING_TOL = 1e-9  # the probe's last reading is the evaluator's final reading [m]


def test_open_records_the_joint_opening_over_sim_time(tmp_path):
    from artisg.eval.open_eval import run_open
    from artisg.sim.memory_builder import build_memory
    from artisg.sim.scene import build_object_scene

    scene = build_object_scene("drawer", 1)
    handle = sorted(e.id for e in scene.truth.elements if e.joint)[0]
    graph = build_memory(scene, seed=1, n_frames=30, elements=[handle], demo_fps=10, open_duration_s=1.5,
                         encoder="hashing", progress=False).graph
    truth = {e.id: e for e in scene.truth.elements}[handle]
    result = run_open(scene, graph, "drawer", method="memory", seed=0, intended_element=truth)
    report = result.report
    assert report.joint_opening.shape == report.t_s.shape
    assert abs(max(0.0, report.joint_opening[-1]) - result.opening) < OPENING_TOL
    assert report.joint_opening[0] < 0.1 * result.opening_target < result.opening  # it opened during the run
    c = _record(tmp_path / "o.rrd", record_open, result.plan, report, result.as_dict())
    assert c["/execution/opening/joint"].rows == {SIM_TIME: len(report.t_s[::5])}  # 200 Hz of the 1 kHz periods
    assert c["/execution/opening/reached"].rows == {SIM_TIME: 1}
