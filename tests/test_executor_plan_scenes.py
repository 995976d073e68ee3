"""Synthetic kitchens for the executor's planning tests and benchmark: box-shaped objects, articulated
elements and analytically generated UMI tip demonstrations (world frame, z up, floor at z = 0).

The fronts face -x (the room is at x < 0). Each hinged door's handle is a vertical bar; the
demonstration starts at the grasp (tip z into the front, tip y up) and turns with the door.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.features import HashingEncoder, embed_graph
from artisg.memory import Articulation, ElementNode, ObjectNode, SceneGraph, Trajectory

POINT_SPACING_M = 0.03
DEMO_NOISE_M = 0.001
DEMO_POSES = 150
LOW_QUALITY_FRACTION = 0.05
LOW_QUALITY_ERROR_M = 0.03


def box_points(lo, hi, rng: np.random.Generator, spacing: float = POINT_SPACING_M) -> np.ndarray:
    """Points on the six faces of an axis-aligned box [m], with 2 mm noise."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pts = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        u = np.arange(lo[others[0]], hi[others[0]] + 1e-9, spacing)
        v = np.arange(lo[others[1]], hi[others[1]] + 1e-9, spacing)
        U, V = np.meshgrid(u, v)
        for side in (lo[axis], hi[axis]):
            p = np.zeros((U.size, 3))
            p[:, others[0]], p[:, others[1]], p[:, axis] = U.ravel(), V.ravel(), side
            pts.append(p)
    p = np.concatenate(pts)
    return p + rng.normal(0.0, 0.002, p.shape)


def bar_points(centre, direction, length: float, rng: np.random.Generator) -> np.ndarray:
    """Points along a handle bar of ``length`` [m] through ``centre`` along ``direction``."""
    t = np.linspace(-length / 2, length / 2, 25)
    p = np.asarray(centre, float) + t[:, None] * np.asarray(direction, float)
    return np.concatenate([p + rng.normal(0.0, 0.003, p.shape) for _ in range(3)])


