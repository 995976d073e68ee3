"""``artisg eval``: benchmarks against simulator ground truth (graph: the paper's Tables I/II)."""

from __future__ import annotations

from artisg.errors import InputError

# The paper's Table I/II figures (percent) for the row this build corresponds to.
PAPER_ROWS = {
    "real-world, w.o. human": {"R": 55.8, "P": 41.0, "F1": 47.2, "R@1": 60.7, "R@5": 70.2},
    "simulation": {"R": 78.6, "P": 70.4, "F1": 74.2, "R@1": 59.0, "R@5": 73.2},
}


def add_parser(verbs) -> None:
    ev = verbs.add_parser("eval", help="benchmarks against simulator ground truth")
    sub = ev.add_subparsers(dest="eval_verb", metavar="SUBCOMMAND")
    sub.required = True
    g = sub.add_parser("graph", help="scan, build and score seeded scenes (element P/R/F1, query R@1/R@5)")
    g.add_argument("--scenes", nargs="+", default=["kitchen", "pantry", "tabletop"], help="scene families")
    g.add_argument("--seeds", nargs="+", type=int, default=[0, 1], help="scene seeds (default 0 1)")
    g.add_argument("--variants", nargs="+", default=None,
                   help="artisg (label segmenter, top-k), no_topk (random frames), geometric (label-free segmenter)")
    g.add_argument("--frames", type=int, default=120, help="frames per scan (default 120)")
    g.add_argument("--noise", default="default", help="sensor noise preset: default or none")
    g.add_argument("--k", type=int, default=5, help="top-k frames per object (default 5)")
    g.add_argument("--encoder", default="minilm", help="text encoder: minilm or hashing")
    g.add_argument("--json", action="store_true", help="print one JSON document")
    g.set_defaults(run=_graph)


def _graph(args) -> int:
    from artisg.cli.main import print_json
    from artisg.eval.graph_suite import VARIANTS, run_graph_suite

    if any(s < 0 for s in args.seeds):
        raise InputError(f"--seeds must be >= 0, got {args.seeds}")
    if args.frames < 2:
        raise InputError(f"--frames must be >= 2, got {args.frames}")
    variants = args.variants or list(VARIANTS)
    report = run_graph_suite(args.scenes, args.seeds, variants=variants, n_frames=args.frames, noise=args.noise,
                             k=args.k, encoder=args.encoder, progress=not args.json)
    if args.json:
        print_json(report)
    else:
        print(graph_table(report))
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
