"""Open-vocabulary queries on a scene graph: a light parse of the text, cosine scores, ranked QueryResults."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np

from artisg.errors import GraphError, InputError
from artisg.features.node_text import element_affordance
from artisg.features.text_encoder import TextEncoder
from artisg.memory import ElementNode, ObjectNode, SceneGraph

NodeKind = Literal["object", "element"]

W_FULL = 0.4
W_PARENT = 0.4
W_PART = 0.2
W_INTENT = 0.15
W_SPATIAL = 0.1
# Positions closer than this along the compared direction [m] are neither left/right nor above/below.
SPATIAL_MARGIN = 0.05

# Leading verbs and the affordance they ask for (artisg.features.node_text.Affordance).
INTENT_VERBS: dict[str, str] = {
    "open": "open", "close": "open", "shut": "open", "pull": "open", "swing": "open", "slide": "open",
    "press": "press", "push": "press", "tap": "press", "hit": "press", "click": "press",
    "turn": "turn", "rotate": "turn", "twist": "turn", "switch": "turn",
}
# Nouns for the moving part of an object: "the fridge door" asks for the element that opens it.
DOOR_WORDS = frozenset({"door", "doors", "lid", "flap"})
# Words that may follow the verb ("turn on", "pull out") or open a request; they carry no target.
FILLER_WORDS = frozenset({"please", "can", "could", "you", "robot", "on", "off", "up", "out", "down", "me"})
DETERMINERS = frozenset({"the", "a", "an", "this", "that", "my", "its"})
# Prepositions that attach an element to its object: "the handle of the fridge", "the button on the microwave".
PART_OF_WORDS = frozenset({"of", "on", "from", "for"})
# Relation phrases (as token tuples, longest first) between the target and an anchor object.
RELATIONS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("to", "the", "left", "of"), "left_of"), (("to", "the", "right", "of"), "right_of"),
    (("on", "top", "of"), "above"), (("left", "of"), "left_of"), (("right", "of"), "right_of"),
    (("next", "to"), "next_to"), (("beside",), "next_to"), (("near",), "next_to"),
    (("below",), "below"), (("under",), "below"), (("beneath",), "below"), (("underneath",), "below"),
    (("above",), "above"), (("over",), "above"),
)
# Adjectives that pick one among look-alike nodes, and the extreme they ask for.
EXTREME_WORDS: dict[str, str] = {
    "lower": "lowest", "lowest": "lowest", "bottom": "lowest",
    "upper": "highest", "uppermost": "highest", "top": "highest", "higher": "highest", "highest": "highest",
    "left": "leftmost", "leftmost": "leftmost", "right": "rightmost", "rightmost": "rightmost",
}
# Nodes of the best node's kind scoring within this of it compete for "lower", "upper", "left"...
PEER_SCORE_MARGIN = 0.1
# "Above"/"below" the anchor needs a horizontal distance between centroids under this [m].
STACKED_DISTANCE = 0.6
# Beyond this horizontal distance [m] from the anchor a node is not "next to" it.
NEXT_TO_DISTANCE = 1.5

_TOKEN = re.compile(r"[a-z0-9]+")


@dataclass(frozen=True)
class QueryResult:
    """One ranked node.

    Attributes:
        id: node id.
        kind: "object" or "element".
        label: node label.
        parent_id: the parent object's id (elements), None for objects.
        score: the query score (higher is better; a weighted sum of cosines, roughly in [-1, 1]).
    """

    id: str
    kind: NodeKind
    label: str
    parent_id: str | None
    score: float


@dataclass(frozen=True)
class ParsedQuery:
    """What the light parse found in a query (all lower-case, determiners removed from the terms).

    Attributes:
        text: the phrase embedded against every node (the query without its relation clause).
        intent: affordance asked for by a leading verb ("open", "press", "turn"), "open" for a door
            word without a verb, or None.
        wants_element: whether the query asks for an element (element term, verb or door word).
        element_term: an element label named in the query ("handle"), or None.
        object_term: the words naming the object ("fridge" in "the handle of the fridge"), or None.
        relation: "left_of", "right_of", "above", "below", "next_to" or None.
        anchor: the words naming the relation's anchor object, or None.
        extremes: "lowest", "highest", "leftmost", "rightmost" picked by adjectives.
    """

    text: str
    intent: str | None = None
    wants_element: bool = False
    element_term: str | None = None
    object_term: str | None = None
    relation: str | None = None
    anchor: str | None = None
    extremes: tuple[str, ...] = field(default_factory=tuple)


def _singular(token: str) -> str:
    if token.endswith("es") and token[:-2].endswith(("sh", "ch", "x")):
        return token[:-2]
    return token[:-1] if token.endswith("s") and not token.endswith("ss") else token


def _find(tokens: list[str], phrase: Sequence[str], start: int = 0) -> int:
    n = len(phrase)
    for i in range(start, len(tokens) - n + 1):
        if tuple(tokens[i:i + n]) == tuple(phrase):
            return i
    return -1


def _label_at(tokens: list[str], labels: Sequence[tuple[str, ...]]) -> tuple[int, int, str] | None:
    """The rightmost element label in the tokens (plurals allowed) as (start, end, label)."""
    singular = [_singular(t) for t in tokens]
    best = None
    for lab in labels:
        for seq in (tokens, singular):
            i = _find(seq, lab)
            while i >= 0:
                if best is None or i > best[0]:
                    best = (i, i + len(lab), " ".join(lab))
                i = _find(seq, lab, i + 1)
    return best


def _content(tokens: Sequence[str]) -> str | None:
    words = [t for t in tokens if t not in DETERMINERS]
    return " ".join(words) or None


def parse_query(text: str, element_labels: Sequence[str]) -> ParsedQuery:
    """Parse a query into intent, element and object terms, relation and extremes.

    Args:
        text: the user's query, e.g. "open the lower drawer left of the oven".
        element_labels: the element labels that may be named ("handle", "knob", ...): the graph's own.
    """
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"a query must be a non-blank string, got {text!r}")
    tokens = _TOKEN.findall(text.lower())
    if not tokens:
        raise InputError(f"query {text!r} has no words")
    while tokens and tokens[0] in FILLER_WORDS:
        tokens = tokens[1:]
    intent = None
    if tokens and tokens[0] in INTENT_VERBS:
        intent = INTENT_VERBS[tokens[0]]
        tokens = tokens[1:]
        while tokens and tokens[0] in FILLER_WORDS:
            tokens = tokens[1:]
    relation = anchor = None
    for phrase, rel in RELATIONS:
        i = _find(tokens, phrase)
        if i > 0:
            relation, anchor = rel, _content(tokens[i + len(phrase):])
            tokens = tokens[:i]
            break
    extremes = tuple(dict.fromkeys(EXTREME_WORDS[t] for t in tokens if t in EXTREME_WORDS))
    labels = sorted({tuple(_TOKEN.findall(lab.lower())) for lab in element_labels}, key=len, reverse=True)
    labels = [lab for lab in labels if lab]
    element_term = object_term = None
    # "X of Y" when X names an element; else "Y X" (a compound ending in an element label).
    split = next((i for i, t in enumerate(tokens) if t in PART_OF_WORDS and i > 0
                  and _label_at(tokens[:i], labels) is not None), -1)
    if split > 0:
        element_term = _label_at(tokens[:split], labels)[2]
        object_term = _content(tokens[split + 1:])
    else:
        found = _label_at(tokens, labels)
        if found is not None:
            element_term = found[2]
            object_term = _content([t for t in tokens[:found[0]] if t not in EXTREME_WORDS])
    phrase = " ".join(([] if intent is None else [intent]) + tokens) or text.strip().lower()
    door = element_term is None and any(t in DOOR_WORDS for t in tokens)
    if door:
        intent = intent or "open"
        if object_term is not None:
            object_term = _content([t for t in object_term.split() if t not in DOOR_WORDS])
    if intent is not None and element_term is None and object_term is None:
        # The object is what follows the last part-of word ("the door of the fridge"), else the whole phrase.
        last = max((i for i, t in enumerate(tokens) if t in PART_OF_WORDS), default=-1)
        object_term = _content([t for t in tokens[last + 1:] if t not in EXTREME_WORDS and t not in DOOR_WORDS])
    wants_element = element_term is not None or intent is not None
    return ParsedQuery(phrase, intent, wants_element, element_term, object_term, relation, anchor, extremes)


def graph_encoder_name(graph: SceneGraph) -> str:
    """The name of the text encoder that embedded the graph; GraphError if it has no features."""
    name = graph.meta.get("feature_encoder")
    nodes = [*graph.objects.values(), *graph.elements.values()]
    if not nodes:
        raise GraphError("the graph has no nodes to query")
    missing = [n.id for n in nodes if n.feature.size == 0]
    if name is None or missing:
        what = f"{len(missing)} of {len(nodes)} nodes have no feature" if missing else "no feature_encoder in its meta"
        raise GraphError(
            f"the graph has no open-vocabulary features ({what}): embed it first with "
            "artisg.features.embed_graph(graph, get_encoder('minilm' or 'hashing'))"
        )
    return str(name)


def _front(graph: SceneGraph, obj: ObjectNode) -> np.ndarray | None:
    """Horizontal unit vector out of the object's front: towards its elements, else towards the room centre."""
    try:
        c = obj.centroid
    except GraphError:
        return None
    offsets = []
    for el in graph.children(obj.id):
        try:
            offsets.append(el.centroid - c)
        except GraphError:
            pass
    if offsets:
        v = np.mean(offsets, axis=0)
    else:
        centres = [o.centroid for o in graph.objects.values() if len(o.points)]
        v = np.mean(centres, axis=0) - c
    v = np.array([v[0], v[1], 0.0])
    n = float(np.linalg.norm(v))
    return None if n < 1e-6 else v / n


