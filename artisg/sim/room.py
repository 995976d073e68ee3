"""Room shell: floor, four walls, lights and camera helpers, with procedural textures.

World frame: z up, floor top at z = 0; the interior spans x in [-Lx/2, Lx/2],
y in [-Ly/2, Ly/2]. The back wall is at y = +Ly/2. Metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from artisg.sim.catalogue import materials as mat

WALL_HEIGHT = 2.60  # [m]
Z = np.array([0.0, 0.0, 1.0])

FLOOR_TILES = {"beige": (0.82, 0.78, 0.70), "grey": (0.62, 0.63, 0.64), "terracotta": (0.66, 0.42, 0.32),
               "white": (0.88, 0.88, 0.86)}
WALL_PAINTS = {"white": (0.90, 0.89, 0.86), "warm": (0.89, 0.84, 0.74), "mint": (0.78, 0.86, 0.80),
               "blue": (0.76, 0.82, 0.88), "grey": (0.80, 0.80, 0.80)}
COUNTER_STONES = {"granite": (0.35, 0.34, 0.33), "marble": (0.86, 0.85, 0.83), "sand": (0.72, 0.66, 0.56),
                  "slate": (0.22, 0.24, 0.26)}


@dataclass(frozen=True)
class Wall:
    """The inner surface of a wall, seen from inside the room.

    Attributes:
        name: "back", "front", "left" or "right".
        origin: (3,) left end of the wall's inner surface at floor level, as seen facing it [m].
        normal: (3,) unit normal pointing into the room.
        length: inner length [m].
    """

    name: str
    origin: np.ndarray
    normal: np.ndarray
    length: float

    @property
    def along(self) -> np.ndarray:
        """Unit direction along the wall, to the right of a person facing it: z x normal."""
        return np.cross(Z, self.normal)

    def frame(self, s: float, offset: float, z: float) -> np.ndarray:
        """4x4 pose with +x = the inward normal, +z up, at `s` along the wall, `offset` off it, height `z` [m]."""
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = self.normal, self.along, Z
        T[:3, 3] = self.origin + s * self.along + offset * self.normal + z * Z
        return T


@dataclass(frozen=True)
class Room:
    """A rectangular room, interior `length_x` x `length_y` [m]."""

    length_x: float
    length_y: float
    height: float = WALL_HEIGHT

    @property
    def bounds(self) -> np.ndarray:
        """(2, 2) [[x_min, y_min], [x_max, y_max]] of the interior floor [m]."""
        return np.array([[-self.length_x / 2, -self.length_y / 2], [self.length_x / 2, self.length_y / 2]])

    def wall(self, name: str) -> Wall:
        hx, hy = self.length_x / 2, self.length_y / 2
        normals = {"back": (0.0, -1.0), "front": (0.0, 1.0), "left": (1.0, 0.0), "right": (-1.0, 0.0)}
        nx, ny = normals[name]
        n = np.array([nx, ny, 0.0])
        centre = np.array([-nx * hx, -ny * hy, 0.0])
        length = self.length_x if name in ("back", "front") else self.length_y
        return Wall(name=name, origin=centre - np.cross(Z, n) * length / 2, normal=n, length=length)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """MuJoCo [w, x, y, z] quaternion of a 3x3 rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def look_at(pos, target) -> np.ndarray:
    """Rotation matrix of a MuJoCo camera at `pos` looking at `target` (camera looks down -z, +y up)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, Z)
    x /= np.linalg.norm(x)
    y = np.cross(-f, x)
    return np.column_stack([x, y, -f])


def add_camera(spec: mujoco.MjSpec, name: str, pos, target, fovy: float) -> None:
    """A fixed world camera `name` at `pos` looking at `target` [m], vertical field of view `fovy` [deg]."""
    spec.worldbody.add_camera(name=name, pos=list(map(float, pos)), quat=list(quat_from_matrix(look_at(pos, target))),
                              fovy=float(fovy))


def add_texture_material(spec: mujoco.MjSpec, name: str, image: np.ndarray, repeat, *, specular: float = 0.1,
                         shininess: float = 0.1, reflectance: float = 0.0) -> str:
    """A plane material textured with `image` (H, W, 3) uint8, repeated `repeat` (2,) times per metre."""
    h, w = image.shape[:2]
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h, nchannel=3)
    tex.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()
    # Measured on planes: with texuniform, texrepeat 1 tiles the image once per 2 m.
    m = spec.add_material(name=name, specular=specular, shininess=shininess, reflectance=reflectance,
                          texuniform=True, texrepeat=[2.0 * float(r) for r in repeat])
    m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
    return name


def add_room(spec: mujoco.MjSpec, room: Room, rng: np.random.Generator) -> None:
    """Floor, four walls and the lights, named "room/..."."""
    if rng.uniform() < 0.6:
        _, rgb = mat.pick(rng, FLOOR_TILES)
        tile = float(rng.uniform(0.3, 0.45))  # [m]
        floor = add_texture_material(spec, "room/floor", mat.tiles(rng, rgb), [1 / (4 * tile)] * 2, specular=0.3,
                                     shininess=0.3)
    else:
        _, rgb = mat.pick(rng, mat.WOODS)
        board = float(rng.uniform(0.12, 0.2))  # plank width [m]
        floor = add_texture_material(spec, "room/floor", mat.planks(rng, rgb), [1 / (4 * board)] * 2, specular=0.2)
    _, rgb = mat.pick(rng, WALL_PAINTS)
    wall_mat = add_texture_material(spec, "room/wall", mat.plaster(rng, rgb), [1.0, 1.0])
    hx, hy = room.length_x / 2, room.length_y / 2
    w = spec.worldbody
    # Planes: 2D textures tile per metre on them, and they collide as half-spaces (the room is convex).
    w.add_geom(name="room/floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[hx, hy, 0.5], pos=[0, 0, 0],
               material=floor, castshadow=False)
    for name in ("back", "front", "left", "right"):
        wall = room.wall(name)
        R = np.column_stack([wall.along, Z, wall.normal])  # plane normal (local z) into the room
        centre = wall.origin + wall.along * wall.length / 2 + Z * room.height / 2
        w.add_geom(name=f"room/wall_{name}", type=mujoco.mjtGeom.mjGEOM_PLANE,
                   size=[wall.length / 2, room.height / 2, 0.5], pos=list(centre), quat=list(quat_from_matrix(R)),
                   material=wall_mat, castshadow=False)

    spec.visual.headlight.ambient = [0.28, 0.28, 0.28]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]
    # Key light with shadows from the room's front, two soft fills from the ceiling.
    w.add_light(name="room/key", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0, -hy, room.height],
                dir=[0.25, 0.6, -1.0], castshadow=True, diffuse=[0.45, 0.45, 0.43], specular=[0.2, 0.2, 0.2])
    for k, x in enumerate((-hx / 2, hx / 2)):
        w.add_light(name=f"room/fill_{k}", type=mujoco.mjtLightType.mjLIGHT_SPOT, pos=[x, 0.0, room.height - 0.05],
                    dir=[0, 0.2, -1.0], castshadow=False, diffuse=[0.3, 0.3, 0.3], cutoff=80.0, exponent=2.0,
                    attenuation=[1.0, 0.0, 0.0])
