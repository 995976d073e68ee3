"""The handheld UMI-style demonstration gripper with its ArUco tracking sphere, and its MuJoCo builder.

Tip frame (the body frame of the MuJoCo body ``umi``): origin midway between the
two finger pads, z the approach direction (out of the fingers, away from the
handle), y "up" (from the pistol grip towards the sphere), x = y x z the finger
axis (the "left" finger moves along +x, the "right" one along -x).

The sphere frame (see ``robots.tracking_sphere``) has the same axes as the tip
frame; its centre sits above (+y) and behind (-z) the fingers:
``T_SPHERE_TIP`` maps tip coordinates to sphere coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import RobotModelError
from artisg.transforms import invert_transform, make_transform, quat_wxyz_from_xyzw
from robots.tracking_sphere import DEFAULT_DESIGN, SphereDesign, marker_atlas, rhombicuboctahedron_faces

# Sphere centre in the tip frame [m].
SPHERE_CENTRE_TIP = np.array([0.0, 0.10, -0.11])
T_TIP_SPHERE = make_transform(np.eye(3), SPHERE_CENTRE_TIP)
T_SPHERE_TIP = invert_transform(T_TIP_SPHERE)
T_TIP_SPHERE.setflags(write=False)
T_SPHERE_TIP.setflags(write=False)

# Finger pad stroke: opening = q_left + q_right [m].
MAX_OPENING = 0.08
FINGER_THICKNESS = 0.01  # along x [m]
FINGER_WIDTH = 0.022  # along y [m]
FINGER_SPAN_Z = (-0.045, 0.025)  # finger extent along the approach axis [m]

UMI_MASS = 0.45  # handle, rail and camera housing [kg]
SPHERE_MASS = 0.05  # 3D-printed shell [kg]
FINGER_MASS = 0.02  # [kg]
# From FACTS: stiff contacts, finger armature and elliptic cones keep a 1 cm bar from slipping.
FINGER_ARMATURE = 0.05
FINGER_DAMPING = 5.0  # [N s/m]
GRIPPER_KP = 1000.0  # position gain on the opening [N/m]
GRIPPER_FORCE = 40.0  # actuator force limit [N]
CONTACT_SOLREF = (0.005, 1.0)
FINGER_FRICTION = (1.5, 0.02, 0.002)
# Self-lit marker material: shading and shadows cannot wash the black cells out.
MARKER_EMISSION = 0.6
WELD_SOLREF = (0.005, 1.0)  # hand-to-gripper weld: stiff, critically damped
SITE_GROUP = 4  # hidden from the default renders and from segmentation


@dataclass(frozen=True)
class UmiNames:
    """Names of the MuJoCo elements of one UMI gripper created with ``attach_umi(name=...)``."""

    body: str

    @property
    def free_joint(self) -> str:
        return f"{self.body}_free"

    @property
    def tip_site(self) -> str:
        return f"{self.body}_tip"

    @property
    def hand_body(self) -> str:
        """Mocap body that drives the gripper through a weld (only with ``mocap=True``)."""
        return f"{self.body}_hand"

    @property
    def hand_weld(self) -> str:
        return f"{self.body}_hand_weld"

    @property
    def sphere_site(self) -> str:
        return f"{self.body}_sphere"

    @property
    def sphere_geom(self) -> str:
        return f"{self.body}_sphere"

    @property
    def finger_bodies(self) -> tuple[str, str]:
        return f"{self.body}_finger_left", f"{self.body}_finger_right"

    @property
    def finger_joints(self) -> tuple[str, str]:
        return f"{self.body}_finger_left", f"{self.body}_finger_right"

    @property
    def finger_geoms(self) -> tuple[str, str]:
        return f"{self.body}_finger_left", f"{self.body}_finger_right"

    @property
    def opening_tendon(self) -> str:
        return f"{self.body}_opening"

    @property
    def actuator(self) -> str:
        """Position actuator on the opening [m], ctrlrange [0, MAX_OPENING]."""
        return f"{self.body}_gripper"


def _sphere_mesh(spec, name: str, design: SphereDesign):
    """Add the textured polyhedron mesh and its material; returns (mesh name, material name)."""
    import mujoco

    atlas = marker_atlas(design)
    tex = spec.add_texture(name=f"{name}_atlas", type=mujoco.mjtTexture.mjTEXTURE_2D)
    tex.width, tex.height, tex.nchannel = atlas.image.shape[1], atlas.image.shape[0], 3
    tex.data = atlas.image.tobytes()
    mat = spec.add_material(name=f"{name}_markers")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    mat.emission, mat.specular, mat.shininess, mat.reflectance = MARKER_EMISSION, 0.0, 0.0, 0.0

    faces = rhombicuboctahedron_faces(design.edge_length)
    verts = np.concatenate([f.vertices_sphere for f in faces])  # per-face copies keep the faces flat
    tri, texcoord, normals, tri_normal = [], [], [], []
    start = 0
    for k, (face, uv) in enumerate(zip(faces, atlas.face_uv)):
        n = len(face.vertices_sphere)
        for j in range(1, n - 1):  # fan; vertices are counter-clockwise from outside
            tri.append([start, start + j, start + j + 1])
            tri_normal.append([k, k, k])
        # MuJoCo's texcoord (0, 0) is the first pixel of the texture data (the image's top-left),
        # v growing downwards: the atlas coordinates go in unchanged (checked by rendering).
        texcoord.append(uv)
        normals.append(face.normal_sphere)
        start += n
    mesh = spec.add_mesh(name=f"{name}_mesh")
    mesh.uservert = verts.reshape(-1).tolist()
    mesh.userface = np.array(tri).reshape(-1).tolist()
    mesh.usertexcoord = np.concatenate(texcoord).reshape(-1).tolist()
    mesh.userfacetexcoord = np.array(tri).reshape(-1).tolist()
    mesh.usernormal = np.array(normals).reshape(-1).tolist()
    mesh.userfacenormal = np.array(tri_normal).reshape(-1).tolist()
    return mesh.name, mat.name


def attach_umi(
    spec,
    *,
    name: str = "umi",
    design: SphereDesign = DEFAULT_DESIGN,
    mocap: bool = False,
    T_world_tip: np.ndarray | None = None,
):
    """Add a UMI gripper to ``spec`` as a child of the world body; returns its MjsBody.

    Args:
        spec: the mujoco.MjSpec to extend.
        name: body name, also the prefix of all its elements (see ``UmiNames``).
        design: the tracking sphere to mount.
        mocap: the gripper is always a free body (free joint ``<name>_free``). With True, a
            mocap body ``<name>_hand`` (the operator's hand, moved through data.mocap_pos/quat)
            holds it through a stiff weld and gravity compensation. A bare mocap gripper
            would not do: mocap bodies have zero velocity, so their friction cannot drag
            a grasped handle.
        T_world_tip: initial pose of the tip frame, 4x4; identity if None.

    The fingers collide (contype = conaffinity = 1, priority 1 so their friction and
    stiff solref govern the grasp whatever the object's) and grasp best with elliptic
    friction cones (set ``spec.option.cone``; ``umi_spec`` does). The sphere, mast and
    housing do not collide with anything.
    """
    import mujoco
    from scipy.spatial.transform import Rotation

    if spec.body(name) is not None:
        raise RobotModelError(f"the spec already has a body named {name!r}; pass another name")
    T = np.eye(4) if T_world_tip is None else np.asarray(T_world_tip, dtype=float)
    if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise RobotModelError(f"T_world_tip must be a rigid 4x4 transform, got {T.tolist()}")

    names = UmiNames(name)
    mesh_name, marker_mat = _sphere_mesh(spec, name, design)
    plastic = spec.add_material(name=f"{name}_plastic", rgba=[0.15, 0.15, 0.17, 1.0], specular=0.1)
    pad = spec.add_material(name=f"{name}_pad", rgba=[0.85, 0.45, 0.1, 1.0], specular=0.0)

    pos, quat = T[:3, 3], quat_wxyz_from_xyzw(Rotation.from_matrix(T[:3, :3]).as_quat())
    body = spec.worldbody.add_body(name=name, pos=pos, quat=quat)
    body.add_freejoint(name=names.free_joint)
    if mocap:
        # The hand carries the weight (gravcomp) and drags the gripper through a stiff weld.
        spec.worldbody.add_body(name=names.hand_body, pos=pos, quat=quat, mocap=True)
        spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY, name=names.hand_weld,
                          name1=names.hand_body, name2=name, solref=list(WELD_SOLREF),
                          data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0])
        body.gravcomp = 1.0
    no_contact = dict(contype=0, conaffinity=0, material=plastic.name)
    body.add_geom(name=f"{name}_rail", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.06, 0.015, 0.01],
                  pos=[0, 0, -0.055], mass=0.05, **no_contact)
    body.add_geom(name=f"{name}_housing", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.035, 0.03, 0.035],
                  pos=[0, 0, -0.10], mass=UMI_MASS - 0.15, **no_contact)
    body.add_geom(name=f"{name}_grip", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.016, 0.05],
                  pos=[0, -0.09, -0.115], quat=[np.sqrt(0.5), np.sqrt(0.5), 0, 0], mass=0.08, **no_contact)
    sphere_bottom = SPHERE_CENTRE_TIP[1] - design.across_faces / 2.0
    body.add_geom(name=f"{name}_mast", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.006, 0.0],
                  fromto=[0, 0.028, SPHERE_CENTRE_TIP[2], 0, sphere_bottom + 0.002, SPHERE_CENTRE_TIP[2]],
                  mass=0.02, **no_contact)
    body.add_geom(name=names.sphere_geom, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name,
                  pos=SPHERE_CENTRE_TIP, contype=0, conaffinity=0, material=marker_mat, mass=SPHERE_MASS)
    body.add_site(name=names.tip_site, pos=[0, 0, 0], size=[0.005, 0, 0], group=SITE_GROUP)
    body.add_site(name=names.sphere_site, pos=SPHERE_CENTRE_TIP, size=[0.005, 0, 0], group=SITE_GROUP)

    centre_z = 0.5 * (FINGER_SPAN_Z[0] + FINGER_SPAN_Z[1])
    half = [FINGER_THICKNESS / 2, FINGER_WIDTH / 2, 0.5 * (FINGER_SPAN_Z[1] - FINGER_SPAN_Z[0])]
    for side, sign in ((0, 1.0), (1, -1.0)):
        finger = body.add_body(name=names.finger_bodies[side], gravcomp=body.gravcomp)
        finger.add_joint(name=names.finger_joints[side], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[sign, 0, 0],
                         range=[0, MAX_OPENING / 2], armature=FINGER_ARMATURE, damping=[FINGER_DAMPING, 0, 0])
        # closed (q = 0): the pad faces touch at x = 0
        finger.add_geom(name=names.finger_geoms[side], type=mujoco.mjtGeom.mjGEOM_BOX, size=half,
                        pos=[sign * FINGER_THICKNESS / 2, 0, centre_z], mass=FINGER_MASS, contype=1, conaffinity=1,
                        condim=4, friction=FINGER_FRICTION, solref=CONTACT_SOLREF, priority=1, material=pad.name)
    spec.add_exclude(bodyname1=names.finger_bodies[0], bodyname2=names.finger_bodies[1])
    spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=names.finger_joints[1], name2=names.finger_joints[0],
                      data=[0, 1] + [0] * 10)
    tendon = spec.add_tendon(name=names.opening_tendon)
    for j in names.finger_joints:
        tendon.wrap_joint(j, 1.0)
    act = spec.add_actuator(name=names.actuator, trntype=mujoco.mjtTrn.mjTRN_TENDON, target=tendon.name,
                            ctrlrange=[0, MAX_OPENING], ctrllimited=1, forcerange=[-GRIPPER_FORCE, GRIPPER_FORCE],
                            forcelimited=1)
    act.set_to_position(kp=GRIPPER_KP)
    return body


def umi_spec(*, design: SphereDesign = DEFAULT_DESIGN, mocap: bool = False, name: str = "umi"):
    """A stand-alone MjSpec: the UMI gripper at the origin (tip frame = world), a light, no floor.

    Options for grasping (elliptic cones, impratio 10) and a 640x480 offscreen buffer are set.
    """
    import mujoco

    spec = mujoco.MjSpec()
    spec.modelname = "umi"
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, 640)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, 480)
    spec.worldbody.add_light(name="key", pos=[0.3, -0.3, 1.0], dir=[-0.3, 0.3, -1.0], castshadow=False,
                             diffuse=[0.6, 0.6, 0.6])
    attach_umi(spec, name=name, design=design, mocap=mocap)
    return spec
