"""Functional scene graph initialisation from a posed RGB-D scan (paper IV-A): objects, top-k frames, elements,
and the scene's collision world (docs/collision_world.md)."""

from __future__ import annotations

import re
import time
from dataclasses import asdict, dataclass, field
from typing import Protocol, Sequence

import cv2
import numpy as np

from artisg.errors import InputError, TaskFailedError
from artisg.graph.collision_world import CollisionWorldParams, build_collision_world
from artisg.graph.denoise import DenoiseParams, denoise_instance
from artisg.graph.element_detector import ELEMENT_LABELS, DepthRegionDetector, ElementDetector
from artisg.graph.element_fusion import ElementFusionParams, ElementObservation, FusedElement, fuse_observations
from artisg.graph.frame_selection import (REFERENCE_RANGE_M, SELECTIONS, FrameView, contribution, select_views,
                                          visible_points)
from artisg.graph.fusion import VoxelFuser, backproject, depth_gap_borders, pixel_rays, voxel_downsample
from artisg.graph.segmenter import GeometricSegmenter, InstanceSegmenter, LabelReadingSegmenter
from artisg.memory import ElementNode, ObjectNode, SceneGraph
from artisg.progress import progress as progress_bar
from artisg.registration.anchor_pose import AnchorNotFound, anchor_sightings, locate_anchor
from artisg.scan import Scan
from artisg.scan.folder import ScanError
from robots.camera import PinholeIntrinsics


class NoObjectsError(ScanError, TaskFailedError):
    """The scan is well formed but shows no object the segmenter keeps (all-zero depth, an empty room)."""


class CropEncoder(Protocol):
    """What the builder needs from an open-vocabulary image encoder (optional)."""

    name: str

    def encode_images(self, images_rgb: Sequence[np.ndarray]) -> np.ndarray:
        """Features (n, D) of n RGB crops (H_i, W_i, 3) uint8."""


@dataclass(frozen=True)
class BuildParams:
    """Parameters of the graph build besides segmenter, detector and frame selection.

    Attributes:
        fusion_voxel_m: voxel of the fused scene cloud [m].
        pixel_stride: every stride-th pixel (both axes) is back-projected into the scene cloud
            and used for frame scores.
        max_depth_m: depth readings beyond this are ignored in the fused cloud [m] (noise grows
            with z^2).
        edge_jump_m: a thin line of the (strided) depth image this much deeper than both its sides
            is a gap between objects; the fused cloud counts, per voxel, hits that border one (for
            segmenters that use them, see fusion.depth_gap_borders) [m].
        object_voxel_m: voxel of object node point clouds [m].
        denoise: DBSCAN outlier removal per instance.
        score_points: object points projected per frame for its contribution score (a seeded
            subsample; the score is a share, so this only sets its resolution).
        reference_range_m: visible points beyond this range count (range / z)^2 in the score
            (see frame_selection.contribution) [m]; None gives the paper's plain visibility share.
        min_view_separation_m: top-k frames are at least this far apart (camera centres) [m].
        crop_margin_px: margin added around the box of the projected object points [px].
        footprint_close_m: the object's visible projected points, closed with a disk of this
            radius [m], mask the crop's depth (fills the holes an element's own occlusion leaves).
        prompts: element labels to look for.
        fusion: merging element observations across views.
        collision_world: how the scan is carved into the graph's collision world (everything the scan saw,
            objects or not; docs/collision_world.md), or None to build none.
    """

    fusion_voxel_m: float = 0.01
    pixel_stride: int = 2
    max_depth_m: float = 3.5
    edge_jump_m: float = 0.03
    object_voxel_m: float = 0.01
    denoise: DenoiseParams = field(default_factory=DenoiseParams)
    score_points: int = 4000
    reference_range_m: float | None = REFERENCE_RANGE_M
    min_view_separation_m: float = 0.15
    crop_margin_px: int = 6
    footprint_close_m: float = 0.03
    prompts: tuple[str, ...] = ELEMENT_LABELS
    fusion: ElementFusionParams = field(default_factory=ElementFusionParams)
    collision_world: CollisionWorldParams | None = field(default_factory=CollisionWorldParams)

    def __post_init__(self):
        for name in ("fusion_voxel_m", "max_depth_m", "object_voxel_m", "footprint_close_m"):
            if not getattr(self, name) > 0:
                raise InputError(f"BuildParams.{name} must be > 0 [m], got {getattr(self, name)}")
        if int(self.pixel_stride) < 1 or int(self.score_points) < 1 or int(self.crop_margin_px) < 0:
            raise InputError("BuildParams: pixel_stride and score_points must be >= 1, crop_margin_px >= 0")
        if not self.prompts:
            raise InputError("BuildParams.prompts must name at least one element label")
        if self.collision_world is not None and not isinstance(self.collision_world, CollisionWorldParams):
            raise InputError(f"BuildParams.collision_world must be CollisionWorldParams or None, got "
                             f"{type(self.collision_world).__name__}")


