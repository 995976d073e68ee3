"""Tests of the Panda model: Pinocchio vs MuJoCo kinematics and dynamics, limits, gripper, attaching."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from artisg.errors import InputError, RobotModelError
from robots import panda
from robots.limits import FRANKA_LIMITS
from robots.panda import (
    ARM_ARMATURE,
    FINGER_ARMATURE,
    FINGER_BODY_NAMES,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    Q_HOME,
    PandaIndices,
    attach_panda,
    load_pinocchio,
    panda_spec,
    site_pose,
)

SEED = 20240611
N_CONFIGS = 100
FK_POS_TOL = 1e-9  # [m]
FK_ROT_TOL = 1e-9  # [rad]
MASS_REL_TOL = 1e-9  # max abs difference / max abs entry
LIMIT_TOL = 1e-12
HOME_MARGIN = 0.2  # [rad] Q_HOME keeps this far from every joint limit
HOME_AXIS_TOL = 1e-9  # cosine deficit of the approach axis vs base +x
BAR_RADIUS = 0.0075  # [m] 1.5 cm diameter handle bar
BAR_HALF_LENGTH = 0.06  # [m]
BAR_MASS = 0.3  # [kg]
GAP_TOL = 1.5e-3  # [m] finger gap vs bar diameter (contact penetration included)
BAR_SLIP_TOL = 3e-3  # [m] bar displacement in the TCP frame while the arm moves
BAR_TILT_TOL = 0.05  # [rad] bar rotation in the TCP frame while the arm moves


def rotation_angle(R: np.ndarray) -> float:
    """Angle [rad] of a rotation matrix (3, 3), accurate near zero."""
    # arcsin of the skew part is well conditioned for small angles, unlike arccos(trace)
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.arctan2(np.linalg.norm(w), 0.5 * (np.trace(R) - 1.0)))


def random_configs(rng: np.random.Generator, n: int) -> np.ndarray:
    """n configurations (n, 9): arm uniform within the joint limits, fingers uniform in [0, 0.04] m."""
    arm = rng.uniform(FRANKA_LIMITS.q_min, FRANKA_LIMITS.q_max, size=(n, 7))
    fingers = rng.uniform(0.0, GRIPPER_OPEN, size=(n, 2))
    return np.hstack([arm, fingers])


@pytest.fixture(scope="module")
def pin_panda():
    return load_pinocchio()


@pytest.fixture(scope="module")
def mj_panda():
    model = panda_spec().compile()
    return model, PandaIndices.from_model(model)


def test_tcp_pose_agrees(pin_panda, mj_panda):
    model, idx = mj_panda
    data = mujoco.MjData(model)
    pos_err = rot_err = 0.0
    for q in random_configs(np.random.default_rng(SEED), N_CONFIGS):
        data.qpos[idx.arm_qpos] = q[:7]
        data.qpos[idx.finger_qpos] = q[7:]
        mujoco.mj_kinematics(model, data)
        T_world_tcp_mj = site_pose(data, idx.tcp_site)
        T_base_tcp_pin = pin_panda.tcp_pose(q)
        pos_err = max(pos_err, np.linalg.norm(T_world_tcp_mj[:3, 3] - T_base_tcp_pin[:3, 3]))
        rot_err = max(rot_err, rotation_angle(T_base_tcp_pin[:3, :3].T @ T_world_tcp_mj[:3, :3]))
    assert pos_err < FK_POS_TOL
    assert rot_err < FK_ROT_TOL


def test_mass_matrix_agrees(pin_panda, mj_panda):
    model, idx = mj_panda
    data = mujoco.MjData(model)
    dofs = np.concatenate([idx.arm_dof, idx.finger_dof])
    armature = np.array([ARM_ARMATURE] * 7 + [FINGER_ARMATURE] * 2)
    M_mj = np.zeros((model.nv, model.nv))
    worst = 0.0
    for q in random_configs(np.random.default_rng(SEED + 1), N_CONFIGS):
        data.qpos[idx.arm_qpos] = q[:7]
        data.qpos[idx.finger_qpos] = q[7:]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M_mj)  # MuJoCo 4 signature; data.qM is gone
        M_rigid = M_mj[np.ix_(dofs, dofs)] - np.diag(armature)
        M_pin = pin_panda.mass_matrix(q)
        worst = max(worst, np.abs(M_rigid - M_pin).max() / np.abs(M_pin).max())
    assert np.allclose(model.dof_armature[dofs], armature)
    assert worst < MASS_REL_TOL


def test_limits_match_urdf(pin_panda, mj_panda):
    m = pin_panda.model
    np.testing.assert_allclose(FRANKA_LIMITS.q_min, m.lowerPositionLimit[:7], atol=LIMIT_TOL)
    np.testing.assert_allclose(FRANKA_LIMITS.q_max, m.upperPositionLimit[:7], atol=LIMIT_TOL)
    np.testing.assert_allclose(FRANKA_LIMITS.dq_max, m.velocityLimit[:7], atol=LIMIT_TOL)
    np.testing.assert_allclose(FRANKA_LIMITS.tau_max, m.effortLimit[:7], atol=LIMIT_TOL)
    model, idx = mj_panda
    arm_joints = [model.joint(n).id for n in panda.ARM_JOINT_NAMES]
    np.testing.assert_allclose(model.jnt_range[arm_joints], np.c_[FRANKA_LIMITS.q_min, FRANKA_LIMITS.q_max])
    tau = FRANKA_LIMITS.tau_max
    np.testing.assert_allclose(model.actuator_ctrlrange[idx.arm_actuators], np.c_[-tau, tau])
    np.testing.assert_allclose(model.actuator_ctrlrange[idx.gripper_actuator], [GRIPPER_CLOSED, GRIPPER_OPEN])
    assert FRANKA_LIMITS.control_period == pytest.approx(1e-3)
    assert model.opt.timestep == pytest.approx(FRANKA_LIMITS.control_period)


def test_home_pose(pin_panda, mj_panda):
    assert FRANKA_LIMITS.within_position_limits(Q_HOME, margin=HOME_MARGIN)
    T_base_tcp = pin_panda.tcp_pose(Q_HOME)
    approach, closing = T_base_tcp[:3, 2], T_base_tcp[:3, 1]
    assert approach @ np.array([1.0, 0.0, 0.0]) > 1.0 - HOME_AXIS_TOL  # hand points forward
    assert abs(closing[2]) < HOME_AXIS_TOL  # fingers close horizontally: grasp a vertical bar
    model, idx = mj_panda
    data = mujoco.MjData(model)
    data.qpos[idx.arm_qpos] = Q_HOME
    data.qpos[idx.finger_qpos] = GRIPPER_OPEN
    mujoco.mj_forward(model, data)
    assert data.ncon == 0  # no self-collision at home


def test_model_structure(mj_panda):
    model, _ = mj_panda
    for name in [f"panda_link{i}" for i in range(8)] + ["panda_hand", "panda_hand_tcp", *FINGER_BODY_NAMES]:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0, name
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.impratio == pytest.approx(panda.CONTACT_IMPRATIO)
    assert model.eq_type[model.equality(panda.FINGER_MIMIC_NAME).id] == mujoco.mjtEq.mjEQ_JOINT
    assert model.tendon(panda.GRIPPER_TENDON_NAME).id >= 0


def _bar_scene() -> tuple[mujoco.MjModel, PandaIndices]:
    """The Panda at Q_HOME, open fingers around a free vertical bar welded to the world until released."""
    spec = panda_spec()
    probe = spec.compile()
    probe_idx = PandaIndices.from_model(probe)
    probe_data = mujoco.MjData(probe)
    probe_data.qpos[probe_idx.arm_qpos] = Q_HOME
    mujoco.mj_kinematics(probe, probe_data)
    p_world_tcp = site_pose(probe_data, probe_idx.tcp_site)[:3, 3]
    # qpos0 of the free joint is this pose, so the weld holds the bar exactly there
    bar = spec.worldbody.add_body(name="bar", pos=p_world_tcp)
    bar.add_freejoint(name="bar_free")
    bar.add_geom(
        name="bar", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[BAR_RADIUS, BAR_HALF_LENGTH, 0.0], mass=BAR_MASS
    )
    spec.add_equality(
        name="bar_hold", type=mujoco.mjtEq.mjEQ_WELD, name1="bar", objtype=mujoco.mjtObj.mjOBJ_BODY
    )
    model = spec.compile()
    return model, PandaIndices.from_model(model)


def test_gripper_holds_bar_while_arm_moves():
    model, idx = _bar_scene()
    data = mujoco.MjData(model)
    data.qpos[idx.arm_qpos] = Q_HOME
    data.qpos[idx.finger_qpos] = GRIPPER_OPEN
    mujoco.mj_forward(model, data)
    assert data.ncon == 0  # open fingers clear the bar
    bar_body = model.body("bar").id
    finger_bodies = {model.body(n).id for n in FINGER_BODY_NAMES}

    kp = np.array([800.0, 800.0, 800.0, 800.0, 300.0, 200.0, 100.0])  # [Nm/rad]
    kd = 2.0 * np.sqrt(kp * np.array([2.0, 2.0, 1.0, 1.0, 0.3, 0.3, 0.2]))  # ~critical for rough inertias

    def hold(q_ref: np.ndarray) -> None:
        # joint PD + gravity/Coriolis compensation, the way the arm motors are meant to be used
        q, dq = data.qpos[idx.arm_qpos], data.qvel[idx.arm_dof]
        data.ctrl[idx.arm_actuators] = kp * (q_ref - q) - kd * dq + data.qfrc_bias[idx.arm_dof]

    def bar_in_tcp() -> np.ndarray:
        T_world_tcp = site_pose(data, idx.tcp_site)
        T_world_bar = np.eye(4)
        T_world_bar[:3, :3] = data.xmat[bar_body].reshape(3, 3)
        T_world_bar[:3, 3] = data.xpos[bar_body]
        return np.linalg.inv(T_world_tcp) @ T_world_bar

    data.ctrl[idx.gripper_actuator] = GRIPPER_CLOSED
    for _ in range(400):
        hold(Q_HOME)
        mujoco.mj_step(model, data)
    data.eq_active[model.equality("bar_hold").id] = 0  # from now on only the fingers hold the bar
    T_tcp_bar0 = bar_in_tcp()

    dq_goal = np.array([0.5, -0.3, 0.3, 0.4, 0.5, -0.5, 0.8])  # [rad]
    n_move, n_settle = 1000, 300
    for i in range(n_move + n_settle):
        s = min(i / n_move, 1.0)
        hold(Q_HOME + (10 * s**3 - 15 * s**4 + 6 * s**5) * dq_goal)  # min-jerk
        mujoco.mj_step(model, data)

    assert np.abs(data.qpos[idx.arm_qpos] - (Q_HOME + dq_goal)).max() < 0.01  # the arm did move
    T_tcp_bar = bar_in_tcp()
    assert np.linalg.norm(T_tcp_bar[:3, 3] - T_tcp_bar0[:3, 3]) < BAR_SLIP_TOL
    assert rotation_angle(T_tcp_bar0[:3, :3].T @ T_tcp_bar[:3, :3]) < BAR_TILT_TOL
    gap = data.qpos[idx.finger_qpos].sum()
    assert abs(gap - 2 * BAR_RADIUS) < GAP_TOL
    touching = {
        model.geom_bodyid[g]
        for c in data.contact[: data.ncon]
        for g, other in ((c.geom1, c.geom2), (c.geom2, c.geom1))
        if model.geom_bodyid[other] == bar_body
    }
    assert finger_bodies <= touching  # both fingers touch the bar


def test_attach_panda_places_base(pin_panda):
    rng = np.random.default_rng(SEED + 2)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(-np.pi, np.pi)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    T_world_base = np.eye(4)
    T_world_base[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    T_world_base[:3, 3] = rng.uniform(-2.0, 2.0, size=3)

    scene = mujoco.MjSpec()
    scene.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    base = attach_panda(scene, T_world_base, prefix="panda/")
    attach_panda(scene, np.eye(4), prefix="other/")  # a second robot with its own names
    assert base.name == "panda/panda_link0"
    model = scene.compile()
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.impratio == pytest.approx(panda.CONTACT_IMPRATIO)
    assert model.site("panda/tcp").id >= 0 and model.actuator("panda/panda_gripper").id >= 0
    assert model.tendon("panda/panda_gripper").id >= 0 and model.equality("panda/panda_finger_mimic").id >= 0
    idx = PandaIndices.from_model(model, "panda/")
    data = mujoco.MjData(model)
    for q in random_configs(rng, 10):
        data.qpos[idx.arm_qpos] = q[:7]
        data.qpos[idx.finger_qpos] = q[7:]
        mujoco.mj_kinematics(model, data)
        T_world_tcp = site_pose(data, idx.tcp_site)
        T_world_tcp_pin = T_world_base @ pin_panda.tcp_pose(q)
        assert np.linalg.norm(T_world_tcp[:3, 3] - T_world_tcp_pin[:3, 3]) < FK_POS_TOL
        assert rotation_angle(T_world_tcp_pin[:3, :3].T @ T_world_tcp[:3, :3]) < FK_ROT_TOL


def test_attach_panda_rejects_bad_input():
    scene = mujoco.MjSpec()
    attach_panda(scene, np.eye(4))
    with pytest.raises(InputError, match="prefix"):
        attach_panda(scene, np.eye(4))
    with pytest.raises(InputError, match="4x4"):
        attach_panda(scene, np.eye(3), prefix="b/")
    with pytest.raises(InputError, match="rotation"):
        attach_panda(scene, np.diag([1.0, 1.0, -1.0, 1.0]), prefix="c/")
    with pytest.raises(RobotModelError, match="prefix"):
        PandaIndices.from_model(scene.compile(), "nobody/")


def test_pinocchio_rejects_bad_q(pin_panda):
    with pytest.raises(InputError, match="shape"):
        pin_panda.tcp_pose(np.zeros(8))


def test_missing_description_raises(monkeypatch, tmp_path):
    panda.panda_description_dir.cache_clear()
    monkeypatch.setattr(panda, "_site_package_dirs", lambda: [tmp_path])
    try:
        with pytest.raises(RobotModelError, match="example-robot-data"):
            panda.panda_description_dir()
    finally:
        monkeypatch.undo()
        panda.panda_description_dir.cache_clear()
