"""Catalogue contract tests: every kind builds, its joints move through their range, its ground truth fits the model."""

from __future__ import annotations

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import mujoco
import numpy as np
import pytest

from artisg.errors import SceneError
from artisg.sim.catalogue import KINDS, build_object, kind_names
from artisg.sim.catalogue.builder import HIDDEN_GROUP
from artisg.sim.scene import build_object_scene

SEEDS = (0, 1)
BUILD_SEEDS = (0, 1, 2, 3)
KINEMATIC_TOL = 1e-6  # geom position vs rotation/translation of its closed position [m]
AXIS_UNIT_TOL = 1e-9
DRIVE_FREQ_HZ = 5.0  # bandwidth of the test's position servo
OVERSHOOT = {"revolute": 0.03, "prismatic": 0.006}  # servo target beyond the limit [rad], [m]
REACH_TOL = {"revolute": 0.01, "prismatic": 0.002}  # how close to the limit the joint must get [rad], [m]
MAX_SPEED = {"revolute": 6.0, "prismatic": 2.0}  # [rad/s], [m/s]
STILL_TOL = 1e-3  # other joints of the object must not move more than this [rad] or [m]
RAMP_S, HOLD_S = 1.0, 0.4  # [s]
PENETRATION_TOL = 1e-3  # [m]
OUTWARD_MIN = 0.02  # an opened element moves at least this far out along the front normal [m]


def _jid(model, name):
    return model.joint(name).id


def _qadr(model, name):
    return model.jnt_qposadr[_jid(model, name)]


@pytest.mark.parametrize("kind", kind_names())
@pytest.mark.parametrize("seed", BUILD_SEEDS)
def test_kind_builds_and_compiles(kind, seed):
    asset = build_object(kind, np.random.default_rng(seed))
    model = asset.spec.compile()
    assert asset.kind == kind
    assert np.all(asset.size > 0)
    for j in asset.joints:
        assert j.closed == 0.0 and j.open > j.closed
        jid = _jid(model, j.name)
        assert model.jnt_limited[jid] and np.allclose(model.jnt_range[jid], [j.closed, j.open])
        dof = model.jnt_dofadr[jid]
        assert model.dof_damping[dof] > 0 and model.dof_frictionloss[dof] > 0 and model.dof_armature[dof] > 0
    for e in asset.elements:
        assert e.label in ("handle", "knob", "button", "edge")
        assert e.geoms[0] == e.name
        assert e.joint is None or e.joint in [j.name for j in asset.joints]


