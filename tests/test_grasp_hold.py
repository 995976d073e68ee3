"""The Panda's two-finger grasp holds a horizontal bar on a hinged flap while the hand pitches with it.

The oven-door case: a bar parallel to a horizontal hinge, the hand carried by the executor's
compliant joint controller along an arc a few cm off the flap's own (an estimated axis), so the
bar has to turn inside the pinch. The test measures the bar's pose in the TCP frame: it may turn
as the geometry needs, but not slide along the pads, and the flap has to follow the hand. The
flap is hinged above the bar (a lift-up flap, the hand pitches up): from the horizontal grasp
at Q_HOME a flip-down arc would take joint 6 past its limit; for the gravity-compensated flap
the pinch sees the same loads either way.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from artisg.sim.catalogue.builder import FLAP_JOINT
from executor.control import COMPLIANT_WN, JointImpedanceController
from robots.panda import (
    ARM_JOINT_NAMES,
    FINGER_BODY_NAMES,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    Q_HOME,
    PandaIndices,
    load_pinocchio,
    panda_spec,
    site_pose,
)

BAR_RADIUS_M = 0.007  # [m] 1.4 cm bar, the catalogue's bar handles are 1.2-1.8 cm
BAR_HALF_LENGTH_M = 0.1  # [m]
FLAP_RADIUS_M = 0.3  # [m] hinge axis to bar axis
FLAP_MASS_KG = 3.0  # [kg] gravity compensated, like the catalogue's flaps
FLAP_PANEL_HALF_M = (0.01, 0.15, FLAP_RADIUS_M / 2)  # [m] box half sizes in the world frame at rest
OPENING_RAD = 1.0  # [rad] the hand pitches by this much with the flap
# The hand's arc is centred HINGE_ERROR_M from the true hinge (towards the robot, like a demonstration's axis
# estimate off by a few cm): the compliant arm and the pinch absorb the mismatch, the bar turning in the fingers.
HINGE_ERROR_M = 0.03  # [m]
FLAP_FRICTION_NM = 1.0  # [N m] dry hinge friction: a stiffer flap than the catalogue's, to load the pinch
GRASP_S = 0.4  # [s] fingers close on the bar before the move
MOVE_S = 2.5  # [s] min-jerk along the arc
SETTLE_S = 0.3  # [s]
N_WAYPOINTS = 41  # IK poses along the arc
IK_ITERATIONS = 30
IK_DAMPING = 1e-4  # [-] damped least squares
IK_POS_TOL_M = 1e-5  # [m]
# Measured with robots.panda's settings: opening 0.964 rad, bar slide 0.8 mm, bar turn 0.052 rad (the arc
# mismatch needs ~0.04). Pyramidal cones slid 1.7 mm, impratio 1 4.3 mm, finger solref 0.02 s 2.4 mm; the
# pinch is deep inside its friction cone (friction 0.5 or condim 3 changed nothing): what lets the bar slide
# is the softness of the friction constraint.
OPENING_MIN_RAD = 0.95  # [rad] the flap followed the hand
BAR_SLIP_TOL_M = 1.5e-3  # [m] bar centre displacement in the TCP frame during the move
BAR_TURN_TOL_RAD = 0.08  # [rad] flap rotation relative to the hand during the move
FLAP_REST_SPEED = 0.05  # [rad/s] the flap stopped with the hand


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    return Rotation.from_rotvec(angle * np.asarray(axis, float)).as_matrix()


def _ik(pin_panda, T_goal: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Arm joints [rad] (7,) putting the TCP at T_goal (4x4, base = world), damped least squares from q0."""
    import pinocchio as pin

    model, data, fid = pin_panda.model, pin_panda.data, pin_panda.tcp_frame_id
    goal = pin.SE3(T_goal[:3, :3], T_goal[:3, 3])
    q = pin_panda.full_q(q0).copy()
    for _ in range(IK_ITERATIONS):
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(data.oMf[fid].actInv(goal)).vector  # in the TCP frame
        if np.linalg.norm(err) < IK_POS_TOL_M:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)[:, :7]
        q[:7] += J.T @ np.linalg.solve(J @ J.T + IK_DAMPING * np.eye(6), err)
    return q[:7]


