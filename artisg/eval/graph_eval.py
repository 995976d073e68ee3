"""Scene-graph evaluation against simulator ground truth: object matching and element recall/precision/F1.

True point sets are the back-projected pixels of each object's and element's geoms in
segmentation renders from the scan's own camera poses (true depth), so "visible" means
seen by this scan. Elements: both sides are voxelised at 1 cm; an element counts as found when a predicted
element shares at least one voxel with it (IoU > 0), matched one-to-one greedily by IoU.
Objects: matched one-to-one greedily by the F-score of the two point sets at a 3 cm
tolerance (precision: share of predicted points within 3 cm of the true ones; recall: the
converse), found at F >= 0.5. Only the evaluator reads ground truth.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from artisg.errors import InputError
from scipy.spatial import cKDTree

from artisg.graph.fusion import backproject, pixel_rays, voxel_downsample, voxel_keys
from artisg.memory import SceneGraph
from artisg.scan import Scan
from artisg.sim.records import closed_data
from artisg.sim.room import quat_from_matrix
from artisg.sim.sim_scene import SimScene
from robots.camera import R_MJCAM_CV

EVAL_VOXEL_M = 0.01  # element point sets are voxelised at this [m]
# Objects are compared by an F-score at a distance tolerance, not by voxel IoU: fused surfaces are
# a few cm thick under depth and pose noise, the true ones are not.
OBJECT_TOLERANCE_M = 0.03
OBJECT_FSCORE_MIN = 0.5  # an object is found when matched with at least this F-score
MIN_ELEMENT_PIXELS = 12  # a visible element needs this many (strided) pixels in the scan to count
PRINCIPAL_POINT_TOL_PX = 0.5
_EVAL_CAMERA = "artisg_eval/camera"


@dataclass(frozen=True)
class TruthPoints:
    """Ground-truth point sets as seen by a scan, world frame [m].

    Attributes:
        objects: object id -> (N, 3) points of all its geoms.
        elements: element id -> (N, 3) points, for visible elements seen in at least
            MIN_ELEMENT_PIXELS pixels.
        element_labels, element_parents: element id -> label / parent object id.
        object_labels: object id -> label.
        unseen_elements: ids of visible-flagged elements this scan never saw.
    """

    objects: dict[str, np.ndarray]
    elements: dict[str, np.ndarray]
    element_labels: dict[str, str]
    element_parents: dict[str, str]
    object_labels: dict[str, str]
    unseen_elements: tuple[str, ...]


@dataclass(frozen=True)
class GraphEvaluation:
    """Scores of one built graph.

    Attributes:
        n_true_objects, n_pred_objects, n_matched_objects: object counts; matched at F >= OBJECT_FSCORE_MIN.
        object_recall, object_precision: matched / true, matched / predicted.
        object_mean_fscore: mean point-set F-score of the matched objects.
        object_label_accuracy: share of matched objects with the true label.
        n_true_elements, n_pred_elements, n_matched_elements: element counts, matched at IoU > 0.
        element_recall, element_precision, element_f1.
        element_label_accuracy: share of matched elements with the true label.
        element_parent_accuracy: share of matched elements whose parent node is matched to the
            true parent object.
        per_label_recall: true label -> recall.
        missed: ids of true elements not matched; false_positives: ids of unmatched predictions.
        object_matches, element_matches: predicted node id -> matched true id.
    """

    n_true_objects: int
    n_pred_objects: int
    n_matched_objects: int
    object_recall: float
    object_precision: float
    object_mean_fscore: float
    object_label_accuracy: float
    n_true_elements: int
    n_pred_elements: int
    n_matched_elements: int
    element_recall: float
    element_precision: float
    element_f1: float
    element_label_accuracy: float
    element_parent_accuracy: float
    per_label_recall: dict[str, float]
    missed: tuple[str, ...]
    false_positives: tuple[str, ...]
    object_matches: dict[str, str]
    element_matches: dict[str, str]

    def as_dict(self) -> dict:
        return asdict(self)


def truth_points(scene: SimScene, scan: Scan, *, stride: int = 2) -> TruthPoints:
    """Render segmentation and depth from every scan pose and back-project each object's and element's pixels.

    Raises:
        InputError: if the scan's intrinsics are not a centred square-pixel pinhole (what MuJoCo renders).
    """
    K = scan.intrinsics
    if abs(K.fx - K.fy) > 1e-6 * K.fx or abs(K.cx - (K.width - 1) / 2) > PRINCIPAL_POINT_TOL_PX or \
            abs(K.cy - (K.height - 1) / 2) > PRINCIPAL_POINT_TOL_PX:
        raise InputError(f"the evaluator renders centred square-pixel cameras; scan intrinsics are {K}")
    spec = scene.spec.copy()
    fovy = float(np.degrees(2 * np.arctan(K.height / (2 * K.fy))))
    spec.worldbody.add_camera(name=_EVAL_CAMERA, pos=[0, 0, 0], quat=[1, 0, 0, 0], fovy=fovy)
    model = spec.compile()
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), K.width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), K.height)
    data = closed_data(model, scene.records)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, _EVAL_CAMERA)
    geom_owner: dict[int, str] = {}
    geom_element: dict[int, str] = {}
    for obj in scene.truth.objects:
        for g in obj.geom_names:
            geom_owner[model.geom(g).id] = obj.id
        for el in obj.elements:
            if el.visible:
                for g in el.geom_names:
                    geom_element[model.geom(g).id] = el.id
    owner_of = np.full(model.ngeom + 1, -1, np.int64)
    object_ids = [o.id for o in scene.truth.objects]
    for gid, oid in geom_owner.items():
        owner_of[gid] = object_ids.index(oid)
    element_ids = sorted(set(geom_element.values()))
    element_of = np.full(model.ngeom + 1, -1, np.int64)
    for gid, eid in geom_element.items():
        element_of[gid] = element_ids.index(eid)
    rays = pixel_rays(K)[::stride, ::stride]
    obj_parts: list[list[np.ndarray]] = [[] for _ in object_ids]
    el_parts: list[list[np.ndarray]] = [[] for _ in element_ids]
    with mujoco.Renderer(model, height=K.height, width=K.width) as renderer:
        for frame in scan.frames:
            T = frame.T_world_cam
            model.cam_pos[cam] = T[:3, 3]
            model.cam_quat[cam] = quat_from_matrix(T[:3, :3] @ R_MJCAM_CV)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, camera=cam)
            renderer.enable_depth_rendering()
            depth = renderer.render()[::stride, ::stride].astype(np.float32)
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            seg = renderer.render()[::stride, ::stride]
            renderer.disable_segmentation_rendering()
            is_geom = (seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[:, :, 0] >= 0)
            gid = np.where(is_geom, seg[:, :, 0], model.ngeom)
            points, flat = backproject(depth, rays, T, is_geom)
            owner = owner_of[gid.reshape(-1)[flat]]
            element = element_of[gid.reshape(-1)[flat]]
            for i in np.unique(owner[owner >= 0]):
                obj_parts[i].append(points[owner == i])
            for j in np.unique(element[element >= 0]):
                el_parts[j].append(points[element == j])
    objects = {oid: np.concatenate(p) if p else np.zeros((0, 3), np.float32) for oid, p in zip(object_ids, obj_parts)}
    elements, unseen = {}, []
    for eid, parts in zip(element_ids, el_parts):
        n = sum(len(p) for p in parts)
        if n >= MIN_ELEMENT_PIXELS:
            elements[eid] = np.concatenate(parts)
        else:
            unseen.append(eid)
    truth = scene.truth
    return TruthPoints(
        objects=objects, elements=elements,
        element_labels={e.id: e.label for e in truth.elements},
        element_parents={e.id: e.object_id for e in truth.elements},
        object_labels={o.id: o.label for o in truth.objects},
        unseen_elements=tuple(unseen),
    )


def _keysets(clouds: dict[str, np.ndarray], voxel_m: float) -> dict[str, set]:
    return {k: set(np.unique(voxel_keys(p, voxel_m)).tolist()) if len(p) else set() for k, p in clouds.items()}


def _greedy_match(pred: dict[str, set], true: dict[str, set], min_iou: float, strict: bool) -> dict[str, tuple[str, float]]:
    """One-to-one matches pred id -> (true id, IoU), greedily by decreasing IoU; IoU > min_iou if strict else >=."""
    index: dict[int, list[str]] = {}
    for tid, keys in true.items():
        for key in keys:
            index.setdefault(key, []).append(tid)
    candidates = []
    for pid, keys in pred.items():
        inter: dict[str, int] = {}
        for key in keys:
            for tid in index.get(key, ()):
                inter[tid] = inter.get(tid, 0) + 1
        for tid, n in inter.items():
            iou = n / (len(keys) + len(true[tid]) - n)
            if iou > min_iou or (not strict and iou >= min_iou):
                candidates.append((iou, pid, tid))
    matches: dict[str, tuple[str, float]] = {}
    used: set[str] = set()
    for iou, pid, tid in sorted(candidates, key=lambda c: (-c[0], c[1], c[2])):
        if pid in matches or tid in used:
            continue
        matches[pid] = (tid, iou)
        used.add(tid)
    return matches


def _object_matches(graph: SceneGraph, truth: TruthPoints, tol_m: float) -> tuple[dict[str, tuple[str, float]], int]:
    """One-to-one object matches pred id -> (true id, F-score) greedily by F-score >= OBJECT_FSCORE_MIN,
    and the number of true objects seen by the scan."""
    true_sets = {k: voxel_downsample(p, tol_m / 3) for k, p in truth.objects.items() if len(p)}
    trees = {k: cKDTree(p) for k, p in true_sets.items()}
    candidates = []
    for obj in graph.objects.values():
        pred = voxel_downsample(obj.points, tol_m / 3)
        if not len(pred):
            continue
        pred_tree = cKDTree(pred)
        for tid, tree in trees.items():
            precision = float(np.isfinite(tree.query(pred, distance_upper_bound=tol_m)[0]).mean())
            if precision == 0:
                continue
            recall = float(np.isfinite(pred_tree.query(true_sets[tid], distance_upper_bound=tol_m)[0]).mean())
            f = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
            if f >= OBJECT_FSCORE_MIN:
                candidates.append((f, obj.id, tid))
    matches: dict[str, tuple[str, float]] = {}
    used: set[str] = set()
    for f, pid, tid in sorted(candidates, key=lambda c: (-c[0], c[1], c[2])):
        if pid not in matches and tid not in used:
            matches[pid] = (tid, f)
            used.add(tid)
    return matches, len(true_sets)


def evaluate_graph(graph: SceneGraph, truth: TruthPoints, *, voxel_m: float = EVAL_VOXEL_M,
                   object_tolerance_m: float = OBJECT_TOLERANCE_M) -> GraphEvaluation:
    """Compare a built graph with the ground truth seen by its scan (see module docstring)."""
    obj_matches, n_true_obj = _object_matches(graph, truth, object_tolerance_m)
    n_pred_obj = len(graph.objects)
    pred_el = _keysets({e.id: e.points for e in graph.elements.values() if len(e.points)}, voxel_m)
    true_el = _keysets(truth.elements, voxel_m)
    el_matches = _greedy_match(pred_el, true_el, 0.0, strict=True)
    obj_of_true = {tid: pid for pid, (tid, _) in obj_matches.items()}
    n_obj_m, n_el_m = len(obj_matches), len(el_matches)
    label_ok = sum(graph.objects[p].label == truth.object_labels[t] for p, (t, _) in obj_matches.items())
    el_label_ok = sum(graph.elements[p].label == truth.element_labels[t] for p, (t, _) in el_matches.items())
    parent_ok = sum(obj_of_true.get(truth.element_parents[t]) == graph.elements[p].parent_id
                    for p, (t, _) in el_matches.items())
    recall = n_el_m / len(true_el) if true_el else 1.0
    precision = n_el_m / len(pred_el) if pred_el else 1.0
    f1 = 2 * recall * precision / (recall + precision) if recall + precision > 0 else 0.0
    matched_true = {t for t, _ in el_matches.values()}
    per_label: dict[str, list[int]] = {}
    for tid in true_el:
        per_label.setdefault(truth.element_labels[tid], []).append(int(tid in matched_true))
    return GraphEvaluation(
        n_true_objects=n_true_obj, n_pred_objects=n_pred_obj, n_matched_objects=n_obj_m,
        object_recall=n_obj_m / n_true_obj if n_true_obj else 1.0,
        object_precision=n_obj_m / n_pred_obj if n_pred_obj else 1.0,
        object_mean_fscore=float(np.mean([f for _, f in obj_matches.values()])) if obj_matches else 0.0,
        object_label_accuracy=label_ok / n_obj_m if n_obj_m else 0.0,
        n_true_elements=len(true_el), n_pred_elements=len(pred_el), n_matched_elements=n_el_m,
        element_recall=recall, element_precision=precision, element_f1=f1,
        element_label_accuracy=el_label_ok / n_el_m if n_el_m else 0.0,
        element_parent_accuracy=parent_ok / n_el_m if n_el_m else 0.0,
        per_label_recall={lab: float(np.mean(v)) for lab, v in sorted(per_label.items())},
        missed=tuple(sorted(set(true_el) - matched_true)),
        false_positives=tuple(sorted(set(pred_el) - set(el_matches))),
        object_matches={p: t for p, (t, _) in obj_matches.items()},
        element_matches={p: t for p, (t, _) in el_matches.items()},
    )
