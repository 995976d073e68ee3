"""``artisg refine``: ground tracked demonstrations in a scene graph (attach articulations, discover hidden elements)."""

from __future__ import annotations

import sys
from pathlib import Path

from artisg.cli.run_record import add_record_options
from artisg.errors import ArtisgError, MemoryFileError


def add_parser(verbs) -> None:
    p = verbs.add_parser(
        "refine", help="refine a scene graph with demonstrations (paper IV-C)",
        description="Track each demonstration folder, estimate its joint, and attach it to the element node "
                    "nearest its first contact, or create a new element node there (source 'interaction') "
                    "when none is within --attach-distance. Method: docs/refine.md.")
    p.add_argument("graph", type=Path, metavar="GRAPH", help="memory file (.npz) to refine")
    p.add_argument("demos", type=Path, nargs="+", metavar="DEMO_DIR", help="demonstration folders (docs/demo_format.md)")
    p.add_argument("--out", type=Path, required=True, help="memory file to write (may be GRAPH); written atomically")
    p.add_argument("--attach-distance", type=float, default=None,
                   help="attach when the first contact is within this distance of an element's points [m] "
                        "(default 0.04)")
    p.add_argument("--json", action="store_true", help="print one JSON document and no progress")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_record_options(p)
    p.set_defaults(run=_refine)


def _log(args, text: str) -> None:
    if not (args.json or args.quiet):
        sys.stderr.write(text + "\n")


def _refine(args) -> int:
    from artisg.cli.main import EXIT_BAD_INPUT, print_json
    from artisg.cli.run_record import finish_run, open_run
    from artisg.demo import load_demo
    from artisg.memory import load_graph, save_graph
    from artisg.memory.evidence import evidence_from_demo
    from artisg.memory.refine import RefineParams, refine_graph
    from artisg.recording.graph import record_graph
    from artisg.recording.refine import record_refinement

    from artisg.atomic import check_output

    check_output(args.out, error=MemoryFileError)  # a folder that refuses the file fails now, not after tracking
    params = RefineParams() if args.attach_distance is None else RefineParams(attach_distance_m=args.attach_distance)
    graph = load_graph(args.graph)
    demos, errors = [], []
    for d in args.demos:  # every folder is checked before any work, so each bad one is reported
        try:
            demos.append(load_demo(d))
        except ArtisgError as exc:
            errors.append(str(exc))
    if errors:
        for e in errors:
            sys.stderr.write(f"artisg: error: {e}\n")
        return EXIT_BAD_INPUT
    run, recorder = open_run(args, "refine")
    tracked = []
    for i, demo in enumerate(demos, 1):
        _log(args, f"[{i}/{len(demos)}] tracking {demo.root}")
        try:
            anchor = None
            if demo.registration == "anchor":
                from artisg.registration import anchor_pose_from_meta

                anchor = anchor_pose_from_meta(graph.meta, str(args.graph))
            item = evidence_from_demo(demo, name=str(demo.root), T_world_anchor=anchor)
        except ArtisgError as exc:
            errors.append(f"{demo.root}: {exc}" if str(demo.root) not in str(exc) else str(exc))
            continue
        if item.estimate_error:
            _log(args, f"      no articulation estimated: {item.estimate_error}")
        tracked.append(item)
    if errors:
        for e in errors:
            sys.stderr.write(f"artisg: error: {e}\n")
        return EXIT_BAD_INPUT
    _log(args, "refining the graph")
    refined, decisions = refine_graph(graph, [t.evidence for t in tracked], params)
    save_graph(refined, args.out)
    record_graph(recorder, refined)
    record_refinement(recorder, decisions, [t.evidence.trajectory for t in tracked])
    doc = {"graph": str(args.out), "input": str(args.graph),
           "attach_distance_m": params.attach_distance_m,
           "n_elements": len(refined.elements),
           "n_attached": sum(d.action == "attached" for d in decisions),
           "n_created": sum(d.action == "created" for d in decisions),
           "n_rejected": sum(d.action == "rejected" for d in decisions),
           "decisions": [{**d.as_dict(), "estimate_error": t.estimate_error} for d, t in zip(decisions, tracked)]}
    finish_run(run, doc, summary=f"{len(decisions)} demonstration(s): {doc['n_attached']} attached, "
                                 f"{doc['n_created']} created, {doc['n_rejected']} rejected -> {args.out}")
    if args.json:
        print_json(doc)
        return 0
    for d in decisions:
        print(decision_text(d, refined))
    print(f"wrote {args.out}: {len(refined.objects)} objects, {len(refined.elements)} elements")
    return 0


def decision_text(d, graph) -> str:
    """One line per RefineDecision, e.g. "demo_3: created microwave_0/interaction_0 [edge] under microwave_0, ..."."""
    near = "no element" if d.nearest_id is None else f"nearest {d.nearest_id} at {d.distance_m * 100:.1f} cm"
    kind = d.articulation_type or "no articulation"
    if d.action == "rejected":
        return (f"{d.demo}: rejected, first contact not tracked (quality {d.contact_quality:.2f}); "
                f"{kind} ({near})")
    verb = "attached to" if d.action == "attached" else "created"
    return (f"{d.demo}: {verb} {d.node_id} [{graph.elements[d.node_id].label}] under {d.parent_id}, {kind} "
            f"({near}, contact quality {d.contact_quality:.2f})")
