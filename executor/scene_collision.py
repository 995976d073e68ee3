"""The arm against the scanned scene: the memory's collision world (a voxel grid and its signed distance field,
artisg.memory.collision_world) queried with the arm's spheres (executor.arm_spheres).

Everything the scan saw is in it, objects or not: counters, walls, shelves, the undersides of wall cabinets;
and what it never saw (unknown voxels) counts as occupied, as MoveIt's octomap treats it. The obstacle boxes
(executor.obstacles) stay for what the graph knows object by object; this is what it does not.

Which bodies are checked where (``bodies_for``):
- links 2..7 in every move, as against the boxes: they stay clear of the target too, whose handle the hand
  holds at least a hand's length in front of them;
- the hand in the approach and the stow, the moves that end or start a pre-grasp back-off away from the
  target; in the pre-grasp, grasp, pull, release and retreat, where it is at the handle, only outside the
  target's box (``clearance``'s ``ignore``; executor.planner.hand_zone). Not the fingers: their
  spheres are small, and in the approach they swing past the target's front (a rollout's
  approach ended with a finger's sphere 2 mm into the drawer it was about to open; they reach 1.4 cm past
  the fingers). The start pose (planner.clear_start) and a stowed arm driven between two stances are checked
  with the open fingers too: at rest they are nowhere near the target;
- link0 and link1 stand on the base and only turn about its axis: placement keeps the base body, a column
  round them, clear (``base_clearance``).

Distances are to the measured surface: the centres of the occupied (or unknown) voxels, half a voxel beyond the
field's zero on the voxel faces (``surface_distance``). A reading lies anywhere in its voxel, so the true
surface may be up to half a voxel nearer; the IK keeps the spheres scene_limit.SCENE_MIN_DISTANCE_M (1 cm, half
a 2 cm voxel) off it, and the spheres themselves reach 1-5 cm past the links (executor.arm_spheres).

The floor: the world holds it (readings on it, solid below it); the planning model's floor slab is exact, so
spheres whose lowest point is within FLOOR_BAND_M of the floor are judged by the slab, not by the voxels.

Frames: the world (= the memory's frame, z up, floor z = 0) for the scene; the planning model's world is the
robot base (panda_link0), so sphere centres go through T_world_base. Reads the memory only.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from artisg.memory import SceneGraph
from artisg.memory.collision_world import CollisionWorld, VoxelState
from executor.arm_spheres import ArmSpheres, panda_spheres
from executor.moving_part import box_distance
from executor.obstacles import ObstacleBox

ARM_LINKS = tuple(f"panda_link{i}" for i in range(2, 8))
HAND_BODIES = ("panda_hand",)
FINGER_BODIES = ("panda_leftfinger", "panda_rightfinger")
# An arm at rest (a start pose, the arm stowed for a drive, the stow folding it back) is checked whole, fingers open.
REST_BODIES = ARM_LINKS + HAND_BODIES + FINGER_BODIES
BASE_BODIES = ("panda_link0", "panda_link1")
# The hand is checked against the whole scene in these moves, elsewhere outside the target only (module docstring).
HAND_CHECKED_STAGES = ("approach", "stow")
# Spheres whose lowest point is within this of the floor are the floor slab's to judge [m]: the scan's floor
# readings fill the voxel layer on it (2 cm), and noise puts some a voxel higher.
FLOOR_BAND_M = 0.05
# A timed move is sampled so that no sphere travels further than this between two samples [m]: a 1 cm
# penetration cannot slip between them.
SAMPLE_TRAVEL_M = 0.005
# Lever arm bounding how fast a sphere moves per rad of joint motion [m/rad]: the Panda's outstretched reach
# from joint 1 to the fingertips is about 1.2 m.
MAX_LEVER_M = 1.2
# A path is first sampled every this many configurations (8 ms of a 1 kHz trajectory; an IK path's poses are
# 1 cm of TCP travel apart), then more densely where its spheres moved further than SAMPLE_TRAVEL_M.
COARSE_STRIDE = 8
# The base body (link0's foot and the link0/link1 column, the lift column below a raised base) is a vertical
# stack of discs of this radius about panda_link0's z axis [m] (executor.placement.BASE_RADIUS_M) ...
BASE_BODY_RADIUS_M = 0.15
# ... from the floor band up to this above panda_link0 [m] (link1's collision mesh ends at 0.388 m) ...
BASE_BODY_TOP_M = 0.39
# ... checked every this far up [m] ...
BASE_BODY_STEP_M = 0.05
# ... from spheres whose lowest point is this far up [m]: clear of the floor's voxels by the placement's margin.
BASE_BODY_BOTTOM_M = 0.1
# Bodies whose spheres come this near the scene are measured by their hull points instead [m]: more than the
# spheres' largest over-reach (5 cm), so that a body the spheres call clear by less is never nearer than they say.
NARROW_PHASE_M = 0.05
# Near (configuration, body) pairs whose hull points go into one distance query (_closest's pruned narrow phase):
# a few, so that the pairs after them are dropped once one of them is found nearer than their bound (one pair is
# ~1000 points, ~0.1 ms a query; 4 keeps the call overhead under a third of it).
NARROW_BATCH = 4
# The pruned narrow phase's bound on the scan's field, in voxels: a hull point read up to 2.2 mm (0.11 voxel) nearer
# than its sphere's bound in the trilinear field near box corners and 1-2 voxel posts (a review's constructed
# near-misses); this keeps twice that. Not a proof: the field's samples step by up to a voxel across a surface.
FIELD_BOUND_MARGIN = 0.25
# The nearest object named in a hit is looked for within this of the point [m]; beyond, the hit is on a surface
# no object node holds (a counter, a wall).
NEAREST_OBJECT_M = 0.10


@dataclass(frozen=True)
class SceneHit:
    """The closest approach of the arm to the scene over a set of configurations.

    Attributes:
        clearance_m: sphere surface to the scene's surface [m] (negative: that far into it).
        body: the arm body whose sphere it was.
        point_world: where: the sphere's point nearest the scene [m], world frame, (3,).
        index: which configuration of those checked.
    """

    clearance_m: float
    body: str
    point_world: np.ndarray
    index: int

    def describe(self, graph: SceneGraph | None = None) -> str:
        """'panda_link4 12.0 mm into the scanned scene at (x, y, z) m, 0.40 m above the floor, at <object>'."""
        x, y, z = (float(v) for v in self.point_world)
        depth = (f"{-self.clearance_m * 1e3:.1f} mm into" if self.clearance_m < 0
                 else f"{self.clearance_m * 1e3:.1f} mm from")
        where = f"at ({x:.2f}, {y:.2f}, {z:.2f}) m, {z:.2f} m above the floor"
        world = None if graph is None else getattr(graph, "collision_world", None)
        if world is not None and self.clearance_m < 0 and world.state(self.point_world[None])[0] == VoxelState.UNKNOWN:
            return (f"{self.body} {depth} space the scan never saw (unknown, held as occupied) {where}; scan it to "
                    "plan there")
        return f"{self.body} {depth} the scanned scene {where}, {nearest_object(graph, self.point_world)}"


def nearest_object(graph: SceneGraph | None, point_world: np.ndarray) -> str:
    """'on <label> (<id>)' for the object node whose points come within NEAREST_OBJECT_M of the point, else
    'on no object node (a surface the scan saw that the graph does not hold: a counter, a wall)'."""
    best = (NEAREST_OBJECT_M, None)
    if graph is not None:
        p = np.asarray(point_world, dtype=float)
        for o in graph.objects.values():
            if len(o.points):
                d = float(np.min(np.linalg.norm(o.points - p, axis=1)))
                if d < best[0]:
                    best = (d, o)
    if best[1] is None:
        return "on no object node (a surface the scan saw that the graph does not hold: a counter, a wall)"
    return f"on {best[1].label!r} ({best[1].id})"


def surface_distance(world: CollisionWorld, points_world: np.ndarray) -> np.ndarray:
    """Distance [m] (N,) of points (N, 3) in the world to the measured surface: the field's value plus half a
    voxel (module docstring)."""
    return world.distance(points_world) + 0.5 * world.voxel_size_m


class SceneCollision:
    """Clearance of the arm's spheres to a collision world, for one planning model (not re-entrant: it uses
    the model's MjData).

    Args:
        world: the memory's collision world (world frame).
        model: the planning model's MjModel, in the base frame (executor.ik.PlanningModel.model).
        data: an MjData of it, used for kinematics.
        full_q: arm joints (7,) -> the model's qpos (the fingers as the planning model holds them).
        arm_qpos, finger_qpos: qpos addresses of the seven arm joints and of the two finger joints.
        spheres: the arm's spheres, fitted on a model with the same body ids.
    """

    def __init__(self, world: CollisionWorld, model: mujoco.MjModel, data: mujoco.MjData, full_q, arm_qpos,
                 finger_qpos, spheres: ArmSpheres | None = None):
        self.world = world
        self.model = model
        self.data = data
        self.full_q = full_q
        self.arm_qpos = np.asarray(arm_qpos)
        self.finger_qpos = np.asarray(finger_qpos)
        self.spheres = spheres or panda_spheres()
        self.T_world_base = np.eye(4)
        self._index = {}

    def set_base(self, T_world_base: np.ndarray) -> None:
        """Where the robot base stands in the world (4x4)."""
        self.T_world_base = np.array(T_world_base, dtype=float)

    def index(self, bodies: tuple[str, ...]) -> np.ndarray:
        """Sphere indices of the named bodies (cached)."""
        if bodies not in self._index:
            self._index[bodies] = self.spheres.select(bodies)
        return self._index[bodies]

    def _poses(self, q_arm: np.ndarray, body_ids: np.ndarray, finger_width_m: float | None):
        """Base-frame positions (K, B, 3) and rotations (K, B, 3, 3) of bodies (B,) at configurations (K, 7)."""
        q_arm = np.atleast_2d(np.asarray(q_arm, dtype=float))
        qpos = np.repeat(self.full_q(np.zeros(7))[None], len(q_arm), axis=0)
        qpos[:, self.arm_qpos] = q_arm
        if finger_width_m is not None:
            qpos[:, self.finger_qpos] = 0.5 * float(finger_width_m)
        pos = np.empty((len(q_arm), len(body_ids), 3))
        rot = np.empty((len(q_arm), len(body_ids), 9))
        m, d = self.model, self.data
        for k in range(len(q_arm)):  # kinematics per configuration; the points' transforms all at once after
            d.qpos[:] = qpos[k]
            mujoco.mj_kinematics(m, d)
            pos[k] = d.xpos[body_ids]
            rot[k] = d.xmat[body_ids]
        return pos, rot.reshape(len(q_arm), len(body_ids), 3, 3)

    def centres_world(self, q_arm: np.ndarray, bodies: tuple[str, ...] = ARM_LINKS,
                      finger_width_m: float | None = None) -> np.ndarray:
        """Sphere centres [m] in the world, (K, S, 3), for configurations (K, 7)."""
        return self._centres(q_arm, bodies, finger_width_m)[0]

    def _centres(self, q_arm, bodies, finger_width_m):
        idx = self.index(bodies)
        used, which = np.unique(self.spheres.body_ids[idx], return_inverse=True)
        pos, rot = self._poses(q_arm, used, finger_width_m)
        out = np.einsum("ksij,sj->ksi", rot[:, which], self.spheres.centres_body_m[idx]) + pos[:, which]
        Rw, t = self.T_world_base[:3, :3], self.T_world_base[:3, 3]
        return out @ Rw.T + t, used, which, pos, rot

    def hull_points_world(self, body: str, pos_base: np.ndarray, rot_base: np.ndarray) -> np.ndarray:
        """A body's hull points [m] in the world (P, 3), the body at pos_base (3,), rot_base (3, 3) in the base."""
        p = self.spheres.hull_points_body_m[body] @ rot_base.T + pos_base
        return p @ self.T_world_base[:3, :3].T + self.T_world_base[:3, 3]

    def clearance(self, q_arm: np.ndarray, bodies: tuple[str, ...] = ARM_LINKS,
                  finger_width_m: float | None = None, ignore: ObstacleBox | None = None) -> SceneHit:
        """The closest approach of the named bodies to the scene over configurations (K, 7) (SceneHit).

        Broad phase: the bodies' spheres. Narrow phase, for every (configuration, body) whose spheres come within
        NARROW_PHASE_M of the scene: the body's hull points instead (their smallest distance to the measured
        surface), which the spheres over-reach by centimetres. Points in the floor band are the floor slab's.
        ``ignore``: a box (world) whose inside does not count (the target the hand takes hold of): hull points in
        it, and spheres wholly in it.
        """
        return self._closest(q_arm, bodies, finger_width_m, lambda pts, k: surface_distance(self.world, pts),
                             floor_band=True, gradient=True, field=True, ignore=ignore)

    def part_clearance(self, q_arm: np.ndarray, openings: np.ndarray, part, bodies: tuple[str, ...] = ARM_LINKS
                       ) -> SceneHit:
        """The closest approach of the named bodies over configurations (K, 7) to a moving part
        (executor.moving_part.MovingPart) standing at the openings (K,) [rad or m] (the same two phases)."""
        openings = np.asarray(openings, dtype=float)
        return self._closest(q_arm, bodies, None, lambda pts, k: part.distance(pts, openings[k]), floor_band=False,
                             gradient=False)

    def _closest(self, q_arm, bodies, finger_width_m, distance, *, floor_band: bool, gradient: bool,
                 field: bool = False, prune: bool = True, ignore: ObstacleBox | None = None) -> SceneHit:
        idx = self.index(bodies)
        centres, used, which, pos, rot = self._centres(q_arm, bodies, finger_width_m)  # (K, S, 3)
        K, S = centres.shape[:2]
        r = self.spheres.radii_m[idx]
        k_of = np.repeat(np.arange(K), S)
        d_all = distance(centres.reshape(-1, 3), k_of).reshape(K, S) - r
        names_b = [self.spheres.body_names[idx[which == b][0]] for b in range(len(used))]
        slack = np.array([self.spheres.hull_slack_m.get(n, 0.0) for n in names_b])  # (B,) [m]

        def over_bodies(values, reduce=np.min):  # (K, S) -> (K, B), over each body's spheres
            return np.stack([reduce(values[:, which == b], axis=1) for b in range(len(used))], axis=1)

        d = d_all.copy()
        if floor_band:
            d[centres[..., 2] - r < FLOOR_BAND_M] = np.inf
        if ignore is not None:  # a sphere wholly inside (its hull points too: their slack) cannot reach out
            d[box_distance(centres.reshape(-1, 3), ignore).reshape(K, S) < -(r + slack[which])] = np.inf
        per_body = over_bodies(d)  # (K, B)
        best = (np.inf, "", np.zeros(3), 0)
        near = np.argwhere(per_body < NARROW_PHASE_M)  # (N, 2) (configuration, body)
        if len(near):
            # The narrow phase: the near (configuration, body) pairs' hull points, nearest first by a lower bound
            # of their hull points' distance (their body's nearest sphere surface, the floor band's spheres
            # included, less how far the hull lies outside its spheres, and for the scan's field less
            # FIELD_BOUND_MARGIN voxels: its interpolation is not exactly 1-Lipschitz), NARROW_BATCH pairs per
            # query; a pair whose bound is no nearer than the nearest hull point found is not queried. A pair
            # whose spheres come near the grid's faces (where the field steps to its outside value) is always
            # queried. prune=False: every near pair.
            lower = over_bodies(d_all) - slack
            if field:
                h = self.world.voxel_size_m
                lower -= FIELD_BOUND_MARGIN * h
                reach = r + slack[which] + h  # (S,) how far a sphere's hull points may read the field
                edge = np.any((centres - reach[None, :, None] < self.world.origin_m)
                              | (centres + reach[None, :, None] > self.world.upper_m), axis=2)  # (K, S)
                lower[over_bodies(edge, np.any)] = -np.inf
            near = near[np.argsort(lower[near[:, 0], near[:, 1]], kind="stable")] if prune else near
            step = NARROW_BATCH if prune else len(near)
            for start in range(0, len(near), step):
                batch = near[start:start + step]
                if prune:
                    batch = batch[lower[batch[:, 0], batch[:, 1]] < best[0]]
                    if not len(batch):
                        break  # sorted: no later pair is nearer either
                pts = [self.hull_points_world(names_b[b], pos[k, b], rot[k, b]) for k, b in batch]
                ks = np.concatenate([np.full(len(p), k) for (k, _), p in zip(batch, pts)])
                flat = np.concatenate(pts)
                dist = distance(flat, ks)
                if floor_band:
                    dist[flat[:, 2] < FLOOR_BAND_M] = np.inf
                if ignore is not None:
                    dist[box_distance(flat, ignore) < 0.0] = np.inf
                at = 0
                for (k, b), p in zip(batch, pts):
                    seg = dist[at:at + len(p)]
                    j = int(np.argmin(seg))
                    per_body[k, b] = seg[j]
                    if seg[j] < best[0]:
                        best = (float(seg[j]), names_b[b], p[j], int(k))
                    at += len(p)
        k, b = np.unravel_index(int(np.argmin(per_body)), per_body.shape)
        if best[0] <= per_body[k, b]:
            return SceneHit(*best)
        s = int(np.flatnonzero(which == b)[np.argmin(d[k, which == b])])
        c = centres[k, s]
        toward = -self.world.gradient(c[None])[0] if gradient else np.zeros(3)
        n = float(np.linalg.norm(toward))
        point = c + (toward / n if n > 1e-9 else np.zeros(3)) * r[s]
        return SceneHit(float(d[k, s]), self.spheres.body_names[idx[s]], point, int(k))

    def sample_step(self, q: np.ndarray) -> int:
        """A stride over a joint path (N, 7) [rad] that no sphere can move SAMPLE_TRAVEL_M within (joint steps
        summed, times MAX_LEVER_M): a bound, for paths whose samples are needed at a fixed stride."""
        if len(q) < 2:
            return 1
        per_step = float(np.max(np.sum(np.abs(np.diff(q, axis=0)), axis=1))) * MAX_LEVER_M
        return max(1, int(SAMPLE_TRAVEL_M / max(per_step, 1e-12)))

    def path_samples(self, q: np.ndarray, bodies: tuple[str, ...] = ARM_LINKS) -> np.ndarray:
        """Indices into a joint path (N, 7) such that no sphere of the bodies moves more than SAMPLE_TRAVEL_M
        between consecutive ones (both ends included): every COARSE_STRIDE-th configuration, and between two whose
        spheres moved further, evenly spaced ones in proportion (the path's own samples: at 1 kHz a sphere moves
        ~1 mm between them)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        pick = np.union1d(np.arange(0, len(q), COARSE_STRIDE), [len(q) - 1])
        if len(pick) < 2:
            return pick
        c = self.centres_world(q[pick], bodies)  # (K, S, 3)
        moved = np.linalg.norm(np.diff(c, axis=0), axis=2).max(axis=1)  # (K - 1,) [m]
        extra = [np.linspace(a, b, int(np.ceil(m / SAMPLE_TRAVEL_M)) + 1).round().astype(int)[1:-1]
                 for a, b, m in zip(pick[:-1], pick[1:], moved) if m > SAMPLE_TRAVEL_M]
        return np.union1d(pick, np.concatenate(extra)) if extra else pick

    def path_clearance(self, q: np.ndarray, bodies: tuple[str, ...] = ARM_LINKS,
                       finger_width_m: float | None = None, ignore: ObstacleBox | None = None) -> SceneHit:
        """The closest approach along a joint path (N, 7), sampled at ``path_samples`` (``ignore`` as
        ``clearance``); ``SceneHit.index`` is the sample's index in ``q``."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        pick = self.path_samples(q, bodies)
        hit = self.clearance(q[pick], bodies, finger_width_m, ignore)
        return SceneHit(hit.clearance_m, hit.body, hit.point_world, int(pick[hit.index]))

    def base_clearance(self, xy_world: np.ndarray, height_m: float) -> np.ndarray:
        """Clearance [m] (C,) of the base body at base positions (C, 2) in the world, panda_link0 ``height_m``
        above the floor: the smallest of the scene's distance to the body's axis minus BASE_BODY_RADIUS_M, from
        BASE_BODY_BOTTOM_M + the radius up to height_m + BASE_BODY_TOP_M (a raised base's lift column included)."""
        xy = np.atleast_2d(np.asarray(xy_world, dtype=float))
        z = np.arange(BASE_BODY_BOTTOM_M + BASE_BODY_RADIUS_M, height_m + BASE_BODY_TOP_M + 1e-9, BASE_BODY_STEP_M)
        z = np.union1d(z, [max(height_m + BASE_BODY_TOP_M, z[0] if len(z) else 0.0)])
        pts = np.concatenate([np.repeat(xy, len(z), axis=0), np.tile(z, len(xy))[:, None]], axis=1)
        # Spheres of radius R on the axis every BASE_BODY_STEP_M cover the column; the lowest reaches down to
        # BASE_BODY_BOTTOM_M on the axis only (link0's foot is 0.1 m tall, a counter's toe kick about as tall).
        d = surface_distance(self.world, pts).reshape(len(xy), len(z))
        return d.min(axis=1) - BASE_BODY_RADIUS_M


def bodies_for(stage: str) -> tuple[str, ...]:
    """The bodies checked against the scene in a move (module docstring)."""
    return ARM_LINKS + HAND_BODIES if stage in HAND_CHECKED_STAGES else ARM_LINKS
