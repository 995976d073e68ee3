"""User scenes: an MJCF file plus its "<stem>.artisg.json" sidecar of objects and elements, loaded as a SimScene.

The sidecar format is documented in docs/user_scenes.md. Every problem found
raises SceneError naming the file and the item.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np

from artisg.errors import SceneError
from artisg.sim.layout import OFFSCREEN_MAX
from artisg.sim.records import ElementRecord, JointRecord, ObjectRecord, closed_data, subtree_bodies
from artisg.sim.room import add_camera
from artisg.sim.sim_scene import SimScene

SIDECAR_SUFFIX = ".artisg.json"
SIDECAR_VERSION = 1
ELEMENT_LABELS = ("handle", "knob", "button", "edge")
_TOP_KEYS = {"version", "objects", "anchor_pose_world"}
_OBJECT_KEYS = {"id", "body", "label", "joints", "elements"}
_JOINT_KEYS = {"name", "closed", "open"}
_ELEMENT_KEYS = {"id", "label", "detail", "geoms", "visible", "joint"}
_ARTICULATED = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def sidecar_path(mjcf_path: str | Path) -> Path:
    """Sidecar of an MJCF file: "scenes/kitchen.xml" -> "scenes/kitchen.artisg.json"."""
    p = Path(mjcf_path)
    return p.with_name(p.stem + SIDECAR_SUFFIX)


class _Checker:
    """Validates one sidecar against the compiled model; errors name the sidecar and the item."""

    def __init__(self, path: Path, model: mujoco.MjModel):
        self.path = path
        self.model = model

    def fail(self, where: str, problem: str):
        raise SceneError(f"{self.path}: {where}: {problem}")

    def keys(self, where: str, item, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(item, dict):
            self.fail(where, f"expected a JSON object, got {type(item).__name__}")
        unknown = sorted(set(item) - allowed)
        if unknown:
            self.fail(where, f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
        missing = sorted(required - set(item))
        if missing:
            self.fail(where, f"missing key(s) {', '.join(missing)}")
        return item

    def string(self, where: str, value, what: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, f"{what} must be a non-empty string, got {value!r}")
        return value

    def number(self, where: str, value, what: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            self.fail(where, f"{what} must be a finite number, got {value!r}")
        return float(value)

    def named(self, where: str, kind: mujoco.mjtObj, name: str, what: str) -> int:
        idx = mujoco.mj_name2id(self.model, kind, name)
        if idx < 0:
            self.fail(where, f"unknown {what} {name!r} in the MJCF")
        return idx

    def joints(self, where: str, item, bodies: set[int]) -> tuple[JointRecord, ...]:
        m = self.model
        if item is None:
            ids = [j for j in range(m.njnt) if m.jnt_bodyid[j] in bodies and int(m.jnt_type[j]) in _ARTICULATED]
            given = [{"name": m.joint(j).name} for j in ids]
            for j, g in zip(ids, given):
                if not g["name"]:
                    self.fail(where, "its subtree has an unnamed hinge/slide joint; name it or list the joints")
        else:
            if not isinstance(item, list):
                self.fail(where, f"'joints' must be a list, got {type(item).__name__}")
            given = item
        out = []
        for k, g in enumerate(given):
            w = f"{where}: joints[{k}]"
            self.keys(w, g, _JOINT_KEYS, {"name"})
            name = self.string(w, g["name"], "name")
            j = self.named(w, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")
            if m.jnt_bodyid[j] not in bodies:
                self.fail(w, f"joint {name!r} is not in the object's body subtree")
            if int(m.jnt_type[j]) not in _ARTICULATED:
                self.fail(w, f"joint {name!r} is not a hinge or slide joint")
            limited = bool(m.jnt_limited[j])
            lo, hi = (float(v) for v in m.jnt_range[j])
            if not limited and ("closed" not in g or "open" not in g):
                self.fail(w, f"joint {name!r} has no range in the MJCF; give 'closed' and 'open'")
            closed = self.number(w, g["closed"], "closed") if "closed" in g else lo
            opened = self.number(w, g["open"], "open") if "open" in g else hi
            if not opened > closed:
                self.fail(w, f"joint {name!r}: open ({opened}) must exceed closed ({closed}); "
                             "flip the joint axis in the MJCF so that opening increases the joint value")
            if limited and not (lo - 1e-9 <= closed <= hi + 1e-9 and lo - 1e-9 <= opened <= hi + 1e-9):
                self.fail(w, f"joint {name!r}: closed/open ({closed}, {opened}) outside its MJCF range ({lo}, {hi}) "
                             "(sidecar values are in radians and metres)")
            out.append(JointRecord(name=name, closed=closed, open=opened))
        return tuple(out)

    def elements(self, where: str, item, oid: str, bodies: set[int], joints: tuple[JointRecord, ...]):
        if item is None:
            return ()
        if not isinstance(item, list):
            self.fail(where, f"'elements' must be a list, got {type(item).__name__}")
        m, out, counts = self.model, [], {}
        joint_names = [j.name for j in joints]
        for k, e in enumerate(item):
            w = f"{where}: elements[{k}]"
            self.keys(w, e, _ELEMENT_KEYS, {"label", "geoms"})
            label = e["label"]
            if label not in ELEMENT_LABELS:
                self.fail(w, f"label {label!r} not allowed; labels: {', '.join(ELEMENT_LABELS)}")
            geoms = e["geoms"]
            if not isinstance(geoms, list) or not geoms:
                self.fail(w, "'geoms' must be a non-empty list of geom names")
            for g in geoms:
                gid = self.named(w, mujoco.mjtObj.mjOBJ_GEOM, self.string(w, g, "geom name"), "geom")
                if m.geom_bodyid[gid] not in bodies:
                    self.fail(w, f"geom {g!r} is not in the object's body subtree")
            visible = e.get("visible", True)
            if not isinstance(visible, bool):
                self.fail(w, f"'visible' must be true or false, got {visible!r}")
            joint = e.get("joint")
            if joint is not None and joint not in joint_names:
                self.fail(w, f"joint {joint!r} is not one of the object's joints ({', '.join(joint_names) or 'none'})")
            n = counts.get(label, 0)
            counts[label] = n + 1
            eid = self.string(w, e["id"], "id") if "id" in e else f"{oid}/{label}_{n}"
            detail = self.string(w, e["detail"], "detail") if "detail" in e else label
            out.append(ElementRecord(id=eid, label=label, detail=detail, geoms=tuple(geoms), visible=visible,
                                     joint=joint))
        return tuple(out)

    def anchor(self, value) -> np.ndarray | None:
        if value is None:
            return None
        T = np.asarray(value, dtype=float) if isinstance(value, list) else None
        if T is None or T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
            self.fail("anchor_pose_world", "must be a 4x4 homogeneous matrix (list of 4 rows of 4 numbers)")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            self.fail("anchor_pose_world", "its rotation part is not a rotation matrix")
        return T

    def records(self, doc) -> tuple[tuple[ObjectRecord, ...], np.ndarray | None]:
        self.keys("top level", doc, _TOP_KEYS, {"objects"})
        if doc.get("version", SIDECAR_VERSION) != SIDECAR_VERSION:
            self.fail("version", f"unsupported version {doc['version']!r}; supported: {SIDECAR_VERSION}")
        objs = doc["objects"]
        if not isinstance(objs, list) or not objs:
            self.fail("objects", "must be a non-empty list")
        records, seen, element_ids = [], set(), set()
        for k, o in enumerate(objs):
            where = f"objects[{k}]"
            self.keys(where, o, _OBJECT_KEYS, {"body", "label"})
            body = self.string(where, o["body"], "body")
            b = self.named(where, mujoco.mjtObj.mjOBJ_BODY, body, "body")
            if b == 0:
                self.fail(where, "the world body cannot be an object")
            oid = self.string(where, o["id"], "id") if "id" in o else body
            where = f"object {oid!r}"
            if oid in seen:
                self.fail(where, "duplicate object id")
            seen.add(oid)
            label = self.string(where, o["label"], "label")
            bodies = set(subtree_bodies(self.model, b))
            joints = self.joints(where, o.get("joints"), bodies)
            elements = self.elements(where, o.get("elements"), oid, bodies, joints)
            for e in elements:
                if e.id in element_ids:
                    self.fail(where, f"duplicate element id {e.id!r}")
                element_ids.add(e.id)
            records.append(ObjectRecord(id=oid, label=label, kind="user", body=body, joints=joints,
                                        elements=elements))
        return tuple(records), self.anchor(doc.get("anchor_pose_world"))


def _add_overview(spec: mujoco.MjSpec, model: mujoco.MjModel, records: tuple[ObjectRecord, ...]) -> None:
    """Camera "overview" looking at the objects from the side their elements face."""
    data = closed_data(model, records)
    pts, fronts = [], []
    for rec in records:
        bodies = set(subtree_bodies(model, model.body(rec.body).id))
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies]
        for g in geoms:
            pts.append(data.geom_xpos[g] + model.geom_rbound[g] * np.array([[1, 1, 1], [-1, -1, -1]]))
        centre = np.mean([data.geom_xpos[g] for g in geoms], axis=0) if geoms else data.xpos[model.body(rec.body).id]
        for e in rec.elements:
            fronts.append(data.geom_xpos[model.geom(e.geoms[0]).id] - centre)
    pts = np.concatenate(pts) if pts else np.zeros((1, 3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, max(0.3, float(np.linalg.norm(hi - lo)) / 2)
    f = np.sum(fronts, axis=0) if fronts else np.array([0.0, -1.0, 0.0])
    f[2] = 0.0
    f = f / np.linalg.norm(f) if np.linalg.norm(f) > 1e-9 else np.array([0.0, -1.0, 0.0])
    add_camera(spec, "overview", c + 2.2 * r * f + np.array([0, 0, 0.8 * r]), c, 50.0)


def load_user_scene(path: str | Path) -> SimScene:
    """Load an MJCF file and its sidecar ("<stem>.artisg.json" next to it) as a SimScene (seed 0)."""
    mjcf = Path(path)
    if not mjcf.is_file():
        raise SceneError(f"{mjcf}: MJCF file not found")
    side = sidecar_path(mjcf)
    if not side.is_file():
        raise SceneError(f"{side}: sidecar not found; a user scene {mjcf.name} needs {side.name} next to it "
                         "(see docs/user_scenes.md)")
    try:
        spec = mujoco.MjSpec.from_file(str(mjcf))
        model = spec.compile()
    except ValueError as exc:
        raise SceneError(f"{mjcf}: MJCF does not load: {exc}") from exc
    try:
        doc = json.loads(side.read_text())
    except json.JSONDecodeError as exc:
        raise SceneError(f"{side}: not valid JSON: {exc}") from exc
    records, anchor = _Checker(side, model).records(doc)
    spec.visual.global_.offwidth = max(int(spec.visual.global_.offwidth), OFFSCREEN_MAX[0])
    spec.visual.global_.offheight = max(int(spec.visual.global_.offheight), OFFSCREEN_MAX[1])
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "overview") < 0:
        _add_overview(spec, model, records)
    return SimScene(name=str(mjcf), seed=0, spec=spec, records=records, anchor_pose_world=anchor)
