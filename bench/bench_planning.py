"""Benchmark the executor's planning latency per stage, from a loaded graph to a validated 1 kHz trajectory.

Stages: retrieve (query), retarget (tip path), place (base search + coarse IK), ik (mink along the
path), check (Pinocchio), timing (ruckig + toppra + assembly), validate (every limit). The first
plan in a process also pays the imports and the model builds (MuJoCo planning model, Pinocchio,
MiniLM): printed apart as "cold". Graph: the synthetic kitchen of the planning tests (or --graph).

Rerun: python bench/bench_planning.py [--encoder hashing|minilm] [--repeats 3] [--graph GRAPH --targets "microwave,..."]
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
    ap.add_argument("--graph", type=Path, help="a saved graph memory (artisg.memory.load_graph) instead of the synthetic kitchen")
    ap.add_argument("--targets", default=",".join(DEFAULT_TARGETS))
    args = ap.parse_args()
    if args.graph is not None:
        from artisg.memory import load_graph
        graph = load_graph(args.graph)
    else:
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


if __name__ == "__main__":
    main()
