"""The planner's errors: what can go wrong between a target phrase and a validated joint trajectory.

All derive from artisg.errors.ArtisgError (via PlanningError), so the CLI reports them in one line.
Each carries the figures that made it fail, for a caller to put into a result or a log.
"""

from __future__ import annotations

from artisg.errors import ArtisgError


class PlanningError(ArtisgError):
    """Root of the executor's planning errors: no plan was made, so the robot does not move."""


class TargetNotFound(PlanningError):
    """No element of the graph matches the target well enough, or none can be opened by the method.

    Attributes:
        target: the query text.
        best_score: the best candidate's match score (cosine), or None if there was no candidate.
        threshold: the score a match needs.
    """

    def __init__(self, message: str, *, target: str, best_score: float | None = None, threshold: float | None = None):
        self.target = target
        self.best_score = best_score
        self.threshold = threshold
        super().__init__(message)


class AmbiguousTarget(PlanningError):
    """Two or more usable elements match the target within the ambiguity margin.

    Attributes:
        target: the query text.
        candidates: (element id, query score) of the competing elements, best first.
        margin: the score margin within which candidates compete.
    """

    def __init__(self, target: str, candidates: list[tuple[str, float]], margin: float):
        self.target = target
        self.candidates = list(candidates)
        self.margin = margin
        listed = ", ".join(f"{i} ({s:.3f})" for i, s in self.candidates)
        super().__init__(
            f"target {target!r} is ambiguous: {listed} score within {margin:.3f} of each other; "
            "name it more precisely (e.g. 'the left ...', 'the upper ...') or pick an element id"
        )


class Unreachable(PlanningError):
    """No candidate base placement reaches the whole tip path.

    Attributes:
        best_pos_err_m: the smallest worst-pose position error any candidate achieved [m] (a candidate's
            coarse IK stops at the first pose it misses: that pose's error).
        best_rot_err_rad: its worst-pose orientation error [rad].
        n_candidates: how many base poses were tried with IK.
    """

    def __init__(self, message: str, *, best_pos_err_m: float, best_rot_err_rad: float, n_candidates: int):
        self.best_pos_err_m = best_pos_err_m
        self.best_rot_err_rad = best_rot_err_rad
        self.n_candidates = n_candidates
        super().__init__(message)


class IKFailed(PlanningError):
    """Differential IK did not track a pose of the path within tolerance.

    Attributes:
        stage: the path segment ("pregrasp", "pull", "retreat").
        index: index of the worst pose within the segment.
        pos_err_m: its position error [m].
        rot_err_rad: its orientation error [rad].
    """

    def __init__(self, stage: str, index: int, pos_err_m: float, rot_err_rad: float, pos_tol_m: float, rot_tol_rad: float):
        self.stage = stage
        self.index = index
        self.pos_err_m = pos_err_m
        self.rot_err_rad = rot_err_rad
        super().__init__(
            f"IK failed on the {stage} path at pose {index}: error {pos_err_m * 1e3:.1f} mm / "
            f"{rot_err_rad * 180 / 3.141592653589793:.2f} deg, tolerance {pos_tol_m * 1e3:.1f} mm / "
            f"{rot_tol_rad * 180 / 3.141592653589793:.2f} deg"
        )


class CollisionError(PlanningError):
    """A move brings an arm link closer to an obstacle box, or to another part of the arm, than allowed.

    Attributes:
        stage: the move ("approach", "pregrasp", "pull", "retreat").
        distance_m: the smallest signed distance found [m] (negative = penetration).
        pair: (arm geom name, obstacle name), or the two arm geoms' names for the arm against itself.
        self_collision: the arm comes too close to itself (a finger against the forearm), not to an obstacle.
    """

    def __init__(self, stage: str, distance_m: float, pair: tuple[str, str], *, self_collision: bool = False):
        self.stage = stage
        self.distance_m = distance_m
        self.pair = pair
        self.self_collision = self_collision
        what = "arm geom" if self_collision else "obstacle"
        super().__init__(
            f"the {stage} move collides: {pair[0]} comes {distance_m * 1e3:.1f} mm from {what} {pair[1]}"
        )


class SceneCollisionError(CollisionError):
    """A move brings an arm body into (or closer than allowed to) the scanned scene: the memory's collision world.

    Attributes (beyond CollisionError's): where: the body, how deep, the place in the world and the object
    node there, if any (executor.scene_collision.SceneHit.describe). point_world: that place (x, y, z) [m] in the
    world frame (SceneHit.point_world), or None where the raiser did not give it.
    """

    def __init__(self, stage: str, distance_m: float, body: str, where: str, *, point_world=None):
        self.where = where
        self.point_world = None if point_world is None else tuple(float(v) for v in point_world)
        PlanningError.__init__(self, f"{stage}: {where}")
        self.stage = stage
        self.distance_m = distance_m
        self.pair = (body, "scene")
        self.self_collision = False


class LimitViolation(PlanningError):
    """A joint trajectory breaks a limit; it must not be executed.

    Attributes:
        quantity: "position", "velocity", "acceleration", "jerk", "torque", "continuity" or "rest".
        joint: joint index 0..6 (panda_joint1..7).
        sample: sample index in the trajectory.
        value: the offending value (SI units of the quantity).
        limit: the limit it broke.
    """

    def __init__(self, quantity: str, joint: int, sample: int, value: float, limit: float, *, stage: str = ""):
        self.quantity = quantity
        self.joint = int(joint)
        self.sample = int(sample)
        self.value = float(value)
        self.limit = float(limit)
        self.stage = stage
        where = f" ({stage})" if stage else ""
        super().__init__(
            f"{quantity} limit broken at sample {self.sample}{where}, panda_joint{self.joint + 1}: "
            f"|{self.value:.6g}| > {self.limit:.6g}"
        )


class ExecutionError(ArtisgError):
    """Root of the execution side's errors (a robot that cannot be reached or driven). Expected outcomes of
    an execution (a reflex, a start mismatch) are not errors: they come back in an ExecutionReport."""


class RobotUnavailable(ExecutionError):
    """The robot backend cannot be used: its client library is not installed or the robot is unreachable."""
