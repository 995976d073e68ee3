"""Benchmark the executor's planning latency per stage, from a loaded graph to a validated 1 kHz trajectory.

Stages: retrieve (query), retarget (tip path), place (base search + coarse IK), ik (mink along the
path), check (Pinocchio), timing (ruckig + toppra + assembly), validate (every limit). The first
plan in a process also pays the imports and the model builds (MuJoCo planning model, Pinocchio,
MiniLM): printed apart as "cold". Graph: the synthetic kitchen of the planning tests, or saved memories
(--graph, several allowed): with a collision world, the planner plans against it (the field's one-time
distance transform is printed apart, as "world"); without --targets every demonstrated element of each memory
is planned (by element id). The last lines give p50 / p90 of the total over every plan.

Rerun: python bench/bench_planning.py [--encoder hashing|minilm] [--repeats 3] [--graph MEMORY ... [--targets "microwave,..."]]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

t_import = time.perf_counter()
import artisg  # noqa: F401,E402  (MUJOCO_GL)
from executor.errors import PlanningError  # noqa: E402
from executor.planner import plan_open  # noqa: E402

STAGES = ("retrieve", "retarget", "place", "ik", "check", "timing", "validate", "total")
DEFAULT_TARGETS = ("microwave", "open the fridge", "the left cabinet door", "the right cabinet door", "open the drawer")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoder", default="hashing", choices=("hashing", "minilm"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", default="memory,static,pull")
    ap.add_argument("--graph", type=Path, nargs="+", help="saved graph memories (artisg.memory.load_graph) instead of "
                                                            "the synthetic kitchen")
    ap.add_argument("--targets", default=None, help=f"comma-separated (default: {','.join(DEFAULT_TARGETS)} on the "
                                                    "synthetic kitchen, every demonstrated element of a memory)")
    args = ap.parse_args()
    if args.graph:
        _memories(args)
        return
    if args.targets is None:
        args.targets = ",".join(DEFAULT_TARGETS)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_executor_plan_scenes import kitchen
    graph = kitchen(0)
    if args.encoder == "minilm":
        from artisg.features import embed_graph
        from executor.retrieve import cached_encoder
        embed_graph(graph, cached_encoder("minilm"))
    targets = [t.strip() for t in args.targets.split(",") if t.strip()]
    methods = [m.strip() for m in args.methods.split(",")]

    t0 = time.perf_counter()
    cold = plan_open(graph, targets[0], method=methods[0])
    print(f"cold first plan (imports + model builds + plan): {time.perf_counter() - t0:.2f} s "
          f"(import of the planner {t0 - t_import:.2f} s); stages "
          + " ".join(f"{k}={cold.timings_s[k] * 1e3:.0f}ms" for k in STAGES))
    print(f"{'target':24s} {'method':7s} " + " ".join(f"{s:>8s}" for s in STAGES) + "  cpu_ms   traj_s  ik_mm  "
          f"ik_deg   [wall ms per stage; cpu = process CPU time of the whole plan; medians of {args.repeats}]")
    totals = []
    for target in targets:
        for method in methods:
            runs, cpu = [], []
            try:
                for _ in range(args.repeats):
                    c0 = time.process_time()
                    runs.append(plan_open(graph, target, method=method))
                    cpu.append(time.process_time() - c0)
            except PlanningError as e:
                print(f"{target:24s} {method:7s} {type(e).__name__}: {e}")
                continue
            med = {k: float(np.median([r.timings_s[k] for r in runs])) for k in STAGES}
            med["cpu"] = float(np.median(cpu))
            totals.append(med)
            p = runs[0]
            print(f"{target:24s} {method:7s} " + " ".join(f"{med[k] * 1e3:8.1f}" for k in STAGES)
                  + f" {med['cpu'] * 1e3:8.1f}   {p.trajectory.duration_s:6.2f}  {p.check.max_pos_err_m * 1e3:5.2f}  "
                    f"{np.rad2deg(p.check.max_rot_err_rad):6.3f}")
    if totals:
        keys = (*STAGES, "cpu")
        print(f"{'median over cases':32s} " + " ".join(f"{np.median([t[k] for t in totals]) * 1e3:8.1f}" for k in keys))
        print(f"{'max over cases':32s} " + " ".join(f"{np.max([t[k] for t in totals]) * 1e3:8.1f}" for k in keys))
        print(f"load average while running: {' '.join(f'{x:.1f}' for x in __import__('os').getloadavg())} "
              f"on {__import__('os').cpu_count()} cores (wall times grow with it; cpu time much less)")


def _memories(args) -> None:
    """Plan every demonstrated element (or --targets) of each memory, repeats times; p50 / p90 of the totals."""
    from artisg.memory import load_graph
    from executor.planner import Planner

    planner = Planner()
    totals, scene_s = [], []
    for path in args.graph:
        graph = load_graph(path)
        world = graph.collision_world
        if world is not None:
            t0 = time.perf_counter()
            world.distance(np.zeros((1, 3)))
            scene_s.append(time.perf_counter() - t0)
            print(f"{path}: world {world.shape} voxels, distance field {scene_s[-1]:.2f} s (once per loaded memory)")
        else:
            print(f"{path}: no collision world (boxes only)")
        if args.targets:
            cases = [(t.strip(), None) for t in args.targets.split(",") if t.strip()]
        else:
            cases = [(graph.objects[e.parent_id].label, e.id) for e in graph.elements.values() if e.trajectory is not None]
        for target, element_id in cases:
            for method in [m.strip() for m in args.methods.split(",")]:
                for _ in range(args.repeats):
                    try:
                        p = planner.plan_open(graph, target, method=method, element_id=element_id)
                    except PlanningError as e:
                        print(f"  {target:24s} {method:7s} {type(e).__name__}: {str(e)[:120]}")
                        break
                    totals.append(p.timings_s["total"])
                    print(f"  {target:24s} {method:7s} total {p.timings_s['total'] * 1e3:7.1f} ms  "
                          + " ".join(f"{k}={p.timings_s[k] * 1e3:.0f}" for k in STAGES[:-1])
                          + f"  min clearance {min(p.clearance_m.values(), default=float('nan')) * 1e3:.0f} mm")
    if totals:
        q = np.percentile(totals, [50, 90])
        print(f"plans {len(totals)}: total p50 {q[0]:.3f} s, p90 {q[1]:.3f} s, max {max(totals):.3f} s"
              + (f"; distance field once per memory: median {np.median(scene_s):.2f} s" if scene_s else ""))
    print(f"load average while running: {' '.join(f'{x:.1f}' for x in __import__('os').getloadavg())} "
          f"on {__import__('os').cpu_count()} cores")
    print("rerun: python bench/bench_planning.py --graph " + " ".join(map(str, args.graph)))


if __name__ == "__main__":
    main()
