"""Fault demonstrations with fresh seeds, for Table III cases: a hold-out for the tracker's fault handling.

`artisg eval tracking` renders each case's fault demonstration from a fixed seed, and the tracker's
thresholds were set looking at those renders. This renders the same cases again with all three faults
(sphere hidden 1 s mid-grasp, 10 % of frames dropped, a 2 cm SLAM jump) from other seeds (another walk,
another hand), scores them as the eval does (artisg.eval.tracking_suite.score_case) and prints the
per-case figures and their means beside the eval's own fault renders of the same cases, when a JSON of
`artisg eval tracking --json` is given. About 2 min a demonstration on one core.

With --paired, each case is rendered --draws times in the dynamic view twice from one seed, without and with
the faults: the same walk, hand and sensor noise, the faults on top (render_case's `draw`). The ratio
"faults / clean" of the means, which the issue bounds by 2, is then measured on pairs, and printed with a
95 % bootstrap interval over the pairs (seeded), overall and per object kind. The eval's own fault row is
unpaired (another person's walk for each condition), so its ratio also carries the draws' spread.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

RERUN = ("python bench/bench_fault_holdout.py --cases 20,21,22,23,24,25,28,32,35,39 --work-dir logs/fault-holdout "
         "--workers 2 [--eval-json logs/eval_tracking.json]")
BOOTSTRAP_RESAMPLES = 4000
KEYS = ("t_err_cm", "theta_err_deg", "d_err_cm")


def _job(args):
    from artisg.eval.tracking_suite import DEMO_SEED_BASE, FAULT_SET, render_case, score_case

    case, work_dir, seed_offset = args
    demo_dir, truth = render_case(case, FAULT_SET, work_dir, seed_base=DEMO_SEED_BASE + seed_offset)
    return case, score_case(demo_dir, truth, ["artisg"], seed=case.index)["artisg"]


def _has(m: dict, k: str) -> bool:
    """Whether scores `m` have a finite value for metric `k` (d_err is None or NaN for prismatic joints)."""
    return m.get(k) is not None and bool(np.isfinite(m[k]))


def _paired_job(args):
    from artisg.eval.tracking_suite import FAULT_SET, render_case, score_case

    case, work_dir, seed_base, draw = args
    out = []
    for condition in ("dynamic", FAULT_SET):
        demo_dir, truth = render_case(case, condition, work_dir / f"draw{draw}", seed_base=seed_base, draw=draw)
        out.append(score_case(demo_dir, truth, ["artisg"], seed=case.index)["artisg"])
    return case, draw, out[0], out[1]


def _ratio_line(label: str, pairs: list[tuple[dict, dict]], rng: np.random.Generator) -> str:
    """Means clean -> faults of each metric over `pairs`, their ratio and its 95 % bootstrap interval."""
    parts = []
    for k in KEYS:
        both = [(c[k], f[k]) for c, f in pairs if _has(c, k) and _has(f, k)]
        if not both:
            continue
        c, f = np.array(both).T
        idx = rng.integers(0, len(c), (BOOTSTRAP_RESAMPLES, len(c)))
        lo, hi = np.percentile(f[idx].mean(axis=1) / c[idx].mean(axis=1), [2.5, 97.5])
        parts.append(f"{k} {c.mean():.2f} -> {f.mean():.2f} ({f.mean() / c.mean():.2f}x, 95 % {lo:.2f}-{hi:.2f})")
    ok = sum(c["type_ok"] for c, _ in pairs), sum(f["type_ok"] for _, f in pairs)
    return f"{label}, {len(pairs)} pairs: " + "; ".join(parts) + f"; type right {ok[0]} -> {ok[1]} of {len(pairs)}"


def _paired(cases, args, argv: list[str]) -> int:
    from artisg.eval.tracking_suite import DEMO_SEED_BASE

    jobs = [(c, args.work_dir, DEMO_SEED_BASE + args.seed_offset, k) for c in cases for k in range(args.draws)]
    with ProcessPoolExecutor(args.workers) as ex:
        rows = list(ex.map(_paired_job, jobs))
    for c, draw, clean, faults in rows:
        cells = [f"{k.split('_')[0]} {clean[k]:.2f} -> {faults[k]:.2f}" for k in KEYS
                 if _has(clean, k) and _has(faults, k)]
        err = " ".join(e for e in (clean["error"], faults["error"]) if e)
        print(f"{c.index:3d} draw {draw} {c.object_kind:13s} " + ", ".join(cells) + (f" {err}" if err else ""))
    rng = np.random.default_rng(0)
    print(_ratio_line("all", [(cl, fa) for _, _, cl, fa in rows], rng))
    for kind in sorted({c.object_kind for c, *_ in rows}):
        print("  " + _ratio_line(kind, [(cl, fa) for c, _, cl, fa in rows if c.object_kind == kind], rng))
    print("rerun: python bench/bench_fault_holdout.py " + " ".join(argv))
    return 0


def _case_indices(text: str) -> set[int]:
    """'20,21,25-28' -> {20, 21, 25, 26, 27, 28}."""
    out: set[int] = set()
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.update(range(int(lo), int(hi or lo) + 1))
    return out


def _means(rows: list[dict]) -> str:
    parts = []
    for k in KEYS:
        v = [r[k] for r in rows if _has(r, k)]
        parts.append(f"{k} {np.mean(v):.2f}" if v else f"{k} -")
    return ", ".join(parts) + f", type {np.mean([r['type_ok'] for r in rows]):.0%}"


def main(argv=None) -> int:
    from artisg.eval.tracking_suite import tracking_cases

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", required=True, help="comma-separated Table III case indices or ranges (0-19 prismatic, "
                                                   "20-39 revolute for --n 20)")
    ap.add_argument("--n", type=int, default=20, help="the eval's --n (which case set the indices refer to)")
    ap.add_argument("--work-dir", required=True, type=Path, help="where the renders are kept (reused if present), "
                                                                 "in dynamic_faults/ as the eval keeps them")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed-offset", type=int, default=99, help="added to the eval's seed base (0 is the eval's own)")
    ap.add_argument("--eval-json", type=Path, help="an `artisg eval tracking --json` output to compare with")
    ap.add_argument("--paired", action="store_true", help="render each case with and without the faults from one "
                                                          "seed and print the paired ratios (above)")
    ap.add_argument("--draws", type=int, default=1, help="with --paired: seeds per case")
    args = ap.parse_args(argv)
    picks = _case_indices(args.cases)
    cases = [c for c in tracking_cases(args.n) if c.index in picks]
    args.work_dir.mkdir(parents=True, exist_ok=True)
    if args.paired:
        return _paired(cases, args, sys.argv[1:] if argv is None else list(argv))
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
