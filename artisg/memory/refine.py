"""Interaction-augmented graph refinement (paper IV-C): demonstrations attach articulations to element nodes or reveal new ones.

Reads only the graph and the tracked demonstrations (world frame), never simulator state.
Method, thresholds and measured figures: docs/refine.md.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field
from typing import Literal, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.errors import InputError
from artisg.features import TextEncoder, element_motion, element_text, embed_graph, get_encoder
from artisg.memory.articulation import Articulation, Trajectory
from artisg.memory.nodes import ElementNode
from artisg.memory.scene_graph import SceneGraph
from artisg.validation import check_number

Action = Literal["attached", "created", "rejected"]
ACTIONS: tuple[str, ...] = ("attached", "created", "rejected")

# p_1 to the nearest point of an element node [m]. Measured on rendered kitchen demos (docs/refine.md):
# p_1 lies 0.1-1.6 cm from the points of the element it grasps (0.6-3.9 cm from its centroid: the tip
# sits between the finger pads, backed off up to 2.8 cm from the grasp point, plus grasp offset and
# tracking error), while the hidden microwave door edge's p_1 lies 5.6-9.0 cm from the points of the
# nearest other element (its push button; 8.0-11.0 cm from its centroid). 4 cm sits between, with
# room for a 1-2 cm registration error; points, not centroids, so a long bar handle's seen centroid bias
# does not count against a grasp at its end.
ATTACH_DISTANCE_M = 0.04
# The grasped region at first contact, in the tip frame (robots.umi: origin between the finger pads,
# z the approach, x the finger axis): what lies between the pads, up to the finger ends. [m]
GRASP_REGION_TIP_M = ((-0.01, 0.01), (-0.011, 0.011), (0.0, 0.025))
GRASP_REGION_SPACING_M = 0.005
# p_1 is taken over the first CONTACT_WINDOW_S of the grasp, while the hand holds still (the
# demonstrations hold 0.25-0.4 s before pulling): the quality-weighted mean of those positions.
CONTACT_WINDOW_S = 0.25
# A contact whose best tracking quality is below this is not located: the tracker's quality is
# min(1, 1 mm / position std), so 0.05 is a 2 cm std, half the attach distance. Such a demonstration
# (the sphere unseen at contact: the tip there is a filter prediction) is rejected, not guessed.
MIN_CONTACT_QUALITY = 0.05
# Fit residuals below this [m] are tracking noise; it bounds the evidence weight of a near-perfect fit.
RESIDUAL_FLOOR_M = 0.001
# Label of an element discovered by interaction, by its motion (artisg.features.element_motion):
# nothing was visible there, so an opening motion is a pull at a part's edge.
DISCOVERED_LABELS: dict[str, str] = {"turn": "knob", "press": "button"}
DISCOVERED_DEFAULT_LABEL = "edge"


@dataclass(frozen=True)
class DemonstrationEvidence:
    """What one tracked demonstration tells the graph.

    Attributes:
        trajectory: the grasped tip trajectory T_world_tip in the graph's (world) frame; it
            starts at the first contact p_1 (see first_contact).
        articulation: the joint estimated from it (type, axis, range, residual), or None
            when the estimate failed (the element is still located by p_1).
        name: where it came from (e.g. the demo folder), for reports.
    """

    trajectory: Trajectory
    articulation: Articulation | None = None
    name: str = ""

    def __post_init__(self):
        if not isinstance(self.trajectory, Trajectory):
            raise InputError(f"demonstration {self.name!r}: trajectory must be a Trajectory, "
                             f"got {type(self.trajectory).__name__}")
        if self.articulation is not None and not isinstance(self.articulation, Articulation):
            raise InputError(f"demonstration {self.name!r}: articulation must be an Articulation or None, "
                             f"got {type(self.articulation).__name__}")

    def first_contact(self, window_s: float = CONTACT_WINDOW_S) -> tuple[np.ndarray, float]:
        """The first-contact pose and how well it was tracked.

        Returns:
            (pose [x, y, z, qx, qy, qz, qw] (xyzw), shape (7,): position p_1 the quality-weighted
            mean over the first ``window_s`` [s] of the trajectory, orientation that of its
            best-tracked pose; contact quality: the best quality in the window, in [0, 1]).
            With no tracked pose in the window: the first pose and quality 0.
        """
        tr = self.trajectory
        w = tr.quality[tr.t - tr.t[0] <= window_s]
        pose = tr.poses[0].copy()
        if w.max() <= 0:
            return pose, 0.0
        pose[:3] = (w[:, None] * tr.positions[:len(w)]).sum(axis=0) / w.sum()
        pose[3:] = tr.poses[int(np.argmax(w)), 3:]
        return pose, float(w.max())

    @property
    def quality(self) -> float:
        """Mean tracking quality of the trajectory, in [0, 1]."""
        return float(self.trajectory.quality.mean())


@dataclass(frozen=True)
class RefineParams:
    """Settings of refine_graph (defaults: the values docs/refine.md justifies and measures).

    Attributes:
        attach_distance_m: a demonstration attaches to the nearest element node when p_1 lies
            within this distance of that node's points [m].
        grasp_region_tip_m: ((x0, x1), (y0, y1), (z0, z1)) box in the tip frame at first
            contact that becomes the point cloud of a discovered element [m].
        grasp_region_spacing_m: grid spacing of that point cloud [m].
        residual_floor_m: floor of the fit residual in the evidence weight [m].
        contact_window_s: p_1 is averaged over this first part of the grasp [s].
        min_contact_quality: a demonstration whose contact is tracked worse is rejected, in [0, 1].
    """

    attach_distance_m: float = ATTACH_DISTANCE_M
    grasp_region_tip_m: tuple = GRASP_REGION_TIP_M
    grasp_region_spacing_m: float = GRASP_REGION_SPACING_M
    residual_floor_m: float = RESIDUAL_FLOOR_M
    contact_window_s: float = CONTACT_WINDOW_S
    min_contact_quality: float = MIN_CONTACT_QUALITY

    def __post_init__(self):
        q = self.min_contact_quality
        if isinstance(q, bool) or not isinstance(q, (int, float)) or not 0 <= q <= 1:
            raise InputError(f"refine parameter min_contact_quality must lie in [0, 1], got {q!r}")
        for name in ("attach_distance_m", "grasp_region_spacing_m", "residual_floor_m", "contact_window_s"):
            check_number("RefineParams", name, getattr(self, name), positive=True)
        box = np.asarray(self.grasp_region_tip_m, dtype=float)
        if box.shape != (3, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 1] < box[:, 0]):
            raise InputError(f"grasp_region_tip_m must be ((x0, x1), (y0, y1), (z0, z1)) with lo <= hi [m], "
                             f"got {self.grasp_region_tip_m!r}")


@dataclass(frozen=True)
class RefineDecision:
    """What refinement did with one demonstration.

    Attributes:
        demo: the evidence's name.
        action: "attached" (to an existing element node), "created" (a new node at p_1) or
            "rejected" (contact quality below min_contact_quality: the graph is not changed).
        node_id: the element node that holds the demonstration now (None if rejected).
        parent_id: its parent object (None if rejected).
        distance_m: p_1 to the nearest point of the nearest element node before this
            demonstration [m] (inf when the graph had no element).
        centroid_distance_m: p_1 to that node's centroid [m] (the paper's measure; reported).
        nearest_id: that node, or None.
        articulation_type: the demonstration's estimated joint type, or None.
        contact_quality: best tracking quality at first contact, in [0, 1].
    """

    demo: str
    action: Action
    node_id: str | None
    parent_id: str | None
    distance_m: float
    centroid_distance_m: float
    nearest_id: str | None
    articulation_type: str | None
    contact_quality: float

    def as_dict(self) -> dict:
        d = asdict(self)
        for k in ("distance_m", "centroid_distance_m", "contact_quality"):
            d[k] = None if not math.isfinite(d[k]) else round(float(d[k]), 5)
        return d


@dataclass
class _Evidence:
    articulation: Articulation | None
    trajectory: Trajectory
    weight: float  # > 0; 0 for a prior that is a guess, not a demonstration
    order: int  # tie-break: earlier evidence wins


@dataclass
class _Pending:
    node_id: str
    created: bool
    evidence: list[_Evidence] = field(default_factory=list)
    n_new: int = 0


def refine_graph(graph: SceneGraph, demos: Sequence[DemonstrationEvidence], params: RefineParams = RefineParams(), *,
                 encoder: TextEncoder | None = None) -> tuple[SceneGraph, list[RefineDecision]]:
    """Ground demonstrations in the scene graph (paper IV-C): attach, or discover, one element per demonstration.

    For each demonstration in order: p_1 is its first-contact position
    (DemonstrationEvidence.first_contact); a contact tracked worse than
    ``params.min_contact_quality`` is rejected (reported, graph unchanged). Otherwise the
    element node nearest to p_1 (distance to its points, or to its first pose if it has none)
    within ``params.attach_distance_m`` receives it;
    otherwise a new element node is created at p_1 (point cloud: the grasped region of the
    tip frame at first contact), source "interaction", linked to the object whose points are
    nearest to p_1, labelled by its motion (DISCOVERED_LABELS, else "edge"). Later
    demonstrations of the same element find that node, so one element stays one node.

    Every node that received demonstrations then gets n_demonstrations += their count and one
    articulation fused from all its evidence (a prior articulation from earlier demonstrations
    counts n_demonstrations times): weight w = mean trajectory quality / max(residual,
    residual_floor)^2; type by total weight; axis direction and point by weighted mean; range
    and trajectory from the best-weighted demonstration (the one a robot would replay).

    Features: with ``encoder`` or the encoder named in ``graph.meta["feature_encoder"]``,
    every text feature is recomputed (artisg.features.embed_graph), so motions and new nodes
    are searchable; where the graph records an image encoder, only new nodes are embedded.

    Args:
        graph: the scene graph; not modified.
        demos: the demonstrations' evidence, world frame.
        params: RefineParams.
        encoder: text encoder; must be the one the graph was embedded with.

    Returns:
        (the refined graph, one RefineDecision per demonstration in order). The refined graph keeps the
        static graph's ``collision_world`` (the same object: it is immutable).

    Raises:
        InputError: a demonstration must create a node but the graph has no object with
            points; or ``encoder`` is not the graph's.
    """
    out = copy.deepcopy(graph).validate()
    # The scan's collision world is the static map, which demonstrations do not change; it is immutable, so the
    # refined graph shares it rather than copying the grid (CollisionWorld.__deepcopy__ returns it too).
    out.collision_world = graph.collision_world
    demos = list(demos)
    for d in demos:
        if not isinstance(d, DemonstrationEvidence):
            raise InputError(f"refine_graph takes DemonstrationEvidence items, got {type(d).__name__}")
    encoder = _graph_encoder(out, encoder)
    pending: dict[str, _Pending] = {}
    decisions: list[RefineDecision] = []
    for order, demo in enumerate(demos):
        contact, quality = demo.first_contact(params.contact_window_s)
        nearest, dist, cdist = _nearest_element(out, contact[:3])
        art = demo.articulation
        kind = None if art is None else art.type
        if quality < params.min_contact_quality:
            decisions.append(RefineDecision(demo.name, "rejected", None, None, dist, cdist, nearest, kind, quality))
            continue
        if nearest is not None and dist <= params.attach_distance_m:
            node, action = out.elements[nearest], "attached"
        else:
            node, action = _create_node(out, contact, params), "created"
            pending[node.id] = _Pending(node.id, created=True)
        if node.id not in pending:
            pending[node.id] = _Pending(node.id, created=False, evidence=_prior(node, params))
        entry = pending[node.id]
        entry.evidence.append(_Evidence(demo.articulation, demo.trajectory, _weight(demo.articulation,
                                        demo.trajectory, params), order))
        entry.n_new += 1
        decisions.append(RefineDecision(demo.name, action, node.id, node.parent_id, dist, cdist, nearest, kind,
                                        quality))
    for entry in pending.values():
        node = out.elements[entry.node_id]
        node.articulation, node.trajectory = _fuse(entry.evidence, node)
        node.n_demonstrations += entry.n_new
        if entry.created:
            node.label = _discovered_label(node, out)
    if demos and encoder is not None:
        _embed(out, encoder, [e.node_id for e in pending.values() if e.created])
    return out.validate(), decisions


def _graph_encoder(graph: SceneGraph, encoder: TextEncoder | None) -> TextEncoder | None:
    recorded = graph.meta.get("feature_encoder")
    if encoder is not None:
        if recorded is not None and recorded != encoder.name:
            raise InputError(f"the graph's features come from encoder {recorded!r}, not {encoder.name!r}; "
                             "refine with the graph's encoder")
        return encoder
    return None if recorded is None else get_encoder(recorded)


def _nearest_element(graph: SceneGraph, p: np.ndarray) -> tuple[str | None, float, float]:
    """The element node nearest to p (by its points, else its first pose), the distance, the centroid distance."""
    best, best_d = None, math.inf
    for el in graph.elements.values():
        if len(el.points):
            d = float(np.min(np.linalg.norm(el.points.astype(float) - p, axis=1)))
        elif el.trajectory is not None:
            d = float(np.linalg.norm(el.trajectory.positions[0] - p))
        else:
            continue
        if d < best_d:
            best, best_d = el.id, d
    if best is None:
        return None, math.inf, math.inf
    return best, best_d, float(np.linalg.norm(graph.elements[best].centroid - p))


def _nearest_object(graph: SceneGraph, p: np.ndarray) -> str:
    best, best_d = None, math.inf
    for obj in graph.objects.values():
        if not len(obj.points):
            continue
        d = float(np.min(np.linalg.norm(obj.points.astype(float) - p, axis=1)))
        if d < best_d:
            best, best_d = obj.id, d
    if best is None:
        raise InputError("a demonstration found no element node within reach and the graph has no object with "
                         "points to link a discovered element to")
    return best


def grasp_region(T_world_tip_pose: np.ndarray, params: RefineParams = RefineParams()) -> np.ndarray:
    """World points [m], shape (M, 3) float32, on a grid filling the grasped region of a tip pose.

    Args:
        T_world_tip_pose: [x, y, z, qx, qy, qz, qw] (quaternion xyzw, artisg.transforms order).
    """
    box = np.asarray(params.grasp_region_tip_m, dtype=float)
    s = params.grasp_region_spacing_m
    axes = [np.linspace(lo, hi, max(2, int(round((hi - lo) / s)) + 1)) for lo, hi in box]
    local = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    R = Rotation.from_quat(T_world_tip_pose[3:7]).as_matrix()
    return (local @ R.T + T_world_tip_pose[:3]).astype(np.float32)


def _create_node(graph: SceneGraph, contact: np.ndarray, params: RefineParams) -> ElementNode:
    parent = _nearest_object(graph, contact[:3])
    taken = set(graph.elements) | set(graph.objects)
    j = 0
    while f"{parent}/interaction_{j}" in taken:
        j += 1
    node = ElementNode(f"{parent}/interaction_{j}", DISCOVERED_DEFAULT_LABEL, parent,
                       points=grasp_region(contact, params), source="interaction")
    return graph.add_element(node)


def _weight(art: Articulation | None, traj: Trajectory, params: RefineParams) -> float:
    if art is None:
        return 0.0
    q = max(float(traj.quality.mean()), 1e-6)
    return q / max(art.residual, params.residual_floor_m) ** 2


def _prior(node: ElementNode, params: RefineParams) -> list[_Evidence]:
    """A node's earlier demonstrations as one piece of evidence; an undemonstrated articulation is a guess: none."""
    if node.articulation is None or node.trajectory is None or node.n_demonstrations == 0:
        return []
    w = node.n_demonstrations * _weight(node.articulation, node.trajectory, params)
    return [_Evidence(node.articulation, node.trajectory, w, -1)]


