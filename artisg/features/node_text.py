"""What a node is in words (label, parent, motion, source) and the node features built from it: embed_graph."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Mapping, Sequence

import numpy as np

from artisg.errors import GraphError, InputError
from artisg.features.text_encoder import ImageEncoder, TextEncoder, normalize_rows
from artisg.memory import ElementNode, ObjectNode, SceneGraph

Affordance = Literal["open", "turn", "press"]

# An axis this close to vertical (|cos| to world z) is a vertical hinge or a vertical slide.
VERTICAL_AXIS_COS = np.cos(np.deg2rad(30.0))
# A revolute axis passing this close to the element's centroid [m] turns the element in place (a knob).
TURN_AXIS_RADIUS = 0.04
# A prismatic travel at most this long [m] is a push button, not a drawer.
PRESS_MAX_RANGE = 0.02
# |cos| between a horizontal slide and the object's front direction above which it "slides out".
SLIDE_OUT_COS = np.cos(np.deg2rad(45.0))
# What an element of each label does when its articulation is not known yet (linguistic prior).
# No prior for "knob": a stove knob turns, a cabinet knob pulls a door open.
LABEL_AFFORDANCE: dict[str, Affordance] = {"handle": "open", "edge": "open", "button": "press"}
# The names a catalogue category goes by (what a crop of one shows; SigLIP 2 would see it). Short on
# purpose: all-MiniLM mean-pools its tokens, so every extra word dilutes the match with a one-word query.
CATEGORY_NAMES: dict[str, str] = {
    "stove": "stove, oven, cooker",
    "refrigerator": "refrigerator, fridge",
    "cabinet": "cabinet, cupboard",
    "wall cabinet": "wall cabinet, wall cupboard",
    "drawer": "drawer, chest of drawers",
    "box": "box, flip box",
    "sliding door cabinet": "sliding door cabinet, sliding cupboard",
}


def object_text(obj: ObjectNode) -> str:
    """The text of an object node: the names its category goes by (CATEGORY_NAMES), else its label."""
    return CATEGORY_NAMES.get(obj.label, obj.label)


def _horizontal_unit(v: np.ndarray) -> np.ndarray | None:
    h = np.array([v[0], v[1], 0.0])
    n = float(np.linalg.norm(h))
    return None if n < 1e-9 else h / n


def _centroid(node: ObjectNode | ElementNode) -> np.ndarray | None:
    try:
        return node.centroid
    except GraphError:
        return None


# What each motion kind looks like in words, and what acting on such an element does.
MOTION_PHRASES: dict[str, str] = {
    "turn": "turns in place",
    "swing_vertical": "opens by swinging about a vertical hinge",
    "swing_horizontal": "opens by swinging about a horizontal hinge",
    "flip_down": "flips down",
    "lift_up": "lifts up",
    "press": "is pressed in",
    "slide_up": "slides up",
    "slide_out": "slides out",
    "slide_sideways": "slides sideways",
}
# Motions of a hinged door: an element that moves so is on "the <parent> door".
DOOR_MOTIONS = frozenset({"swing_vertical", "swing_horizontal", "flip_down", "lift_up"})
MOTION_AFFORDANCE: dict[str, Affordance] = {"turn": "turn", "press": "press"}  # every other motion opens


def element_motion(el: ElementNode, parent: ObjectNode) -> str | None:
    """The kind of motion of an articulated element (a key of MOTION_PHRASES); None while it has none.

    Revolute: "turn" (axis within TURN_AXIS_RADIUS of the element centroid), "swing_vertical",
    "flip_down" / "lift_up" (horizontal hinge below / above the element; "swing_horizontal" when
    the element has no position). Prismatic: "press" (0 < range <= PRESS_MAX_RANGE), "slide_up",
    "slide_out" (along the object's front, parent centroid -> element) or "slide_sideways".
    """
    a = el.articulation
    if a is None:
        return None
    c = _centroid(el)
    d = a.axis_direction
    vertical = abs(float(d[2])) >= VERTICAL_AXIS_COS
    if a.type == "revolute":
        if c is not None:
            r = c - a.axis_point
            if float(np.linalg.norm(r - np.dot(r, d) * d)) <= TURN_AXIS_RADIUS:
                return "turn"
        if vertical:
            return "swing_vertical"
        if c is None:
            return "swing_horizontal"
        return "flip_down" if a.axis_point[2] < c[2] else "lift_up"
    if 0.0 < a.range <= PRESS_MAX_RANGE:
        return "press"
    if vertical:
        return "slide_up"
    pc = _centroid(parent)
    front = None if (c is None or pc is None) else _horizontal_unit(c - pc)
    side = _horizontal_unit(d)
    if front is not None and side is not None and abs(float(front @ side)) < SLIDE_OUT_COS:
        return "slide_sideways"
    return "slide_out"


def element_affordance(el: ElementNode, parent: ObjectNode) -> Affordance | None:
    """What acting on the element does: "open", "turn" or "press"; from its motion, else the label prior."""
    motion = element_motion(el, parent)
    if motion is None:
        return LABEL_AFFORDANCE.get(el.label)
    return MOTION_AFFORDANCE.get(motion, "open")


def element_text(el: ElementNode, parent: ObjectNode) -> str:
    """The text of an element node, e.g. "the handle of the refrigerator; opens by swinging about a vertical hinge".

    Parts: "the <label> of the <parent label>" ("... of the <parent label> door" for an edge pull
    and for an element on a hinged door, DOOR_MOTIONS),
    the motion phrase (MOTION_PHRASES[element_motion]) once articulated, and "found by demonstration" for elements
    discovered by interaction.
    """
    motion = element_motion(el, parent)
    if el.label == "edge" or motion in DOOR_MOTIONS:
        text = f"the {el.label} of the {parent.label} door"
    else:
        text = f"the {el.label} of the {parent.label}"
    if motion is not None:
        text += "; " + MOTION_PHRASES[motion]
    if el.source == "interaction":
        text += "; found by demonstration"
    return text


def node_texts(graph: SceneGraph) -> dict[str, str]:
    """The text of every node, by node id (objects first, then elements, in graph order)."""
    texts = {o.id: object_text(o) for o in graph.objects.values()}
    for el in graph.elements.values():
        texts[el.id] = element_text(el, graph.objects[el.parent_id])
    return texts


@dataclass(frozen=True)
class NodeCrops:
    """The top-k image crops of one node and their frame contribution scores s_t (paper IV-A).

    Attributes:
        images: K RGB crops, each shape (H, W, 3) uint8.
        scores: contribution scores, shape (K,), >= 0, not all zero.
    """

    images: tuple[np.ndarray, ...]
    scores: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "images", tuple(self.images))
        s = np.asarray(self.scores, dtype=float)
        if s.shape != (len(self.images),) or not self.images:
            raise InputError(f"node crops need K >= 1 images and K scores, got {len(self.images)} and {s.shape}")
        object.__setattr__(self, "scores", s)


def aggregate_features(features: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Score-weighted average of per-crop features, L2-normalised: f = normalize(sum_k s_k f_k / sum_k s_k).

    Args:
        features: per-crop features, shape (K, D).
        scores: frame contribution scores s_k, shape (K,), finite, >= 0, sum > 0.

    Returns:
        The node feature, shape (D,) float32, unit norm.
    """
    f = np.asarray(features, dtype=float)
    s = np.asarray(scores, dtype=float)
    if f.ndim != 2 or s.shape != (f.shape[0],) or f.shape[0] == 0:
        raise InputError(f"aggregate_features needs features (K, D) and scores (K,), got {f.shape} and {s.shape}")
    if not (np.all(np.isfinite(s)) and np.all(s >= 0) and s.sum() > 0):
        raise InputError(f"contribution scores must be finite, >= 0 and not all zero, got {s.tolist()}")
    mean = (s[:, None] * f).sum(axis=0) / s.sum()
    return normalize_rows(mean[None])[0]


def embed_graph(
    graph: SceneGraph,
    encoder: TextEncoder,
    *,
    crops: Mapping[str, NodeCrops] | None = None,
    image_encoder: ImageEncoder | None = None,
) -> dict[str, str]:
    """Set every node's feature (float32, shape (D,), unit norm) and record the encoder in ``graph.meta``.

    Nodes with crops get the score-weighted crop features (aggregate_features) when an image
    encoder is given, as in the paper; every other node gets the embedding of its text
    (node_texts). ``graph.meta`` gains "feature_encoder" (the text encoder's name, which
    queries must use) and "image_encoder" (name or None).

    Returns:
        The node texts by id (the description each text feature was made from).
    """
    crops = dict(crops or {})
    if crops and image_encoder is None:
        raise InputError("crops were given without an image encoder")
    if image_encoder is not None:
        if image_encoder.text_encoder_name != encoder.name or image_encoder.dim != encoder.dim:
            raise InputError(
                f"image encoder {image_encoder.name!r} embeds into the space of {image_encoder.text_encoder_name!r} "
                f"(dim {image_encoder.dim}), not of text encoder {encoder.name!r} (dim {encoder.dim})"
            )
        unknown = sorted(set(crops) - set(graph.objects) - set(graph.elements))
        if unknown:
            raise InputError(f"crops given for nodes not in the graph: {', '.join(unknown)}")
    texts = node_texts(graph)
    ids = list(texts)
    feats = encoder.encode([texts[i] for i in ids])
    for node_id, f in zip(ids, feats):
        if node_id in crops:
            c = crops[node_id]
            f = aggregate_features(image_encoder.encode_images(c.images), c.scores)
        graph.node(node_id).feature = np.asarray(f, dtype=np.float32)
    graph.meta["feature_encoder"] = encoder.name
    graph.meta["image_encoder"] = None if image_encoder is None else image_encoder.name
    graph.validate()
    return texts


def graph_features(graph: SceneGraph, node_ids: Sequence[str]) -> np.ndarray:
    """Stacked features of the given nodes, shape (N, D) float32."""
    return np.stack([graph.node(i).feature for i in node_ids]).astype(np.float32)
