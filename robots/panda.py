"""The Franka Panda built from one URDF for both Pinocchio (kinematics, dynamics) and MuJoCo (simulation).

Source: example-robot-data's ``panda_description/urdf/panda.urdf`` (7 arm joints and the
two prismatic finger joints), read from the installed package; nothing is downloaded.

MuJoCo model (``panda_spec``), joint order panda_joint1..7, panda_finger_joint1, panda_finger_joint2:

- Arm actuators ``panda_motor1..7``: torque motors, gear 1, ctrl [Nm] clipped to
  ``FRANKA_LIMITS.tau_max``. There is no built-in gravity compensation (no body
  ``gravcomp``), so the commanded torque carries the whole load, as on the real arm.
  A controller adds it itself::

      ctrl[arm] = tau_feedback + data.qfrc_bias[arm_dof]          # gravity + Coriolis
      # computed torque: tau_feedback = M_arm @ (ddq_ref + Kd de + Kp e),
      # M from mj_fullM(model, data, M) (includes ARM_ARMATURE) or Pinocchio's M + diag(ARM_ARMATURE)

  ``data.qfrc_bias`` holds the gravity and Coriolis forces of the whole tree (fingers
  and any tool attached to the hand included). Joint damping ``ARM_DAMPING`` acts on
  top (``data.qfrc_passive``); cancel it with ``-qfrc_passive`` if the controller wants.
- Armature ``ARM_ARMATURE`` [kg m^2] stands for the reflected rotor inertia of the
  Panda's drives (order 0.1 kg m^2) and keeps the light wrist stable at 1-2 ms steps.
  Pinocchio's model has no armature: MuJoCo's M equals Pinocchio's M + diag(armature).
- Gripper: a fixed tendon ``panda_gripper`` = 0.5 (finger1 + finger2) [m] (the mean
  finger travel, i.e. half the finger gap) driven by one position actuator
  ``panda_gripper`` with ctrl in [GRIPPER_CLOSED, GRIPPER_OPEN] [m]; the URDF mimic
  is a joint equality ``panda_finger_mimic``. Finger geoms get armature, stiff contacts
  (solref FINGER_SOLREF), high friction and contact priority so their settings win
  against any object they touch; the scene needs elliptic cones and a high impratio
  (``configure_contact_options``), otherwise a 1-2 cm handle slips.
- Site ``tcp`` at ``panda_hand_tcp`` (between the finger pads, z along the approach
  direction, y along the finger motion). Self-collisions the SRDF declares impossible
  or adjacent are excluded.
"""

from __future__ import annotations

import re
import site
import sys
import sysconfig
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from artisg.errors import InputError, RobotModelError
from robots.limits import FRANKA_LIMITS

if TYPE_CHECKING:
    import pinocchio

PANDA_DESCRIPTION_RELPATH = Path("cmeel.prefix/share/example-robot-data/robots/panda_description")
URDF_RELPATH = Path("urdf/panda.urdf")
SRDF_RELPATH = Path("srdf/panda.srdf")
COLLISION_MESH_RELPATH = Path("meshes/collision")

ARM_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")
ARM_ACTUATOR_NAMES = tuple(f"panda_motor{i}" for i in range(1, 8))
GRIPPER_ACTUATOR_NAME = "panda_gripper"
GRIPPER_TENDON_NAME = "panda_gripper"
FINGER_MIMIC_NAME = "panda_finger_mimic"
BASE_BODY_NAME = "panda_link0"
MOUNT_BODY_NAME = "mount"  # the mocap body a mobile base mounts panda_link0 on (attach_panda(mocap=True))
HAND_BODY_NAME = "panda_hand"
FINGER_BODY_NAMES = ("panda_leftfinger", "panda_rightfinger")
FINGER_PAD_GEOM_NAMES = ("panda_leftfinger_pad", "panda_rightfinger_pad")
TCP_FRAME_NAME = "panda_hand_tcp"
TCP_SITE_NAME = "tcp"

