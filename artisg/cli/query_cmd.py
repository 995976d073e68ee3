"""``artisg query``: rank a memory file's nodes for a natural-language query."""

from __future__ import annotations

from artisg.errors import InputError

DEFAULT_TOP = 5


def add_parser(verbs) -> None:
    from artisg.features.text_encoder import ENCODERS

    q = verbs.add_parser("query", help="find the nodes of a memory file that match a text, best first")
    q.add_argument("file", help="memory file (.npz) whose nodes have features (see docs/features.md)")
    q.add_argument("text", help='the query, e.g. "the handle of the fridge" or "open the microwave"')
    q.add_argument("--top", type=int, default=DEFAULT_TOP, help=f"how many results (default {DEFAULT_TOP})")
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
    return query_graph(graph, text, get_encoder(name), top=top)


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
