"""Seeded natural-language query sets for retrieval evaluation (R@1, R@5 as in the paper's Table I)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

from artisg.errors import InputError

# Names people use for each catalogue category (the first is the category label).
OBJECT_SYNONYMS: dict[str, tuple[str, ...]] = {
    "refrigerator": ("refrigerator", "fridge"),
    "stove": ("stove", "oven", "cooker", "cooktop"),
    "microwave": ("microwave", "microwave oven"),
    "cabinet": ("cabinet", "cupboard"),
    "wall cabinet": ("wall cabinet", "wall cupboard", "upper cabinet"),
    "drawer": ("drawer", "chest of drawers"),
    "dishwasher": ("dishwasher",),
    "box": ("box", "flip box"),
    "sliding door cabinet": ("sliding door cabinet", "sliding cupboard"),
    "table": ("table",),
}
ACTIONS = ("open", "turn", "press")
# Categories whose moving part is not called a door.
DOORLESS = frozenset({"drawer", "box"})
# The verbs a person uses for each action.
ACTION_VERBS: dict[str, tuple[str, ...]] = {"open": ("open", "pull"), "turn": ("turn", "rotate"), "press": ("press", "push")}


@dataclass(frozen=True)
class NodeDescription:
    """A true node in plain words.

    Attributes:
        id: the node's id in the graph under evaluation.
        kind: "object" or "element".
        label: category ("refrigerator") or element label ("handle").
        parent_label: the parent object's label (elements only).
        action: what acting on an element does: "open", "turn", "press", or None if unknown.
    """

    id: str
    kind: Literal["object", "element"]
    label: str
    parent_label: str | None = None
    action: str | None = None

    def __post_init__(self):
        if self.kind not in ("object", "element"):
            raise InputError(f"node {self.id}: kind {self.kind!r} is not 'object' or 'element'")
        if self.kind == "element" and not self.parent_label:
            raise InputError(f"element {self.id} needs a parent label")
        if self.action is not None and self.action not in ACTIONS:
            raise InputError(f"node {self.id}: action {self.action!r} is not one of {', '.join(ACTIONS)}")


@dataclass(frozen=True)
class Query:
    """One evaluation query.

    Attributes:
        text: the phrasing.
        target_id: the node it was generated for.
        accepted_ids: every node the phrasing describes (includes target_id), sorted.
    """

    text: str
    target_id: str
    accepted_ids: tuple[str, ...]


def _names(label: str) -> tuple[str, ...]:
    return OBJECT_SYNONYMS.get(label, (label,))


def phrasings(node: NodeDescription) -> list[str]:
    """Every phrasing the templates make for one node, sorted and without duplicates."""
    out: set[str] = set()
    if node.kind == "object":
        for name in _names(node.label):
            out |= {name, f"the {name}"}
        return sorted(out)
    el = node.label
    for y in _names(node.parent_label):
        if el == "edge":
            out |= {f"the edge of the {y} door", f"the {y} door", f"the {y} door edge"}
        else:
            out |= {f"the {el} of the {y}", f"the {y} {el}", f"{y} {el}"}
        if node.action == "open" and el != "edge" and node.parent_label not in DOORLESS:
            out.add(f"the {y} door {el}")
        if el == "button":
            out.add(f"the button on the {y}")
        for verb in ACTION_VERBS.get(node.action, ()):
            if node.action == "open":
                out.add(f"{verb} the {y}" if verb == "open" else f"{verb} the {y} {'door' if el == 'edge' else el}")
            else:
                out.add(f"{verb} the {y} {el}")
    return sorted(out)


def generate_query_set(nodes: Sequence[NodeDescription], rng: np.random.Generator, per_node: int = 3) -> list[Query]:
    """Up to ``per_node`` phrasings per node, drawn with ``rng``; each accepts every node it describes.

    Made from plain descriptions of the true nodes, never from a simulator. A phrasing that
    describes several nodes accepts all of them: "the cupboard" is right for each cabinet.

    Args:
        nodes: descriptions of the true nodes (ids unique).
        rng: the random generator (the same seed gives the same set).
        per_node: phrasings drawn per node, >= 1 (fewer if a node has fewer).
    """
    if per_node < 1:
        raise InputError(f"per_node must be >= 1, got {per_node}")
    ids = [n.id for n in nodes]
    if len(set(ids)) != len(ids):
        raise InputError("node descriptions must have unique ids")
    per = {n.id: phrasings(n) for n in nodes}
    describes: dict[str, set[str]] = {}
    for node_id, texts in per.items():
        for t in texts:
            describes.setdefault(t, set()).add(node_id)
    queries = []
    for n in nodes:
        texts = per[n.id]
        pick = rng.choice(len(texts), size=min(per_node, len(texts)), replace=False)
        for k in sorted(int(i) for i in pick):
            queries.append(Query(texts[k], n.id, tuple(sorted(describes[texts[k]]))))
    return queries


def recall_at_k(ranked_ids: Sequence[Sequence[str]], queries: Sequence[Query], k: int) -> float:
    """Fraction of queries with an accepted node among the first ``k`` ranked ids."""
    if len(ranked_ids) != len(queries) or not queries:
        raise InputError(f"need one ranking per query and >= 1 query, got {len(ranked_ids)} and {len(queries)}")
    hits = [bool(set(r[:k]) & set(q.accepted_ids)) for r, q in zip(ranked_ids, queries)]
    return float(np.mean(hits))


def evaluate_recall(
    queries: Sequence[Query], rank: Callable[[str], Sequence[str]], ks: Sequence[int] = (1, 5)
) -> dict[str, float]:
    """R@k for each k: ``rank(text)`` returns node ids best first (e.g. from query_graph). Keys "R@1", "R@5"."""
    ranked = [list(rank(q.text)) for q in queries]
    return {f"R@{k}": recall_at_k(ranked, queries, k) for k in ks}