def build_flap_scene():
    """The Panda (gravity compensated by its drives) at its grasp pose, a flap hinged FLAP_RADIUS_M above the TCP.

    Returns (model, indices, pinocchio model, q_grasp, centre of the hand's arc [m], hinge axis, T_world_tcp at the grasp).
    """
    pin_panda = load_pinocchio()
    q_grasp = Q_HOME.copy()
    q_grasp[6] += np.pi / 2  # fingers close vertically, across a horizontal bar
    T0 = pin_panda.tcp_pose(q_grasp)
    p0, approach, bar_dir = T0[:3, 3], T0[:3, 2], T0[:3, 0]
    up = np.array([0.0, 0.0, 1.0])
    hinge = p0 + FLAP_RADIUS_M * up
    arc_centre = hinge - HINGE_ERROR_M * approach
    axis = np.cross(-up, -approach)  # opening swings the bar towards the robot, then up
    axis /= np.linalg.norm(axis)

    spec = panda_spec()
    for body in spec.bodies:  # the drives compensate the robot's gravity, like the Franka
        if body.name != "world":
            body.gravcomp = 1.0
    for name in ARM_JOINT_NAMES:
        spec.joint(name).actgravcomp = True
    flap = spec.worldbody.add_body(name="flap", pos=hinge, gravcomp=1.0)
    flap.add_joint(name="flap_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis,
                   damping=[FLAP_JOINT.damping, 0.0, 0.0], frictionloss=FLAP_FRICTION_NM,
                   armature=FLAP_JOINT.armature)
    bar = flap.add_geom(name="bar", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[BAR_RADIUS_M, 0.0, 0.0], mass=0.2)
    bar.fromto = [*(-FLAP_RADIUS_M * up - BAR_HALF_LENGTH_M * bar_dir), *(-FLAP_RADIUS_M * up + BAR_HALF_LENGTH_M * bar_dir)]
    flap.add_geom(name="panel", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(FLAP_PANEL_HALF_M),
                  pos=0.05 * approach - FLAP_PANEL_HALF_M[2] * up, mass=FLAP_MASS_KG, contype=0, conaffinity=0)
    model = spec.compile()
    return model, PandaIndices.from_model(model), pin_panda, q_grasp, arc_centre, axis, T0


