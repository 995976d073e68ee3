"""The room's fixed anchor marker: one ArUco marker printed on the wall plate ``room/anchor``, and its texture."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from artisg.registration.anchor_marker import AnchorMarker
from artisg.errors import SceneError
from artisg.sim.sim_scene import SimScene
from robots.tracking_sphere import DEFAULT_DESIGN, SphereDesign, aruco_dictionary

ANCHOR_GEOM = "room/anchor"
MARKER_GEOM = "room/anchor_marker"
# Same dictionary as the sphere (one detector finds both) with an id far above the sphere's 0..25.
ANCHOR_DICTIONARY = "DICT_4X4_50"
ANCHOR_MARKER_ID = 40
MARKER_FRACTION = 0.8  # marker side / plate side: the rest is the white quiet zone
MARKER_STANDOFF_M = 0.0005  # printed sheet in front of the plate face: no z-fighting [m]
MARKER_EMISSION = 0.6  # self-lit like the sphere's markers, so shading cannot wash the cells out
TEXTURE_PX_PER_CELL = 24


@dataclass(frozen=True)
class PlacedAnchor:
    """The anchor marker and where it hangs.

    Attributes:
        marker: dictionary, id and side of the printed marker.
        T_world_anchor: 4x4 pose of the marker frame (centre, x right, y up, z out of the wall).
    """

    marker: AnchorMarker
    T_world_anchor: np.ndarray


def anchor_plate_half_side_m(anchor: PlacedAnchor) -> float:
    """Half the side of the plate the marker is printed on (marker plus white quiet zone) [m]."""
    return 0.5 * anchor.marker.side_m / MARKER_FRACTION


def scene_anchor(scene: SimScene, design: SphereDesign = DEFAULT_DESIGN) -> PlacedAnchor:
    """The anchor marker of `scene`: DICT_4X4_50 id 40, 0.8 times the plate's side, on the plate's face.

    Raises SceneError if the scene has no anchor plate or the id collides with the sphere's markers.
    """
    if scene.anchor_pose_world is None:
        raise SceneError(f"scene {scene.name!r} has no anchor plate; anchor registration needs one "
                         "(use registration 'shared')")
    geom = scene.spec.geom(ANCHOR_GEOM)
    if geom is not None and geom.type == mujoco.mjtGeom.mjGEOM_BOX:
        side = 2.0 * float(min(geom.size[1], geom.size[2])) * MARKER_FRACTION
    else:
        side = 0.16  # user scenes give only the pose: a 16 cm marker (A4 print)
    if design.dictionary == ANCHOR_DICTIONARY and design.first_id <= ANCHOR_MARKER_ID < design.first_id + 26:
        raise SceneError(f"anchor marker id {ANCHOR_MARKER_ID} collides with the sphere's ids "
                         f"{design.first_id}..{design.first_id + 25} of {design.dictionary}")
    return PlacedAnchor(AnchorMarker(ANCHOR_DICTIONARY, ANCHOR_MARKER_ID, side),
                        np.array(scene.anchor_pose_world, dtype=float))


def marker_image(marker: AnchorMarker) -> np.ndarray:
    """The printed marker as an RGB texture (S, S, 3) uint8, the black square filling it edge to edge."""
    dictionary = aruco_dictionary(marker.dictionary)
    side_px = (dictionary.markerSize + 2) * TEXTURE_PX_PER_CELL
    grey = cv2.aruco.generateImageMarker(dictionary, int(marker.marker_id), side_px, borderBits=1)
    return np.repeat(grey[:, :, None], 3, axis=2)


def add_anchor_marker(spec: mujoco.MjSpec, anchor: PlacedAnchor, name: str = MARKER_GEOM) -> str:
    """Add the printed marker to `spec`: a textured square mesh on the anchor plate's face; returns its geom name.

    The mesh's texture coordinates put the image's top-left pixel at the marker's top-left
    corner (-s/2, +s/2) of the marker frame, so cv2.aruco's corner order maps to
    ``AnchorMarker.corners_anchor()``. The geom does not collide and casts no shadow.
    """
    if spec.geom(name) is not None:
        raise SceneError(f"the spec already has a geom named {name!r}")
    image = marker_image(anchor.marker)
    tex = spec.add_texture(name=f"{name}_tex", type=mujoco.mjtTexture.mjTEXTURE_2D)
    tex.width, tex.height, tex.nchannel = image.shape[1], image.shape[0], 3
    tex.data = image.tobytes()
    mat = spec.add_material(name=f"{name}_mat")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    mat.emission, mat.specular, mat.shininess, mat.reflectance = MARKER_EMISSION, 0.0, 0.0, 0.0
    corners = anchor.marker.corners_anchor()  # TL, TR, BR, BL in the marker frame
    # A thin slab: the front quad carries the texture; MuJoCo meshes need a volume.
    back = corners - [0.0, 0.0, MARKER_STANDOFF_M]
    verts = np.vstack([corners, back])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]] * 2)
    # front faces counter-clockwise seen from +z; back and sides closed
    faces = [[0, 3, 2], [0, 2, 1], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
             [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
    mesh = spec.add_mesh(name=f"{name}_mesh")
    mesh.uservert = verts.reshape(-1).tolist()
    mesh.userface = np.array(faces).reshape(-1).tolist()
    mesh.usertexcoord = uv.reshape(-1).tolist()
    mesh.userfacetexcoord = np.array(faces).reshape(-1).tolist()
    T = anchor.T_world_anchor
    pos = T[:3, 3] + T[:3, 2] * MARKER_STANDOFF_M
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[:3, :3]).reshape(-1))
    spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, pos=pos.tolist(),
                            quat=quat.tolist(), material=mat.name, contype=0, conaffinity=0, castshadow=False)
    return name


def with_anchor_marker(scene: SimScene, anchor: PlacedAnchor) -> SimScene:
    """A copy of `scene` with the printed anchor marker on its plate (the scene itself is unchanged)."""
    spec = scene.spec.copy()
    add_anchor_marker(spec, anchor)
    return SimScene(scene.name, scene.seed, spec, scene.records, scene.placements, scene.room_bounds,
                    scene.anchor_pose_world)
