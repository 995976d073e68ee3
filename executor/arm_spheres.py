"""The Panda as spheres: each collision body covered by a few spheres, for distance queries against a voxel world.

A signed distance field answers "how far is this point from the scene" in one trilinear lookup; a sphere of
radius r centred at c is clear by ``sdf(c) - r``. cuRobo and MoveIt's CHOMP plan the same way. The spheres
are fitted once, here, to the planning model's collision meshes (robots.panda.panda_spec; MuJoCo collides their
convex hulls): points filling each body's hulls are clustered (k-means, seeded) into its spheres' centres,
points sampled on the hulls' surfaces go to their nearest centre, and each sphere reaches the farthest
surface point it was given. Every sampled surface point lies inside a sphere (so does the solid inside);
between samples a sphere may miss the surface by a fraction of SURFACE_SAMPLE_SPACING_M, which the planner's
clearance margin covers. The spheres reach 1.4-5 cm past the hulls (docs/collision_world.md), too much where the
arm passes furniture by a centimetre (a hook in a sliding door beside a fridge): the hulls' surface points
(``hull_points_body_m``, HULL_POINT_SPACING_M apart) give the exact distance where the spheres say a body is near
(executor.scene_collision's narrow phase).

Frames: centres in each body's own frame [m]; ``centres_in`` maps them into the model's world, which for
executor.ik's planning model is the robot base (panda_link0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import mujoco
import numpy as np

# Bodies covered, with the spheres each gets: link0 and link1 stand on the base (placement), link2..7 and the
# hand move. A finger is one small box pair: 2 spheres reach it.
# The wrist (link6, link7) comes nearest to the furniture, beside the handle: more, smaller spheres there (link7
# at 10 reaches 2.1 cm past its hull at most, at 6 3.2 cm).
SPHERES_PER_BODY = {"panda_link0": 8, "panda_link1": 8, "panda_link2": 8, "panda_link3": 8, "panda_link4": 8,
                    "panda_link5": 10, "panda_link6": 12, "panda_link7": 10, "panda_hand": 8,
                    "panda_leftfinger": 2, "panda_rightfinger": 2}
# Surface samples per body are spaced about this far apart [m]: the fit takes 0.2 s (2.5 s at 5 mm, for spheres
# reaching past the hulls by 4.4 cm at most instead of 5.0 cm).
SURFACE_SAMPLE_SPACING_M = 0.008
# The narrow phase's points on each body's hulls are about this far apart [m]: 300-900 points a link.
HULL_POINT_SPACING_M = 0.01
KMEANS_SEED = 0  # the fit is deterministic: the same spheres every run
KMEANS_ITERATIONS = 30


@dataclass(frozen=True)
class ArmSpheres:
    """Spheres covering the robot's collision bodies.

    Attributes:
        body_names: the body each sphere belongs to, (S,) str.
        body_ids: those bodies' ids in the model the spheres were fitted on, (S,) int.
        centres_body_m: each sphere's centre in its body's frame [m], (S, 3).
        radii_m: radii [m], (S,).
        hull_points_body_m: per covered body (by name), points on its collision hulls in its frame [m], (P, 3).
    """

    body_names: tuple[str, ...]
    body_ids: np.ndarray
    centres_body_m: np.ndarray
    radii_m: np.ndarray
    hull_points_body_m: dict

    def __post_init__(self):
        for a in (self.body_ids, self.centres_body_m, self.radii_m, *self.hull_points_body_m.values()):
            a.setflags(write=False)

    def __len__(self) -> int:
        return len(self.radii_m)

    @cached_property
    def hull_slack_m(self) -> dict:
        """Per covered body (by name), how far its hull points lie outside its spheres at most [m] (>= 0): in true
        distance a hull point is never nearer a surface than its body's nearest sphere surface less this (the fit
        covers the hulls to 0-3.2 mm); an interpolated field needs a margin more (scene_collision)."""
        out = {}
        names = np.asarray(self.body_names)
        for name, hull in self.hull_points_body_m.items():
            mine = names == name
            gap = np.linalg.norm(hull[:, None, :] - self.centres_body_m[mine][None], axis=2) - self.radii_m[mine]
            out[name] = float(max(0.0, gap.min(axis=1).max(initial=0.0)))
        return out

    def select(self, bodies) -> np.ndarray:
        """Indices (K,) of the spheres on the named bodies."""
        wanted = set(bodies)
        return np.array([k for k, n in enumerate(self.body_names) if n in wanted], dtype=np.int64)

    def centres_in(self, data: mujoco.MjData, index: np.ndarray | None = None) -> np.ndarray:
        """Sphere centres [m] (S, 3) in the model's world frame after mj_kinematics on ``data``; ``index``
        picks a subset."""
        ids = self.body_ids if index is None else self.body_ids[index]
        c = self.centres_body_m if index is None else self.centres_body_m[index]
        R = data.xmat[ids].reshape(-1, 3, 3)
        return np.einsum("kij,kj->ki", R, c) + data.xpos[ids]


def _geom_points(m: mujoco.MjModel, geom: int, spacing_m: float,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points [m] on a geom's convex hull (its mesh's, or a box) and points filling it, in its body's frame."""
    from scipy.spatial import ConvexHull

    if m.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = m.geom_dataid[geom]
        v = m.mesh_vert[m.mesh_vertadr[mesh]: m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]].astype(float)
    elif m.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX:
        v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * m.geom_size[geom]
    else:
        raise ValueError(f"geom {m.geom(geom).name}: only mesh and box geoms are covered by spheres")
    hull = ConvexHull(v)
    f = hull.simplices
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    n = max(len(v), int(math.ceil(area.sum() / spacing_m**2)))
    tri = rng.choice(len(f), size=n, p=area / area.sum())
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1.0
    u[flip], w[flip] = 1.0 - u[flip], 1.0 - w[flip]
    surface = np.concatenate([v, a[tri] + u[:, None] * (b[tri] - a[tri]) + w[:, None] * (c[tri] - a[tri])])
    lo, hi = v.min(axis=0), v.max(axis=0)
    box = lo + rng.random((max(64, int(math.ceil(np.prod(hi - lo) / spacing_m**3))), 3)) * (hi - lo)
    solid = box[np.all(box @ hull.equations[:, :3].T + hull.equations[:, 3] <= 0.0, axis=1)]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.geom_quat[geom])
    R = R.reshape(3, 3)
    return surface @ R.T + m.geom_pos[geom], solid @ R.T + m.geom_pos[geom]


