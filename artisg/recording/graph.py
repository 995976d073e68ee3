"""Scene-graph recording: object and element nodes, edges, articulation axes, demonstrated trajectories, top-k frames.

Entities (static: the graph is one state, not a sequence), for the default root "graph" (another root,
e.g. "graph_built" for the graph before refinement, replaces "graph" in every path):
    world/graph/objects/<object id>     Points3D, one palette colour per object (sorted ids)
    world/graph/elements/<element id>   Points3D coloured by label kind; Boxes3D around it (white for source
                                        "interaction": discovered by a demonstration, not seen in the scan)
    world/graph/labels                  Points3D at node centroids with their "id [label]" text
    world/graph/edges                   LineStrips3D element centroid -> parent object centroid
    world/graph/axes                    Arrows3D per articulation (AXIS_LENGTH_M long, from the axis point)
    world/graph/trajectories            LineStrips3D of the demonstrated tip positions
    world/graph/topk/<object id>        Points3D at the camera centres of the object's top-k frames (with a scan)
    graph/topk                          TextLog on the `frame` timeline at each selected frame (with a scan)
    graph/summary                       TextDocument
    world/graph/collision/...           the memory's collision world, where it has one (artisg.recording.world:
    graph/collision                     occupied voxels, the unknown frontier, a TextDocument)
"""

from __future__ import annotations

import numpy as np

from artisg.memory import SceneGraph
from artisg.recording.palette import INTERACTION_COLOR, JOINT_TYPE_COLORS, indexed_color, label_color
from artisg.recording.recorder import FRAME, Recorder, entity

AXIS_LENGTH_M = 0.3
OBJECT_POINT_RADIUS_M = 0.005
ELEMENT_POINT_RADIUS_M = 0.008
ELEMENT_BOX_MIN_M = 0.03  # boxes of elements without points (interaction-only) or flat ones get this size [m]
MAX_POINTS_PER_NODE = 20000  # larger clouds are strided down (deterministically) for the recording


def _strided(points: np.ndarray) -> np.ndarray:
    if len(points) <= MAX_POINTS_PER_NODE:
        return points
    return points[:: int(np.ceil(len(points) / MAX_POINTS_PER_NODE))]


