"""ObjectBuilder: geometry, joint and functional-element helpers shared by every catalogue kind.

All coordinates passed to the builder are in the object frame (see
``artisg.sim.catalogue.asset``): moving parts are child bodies of the root with
identity orientation, so the builder converts object-frame points to body-local
ones by subtracting the body position. Metres, radians, kg.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from artisg.sim.catalogue import materials as mat
from artisg.sim.catalogue.asset import ElementSpec, JointSpec, ObjectAsset
from artisg.sim.ground_truth import ElementLabel

BOX = mujoco.mjtGeom.mjGEOM_BOX
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER

WOOD_DENSITY = 600.0  # [kg/m^3]
METAL_DENSITY = 2700.0  # handles [kg/m^3]
SHELL_DENSITY = 400.0  # appliance sheet-metal shells, modelled as solid boxes [kg/m^3]
TRIM_DENSITY = 50.0  # visual-only trim (glass, displays) [kg/m^3]

PANEL = 0.018  # carcass board thickness [m]
REVEAL = 0.003  # gap between a moving part and its frame or neighbour [m]
HIDDEN_GROUP = 4  # geom group not drawn by default (MuJoCo shows groups 0-2)

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class JointParams:
    """Passive joint dynamics: damping [N m s/rad or N s/m], dry friction [N m or N], armature [kg m^2 or kg]."""

    damping: float
    frictionloss: float
    armature: float


DOOR_JOINT = JointParams(damping=0.6, frictionloss=0.15, armature=0.02)
HEAVY_DOOR_JOINT = JointParams(damping=1.5, frictionloss=0.4, armature=0.05)
FLAP_JOINT = JointParams(damping=0.8, frictionloss=0.25, armature=0.02)  # flip-down / lift-up, gravity compensated
DRAWER_JOINT = JointParams(damping=6.0, frictionloss=1.0, armature=0.1)
SLIDING_DOOR_JOINT = JointParams(damping=6.0, frictionloss=1.0, armature=0.1)
KNOB_JOINT = JointParams(damping=0.002, frictionloss=0.004, armature=2e-4)


def add_cube_texture(spec: mujoco.MjSpec, name: str, image: np.ndarray) -> str:
    """A cube texture showing the square (N, N, 3) uint8 `image` on all six faces."""
    h, w = image.shape[:2]
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_CUBE, width=w, height=h, nchannel=3)
    tex.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()
    return name


def opening_axis(lever: np.ndarray, normal: np.ndarray = X) -> np.ndarray:
    """Unit rotation axis that swings `lever` (hinge line -> free edge, perpendicular to `normal`) out along `normal`.

    For a rotation about a, the free edge moves along a x lever; a = lever x normal
    gives (lever x normal) x lever = normal |lever|^2 for lever perpendicular to normal.
    """
    a = np.cross(np.asarray(lever, float), np.asarray(normal, float))
    return a / np.linalg.norm(a)


class ObjectBuilder:
    """Accumulates the geoms, parts, joints and elements of one object into its own MjSpec."""

    def __init__(self, kind: str, label: str, rng: np.random.Generator):
        self.kind = kind
        self.label = label
        self.rng = rng
        self.spec = mujoco.MjSpec()
        self.spec.compiler.degree = False  # MjSpec defaults to degrees; all ArtiSG angles are radians
        self.root = self.spec.worldbody.add_body(name="root")
        self._body_pos: dict[str, np.ndarray] = {"root": np.zeros(3)}
        self._joints: list[JointSpec] = []
        self._elements: list[ElementSpec] = []
        self._counts: dict[str, int] = {}
        self._lo = np.full(3, np.inf)
        self._hi = np.full(3, -np.inf)

    # ------------------------------------------------------------------ names, materials, bodies
    def next_name(self, stem: str) -> str:
        """Numbered name, counted per object: "handle" -> "handle_0", then "handle_1", ..."""
        k = self._counts.get(stem, 0)
        self._counts[stem] = k + 1
        return f"{stem}_{k}"

    def material(self, name: str, image: np.ndarray | None = None, rgb=(1.0, 1.0, 1.0), *,
                 specular: float = 0.25, shininess: float = 0.3, reflectance: float = 0.0,
                 emission: float = 0.0) -> str:
        """Add a material, textured by `image` (H, W, 3) uint8 if given.

        The texture is a cube texture without texuniform: every box face shows the whole
        image stretched over it (2D textures streak on box sides in MuJoCo).
        """
        m = self.spec.add_material(name=name, rgba=[*rgb, 1.0], specular=specular, shininess=shininess,
                                   reflectance=reflectance, emission=emission)
        if image is not None:
            add_cube_texture(self.spec, name, image)
            m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
        return name

    def surface(self, name: str, style: str, rgb) -> str:
        """Material in one of the styles "wood", "paint", "metal", "plastic", "glass" of colour `rgb`."""
        rng = self.rng
        if style == "wood":
            return self.material(name, mat.wood(rng, rgb), specular=0.15, shininess=0.2)
        if style == "paint":
            return self.material(name, mat.painted(rng, rgb), specular=0.3, shininess=0.4)
        if style == "metal":
            return self.material(name, mat.brushed_metal(rng, rgb), specular=0.6, shininess=0.6)
        if style == "plastic":
            return self.material(name, mat.painted(rng, rgb, grain=0.02), specular=0.35, shininess=0.5)
        if style == "glass":
            return self.material(name, rgb=rgb, specular=0.9, shininess=0.9)
        raise ValueError(f"unknown surface style {style!r}")

    def part(self, name: str, pos, *, gravcomp: bool = False) -> mujoco.MjsBody:
        """A moving part: child body of the root at object-frame `pos`, identity orientation."""
        body = self.root.add_body(name=name, pos=list(map(float, pos)))
        if gravcomp:
            # Counterbalanced like a real flap door (springs, gas struts): stays where it is left.
            body.gravcomp = 1.0
        self._body_pos[name] = np.asarray(pos, float)
        return body

    def _local(self, body: mujoco.MjsBody, p) -> list[float]:
        return list(map(float, np.asarray(p, float) - self._body_pos[body.name]))

    def _grow(self, lo, hi) -> None:
        self._lo = np.minimum(self._lo, lo)
        self._hi = np.maximum(self._hi, hi)

    @staticmethod
    def _style(g: mujoco.MjsGeom, material: str | None, rgba, collide: bool, group: int, density: float) -> None:
        if material is not None:
            g.material = material
        if rgba is not None:
            g.rgba = list(rgba)
        if not collide:
            g.contype = 0
            g.conaffinity = 0
        g.group = group
        g.density = density

    # ------------------------------------------------------------------ primitives
    def box(self, body: mujoco.MjsBody, name: str, lo, hi, material: str | None = None, *, rgba=None,
            collide: bool = True, group: int = 0, density: float = WOOD_DENSITY) -> str:
        """Axis-aligned box between object-frame corners `lo` and `hi`."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        g = body.add_geom(name=name, type=BOX, size=list((hi - lo) / 2), pos=self._local(body, (lo + hi) / 2))
        self._style(g, material, rgba, collide, group, density)
        self._grow(lo, hi)
        return name

    def rod(self, body: mujoco.MjsBody, name: str, p0, p1, radius: float, material: str | None = None, *,
            shape=CAPSULE, rgba=None, collide: bool = True, group: int = 0, density: float = METAL_DENSITY) -> str:
        """Capsule or cylinder of `radius` from object-frame point `p0` to `p1`."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        g = body.add_geom(name=name, type=shape, size=[radius, 0.0, 0.0])
        g.fromto = [*self._local(body, p0), *self._local(body, p1)]
        self._style(g, material, rgba, collide, group, density)
        self._grow(np.minimum(p0, p1) - radius, np.maximum(p0, p1) + radius)
        return name

    # ------------------------------------------------------------------ joints
    def _joint(self, body, name, jtype, axis, open_value, params: JointParams) -> str:
        body.add_joint(name=name, type=jtype, axis=list(map(float, axis)), range=[0.0, float(open_value)],
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=[params.damping, 0.0, 0.0],
                       frictionloss=params.frictionloss, armature=params.armature)
        self._joints.append(JointSpec(name=name, closed=0.0, open=float(open_value)))
        return name

    def hinge(self, body, name: str, axis, open_angle: float, params: JointParams = DOOR_JOINT) -> str:
        """Revolute joint through the body origin; `axis` signed so that +angle opens [rad]."""
        return self._joint(body, name, mujoco.mjtJoint.mjJNT_HINGE, axis, open_angle, params)

    def slide(self, body, name: str, axis, travel: float, params: JointParams = DRAWER_JOINT) -> str:
        """Prismatic joint; `axis` signed so that +travel opens [m]."""
        return self._joint(body, name, mujoco.mjtJoint.mjJNT_SLIDE, axis, travel, params)

    # ------------------------------------------------------------------ functional elements
    def add_element(self, name, label: ElementLabel, detail, geoms, visible, joint) -> ElementSpec:
        e = ElementSpec(name=name, label=label, detail=detail, geoms=tuple(geoms), visible=visible, joint=joint)
        self._elements.append(e)
        return e

    def bar_handle(self, body, face_point, along, length: float, *, joint: str | None, material: str,
                   radius: float | None = None, standoff: float | None = None, detail: str = "bar handle",
                   normal=X) -> ElementSpec:
        """A graspable bar (capsule) on two posts, centred over `face_point` on a face with outward `normal`.

        radius: bar radius [m], default drawn in [6, 9] mm (1.2-1.8 cm thick).
        standoff: face to bar axis [m], default drawn in [40, 55] mm.
        """
        rng = self.rng
        radius = float(rng.uniform(0.006, 0.009)) if radius is None else radius
        standoff = float(rng.uniform(0.040, 0.055)) if standoff is None else standoff
        name = self.next_name("handle")
        c = np.asarray(face_point, float) + standoff * np.asarray(normal, float)
        a = np.asarray(along, float)
        geoms = [self.rod(body, name, c - a * length / 2, c + a * length / 2, radius, material)]
        inset = min(0.02, 0.2 * length)
        post = 0.55 * radius
        for k, s in enumerate((-1.0, 1.0)):
            base = np.asarray(face_point, float) + a * s * (length / 2 - inset)
            lo = np.minimum(base, base + standoff * np.asarray(normal)) - post * (1 - np.abs(normal))
            hi = np.maximum(base, base + standoff * np.asarray(normal)) + post * (1 - np.abs(normal))
            geoms.append(self.box(body, f"{name}_post_{k}", lo, hi, material, density=METAL_DENSITY))
        return self.add_element(name, "handle", detail, geoms, True, joint)

    def knob(self, body, face_point, *, joint: str | None, material: str, label: ElementLabel = "knob",
             radius: float | None = None, depth: float | None = None, detail: str = "round knob",
             pointer_material: str | None = None, stem: bool = True) -> ElementSpec:
        """A round knob on the +x face at `face_point`: a thin stem and a cylinder cap.

        With `pointer_material` a small raised bar on the cap marks its rotation (stove knobs).
        """
        rng = self.rng
        radius = float(rng.uniform(0.013, 0.018)) if radius is None else radius
        depth = float(rng.uniform(0.018, 0.024)) if depth is None else depth
        name = self.next_name("knob")
        p = np.asarray(face_point, float)
        s = 0.018 if stem else 0.0
        geoms = [self.rod(body, name, p + X * s, p + X * (s + depth), radius, material, shape=CYLINDER,
                          density=1200.0)]
        if stem:
            geoms.append(self.rod(body, f"{name}_stem", p, p + X * s, 0.4 * radius, material, shape=CYLINDER,
                                  density=1200.0))
        if pointer_material is not None:
            tip = p + X * (s + depth)
            geoms.append(self.box(body, f"{name}_pointer", tip + [-0.004, -0.0025, 0.1 * radius],
                                  tip + [0.002, 0.0025, 0.9 * radius], pointer_material, density=1200.0))
        return self.add_element(name, label, detail, geoms, True, joint)

    def push_button(self, body, face_point, half_size: float, *, material: str, joint: str | None = None,
                    protrude: float = 0.004, detail: str = "push button") -> ElementSpec:
        """A square push button standing `protrude` [m] off the +x face at `face_point`."""
        name = self.next_name("button")
        p = np.asarray(face_point, float)
        g = self.box(body, name, p + [-0.002, -half_size, -half_size], p + [protrude, half_size, half_size],
                     material, density=1200.0)
        return self.add_element(name, "button", detail, [g], True, joint)

    def edge_strip(self, body, edge_point, *, joint: str, height: float, side: float,
                   protrude: float = 0.025, width: float = 0.010, detail: str = "edge pull") -> ElementSpec:
        """Hidden grip strip at the free edge of a handle-less door (an "edge" element).

        A fin `protrude` [m] ahead of the face, `width` [m] thick along y, `height` [m] tall,
        ending flush with the edge at `edge_point` (on the +x face); `side` = +1 when the
        free edge is the part's +y edge, -1 for -y. It is in the hidden geom group (no
        pixels in RGB, depth or segmentation renders) but collides, so a parallel gripper
        coming from the front can pinch it the way fingers pull a real door edge.
        """
        name = self.next_name("edge")
        p = np.asarray(edge_point, float)
        y0, y1 = sorted((p[1], p[1] - side * width))
        g = self.box(body, name, [p[0], y0, p[2] - height / 2], [p[0] + protrude, y1, p[2] + height / 2],
                     rgba=[1.0, 0.2, 0.8, 1.0], group=HIDDEN_GROUP, density=TRIM_DENSITY)
        return self.add_element(name, "edge", detail, [g], False, joint)

    # ------------------------------------------------------------------ furniture shapes
    def carcass(self, x0: float, x1: float, width: float, z0: float, z1: float, material: str, *,
                t: float = PANEL, back: bool = True, density: float = WOOD_DENSITY) -> None:
        """Hollow box open at the front (x1 side): sides, top, bottom, back, on the root body."""
        w = width / 2
        r = self.root
        self.box(r, "side_left", [x0, -w, z0], [x1, -w + t, z1], material, density=density)
        self.box(r, "side_right", [x0, w - t, z0], [x1, w, z1], material, density=density)
        self.box(r, "bottom", [x0, -w + t, z0], [x1, w - t, z0 + t], material, density=density)
        self.box(r, "top", [x0, -w + t, z1 - t], [x1, w - t, z1], material, density=density)
        if back:
            self.box(r, "back", [x0, -w + t, z0 + t], [x0 + t, w - t, z1 - t], material, density=density)

    def plinth(self, x0: float, x1: float, width: float, height: float, material: str) -> None:
        """Toe kick or base under the carcass: box from x0 to x1 (set x1 behind the front to recess it), z 0..height."""
        self.box(self.root, "plinth", [x0, -width / 2 + 0.01, 0.0], [x1, width / 2 - 0.01, height], material)

    def finish(self, size) -> ObjectAsset:
        """Close the builder and return the asset; `size` = (depth, width, height) without handles [m]."""
        return ObjectAsset(kind=self.kind, label=self.label, spec=self.spec, size=np.asarray(size, float),
                           aabb=np.stack([self._lo, self._hi]), joints=tuple(self._joints),
                           elements=tuple(self._elements))


def sample_dims(rng: np.random.Generator, defaults: dict[str, tuple[float, float]], **given) -> dict[str, float]:
    """Draw each of width/depth/height uniformly from its default range unless given (None = draw) [m]."""
    out = {}
    for key, (lo, hi) in defaults.items():
        v = given.get(key)
        out[key] = float(rng.uniform(lo, hi)) if v is None else float(v)
    return out
