"""The simulated demonstrator: a person opening one element with the UMI gripper, filmed by a head-mounted RGB-D camera.

World frame: the simulation's (z up, metres). The motion is kinematic: the element's
joint follows a minimum-jerk profile, the gripper tip is the element's grasp frame
times a small grasp offset and hand tremor, and the head camera follows a person who
(with ``registration="anchor"``) first looks at the wall anchor marker, walks to the
element, reaches, grasps, opens and holds. ``plan_demo`` builds that motion;
``demonstrate`` renders it (colour and depth with ``SensorNoise``), writes SLAM poses
into a demonstration folder (``artisg.demo``) and the ground truth into a separate
file. Quaternions in the truth file are [x, y, z, w].
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from artisg.atomic import atomic_write_bytes
from artisg.demo.folder import REGISTRATIONS, DemoWriter
from artisg.errors import InputError, SceneError
from artisg.progress import progress as progress_bar
from artisg.sim.anchor import PlacedAnchor, add_anchor_marker, anchor_plate_half_side_m, scene_anchor
from artisg.sim.ground_truth import ElementTruth, JointTruth
from artisg.sim.records import closed_data, subtree_bodies
from artisg.sim.scanner import (DEFAULT_HEIGHT, DEFAULT_WIDTH, EYE_HEIGHT_M, EYE_HEIGHT_SPREAD_M, FOVY_DEG,
                                VISIBLE_GEOM_GROUPS, ScanRenderer, look_at_opencv, marker_in_sight)
from artisg.sim.sensor_noise import SensorNoise, apply_color_noise, apply_depth_noise, slam_poses
from artisg.sim.sim_scene import SimScene
from artisg.transforms import invert_transform, make_transform, quat_wxyz_from_xyzw
from artisg.validation import check_number
from robots.tracking_sphere import DEFAULT_DESIGN, generate_layout
from robots.umi import FINGER_SPAN_Z, MAX_OPENING, SPHERE_CENTRE_TIP, T_SPHERE_TIP, UmiNames, attach_umi

VIEWS: tuple[str, ...] = ("static", "dynamic")
GRASPED_PHASES: tuple[str, ...] = ("hold", "open", "hold_end")
FAULT_NAMES: tuple[str, ...] = ("hide-sphere", "drop-frames", "pose-jump")
DEMO_UMI = "demo_umi"
DEFAULT_FPS = 30.0  # [Hz]
MAX_FPS = 120.0  # [Hz]

# The task.
OPEN_FRACTION = (0.70, 0.95)  # of the joint range [-]
OPEN_DURATION_S = (2.0, 4.0)  # minimum-jerk opening [s]
OPEN_DURATION_LIMITS_S = (0.3, 30.0)
ANCHOR_DWELL_S = (1.0, 1.3)  # looking at the anchor marker [s]
ANCHOR_VIEW_DISTANCE_M = (0.6, 0.9)  # body to the anchor, horizontally [m]
ANCHOR_VIEW_ANGLE_DEG = (15.0, 35.0)  # off the marker's normal, either side [deg]
ANCHOR_VIEW_CANDIDATES = 16
# Where no spot of the first ring is free and in sight: (distance [m], angle off the normal [deg]) rings further out.
ANCHOR_VIEW_FALLBACKS = (((0.9, 1.4), (0.0, 50.0)), ((1.4, 2.2), (0.0, 50.0)))
START_DWELL_S = (0.3, 0.5)  # registration "shared": standing before the reach [s]
WALK_SPEED_M_S = 0.8
MIN_WALK_S = 1.2
WALK_DETOUR_M = 0.6  # a walk that would pass too close to things goes this much further out [m]
REACH_S = (0.7, 1.0)  # carried gripper -> pre-grasp [s]
APPROACH_S = (0.5, 0.8)  # pre-grasp -> contact [s]
APPROACH_DISTANCE_M = (0.15, 0.25)  # pre-grasp pose behind the contact pose, along the approach [m]
PREGRASP_LATERAL_M = 0.03  # +- [m]
PREGRASP_TILT_DEG = 8.0  # +- per axis [deg]
HOLD_START_S = (0.25, 0.4)  # at contact before pulling [s]
HOLD_END_S = (0.3, 0.5)  # still holding at the end [s]
CARRY_LEVEL_M = np.array([0.30, -0.18, -0.45])  # carried gripper in the body's level frame (fwd, left, up) [m]
CARRY_PITCH_DEG = 25.0  # carried gripper points this far down [deg]

# The grasp.
GRASP_OFFSET_M = np.array([0.002, 0.004, 0.002])  # +- per tip axis (fingers, grip, approach) [m]
GRASP_OFFSET_DEG = 3.0  # +- per tip axis [deg]
FINGER_CLEARANCE_M = 0.003  # finger ends stop this far short of the face [m]
PREGRASP_EXTRA_OPENING_M = 0.03  # [m]
KNOB_AXIS_COS = 0.7  # a rod this aligned with the approach is grasped across its round section
FACE_RAY_START_M = 0.1  # the face ray starts this far in front of the grasp point [m]

# Hand tremor in the tip frame: a 8-12 Hz physiological tremor plus a slow wobble.
TREMOR_FREQ_HZ = (8.0, 12.0)
TREMOR_AMPL_M = (0.0006, 0.0011)  # per axis: 1-2 mm as a 3D norm [m]
TREMOR_AMPL_DEG = (0.2, 0.35)  # per axis: about 0.5 deg as an angle [deg]
TREMOR_MODULATION = 0.3  # slow amplitude modulation [-]
WOBBLE_SIGMA_M = 0.001  # per axis [m]
WOBBLE_SIGMA_DEG = 0.15  # per axis [deg]
WOBBLE_CORRELATION_S = 0.5

# Where the person stands and how the head moves.
TASK_EYE_ABOVE_GRASP_M = (0.5, 0.7)  # the person bends for low elements [m]
MIN_EYE_HEIGHT_M = 0.75  # crouching [m]
BODY_RADIUS_M = 0.25  # clearance of the body column to geometry and walls [m]
BODY_RADIUS_RELAXED_M = 0.15
BODY_COLUMN_BOTTOM_M = 0.2  # the body column is checked from this height to the eyes [m]
BODY_COLUMN_SAMPLES = 6
CLEARANCE_CHUNK = 256  # boxes per vectorised distance batch
STAND_DISTANCES_M = np.arange(0.30, 1.31, 0.1)  # candidate distances from the front [m]
STAND_LATERALS_M = np.linspace(-0.9, 0.9, 19)  # candidate offsets along the front [m]
CONTACT_WEIGHT = 0.3  # share of the stand point's score that is the first contact's view [-]
STAND_SCORE_SLACK = 0.05  # stand points scoring this close to the best are equally good [-]
# The body stands within this of the hand horizontally through the whole opening: shoulder ~0.2 m off the
# body's centre, arm ~0.65 m (a person holds the handle they open) [m].
STAND_REACH_M = 0.85
STAND_NEAR_SLACK_M = 0.1  # where no spot sees the sphere, the body stands within this of the nearest [m]
SWEEP_SAMPLES = 24  # joint values sampled to plan the stand point
SPHERE_VIEW_COS_MIN = 0.25  # the sphere counts as facing the camera above this cosine [-]
# The sphere's markers are 3 cm: at 640x480 (fx 433 px) detection falls from ~95 % at 0.65 m to none
# beyond 0.85 m (measured on rendered demos). The person keeps the sphere about that near: arm's length.
DETECT_NEAR_M, DETECT_FAR_M = 0.7, 0.95
MIN_CAMERA_DISTANCE_M = 0.35  # camera to sphere, planning [m]
STATIC_SWAY_M = 0.002  # per axis [m]
STATIC_SWAY_DEG = 0.2
SWAY_CORRELATION_S = 0.8
WALK_GAZE_JITTER_DEG = 0.3
WALK_ROLL_DEG = 0.5
BOB_M = (0.01, 0.02)  # vertical head bob while walking, amplitude [m]
BOB_FULL_SPEED_M_S = 0.4  # bob reaches full amplitude at this speed
STEP_FREQ_HZ = (1.7, 2.1)
LATERAL_SWAY_M = 0.01  # at half the step frequency [m]
SIDE_STEP_M = (0.3, 0.8)
SIDE_STEP_S = (0.8, 1.2)
MAX_SIDE_OFFSET_M = 0.9  # from the stand point [m]
HOLD_REACH_M = 0.9  # a side step ends with the eye at most this far from the hand holding the element [m]
STEP_CANDIDATES = 32
STEP_BACK_DEG = 60.0  # a step may turn this far from sideways to backwards (away from the front) [deg]
SIDE_STEP_FORWARD_M = 0.1  # a step ends at most this much nearer the front than the stand point [m]
HEAD_YAW_DEG = (20.0, 30.0)  # dynamic view: head yaw about the gaze at the hand, amplitude [deg]
HEAD_YAW_PERIOD_S = (3.0, 5.0)
HEAD_PITCH_DEG = 6.0  # std [deg]
HEAD_ROLL_DEG = 1.5  # std [deg]
HEAD_JITTER_M = 0.01  # std per axis [m]
HEAD_RAMP_S = 1.0  # head motion ramps in over this after the walk [s]
GLANCE_DEG = (45.0, 60.0)  # one glance away during the opening, on top of the head turn [deg]
GLANCE_S = (0.6, 1.0)
GAZE_LAG_S = 0.25  # the gaze trails the hand [s]
GAZE_HAND_WEIGHT = 0.7  # dynamic gaze: this much hand, the rest the task centre [-]
# From the approach on, the person keeps the hand within this angle of the gaze, except while glancing away:
# inside the 29 deg vertical half field of view with room for the sphere [deg].
HAND_IN_VIEW_DEG = 22.0
HAND_IN_VIEW_PHASES: tuple[str, ...] = ("approach", "hold", "open", "hold_end")

# Rendering truth.
SPHERE_PIXEL_ID = 1 << 20  # marks the sphere's pixels in the renderer's instance image
HIDDEN_GROUP = 3  # drawn by nobody (ScanRenderer shows groups 0-2)
# The sphere counts as visible when at least this fraction of its unoccluded image area is drawn;
# that area is taken as a disc of SPHERE_IMAGE_RADIUS_M (between the polyhedron's in- and circumradius).
SPHERE_VISIBLE_FRACTION = 0.5
SPHERE_IMAGE_RADIUS_M = 0.052
Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class DemoFaults:
    """Faults injected for the evaluation; all off by default (``DemoFaults()``).

    Attributes:
        hide_sphere_s: the sphere is not drawn for this long [s], centred on the middle of the
            grasped frames (as if a hand or the door hid it).
        drop_fraction: this fraction of the camera stream's frames (never the first) is missing
            from the folder; timestamps show the gaps.
        pose_jump_m: the SLAM poses jump by this much [m] (random direction) at one random grasped
            frame in the middle half of the grasp, and stay offset (a relocalisation).
    """

    hide_sphere_s: float = 0.0
    drop_fraction: float = 0.0
    pose_jump_m: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            check_number("DemoFaults", f.name, getattr(self, f.name))
        if self.drop_fraction >= 0.5:
            raise InputError(f"DemoFaults.drop_fraction must be below 0.5, got {self.drop_fraction}")
        if self.pose_jump_m > 1.0:
            raise InputError(f"DemoFaults.pose_jump_m must be at most 1 m, got {self.pose_jump_m}")

    @classmethod
    def evaluation(cls) -> "DemoFaults":
        """All three: the sphere hidden for 1 s, 10 % of the frames dropped, one 2 cm SLAM jump."""
        return cls(hide_sphere_s=1.0, drop_fraction=0.10, pose_jump_m=0.02)

    @classmethod
    def from_names(cls, names) -> "DemoFaults":
        """The evaluation faults named in `names` (a subset of FAULT_NAMES, or "all")."""
        names = set(names)
        if "all" in names:
            names = set(FAULT_NAMES)
        bad = sorted(names - set(FAULT_NAMES))
        if bad:
            raise InputError(f"unknown fault(s) {', '.join(bad)}; allowed: {', '.join(FAULT_NAMES)}, all")
        full = cls.evaluation()
        return cls(hide_sphere_s=full.hide_sphere_s if "hide-sphere" in names else 0.0,
                   drop_fraction=full.drop_fraction if "drop-frames" in names else 0.0,
                   pose_jump_m=full.pose_jump_m if "pose-jump" in names else 0.0)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Grasp:
    """How the gripper holds an element.

    Grasp frame (fixed to the moving body): origin at the element's grasp point (its first
    geom's centre), z the approach direction into the front, x the finger axis (across the
    bar, or across the thinnest side of a strip), y = z x x, signed to point up where it can.

    Attributes:
        element: the element.
        joint: its joint.
        body: MuJoCo name of the body carrying the element.
        T_body_grasp: grasp frame in that body's frame, shape (4, 4).
        back_off_m: the tip sits this far behind the grasp point, along -z, so the finger
            ends stop short of the face [m].
        opening_m: gripper opening while holding it [m].
    """

    element: ElementTruth
    joint: JointTruth
    body: str
    T_body_grasp: np.ndarray
    back_off_m: float
    opening_m: float


@dataclass(frozen=True)
class DemoPlan:
    """The true motion of one demonstration, one row per frame of the camera stream.

    Attributes:
        fps: frame rate [Hz]; frame k is at t = k / fps.
        t: times [s], shape (N,).
        phase: per frame: "anchor", "walk" or "start", "reach", "approach", "hold", "open", "hold_end".
        grasped: True from the first contact ("hold") on, shape (N,).
        q: joint value [m] or [rad], shape (N,).
        opening_m: gripper opening [m], shape (N,).
        T_world_tip: true tip poses, shape (N, 4, 4).
        T_world_cam: true camera poses (OpenCV camera frame), shape (N, 4, 4).
        T_slam_world: the demo's SLAM world frame from the simulation's world, shape (4, 4)
            (identity for registration "shared").
        T_grasp_tip: nominal tip in the grasp frame (back-off and grasp offset), shape (4, 4).
        tremor_max_m: largest tremor displacement of the tip [m].
        tremor_max_deg: largest tremor rotation of the tip [deg].
        open_fraction: reached fraction of the joint range [-].
        view, registration: as requested.
        grasp: the grasp.
        anchor: the wall marker, or None.
    """

    fps: float
    t: np.ndarray
    phase: tuple[str, ...]
    grasped: np.ndarray
    q: np.ndarray
    opening_m: np.ndarray
    T_world_tip: np.ndarray
    T_world_cam: np.ndarray
    T_slam_world: np.ndarray
    T_grasp_tip: np.ndarray
    tremor_max_m: float
    tremor_max_deg: float
    open_fraction: float
    view: str
    registration: str
    grasp: Grasp
    anchor: PlacedAnchor | None

    def __len__(self) -> int:
        return len(self.t)


# ---------------------------------------------------------------------------------------------- elements

def articulated_elements(scene: SimScene) -> tuple[ElementTruth, ...]:
    """The elements of `scene` that move a joint (what a demonstration can open)."""
    return tuple(e for e in scene.truth.elements if e.joint is not None)


def resolve_element(scene: SimScene, *, element_id: str | None = None, object_label: str | None = None) -> ElementTruth:
    """The articulated element named by `element_id`, or the only one of the object with id or label `object_label`.

    Raises InputError listing the valid choices when the name is unknown or ambiguous.
    """
    elements = articulated_elements(scene)
    if (element_id is None) == (object_label is None):
        raise InputError("give exactly one of an element id or an object label")
    if element_id is not None:
        for e in elements:
            if e.id == element_id:
                return e
        raise InputError(f"no articulated element {element_id!r} in scene {scene.name!r}; valid: "
                         f"{', '.join(e.id for e in elements) or 'none'}")
    objects = [o for o in scene.truth.objects if o.id == object_label] or \
              [o for o in scene.truth.objects if o.label == object_label]
    with_elements = sorted({f"{o.id} ({o.label})" for o in scene.truth.objects
                            if any(e.object_id == o.id for e in elements)})
    if not objects:
        raise InputError(f"no object {object_label!r} in scene {scene.name!r}; objects with articulated elements: "
                         f"{', '.join(with_elements) or 'none'}")
    if len(objects) > 1:
        raise InputError(f"object label {object_label!r} is ambiguous in scene {scene.name!r}: "
                         f"{', '.join(o.id for o in objects)}; give an object id or --element")
    mine = [e for e in elements if e.object_id == objects[0].id]
    if not mine:
        raise InputError(f"object {objects[0].id!r} has no articulated element; objects with one: "
                         f"{', '.join(with_elements) or 'none'}")
    if len(mine) > 1:
        raise InputError(f"object {objects[0].id!r} has several articulated elements: "
                         f"{', '.join(e.id for e in mine)}; choose one with --element")
    return mine[0]


def _joint_truth(scene: SimScene, name: str) -> JointTruth:
    for j in scene.truth.joints:
        if j.name == name:
            return j
    raise SceneError(f"joint {name!r} is not in the ground truth of scene {scene.name!r}")


def _body_pose(data: mujoco.MjData, body: int) -> np.ndarray:
    return make_transform(data.xmat[body].reshape(3, 3), data.xpos[body])


def _geom_axes(data: mujoco.MjData, g: int) -> np.ndarray:
    """World directions of a geom's local axes, shape (3, 3) (columns)."""
    return data.geom_xmat[g].reshape(3, 3)