def _fuse(evidence: list[_Evidence], node: ElementNode) -> tuple[Articulation | None, Trajectory | None]:
    with_art = [e for e in evidence if e.articulation is not None]
    if not with_art:  # no estimate: keep what the node had, else the best-tracked trajectory
        best = max(evidence, key=lambda e: (float(e.trajectory.quality.mean()), -e.order))
        return node.articulation if node.n_demonstrations else None, node.trajectory or best.trajectory
    best = max(with_art, key=lambda e: (e.weight, -e.order))
    totals: dict[str, float] = {}
    for e in with_art:
        totals[e.articulation.type] = totals.get(e.articulation.type, 0.0) + e.weight
    kind = max(totals, key=lambda k: (totals[k], k == best.articulation.type))
    same = [e for e in with_art if e.articulation.type == kind]
    ref = max(same, key=lambda e: (e.weight, -e.order))
    w = np.array([e.weight for e in same])
    d_ref = ref.articulation.axis_direction
    dirs = np.array([np.sign(e.articulation.axis_direction @ d_ref or 1.0) * e.articulation.axis_direction
                     for e in same])
    d = (w[:, None] * dirs).sum(axis=0)
    d = d / np.linalg.norm(d)
    points = np.array([e.articulation.axis_point for e in same])
    if kind == "revolute":  # points anywhere on the axis: compare them in one plane across it
        points = points - ((points - ref.articulation.axis_point) @ d)[:, None] * d
    p = (w[:, None] * points).sum(axis=0) / w.sum()
    residual = math.sqrt(float((w * np.array([e.articulation.residual ** 2 for e in same])).sum() / w.sum()))
    return Articulation(kind, p, d, range=ref.articulation.range, residual=residual), ref.trajectory


def _discovered_label(node: ElementNode, graph: SceneGraph) -> str:
    motion = element_motion(node, graph.objects[node.parent_id])
    return DISCOVERED_LABELS.get(motion, DISCOVERED_DEFAULT_LABEL)


def _embed(graph: SceneGraph, encoder: TextEncoder, created: list[str]) -> None:
    if graph.meta.get("image_encoder") is None:
        embed_graph(graph, encoder)
        return
    if created:  # crop features cannot be recomputed here: embed the new nodes' text only
        texts = [element_text(graph.elements[i], graph.objects[graph.elements[i].parent_id]) for i in created]
        for node_id, f in zip(created, encoder.encode(texts)):
            graph.elements[node_id].feature = np.asarray(f, dtype=np.float32)


__all__ = ["ACTIONS", "ATTACH_DISTANCE_M", "CONTACT_WINDOW_S", "MIN_CONTACT_QUALITY", "DemonstrationEvidence", "RefineDecision", "RefineParams",
           "grasp_region", "refine_graph"]
