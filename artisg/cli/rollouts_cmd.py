"""``artisg rollouts``: randomised open-the-element cases, each method on the same memory; success rates."""

from __future__ import annotations

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options
from artisg.errors import InputError

METHODS = ("memory", "static", "pull")
# Case sets of `rollouts --seed` (artisg.eval.rollouts.MAX_CASE_SET_SEED, set S draws scene seeds 1000 S..1000 S+999;
# not imported: the eval modules load numpy; a test keeps them equal).
ROLLOUT_CASE_SETS_MAX = 2**32 // 1000 - 1


def add_parser(verbs) -> None:
    p = verbs.add_parser("rollouts", help="success rates of memory vs static inference vs pull on randomised scenes",
                         description="Build N seeded single-object cases (the paper's deceptive ones included), "
                                     "demonstrate each once, and let every method open it on the simulated Franka.")
    p.add_argument("--n", type=arguments.int_in(1, arguments.CASES_MAX), default=100, help="number of cases (default 100)")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated: memory,static,pull (default all)")
    p.add_argument("--seed", type=arguments.int_in(0, ROLLOUT_CASE_SETS_MAX), default=0, metavar="S",
                   help="case set: S draws its scenes, and with them its demonstrations, from scene seeds 1000*S "
                        "to 1000*S+999 (default 0, the development set; scene seeds 7000 and up, S >= 7, are "
                        "reserved for evaluation by others)")
    p.add_argument("--workers", type=arguments.workers, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON document and no progress")
    add_record_options(p)
    p.set_defaults(run=_rollouts)


def _rollouts(args) -> int:
    from artisg.cli.main import print_json

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise InputError(f"--methods: unknown {', '.join(bad) or '(none given)'}; choose from {', '.join(METHODS)}")
    from artisg.cli.run_record import finish_run, open_run
    from artisg.eval.rollouts import rollouts_table, run_rollouts
    from artisg.recording.rollouts import record_rollouts

    run, rec = open_run(args, "rollouts")
    report = run_rollouts(args.n, methods=methods, seed=args.seed, workers=args.workers, progress=not args.json)
    record_rollouts(rec, report)
    rates = ", ".join(f"{m} {v['successes']}/{v['n']}" for m, v in report["methods"].items())
    finish_run(run, report, summary=f"rollouts n={args.n}: {rates}")
    if args.json:
        print_json(report)
    else:
        print(rollouts_table(report))
    return 0
