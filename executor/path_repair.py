"""Glitch repair and completion of a demonstrated pull against its own articulation.

A tracked demonstration has short glitches: a few poses off by centimetres where the sphere was half
hidden and the filter followed a poor PnP solution (an oven door's demonstration: 5 cm off the door's
arc over 6 cm of path, where the neighbouring poses were within 1 cm). A hand holding the handle
rigidly that follows such a bump pulls the door sideways: the reflex trips (30 N at 66 % of the
opening). The estimated articulation (from the same demonstration) says where the handle can go.

Each position's deviation from the articulation's model (a circle about the axis at the path's median
radius and height, or the line) is compared with the running median of the deviations over
GLITCH_WINDOW_M of path; where it differs by more than GLITCH_DEV_M the deviation is replaced by that
median. A steady offset (an axis estimated a little off, which the demonstrated path itself does not
share) is kept: only the bumps go. Orientations are left as demonstrated.

A wider bump slips past the running median: a fridge door's demonstration dipped 2.7 cm inside the
door's circle over 30 cm of path (45-60 deg of 83), the hand pulled the handle inwards and the reflex
tripped at 61 % (30.8 N). ``repair_bumps`` compares the deviations instead with what an error of the axis
can explain, to first order: a shift of a revolute axis changes the radius and height as a + b cos(angle)
+ c sin(angle), of a prismatic axis the offset as a + b s along it. That model is fitted robustly (Huber
weights) and a deviation more than BUMP_DEV_M from it, which no rigid motion about or along any nearby
axis makes, is replaced by the fit.

A demonstration's tail can be lost too: the poses under a drop-down oven door, tracked poorly, fall below
the retargeting's quality floor, and the kept path ends at 43 deg of a 60 deg opening (74 %, below the
task's 80 %). The articulation was estimated from the whole track; ``extend_to_range`` carries the last
kept pose on along it (turned about the axis, or slid along it) to the articulation's range. A range the
demonstration itself does not show is suspect, so the carried part is capped (MAX_EXTENSION_FRACTION),
counted from what the demonstration shows: where the tracker completed a lost end on the joint (the
hand under a dishwasher door, 40-65 % of the swing out of the camera's sight), its predicted poses
show the whole opening, and the kept path is carried on to all of it.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter
from scipy.spatial.transform import Rotation

from artisg.memory import Articulation

GLITCH_DEV_M = 0.01  # a deviation this far from its neighbours' median is a glitch [m]
GLITCH_WINDOW_M = 0.15  # path length over which the running median is taken [m]
BUMP_DEV_M = 0.01  # a deviation this far from what an axis error explains is a bump (repair_bumps) [m]
BUMP_MIN_POSES = 8  # fewer poses than this: the axis-error model has too few to be fitted against
BUMP_HUBER_M = 0.003  # Huber threshold of the robust fit [m]: about the tracked path's noise
BUMP_EDGE_M = 0.003  # a bump's replaced stretch ends where it is back within this of the fit [m]
BUMP_FIT_ITERATIONS = 10
# A path short of the articulation's range by more than this is extended (revolute [rad], prismatic [m]) ...
MIN_MISSING_RAD = np.radians(2.0)
MIN_MISSING_M = 0.01
# ... by at most this share of the range beyond what the demonstration shows, its predicted poses included: more
# than that is not a lost tail but a demonstration that does not fit its articulation.
MAX_EXTENSION_FRACTION = 0.4


def model_positions(positions_world: np.ndarray, art: Articulation) -> np.ndarray:
    """Where the articulation puts each position (N, 3) [m]: on the circle about the axis through the
    median radius and height of the positions (revolute), at the same angle; on the axis line (prismatic)."""
    p = np.asarray(positions_world, dtype=float)
    c = np.asarray(art.axis_point, dtype=float)
    a = np.asarray(art.axis_direction, dtype=float)
    a = a / np.linalg.norm(a)
    rel = p - c
    s = rel @ a
    if art.type != "revolute":
        return c + np.outer(s, a) + np.median(rel - np.outer(s, a), axis=0)
    radial = rel - np.outer(s, a)
    r = np.linalg.norm(radial, axis=1)
    u = radial / np.maximum(r, 1e-9)[:, None]
    return c + np.outer(np.full(len(p), np.median(s)), a) + np.median(r) * u


def repair_glitches(T_world_tip: np.ndarray, art: Articulation | None, *, spacing_m: float,
                    dev_m: float = GLITCH_DEV_M, window_m: float = GLITCH_WINDOW_M) -> tuple[np.ndarray, int]:
    """The pull (M, 4, 4) with glitch positions pulled back to their neighbours' deviation from the
    articulation's model; returns (poses, number of poses repaired). ``spacing_m``: the path's pose spacing
    [m]. Without an articulation, or with fewer poses than a window, the poses come back unchanged."""
    T = np.array(T_world_tip, dtype=float)
    n_win = int(round(window_m / spacing_m)) | 1
    if art is None or len(T) < n_win:
        return T, 0
    p = T[:, :3, 3]
    dev = p - model_positions(p, art)
    trend = median_filter(dev, size=(n_win, 1), mode="nearest")
    bad = np.linalg.norm(dev - trend, axis=1) > dev_m
    bad[0] = False  # the grasp is where the hand closed: never moved
    T[bad, :3, 3] = p[bad] - dev[bad] + trend[bad]
    return T, int(bad.sum())


def repair_bumps(T_world_tip: np.ndarray, art: Articulation | None, *,
                 dev_m: float = BUMP_DEV_M) -> tuple[np.ndarray, int]:
    """The pull (M, 4, 4) with positions whose deviation from the articulation's model (model_positions) is
    more than ``dev_m`` from what an axis error explains (module doc) moved onto that explanation; returns
    (poses, number of poses moved). Orientations and the first pose (the grasp) are left alone; without an
    articulation or with fewer than BUMP_MIN_POSES poses the poses come back unchanged."""
    T = np.array(T_world_tip, dtype=float)
    if art is None or len(T) < BUMP_MIN_POSES:
        return T, 0
    p = T[:, :3, 3]
    dev = p - model_positions(p, art)  # (M, 3): radial and axial (revolute), across the line (prismatic)
    if art.type == "revolute":
        theta = opening_along(T, art)
        B = np.column_stack([np.ones(len(T)), np.cos(theta), np.sin(theta)])
    else:
        a = np.asarray(art.axis_direction, dtype=float)
        s = (p - p[0]) @ (a / np.linalg.norm(a))
        B = np.column_stack([np.ones(len(T)), s])
    w = np.ones(len(T))
    for _ in range(BUMP_FIT_ITERATIONS):
        coef, *_ = np.linalg.lstsq(B * w[:, None], dev * w[:, None], rcond=None)
        r = np.linalg.norm(dev - B @ coef, axis=1)
        w = np.sqrt(np.minimum(1.0, BUMP_HUBER_M / np.maximum(r, 1e-12)))  # sqrt: weights on the rows
    fit = B @ coef
    resid = np.linalg.norm(dev - fit, axis=1)
    bad = resid > dev_m
    # A bump is replaced out to where it meets the fit (within BUMP_EDGE_M), not only where it is beyond
    # dev_m: otherwise the path would step by dev_m at the bump's edges.
    for k in np.flatnonzero(bad):
        for step in (-1, 1):
            j = k + step
            while 0 <= j < len(T) and not bad[j] and resid[j] > BUMP_EDGE_M:
                bad[j] = True
                j += step
    bad[0] = False  # the grasp is where the hand closed: never moved
    T[bad, :3, 3] = p[bad] - dev[bad] + fit[bad]
    return T, int(bad.sum())


def opening_along(T_world_tip: np.ndarray, art: Articulation) -> np.ndarray:
    """The opening of each pose (M,) from the first along the articulation: the angle about the axis [rad]
    (positive = opening, unwrapped) or the distance along it [m]."""
    p = np.asarray(T_world_tip, dtype=float)[:, :3, 3]
    c = np.asarray(art.axis_point, dtype=float)
    a = np.asarray(art.axis_direction, dtype=float)
    a = a / np.linalg.norm(a)
    if art.type != "revolute":
        return (p - p[0]) @ a
    rel = p - c
    radial = rel - np.outer(rel @ a, a)
    e1 = radial[0] / max(float(np.linalg.norm(radial[0])), 1e-9)
    e2 = np.cross(a, e1)
    return np.unwrap(np.arctan2(radial @ e2, radial @ e1))


def extend_to_range(T_world_tip: np.ndarray, art: Articulation | None, *, spacing_m: float,
                    max_fraction: float = MAX_EXTENSION_FRACTION, shown: float = 0.0) -> tuple[np.ndarray, float]:
    """The pull (M, 4, 4) carried on past its last pose along the articulation to ``art.range``, in steps of
    about ``spacing_m`` at the grasp point; returns (poses (M', 4, 4), the opening added [rad or m]). Unchanged
    without an articulation, when the path already reaches the range (within MIN_MISSING_RAD or
    MIN_MISSING_M), or when more than ``max_fraction`` of the range is missing beyond ``shown``: the opening
    the whole demonstration reaches, its predicted poses included [rad or m] (opening_along)."""
    T = np.asarray(T_world_tip, dtype=float)
    if art is None or art.range <= 0 or len(T) < 2:
        return T, 0.0
    reached = float(opening_along(T, art).max())
    missing = float(art.range) - reached
    if missing <= (MIN_MISSING_RAD if art.type == "revolute" else MIN_MISSING_M) \
            or float(art.range) - max(reached, float(shown)) > max_fraction * float(art.range):
        return T, 0.0
    a = np.asarray(art.axis_direction, dtype=float)
    a = a / np.linalg.norm(a)
    last = T[-1]
    if art.type == "revolute":
        c = np.asarray(art.axis_point, dtype=float)
        rel = last[:3, 3] - c
        radius = float(np.linalg.norm(rel - (rel @ a) * a))
        n = max(1, int(np.ceil(missing * radius / spacing_m)))
        extra = []
        for d in np.linspace(missing / n, missing, n):
            R = Rotation.from_rotvec(a * d).as_matrix()
            E = np.eye(4)
            E[:3, :3] = R @ last[:3, :3]
            E[:3, 3] = c + R @ (last[:3, 3] - c)
            extra.append(E)
    else:
        n = max(1, int(np.ceil(missing / spacing_m)))
        extra = []
        for d in np.linspace(missing / n, missing, n):
            E = last.copy()
            E[:3, 3] = last[:3, 3] + d * a
            extra.append(E)
    return np.concatenate([T, np.stack(extra)]), missing
