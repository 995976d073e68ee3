"""Object records (what a scene says about its objects, by MuJoCo names) and their measurement into ground truth.

A record names the bodies, joints and geoms of an object; ``measure_truth``
reads the compiled model at the closed state and returns world-frame
``SceneTruth``. Built-in and user scenes share this path.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from artisg.sim.ground_truth import ElementLabel, ElementTruth, JointTruth, ObjectTruth, SceneTruth

AXIS_UNIT_TOL = 1e-9  # |direction| - 1


@dataclass(frozen=True)
class JointRecord:
    """An articulated joint: MuJoCo name and its closed and open values [m] or [rad], open > closed."""

    name: str
    closed: float
    open: float


@dataclass(frozen=True)
class ElementRecord:
    """A functional element; `geoms` are MuJoCo geom names, the grasped one first."""

    id: str
    label: ElementLabel
    detail: str
    geoms: tuple[str, ...]
    visible: bool
    joint: str | None


@dataclass(frozen=True)
class ObjectRecord:
    """An object: root body and the joints and elements in its subtree, by MuJoCo names."""

    id: str
    label: str
    kind: str
    body: str
    joints: tuple[JointRecord, ...]
    elements: tuple[ElementRecord, ...]


def subtree_bodies(model: mujoco.MjModel, root: int) -> list[int]:
    """Ids of `root` and all its descendant bodies."""
    out = []
    for b in range(model.nbody):
        a = b
        while a > 0 and a != root:
            a = int(model.body_parentid[a])
        if a == root:
            out.append(b)
    return out


def closed_data(model: mujoco.MjModel, records: tuple[ObjectRecord, ...] | list[ObjectRecord]) -> mujoco.MjData:
    """MjData with every recorded joint at its closed value, after mj_forward."""
    data = mujoco.MjData(model)
    for rec in records:
        for j in rec.joints:
            data.qpos[model.jnt_qposadr[model.joint(j.name).id]] = j.closed
    mujoco.mj_forward(model, data)
    return data


def _joint_truth(model: mujoco.MjModel, data: mujoco.MjData, rec: JointRecord) -> JointTruth:
    jid = model.joint(rec.name).id
    axis = np.array(data.xaxis[jid], float)
    axis /= np.linalg.norm(axis)
    anchor = np.array(data.xanchor[jid], float)
    centre = np.array(data.xipos[model.jnt_bodyid[jid]], float)
    if model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE:
        jtype = "revolute"
        point = anchor + float(np.dot(centre - anchor, axis)) * axis  # hinge-line point nearest the part centre
    else:
        jtype = "prismatic"
        point = centre
    return JointTruth(name=rec.name, type=jtype, point_world=point, direction_world=axis,
                      range=(float(rec.closed), float(rec.open)))


def measure_truth(model: mujoco.MjModel, records, scene: str, seed: int) -> SceneTruth:
    """World-frame ground truth of `records` in `model`, measured with all joints closed."""
    data = closed_data(model, records)
    objects = []
    for rec in records:
        root = model.body(rec.body).id
        bodies = set(subtree_bodies(model, root))
        geoms = tuple(model.geom(g).name for g in range(model.ngeom)
                      if model.geom_bodyid[g] in bodies and model.geom(g).name)
        elements = tuple(
            ElementTruth(id=e.id, label=e.label, detail=e.detail, object_id=rec.id, geom_names=e.geoms,
                         visible=e.visible, joint=e.joint,
                         grasp_point_world=np.array(data.geom_xpos[model.geom(e.geoms[0]).id], float))
            for e in rec.elements)
        objects.append(ObjectTruth(id=rec.id, label=rec.label, kind=rec.kind, body_name=rec.body, geom_names=geoms,
                                   joints=tuple(_joint_truth(model, data, j) for j in rec.joints),
                                   elements=elements))
    return SceneTruth(scene=scene, seed=seed, objects=tuple(objects))