def _support(model: mujoco.MjModel, data: mujoco.MjData, g: int, direction: np.ndarray) -> float:
    """Half extent [m] of geom `g` along the unit `direction` (box, capsule, cylinder, sphere; else its rbound)."""
    R, size, kind = _geom_axes(data, g), model.geom_size[g], int(model.geom_type[g])
    c = np.abs(R.T @ direction)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return float(c @ size)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return float(size[0] + c[2] * size[1])
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return float(size[0] * math.sqrt(max(0.0, 1.0 - c[2] ** 2)) + c[2] * size[1])
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(size[0])
    return float(model.geom_rbound[g])


def _front_normal(scene: SimScene, data: mujoco.MjData, element: ElementTruth) -> np.ndarray:
    """Horizontal unit outward normal of the element's object front, shape (3,)."""
    for p in scene.placements:
        if p.object_id == element.object_id:
            n = p.front_normal_world.copy()
            break
    else:  # user scenes: from the object's centre of mass out through the grasp point
        root = scene.model.body(scene.truth.object(element.object_id).body_name).id
        n = element.grasp_point_world - data.subtree_com[root]
    n[2] = 0.0
    if np.linalg.norm(n) < 1e-6:
        raise SceneError(f"cannot tell which way element {element.id!r} faces")
    return n / np.linalg.norm(n)


