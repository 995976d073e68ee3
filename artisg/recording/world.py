"""Collision-world recording: the memory's occupancy grid, and the planned arm's clearance to it.

Entities (static), for the graph root "graph" (record_graph's `root` replaces it):
    world/graph/collision/occupied      Points3D at the centres of occupied voxels (at most MAX_OCCUPIED_POINTS:
                                        one voxel per block of b x b x b, see `thinned_voxels`), the occupied
                                        colour shaded by height, radius b x voxel / 2
    world/graph/collision/unknown       Points3D at unknown voxels that touch free space (the frontier of what
                                        the scan saw: where the planner meets unknown space, which it treats as
                                        occupied), at most MAX_UNKNOWN_POINTS, thinned alike
    graph/collision                     TextDocument: the grid, its states' shares, what was logged
A second graph of the same recording that holds the very same world (``memory``: before and after refinement)
logs only its TextDocument, naming where the world was logged.

For a plan (`record_clearance`, ``open``), static:
    world/plan/clearance/<move>         Points3D: the checked arm spheres (executor.scene_collision.bodies_for) at
                                        the move's closest approach to the world, radius the sphere's, coloured by
                                        each sphere's clearance (red at or below CLEARANCE_COLOR_RANGE_M[0], yellow,
                                        green at CLEARANCE_COLOR_RANGE_M[1] and beyond; grey: in the floor band,
                                        which the floor slab judges); a second stance's as stance2/<move>
    world/plan/clearance/<move>/closest Points3D at the closest sphere's point nearest the scene, labelled
    plan/clearance                      TextDocument: per move the clearance, the body and the sample
"""

from __future__ import annotations

import numpy as np

from artisg.recording.palette import FLOOR_BAND_COLOR, OCCUPIED_COLOR, UNKNOWN_COLOR
from artisg.recording.recorder import Recorder

# Points a recording holds at most per kind of voxel: a kitchen grid has ~5 M voxels, ~320 k occupied.
MAX_OCCUPIED_POINTS = 60_000
MAX_UNKNOWN_POINTS = 20_000
# Occupied voxels get OCCUPIED_COLOR times this factor, from the lowest to the highest in the grid.
HEIGHT_SHADE = (0.45, 1.0)
# Clearance [m] coloured red (at or below the first) to green (at or beyond the second).
CLEARANCE_COLOR_RANGE_M = (0.0, 0.10)
CLOSEST_POINT_RADIUS_M = 0.012