def record_graph(recorder: Recorder, graph: SceneGraph, *, scan=None, root: str = "graph",
                 collision_world: bool = True) -> None:
    """Record `graph` (static entities, listed in the module docstring).

    Args:
        recorder: where to log; returns at once when disabled.
        graph: a validated scene graph.
        scan: the artisg.scan.Scan it was built from, to mark each object's top-k frames
            (graph.meta["selected_frames"]); optional.
        root: the entity name of the graph: world/<root>/... and <root>/summary (one plain name).
        collision_world: also record the graph's collision world (artisg.recording.world.record_collision_world;
            a recording logs one world object once).
    """
    if not recorder.enabled:
        return
    if not root or "/" in root:
        raise ValueError(f"record_graph root must be one plain entity name, got {root!r}")
    rr = recorder.rr
    w = f"world/{root}"
    centroids: dict[str, np.ndarray] = {}
    label_pos, label_text, label_col = [], [], []
    for i, oid in enumerate(sorted(graph.objects)):
        obj = graph.objects[oid]
        color = indexed_color(i)
        if len(obj.points):
            recorder.log(entity(f"{w}/objects", oid),
                         rr.Points3D(_strided(obj.points), colors=color, radii=OBJECT_POINT_RADIUS_M), static=True)
            centroids[oid] = obj.centroid
            label_pos.append(centroids[oid])
            label_text.append(f"{oid} [{obj.label}]")
            label_col.append(color)
    edges, edge_col = [], []
    axes_o, axes_v, axes_col, axes_lab = [], [], [], []
    trajs, traj_col, traj_lab = [], [], []
    for eid in sorted(graph.elements):
        el = graph.elements[eid]
        color = label_color(el.label)
        path = entity(f"{w}/elements", eid)
        if len(el.points):
            recorder.log(path, rr.Points3D(_strided(el.points), colors=color, radii=ELEMENT_POINT_RADIUS_M),
                         static=True)
            lo, hi = el.points.min(axis=0), el.points.max(axis=0)
            centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, ELEMENT_BOX_MIN_M / 2)
        elif el.trajectory is not None:
            centre, half = el.centroid, np.full(3, ELEMENT_BOX_MIN_M / 2)
        else:
            continue
        seen = el.source == "seen"
        recorder.log(path, rr.Boxes3D(centers=[centre], half_sizes=[half],
                                      colors=[color if seen else INTERACTION_COLOR],
                                      radii=0.002 if seen else 0.004), static=True)
        centroids[eid] = np.asarray(centre, dtype=float)
        label_pos.append(centroids[eid])
        label_text.append(f"{eid} [{el.label}]" + ("" if seen else " (interaction)"))
        label_col.append(color)
        if el.parent_id in centroids:
            edges.append([centroids[eid], centroids[el.parent_id]])
            edge_col.append(color)
        if el.articulation is not None:
            a = el.articulation
            axes_o.append(a.axis_point)
            axes_v.append(a.axis_direction * AXIS_LENGTH_M)
            axes_col.append(JOINT_TYPE_COLORS[a.type])
            unit = "rad" if a.type == "revolute" else "m"
            axes_lab.append(f"{eid}: {a.type} {a.range:.3f} {unit}")
        if el.trajectory is not None:
            trajs.append(el.trajectory.positions)
            traj_col.append(color)
            traj_lab.append(f"{eid} demo ({len(el.trajectory)} poses, {el.trajectory.duration:.1f} s)")
    if label_pos:
        recorder.log(f"{w}/labels", rr.Points3D(label_pos, labels=label_text, colors=label_col, radii=0.01,
                                                       show_labels=True), static=True)
    if edges:
        recorder.log(f"{w}/edges", rr.LineStrips3D(edges, colors=edge_col, radii=0.002), static=True)
    if axes_o:
        recorder.log(f"{w}/axes", rr.Arrows3D(origins=axes_o, vectors=axes_v, colors=axes_col,
                                                     labels=axes_lab, radii=0.006), static=True)
    if trajs:
        recorder.log(f"{w}/trajectories", rr.LineStrips3D(trajs, colors=traj_col, labels=traj_lab,
                                                                 radii=0.004), static=True)
    if scan is not None:
        _record_topk(recorder, graph, scan, root)
    if collision_world and graph.collision_world is not None:
        from artisg.recording.world import record_collision_world

        record_collision_world(recorder, graph.collision_world, root=root)
    recorder.log(f"{root}/summary", rr.TextDocument(graph.summary()), static=True)


def _record_topk(recorder: Recorder, graph: SceneGraph, scan, root: str) -> None:
    rr = recorder.rr
    selected = graph.meta.get("selected_frames") or {}
    by_frame: dict[int, list[str]] = {}
    for i, oid in enumerate(sorted(graph.objects)):
        frames = [int(k) for k in selected.get(oid, []) if 0 <= int(k) < len(scan)]
        if not frames:
            continue
        centres = [scan.frames[k].T_world_cam[:3, 3] for k in frames]
        recorder.log(entity(f"world/{root}/topk", oid),
                     rr.Points3D(centres, colors=indexed_color(i), radii=0.02,
                                 labels=[f"{oid} top-{j + 1}: frame {k}" for j, k in enumerate(frames)]), static=True)
        for k in frames:
            by_frame.setdefault(k, []).append(oid)
    for k in sorted(by_frame):
        recorder.set_time(FRAME, sequence=k)
        recorder.log(f"{root}/topk", rr.TextLog(f"frame {k}: top-k frame of {', '.join(by_frame[k])}"))
    recorder.reset_time()