def _face_gap(model: mujoco.MjModel, data: mujoco.MjData, candidates, origin: np.ndarray,
              approach: np.ndarray) -> float:
    """Distance [m] from the grasp point along the approach to the first of the geoms `candidates`
    (the object's other geoms: the face behind the element); inf if the ray misses them all."""
    start = origin - approach * FACE_RAY_START_M  # in front of everything the element stands on
    best = math.inf
    for g in candidates:
        if int(model.geom_type[g]) in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_MESH,
                                       mujoco.mjtGeom.mjGEOM_HFIELD, mujoco.mjtGeom.mjGEOM_SDF):
            continue
        dist = mujoco.mju_rayGeom(data.geom_xpos[g], data.geom_xmat[g], model.geom_size[g], start, approach,
                                  int(model.geom_type[g]))
        if dist >= 0:
            best = min(best, dist - FACE_RAY_START_M)
    return best


def grasp_for(scene: SimScene, element: ElementTruth) -> Grasp:
    """The grasp of `element`: see ``Grasp``. Raises SceneError if it moves no joint or its joint does not move it."""
    if element.joint is None:
        raise SceneError(f"element {element.id!r} moves no joint; it cannot be demonstrated")
    model = scene.model
    data = closed_data(model, scene.records)
    joint = _joint_truth(scene, element.joint)
    g0 = model.geom(element.geom_names[0]).id
    body = int(model.geom_bodyid[g0])
    jbody = int(model.jnt_bodyid[model.joint(joint.name).id])
    if body not in subtree_bodies(model, jbody):
        raise SceneError(f"joint {joint.name!r} does not move element {element.id!r}")
    origin = np.array(data.geom_xpos[g0])
    z = -_front_normal(scene, data, element)
    R = _geom_axes(data, g0)
    kind = int(model.geom_type[g0])
    if kind in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER) and abs(R[:, 2] @ z) < KNOB_AXIS_COS:
        x = np.cross(R[:, 2], z)  # fingers close across the bar
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:
        axes = [k for k in range(3) if abs(R[:, k] @ z) < KNOB_AXIS_COS]
        k = min(axes, key=lambda a: model.geom_size[g0][a]) if axes else 0
        x = R[:, k] - (R[:, k] @ z) * z  # across the thinnest side
    else:
        x = np.cross(Z, z)  # a knob (or anything round about the approach): fingers horizontal
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(Z, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    if y @ Z + 0.1 * (y @ np.cross(Z, z)) < 0:  # sphere up; on horizontal bars, one fixed side
        x, y = -x, -y
    T_world_grasp = make_transform(np.column_stack([x, y, z]), origin)
    element_geoms = {model.geom(n).id for n in element.geom_names}
    root = model.body(scene.truth.object(element.object_id).body_name).id
    in_object = set(subtree_bodies(model, root))
    others = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in in_object and g not in element_geoms]
    gap = _face_gap(model, data, others, origin, z)
    back_off = max(0.0, FINGER_SPAN_Z[1] + FINGER_CLEARANCE_M - gap)
    opening = float(np.clip(2.0 * _support(model, data, g0, x), 0.0, MAX_OPENING))
    T_body_grasp = invert_transform(_body_pose(data, body)) @ T_world_grasp
    return Grasp(element, joint, model.body(body).name, T_body_grasp, back_off, opening)


class _Kinematics:
    """The scene's model posed at one joint value: grasp frames and moving geometry."""

    def __init__(self, scene: SimScene, grasp: Grasp):
        self.model = scene.model
        self.data = closed_data(self.model, scene.records)
        self._adr = int(self.model.jnt_qposadr[self.model.joint(grasp.joint.name).id])
        self._body = self.model.body(grasp.body).id
        self._grasp = grasp
        jbody = int(self.model.jnt_bodyid[self.model.joint(grasp.joint.name).id])
        moving = set(subtree_bodies(self.model, jbody))
        self.moving_geoms = [g for g in range(self.model.ngeom) if int(self.model.geom_bodyid[g]) in moving]
        self.static_geoms = [g for g in range(self.model.ngeom) if int(self.model.geom_bodyid[g]) not in moving]

    def set(self, q: float) -> None:
        self.data.qpos[self._adr] = q
        mujoco.mj_kinematics(self.model, self.data)

    def T_world_grasp(self, q: float) -> np.ndarray:
        self.set(q)
        return _body_pose(self.data, self._body) @ self._grasp.T_body_grasp

    def boxes(self, geoms) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Oriented bounding boxes of `geoms` at the current joint value (planes left out): centres (K, 3) [m],
        axes (K, 3, 3) (columns), half sizes (K, 3) [m]."""
        m, d = self.model, self.data
        keep = [g for g in geoms if int(m.geom_type[g]) != mujoco.mjtGeom.mjGEOM_PLANE]
        R = d.geom_xmat[keep].reshape(-1, 3, 3)
        centre = d.geom_xpos[keep] + np.einsum("kij,kj->ki", R, m.geom_aabb[keep, :3])
        return centre, R, m.geom_aabb[keep, 3:].copy()


# ---------------------------------------------------------------------------------------------- motion helpers

def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 of tau clipped to [0, 1]; same shape."""
    s = np.clip(tau, 0.0, 1.0)
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _smooth(rng: np.random.Generator, n: int, sigma_samples: float, dims: int = 1) -> np.ndarray:
    """(n, dims) smooth Gaussian noise of unit std, correlated over about `sigma_samples` samples."""
    pad = int(4 * sigma_samples) + 1
    white = rng.standard_normal((n + 2 * pad, dims))
    smooth = gaussian_filter1d(white, max(sigma_samples, 1e-6), axis=0)[pad: pad + n]
    return smooth / max(float(smooth.std()), 1e-12)