def carry_flap(scene) -> dict:
    """Grasp the bar, carry the flap along its arc, settle; returns the figures the test checks and per-step series."""
    model, idx, pin_panda, q_grasp, arc_centre, axis, T0 = scene
    data = mujoco.MjData(model)
    data.qpos[idx.arm_qpos] = q_grasp
    data.qpos[idx.finger_qpos] = GRIPPER_OPEN
    data.ctrl[idx.gripper_actuator] = GRIPPER_CLOSED
    mujoco.mj_forward(model, data)
    assert data.ncon == 0  # open fingers clear the bar

    # The hand's path: the grasp pose turned about the arc centre, HINGE_ERROR_M from the true hinge.
    thetas = np.linspace(0.0, OPENING_RAD, N_WAYPOINTS)
    q_way = [q_grasp]
    for th in thetas[1:]:
        R = _axis_rotation(axis, th)
        T = np.eye(4)
        T[:3, :3] = R @ T0[:3, :3]
        T[:3, 3] = arc_centre + R @ (T0[:3, 3] - arc_centre)
        q_way.append(_ik(pin_panda, T, q_way[-1]))
    path = CubicSpline(thetas, np.array(q_way), axis=0)

    ctrl = JointImpedanceController(pinocchio=pin_panda)
    dt = model.opt.timestep
    ctrl.reset(dt)
    bar_geom, bar_body = model.geom("bar").id, model.body("flap").id
    flap_dof = model.jnt_dofadr[model.joint("flap_hinge").id]
    flap_qpos = model.jnt_qposadr[model.joint("flap_hinge").id]

    def bar_in_tcp() -> np.ndarray:
        """T_tcp_bar, 4x4: the bar's centre and the flap's orientation in the TCP frame."""
        T_world_bar = np.eye(4)
        T_world_bar[:3, :3] = data.geom_xmat[bar_geom].reshape(3, 3)
        T_world_bar[:3, 3] = data.geom_xpos[bar_geom]
        return np.linalg.inv(site_pose(data, idx.tcp_site)) @ T_world_bar

    n_grasp, n_move, n_settle = (int(round(s / dt)) for s in (GRASP_S, MOVE_S, SETTLE_S))
    slip, turn = 0.0, 0.0
    T_tcp_bar0 = None
    series = []
    for k in range(n_grasp + n_move + n_settle):
        s = min(max(k - n_grasp, 0) / n_move, 1.0)
        # min-jerk time law theta(t) and its derivatives [rad, rad/s, rad/s^2]
        th = OPENING_RAD * (10 * s**3 - 15 * s**4 + 6 * s**5)
        inside = 0 < k - n_grasp < n_move
        thd = OPENING_RAD * (30 * s**2 - 60 * s**3 + 30 * s**4) / MOVE_S if inside else 0.0
        thdd = OPENING_RAD * (60 * s - 180 * s**2 + 120 * s**3) / MOVE_S**2 if inside else 0.0
        q_ref, dq, ddq = path(th), path(th, 1), path(th, 2)
        qd_ref, qdd_ref = dq * thd, ddq * thd**2 + dq * thdd
        q, qd = data.qpos[idx.arm_qpos], data.qvel[idx.arm_dof]
        data.ctrl[idx.arm_actuators] = ctrl.torque(q, qd, q_ref, qd_ref, qdd_ref, COMPLIANT_WN)
        mujoco.mj_step(model, data)
        if k == n_grasp - 1:
            T_tcp_bar0 = bar_in_tcp()
        elif k >= n_grasp:
            T_tcp_bar = bar_in_tcp()
            slip = max(slip, float(np.linalg.norm(T_tcp_bar[:3, 3] - T_tcp_bar0[:3, 3])))
            turn = max(turn, float(Rotation.from_matrix(T_tcp_bar0[:3, :3].T @ T_tcp_bar[:3, :3]).magnitude()))
            series.append((th, float(data.qpos[flap_qpos]), T_tcp_bar[:3, 3] - T_tcp_bar0[:3, 3],
                           float(np.abs(q_ref - data.qpos[idx.arm_qpos]).max()),
                           float(data.actuator_force[idx.gripper_actuator]), int(data.ncon)))
    touching = {
        model.geom_bodyid[g]
        for c in data.contact[: data.ncon]
        for g, other in ((c.geom1, c.geom2), (c.geom2, c.geom1))
        if model.geom_bodyid[other] == bar_body
    }
    return dict(opening=float(data.qpos[flap_qpos]), slip=slip, turn=turn, flap_speed=float(data.qvel[flap_dof]),
                both_fingers={model.body(n).id for n in FINGER_BODY_NAMES} <= touching, series=series)


@pytest.fixture(scope="module")
def flap_scene():
    return build_flap_scene()


def test_flap_bar_held_while_hand_pitches(flap_scene):
    r = carry_flap(flap_scene)
    assert r["opening"] > OPENING_MIN_RAD, r["opening"]
    assert r["slip"] < BAR_SLIP_TOL_M, r["slip"]
    assert r["turn"] < BAR_TURN_TOL_RAD, r["turn"]
    assert abs(r["flap_speed"]) < FLAP_REST_SPEED
    assert r["both_fingers"]  # both fingers still hold it
