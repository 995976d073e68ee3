"""User scenes: an MJCF file plus its "<stem>.artisg.json" sidecar of objects and elements, loaded as a SimScene.

The sidecar format is documented in docs/user_scenes.md. Every problem found
raises SceneError naming the file and the item.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from artisg.errors import SceneError
from artisg.memory.nodes import NODE_ID_PATTERN
from artisg.sim.layout import OFFSCREEN_MAX
from artisg.sim.records import ElementRecord, JointRecord, ObjectRecord, closed_data, subtree_bodies
from artisg.sim.room import add_camera
from artisg.sim.sim_scene import SimScene
from artisg.strict_json import JSONRefused, brief, loads_strict

SIDECAR_SUFFIX = ".artisg.json"
SIDECAR_VERSION = 1
ELEMENT_LABELS = ("handle", "knob", "button", "edge")
_TOP_KEYS = {"version", "objects", "anchor_pose_world"}
_OBJECT_KEYS = {"id", "body", "label", "joints", "elements"}
_JOINT_KEYS = {"name", "closed", "open"}
_ELEMENT_KEYS = {"id", "label", "detail", "geoms", "visible", "joint"}
_ARTICULATED = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
# Largest sidecar read [bytes]: thousands of objects (the example's is under 1 kB).
MAX_SIDECAR_BYTES = 4 * 2**20
# Deepest nesting of JSON arrays and objects: the format's own is 6 (objects[].elements[].geoms[]).
MAX_SIDECAR_DEPTH = 16
# Largest magnitude of a sidecar number (joint values [rad or m], anchor pose entries [m]): a room's
# joints and walls lie far inside it, and the simulator stays far from float overflow.
MAX_SIDECAR_NUMBER = 1e3
# Characters of MuJoCo's (multi-line) message about a broken MJCF kept in the one-line error.
MJCF_ERROR_CHARS = 400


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
            self.fail(where, f"expected a JSON object, got {_kind(item)}")
        unknown = sorted(set(item) - allowed)
        if unknown:
            self.fail(where, f"unknown key(s) {brief(', '.join(unknown))}; allowed: {', '.join(sorted(allowed))}")
        missing = sorted(required - set(item))
        if missing:
            self.fail(where, f"missing key(s) {', '.join(missing)}")
        return item

    def string(self, where: str, value, what: str) -> str:
        if not isinstance(value, str) or not value or not value.isprintable():
            self.fail(where, f"{what} must be a non-empty string of printable characters, got {brief(value)}")
        return value

    def number(self, where: str, value, what: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not abs(value) <= MAX_SIDECAR_NUMBER:
            self.fail(where, f"{what} must be a number within +-{MAX_SIDECAR_NUMBER:g}, got {brief(value)}")
        return float(value)

    def node_id(self, where: str, value, what: str, hint: str = "") -> str:
        """`value` if it obeys the scene graph's node-id rule (artisg.memory.nodes.NODE_ID_PATTERN)."""
        if not isinstance(value, str) or not NODE_ID_PATTERN.fullmatch(value):
            self.fail(where, f"{what} {brief(value)} is not a node id: use 1-128 characters of letters, "
                             f"digits and _ . : / -{hint}")
        return value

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
                self.fail(where, f"'joints' must be a list, got {_kind(item)}")
            given = item
        out = []
        for k, g in enumerate(given):
            w = f"{where}: joints[{k}]"
            self.keys(w, g, _JOINT_KEYS, {"name"})
            name = self.string(w, g["name"], "name")
            j = self.named(w, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")
            if any(r.name == name for r in out):
                self.fail(w, f"joint {name!r} is listed twice")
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
            self.fail(where, f"'elements' must be a list, got {_kind(item)}")
        m, out, counts = self.model, [], {}
        joint_names = [j.name for j in joints]
        for k, e in enumerate(item):
            w = f"{where}: elements[{k}]"
            self.keys(w, e, _ELEMENT_KEYS, {"label", "geoms"})
            label = e["label"]
            if not isinstance(label, str) or label not in ELEMENT_LABELS:
                self.fail(w, f"label {brief(label)} not allowed; labels: {', '.join(ELEMENT_LABELS)}")
            geoms = e["geoms"]
            if not isinstance(geoms, list) or not geoms:
                self.fail(w, f"'geoms' must be a non-empty list of geom names, got {brief(geoms)}")
            for g in geoms:
                gid = self.named(w, mujoco.mjtObj.mjOBJ_GEOM, self.string(w, g, "geom name"), "geom")
                if m.geom_bodyid[gid] not in bodies:
                    self.fail(w, f"geom {g!r} is not in the object's body subtree")
            visible = e.get("visible", True)
            if not isinstance(visible, bool):
                self.fail(w, f"'visible' must be true or false, got {brief(visible)}")
            joint = e.get("joint")
            if joint is not None and (not isinstance(joint, str) or joint not in joint_names):
                self.fail(w, f"joint {brief(joint)} is not one of the object's joints "
                             f"({', '.join(joint_names) or 'none'}) or null")
            n = counts.get(label, 0)
            counts[label] = n + 1
            eid = self.node_id(w, e["id"] if "id" in e else f"{oid}/{label}_{n}", "element id")
            detail = self.string(w, e["detail"], "detail") if "detail" in e else label
            out.append(ElementRecord(id=eid, label=label, detail=detail, geoms=tuple(geoms), visible=visible,
                                     joint=joint))
        return tuple(out)

    def anchor(self, value) -> np.ndarray | None:
        if value is None:
            return None
        shape = "must be a 4x4 homogeneous matrix (list of 4 rows of 4 numbers)"
        if not (isinstance(value, list) and len(value) == 4
                and all(isinstance(row, list) and len(row) == 4 for row in value)):
            self.fail("anchor_pose_world", f"{shape}, got {brief(value)}")
        T = np.array([[self.number("anchor_pose_world", v, f"entry [{i}][{k}]") for k, v in enumerate(row)]
                      for i, row in enumerate(value)])
        if not np.allclose(T[3], [0, 0, 0, 1]):
            self.fail("anchor_pose_world", f"{shape}: its last row must be [0, 0, 0, 1]")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            self.fail("anchor_pose_world", "its rotation part is not a rotation matrix")
        return T

    def records(self, doc) -> tuple[tuple[ObjectRecord, ...], np.ndarray | None]:
        self.keys("top level", doc, _TOP_KEYS, {"objects"})
        version = doc.get("version", SIDECAR_VERSION)
        if type(version) is not int or version != SIDECAR_VERSION:  # not True, not 1.0
            self.fail("version", f"unsupported version {brief(version)}; supported: {SIDECAR_VERSION}")
        objs = doc["objects"]
        if not isinstance(objs, list) or not objs:
            self.fail("objects", f"must be a non-empty list, got {brief(objs)}")
        records, seen, element_ids = [], set(), set()
        for k, o in enumerate(objs):
            where = f"objects[{k}]"
            self.keys(where, o, _OBJECT_KEYS, {"body", "label"})
            body = self.string(where, o["body"], "body")
            b = self.named(where, mujoco.mjtObj.mjOBJ_BODY, body, "body")
            if b == 0:
                self.fail(where, "the world body cannot be an object")
            oid = (self.node_id(where, o["id"], "id") if "id" in o
                   else self.node_id(where, body, "body", hint=", or give the object an 'id'"))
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
        shared = sorted(seen & element_ids)
        if shared:  # objects and elements are nodes of one scene graph
            self.fail("objects", f"id(s) {brief(', '.join(shared))} name both an object and an element")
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


def read_sidecar(path: str | Path, model: mujoco.MjModel) -> tuple[tuple[ObjectRecord, ...], np.ndarray | None]:
    """The object records and anchor pose (4x4, or None) of the sidecar at `path`, checked against `model`.

    Raises:
        SceneError: the file is unreadable, over MAX_SIDECAR_BYTES, not UTF-8 JSON, nested deeper
            than MAX_SIDECAR_DEPTH, has a duplicate key, or breaks the format (docs/user_scenes.md).
            The message is one line naming the file and the item, quoting values cut by artisg.strict_json.brief.
    """
    side = Path(path)
    try:
        with side.open("rb") as fh:
            raw = fh.read(MAX_SIDECAR_BYTES + 1)
    except OSError as exc:
        raise SceneError(f"{side}: cannot read sidecar: {exc.strerror or type(exc).__name__}") from exc
    if len(raw) > MAX_SIDECAR_BYTES:
        raise SceneError(f"{side}: sidecar larger than {MAX_SIDECAR_BYTES // 2**20} MiB")
    try:
        doc = loads_strict(raw, max_depth=MAX_SIDECAR_DEPTH, allow_nan=True,  # _Checker checks each field
                           allow_lone_surrogates=True)
    except JSONRefused as exc:
        raise SceneError(f"{side}: {exc}") from None
    return _Checker(side, model).records(doc)


def _one_line(text: str) -> str:
    """`text` with its line breaks and runs of blanks as one space, cut to MJCF_ERROR_CHARS."""
    flat = " ".join(text.split())
    return flat if len(flat) <= MJCF_ERROR_CHARS else flat[:MJCF_ERROR_CHARS - 3] + "..."


def _kind(value) -> str:
    """The JSON name of a value's type, for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true/false"
    return {dict: "a JSON object", list: "a JSON array", str: "a string"}.get(type(value), "a number")


def load_user_scene(path: str | Path) -> SimScene:
    """Load an MJCF file and its sidecar ("<stem>.artisg.json" next to it) as a SimScene (seed 0)."""
    mjcf = Path(path)
    if not _is_file(mjcf):
        raise SceneError(f"{mjcf}: MJCF file not found")
    side = sidecar_path(mjcf)
    if not _is_file(side):
        raise SceneError(f"{side}: sidecar not found; a user scene {mjcf.name} needs {side.name} next to it "
                         "(see docs/user_scenes.md)")
    try:
        spec = mujoco.MjSpec.from_file(str(mjcf))
        model = spec.compile()
    except ValueError as exc:
        raise SceneError(f"{mjcf}: MJCF does not load: {_one_line(str(exc))}") from exc
    records, anchor = read_sidecar(side, model)
    spec.visual.global_.offwidth = max(int(spec.visual.global_.offwidth), OFFSCREEN_MAX[0])
    spec.visual.global_.offheight = max(int(spec.visual.global_.offheight), OFFSCREEN_MAX[1])
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "overview") < 0:
        _add_overview(spec, model, records)
    return SimScene(name=str(mjcf), seed=0, spec=spec, records=records, anchor_pose_world=anchor)


def _is_file(p: Path) -> bool:
    """Path.is_file, False also where the name is too long for the OS."""
    try:
        return p.is_file()
    except OSError:
        return False