def _right_of_viewer(front: np.ndarray) -> np.ndarray:
    """The viewer's right for someone facing an object whose front is ``front`` (world z up)."""
    return np.cross(-front, np.array([0.0, 0.0, 1.0]))


def _centroid(node) -> np.ndarray | None:
    try:
        return node.centroid
    except GraphError:
        return None


def _spatial_scores(graph, nodes, objs, parsed, base, anchor_feature) -> np.ndarray:
    """Spatial term per node: +1 per relation to the anchor satisfied (-1 for the anchor itself), plus
    0..1 per extreme among the peers of the best node (same kind, score within PEER_SCORE_MARGIN)."""
    out = np.zeros(len(nodes))
    cents = [_centroid(n) for n in nodes]
    if parsed.relation is not None and anchor_feature is not None:
        obj_list = list(graph.objects.values())
        anchor = obj_list[int(np.argmax([float(o.feature @ anchor_feature) for o in obj_list]))]
        ca, front = _centroid(anchor), _front(graph, anchor)
        for k, (n, c) in enumerate(zip(nodes, cents)):
            if objs[k].id == anchor.id:
                out[k] -= 1.0  # the anchor and its elements are not "left of the anchor"
                continue
            if c is None or ca is None:
                continue
            d = c - ca
            if parsed.relation in ("above", "below"):
                stacked = float(np.hypot(d[0], d[1])) < STACKED_DISTANCE
                ok = stacked and (d[2] > SPATIAL_MARGIN if parsed.relation == "above" else d[2] < -SPATIAL_MARGIN)
            elif parsed.relation == "next_to":
                ok = float(np.hypot(d[0], d[1])) < NEXT_TO_DISTANCE
            elif front is not None:
                side = float(d @ _right_of_viewer(front))
                ok = side > SPATIAL_MARGIN if parsed.relation == "right_of" else side < -SPATIAL_MARGIN
            else:
                ok = False
            out[k] += float(ok)
    if parsed.extremes:
        base = base + out * W_SPATIAL
        best = int(np.argmax(base))
        kind = isinstance(nodes[best], ElementNode)
        peers = [k for k, n in enumerate(nodes)
                 if isinstance(n, ElementNode) == kind and base[k] >= base[best] - PEER_SCORE_MARGIN
                 and cents[k] is not None]
        if len(peers) >= 2:
            for extreme in parsed.extremes:
                values = _extreme_values(graph, [nodes[k] for k in peers], [cents[k] for k in peers], extreme)
                if values is None or np.ptp(values) <= SPATIAL_MARGIN:
                    continue  # look-alikes side by side (or level) are not "lower" or "left" of each other
                out[peers] += (values - values.min()) / np.ptp(values)
    return out


