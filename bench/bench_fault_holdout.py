"""Fault demonstrations with fresh seeds, for Table III cases: a hold-out for the tracker's fault handling.

`artisg eval tracking` renders each case's fault demonstration from a fixed seed, and the tracker's
thresholds were set looking at those renders. This renders the same cases again with all three faults
(sphere hidden 1 s mid-grasp, 10 % of frames dropped, a 2 cm SLAM jump) from other seeds (another walk,
another hand), scores them as the eval does (artisg.eval.tracking_suite.score_case) and prints the
per-case figures and their means beside the eval's own fault renders of the same cases, when a JSON of
`artisg eval tracking --json` is given. About 2 min a demonstration on one core.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

RERUN = ("python bench/bench_fault_holdout.py --cases 20,21,22,23,24,25,28,32,35,39 --work-dir logs/fault-holdout "
         "--workers 2 [--eval-json logs/eval_tracking.json]")
KEYS = ("t_err_cm", "theta_err_deg", "d_err_cm")


def _job(args):
    from artisg.eval.tracking_suite import DEMO_SEED_BASE, FAULT_SET, render_case, score_case

    case, work_dir, seed_offset = args
    demo_dir, truth = render_case(case, FAULT_SET, work_dir, seed_base=DEMO_SEED_BASE + seed_offset)
    return case, score_case(demo_dir, truth, ["artisg"], seed=case.index)["artisg"]


def _means(rows: list[dict]) -> str:
    parts = []
    for k in KEYS:
        v = [r[k] for r in rows if r.get(k) is not None and np.isfinite(r[k])]
        parts.append(f"{k} {np.mean(v):.2f}" if v else f"{k} -")
    return ", ".join(parts) + f", type {np.mean([r['type_ok'] for r in rows]):.0%}"


def main(argv=None) -> int:
    from artisg.eval.tracking_suite import tracking_cases

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", required=True, help="comma-separated Table III case indices (0-19 prismatic, 20-39 "
                                                   "revolute for --n 20)")
    ap.add_argument("--n", type=int, default=20, help="the eval's --n (which case set the indices refer to)")
    ap.add_argument("--work-dir", required=True, type=Path, help="where the renders are kept (reused if present), "
                                                                 "in dynamic_faults/ as the eval keeps them")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed-offset", type=int, default=99, help="added to the eval's seed base (0 is the eval's own)")
    ap.add_argument("--eval-json", type=Path, help="an `artisg eval tracking --json` output to compare with")
    args = ap.parse_args(argv)
    picks = {int(x) for x in args.cases.split(",")}
    cases = [c for c in tracking_cases(args.n) if c.index in picks]
    args.work_dir.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(args.workers) as ex:
        rows = list(ex.map(_job, [(c, args.work_dir, args.seed_offset) for c in cases]))
    for c, m in rows:
        d = "" if m.get("d_err_cm") is None else f" d {m['d_err_cm']:.2f} cm"
        print(f"{c.index:3d} {c.object_kind:13s} T {m['t_err_cm']:.2f} cm theta {m['theta_err_deg']:.2f} deg{d}"
              f" type {'ok' if m['type_ok'] else 'WRONG'}{'' if m['error'] is None else ' ' + m['error']}")
    print(f"hold-out faults, {len(rows)} demonstrations: {_means([m for _, m in rows])}")
    if args.eval_json:
        doc = json.loads(args.eval_json.read_text())
        for cond in ("dynamic_faults", "dynamic"):
            same = [x["scores"]["artisg"] for x in doc["cases"] if x["condition"] == cond and x["index"] in picks]
            print(f"the eval's {cond} renders of the same cases: {_means(same)}")
    print(f"rerun: {RERUN}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
