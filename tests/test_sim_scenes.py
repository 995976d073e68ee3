"""Scene tests: families, determinism, no interpenetration, free floor in front, naming, rendering, user scenes."""

from __future__ import annotations

import json
import shutil
from itertools import combinations
from pathlib import Path

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import cv2
import mujoco
import numpy as np
import pytest

from artisg.errors import SceneError
from artisg.sim.catalogue.builder import HIDDEN_GROUP
from artisg.sim.scene import SCENE_FAMILIES, build_scene, scene_names

FAMILIES = ("kitchen", "pantry", "tabletop")
SEEDS = (0, 1, 2)
PENETRATION_TOL = 1e-3  # deepest allowed contact [m]
OVERLAP_TOL = 1e-3  # object bounding boxes may touch, not overlap by more [m]
FRONT_ZONE = (0.45, 1.0)  # free floor in front of an object, distance from its front plane [m]
FRONT_ZONE_WIDTH = 0.5  # [m]
FRONT_ZONE_HEIGHT = 0.4  # the zone spans z in [0, this]: a robot base, a person's feet [m]
KITCHEN_SIZE = (6, 9)  # objects per kitchen
EXAMPLE = Path(artisg.__file__).parent / "sim" / "data" / "example_cabinet.xml"


@pytest.fixture(scope="module")
def scenes():
    return {(f, s): build_scene(f, s) for f in FAMILIES for s in SEEDS}


def _object_boxes(scene):
    """World AABB (2, 3) of each object's geoms at the closed state."""
    model, data = scene.model, scene.make_data()
    out = {}
    for obj in scene.truth.objects:
        los, his = [], []
        for name in obj.geom_names:
            g = model.geom(name).id
            c, h = model.geom_aabb[g][:3], model.geom_aabb[g][3:]
            R = data.geom_xmat[g].reshape(3, 3)
            centre, half = data.geom_xpos[g] + R @ c, np.abs(R) @ h
            los.append(centre - half)
            his.append(centre + half)
        out[obj.id] = np.array([np.min(los, axis=0), np.max(his, axis=0)])
    return out


def _overlap(a, b, tol):
    return bool(np.all(np.minimum(a[1], b[1]) - np.maximum(a[0], b[0]) > tol))


def test_registry_and_names():
    assert scene_names()[0] == "kitchen"
    assert set(scene_names()) == set(SCENE_FAMILIES) == set(FAMILIES)


def test_unknown_scene_and_bad_seed_raise():
    with pytest.raises(SceneError, match="valid scenes: kitchen, pantry, tabletop"):
        build_scene("garage")
    for seed in (-1, 1.5, True, "3"):
        with pytest.raises(SceneError, match="seed"):
            build_scene("kitchen", seed)