def _interp_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """Pose a fraction `s` of the way from T0 to T1 (position lerp, rotation slerp)."""
    R0 = Rotation.from_matrix(T0[:3, :3])
    dR = (R0.inv() * Rotation.from_matrix(T1[:3, :3])).as_rotvec()
    return make_transform((R0 * Rotation.from_rotvec(s * dR)).as_matrix(), (1 - s) * T0[:3, 3] + s * T1[:3, 3])


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _u(rng: np.random.Generator, lo_hi) -> float:
    return float(rng.uniform(*lo_hi))


class _Clearance:
    """Free space for the person's body: a vertical column, kept away from the geometry (the closed scene
    and the moving part at every sampled joint value, as oriented boxes) and inside the room."""

    def __init__(self, kin: _Kinematics, q_samples: np.ndarray, room_bounds, eye_height_m: float):
        kin.set(float(q_samples[0]))
        boxes = [kin.boxes(kin.static_geoms)]
        for q in q_samples:
            kin.set(float(q))
            boxes.append(kin.boxes(kin.moving_geoms))
        self._centre, self._axes, self._half = (np.concatenate(a) for a in zip(*boxes))
        self._heights = np.linspace(BODY_COLUMN_BOTTOM_M, eye_height_m, BODY_COLUMN_SAMPLES)
        self._bounds = None if room_bounds is None else np.asarray(room_bounds, float)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Free distance [m] of body columns standing at points (K, 2): to the nearest box or wall, shape (K,)."""
        xy = np.atleast_2d(xy)
        pts = np.concatenate([np.column_stack([xy, np.full(len(xy), h)]) for h in self._heights])
        d = np.full(len(pts), np.inf)
        for a in range(0, len(self._centre), CLEARANCE_CHUNK):
            c, R, half = self._centre[a:a + CLEARANCE_CHUNK], self._axes[a:a + CLEARANCE_CHUNK], \
                self._half[a:a + CLEARANCE_CHUNK]
            local = np.einsum("bji,pbj->pbi", R, pts[:, None, :] - c[None])
            excess = np.maximum(np.abs(local) - half[None], 0.0)
            d = np.minimum(d, np.linalg.norm(excess, axis=2).min(axis=1))
        d = d.reshape(len(self._heights), len(xy)).min(axis=0)
        if self._bounds is not None:
            d = np.minimum(d, np.minimum(xy - self._bounds[0], self._bounds[1] - xy).min(axis=1))
        return d


# ---------------------------------------------------------------------------------------------- planning

def _view_score(eye: np.ndarray, T_world_tip: np.ndarray) -> np.ndarray:
    """How well eyes (K, 3) [m] see the sphere of tips (Q, 4, 4): 1 when it faces the eye within reach,
    falling to 0 beyond DETECT_FAR_M or when the face holding it turns away; shape (K, Q)."""
    sphere = np.einsum("qij,j->qi", T_world_tip, np.r_[SPHERE_CENTRE_TIP, 1.0])[:, :3]
    v = eye[:, None, :] - T_world_tip[None, :, :3, 3]
    cos = np.einsum("kqi,qi->kq", v, -T_world_tip[:, :3, 2]) / np.linalg.norm(v, axis=2)
    dist = np.linalg.norm(eye[:, None, :] - sphere[None], axis=2)
    near = np.clip((DETECT_FAR_M - dist) / (DETECT_FAR_M - DETECT_NEAR_M), 0.0, 1.0)
    return (cos > SPHERE_VIEW_COS_MIN) * near * (dist >= MIN_CAMERA_DISTANCE_M)


def _stand_point(rng, grasp: Grasp, clearance: _Clearance, T_tip_samples: np.ndarray, eye_m: float,
                 n_front: np.ndarray) -> np.ndarray:
    """Body position (2,) [m] in front of the element from which the sphere faces the camera within reach
    through as much of the opening as can be (`T_tip_samples` (Q, 4, 4)), with room for the body and the
    hand within STAND_REACH_M (where any free spot has it); random among the best, or among the nearest
    where no spot sees the sphere."""
    p0 = T_tip_samples[0, :2, 3]
    lateral = np.array([-n_front[1], n_front[0]])
    dd, ss = np.meshgrid(STAND_DISTANCES_M, STAND_LATERALS_M, indexing="ij")
    xy = p0 + dd.reshape(-1, 1) * n_front[:2] + ss.reshape(-1, 1) * lateral
    xy = xy + rng.uniform(-0.03, 0.03, xy.shape)
    seen = _view_score(np.column_stack([xy, np.full(len(xy), eye_m)]), T_tip_samples)
    score = CONTACT_WEIGHT * seen[:, 0] + (1.0 - CONTACT_WEIGHT) * seen.mean(axis=1)  # p_1 matters most
    free = clearance.distance(xy)
    reach = np.linalg.norm(xy[:, None, :] - T_tip_samples[None, :, :2, 3], axis=2).max(axis=1)  # [m]
    for radius in (BODY_RADIUS_M, BODY_RADIUS_RELAXED_M):
        ok = free >= radius
        if ok.any():
            if np.any(ok & (reach <= STAND_REACH_M)):
                ok &= reach <= STAND_REACH_M
            best = score[ok].max()
            if best > 0.0:
                pick = np.flatnonzero(ok & (score >= best - STAND_SCORE_SLACK))
            else:  # the sphere faces no spot (a drop-down door seen from above): stand as near as the body fits
                pick = np.flatnonzero(ok & (reach <= reach[ok].min() + STAND_NEAR_SLACK_M))
            return xy[int(rng.choice(pick))]
    raise SceneError(f"no free floor to stand in front of element {grasp.element.id!r}")


def _anchor_viewpoint(rng, anchor: PlacedAnchor, clearance: _Clearance, model=None, data=None,
                      eye_m: float | None = None) -> np.ndarray:
    """Body position (2,) [m] in front of the anchor marker: near, and a little to one side (a square
    marker seen head-on gives the least accurate rotation), with a clear line of sight from the eye to
    the marker (ray cast against the closed scene when `model`, `data` and `eye_m` are given): the first
    candidate that is free and in sight, else the freest in sight (leaning over a counter).

    Where the marker is in sight from none of them (furniture in front of it), the person steps back
    (ANCHOR_VIEW_FALLBACKS: further, at any angle up to 50 deg); where it is in sight from none of
    those either, SceneError: a first look that cannot find the anchor registers nothing."""
    T = anchor.T_world_anchor
    n = T[:2, 2] / max(np.linalg.norm(T[:2, 2]), 1e-9)
    along = np.array([-n[1], n[0]])
    for distances, angles in ((ANCHOR_VIEW_DISTANCE_M, ANCHOR_VIEW_ANGLE_DEG),) + ANCHOR_VIEW_FALLBACKS:
        dist = rng.uniform(*distances, ANCHOR_VIEW_CANDIDATES)
        angle = np.radians(rng.uniform(*angles, ANCHOR_VIEW_CANDIDATES)) \
            * rng.choice([-1.0, 1.0], ANCHOR_VIEW_CANDIDATES)
        cands = T[:2, 3] + dist[:, None] * (np.cos(angle)[:, None] * n + np.sin(angle)[:, None] * along)
        free = clearance.distance(cands)
        if model is not None:
            half = anchor_plate_half_side_m(anchor)
            seen = np.array([marker_in_sight(model, data, T, half, np.r_[c, eye_m]) for c in cands])
            if not seen.any():
                continue
            free = np.where(seen, free, -np.inf)
        ok = np.flatnonzero(free >= BODY_RADIUS_M)
        return cands[int(ok[0])] if len(ok) else cands[int(np.argmax(free))]
    raise SceneError(f"the anchor marker at {np.round(T[:3, 3], 2).tolist()} is in sight from no spot within "
                     f"{ANCHOR_VIEW_FALLBACKS[-1][0][1]} m in front of it")


def _walk_path(a: np.ndarray, b: np.ndarray, clearance: _Clearance, n_a: np.ndarray, n_b: np.ndarray) -> np.ndarray:
    """Polyline (K, 2) from `a` to `b`: straight, or out into the room by WALK_DETOUR_M if that passes too close."""
    straight = np.array([a, b])
    probe = a + np.linspace(0, 1, 40)[:, None] * (b - a)
    if clearance.distance(probe).min() >= BODY_RADIUS_RELAXED_M:
        return straight
    return np.array([a, a + WALK_DETOUR_M * n_a[:2], b + WALK_DETOUR_M * n_b[:2], b])


def _along_polyline(poly: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points (K, 2) at fractions `s` (K,) of the arc length of `poly` (M, 2)."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    q = np.clip(s, 0, 1) * arc[-1]
    return np.column_stack([np.interp(q, arc, poly[:, k]) for k in range(2)])


def _side_steps(rng, t: np.ndarray, t0: float, t1: float, stand: np.ndarray, n_front: np.ndarray,
                clearance: _Clearance, T_task_tip: np.ndarray, eye_m: float) -> np.ndarray:
    """Body offsets (N, 2) [m] of 1-3 side steps of 0.3-0.8 m between times t0 and t1 (dynamic view).

    Each step goes to a free spot within HOLD_REACH_M of the hand (it keeps holding on) from which the
    sphere of the task tip pose at the step's end (`T_task_tip` (N, 4, 4)) is seen best; random among
    equally good ones, which follows the hand."""
    lateral = np.array([-n_front[1], n_front[0]])
    basis = np.array([lateral, n_front[:2]])
    span = t1 - t0
    n_steps = 1 + int(span > 3.5) + int(span > 6.0)
    offset = np.zeros((len(t), 2))
    here = np.zeros(2)  # current offset (lateral, forward) [m]
    seg = span / n_steps
    for k in range(n_steps):
        dur = _u(rng, SIDE_STEP_S)
        start = t0 + k * seg + rng.uniform(0, max(seg - dur, 0.0))
        k_end = min(int(np.searchsorted(t, start + dur)), len(t) - 1)
        # Sideways, or up to STEP_BACK_DEG back from sideways where the sides are blocked.
        size = rng.uniform(*SIDE_STEP_M, STEP_CANDIDATES)
        angle = np.radians(rng.uniform(0.0, 1.0, STEP_CANDIDATES) ** 2 * STEP_BACK_DEG)
        side = rng.choice([-1.0, 1.0], STEP_CANDIDATES)
        cand = here + size[:, None] * np.column_stack([side * np.cos(angle), np.sin(angle)])
        cand[:, 1] = np.clip(cand[:, 1], -SIDE_STEP_FORWARD_M, MAX_SIDE_OFFSET_M)
        cand = cand[np.linalg.norm(cand, axis=1) <= MAX_SIDE_OFFSET_M]
        if not len(cand):
            continue
        along = np.linspace(0, 1, 6)
        paths = stand + (here + along[None, :, None] * (cand - here)[:, None, :]) @ basis  # (C, 6, 2)
        free = clearance.distance(paths.reshape(-1, 2)).reshape(len(cand), -1).min(axis=1)
        ok = free >= BODY_RADIUS_RELAXED_M
        if not ok.any():
            continue
        cand = cand[ok]
        eye = np.column_stack([stand + cand @ basis, np.full(len(cand), eye_m)])
        held = np.linalg.norm(eye - T_task_tip[k_end, :3, 3], axis=1) <= HOLD_REACH_M  # still holding on
        if not held.any():
            continue
        cand, eye = cand[held], eye[held]
        score = _view_score(eye, T_task_tip[k_end][None])[:, 0]
        target = cand[int(rng.choice(np.flatnonzero(score >= score.max() - STAND_SCORE_SLACK)))]
        offset += min_jerk((t - start) / dur)[:, None] * ((target - here) @ basis)
        here = target
    return offset


def _tremor(rng, t: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Tip-frame tremor: displacements (N, 3) [m] and rotation vectors (N, 3) [rad]."""
    n = len(t)
    out = []
    for ampl, wobble in ((TREMOR_AMPL_M, WOBBLE_SIGMA_M),
                         (np.radians(TREMOR_AMPL_DEG), math.radians(WOBBLE_SIGMA_DEG))):
        f = rng.uniform(*TREMOR_FREQ_HZ, 3)
        a = rng.uniform(*ampl, 3)
        phase = rng.uniform(0, 2 * math.pi, 3)
        env = 1.0 + TREMOR_MODULATION * _smooth(rng, n, WOBBLE_CORRELATION_S * fps, 3)
        osc = a * env * np.sin(2 * math.pi * f * t[:, None] + phase)
        out.append(osc + wobble * _smooth(rng, n, WOBBLE_CORRELATION_S * fps, 3))
    return out[0], out[1]