def fit_arm_spheres(m: mujoco.MjModel, spheres_per_body: dict[str, int] = SPHERES_PER_BODY,
                    spacing_m: float = SURFACE_SAMPLE_SPACING_M) -> ArmSpheres:
    """Cover each named body's collision geoms (contype or conaffinity set) with its number of spheres."""
    from scipy.cluster.vq import kmeans2

    rng = np.random.default_rng(KMEANS_SEED)
    names, ids, centres, radii, hulls = [], [], [], [], {}
    for body, k in spheres_per_body.items():
        b = m.body(body).id
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and (m.geom_contype[g] or m.geom_conaffinity[g])]
        if not geoms:
            continue
        parts = [_geom_points(m, g, spacing_m, rng) for g in geoms]
        hulls[body] = np.concatenate([_geom_points(m, g, HULL_POINT_SPACING_M, rng)[0] for g in geoms])
        surface = np.concatenate([p[0] for p in parts])
        solid = np.concatenate([p[1] for p in parts] + [surface])
        k = min(k, len(solid))
        centre, _ = kmeans2(solid, k, iter=KMEANS_ITERATIONS, minit="++", seed=np.random.default_rng(KMEANS_SEED))
        nearest = np.argmin(np.linalg.norm(surface[:, None, :] - centre[None], axis=2), axis=1)
        for j in np.unique(nearest):
            names.append(body)
            ids.append(b)
            centres.append(centre[j])
            radii.append(float(np.linalg.norm(surface[nearest == j] - centre[j], axis=1).max()))
    return ArmSpheres(tuple(names), np.array(ids), np.array(centres), np.array(radii), hulls)


@lru_cache(maxsize=1)
def panda_spheres() -> ArmSpheres:
    """The Panda's spheres, fitted on robots.panda.panda_spec's collision meshes (body ids of that model)."""
    from robots.panda import panda_spec

    return fit_arm_spheres(panda_spec().compile())
