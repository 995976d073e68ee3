"""Layout: where catalogue objects, counters and the anchor go in a room, and its assembly into a SimScene.

A scene family fills a Layout (pure placement decisions, object frames in the
world); ``assemble`` turns it into one MjSpec: room shell, counters, objects
attached under "<object_id>/" names, contact excludes, cameras, anchor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import mujoco
import numpy as np

from artisg.sim import room as room_mod
from artisg.sim.catalogue import ObjectAsset
from artisg.sim.catalogue import materials as mat
from artisg.sim.catalogue.builder import add_cube_texture
from artisg.sim.records import ElementRecord, JointRecord, ObjectRecord
from artisg.sim.room import Room, Wall, add_camera, quat_from_matrix
from artisg.sim.sim_scene import Placement, SimScene

WALL_GAP = 0.005  # between an object's back and the wall [m]
UNIT_GAP = 0.01  # between side-by-side units [m]
COUNTER_OVERHANG = 0.025  # counter slab beyond the unit fronts [m]
ANCHOR_SIZE = 0.20  # side of the square anchor plate [m]
ANCHOR_THICKNESS = 0.002  # [m]
OVERVIEW_FOVY = 60.0  # [deg]
OVERVIEW_ASPECT = 4 / 3  # width / height the overview camera is framed for
OVERVIEW_MARGIN = 0.3  # free space framed on each side of the objects [m]
OVERVIEW_HEIGHT = 2.2  # highest camera position; lower for low content [m]
OFFSCREEN_MAX = (1920, 1440)  # default offscreen buffer (width, height) [px]; render_scene grows it


@dataclass
class _Item:
    object_id: str
    asset: ObjectAsset
    T_world_obj: np.ndarray
    support: str


@dataclass
class _Counter:
    T_world: np.ndarray  # centre pose
    half: np.ndarray  # half extents (3,)


@dataclass
class Layout:
    """Placement decisions of one scene, in the world frame."""

    room: Room
    items: list[_Item] = field(default_factory=list)
    counters: list[_Counter] = field(default_factory=list)
    anchor: tuple[str, float, float] | None = None  # (wall, s along it, height) of the anchor centre
    _counts: dict[str, int] = field(default_factory=dict)

    def _new_id(self, kind: str) -> str:
        k = self._counts.get(kind, 0)
        self._counts[kind] = k + 1
        return f"{kind}_{k}"

    def place(self, asset: ObjectAsset, T_world_obj: np.ndarray, support: str) -> str:
        """Place `asset` with its object frame at `T_world_obj`; returns the new object id."""
        oid = self._new_id(asset.kind)
        self.items.append(_Item(oid, asset, T_world_obj, support))
        return oid

    def on_wall(self, wall: Wall, s_left: float, asset: ObjectAsset, *, z: float = 0.0, back_gap: float = WALL_GAP,
                support: str = "floor") -> str:
        """Place `asset` with its back `back_gap` off `wall`, left side at `s_left` along it, base at height `z` [m]."""
        T = wall.frame(s_left + asset.width / 2, back_gap + asset.depth / 2, z)
        return self.place(asset, T, support)

    def add_counter(self, wall: Wall, s0: float, s1: float, depth: float, z0: float, z1: float) -> None:
        """A counter slab from s0 to s1 along `wall`, `depth` deep, between heights z0 and z1 [m]."""
        T = wall.frame((s0 + s1) / 2, depth / 2, (z0 + z1) / 2)
        self.counters.append(_Counter(T, np.array([depth / 2, (s1 - s0) / 2, (z1 - z0) / 2])))


def _attach(spec: mujoco.MjSpec, item: _Item) -> ObjectRecord:
    oid, asset = item.object_id, item.asset
    prefix = f"{oid}/"
    frame = spec.worldbody.add_frame(pos=list(item.T_world_obj[:3, 3]),
                                     quat=list(quat_from_matrix(item.T_world_obj[:3, :3])))
    body = frame.attach_body(asset.spec.worldbody.first_body(), prefix, "")
    body.name = oid
    # Bodies welded to the world are not filtered against their children: exclude every pair by hand.
    names = [oid] + [prefix + b.name for b in asset.spec.bodies if b.name not in ("world", "root")]
    for a, b in combinations(names, 2):
        spec.add_exclude(bodyname1=a, bodyname2=b)
    return ObjectRecord(
        id=oid, label=asset.label, kind=asset.kind, body=oid,
        joints=tuple(JointRecord(prefix + j.name, j.closed, j.open) for j in asset.joints),
        elements=tuple(ElementRecord(id=prefix + e.name, label=e.label, detail=e.detail,
                                     geoms=tuple(prefix + g for g in e.geoms), visible=e.visible,
                                     joint=None if e.joint is None else prefix + e.joint)
                       for e in asset.elements))


def _object_cameras(spec: mujoco.MjSpec, room: Room, items: list[_Item], placements: list[Placement]) -> None:
    """Camera "<object_id>/view" in front of each articulated object, looking at its front."""
    lo, hi = room.bounds
    for item, p in zip(items, placements):
        if not item.asset.joints:
            continue  # tables and other static furniture get no camera of their own
        c = p.front_center_world
        dist = max(1.0, 1.3 * max(p.size[1], p.size[2]))
        pos = c + dist * p.front_normal_world
        pos[:2] = np.clip(pos[:2], lo + 0.1, hi - 0.1)
        pos[2] = min(c[2] + 0.35, room.height - 0.2)
        add_camera(spec, f"{p.object_id}/view", pos, c, 55.0)


def _world_box(item: _Item) -> np.ndarray:
    """(2, 3) world AABB of an item's geoms at the closed state [m]."""
    lo, hi = item.asset.aabb
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    w = corners @ item.T_world_obj[:3, :3].T + item.T_world_obj[:3, 3]
    return np.array([w.min(axis=0), w.max(axis=0)])


