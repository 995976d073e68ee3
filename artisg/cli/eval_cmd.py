"""``artisg eval``: benchmarks against simulator ground truth (graph: the paper's Tables I/II; tracking: Table III)."""

from __future__ import annotations

import os

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options
from artisg.errors import InputError

# The paper's Table I/II figures (percent) for the row this build corresponds to.
PAPER_ROWS = {
    "real-world, w.o. human": {"R": 55.8, "P": 41.0, "F1": 47.2, "R@1": 60.7, "R@5": 70.2},
    "real-world, with human": {"R": 88.5, "P": 51.6, "F1": 65.2, "R@1": 79.8, "R@5": 89.3},
    "simulation": {"R": 78.6, "P": 70.4, "F1": 74.2, "R@1": 59.0, "R@5": 73.2},
}
# Case sets of `eval graph --seed` (artisg.eval.graph_suite.MAX_CASE_SET_SEED, set S runs scene seeds 1000 S + each
# of --seeds; not imported: the suite loads mujoco and numpy; a test keeps them equal).
GRAPH_CASE_SETS_MAX = 2**32 // 1000 - 1


def add_parser(verbs) -> None:
    ev = verbs.add_parser("eval", help="benchmarks against simulator ground truth")
    sub = ev.add_subparsers(dest="eval_verb", metavar="SUBCOMMAND")
    sub.required = True
    g = sub.add_parser("graph", help="scan, build and score seeded scenes (element P/R/F1, query R@1/R@5)")
    g.add_argument("--scenes", nargs="+", default=["kitchen", "pantry", "tabletop"], help="scene families")
    g.add_argument("--seeds", nargs="+", type=arguments.seed, default=[0, 1],
                   help="scene seeds (default 0 1); with --seed S > 0, offsets 0..999 in the case set's scene seeds")
    g.add_argument("--seed", type=arguments.int_in(0, GRAPH_CASE_SETS_MAX), default=0, metavar="S",
                   help="case set: S > 0 runs scene seeds 1000*S + each of --seeds, and with them other "
                        "demonstrations (default 0: --seeds as given, 0 1 the development set; scene seeds 7000 "
                        "and up, S >= 7, are reserved for evaluation by others)")
    g.add_argument("--variants", nargs="+", default=None,
                   help="artisg (label segmenter, top-k), no_topk (random frames), geometric (label-free segmenter), "
                        "human (artisg refined with one demonstration per articulated element; slow) "
                        "(default: artisg no_topk geometric)")
    g.add_argument("--frames", type=arguments.int_in(2, arguments.SCAN_FRAMES_MAX), default=120, help="frames per scan (default 120)")
    g.add_argument("--noise", default="default", help="sensor noise preset: default or none")
    g.add_argument("--k", type=arguments.int_in(1, arguments.TOP_K_MAX), default=5, help="top-k frames per object (default 5)")
    g.add_argument("--encoder", default="minilm", help="text encoder: minilm or hashing")
    g.add_argument("--demo-fps", type=arguments.float_in(1, arguments.DEMO_FPS_MAX, unit="Hz"), default=30.0,
                   help="human variant: demonstration camera rate [Hz] (default 30; 15 renders in half the time)")
    g.add_argument("--demo-open-s", type=arguments.float_in(*arguments.OPEN_DURATION_LIMITS_S, unit="s"), default=None,
                   help="human variant: opening duration of each demonstration [s] (default: seeded 2-4 s)")
    g.add_argument("--work-dir", default=None,
                   help="keep scans and demonstrations in this existing folder; demonstrations already there are "
                        "reused (default: a temporary folder)")
    g.add_argument("--json", action="store_true", help="print one JSON document")
    add_record_options(g)
    g.set_defaults(run=_graph)
    t = sub.add_parser("tracking", help="demonstrate, track and score seeded articulated elements (paper Table III)")
    t.add_argument("--n", type=arguments.int_in(1, arguments.CASES_MAX), default=20, help="demonstrations per joint type and view (default 20)")
    t.add_argument("--fault-n", type=arguments.int_in(0, arguments.CASES_MAX), default=10,
                   help="of those, per joint type, also demonstrated with all three faults (default 10; 0 = none)")
    t.add_argument("--views", nargs="+", default=["static", "dynamic"], help="static and/or dynamic")
    t.add_argument("--methods", nargs="+", default=["artisg", "surface_flow"], help="artisg and/or surface_flow")
    t.add_argument("--work-dir", metavar="DIR",
                   help="keep the rendered demonstrations here and reuse them on the next run (default: a temp dir)")
    t.add_argument("--workers", type=arguments.workers, default=1, help="parallel worker processes (default 1)")
    t.add_argument("--seed", type=arguments.int_in(0, arguments.TRACKING_CASE_SETS_MAX), default=0,
                   help="case set: S draws its scenes from scene seeds 200*S to 200*S+199 and other people's "
                        "demonstrations (default 0, the development set; scene seeds 7000 and up, S >= 35, "
                        "are reserved for evaluation by others)")
    t.add_argument("--json", action="store_true", help="print one JSON document")
    add_record_options(t)
    t.set_defaults(run=_tracking)
    from artisg.cli import eval_scene_cmd

    eval_scene_cmd.add_parser(sub)  # `eval scene`: sequential tasks in whole scenes