ARM_ARMATURE = 0.1  # [kg m^2] reflected rotor inertia, every arm joint
ARM_DAMPING = 0.5  # [Nm s/rad] viscous joint friction, every arm joint
FINGER_ARMATURE = 0.05  # [kg] light fingers pass through a thin bar without it
FINGER_DAMPING = 0.3  # [N s/m] the URDF's value
FINGER_SOLREF = (0.005, 1.0)  # (timeconst [s], dampratio); needs a time step <= 2.5 ms
FINGER_FRICTION = (1.5, 0.01, 0.0001)  # (sliding [-], torsional [m], rolling [m])
FINGER_CONDIM = 4  # sliding + torsional friction
FINGER_PRIORITY = 1  # finger contact parameters win over the touched geom's
GRIPPER_KP = 10000.0  # [N/m] on the tendon; squeezes a 1.5 cm bar with ~75 N
GRIPPER_FORCE_MAX = 100.0  # [N] on the tendon, i.e. 50 N per finger
CONTACT_IMPRATIO = 10.0  # frictional-to-normal constraint impedance ratio
SIM_TIMESTEP = FRANKA_LIMITS.control_period  # [s] 1 kHz, the real control rate

GRIPPER_OPEN = 0.04  # [m] gripper ctrl: fingers 80 mm apart
GRIPPER_CLOSED = 0.0  # [m] gripper ctrl: fingers touching

# Hand horizontal, pointing along base +x (TCP z = base x), fingers closing along
# base y: grasps a vertical handle in front of the robot. Planar arm (q1=q3=q5=0),
# so q6 = q2 - q4 + pi/2 makes the approach exactly horizontal; TCP at
# (0.49, 0, 0.72) m in the base frame, >= 0.38 rad from every limit.
Q_HOME = np.array([0.0, -0.6, 0.0, -2.4, 0.0, 1.8 + np.pi / 2, np.pi / 4])
Q_HOME.setflags(write=False)


def _site_package_dirs() -> list[Path]:
    dirs: list[str] = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    try:
        dirs += site.getsitepackages()
    except AttributeError:  # some virtualenv layouts lack it
        pass
    dirs.append(site.getusersitepackages())
    dirs += [p for p in sys.path if p]
    seen: dict[str, None] = {}
    for d in dirs:
        seen.setdefault(str(Path(d).resolve()), None)
    return [Path(d) for d in seen]


@lru_cache(maxsize=1)
def panda_description_dir() -> Path:
    """Directory of example-robot-data's ``panda_description`` (holds urdf/, srdf/, meshes/).

    Searched in every site-packages directory and sys.path entry.
    Raises RobotModelError if example-robot-data is not installed.
    """
    searched = _site_package_dirs()
    for d in searched:
        candidate = d / PANDA_DESCRIPTION_RELPATH
        if (candidate / URDF_RELPATH).is_file():
            return candidate
    raise RobotModelError(
        f"Panda URDF not found: no {PANDA_DESCRIPTION_RELPATH / URDF_RELPATH} under any of "
        f"{[str(d) for d in searched]}; install the 'example-robot-data' package (pip, cmeel)"
    )


def urdf_text() -> str:
    """The Panda URDF as shipped (7 arm joints + 2 finger joints, mesh paths as package://)."""
    return (panda_description_dir() / URDF_RELPATH).read_text()


def _srdf_disabled_pairs() -> list[tuple[str, str]]:
    root = ET.parse(panda_description_dir() / SRDF_RELPATH).getroot()
    return [(e.get("link1"), e.get("link2")) for e in root.iter("disable_collisions")]


# --------------------------------------------------------------------------- Pinocchio