def _extreme_values(graph, nodes, cents, extreme) -> np.ndarray | None:
    """Per peer, how far it goes in the asked direction (larger = more extreme), or None if undefined."""
    c = np.stack(cents)
    if extreme == "lowest":
        return -c[:, 2]
    if extreme == "highest":
        return c[:, 2]
    fronts = [_front(graph, n if isinstance(n, ObjectNode) else graph.objects[n.parent_id]) for n in nodes]
    fronts = [f for f in fronts if f is not None]
    if not fronts:
        return None
    front = np.mean(fronts, axis=0)
    if np.linalg.norm(front) < 1e-6:
        return None
    right = _right_of_viewer(front / np.linalg.norm(front))
    side = c @ right
    return side if extreme == "rightmost" else -side


def query_graph(graph: SceneGraph, text: str, encoder: TextEncoder, top: int = 5) -> list[QueryResult]:
    """Rank the graph's nodes for a natural-language query.

    Score of node n for a query parsed into (target phrase q, object term y, element term x,
    intent v, spatial words), all cosines between unit features:

        s(n) = W_FULL * cos(E(q), f_n)              the whole phrase against the node
             + W_PARENT * cos(E(y), f_obj(n))       y names the object (n's parent, or n itself);
                                                    without y this term is cos(E(q), f_n) again
             + W_PART * part(n)                     1 if n is the kind of node asked for: an element
                                                    labelled x; any element when a verb or a door word
                                                    asks for something to act on; else an object
             + W_INTENT * intent(n, v)              +1 the element's affordance is v, -1 it is another,
                                                    0 unknown; -1 for objects (a verb asks for an element)
             + W_SPATIAL * spatial(n)               left/right/above/below an anchor, lower/upper among peers

    So a plain noun ("fridge") ranks objects by cosine, "the handle of the fridge" prefers
    handles whose parent is like "fridge", and "open the microwave" prefers the microwave's
    elements that open it over its button.

    Args:
        graph: a graph whose node features were made by ``encoder`` (artisg.features.embed_graph).
        text: the query, e.g. "the handle of the fridge" or "open the microwave".
        encoder: the text encoder named in ``graph.meta["feature_encoder"]``.
        top: how many results to return, >= 1.

    Returns:
        Up to ``top`` results, best first (ties broken by node id).
    """
    if isinstance(top, bool) or not isinstance(top, (int, np.integer)) or top < 1:
        raise InputError(f"top must be an integer >= 1, got {top!r}")
    name = graph_encoder_name(graph)
    if name != encoder.name:
        raise InputError(f"the graph was embedded with encoder {name!r}, not {encoder.name!r}: query it with {name!r}")
    if graph.feature_dim != encoder.dim:
        raise InputError(f"the graph's features have dim {graph.feature_dim}, encoder {encoder.name!r} gives {encoder.dim}")
    labels = sorted({e.label for e in graph.elements.values()})
    parsed = parse_query(text, labels)
    phrases = [parsed.text] + [p for p in (parsed.object_term, parsed.anchor) if p]
    emb = dict(zip(phrases, encoder.encode(phrases)))

    nodes: list[ObjectNode | ElementNode] = [*graph.objects.values(), *graph.elements.values()]
    objs = [n if isinstance(n, ObjectNode) else graph.objects[n.parent_id] for n in nodes]
    feats = np.stack([n.feature for n in nodes]).astype(float)
    is_el = np.array([isinstance(n, ElementNode) for n in nodes])

    full = feats @ emb[parsed.text]
    score = W_FULL * full
    if parsed.object_term is not None:
        obj_feats = np.stack([o.feature for o in objs]).astype(float)
        score += W_PARENT * (obj_feats @ emb[parsed.object_term])
    else:
        score += W_PARENT * full
    if parsed.element_term is not None:
        part = is_el & np.array([n.label == parsed.element_term for n in nodes])
    else:
        part = is_el if parsed.wants_element else ~is_el
    score += W_PART * part
    if parsed.intent is not None:
        intent = np.array([
            (0.0 if (a := element_affordance(n, objs[k])) is None else (1.0 if a == parsed.intent else -1.0))
            if is_el[k] else -1.0
            for k, n in enumerate(nodes)
        ])
        score += W_INTENT * intent
    if parsed.relation is not None or parsed.extremes:
        anchor_feature = emb.get(parsed.anchor) if parsed.anchor else None
        score += W_SPATIAL * _spatial_scores(graph, nodes, objs, parsed, score, anchor_feature)

    order = sorted(range(len(nodes)), key=lambda k: (-score[k], nodes[k].id))[: int(top)]
    return [
        QueryResult(
            id=nodes[k].id,
            kind="element" if is_el[k] else "object",
            label=nodes[k].label,
            parent_id=nodes[k].parent_id if is_el[k] else None,
            score=float(score[k]),
        )
        for k in order
    ]