class _Timeline:
    """Consecutive phases sampled at `fps`: times t (N,) [s], the phase of each frame, begin and length of each."""

    def __init__(self, phases: list[tuple[str, float]], fps: float):
        ends = np.cumsum([d for _, d in phases])
        n = int(math.floor(ends[-1] * fps + 1e-9)) + 1
        self.t = np.arange(n) / fps
        k = np.minimum(np.searchsorted(ends, self.t, side="right"), len(phases) - 1)
        self.phase = tuple(phases[i][0] for i in k)
        self.begin = dict(zip([name for name, _ in phases], np.r_[0.0, ends[:-1]]))
        self.length = dict(phases)

    def tau(self, name: str) -> np.ndarray:
        """Progress through phase `name`, 0 before it, 1 after it, shape (N,)."""
        return np.clip((self.t - self.begin[name]) / self.length[name], 0.0, 1.0)

    def is_in(self, names) -> np.ndarray:
        return np.isin(np.array(self.phase), list(names))


def _tip_poses(kin: _Kinematics, line: _Timeline, q: np.ndarray, T_grasp_tip: np.ndarray, T_contact_pre: np.ndarray,
               body: np.ndarray, eye_h: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Nominal tip poses (N, 4, 4): carried in front of the body, reached out to the pre-grasp pose,
    approached to the contact, then held on the moving element."""
    R_carry = Rotation.from_euler("y", CARRY_PITCH_DEG, degrees=True).as_matrix() @ \
        np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # tip z fwd, y up, x left (level frame)
    T_carry = make_transform(R_carry, CARRY_LEVEL_M)
    T_contact = kin.T_world_grasp(float(q[0])) @ T_grasp_tip
    T_pre = T_contact @ T_contact_pre
    reach, approach = min_jerk(line.tau("reach")), min_jerk(line.tau("approach"))
    tip = np.empty((len(line.t), 4, 4))
    for k, name in enumerate(line.phase):
        T_level_carry = make_transform(_yaw_matrix(heading[k]), np.r_[body[k], eye_h[k]]) @ T_carry
        if name in GRASPED_PHASES:
            tip[k] = kin.T_world_grasp(float(q[k])) @ T_grasp_tip
        elif name == "approach":
            tip[k] = _interp_pose(T_pre, T_contact, float(approach[k]))
        elif name == "reach":
            tip[k] = _interp_pose(T_level_carry, T_pre, float(reach[k]))
        else:
            tip[k] = T_level_carry
    return tip


def _camera_poses(rng, view: str, line: _Timeline, fps: float, body: np.ndarray, eye_h: np.ndarray,
                  heading: np.ndarray, look: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """True head-camera poses T_world_cam (N, 4, 4), OpenCV frame: the eyes above the body with bob and sway,
    looking at `look` (N, 3) [m]; the dynamic view adds head jitter, turns, a glance and a gaze trailing the
    hand (`tip` (N, 4, 4))."""
    t, n = line.t, len(line.t)
    t_task0 = line.begin["reach"]
    speed = np.linalg.norm(np.gradient(body, axis=0), axis=1) * fps
    env = np.clip(speed / BOB_FULL_SPEED_M_S, 0.0, 1.0)
    step_phase = 2 * math.pi * _u(rng, STEP_FREQ_HZ) * t + rng.uniform(0, 2 * math.pi)
    bob = _u(rng, BOB_M) * env * np.sin(step_phase)
    sway_side = LATERAL_SWAY_M * env * np.sin(0.5 * step_phase)
    side_dir = np.column_stack([-np.sin(heading), np.cos(heading), np.zeros(n)])
    corr = SWAY_CORRELATION_S * fps
    task = t >= t_task0
    ramp = np.clip((t - t_task0) / HEAD_RAMP_S, 0.0, 1.0)
    eye = np.column_stack([body, eye_h]) + bob[:, None] * Z + sway_side[:, None] * side_dir
    eye += STATIC_SWAY_M * _smooth(rng, n, corr, 3)
    # Small gaze and roll jitter: walking-level before the task, static-level during it.
    jitter = _smooth(rng, n, corr, 3)
    gaze_deg = np.where(task, STATIC_SWAY_DEG, WALK_GAZE_JITTER_DEG)
    yaw_off, pitch_off = np.radians(gaze_deg) * jitter[:, 0], np.radians(gaze_deg) * jitter[:, 1]
    roll = np.radians(np.where(task, STATIC_SWAY_DEG, WALK_ROLL_DEG)) * jitter[:, 2]
    gaze = np.array(look, dtype=float)
    glance = np.zeros(n)
    if view == "dynamic":
        eye += (HEAD_JITTER_M * ramp)[:, None] * _smooth(rng, n, corr, 3)
        hand = tip[:, :3, 3].copy()
        alpha = 1.0 - math.exp(-1.0 / (GAZE_LAG_S * fps))
        for k in range(1, n):
            hand[k] = hand[k - 1] + alpha * (hand[k] - hand[k - 1])
        w = (GAZE_HAND_WEIGHT * min_jerk(line.tau("reach")))[:, None]
        gaze = (1 - w) * gaze + w * hand
        amp, period = np.radians(_u(rng, HEAD_YAW_DEG)), _u(rng, HEAD_YAW_PERIOD_S)
        turn = ramp * amp * np.sin(2 * math.pi * (t - t_task0) / period + rng.uniform(0, 2 * math.pi))
        g_dur = _u(rng, GLANCE_S)
        g_mid = line.begin["open"] + rng.uniform(0.2, 0.8) * line.length["open"]
        k_mid = min(int(round(g_mid * fps)), n - 1)
        g_sign = math.copysign(1.0, turn[k_mid]) if abs(turn[k_mid]) > 1e-6 else rng.choice([-1.0, 1.0])
        glance = np.clip(1 - np.abs(t - g_mid) / (g_dur / 2), 0, 1)  # further the way the head is turning
        yaw_off = yaw_off + turn + g_sign * np.radians(_u(rng, GLANCE_DEG)) * (0.5 - 0.5 * np.cos(math.pi * glance))
        head = _smooth(rng, n, corr, 2)
        pitch_off = pitch_off + ramp * np.radians(HEAD_PITCH_DEG) * head[:, 0]
        roll = roll + ramp * np.radians(HEAD_ROLL_DEG) * head[:, 1]
    keep_hand = line.is_in(HAND_IN_VIEW_PHASES) & (glance <= 0.0)
    max_off = np.radians(HAND_IN_VIEW_DEG)
    cam = np.empty((n, 4, 4))
    for k in range(n):
        f = gaze[k] - eye[k]
        f = _yaw_matrix(yaw_off[k]) @ (f / np.linalg.norm(f))
        side = np.cross(f, Z)
        if np.linalg.norm(side) > 1e-9:
            f = Rotation.from_rotvec(-pitch_off[k] * side / np.linalg.norm(side)).apply(f)
        if keep_hand[k]:
            f = _within_angle(f, tip[k, :3, 3] - eye[k], max_off)
        cam[k] = look_at_opencv(eye[k], eye[k] + f, float(roll[k]))
    return cam


def _within_angle(f: np.ndarray, to: np.ndarray, max_rad: float) -> np.ndarray:
    """Unit direction `f` (3,) turned towards `to` (3,) just enough to be within `max_rad` [rad] of it."""
    h = to / np.linalg.norm(to)
    angle = math.acos(float(np.clip(f @ h, -1.0, 1.0)))
    axis = np.cross(f, h)
    if angle <= max_rad or np.linalg.norm(axis) < 1e-12:
        return f
    return Rotation.from_rotvec((angle - max_rad) * axis / np.linalg.norm(axis)).apply(f)


def _check_choice(name: str, value, allowed) -> None:
    if value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")


def plan_demo(scene: SimScene, element_id: str, *, view: str = "dynamic", registration: str = "anchor",
              rng: np.random.Generator, fps: float = DEFAULT_FPS, open_duration_s: float | None = None) -> DemoPlan:
    """Plan the true motion of a person opening `element_id` in `scene` (no rendering).

    The joint goes through a seeded 70-95 % of its range in a minimum-jerk profile lasting
    `open_duration_s` (seeded in 2-4 s if None). With registration "anchor" the person first
    looks at the wall marker (about 1 s) and walks to the element; with "shared" they start
    there. Then the gripper is reached out to a pre-grasp pose 15-25 cm behind the contact,
    approaches, holds 0.25-0.4 s (the first "hold" frame is the first contact p_1), the
    joint opens, and the hand holds 0.3-0.5 s more. The view "static" stands still (mm sway);
    "dynamic" side-steps, turns and bobs with the gaze trailing the hand.
    """
    _check_choice("view", view, VIEWS)
    _check_choice("registration", registration, REGISTRATIONS)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 1.0 <= fps <= MAX_FPS:
        raise InputError(f"fps must be a number in 1..{MAX_FPS:g} Hz, got {fps!r}")
    lo, hi = OPEN_DURATION_LIMITS_S
    if open_duration_s is not None and not (isinstance(open_duration_s, (int, float)) and lo <= open_duration_s <= hi):
        raise InputError(f"opening duration must be in {lo}..{hi} s, got {open_duration_s!r}")
    element = resolve_element(scene, element_id=element_id)
    grasp = grasp_for(scene, element)
    # The marker hangs on the wall whenever the room has an anchor plate; "anchor" registration needs one.
    anchor = scene_anchor(scene) if registration == "anchor" or scene.anchor_pose_world is not None else None
    rng_task, rng_stand, rng_tremor, rng_head = rng.spawn(4)

    # The task: how far, how fast, how the hand holds the element.
    q0, q1 = grasp.joint.range
    fraction = _u(rng_task, OPEN_FRACTION)
    q_end = q0 + fraction * (q1 - q0)
    t_open = float(open_duration_s) if open_duration_s is not None else _u(rng_task, OPEN_DURATION_S)
    offset_p = rng_task.uniform(-1, 1, 3) * GRASP_OFFSET_M
    offset_r = Rotation.from_rotvec(np.radians(rng_task.uniform(-1, 1, 3) * GRASP_OFFSET_DEG)).as_matrix()
    T_grasp_tip = make_transform(offset_r, offset_p) @ make_transform(np.eye(3), [0.0, 0.0, -grasp.back_off_m])
    d_pre = _u(rng_task, APPROACH_DISTANCE_M)
    pre_p = np.r_[rng_task.uniform(-1, 1, 2) * PREGRASP_LATERAL_M, -d_pre]
    pre_r = Rotation.from_rotvec(np.radians(rng_task.uniform(-1, 1, 3) * PREGRASP_TILT_DEG)).as_matrix()
    T_contact_pre = make_transform(pre_r, pre_p)
    durations = {"reach": _u(rng_task, REACH_S), "approach": _u(rng_task, APPROACH_S),
                 "hold": _u(rng_task, HOLD_START_S), "open": t_open, "hold_end": _u(rng_task, HOLD_END_S)}
    dwell = _u(rng_task, ANCHOR_DWELL_S if registration == "anchor" else START_DWELL_S)

    # Where the person stands.
    kin = _Kinematics(scene, grasp)
    q_samples = q0 + np.linspace(0.0, 1.0, SWEEP_SAMPLES) * (q_end - q0)
    T_grasp_samples = np.array([kin.T_world_grasp(float(q)) for q in q_samples])
    eye_stand = EYE_HEIGHT_M + _u(rng_stand, (-EYE_HEIGHT_SPREAD_M, EYE_HEIGHT_SPREAD_M))
    eye_task = min(eye_stand, max(MIN_EYE_HEIGHT_M, float(T_grasp_samples[:, 2, 3].max())
                                  + _u(rng_stand, TASK_EYE_ABOVE_GRASP_M)))
    data0 = closed_data(scene.model, scene.records)
    n_front = _front_normal(scene, data0, element)
    clearance = _Clearance(kin, q_samples, scene.room_bounds, eye_stand)
    stand = _stand_point(rng_stand, grasp, clearance, T_grasp_samples @ T_grasp_tip, eye_task, n_front)
    focus = 0.5 * (T_grasp_samples[:, :3, 3].min(axis=0) + T_grasp_samples[:, :3, 3].max(axis=0))
    if registration == "anchor":
        start = _anchor_viewpoint(rng_stand, anchor, clearance, scene.model, data0, eye_stand)
        path = _walk_path(start, stand, clearance, anchor.T_world_anchor[:3, 2], n_front)
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        phases = [("anchor", dwell), ("walk", max(MIN_WALK_S, length / WALK_SPEED_M_S))]
    else:
        path = np.array([stand, stand])
        phases = [("start", dwell)]
    phases += list(durations.items())

    # The timeline, the joint and the gripper opening.
    fps = float(fps)
    line = _Timeline(phases, fps)
    t, n = line.t, len(line.t)
    grasped = line.is_in(GRASPED_PHASES)
    q = q0 + (q_end - q0) * min_jerk(line.tau("open"))
    opening = np.where(grasped, grasp.opening_m, min(MAX_OPENING, grasp.opening_m + PREGRASP_EXTRA_OPENING_M))

    # The body: walk, then stand (static) or side-step (dynamic); it faces the anchor, then the task.
    walk_s = min_jerk(line.tau("walk")) if registration == "anchor" else np.ones(n)
    body = _along_polyline(path, walk_s)
    T_world_grasp = np.array([kin.T_world_grasp(float(v)) for v in q])  # the element's grasp frame per frame
    if view == "dynamic":
        T_task_tip = T_world_grasp @ T_grasp_tip
        body = body + _side_steps(rng_head, t, line.begin["reach"], t[-1], stand, n_front, clearance, T_task_tip,
                                  eye_task)
    eye_h = eye_stand + (eye_task - eye_stand) * min_jerk(line.tau("reach"))
    # While opening, the person bends as far as the hand goes below where it took hold (a dishwasher door).
    grasp_z = T_world_grasp[:, 2, 3]
    eye_h = np.maximum(np.minimum(eye_h, eye_h - np.maximum(0.0, grasp_z[0] - grasp_z)), MIN_EYE_HEIGHT_M)
    if registration == "anchor":
        a_centre = anchor.T_world_anchor[:3, 3]
        look = a_centre + (focus - a_centre) * walk_s[:, None]
    else:
        look = np.repeat(focus[None], n, axis=0)
    heading = np.arctan2(look[:, 1] - body[:, 1], look[:, 0] - body[:, 0])

    # The gripper (with hand tremor) and the head camera.
    tip = _tip_poses(kin, line, q, T_grasp_tip, T_contact_pre, body, eye_h, heading)
    dp, dr = _tremor(rng_tremor, t, fps)
    T_tremor = np.repeat(np.eye(4)[None], n, axis=0)
    T_tremor[:, :3, :3] = Rotation.from_rotvec(dr).as_matrix()
    T_tremor[:, :3, 3] = dp
    tip = tip @ T_tremor
    cam = _camera_poses(rng_head, view, line, fps, body, eye_h, heading, look, tip)

    # The demo's SLAM frame: gravity-aligned, origin and heading at the first camera pose (anchor registration).
    if registration == "anchor":
        fwd = cam[0, :3, 2].copy()
        fwd[2] = 0.0
        yaw0 = math.atan2(fwd[1], fwd[0])
        T_slam_world = invert_transform(make_transform(_yaw_matrix(yaw0), cam[0, :3, 3]))
    else:
        T_slam_world = np.eye(4)
    return DemoPlan(fps=fps, t=t, phase=line.phase, grasped=grasped, q=q, opening_m=opening, T_world_tip=tip,
                    T_world_cam=cam, T_slam_world=T_slam_world, T_grasp_tip=T_grasp_tip,
                    tremor_max_m=float(np.linalg.norm(dp, axis=1).max()),
                    tremor_max_deg=float(np.degrees(np.linalg.norm(dr, axis=1).max())),
                    open_fraction=float(fraction), view=view, registration=registration, grasp=grasp, anchor=anchor)


# ---------------------------------------------------------------------------------------------- rendering

def demo_scene(scene: SimScene, anchor: PlacedAnchor | None, width: int = DEFAULT_WIDTH,
               height: int = DEFAULT_HEIGHT) -> SimScene:
    """A copy of `scene` with the UMI gripper (free body ``demo_umi``) and, if given, the printed anchor marker;
    its offscreen buffer sized for `width` x `height` renders [px] (a smaller buffer starts faster)."""
    spec = scene.spec.copy()
    spec.visual.global_.offwidth, spec.visual.global_.offheight = int(width), int(height)
    attach_umi(spec, name=DEMO_UMI, design=DEFAULT_DESIGN)
    if anchor is not None:
        add_anchor_marker(spec, anchor)
    return SimScene(scene.name, scene.seed, spec, scene.records, scene.placements, scene.room_bounds,
                    scene.anchor_pose_world)


class _DemoRenderer(ScanRenderer):
    """ScanRenderer of a `demo_scene`, posing the element's joint and the gripper per frame; the sphere's
    pixels come back marked SPHERE_PIXEL_ID in the instance image."""

    def __init__(self, scene: SimScene, joint_name: str, width: int, height: int):
        super().__init__(scene, width, height)
        m, names = self.model, UmiNames(DEMO_UMI)
        self._sphere = m.geom(names.sphere_geom).id
        self._sphere_group = int(m.geom_group[self._sphere])
        if self._sphere_group not in VISIBLE_GEOM_GROUPS:
            raise SceneError(f"the sphere geom is in hidden group {self._sphere_group}")
        self._lut[self._sphere] = SPHERE_PIXEL_ID
        self._free = int(m.jnt_qposadr[m.joint(names.free_joint).id])
        self._fingers = [int(m.jnt_qposadr[m.joint(j).id]) for j in names.finger_joints]
        self._joint = int(m.jnt_qposadr[m.joint(joint_name).id])

    def pose(self, q: float, T_world_tip: np.ndarray, opening_m: float, sphere_shown: bool) -> None:
        d = self._data
        d.qpos[self._joint] = q
        d.qpos[self._free: self._free + 3] = T_world_tip[:3, 3]
        q_xyzw = Rotation.from_matrix(T_world_tip[:3, :3]).as_quat()
        d.qpos[self._free + 3: self._free + 7] = quat_wxyz_from_xyzw(q_xyzw)
        for adr in self._fingers:
            d.qpos[adr] = opening_m / 2.0
        self.model.geom_group[self._sphere] = self._sphere_group if sphere_shown else HIDDEN_GROUP
        mujoco.mj_kinematics(self.model, d)


def _pose_json(T: np.ndarray) -> dict:
    return {"p": T[:3, 3].tolist(), "q_xyzw": Rotation.from_matrix(T[:3, :3]).as_quat().tolist()}


def _check_truth_path(truth_path, out_dir: Path) -> Path | None:
    if truth_path is None:
        return None
    p = Path(truth_path)
    if p.resolve().is_relative_to(out_dir.resolve()):
        raise InputError(f"truth file {p} must lie outside the demonstration folder {out_dir}: "
                         "the folder holds sensor data only")
    if not p.parent.is_dir():
        raise InputError(f"truth file folder {p.parent} does not exist")
    return p


def _sphere_in_view(plan: DemoPlan, width: int, height: int) -> np.ndarray:
    """Whether the sphere centre projects into the image in front of the camera, shape (N,)."""
    return _sphere_image(plan, width, height)[0]


def _sphere_image(plan: DemoPlan, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: whether the sphere centre projects into the image in front of the camera (N,) bool, and
    the sphere's unoccluded image area [px] (N,)."""
    f = height / (2.0 * math.tan(math.radians(FOVY_DEG) / 2.0))
    centre = np.einsum("kij,j->ki", plan.T_world_tip, np.r_[SPHERE_CENTRE_TIP, 1.0])
    p = np.einsum("kij,kj->ki", np.linalg.inv(plan.T_world_cam), centre)[:, :3]
    z = np.maximum(p[:, 2], 1e-9)
    u, v = f * p[:, 0] / z + (width - 1) / 2, f * p[:, 1] / z + (height - 1) / 2
    in_view = (p[:, 2] > 0.05) & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    return in_view, math.pi * (f * SPHERE_IMAGE_RADIUS_M / z) ** 2


def demonstrate(scene: SimScene, out_dir: str | os.PathLike, *, element_id: str, view: str = "dynamic",
                registration: str = "anchor", rng: np.random.Generator, faults: DemoFaults = DemoFaults(),
                noise: SensorNoise = SensorNoise.default(), fps: float = DEFAULT_FPS,
                open_duration_s: float | None = None, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                progress: bool = True, truth_path: str | os.PathLike | None = None,
                sphere_visibility: bool = True) -> Path:
    """Simulate a person opening `element_id` and write the demonstration folder `out_dir` all-or-nothing.

    The motion is `plan_demo`'s. Each frame is rendered at the true camera pose (colour and
    planar depth with `noise`); the folder gets SLAM poses (`slam_poses`, then the demo's
    SLAM frame, then the pose-jump fault), the stream index and grasp flag of each kept frame,
    the anchor marker and the gripper calibration (format: docs/demo_format.md). `faults`
    hides the sphere, drops frames, makes the SLAM jump. With `truth_path` the ground truth
    goes to that JSON file, which must lie outside `out_dir`. `rng` seeds everything; motion,
    noise and faults draw from separate child streams. Nothing is left at `out_dir` if it fails
    or is interrupted. With ``sphere_visibility=False`` the truth file leaves the sphere's
    visible pixel counts out (null) and each frame is rendered without the segmentation pass.
    Returns `out_dir`.
    """
    if not isinstance(noise, SensorNoise):
        raise InputError(f"noise must be a SensorNoise, got {type(noise).__name__}")
    if not isinstance(faults, DemoFaults):
        raise InputError(f"faults must be a DemoFaults, got {type(faults).__name__}")
    out_dir = Path(out_dir)
    truth_file = _check_truth_path(truth_path, out_dir)
    rng_plan, rng_depth, rng_color, rng_pose, rng_faults = rng.spawn(5)
    plan = plan_demo(scene, element_id, view=view, registration=registration, rng=rng_plan, fps=fps,
                     open_duration_s=open_duration_s)
    n = len(plan)

    # SLAM poses and faults.
    T_slam_cam = plan.T_slam_world @ slam_poses(plan.T_world_cam, noise, rng_pose)
    grasped_idx = np.flatnonzero(plan.grasped)
    hidden = np.zeros(n, bool)
    if faults.hide_sphere_s > 0:
        mid = plan.t[grasped_idx].mean()
        hidden = plan.grasped & (np.abs(plan.t - mid) <= faults.hide_sphere_s / 2)
    dropped = np.zeros(n, bool)
    n_drop = int(round(faults.drop_fraction * n))
    if n_drop:
        dropped[rng_faults.choice(np.arange(1, n), size=n_drop, replace=False)] = True
    jump = None
    if faults.pose_jump_m > 0:
        lo, hi = grasped_idx[len(grasped_idx) // 4], grasped_idx[(3 * len(grasped_idx)) // 4]
        k_jump = int(rng_faults.integers(lo, hi + 1))
        direction = rng_faults.standard_normal(3)
        jump = (k_jump, faults.pose_jump_m * direction / np.linalg.norm(direction))
        T_slam_cam[k_jump:, :3, 3] += jump[1]

    in_view, full_px = _sphere_image(plan, width, height)
    sphere_px = np.full(n, -1)
    stored = np.full(n, -1)
    source = {"generator": "artisg demo (MuJoCo simulation)", "scene": scene.name, "seed": scene.seed,
              "camera": f"head-mounted RGB-D, fovy {FOVY_DEG} deg", "noise": noise.as_dict(),
              "poses": "SLAM estimate (noisy)"}
    recording = {"view": view, "camera_convention": "opencv (x right, y down, z forward)"}
    marker = plan.anchor.marker if plan.anchor is not None else None
    world = demo_scene(scene, plan.anchor, width, height)
    with _DemoRenderer(world, plan.grasp.joint.name, width, height) as renderer, \
            DemoWriter(out_dir, renderer.intrinsics, fps=plan.fps, registration=registration, anchor=marker,
                       sphere_layout=generate_layout(DEFAULT_DESIGN), T_sphere_tip=T_SPHERE_TIP,
                       recording=recording, source=source) as writer:
        kept = np.flatnonzero(~dropped)
        for j, k in enumerate(progress_bar(kept, total=len(kept), label="demo", enabled=progress)):
            renderer.pose(float(plan.q[k]), plan.T_world_tip[k], float(plan.opening_m[k]), not hidden[k])
            rgb, depth, instances = renderer.render(plan.T_world_cam[k], instances=sphere_visibility)
            if instances is not None:
                sphere_px[k] = int(np.count_nonzero(instances == SPHERE_PIXEL_ID))
            writer.add(apply_color_noise(rgb, noise, rng_color),
                       apply_depth_noise(depth, renderer.intrinsics, noise, rng_depth),
                       T_slam_cam[k], int(k), bool(plan.grasped[k]))
            stored[k] = j
        if truth_file is not None:
            doc = _truth_doc(scene, plan, out_dir, in_view, sphere_px / full_px, sphere_px, stored, hidden, dropped,
                             jump, faults)
            atomic_write_bytes(truth_file, (json.dumps(doc, indent=1) + "\n").encode())
    return out_dir


def _truth_doc(scene, plan: DemoPlan, out_dir, in_view, seen_fraction, sphere_px, stored, hidden, dropped, jump,
               faults: DemoFaults) -> dict:
    g, j = plan.grasp, plan.grasp.joint
    frames = []
    for k in range(len(plan)):
        rendered = stored[k] >= 0
        frames.append({
            "index": k, "t": float(plan.t[k]), "phase": plan.phase[k], "grasped": bool(plan.grasped[k]),
            "dropped": bool(dropped[k]), "stored": int(stored[k]) if rendered else None, "q": float(plan.q[k]),
            "opening_m": float(plan.opening_m[k]),
            "T_world_tip": _pose_json(plan.T_world_tip[k]), "T_world_cam": _pose_json(plan.T_world_cam[k]),
            "sphere_in_view": bool(in_view[k]), "sphere_hidden": bool(hidden[k]),
            "sphere_px": int(sphere_px[k]) if rendered and sphere_px[k] >= 0 else None,
            "sphere_seen_fraction": round(float(seen_fraction[k]), 4) if rendered and sphere_px[k] >= 0 else None,
            "sphere_visible": bool(seen_fraction[k] >= SPHERE_VISIBLE_FRACTION)
            if rendered and sphere_px[k] >= 0 else None,
        })
    return {
        "format": "artisg-demo-truth", "version": 1, "demo": str(out_dir), "scene": scene.name, "seed": scene.seed,
        "quat_order": "xyzw", "camera_convention": "opencv (x right, y down, z forward)",
        "view": plan.view, "registration": plan.registration, "fps": plan.fps,
        "element": {"id": g.element.id, "label": g.element.label, "object_id": g.element.object_id,
                    "grasp_point_world": g.element.grasp_point_world.tolist()},
        "joint": {"name": j.name, "type": j.type, "point_world": j.point_world.tolist(),
                  "direction_world": j.direction_world.tolist(), "range": list(j.range)},
        "open_fraction": plan.open_fraction, "q_start": float(plan.q[0]), "q_end": float(plan.q[-1]),
        "T_world_slam": invert_transform(plan.T_slam_world).reshape(-1).tolist(),
        "T_world_anchor": None if plan.anchor is None else plan.anchor.T_world_anchor.reshape(-1).tolist(),
        "T_grasp_tip": plan.T_grasp_tip.reshape(-1).tolist(), "grasp_back_off_m": g.back_off_m,
        "tremor_max_m": plan.tremor_max_m, "tremor_max_deg": plan.tremor_max_deg,
        "sphere_visible_fraction": SPHERE_VISIBLE_FRACTION,
        "faults": {**faults.as_dict(),
                   "hidden_frames": np.flatnonzero(hidden).tolist(),
                   "dropped_frames": np.flatnonzero(dropped).tolist(),
                   "pose_jump": None if jump is None else {"frame": jump[0], "offset_m": jump[1].tolist()}},
        "frames": frames,
    }