def build_graph(scan: Scan, *, segmenter: InstanceSegmenter | None = None, detector: ElementDetector | None = None,
                k: int = 5, selection: str = "topk", rng: np.random.Generator | None = None,
                encoder: CropEncoder | None = None, params: BuildParams = BuildParams(),
                progress: bool = True) -> SceneGraph:
    """Build the functional scene graph of a scan: object nodes, element nodes and their edges.

    1. Fuse all frames into a voxel cloud; split it into instances (`segmenter`); DBSCAN-denoise
       each into an object node.
    2. Score every frame for every object (share of its points visible, far views discounted:
       see frame_selection.contribution) and keep k frames ("topk", or "random" for the
       ablation, drawn with `rng`).
    3. Crop each kept frame to the object, detect elements (`detector`), lift the masks to 3D
       and merge them across views; an element's parent is the object whose crop it came from.
    4. Carve the scan's depths into the collision world (`params.collision_world`; skipped when None):
       occupied, free and unknown voxels of everything the scan saw (artisg.graph.collision_world).

    Args:
        scan: a loaded scan.
        segmenter: default LabelReadingSegmenter if the scan has instance images, else GeometricSegmenter.
        detector: default DepthRegionDetector.
        k: frames per object.
        selection: "topk" or "random".
        rng: seeded generator for "random" selection (unused by "topk").
        encoder: optional image encoder; node features are then the contribution-weighted mean
            of its crop features (paper IV-A), else empty.
        params: the remaining parameters.
        progress: draw progress bars on stderr.

    Returns:
        A validated SceneGraph with at least one object and its ``collision_world``; ``meta`` records the
        settings, per-stage times [s] and the world's grid and voxel-state shares (``meta["collision_world"]``;
        where the scan cannot be carved, e.g. it spans more voxels than a world may have, the graph has no
        world and that entry says why).

    Raises:
        ScanError: the scan gives no object (no depth readings, or none the segmenter keeps): a graph
            without objects is a failed build, not a memory to save.
    """
    if selection not in SELECTIONS:
        raise InputError(f"frame selection {selection!r} is not one of {', '.join(SELECTIONS)}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise InputError(f"k must be an integer >= 1, got {k!r}")
    if selection == "random" and rng is None:
        raise InputError("random frame selection needs a seeded rng (np.random.Generator)")
    segmenter = segmenter or (LabelReadingSegmenter() if scan.has_instances else GeometricSegmenter())
    if segmenter.reads_instances and not scan.has_instances:
        raise ScanError(scan.root, f"the {segmenter.name!r} segmenter reads the scan's instance images and this "
                                   "scan has none; use the geometric segmenter")
    detector = detector or DepthRegionDetector()
    rng_scores = np.random.default_rng(0)
    timing: dict[str, float] = {}
    K = scan.intrinsics
    s = int(params.pixel_stride)
    K_small = PinholeIntrinsics(len(range(0, K.width, s)), len(range(0, K.height, s)), K.fx / s, K.fy / s,
                                K.cx / s, K.cy / s)

    # 1. Fusion, segmentation, denoising.
    t0 = time.perf_counter()
    rays_small = pixel_rays(K_small)
    fuser = VoxelFuser(params.fusion_voxel_m)
    small_depths: list[np.ndarray] = []
    use_ids = segmenter.reads_instances and scan.has_instances
    use_edges = segmenter.reads_depth_edges
    n_points = 0
    for frame in progress_bar(scan.frames, label="fuse    ", enabled=progress):
        depth = frame.depth_m()[::s, ::s]
        small_depths.append(depth.astype(np.float16))
        keep = depth <= params.max_depth_m
        if use_ids:  # pixels the instance segmenter gave to no object are of no use to it
            ids_image = frame.instances()[::s, ::s]
            keep &= ids_image > 0
        points, flat = backproject(depth, rays_small, frame.T_world_cam, keep)
        n_points += len(points)
        edges = depth_gap_borders(depth, params.edge_jump_m).reshape(-1)[flat] if use_edges else None
        fuser.add(points, ids_image.reshape(-1)[flat] if use_ids else None, edges)
    cloud = fuser.finish()
    timing["fuse"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    instances = segmenter.segment(scan, cloud)
    timing["segment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    graph = SceneGraph(meta={
        "builder": {"k": int(k), "selection": selection, "segmenter": segmenter.name, "detector": detector.name,
                    "prompts": list(params.prompts), "params": _jsonable(asdict(params))},
        "scan": str(scan.root), "scan_source": scan.source, "n_frames": len(scan),
    })
    object_points: list[np.ndarray] = []
    counts: dict[str, int] = {}
    for inst in instances:
        points = voxel_downsample(inst.points_world, params.object_voxel_m)
        points = points[denoise_instance(points, params.denoise)]
        if len(points) == 0:
            continue
        base = _slug(inst.label)
        node_id = f"{base}_{counts.get(base, 0)}"
        counts[base] = counts.get(base, 0) + 1
        graph.add_object(ObjectNode(node_id, inst.label, points=points))
        object_points.append(points)
    object_ids = list(graph.objects)
    timing["denoise"] = time.perf_counter() - t0
    if not object_ids:
        where = f"within {params.max_depth_m} m" + (" and on an instance" if use_ids else "")
        raise NoObjectsError(scan.root, f"no object found: {n_points} depth readings ({where}) in {len(scan)} frames "
                                   f"gave no object the {segmenter.name!r} segmenter keeps; a scene graph needs one")

    # 2. Frame selection.
    t0 = time.perf_counter()
    chosen: list[list[FrameView]] = []
    camera_positions = np.array([f.T_world_cam[:3, 3] for f in scan.frames])
    for points in object_points:
        sub = points if len(points) <= params.score_points else points[
            rng_scores.choice(len(points), params.score_points, replace=False)]
        views = [contribution(sub, small_depths[t], f.T_world_cam, K_small, t, params.reference_range_m)
                 for t, f in enumerate(scan.frames)]
        chosen.append(select_views(views, int(k), selection, rng, camera_positions, params.min_view_separation_m))
    del small_depths
    timing["select"] = time.perf_counter() - t0

    # 3. Elements in the crops of the chosen frames.
    t0 = time.perf_counter()
    rays = pixel_rays(K)
    by_frame: dict[int, list[tuple[int, FrameView]]] = {}
    for i, views in enumerate(chosen):
        for view in views:
            by_frame.setdefault(view.frame, []).append((i, view))
    observations: list[ElementObservation] = []
    object_crops: dict[int, list[tuple[np.ndarray, float]]] = {i: [] for i in range(len(object_points))}
    for t in progress_bar(sorted(by_frame), label="elements", enabled=progress):
        frame = scan.frames[t]
        depth = frame.depth_m()
        color = frame.color()
        for i, view in by_frame[t]:
            crop = _crop(object_points[i], depth, frame.T_world_cam, K, view, s, params)
            if crop is None:
                continue
            (u0, v0, u1, v1), crop_depth = crop
            crop_K = PinholeIntrinsics(u1 - u0, v1 - v0, K.fx, K.fy, K.cx - u0, K.cy - v0)
            crop_rgb = color[v0:v1, u0:u1]
            if encoder is not None:
                object_crops[i].append((crop_rgb, view.score))
            for found in detector.detect(crop_rgb, crop_depth, params.prompts, crop_K):
                mask = np.zeros(depth.shape, bool)
                mask[v0:v1, u0:u1] = found.mask & np.isfinite(crop_depth)
                points, _ = backproject(depth, rays, frame.T_world_cam, mask)
                ys, xs = np.nonzero(mask)
                if len(points) == 0:
                    continue
                observations.append(ElementObservation(
                    i, t, found.label, float(found.score), points, view.score,
                    (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)))
    timing["detect"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    elements = fuse_observations(observations, {i: len(v) for i, v in enumerate(chosen)}, params.fusion)
    per_label: dict[tuple[int, str], int] = {}
    element_nodes: list[tuple[ElementNode, FusedElement]] = []
    for e in elements:
        key = (e.object_index, _slug(e.label))
        j = per_label.get(key, 0)
        per_label[key] = j + 1
        parent = object_ids[e.object_index]
        node = ElementNode(f"{parent}/{key[1]}_{j}", e.label, parent, points=e.points_world)
        element_nodes.append((node, e))
    timing["fuse_elements"] = time.perf_counter() - t0

    if encoder is not None:
        t0 = time.perf_counter()
        _encode(graph, element_nodes, object_crops, encoder, scan)
        timing["encode"] = time.perf_counter() - t0
    for node, _ in element_nodes:
        graph.add_element(node)
    graph.meta["selected_frames"] = {object_ids[i]: [v.frame for v in views] for i, views in enumerate(chosen)}
    if scan.anchor is not None:
        t0 = time.perf_counter()
        graph.meta["anchor"] = scan_anchor_meta(scan, progress=progress)
        timing["anchor"] = time.perf_counter() - t0
    if params.collision_world is not None:
        t0 = time.perf_counter()
        graph.collision_world, graph.meta["collision_world"] = _collision_world(scan, params.collision_world)
        timing["collision_world"] = time.perf_counter() - t0
    graph.meta["timing_s"] = {name: round(v, 4) for name, v in timing.items()}
    return graph.validate()


# Voxel-state shares in meta are rounded to this many digits (one voxel in a million).
_FRACTION_DIGITS = 6


def _collision_world(scan: Scan, params: CollisionWorldParams):
    """(the scan's collision world or None, its meta entry: the parameters, grid and voxel-state shares, or
    why the scan could not be carved)."""
    entry = {"params": asdict(params)}
    try:
        world = build_collision_world(scan, params)
    except InputError as exc:  # a scan too large for a world (or without readings): the graph still holds
        return None, {**entry, "error": str(exc)}
    entry.update(shape=list(world.shape), origin_m=world.origin_m.tolist(), voxel_size_m=world.voxel_size_m,
                 fractions={k: round(v, _FRACTION_DIGITS) for k, v in world.fractions().items()})
    return world, entry


def scan_anchor_meta(scan, progress: bool = False) -> dict:
    """The room's anchor marker located in `scan` (the graph's world frame), as graph metadata:
    ``{"marker": {...}, "T_world_anchor": [16], "rms_px", ...}``, or ``{"marker": {...}, "error": "..."}``
    when the scan does not see it well enough (demos then cannot be registered through it)."""
    frames = progress_bar(scan.frames, label="anchor  ", enabled=progress)
    sightings = anchor_sightings((f.color() for f in frames), scan.anchor,
                                 depth_of=lambda k: scan.frames[k].depth_m(), intrinsics=scan.intrinsics)
    try:
        obs = locate_anchor(sightings, np.array([f.T_world_cam for f in scan.frames]), scan.intrinsics, scan.anchor)
    except AnchorNotFound as exc:
        return {"marker": scan.anchor.as_dict(), "error": str(exc)}
    return {"marker": scan.anchor.as_dict(), **obs.as_dict()}


def _crop(points_world: np.ndarray, depth_m: np.ndarray, T_world_cam: np.ndarray, K: PinholeIntrinsics,
          view: FrameView, stride: int, params: BuildParams):
    """((u0, v0, u1, v1), crop depth with NaN outside the object's footprint), or None if it has no pixels."""
    h, w = depth_m.shape
    m = params.crop_margin_px
    u0, v0, u1, v1 = view.bbox_px
    u0, v0 = max(0, u0 * stride - m), max(0, v0 * stride - m)
    u1, v1 = min(w, u1 * stride + m), min(h, v1 * stride + m)
    ok, u, v = visible_points(points_world, depth_m, T_world_cam, K)
    ok &= (u >= u0) & (u < u1) & (v >= v0) & (v < v1)
    if u1 - u0 < 4 or v1 - v0 < 4 or ok.sum() < 10:
        return None
    footprint = np.zeros((v1 - v0, u1 - u0), np.uint8)
    footprint[v[ok] - v0, u[ok] - u0] = 1
    z = float(np.median(depth_m[v[ok], u[ok]]))
    r = max(1, int(round(params.footprint_close_m * K.fx / z)))
    footprint = cv2.morphologyEx(footprint, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                                                     (2 * r + 1,) * 2))
    crop_depth = np.where(footprint > 0, depth_m[v0:v1, u0:u1], np.nan).astype(np.float32)
    return (u0, v0, u1, v1), crop_depth


def _encode(graph: SceneGraph, element_nodes, object_crops, encoder: CropEncoder, scan: Scan) -> None:
    """Contribution-weighted mean features of the object crops and of the element boxes (paper IV-A)."""
    for i, node in enumerate(graph.objects.values()):
        crops = object_crops.get(i, [])
        if crops:
            node.feature = _weighted_mean(encoder.encode_images([c for c, _ in crops]), [w for _, w in crops])
    for node, fused in element_nodes:
        images, weights = [], []
        for obs in fused.observations:
            u0, v0, u1, v1 = obs.bbox_px
            pad = max(8, (u1 - u0) // 2, (v1 - v0) // 2)
            color = scan.frames[obs.frame].color()
            images.append(color[max(0, v0 - pad):v1 + pad, max(0, u0 - pad):u1 + pad])
            weights.append(obs.view_score * obs.score)
        node.feature = _weighted_mean(encoder.encode_images(images), weights)


def _weighted_mean(features: np.ndarray, weights) -> np.ndarray:
    w = np.asarray(weights, np.float64)
    w = w / w.sum() if w.sum() > 0 else np.full(len(w), 1.0 / len(w))
    return (np.asarray(features, np.float64) * w[:, None]).sum(axis=0).astype(np.float32)


# An object id's label part, at most this long: its element ids ("<object>/<label>_<n>") stay within 128.
MAX_SLUG_CHARS = 64


def _slug(label: str) -> str:
    """A node-id-safe version of a label: "wall cabinet" -> "wall_cabinet", cut to MAX_SLUG_CHARS."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label.strip()).strip("_")[:MAX_SLUG_CHARS] or "object"


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value