def test_same_seed_same_object_and_different_seed_differs():
    def fingerprint(seed):
        m = build_object("cabinet", np.random.default_rng(seed)).spec.compile()
        return m.geom_size.copy(), m.geom_pos.copy(), m.tex_data.copy()

    a, b, c = fingerprint(5), fingerprint(5), fingerprint(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not (a[0].shape == c[0].shape and np.array_equal(a[0], c[0]))


def test_unknown_kind_lists_valid_kinds():
    with pytest.raises(SceneError, match="valid kinds: .*cabinet"):
        build_object("wardrobe", np.random.default_rng(0))
    with pytest.raises(SceneError, match="microwave"):
        build_object_scene("wardrobe")


def _rotate(p, point, axis, angle):
    """Rodrigues rotation of point p about the line (point, axis) by angle [rad]."""
    v = p - point
    k = axis
    return point + v * np.cos(angle) + np.cross(k, v) * np.sin(angle) + k * np.dot(k, v) * (1 - np.cos(angle))


@pytest.mark.parametrize("kind", [k for k in kind_names() if k != "table"])
@pytest.mark.parametrize("seed", SEEDS)
def test_truth_matches_model_kinematics(kind, seed):
    scene = build_object_scene(kind, seed)
    model, obj = scene.model, scene.truth.objects[0]
    n = scene.placements[0].front_normal_world
    assert obj.joints, kind
    closed = scene.make_data()
    for j in obj.joints:
        assert abs(np.linalg.norm(j.direction_world) - 1.0) < AXIS_UNIT_TOL
        body = model.jnt_bodyid[_jid(model, j.name)]
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
        p0 = closed.geom_xpos[geoms].copy()
        for frac in (0.3, 0.7, 1.0):
            q = j.range[0] + frac * (j.range[1] - j.range[0])
            data = scene.make_data()
            data.qpos[_qadr(model, j.name)] = q
            mujoco.mj_forward(model, data)
            for g, p in zip(geoms, p0):
                if j.type == "revolute":
                    expected = _rotate(p, j.point_world, j.direction_world, q - j.range[0])
                else:
                    expected = p + (q - j.range[0]) * j.direction_world
                assert np.linalg.norm(data.geom_xpos[g] - expected) < KINEMATIC_TOL, (j.name, model.geom(g).name)
        # Positive joint values open: the part comes out of its carcass. Knobs turn in place and sliding
        # doors move sideways (axis parallel / perpendicular to the front normal): not checked here.
        along_normal = abs(np.dot(j.direction_world, n)) > 0.5
        in_place = along_normal if j.type == "revolute" else not along_normal
        e = next((e for e in obj.elements if e.joint == j.name), None)
        if e is not None and not in_place:
            data = scene.make_data()
            data.qpos[_qadr(model, j.name)] = j.range[1]
            mujoco.mj_forward(model, data)
            gid = model.geom(e.geom_names[0]).id
            assert np.dot(data.geom_xpos[gid] - closed.geom_xpos[gid], n) > OUTWARD_MIN, j.name


def _drive(scene, joint_name):
    """Servo one joint from closed past its open limit and back, the others held closed; returns traces."""
    model = scene.model
    data = scene.make_data()
    obj = scene.truth.objects[0]
    joints = {j.name: j for j in obj.joints}
    j = joints[joint_name]
    over = OVERSHOOT[j.type]
    dt = model.opt.timestep
    n_ramp, n_hold = int(RAMP_S / dt), int(HOLD_S / dt)
    targets = np.concatenate([np.linspace(j.range[0], j.range[1] + over, n_ramp), np.full(n_hold, j.range[1] + over),
                              np.linspace(j.range[1] + over, j.range[0] - over, n_ramp),
                              np.full(n_hold, j.range[0] - over)])
    act = {name: model.actuator(f"test/{name}").id for name in joints}
    for name, jt in joints.items():
        data.ctrl[act[name]] = jt.range[0]
    qadr = {name: _qadr(model, name) for name in joints}
    dadr = model.jnt_dofadr[_jid(model, joint_name)]
    q, others, speed = [], 0.0, 0.0
    for target in targets:
        data.ctrl[act[joint_name]] = target
        mujoco.mj_step(model, data)
        q.append(data.qpos[qadr[joint_name]])
        speed = max(speed, abs(data.qvel[dadr]))
        for name in joints:
            if name != joint_name:
                others = max(others, abs(data.qpos[qadr[name]] - joints[name].range[0]))
    return np.array(q), others, speed, data


@pytest.mark.parametrize("kind", [k for k in kind_names() if k != "table"])
@pytest.mark.parametrize("seed", SEEDS)
def test_joints_move_through_full_range(kind, seed):
    scene = build_object_scene(kind, seed)
    obj = scene.truth.objects[0]
    M = np.zeros((scene.model.nv, scene.model.nv))
    mujoco.mj_fullM(scene.model, scene.make_data(), M)
    w = 2 * np.pi * DRIVE_FREQ_HZ
    for j in obj.joints:
        dof = scene.model.jnt_dofadr[_jid(scene.model, j.name)]
        m_ii = M[dof, dof]
        act = scene.spec.add_actuator(name=f"test/{j.name}", target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=m_ii * w * w, kv=2 * m_ii * w)
    scene.compile()
    for j in obj.joints:
        q, others, speed, data = _drive(scene, j.name)
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(data.qvel)), j.name
        assert abs(q.max() - j.range[1]) < REACH_TOL[j.type], (j.name, q.max(), j.range)
        assert abs(q[-1] - j.range[0]) < REACH_TOL[j.type], (j.name, q[-1])
        assert others < STILL_TOL, (j.name, others)
        assert speed < MAX_SPEED[j.type], (j.name, speed)
        assert np.all(np.abs(data.qvel) < MAX_SPEED["revolute"])


@pytest.mark.parametrize("kind", kind_names())
def test_nothing_touches_at_rest_or_while_opening(kind):
    scene = build_object_scene(kind, 0)
    model = scene.model
    data = scene.make_data()
    assert data.ncon == 0
    for j in scene.truth.objects[0].joints:
        for frac in np.linspace(0.0, 1.0, 7):
            data = scene.make_data()
            data.qpos[_qadr(model, j.name)] = j.range[0] + frac * (j.range[1] - j.range[0])
            mujoco.mj_forward(model, data)
            deep = [c for c in data.contact[:data.ncon] if c.dist < -PENETRATION_TOL]
            assert not deep, (j.name, frac, [(model.geom(c.geom[0]).name, model.geom(c.geom[1]).name) for c in deep])


@pytest.mark.parametrize("kind", [k for k in kind_names() if k != "table"])
def test_released_parts_stay_where_they_are_left(kind):
    """Damping, dry friction and counterbalancing (flaps) keep parts still under gravity."""
    scene = build_object_scene(kind, 0)
    model = scene.model
    for j in scene.truth.objects[0].joints:
        for frac in (0.0, 0.5, 1.0):
            data = scene.make_data()
            q0 = j.range[0] + frac * (j.range[1] - j.range[0])
            data.qpos[_qadr(model, j.name)] = q0
            for _ in range(int(HOLD_S / model.opt.timestep)):
                mujoco.mj_step(model, data)
            assert abs(data.qpos[_qadr(model, j.name)] - q0) < STILL_TOL, (j.name, frac)


