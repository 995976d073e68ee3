"""``artisg query``: rank a memory file's nodes for a natural-language query."""

from __future__ import annotations

from artisg.cli import arguments
from artisg.errors import InputError, UnknownTargetError

DEFAULT_TOP = 5


def add_parser(verbs) -> None:
    from artisg.features.text_encoder import ENCODERS

    q = verbs.add_parser("query", help="find the nodes of a memory file that match a text, best first")
    q.add_argument("file", help="memory file (.npz) whose nodes have features (see docs/features.md)")
    q.add_argument("text", help='the query, e.g. "the handle of the fridge" or "open the microwave"')
    q.add_argument("--top", type=arguments.int_in(1, arguments.TOP_MAX), default=DEFAULT_TOP, help=f"how many results (default {DEFAULT_TOP})")
    q.add_argument("--encoder", choices=sorted(ENCODERS), default=None,
                   help="text encoder; must be the one that embedded the graph (default: the graph's)")
    q.add_argument("--json", action="store_true", help="print one JSON document")
    q.set_defaults(run=_query)


def run_query(path, text: str, top: int = DEFAULT_TOP, encoder: str | None = None):
    """Load a memory file and query it with the encoder named in its meta. Returns list[QueryResult]."""
    from artisg.features import get_encoder
    from artisg.memory import load_graph
    from artisg.query import graph_encoder_name, query_graph

    if top < 1:
        raise InputError(f"--top must be >= 1, got {top}")
    graph = load_graph(path)
    name = graph_encoder_name(graph)
    if encoder is not None and encoder != name:
        raise InputError(f"{path}: the graph was embedded with encoder {name!r}, not {encoder!r}: use --encoder {name}")
    text_encoder = get_encoder(name)
    results = query_graph(graph, text, text_encoder, top=top)
    check_target(graph, text, text_encoder, where=str(path))
    return results


def target_match(graph, text: str, encoder) -> tuple[str, float]:
    """The node whose feature best matches the phrases of `text` (the whole phrase, and the words naming the
    object) and that cosine: the measure by which executor.retrieve decides that nothing matches."""
    import numpy as np

    from artisg.query import parse_query

    parsed = parse_query(text, sorted({e.label for e in graph.elements.values()}))
    phrases = [p for p in (parsed.text, parsed.object_term) if p]
    nodes = [*graph.objects.values(), *graph.elements.values()]
    cos = (encoder.encode(phrases) @ np.stack([n.feature for n in nodes]).astype(float).T).max(axis=0)
    best = int(np.argmax(cos))
    return nodes[best].id, float(cos[best])


def check_target(graph, text: str, encoder, *, where: str) -> None:
    """Refuse a target that names nothing in the graph: bad input, before any work is done with it.

    Raises:
        UnknownTargetError: no node matches `text` with the planner's match threshold (MATCH_THRESHOLD).
    """
    from executor.retrieve import DEFAULT_MATCH_THRESHOLD, MATCH_THRESHOLD

    threshold = MATCH_THRESHOLD.get(encoder.name, DEFAULT_MATCH_THRESHOLD)
    best, score = target_match(graph, text, encoder)
    if score < threshold:
        labels = ", ".join(sorted({o.label for o in graph.objects.values()}))
        raise UnknownTargetError(
            f"{text!r} names nothing in {where}: the best match, {best}, has cosine {score:.2f} < {threshold:.2f} "
            f"({encoder.name}); its objects: {labels}", target=text, best=best, best_score=score, threshold=threshold)


def results_document(results) -> dict:
    """The JSON view of query results (stable keys, documented in docs/features.md)."""
    return {
        "results": [
            {"id": r.id, "kind": r.kind, "label": r.label, "parent": r.parent_id, "score": round(r.score, 6)}
            for r in results
        ]
    }


def results_table(results) -> str:
    """Ranked results as an aligned text table."""
    rows = [("rank", "score", "kind", "id", "label", "parent")]
    rows += [(str(i + 1), f"{r.score:.3f}", r.kind, r.id, r.label, r.parent_id or "-") for i, r in enumerate(results)]
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    return "\n".join("  ".join(v.ljust(w) for v, w in zip(row, widths)).rstrip() for row in rows)


def _query(args) -> int:
    from artisg.cli.main import print_json

    results = run_query(args.file, args.text, top=args.top, encoder=args.encoder)
    if args.json:
        print_json(results_document(results))
    else:
        print(results_table(results))
    return 0