def _overview_camera(spec: mujoco.MjSpec, room: Room, items: list[_Item]) -> None:
    """Camera "overview": high, from the room's front half, framing every object with a margin."""
    boxes = np.array([_world_box(it) for it in items])
    lo, hi = boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)
    target = (lo + hi) / 2
    half_fov_h = np.arctan(np.tan(np.radians(OVERVIEW_FOVY) / 2) * OVERVIEW_ASPECT)
    dist = ((hi[0] - lo[0]) / 2 + OVERVIEW_MARGIN) / np.tan(half_fov_h) + (hi[1] - lo[1]) / 2
    y = max(-room.length_y / 2 + 0.15, target[1] - dist)
    pos = np.array([target[0], y, min(OVERVIEW_HEIGHT, hi[2] + 1.0, room.height - 0.1)])
    add_camera(spec, "overview", pos, target, OVERVIEW_FOVY)


def _anchor(spec: mujoco.MjSpec, room: Room, anchor: tuple[str, float, float]) -> np.ndarray:
    wall = room.wall(anchor[0])
    T = wall.frame(anchor[1], ANCHOR_THICKNESS / 2, anchor[2])
    spec.worldbody.add_geom(name="room/anchor", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=[ANCHOR_THICKNESS / 2, ANCHOR_SIZE / 2, ANCHOR_SIZE / 2], pos=list(T[:3, 3]),
                            quat=list(quat_from_matrix(T[:3, :3])), rgba=[0.97, 0.97, 0.97, 1.0], contype=0,
                            conaffinity=0, castshadow=False)
    # Marker frame: x right and y up as seen facing it, z out of the wall (OpenCV ArUco convention).
    T_anchor = np.eye(4)
    T_anchor[:3, 0], T_anchor[:3, 1], T_anchor[:3, 2] = wall.along, room_mod.Z, wall.normal
    T_anchor[:3, 3] = T[:3, 3] + wall.normal * ANCHOR_THICKNESS / 2
    return T_anchor


def configure_spec(spec: mujoco.MjSpec, name: str) -> None:
    """Physics and rendering options shared by every ArtiSG scene."""
    spec.modelname = name
    spec.compiler.degree = False  # radians, like every catalogue object
    spec.option.timestep = 0.002  # [s]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # grasps of thin handles hold (FACTS.md)
    spec.option.impratio = 10.0
    spec.visual.global_.offwidth, spec.visual.global_.offheight = OFFSCREEN_MAX
    spec.visual.quality.shadowsize = 2048
    spec.copy_during_attach = True


def assemble(layout: Layout, name: str, seed: int, rng: np.random.Generator) -> SimScene:
    """Build the MjSpec of `layout` and return the scene with its ground truth."""
    spec = mujoco.MjSpec()
    configure_spec(spec, name)
    rng = rng.spawn(1)[0]  # room looks drawn apart from the layout's stream
    room_mod.add_room(spec, layout.room, rng)
    if layout.counters:
        _, rgb = mat.pick(rng, room_mod.COUNTER_STONES)
        stone = spec.add_material(name="room/counter", specular=0.4, shininess=0.5)
        stone.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = add_cube_texture(spec, "room/counter",
                                                                               mat.stone(rng, rgb, 512))
        for k, c in enumerate(layout.counters):
            spec.worldbody.add_geom(name=f"room/counter_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(c.half),
                                    pos=list(c.T_world[:3, 3]), quat=list(quat_from_matrix(c.T_world[:3, :3])),
                                    material="room/counter")
    records, placements = [], []
    for item in layout.items:
        records.append(_attach(spec, item))
        placements.append(Placement(object_id=item.object_id, kind=item.asset.kind, T_world_obj=item.T_world_obj,
                                    size=item.asset.size.copy(), support=item.support))
    _overview_camera(spec, layout.room, layout.items)
    _object_cameras(spec, layout.room, layout.items, placements)
    anchor = _anchor(spec, layout.room, layout.anchor) if layout.anchor is not None else None
    return SimScene(name=name, seed=seed, spec=spec, records=tuple(records), placements=tuple(placements),
                    room_bounds=layout.room.bounds, anchor_pose_world=anchor)
