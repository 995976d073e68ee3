"""``artisg graph``: inspect a scene-graph memory file."""

from __future__ import annotations


def add_parser(verbs) -> None:
    graph = verbs.add_parser("graph", help="inspect a scene-graph memory file")
    sub = graph.add_subparsers(dest="graph_verb", metavar="SUBCOMMAND")
    sub.required = True
    show = sub.add_parser("show", help="print a summary: nodes, elements per object, articulations, collision world")
    show.add_argument("file", help="memory file (.npz) written by artisg")
    show.add_argument("--json", action="store_true", help="print one JSON document")
    show.set_defaults(run=_show)


def _show(args) -> int:
    from artisg.cli.main import print_json
    from artisg.memory import load_graph

    graph = load_graph(args.file)
    if args.json:
        print_json(graph_document(graph))
    else:
        print(graph.summary())
    return 0


def graph_document(graph) -> dict:
    """The JSON view of a graph's summary (stable keys, documented in docs/cli.md)."""
    objects = []
    for obj in graph.objects.values():
        elements = []
        for el in graph.children(obj.id):
            entry = {
                "id": el.id,
                "label": el.label,
                "source": el.source,
                "n_points": int(len(el.points)),
                "n_demonstrations": el.n_demonstrations,
                "articulation": None,
                "trajectory_length": None if el.trajectory is None else len(el.trajectory),
            }
            if el.articulation is not None:
                a = el.articulation
                entry["articulation"] = {
                    "type": a.type,
                    "axis": {"point": a.axis_point.tolist(), "direction": a.axis_direction.tolist()},
                    "range": a.range,
                    "residual": a.residual,
                }
            elements.append(entry)
        objects.append({"id": obj.id, "label": obj.label, "n_points": int(len(obj.points)), "elements": elements})
    return {"meta": graph.meta, "feature_dim": graph.feature_dim, "objects": objects,
            "collision_world": collision_world_document(graph.collision_world)}


# Voxel-state shares in the JSON view are rounded to this many digits (one voxel in a million).
FRACTION_DIGITS = 6


def collision_world_document(world) -> dict | None:
    """The JSON view of a graph's collision world (None without one): grid shape, voxel size [m], origin
    [m] (world frame), unknown policy and voxel-state shares."""
    if world is None:
        return None
    return {"shape": list(world.shape), "voxel_size_m": world.voxel_size_m, "origin_m": world.origin_m.tolist(),
            "unknown_is_occupied": world.unknown_is_occupied,
            "fractions": {k: round(v, FRACTION_DIGITS) for k, v in world.fractions().items()}}