def _check_choices(option: str, noun: str, given, allowed) -> None:
    """Refuse values of `option` outside `allowed`, naming them and the allowed ones."""
    bad = [g for g in given if g not in allowed]
    if bad or not given:
        named = f"{noun} {', '.join(map(repr, bad))}" if bad else f"{noun}: none given"
        raise InputError(f"{option}: unknown {named}; choose from {', '.join(allowed)}")


def _graph(args) -> int:
    from artisg.cli.main import print_json
    from artisg.cli.scene_cmd import check_scene_name
    from artisg.eval.graph_suite import DEFAULT_VARIANTS, VARIANTS, case_set_seeds, run_graph_suite
    from artisg.features.text_encoder import ENCODERS
    from artisg.sim.sensor_noise import NOISE_PRESETS

    # Every argument is checked here: the suite scans for minutes before it would reach a bad one.
    for scene in args.scenes:
        check_scene_name(scene, option="--scenes")
    variants = args.variants or list(DEFAULT_VARIANTS)
    _check_choices("--variants", "variant", variants, list(VARIANTS))
    _check_choices("--noise", "noise preset", [args.noise], NOISE_PRESETS)
    _check_choices("--encoder", "encoder", [args.encoder], list(ENCODERS))
    if args.work_dir is not None and not os.path.isdir(args.work_dir):
        raise InputError(f"--work-dir {args.work_dir} is not an existing folder")
    try:
        case_set_seeds(args.seeds, args.seed)
    except InputError as exc:
        raise InputError(f"--seeds: {exc}") from None
    from artisg.cli.run_record import finish_run, open_run
    from artisg.recording.eval import record_graph_eval

    run, recorder = open_run(args, "eval-graph")
    report = run_graph_suite(args.scenes, args.seeds, variants=variants, n_frames=args.frames, noise=args.noise,
                             k=args.k, encoder=args.encoder, demo_fps=args.demo_fps, demo_open_s=args.demo_open_s,
                             work_dir=args.work_dir, case_set=args.seed, progress=not args.json)
    record_graph_eval(recorder, report)
    e, q = report["elements"], report["queries"]
    finish_run(run, report, summary=f"{len(report['cases'])} scene(s), {report['variant']}: elements R "
                                    f"{100 * e['recall']:.1f} P {100 * e['precision']:.1f} %, "
                                    f"R@1 {100 * q['r_at_1']:.1f} %")
    if args.json:
        print_json(report)
    else:
        print(graph_table(report))
    return 0


def _tracking(args) -> int:
    from artisg.cli.main import print_json
    from artisg.eval.tracking_suite import METHODS, VIEWS, run_tracking_suite, tracking_table

    _check_choices("--views", "view", args.views, VIEWS)
    _check_choices("--methods", "method", args.methods, METHODS)
    if not 0 <= args.fault_n <= args.n:
        raise InputError(f"--fault-n must be in 0..--n ({args.n}), got {args.fault_n}")
    from artisg.cli.run_record import finish_run, open_run
    from artisg.recording.eval import record_tracking_eval

    run, recorder = open_run(args, "eval-tracking")
    report = run_tracking_suite(args.n, n_fault_per_type=args.fault_n, methods=args.methods, views=args.views,
                                work_dir=args.work_dir, workers=args.workers, seed=args.seed,
                                progress=not args.json)
    record_tracking_eval(recorder, report)
    finish_run(run, report, summary=f"{len(report['cases'])} case(s), methods {', '.join(report['methods'])}")
    if args.json:
        print_json(report)
    else:
        print(tracking_table(report))
    return 0


def graph_table(report: dict) -> str:
    """The report as a text table beside the paper's rows (percent)."""
    s = report["settings"]
    lines = [f"scenes {' '.join(s['scenes'])}, seeds {' '.join(map(str, s['seeds']))}, {s['n_frames']} frames, "
             f"noise {s['noise']}, k {s['k']}, encoder {s['encoder']}, element voxel {s['element_voxel_m'] * 100:.0f} cm",
             f"{'method':28s} {'R':>6s} {'P':>6s} {'F1':>6s} {'R@1':>6s} {'R@5':>6s}   visible-only R / P / F1"]
    for name, v in report["variants"].items():
        e, ev, q = v["elements"], v["elements_visible"], v["queries"]
        lines.append(f"{name:28s} {100 * e['recall']:6.1f} {100 * e['precision']:6.1f} {100 * e['f1']:6.1f} "
                     f"{100 * q['r_at_1']:6.1f} {100 * q['r_at_5']:6.1f}   "
                     f"{100 * ev['recall']:.1f} / {100 * ev['precision']:.1f} / {100 * ev['f1']:.1f}")
    for name, row in PAPER_ROWS.items():
        lines.append(f"{'paper ' + name:28s} {row['R']:6.1f} {row['P']:6.1f} {row['F1']:6.1f} {row['R@1']:6.1f} {row['R@5']:6.1f}")
    return "\n".join(lines)