@dataclass(frozen=True)
class PandaPinocchio:
    """Pinocchio model of the Panda (nq = nv = 9: 7 arm joints, then the two finger joints).

    Joint positions ``q`` are shape (7,) (fingers taken at 0, closed) or (9,) [rad, m].
    The cached ``data`` makes the helpers non-reentrant: use one instance per thread.

    Attributes:
        model: pinocchio.Model built from the URDF; fixed base at the world origin.
        data: pinocchio.Data scratch space for the helpers.
        tcp_frame_id: id of the ``panda_hand_tcp`` frame.
    """

    model: "pinocchio.Model"
    data: "pinocchio.Data"
    tcp_frame_id: int

    def full_q(self, q: np.ndarray) -> np.ndarray:
        """Pad arm joints (7,) to the model's (9,) with closed fingers; pass (9,) through."""
        q = np.asarray(q, dtype=float)
        if q.shape == (self.model.nq,):
            return q
        if q.shape == (len(ARM_JOINT_NAMES),):
            return np.concatenate([q, np.zeros(self.model.nq - q.size)])
        raise InputError(f"Panda q must have shape (7,) or ({self.model.nq},), got {q.shape}")

    def tcp_pose(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp, 4x4, of the ``panda_hand_tcp`` frame at q, shape (7,) or (9,)."""
        import pinocchio as pin

        pin.framesForwardKinematics(self.model, self.data, self.full_q(q))
        return self.data.oMf[self.tcp_frame_id].homogeneous.copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix M(q), shape (9, 9) [kg m^2, kg m, kg], rigid bodies only (no armature)."""
        import pinocchio as pin

        M = pin.crba(self.model, self.data, self.full_q(q))
        return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle only


def load_pinocchio() -> PandaPinocchio:
    """Build the Panda's Pinocchio model from the URDF text; the finger mimic is not applied."""
    import pinocchio as pin

    model = pin.buildModelFromXML(urdf_text())
    if not model.existFrame(TCP_FRAME_NAME):
        raise RobotModelError(f"Panda URDF has no frame {TCP_FRAME_NAME!r}")
    return PandaPinocchio(model=model, data=model.createData(), tcp_frame_id=model.getFrameId(TCP_FRAME_NAME))


# --------------------------------------------------------------------------- MuJoCo


def configure_contact_options(spec: mujoco.MjSpec) -> None:
    """Set the scene-level contact options the Panda's grasp needs on ``spec``.

    Elliptic friction cones and impratio CONTACT_IMPRATIO: with pyramidal cones a
    grasped 1-2 cm handle slips. These are options of the whole model, so call this on
    the spec that is finally compiled (``attach_panda`` does it for its scene).
    """
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = CONTACT_IMPRATIO


def _mujoco_urdf_text() -> str:
    mesh_dir = panda_description_dir() / COLLISION_MESH_RELPATH
    # MuJoCo reads package:// literally; strippath + meshdir points it at the STLs.
    # DAE visuals cannot be decoded: discard them, the collision meshes are drawn.
    # fusestatic=false keeps panda_hand and panda_hand_tcp as bodies.
    compiler = (
        f'<mujoco><compiler meshdir="{mesh_dir}" strippath="true" '
        'fusestatic="false" discardvisual="true"/></mujoco>'
    )
    text, n = re.subn(r"(<robot\b[^>]*>)", lambda m: m.group(1) + compiler, urdf_text(), count=1)
    if n != 1:
        raise RobotModelError("Panda URDF has no <robot> element")
    return text


def _name_geoms(spec: mujoco.MjSpec) -> None:
    for body in spec.bodies:
        geoms = [g for g in spec.geoms if g.parent.name == body.name]
        if body.name in FINGER_BODY_NAMES:
            # The rubber tip is the box farthest along the finger (largest z).
            pad = max(geoms, key=lambda g: g.pos[2])
            k = 0
            for g in geoms:
                if g is pad:
                    g.name = f"{body.name}_pad"
                else:
                    g.name = f"{body.name}_collision{k}"
                    k += 1
        else:
            for k, g in enumerate(geoms):
                g.name = f"{body.name}_collision" if len(geoms) == 1 else f"{body.name}_collision{k}"


def _robot_spec() -> mujoco.MjSpec:
    # The robot alone, scene options left at their defaults so attaching it raises no
    # option conflict with the scene.
    try:
        spec = mujoco.MjSpec.from_string(_mujoco_urdf_text())
    except ValueError as e:
        raise RobotModelError(f"MuJoCo cannot load the Panda URDF: {e}") from e
    spec.modelname = "panda"
    missing = [n for n in ARM_JOINT_NAMES + FINGER_JOINT_NAMES if spec.joint(n) is None]
    if missing:
        raise RobotModelError(f"Panda URDF lacks joints {missing}")

    _name_geoms(spec)
    for name in ARM_JOINT_NAMES:
        joint = spec.joint(name)
        joint.armature = ARM_ARMATURE
        joint.damping = [ARM_DAMPING, 0.0, 0.0]  # MuJoCo 4: damping is a 3-vector
    for name in FINGER_JOINT_NAMES:
        joint = spec.joint(name)
        joint.armature = FINGER_ARMATURE
        joint.damping = [FINGER_DAMPING, 0.0, 0.0]

    for geom in spec.geoms:
        if geom.parent.name in FINGER_BODY_NAMES:
            geom.solref = list(FINGER_SOLREF)
            geom.friction = list(FINGER_FRICTION)
            geom.condim = FINGER_CONDIM
            geom.priority = FINGER_PRIORITY

    for name, joint, tau in zip(ARM_ACTUATOR_NAMES, ARM_JOINT_NAMES, FRANKA_LIMITS.tau_max):
        act = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrllimited = True
        act.ctrlrange = [-tau, tau]

    mimic = [e for e in spec.equalities if e.type == mujoco.mjtEq.mjEQ_JOINT]
    if len(mimic) != 1:
        raise RobotModelError(f"expected one finger mimic equality from the URDF, found {len(mimic)}")
    mimic[0].name = FINGER_MIMIC_NAME
    mimic[0].solref = list(FINGER_SOLREF)

    tendon = spec.add_tendon(name=GRIPPER_TENDON_NAME)
    for name in FINGER_JOINT_NAMES:
        tendon.wrap_joint(name, 0.5)
    grip = spec.add_actuator(
        name=GRIPPER_ACTUATOR_NAME, target=GRIPPER_TENDON_NAME, trntype=mujoco.mjtTrn.mjTRN_TENDON
    )
    grip.set_to_position(kp=GRIPPER_KP, dampratio=1.0)
    grip.ctrllimited = True
    grip.ctrlrange = [GRIPPER_CLOSED, GRIPPER_OPEN]
    grip.forcelimited = True
    grip.forcerange = [-GRIPPER_FORCE_MAX, GRIPPER_FORCE_MAX]

    spec.body(TCP_FRAME_NAME).add_site(name=TCP_SITE_NAME, size=[0.005, 0.0, 0.0], group=3)

    body_names = {b.name for b in spec.bodies}
    for link1, link2 in _srdf_disabled_pairs():
        if link1 in body_names and link2 in body_names:
            spec.add_exclude(bodyname1=link1, bodyname2=link2)
    return spec


def panda_spec() -> mujoco.MjSpec:
    """The Panda as a MuJoCo spec, base ``panda_link0`` welded to the world origin.

    Holds the arm motors, the tendon gripper, the ``tcp`` site and the contact settings
    described in the module docstring. Scene options: time step SIM_TIMESTEP (1 kHz),
    implicitfast integration, ``configure_contact_options``. Each call builds a fresh spec.
    Raises RobotModelError if the URDF is missing or cannot be loaded.
    """
    spec = _robot_spec()
    spec.option.timestep = SIM_TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    configure_contact_options(spec)
    return spec


def attach_panda(
    scene_spec: mujoco.MjSpec, T_world_base: np.ndarray, prefix: str = "panda/", mocap: bool = False
) -> mujoco.MjsBody:
    """Insert a fresh Panda into ``scene_spec`` with its base ``panda_link0`` at T_world_base.

    Every name of the robot (bodies, joints, geoms, actuators, tendon, equality, site)
    gets ``prefix``: e.g. site ``panda/tcp``, actuator ``panda/panda_motor1``. Also
    calls ``configure_contact_options(scene_spec)``; the scene's time step is left alone
    (the finger contacts want <= 2.5 ms; SIM_TIMESTEP is 1 ms).

    Args:
        scene_spec: the scene to extend, modified in place.
        T_world_base: 4x4 rigid transform of the robot base in the scene's world frame [m].
        prefix: name prefix, must be unique within the scene.
        mocap: mount the base on a mocap body (``prefix + "mount"``) instead of a fixed frame, so that it
            can be moved between physics steps (a mobile base: ``data.mocap_pos`` / ``mocap_quat``).

    Returns:
        The attached base body (``prefix + "panda_link0"``) in ``scene_spec``.
    """
    T = np.asarray(T_world_base, dtype=float)
    if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(f"T_world_base must be a 4x4 homogeneous transform, got {T!r}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise InputError(f"T_world_base rotation is not a proper rotation matrix: {R!r}")
    if scene_spec.body(prefix + BASE_BODY_NAME) is not None:
        raise InputError(f"scene already holds a body {prefix + BASE_BODY_NAME!r}; pick another prefix")
    quat_wxyz = np.zeros(4)
    mujoco.mju_mat2Quat(quat_wxyz, R.flatten())
    if mocap:
        mount = scene_spec.worldbody.add_body(name=prefix + MOUNT_BODY_NAME, mocap=True, pos=T[:3, 3], quat=quat_wxyz)
        frame = mount.add_frame()
    else:
        frame = scene_spec.worldbody.add_frame(pos=T[:3, 3], quat=quat_wxyz)
    robot = _robot_spec()
    frame.attach_body(robot.body(BASE_BODY_NAME), prefix, "")
    configure_contact_options(scene_spec)
    return scene_spec.body(prefix + BASE_BODY_NAME)


@dataclass(frozen=True)
class PandaIndices:
    """Addresses of one Panda inside a compiled MuJoCo model.

    Attributes:
        arm_qpos: qpos addresses of panda_joint1..7, shape (7,).
        arm_dof: dof (qvel, qfrc) addresses of panda_joint1..7, shape (7,).
        finger_qpos: qpos addresses of the two finger joints, shape (2,).
        finger_dof: dof addresses of the two finger joints, shape (2,).
        arm_actuators: actuator ids of panda_motor1..7, shape (7,).
        gripper_actuator: actuator id of the gripper.
        tcp_site: site id of the TCP.
    """

    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    finger_qpos: np.ndarray
    finger_dof: np.ndarray
    arm_actuators: np.ndarray
    gripper_actuator: int
    tcp_site: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel, prefix: str = "") -> "PandaIndices":
        """Look up the Panda named with ``prefix`` ("" for ``panda_spec``, "panda/" after attach_panda)."""

        def lookup(objtype: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(model, objtype, prefix + name)
            if i < 0:
                raise RobotModelError(
                    f"model has no {objtype.name.removeprefix('mjOBJ_').lower()} {prefix + name!r}; "
                    f"is {prefix!r} the prefix the Panda was attached with?"
                )
            return i

        arm_j = [lookup(mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINT_NAMES]
        fin_j = [lookup(mujoco.mjtObj.mjOBJ_JOINT, n) for n in FINGER_JOINT_NAMES]
        return cls(
            arm_qpos=model.jnt_qposadr[arm_j].copy(),
            arm_dof=model.jnt_dofadr[arm_j].copy(),
            finger_qpos=model.jnt_qposadr[fin_j].copy(),
            finger_dof=model.jnt_dofadr[fin_j].copy(),
            arm_actuators=np.array([lookup(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ARM_ACTUATOR_NAMES]),
            gripper_actuator=lookup(mujoco.mjtObj.mjOBJ_ACTUATOR, GRIPPER_ACTUATOR_NAME),
            tcp_site=lookup(mujoco.mjtObj.mjOBJ_SITE, TCP_SITE_NAME),
        )


def site_pose(data: mujoco.MjData, site_id: int) -> np.ndarray:
    """T_world_site, 4x4, of a site from the last forward pass (``mj_forward``/``mj_kinematics``)."""
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[site_id].reshape(3, 3)
    T[:3, 3] = data.site_xpos[site_id]
    return T
