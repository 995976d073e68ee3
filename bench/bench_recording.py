"""Recording cost: a scan, a graph build, a tracking, an execution and an open with and without recording; sizes.

Run:  python bench/bench_recording.py [--frames 40] [--demo-frames 60] [--out DIR] [--open-graph MEMORY.npz]

Prints, per case, the work alone, the recorder alone (same process, rerun already imported),
their ratio (the issue's target: <= 1.3x), the .rrd size, and the command that opens it. The
one-off `import rerun` is measured in a fresh interpreter and reported apart. Figures depend on
the machine's load: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _mb(path: Path) -> float:
    return path.stat().st_size / 1e6


def _line(name: str, work_s: float, rec_s: float, rrd: Path, unit: str, n: int) -> None:
    print(f"{name:10s} work {work_s:7.2f} s   recording {rec_s:6.2f} s   ratio {(work_s + rec_s) / work_s:5.2f}x   "
          f"{_mb(rrd):6.2f} MB ({_mb(rrd) * 1e3 / n:6.1f} kB/{unit})   rerun {rrd}")


def bench_scan(out: Path, frames: int) -> None:
    from artisg.recording import Recorder
    from artisg.recording.scan import record_scan
    from artisg.scan import load_scan
    from artisg.sim.scanner import scan_scene
    from artisg.sim.scene import build_object_scene

    scene = build_object_scene("drawer", 0)
    t = time.perf_counter()
    scan_scene(scene, out / "scan", n_frames=frames, rng=np.random.default_rng(0), progress=False)
    work = time.perf_counter() - t
    rrd = out / "scan.rrd"
    t = time.perf_counter()
    with Recorder.to_file(rrd, "scan") as rec:
        record_scan(rec, load_scan(out / "scan"))
    _line("scan", work, time.perf_counter() - t, rrd, "frame", frames)


def bench_build(out: Path) -> None:
    """`artisg build` on the scan of bench_scan: the graph build alone vs the scan poses + cloud + graph recording."""
    from artisg.graph.builder import build_graph
    from artisg.graph.segmenter import LabelReadingSegmenter
    from artisg.recording import Recorder
    from artisg.recording.graph import record_graph
    from artisg.recording.scan import record_scan
    from artisg.scan import load_scan

    scan = load_scan(out / "scan")
    t = time.perf_counter()
    graph = build_graph(scan, segmenter=LabelReadingSegmenter(), k=5, rng=np.random.default_rng(0), progress=False)
    work = time.perf_counter() - t
    rrd = out / "build.rrd"
    t = time.perf_counter()
    with Recorder.to_file(rrd, "build") as rec:
        record_scan(rec, scan, images=False, cloud=False)
        record_graph(rec, graph, scan=scan)
    _line("build", work, time.perf_counter() - t, rrd, "frame", len(scan))


def bench_tracking(out: Path, frames: int) -> None:
    from test_tracking import _render_demo

    from artisg.demo import load_demo
    from artisg.recording import Recorder
    from artisg.recording.tracking import record_tracking
    from artisg.tracking import track_demo

    root, _ = _render_demo(out / "demo", frames, seed=7, hide=slice(frames // 2, frames // 2 + 5))
    demo = load_demo(root)
    t = time.perf_counter()
    result = track_demo(demo)
    work = time.perf_counter() - t
    rrd = out / "track.rrd"
    t = time.perf_counter()
    with Recorder.to_file(rrd, "track") as rec:
        record_tracking(rec, demo, result)
    _line("track", work, time.perf_counter() - t, rrd, "frame", frames)


def bench_execution(out: Path) -> None:
    from executor_scenarios import drawer_scenario

    from artisg.recording import Recorder
    from artisg.recording.execution import record_execution
    from artisg.sim.franka_world import FrankaSimWorld
    from executor.control import JointImpedanceController
    from executor.execute import execute
    from robots.panda import load_pinocchio

    sc = drawer_scenario()
    controller = JointImpedanceController()
    pin_model = load_pinocchio()
    world = FrankaSimWorld(sc.scene, sc.trajectory.T_world_base, q_start=sc.trajectory.q[0])
    t = time.perf_counter()
    report = execute(sc.trajectory, world, controller=controller)
    work = time.perf_counter() - t
    rrd = out / "execution.rrd"
    t = time.perf_counter()
    with Recorder.to_file(rrd, "open") as rec:
        record_execution(rec, sc.trajectory, report, pin_model=pin_model)
    print(f"(execution: {report.sim_time_s:.1f} s simulated, {len(report.t_s)} periods, completed {report.completed})")
    _line("execution", work, time.perf_counter() - t, rrd, "sim s", max(1, round(report.sim_time_s)))


def bench_open(out: Path, graph_path: Path, target: str = "microwave") -> None:
    """The default `artisg open "microwave"` (kitchen, seed 0, method memory) on a given memory file: plan and
    execute as artisg.eval.open_eval.run_open does, then record_open with the graph."""
    from artisg.eval.open_eval import SUCCESS_FRACTION, match_element
    from artisg.memory import load_graph
    from artisg.recording import Recorder
    from artisg.recording.execution import record_open
    from artisg.sim.franka_world import FrankaSimWorld
    from artisg.sim.scene import build_scene
    from executor.execute import execute
    from executor.planner import plan_open

    scene = build_scene("kitchen", seed=0)
    graph = load_graph(graph_path)
    t = time.perf_counter()
    plan = plan_open(graph, target, method="memory", seed=0)
    element = graph.elements[plan.element_id]
    _, joint = match_element(scene, element.centroid)
    world = FrankaSimWorld(scene, plan.T_world_base, q_start=plan.trajectory.q[0])
    closed = world.joint_position(joint.name)
    report = execute(plan.trajectory, world)
    opening = max(0.0, world.joint_position(joint.name) - closed)
    work = time.perf_counter() - t
    target_opening = element.articulation.range if element.articulation is not None else float("nan")
    result = {"success": bool(report.completed and opening >= SUCCESS_FRACTION * target_opening), "target": target,
              "method": "memory", "element_id": plan.element_id, "joint": joint.name, "opening": opening,
              "opening_target": target_opening, "peak_force_n": report.peak_force_n}
    rrd = out / "open.rrd"
    t = time.perf_counter()
    with Recorder.to_file(rrd, "open") as rec:
        record_open(rec, plan, report, result, graph=graph)
    print(f"(open {target!r}: {report.sim_time_s:.1f} s simulated, success {result['success']}, "
          f"{len(graph.objects)} objects, {len(graph.elements)} elements; work = planning + execution)")
    _line("open", work, time.perf_counter() - t, rrd, "sim s", max(1, round(report.sim_time_s)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="scan frames, 640x480 (default 40)")
    parser.add_argument("--demo-frames", type=int, default=60, help="demonstration frames (default 60)")
    parser.add_argument("--out", type=Path, default=None, help="folder for the scan and the recordings")
    parser.add_argument("--open-graph", type=Path, default=None,
                        help="a kitchen seed-0 memory file with the microwave demonstrated (what `artisg open "
                             "microwave` caches in ~/.cache/artisg/memory/kitchen-s0-microwave_0.npz): also "
                             "measure the default open")
    parser.add_argument("--only", choices=("scan", "build", "track", "execution", "open"), default=None, help="one case")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="artisg-bench-recording-"))
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import rerun"], check=True)
    print(f"import rerun (fresh interpreter, once per command): {time.perf_counter() - t:.2f} s")
    import rerun  # noqa: F401  (the per-case figures below exclude the import)

    if args.only in (None, "scan"):
        bench_scan(out, args.frames)
    if args.only in (None, "build"):
        bench_build(out)
    if args.only in (None, "track"):
        bench_tracking(out, args.demo_frames)
    if args.only in (None, "execution"):
        bench_execution(out)
    if args.open_graph is not None and args.only in (None, "open"):
        bench_open(out, args.open_graph)
    print(f"open one: rerun {out / 'execution.rrd'}   (or: artisg review <run folder> for a command's run)")


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    main()