def thinned_voxels(mask: np.ndarray, cap: int) -> tuple[np.ndarray, int, int]:
    """The voxels of `mask` (nx, ny, nz) bool to draw, at most `cap`: with the smallest block edge b >= 1 (in
    voxels) for which that holds, the first voxel (in C order) of each b x b x b block holding any, so every
    part of the mask keeps one drawn voxel per block and each drawn point is a voxel's own centre.

    Returns:
        ijk: voxel indices (N, 3) int64, in C order; N <= cap.
        block: b.
        total: how many voxels the mask holds.
    """
    if cap < 1:
        raise ValueError(f"thinned_voxels: cap must be >= 1, got {cap}")
    shape = np.array(mask.shape)
    flat = np.flatnonzero(mask)
    ijk = np.stack(np.unravel_index(flat, mask.shape), axis=1)
    block = 1
    keep = np.arange(len(flat))
    while len(keep) > cap:
        block += 1
        coarse = -(-shape // block)
        key = np.ravel_multi_index((ijk // block).T, tuple(coarse))
        _, keep = np.unique(key, return_index=True)  # the first voxel of each block (flat is in C order)
        keep.sort()
    return ijk[keep], block, len(flat)


def frontier(state_grid: np.ndarray) -> np.ndarray:
    """(nx, ny, nz) bool: unknown voxels with a free 6-neighbour."""
    from artisg.memory.collision_world import VoxelState

    free = state_grid == VoxelState.FREE
    near = np.zeros_like(free)
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        near[tuple(lo)] |= free[tuple(hi)]
        near[tuple(hi)] |= free[tuple(lo)]
    return near & (state_grid == VoxelState.UNKNOWN)


def _height_colors(world, ijk: np.ndarray) -> np.ndarray:
    lo, hi = HEIGHT_SHADE
    nz = max(world.shape[2] - 1, 1)
    shade = lo + (hi - lo) * (ijk[:, 2] / nz)
    return np.clip(np.asarray(OCCUPIED_COLOR, float)[None] * shade[:, None], 0, 255).astype(np.uint8)


def record_collision_world(recorder: Recorder, world, *, root: str = "graph", unknown: bool = True) -> None:
    """Record a CollisionWorld (artisg.memory.collision_world) under world/<root>/collision (module docstring).

    Args:
        recorder: where to log; returns at once when disabled.
        world: the memory's collision world. Its distance field is not needed (nor computed).
        root: the graph's entity name.
        unknown: also draw the unknown frontier.
    """
    if not recorder.enabled:
        return
    from artisg.memory.collision_world import VoxelState

    rr = recorder.rr
    path = f"world/{root}/collision"
    fractions = world.fractions()
    nx, ny, nz = world.shape
    lines = [f"# collision world of {root}", "",
             f"{nx} x {ny} x {nz} voxels of {world.voxel_size_m:.3f} m from origin "
             f"({', '.join(f'{v:.2f}' for v in world.origin_m)}) m; unknown space counts as "
             f"{'occupied' if world.unknown_is_occupied else 'free'}", "",
             "states: " + ", ".join(f"{k} {100 * v:.1f} %" for k, v in fractions.items())]
    before = recorder.logged_before(world, path)
    if before is not None:
        lines += ["", f"the same grid as {before} (logged once)"]
        recorder.log(f"{root}/collision", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)
        return
    ijk, block, total = thinned_voxels(world.state_grid == VoxelState.OCCUPIED, MAX_OCCUPIED_POINTS)
    if len(ijk):
        recorder.log(f"{path}/occupied", rr.Points3D(world.voxel_centres(ijk), colors=_height_colors(world, ijk),
                                                    radii=0.5 * block * world.voxel_size_m), static=True)
    lines += ["", f"occupied: {len(ijk)} of {total} voxels drawn (one per block of {block}^3 voxels)"]
    if unknown:
        ijk, block, total = thinned_voxels(frontier(world.state_grid), MAX_UNKNOWN_POINTS)
        if len(ijk):
            recorder.log(f"{path}/unknown", rr.Points3D(world.voxel_centres(ijk), colors=UNKNOWN_COLOR,
                                                       radii=0.5 * block * world.voxel_size_m), static=True)
        lines += [f"unknown next to free space: {len(ijk)} of {total} voxels drawn (one per block of {block}^3)"]
    recorder.log(f"{root}/collision", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)


def clearance_colors(clearance_m: np.ndarray) -> np.ndarray:
    """RGB uint8 (N, 3) for clearances [m]: red at or below CLEARANCE_COLOR_RANGE_M[0], through yellow, to green
    at or beyond CLEARANCE_COLOR_RANGE_M[1]; NaN (not judged by the voxels) grey."""
    d = np.asarray(clearance_m, dtype=float)
    lo, hi = CLEARANCE_COLOR_RANGE_M
    s = np.clip((np.nan_to_num(d, nan=hi) - lo) / (hi - lo), 0.0, 1.0)
    red = np.where(s < 0.5, 1.0, 2.0 * (1.0 - s))
    green = np.where(s < 0.5, 2.0 * s, 1.0)
    out = np.stack([red, green, np.zeros_like(s)], axis=1) * 235 + 20
    out[np.isnan(d)] = FLOOR_BAND_COLOR
    return out.astype(np.uint8)


def move_closest_spheres(scene, trajectory, move: str):
    """The spheres checked in `move` of `trajectory` (an executor JointTrajectory) at its closest approach to
    scene.world (executor.scene_collision.SceneCollision, base set): (hit, centres (S, 3) [m], radii (S,) [m],
    body names (S,), clearance (S,) [m], NaN for spheres in the floor band), or None where the trajectory has no
    such move."""
    from executor import scene_collision
    from executor.scene_collision import FLOOR_BAND_M, bodies_for

    # the scene's own distance to the measured surface where it defines one (surface_distance), else the field's
    surface = getattr(scene_collision, "surface_distance", None)
    if move not in trajectory.stage_names:
        return None
    rows = np.flatnonzero(np.asarray(trajectory.stage) == trajectory.stage_names.index(move))
    if len(rows) == 0:
        return None
    q = np.asarray(trajectory.q)[rows]
    width = float(np.min(np.asarray(trajectory.gripper_width_m)[rows]))
    bodies = bodies_for(move)
    hit = scene.path_clearance(q, bodies, finger_width_m=width)
    centres = scene.centres_world(q[hit.index][None], bodies, width)[0]
    idx = scene.index(bodies)
    radii = scene.spheres.radii_m[idx]
    clearance = (surface(scene.world, centres) if surface is not None else scene.world.distance(centres)) - radii
    clearance[centres[:, 2] - radii < FLOOR_BAND_M] = np.nan
    names = tuple(scene.spheres.body_names[k] for k in idx)
    return hit, centres, radii, names, clearance


def record_clearance(recorder: Recorder, stances, graph, *, pin_model=None) -> None:
    """Record each planned move's arm spheres at its closest approach to the memory's collision world (module
    docstring); nothing where the graph has no world.

    Args:
        recorder: where to log; returns at once when disabled.
        stances: the plans (executor.planner.OpenPlan), one per stance; moves are those in each plan's
            ``clearance_m`` (the moves the planner checked against the world).
        graph: the memory they were planned in.
        pin_model: a robots.panda.PandaPinocchio for the executor's Planner (else it loads one).
    """
    world = getattr(graph, "collision_world", None)
    if not recorder.enabled or world is None:
        return
    from executor.planner import Planner

    rr = recorder.rr
    scene = Planner(pin_model=pin_model).scene(graph)
    if scene is None:
        return
    lines = ["# clearance of the planned moves to the collision world", "",
             "| move | planned [mm] | body at the closest approach | sample |", "|---|---|---|---|"]
    for k, plan in enumerate(stances):
        scene.set_base(plan.T_world_base)
        prefix = "" if k == 0 else f"stance{k + 1}/"
        planned = dict(getattr(plan, "clearance_m", None) or {})
        for move in planned:
            got = move_closest_spheres(scene, plan.trajectory, move)
            if got is None or not np.isfinite(got[0].clearance_m):
                continue
            hit, centres, radii, names, clearance = got
            path = f"world/plan/clearance/{prefix}{move}"
            labels = [f"{n}: {'floor band' if np.isnan(c) else f'{1e3 * c:.0f} mm'}" for n, c in zip(names, clearance)]
            recorder.log(path, rr.Points3D(centres, radii=radii, colors=clearance_colors(clearance), labels=labels,
                                           show_labels=False), static=True)
            text = f"{prefix}{move}: {hit.body} {1e3 * hit.clearance_m:.0f} mm"
            recorder.log(f"{path}/closest", rr.Points3D([hit.point_world], radii=CLOSEST_POINT_RADIUS_M,
                                                        colors=clearance_colors([hit.clearance_m]), labels=[text],
                                                        show_labels=True), static=True)
            lines.append(f"| {prefix}{move} | {1e3 * planned[move]:.1f} | {hit.body} "
                         f"({1e3 * hit.clearance_m:.1f} mm) | {hit.index} |")
    recorder.log("plan/clearance", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)