def test_own_parts_are_excluded_from_the_carcass():
    scene = build_object_scene("drawer", 0, n_drawers=3)
    model = scene.model
    pairs = {frozenset((model.body(int(a)).name, model.body(int(b)).name))
             for a, b in zip(model.exclude_signature >> 16, model.exclude_signature & 0xFFFF)}
    names = ["drawer_0", "drawer_0/drawer_0", "drawer_0/drawer_1", "drawer_0/drawer_2"]
    assert all(frozenset((a, b)) in pairs for i, a in enumerate(names) for b in names[i + 1:])


@pytest.mark.parametrize("seed", BUILD_SEEDS)
def test_bar_handles_are_graspable(seed):
    for kind in ("cabinet", "drawer", "refrigerator", "dishwasher", "flip_box", "wall_cabinet", "stove"):
        scene = build_object_scene(kind, seed)
        model, place = scene.model, scene.placements[0]
        T_obj_world = np.linalg.inv(place.T_world_obj)
        for e in scene.truth.objects[0].elements:
            if "bar handle" not in e.detail:
                continue
            g = model.geom(e.geom_names[0])
            assert g.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE and g.contype[0] and g.conaffinity[0]
            assert 0.010 <= 2 * g.size[0] <= 0.020, (kind, e.id)
            x_obj = (T_obj_world @ np.append(e.grasp_point_world, 1.0))[0]
            assert 0.040 <= x_obj - place.size[0] / 2 <= 0.060, (kind, e.id)


@pytest.mark.parametrize("seed", BUILD_SEEDS)
def test_microwave_has_hidden_edge_and_visible_button(seed):
    scene = build_object_scene("microwave", seed)
    model = scene.model
    obj = scene.truth.objects[0]
    labels = sorted(e.label for e in obj.elements)
    assert labels == ["button", "edge"]
    edge = next(e for e in obj.elements if e.label == "edge")
    button = next(e for e in obj.elements if e.label == "button")
    assert not edge.visible and edge.joint == "microwave_0/door_hinge"
    g = model.geom(edge.geom_names[0])
    assert g.group[0] == HIDDEN_GROUP and g.contype[0] and g.conaffinity[0]
    assert button.visible and button.joint is None
    hinge = obj.joints[0]
    assert hinge.type == "revolute" and abs(abs(hinge.direction_world[2]) - 1) < AXIS_UNIT_TOL
    # Hinged on the left as seen from the front: the hinge line lies on the -y (object) side of the door.
    T_obj_world = np.linalg.inv(scene.placements[0].T_world_obj)
    y_hinge = (T_obj_world @ np.append(hinge.point_world, 1))[1]
    y_edge = (T_obj_world @ np.append(edge.grasp_point_world, 1))[1]
    assert y_hinge < 0 < y_edge


@pytest.mark.parametrize("seed", BUILD_SEEDS)
def test_flap_doors_have_horizontal_axes(seed):
    for kind, at_top in (("flip_box", False), ("dishwasher", False), ("wall_cabinet", True)):
        scene = build_object_scene(kind, seed)
        obj = scene.truth.objects[0]
        j = obj.joints[0]
        place = scene.placements[0]
        assert j.type == "revolute" and abs(j.direction_world[2]) < AXIS_UNIT_TOL, kind
        z_obj = j.point_world[2] - place.T_world_obj[2, 3]
        assert (z_obj > 0.9 * place.size[2]) if at_top else (z_obj < 0.5 * place.size[2]), kind


def test_flip_box_front_looks_like_a_drawer_front():
    flip = build_object_scene("flip_box", 0).truth.objects[0]
    assert [e.detail for e in flip.elements] == ["bar handle"]
    drawer = build_object_scene("drawer", 0, width=0.4, depth=0.35, height=0.3, n_drawers=1).truth.objects[0]
    assert {e.label for e in drawer.elements} <= {"handle", "knob"}


@pytest.mark.parametrize("seed", SEEDS)
def test_stove_knobs_turn_about_the_front_normal(seed):
    scene = build_object_scene("stove", seed)
    n = scene.placements[0].front_normal_world
    knobs = [j for j in scene.truth.objects[0].joints if "knob" in j.name]
    assert len(knobs) == 4
    for j in knobs:
        assert j.type == "revolute" and np.allclose(j.direction_world, n, atol=1e-9)
        assert 0 < j.range[1] <= np.pi + 1e-9


def test_registry_covers_required_kinds():
    required = {"cabinet", "drawer", "microwave", "refrigerator", "dishwasher", "flip_box", "wall_cabinet",
                "sliding_door", "stove"}
    assert required <= set(KINDS)
