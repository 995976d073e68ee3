"""Refinement recording (``artisg refine``, ``artisg memory``): each demonstration's tracked path and what became of it.

Entities (static, world frame, metres):
    world/refine/trajectories    LineStrips3D: each demonstration's tracked grasped tip path (when given),
                                 coloured by the decision (attached, created, rejected), labelled with it
    world/refine/contacts        Points3D: the first contact p_1 of each path (its first pose)
    refine/decisions             TextDocument: one row per demonstration (action, node, nearest, distance,
                                 joint type, contact quality)

The graphs themselves go through artisg.recording.graph.record_graph: the refined one at
``world/graph``, the graph before refinement at ``world/graph_built`` (``artisg memory``).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from artisg.recording.recorder import Recorder

ACTION_COLORS = {"attached": (80, 255, 120), "created": (255, 255, 255), "rejected": (255, 80, 80)}
PATH_RADIUS_M = 0.004
CONTACT_RADIUS_M = 0.012


def _cm(v) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.1f}"


def record_refinement(recorder: Recorder, decisions: Sequence, trajectories: Sequence | None = None) -> None:
    """Record the refinement of a graph by demonstrations.

    Args:
        recorder: where to log; returns at once when disabled.
        decisions: one artisg.memory.refine.RefineDecision per demonstration.
        trajectories: the demonstrations' tracked grasped tip Trajectories (world frame), in the same order,
            or None when they are not at hand (``artisg memory`` keeps only the refined graph's).
    """
    if not recorder.enabled:
        return
    rr = recorder.rr
    if trajectories is not None:
        if len(trajectories) != len(decisions):
            raise ValueError(f"{len(trajectories)} trajectories for {len(decisions)} decisions")
        paths, colors, labels = [], [], []
        for d, tr in zip(decisions, trajectories):
            positions = np.asarray(tr.positions, dtype=float)
            if len(positions) == 0:
                continue
            paths.append(positions)
            colors.append(ACTION_COLORS.get(d.action, (200, 200, 200)))
            labels.append(f"{d.demo}: {d.action}" + (f" {d.node_id}" if d.node_id else ""))
        if paths:
            recorder.log("world/refine/trajectories", rr.LineStrips3D(paths, colors=colors, labels=labels,
                                                                      radii=PATH_RADIUS_M), static=True)
            recorder.log("world/refine/contacts", rr.Points3D([p[0] for p in paths], colors=colors, labels=labels,
                                                              radii=CONTACT_RADIUS_M), static=True)
    rows = ["| demonstration | action | node | nearest | distance [cm] | joint | contact quality |",
            "|---|---|---|---|---|---|---|"]
    for d in decisions:
        rows.append(f"| {d.demo} | {d.action} | {d.node_id or '-'} | {d.nearest_id or '-'} | {_cm(d.distance_m)} "
                    f"| {d.articulation_type or '-'} | {d.contact_quality:.2f} |")
    recorder.log("refine/decisions", rr.TextDocument(f"# Refinement: {len(decisions)} demonstration(s)\n\n"
                                                     + "\n".join(rows), media_type="text/markdown"), static=True)
