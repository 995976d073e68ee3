"""Retrieval: a natural-language target -> the one element node of the graph the robot should open.

Ranks every node with artisg.query.query_graph. An element's score is its own query score or
its parent object's, whichever is higher ("microwave" names the object; its door handle is
what opens it). Elements whose affordance is "open" (or unknown) are ranked; those within
AMBIGUITY_MARGIN of the best are what the phrase names. Among them, the ones that carry what
the method needs (a demonstrated trajectory for "memory", points for "static", a position for
"pull"; the last two only among elements the scan showed, not those a demonstration revealed) compete: one wins, several are AmbiguousTarget, none is TargetNotFound (the named
element lacks what the method needs; a demonstrated element is so preferred to an
undemonstrated one of the same object, and one known to open to one of unknown affordance). The
winner must also match the query well enough
(cosine between the query phrases and the element's or its parent's feature >= the encoder's
threshold), else TargetNotFound.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from artisg.errors import GraphError, InputError
from artisg.features import TextEncoder, element_affordance, get_encoder
from artisg.memory import ElementNode, SceneGraph
from artisg.query import graph_encoder_name, parse_query, query_graph
from executor.errors import AmbiguousTarget, TargetNotFound

Requirement = Literal["trajectory", "points", "position"]
METHOD_REQUIREMENT: dict[str, Requirement] = {"memory": "trajectory", "static": "points", "pull": "position"}
# Usable elements within this query score of the best compete: the target is ambiguous.
AMBIGUITY_MARGIN = 0.02
# Minimum cosine between a query phrase and the element's or its parent's feature, per encoder;
# below it nothing in the graph is what was asked for. "hashing" shares only spellings.
MATCH_THRESHOLD: dict[str, float] = {"minilm": 0.5, "hashing": 0.3}
DEFAULT_MATCH_THRESHOLD = 0.4
STATIC_LABELS = ("handle", "knob", "button")  # what static inference can read (artisg.baselines)


@dataclass(frozen=True)
class Retrieval:
    """The element a target resolved to.

    Attributes:
        target: the query text.
        element_id: the chosen element node.
        object_id: its parent object.
        score: its query score.
        match_cosine: the cosine that passed the match threshold.
        candidates: (element id, score) of every usable element, best first.
    """

    target: str
    element_id: str
    object_id: str
    score: float
    match_cosine: float
    candidates: tuple[tuple[str, float], ...]


class _PerQueryMemo(TextEncoder):
    """Wraps an encoder for one retrieval: a phrase embedded by the query is not embedded again for the match."""

    def __init__(self, inner: TextEncoder):
        self.inner, self.name, self.dim = inner, inner.name, inner.dim
        self._memo: dict[str, np.ndarray] = {}

    def encode(self, texts):
        texts = list(texts)
        todo = [t for t in dict.fromkeys(texts) if t not in self._memo]
        if todo:
            self._memo.update(zip(todo, self.inner.encode(todo)))
        return np.stack([self._memo[t] for t in texts]) if texts else np.zeros((0, self.dim), np.float32)


@lru_cache(maxsize=4)
def cached_encoder(name: str) -> TextEncoder:
    """The text encoder of that registry name, loaded once per process (MiniLM takes ~0.1-0.3 s to load)."""
    return get_encoder(name)


def usable(el: ElementNode, graph: SceneGraph, requirement: Requirement) -> bool:
    """Whether ``el`` opens something and has what the method needs."""
    parent = graph.objects[el.parent_id]
    if element_affordance(el, parent) not in ("open", None):
        return False
    if requirement == "trajectory":
        return el.trajectory is not None
    if el.source != "seen":  # appearance-only methods know only what the scan showed, not what demos revealed
        return False
    if requirement == "points":
        return len(el.points) > 0 and el.label in STATIC_LABELS
    try:
        el.centroid
    except GraphError:
        return False
    return True


def retrieve_element(graph: SceneGraph, target: str, *, method: str = "memory", encoder: TextEncoder | None = None,
                     margin: float = AMBIGUITY_MARGIN, threshold: float | None = None) -> Retrieval:
    """Resolve ``target`` ("microwave", "open the fridge", "the left cabinet door") to one element.

    Args:
        graph: an embedded graph (artisg.features.embed_graph).
        target: the user's phrase.
        method: "memory", "static" or "pull" (what the element must carry: METHOD_REQUIREMENT).
        encoder: the graph's text encoder; loaded by name from graph.meta if None.
        margin: score margin of ambiguity.
        threshold: minimum match cosine; MATCH_THRESHOLD[encoder] if None.

    Raises:
        TargetNotFound: the best match is below ``threshold``, or the element the phrase names
            lacks what the method needs (or no element of the graph has it).
        AmbiguousTarget: two usable elements score within ``margin`` of the best.
    """
    if method not in METHOD_REQUIREMENT:
        raise InputError(f"unknown method {method!r}: choose one of {', '.join(METHOD_REQUIREMENT)}")
    requirement = METHOD_REQUIREMENT[method]
    enc = _PerQueryMemo(encoder if encoder is not None else cached_encoder(graph_encoder_name(graph)))
    n_nodes = len(graph.objects) + len(graph.elements)
    ranked = query_graph(graph, target, enc, top=n_nodes)
    score = {r.id: r.score for r in ranked}
    need = {"trajectory": "a demonstrated trajectory", "points": f"points and a label in {STATIC_LABELS}",
            "position": "a position"}[requirement]
    openers = [e for e in graph.elements.values()
               if element_affordance(e, graph.objects[e.parent_id]) in ("open", None)]
    if not openers or not any(usable(e, graph, requirement) for e in openers):
        raise TargetNotFound(
            f"no element of the graph can be opened with method {method!r}: none opens something and has {need}",
            target=target)
    ranked_all = sorted(((e.id, max(score[e.id], score[e.parent_id])) for e in openers), key=lambda c: (-c[1], c[0]))
    # The elements the phrase names best (within the margin); among them the usable ones compete.
    top = [c for c in ranked_all if c[1] >= ranked_all[0][1] - margin]
    scored = [c for c in ranked_all if usable(graph.elements[c[0]], graph, requirement)]
    in_top = [c for c in top if usable(graph.elements[c[0]], graph, requirement)]
    # An element known to open (its motion, or a handle's label) beats one of unknown affordance (a knob
    # without articulation may turn): "the oven" is its door handle, not its knobs.
    known = [c for c in in_top if element_affordance(graph.elements[c[0]], graph.objects[graph.elements[c[0]].parent_id]) == "open"]
    in_top = known or in_top
    best_id, best_score = (in_top or top)[0]
    best = graph.elements[best_id]

    parsed = parse_query(target, sorted({e.label for e in graph.elements.values()}))
    phrases = [p for p in (parsed.text, parsed.object_term) if p]
    emb = enc.encode(phrases)
    feats = np.stack([best.feature, graph.objects[best.parent_id].feature]).astype(float)
    match = float(np.max(emb @ feats.T))
    thr = MATCH_THRESHOLD.get(enc.name, DEFAULT_MATCH_THRESHOLD) if threshold is None else float(threshold)
    if match < thr:
        raise TargetNotFound(
            f"nothing in the graph matches {target!r}: the best element {best_id} "
            f"(of {graph.objects[best.parent_id].label!r}) has match cosine {match:.3f} < {thr:.3f}",
            target=target, best_score=match, threshold=thr)
    if not in_top:
        named = graph.elements[top[0][0]]
        raise TargetNotFound(
            f"{target!r} names {named.id} (of {graph.objects[named.parent_id].label!r}), which lacks {need} "
            f"for method {method!r}", target=target, best_score=match, threshold=thr)
    if len(in_top) > 1:
        raise AmbiguousTarget(target, in_top, margin)
    return Retrieval(target, best_id, best.parent_id, float(best_score), match, tuple(scored))