@pytest.mark.parametrize("family", FAMILIES)
def test_same_seed_same_scene_and_different_seed_differs(family, scenes):
    a, b = scenes[(family, 1)], build_scene(family, 1)
    ma, mb = a.model, b.model
    for field in ("geom_pos", "geom_size", "geom_quat", "geom_rgba", "body_pos", "body_quat", "jnt_range",
                  "jnt_axis", "tex_data", "cam_pos", "cam_quat"):
        assert np.array_equal(getattr(ma, field), getattr(mb, field)), field
    assert [mujoco.mj_id2name(ma, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(ma.ngeom)] == \
        [mujoco.mj_id2name(mb, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(mb.ngeom)]
    for oa, ob in zip(a.truth.objects, b.truth.objects):
        assert (oa.id, oa.geom_names) == (ob.id, ob.geom_names)
        assert [e.id for e in oa.elements] == [e.id for e in ob.elements]
        for ja, jb in zip(oa.joints, ob.joints):
            assert np.array_equal(ja.point_world, jb.point_world) and ja.range == jb.range
    c = scenes[(family, 2)].model
    assert not (c.geom_pos.shape == ma.geom_pos.shape and np.array_equal(c.geom_pos, ma.geom_pos))


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("seed", SEEDS)
def test_no_initial_interpenetration(family, seed, scenes):
    scene = scenes[(family, seed)]
    model, data = scene.model, scene.make_data()
    deep = [(model.geom(c.geom[0]).name, model.geom(c.geom[1]).name, c.dist) for c in data.contact[:data.ncon]
            if c.dist < -PENETRATION_TOL]
    assert not deep
    # Static bodies never generate contacts in MuJoCo, so check their boxes too.
    boxes = _object_boxes(scene)
    for (ia, a), (ib, b) in combinations(boxes.items(), 2):
        assert not _overlap(a, b, OVERLAP_TOL), (ia, ib)
    lo, hi = scene.room_bounds
    for oid, box in boxes.items():
        assert np.all(box[0, :2] >= lo - OVERLAP_TOL) and np.all(box[1, :2] <= hi + OVERLAP_TOL), oid
        assert box[0, 2] >= -OVERLAP_TOL, oid


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("seed", SEEDS)
def test_floor_in_front_of_each_articulated_object_is_free(family, seed, scenes):
    scene = scenes[(family, seed)]
    boxes = _object_boxes(scene)
    lo, hi = scene.room_bounds
    for p in scene.placements:
        if not scene.truth.object(p.object_id).joints:
            continue
        n, c = p.front_normal_world, p.front_center_world
        side = np.cross([0.0, 0.0, 1.0], n)
        corners = np.array([c + n * d + side * s for d in FRONT_ZONE for s in (-FRONT_ZONE_WIDTH / 2,
                                                                                FRONT_ZONE_WIDTH / 2)])
        zone = np.array([[*corners[:, :2].min(axis=0), 0.0], [*corners[:, :2].max(axis=0), FRONT_ZONE_HEIGHT]])
        assert np.all(zone[0, :2] >= lo) and np.all(zone[1, :2] <= hi), p.object_id
        for oid, box in boxes.items():
            assert not _overlap(zone, box, 0.0), (p.object_id, oid)


@pytest.mark.parametrize("family", FAMILIES)
def test_every_joint_opens_without_hitting_anything(family, scenes):
    scene = scenes[(family, 0)]
    model = scene.model
    for j in scene.truth.joints:
        for frac in np.linspace(0.0, 1.0, 6):
            data = scene.make_data()
            data.qpos[model.jnt_qposadr[model.joint(j.name).id]] = j.range[0] + frac * (j.range[1] - j.range[0])
            mujoco.mj_forward(model, data)
            deep = [(model.geom(c.geom[0]).name, model.geom(c.geom[1]).name) for c in data.contact[:data.ncon]
                    if c.dist < -PENETRATION_TOL]
            assert not deep, (j.name, frac, deep)


@pytest.mark.parametrize("seed", SEEDS)
def test_families_hold_their_required_objects(seed, scenes):
    kinds = {f: [o.kind for o in scenes[(f, seed)].truth.objects] for f in FAMILIES}
    assert "microwave" in kinds["kitchen"] and "stove" in kinds["kitchen"]
    assert KITCHEN_SIZE[0] <= len(kinds["kitchen"]) <= KITCHEN_SIZE[1]
    assert {"refrigerator", "wall_cabinet", "sliding_door", "microwave", "flip_box"} <= set(kinds["pantry"])
    assert {"table", "microwave", "flip_box", "drawer", "cabinet"} <= set(kinds["tabletop"])
    microwave = next(o for o in scenes[("kitchen", seed)].truth.objects if o.kind == "microwave")
    edge = [e for e in microwave.elements if e.label == "edge"]
    assert len(edge) == 1 and not edge[0].visible
    flip = next(o for o in scenes[("pantry", seed)].truth.objects if o.kind == "flip_box")
    assert flip.joints[0].type == "revolute" and abs(flip.joints[0].direction_world[2]) < 1e-9


@pytest.mark.parametrize("family", FAMILIES)
def test_names_carry_the_object_id(family, scenes):
    scene = scenes[(family, 0)]
    model = scene.model
    for obj in scene.truth.objects:
        assert obj.body_name == obj.id and obj.id.startswith(obj.kind + "_")
        assert obj.geom_names and all(g.startswith(obj.id + "/") for g in obj.geom_names)
        for j in obj.joints:
            assert j.name.startswith(obj.id + "/")
        for e in obj.elements:
            assert e.id.startswith(obj.id + "/") and e.object_id == obj.id
            assert set(e.geom_names) <= set(obj.geom_names)
            assert e.joint is None or e.joint in [j.name for j in obj.joints]
            hidden = all(model.geom(g).group[0] == HIDDEN_GROUP for g in e.geom_names)
            assert hidden == (not e.visible), e.id
    names = [p.object_id for p in scene.placements]
    assert names == [o.id for o in scene.truth.objects] and len(set(names)) == len(names)


@pytest.mark.parametrize("family", FAMILIES)
def test_anchor_pose_lies_on_the_back_wall_clear_of_objects(family, scenes):
    scene = scenes[(family, 0)]
    T = scene.anchor_pose_world
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    _, hi = scene.room_bounds
    assert np.allclose(R[:, 2], [0, -1, 0]) and np.allclose(R[:, 1], [0, 0, 1])  # facing into the room, y up
    assert abs(T[1, 3] - hi[1]) < 0.01
    half = np.array([0.1, 0.01, 0.1])
    plate = np.array([T[:3, 3] - half, T[:3, 3] + half])
    for oid, box in _object_boxes(scene).items():
        assert not _overlap(plate, box, 0.0), oid
    assert scene.model.geom("room/anchor").id >= 0


def test_attaching_to_the_spec_keeps_the_truth(scenes):
    scene = build_scene("kitchen", 0)
    before = scene.truth
    robot = scene.spec.worldbody.add_body(name="robot/base", pos=[0.0, 0.0, 0.0])
    robot.add_geom(name="robot/base", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.1, 0.1, 0.0], pos=[0, 0, 0.1])
    model = scene.compile()
    assert model.body("robot/base").id > 0 and scene.model is model
    data = scene.make_data()
    for j in before.joints:
        jid = model.joint(j.name).id
        assert np.allclose(data.xaxis[jid], j.direction_world)


def test_render_and_save(tmp_path, scenes):
    from artisg.sim.render import render_scene, save_png

    scene = scenes[("kitchen", 0)]
    try:
        img = render_scene(scene, width=160, height=120)
    except mujoco.FatalError as exc:  # no GL on this machine
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8 and img.std() > 10
    out = save_png(tmp_path / "k.png", img)
    assert np.array_equal(cv2.imread(str(out))[:, :, ::-1], img)
    assert [p.name for p in tmp_path.iterdir()] == ["k.png"]
    with pytest.raises(SceneError, match="overview"):
        render_scene(scene, camera="nope")
    mw = next(o for o in scene.truth.objects if o.kind == "microwave")
    assert render_scene(scene, camera=f"{mw.id}/view", width=64, height=48).shape == (48, 64, 3)


# ---------------------------------------------------------------------------------------------- user scenes
def test_example_user_scene_loads():
    scene = build_scene(str(EXAMPLE))
    obj = scene.truth.objects[0]
    assert (obj.id, obj.kind, obj.body_name) == ("cabinet_0", "user", "cabinet")
    assert [j.type for j in obj.joints] == ["revolute", "prismatic"]
    assert obj.joints[0].range == (0.0, 1.7) and obj.joints[1].range == (0.0, 0.35)
    assert [e.id for e in obj.elements] == ["cabinet_0/handle_0", "cabinet_0/knob_0"]
    assert "overview" in [scene.model.camera(i).name for i in range(scene.model.ncam)]
    assert scene.make_data().ncon == 0


def _user_copy(tmp_path, edit):
    xml = tmp_path / EXAMPLE.name
    shutil.copy(EXAMPLE, xml)
    doc = json.loads(EXAMPLE.with_name("example_cabinet.artisg.json").read_text())
    edit(doc)
    side = tmp_path / "example_cabinet.artisg.json"
    side.write_text(json.dumps(doc))
    return xml, side


def _set(path, value):
    def edit(doc):
        node = doc
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return edit


@pytest.mark.parametrize("edit, match", [
    (_set(["objects", 0, "body"], "cupboard"), "unknown body 'cupboard'"),
    (_set(["objects", 0, "elements", 0, "geoms"], ["door_handle_bar", "no_such_geom"]), "unknown geom 'no_such_geom'"),
    (_set(["objects", 0, "joints", 0, "name"], "lid_hinge"), "unknown joint 'lid_hinge'"),
    (_set(["objects", 0, "elements", 1, "joint"], "lid_hinge"), "'lid_hinge' is not one of the object's joints"),
    (_set(["objects", 0, "elements", 0, "label"], "lever"), "label 'lever' not allowed"),
    (_set(["objects", 0, "joints", 0, "open"], -0.5), "must exceed closed"),
    (_set(["objects", 0, "joints", 0, "open"], 3.0), "outside its MJCF range"),
    (_set(["objects", 0, "colour"], "red"), "unknown key"),
    (_set(["objects"], []), "non-empty list"),
    (_set(["version"], 2), "unsupported version"),
    (_set(["anchor_pose_world"], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]), "4x4"),
])
def test_bad_sidecar_raises_scene_error_naming_file_and_item(tmp_path, edit, match):
    xml, side = _user_copy(tmp_path, edit)
    with pytest.raises(SceneError, match=match) as info:
        build_scene(str(xml))
    assert str(side) in str(info.value)