def tip_rotation(approach, up) -> np.ndarray:
    """Tip axes: z = approach, y = up (orthogonalised), x = y x z."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    y = np.asarray(up, float) - (np.asarray(up, float) @ z) * z
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def demonstration(grasp_point, R_tip, art: Articulation, opening: float, rng: np.random.Generator,
                  n: int = DEMO_POSES, duration_s: float = 3.0) -> Trajectory:
    """A tip trajectory: a short hold at the grasp, then the articulation opened by ``opening`` [rad or m],
    with tracking noise and a few low-quality outliers."""
    hold = n // 10
    u = np.r_[np.zeros(hold), 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n - hold))]  # smooth start and stop
    poses = np.empty((n, 7))
    g = np.asarray(grasp_point, float)
    for k, a in enumerate(u * opening):
        if art.type == "revolute":
            R = Rotation.from_rotvec(art.axis_direction * a).as_matrix()
            p, Rt = art.axis_point + R @ (g - art.axis_point), R @ R_tip
        else:
            p, Rt = g + a * art.axis_direction, R_tip
        poses[k, :3] = p
        poses[k, 3:] = Rotation.from_matrix(Rt).as_quat()
    poses[:, :3] += rng.normal(0.0, DEMO_NOISE_M, (n, 3))
    quality = rng.uniform(0.8, 1.0, n)
    bad = rng.choice(np.arange(hold + 1, n - 1), size=max(1, int(LOW_QUALITY_FRACTION * n)), replace=False)
    quality[bad] = 0.1
    poses[bad, :3] += rng.normal(0.0, LOW_QUALITY_ERROR_M, (len(bad), 3))
    return Trajectory(np.linspace(0.0, duration_s, n), poses, quality)


def add_hinged(g: SceneGraph, obj_id: str, label: str, lo, hi, *, handle_yz, hinge_y: float, axis_sign: float,
               opening: float, rng: np.random.Generator, demonstrated: bool = True, front_x: float | None = None):
    """An object box with a door on its -x front: a vertical bar handle at (front - 3 cm, y, z), hinged at hinge_y."""
    g.add_object(ObjectNode(obj_id, label, points=box_points(lo, hi, rng)))
    fx = lo[0] if front_x is None else front_x
    handle = np.array([fx - 0.03, handle_yz[0], handle_yz[1]])
    art = Articulation("revolute", [fx, hinge_y, 0.5 * (lo[2] + hi[2])], [0, 0, axis_sign], range=opening)
    R = tip_rotation([1, 0, 0], [0, 0, 1])
    traj = demonstration(handle, R, art, opening, rng) if demonstrated else None
    g.add_element(ElementNode(f"{obj_id}/handle_0", "handle", obj_id, points=bar_points(handle, [0, 0, 1], 0.15, rng),
                              articulation=art, trajectory=traj, n_demonstrations=int(demonstrated)))


def add_drawer(g: SceneGraph, obj_id: str, lo, hi, *, handle_yz, opening: float, rng: np.random.Generator,
               demonstrated: bool = True):
    """A chest with a drawer pulled along -x by a horizontal bar handle."""
    g.add_object(ObjectNode(obj_id, "drawer", points=box_points(lo, hi, rng)))
    handle = np.array([lo[0] - 0.03, handle_yz[0], handle_yz[1]])
    art = Articulation("prismatic", handle, [-1, 0, 0], range=opening)
    R = tip_rotation([1, 0, 0], [0, 1, 0])  # fingers close vertically across the horizontal bar
    traj = demonstration(handle, R, art, opening, rng) if demonstrated else None
    g.add_element(ElementNode(f"{obj_id}/handle_0", "handle", obj_id, points=bar_points(handle, [0, 1, 0], 0.2, rng),
                              articulation=art, trajectory=traj, n_demonstrations=int(demonstrated)))


def kitchen(seed: int = 0, *, demonstrated: bool = True) -> SceneGraph:
    """Fridge, two cabinets side by side, a chest of drawers, a table with a microwave; embedded with the hashing encoder.

    Viewed from the room (looking +x), the viewer's right is -y: cabinet_1 (y in [-0.6, 0]) is left of cabinet_0.
    """
    rng = np.random.default_rng(seed)
    g = SceneGraph(meta={"scene": "synthetic-kitchen", "seed": seed})
    add_hinged(g, "refrigerator_0", "refrigerator", [0, -2.4, 0], [0.65, -1.7, 1.8], handle_yz=(-1.76, 0.9),
               hinge_y=-2.4, axis_sign=1.0, opening=1.0, rng=rng, demonstrated=demonstrated)
    add_hinged(g, "cabinet_0", "cabinet", [0, -1.3, 0], [0.5, -0.7, 0.9], handle_yz=(-0.76, 0.7),
               hinge_y=-1.3, axis_sign=1.0, opening=1.2, rng=rng, demonstrated=demonstrated)
    add_hinged(g, "cabinet_1", "cabinet", [0, -0.6, 0], [0.5, 0.0, 0.9], handle_yz=(-0.06, 0.7),
               hinge_y=-0.6, axis_sign=1.0, opening=1.2, rng=rng, demonstrated=demonstrated)
    add_drawer(g, "drawer_0", [0, 0.3, 0], [0.45, 0.9, 0.8], handle_yz=(0.6, 0.65), opening=0.3, rng=rng,
               demonstrated=demonstrated)
    g.add_object(ObjectNode("table_0", "table", points=box_points([0, 1.2, 0], [0.6, 1.9, 0.7], rng)))
    add_hinged(g, "microwave_0", "microwave", [0.05, 1.3, 0.7], [0.45, 1.8, 1.0], handle_yz=(1.36, 0.85),
               hinge_y=1.8, axis_sign=-1.0, opening=1.3, rng=rng, demonstrated=demonstrated)
    embed_graph(g, HashingEncoder())
    return g


def lone_cabinet(seed: int = 0, *, handle_z: float = 0.7) -> SceneGraph:
    """One 0.6 m cabinet on the floor with a demonstrated door; ``handle_z`` moves the handle (3 m: unreachable)."""
    rng = np.random.default_rng(seed)
    g = SceneGraph(meta={"scene": "synthetic-cabinet", "seed": seed})
    add_hinged(g, "cabinet_0", "cabinet", [0, -0.3, 0], [0.5, 0.3, max(0.9, handle_z + 0.2)],
               handle_yz=(0.24, handle_z), hinge_y=-0.3, axis_sign=1.0, opening=1.2, rng=rng)
    embed_graph(g, HashingEncoder())
    return g


def world_from_boxes(boxes, lo=(-2.0, -1.5, -0.1), hi=(1.0, 1.5, 2.0), voxel: float = 0.02):
    """A collision world (artisg.memory.collision_world) of a room seen everywhere: FREE but for the axis-aligned
    boxes (lo, hi) [m] given, which are OCCUPIED, and the floor (solid below z = 0, the scan's floor readings
    in the first voxel layer)."""
    from artisg.memory.collision_world import CollisionWorld, VoxelState

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    shape = tuple(int(n) for n in np.ceil((hi - lo) / voxel))
    X, Y, Z = np.meshgrid(*[lo[a] + voxel * (np.arange(shape[a]) + 0.5) for a in range(3)], indexing="ij")
    states = np.full(shape, VoxelState.FREE, np.uint8)
    for b_lo, b_hi in boxes:
        states[(X >= b_lo[0]) & (X <= b_hi[0]) & (Y >= b_lo[1]) & (Y <= b_hi[1]) & (Z >= b_lo[2])
               & (Z <= b_hi[2])] = VoxelState.OCCUPIED
    states[Z < voxel] = VoxelState.OCCUPIED
    return CollisionWorld.from_states(lo, voxel, states)


def lone_drawer(seed: int = 0, *, handle_z: float = 0.65) -> SceneGraph:
    """A 0.6 m chest (x 0..0.45, y -0.3..0.3, up to handle_z + 0.15) with a demonstrated drawer pulled 0.3 m."""
    rng = np.random.default_rng(seed)
    g = SceneGraph(meta={"scene": "synthetic-drawer", "seed": seed})
    add_drawer(g, "drawer_0", [0, -0.3, 0], [0.45, 0.3, handle_z + 0.15], handle_yz=(0.0, handle_z), opening=0.3,
               rng=rng)
    embed_graph(g, HashingEncoder())
    return g