def test_sidecar_anchor_pose(tmp_path):
    T = [[1, 0, 0, 0], [0, 0, -1, 0.5], [0, 1, 0, 1.3], [0, 0, 0, 1]]  # the docs/user_scenes.md example
    xml, _ = _user_copy(tmp_path, _set(["anchor_pose_world"], T))
    assert np.array_equal(build_scene(str(xml)).anchor_pose_world, np.array(T, float))


def test_missing_or_broken_sidecar(tmp_path):
    xml = tmp_path / "lonely.xml"
    shutil.copy(EXAMPLE, xml)
    with pytest.raises(SceneError, match="lonely.artisg.json: sidecar not found"):
        build_scene(str(xml))
    (tmp_path / "lonely.artisg.json").write_text("{ not json")
    with pytest.raises(SceneError, match="not valid JSON"):
        build_scene(str(xml))
    with pytest.raises(SceneError, match="MJCF file not found"):
        build_scene(str(tmp_path / "absent.xml"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='box'/></worldbody>")
    (tmp_path / "bad.artisg.json").write_text("{}")
    with pytest.raises(SceneError, match="bad.xml: MJCF does not load"):
        build_scene(str(bad))


EDGE_TOL_M = 1e-6


@pytest.mark.parametrize("family", ["pantry", "tabletop"])
def test_flip_box_fronts_stand_at_their_supports_front_edge(family):
    """An open flap hangs over the edge of the counter or table: it must not come down onto it, trapping the
    handle (and any hand holding it) between the flap and the support."""
    from artisg.sim.families import FAMILIES as LAYOUTS
    from artisg.sim.families import FRONT_EDGE_SETBACK_M

    for seed in range(4):
        layout = LAYOUTS[family](np.random.default_rng(seed))
        box = next(i for i in layout.items if i.asset.kind == "flip_box")
        n = box.T_world_obj[:3, 0]  # the front normal (into the room)
        front = box.T_world_obj[:3, 3] @ n + box.asset.size[0] / 2
        if family == "pantry":
            below = [c for c in layout.counters if abs(c.T_world[:3, 3] @ box.T_world_obj[:3, 1]
                                                       - box.T_world_obj[:3, 3] @ box.T_world_obj[:3, 1]) < c.half[1]]
            edge = below[0].T_world[:3, 3] @ n + below[0].half[0]
        else:
            table = next(i for i in layout.items if i.asset.kind == "table")
            edge = table.T_world_obj[:3, 3] @ n + table.asset.size[0] / 2
        assert edge - front == pytest.approx(FRONT_EDGE_SETBACK_M, abs=EDGE_TOL_M), (family, seed)
