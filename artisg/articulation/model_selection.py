"""Choosing between the prismatic and revolute models: BIC on truncated residuals, the long-radius guard, and
the orientation evidence that overrules it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.articulation.prismatic_fit import PRISMATIC_PARAMETERS
from artisg.articulation.revolute_fit import REVOLUTE_PARAMETERS
from artisg.articulation.rigid_revolute_fit import RIGID_REVOLUTE_PARAMETERS
from artisg.articulation.velocity_axis import MAD_SIGMA

# k of BIC = n ln(RSS / n) + k ln(n), n the fitted poses. Both models also hold one latent
# value per pose (the position along the line, the angle on the circle or of the
# orientation); those cancel in the comparison.
MODEL_PARAMETERS = {"prismatic": PRISMATIC_PARAMETERS, "revolute": REVOLUTE_PARAMETERS}
# With orientations: the line plus a constant orientation (3), and the rigid revolute motion.
MODEL_PARAMETERS_6DOF = {"prismatic": PRISMATIC_PARAMETERS + 3, "revolute": RIGID_REVOLUTE_PARAMETERS}

# Orientation evidence that overrules the long-radius guard (turns_with_travel). Measured
# against the drawers, whose grasped handle cannot turn: the turn that goes with the travel
# (TravelTurn.turn) is at most 2.68 deg on the real marker drawer (drawer.txt, whose
# orientation wanders by +-8 deg, not with the opening: scatter 4.5 deg) and 0.75 deg on
# the 50 simulated drawer and sliding-door pulls of Table III (clean and with faults);
# turn / scatter is at most 4.2 on all of them and the rigid revolute motion explains
# their positions 3.3x (drawer.txt) to 64x worse than the line. The short-arc doors this
# rule is for (drop-down fronts half hidden by a fault) turn 5.8 and 9.5 deg with the
# travel, 17 and 44 scatters, their positions within 1.7x the line's residual.
MIN_TRAVEL_TURN = float(np.radians(4.0))  # [rad]
MIN_TURN_SNR = 8.0  # turn / scatter
MAX_RIGID_LINE_SIGMA_RATIO = 2.5  # rigid revolute position sigma / line sigma
# ... and a radius no hinged front reaches: the simulated ones are 0.13-0.73 m, the real PR2
# doors and dishwasher 0.33-0.68 m. A drawer yawing steadily by a few degrees over its
# travel is kinematically a short arc of several metres (8 deg over 0.3 m: 2.2 m).
MAX_TURN_RADIUS = 1.5  # [m]
# A 6-DoF revolute choice (by the BIC) is refuted when the rigid revolute motion predicts
# the positions this many times worse than the line (position sigma ratio): every revolute
# joint above, simulated or real (door.txt), is within 2.0x; the simulated drawers are 7.4x
# off or more, synthetic drawers whose orientation wanders by +-8 deg or twists 15 deg
# about the pull 25x or more (drawer.txt, 3.3x, is left to the BIC, which takes the line).
# The BIC alone can miss it: it truncates both models' residuals at the tighter threshold.
MAX_REVOLUTE_LINE_SIGMA_RATIO = 5.0
# The Theil-Sen slope of turns_with_travel is taken over at most this many poses (evenly
# spaced): its cost grows with the square of the count.
MAX_SLOPE_POSES = 400


def bic(distances: np.ndarray, truncation: float, n_parameters: int, min_sigma: float) -> float:
    """Bayesian Information Criterion of a fit from its residual norms (n,) [m or rad].

    RSS sums min(d, truncation)^2, so an outlier costs the same bounded amount in both
    models (a robust, MSAC-style RSS over the same n poses). RSS / n is floored at
    min_sigma^2: residuals below the noise floor do not count as a better fit. With
    orientations, each model's BIC adds the term of its rotation residuals (n_parameters 0:
    the model's k is counted once, with the positions).
    """
    n = len(distances)
    rss = float(np.sum(np.minimum(distances, truncation) ** 2))
    return n * float(np.log(max(rss / n, min_sigma**2))) + n_parameters * float(np.log(n))


def is_long_radius(radius: float, chord: float, swept_angle: float, *, max_radius_ratio: float,
                   min_swept_angle: float) -> bool:
    """True when a fitted arc is a noisy straight slide.

    That is: radius [m] > max_radius_ratio x chord [m] (the span of the track along the
    prismatic fit's line), or swept angle [rad] < min_swept_angle. For an arc below half a
    turn chord = 2 r sin(swept / 2), so the two tests agree at
    max_radius_ratio = 1 / (2 sin(min_swept_angle / 2)) (5.7 for 10 deg).
    """
    return (not np.isfinite(radius)) or radius > max_radius_ratio * chord or swept_angle < min_swept_angle


@dataclass(frozen=True)
class TravelTurn:
    """How a 6-DoF track's orientation turns with its travel.

    Attributes:
        turn: the turn about the revolute axis that goes with the travel: |slope| of the
            orientation angle on the travel times the travel's robust extent [rad].
        scatter: robust scale (MAD) of the angles about that linear relation [rad]:
            tracking noise and any wandering of the grasp.
    """

    turn: float
    scatter: float

    @property
    def snr(self) -> float:
        """turn / scatter (inf for a noiseless turn)."""
        return self.turn / self.scatter if self.scatter > 0 else float("inf")


def travel_turn(angles: np.ndarray, travel: np.ndarray, extent: float) -> TravelTurn:
    """TravelTurn of orientation angles (N,) [rad] about the revolute axis against the travel (N,) [m].

    The slope is Theil-Sen (the median of pairwise slopes, from at most MAX_SLOPE_POSES
    evenly spaced poses), so a jump of the track (a SLAM correction) or a stretch of
    interpolated poses does not bend it; ``extent`` is the travel's robust extent [m]. On a
    short arc the travel along the chord is proportional to the angle, so a revolute joint
    turns by its swept angle with little scatter; a drawer's orientation does not follow
    its travel.
    """
    from scipy.stats import theilslopes

    step = max(1, int(np.ceil(len(angles) / MAX_SLOPE_POSES)))
    slope, intercept, _, _ = theilslopes(angles[::step], travel[::step])
    res = angles - intercept - slope * travel
    scatter = MAD_SIGMA * float(np.median(np.abs(res - np.median(res))))
    return TravelTurn(abs(float(slope)) * extent, scatter)


def turns_with_travel(turn: TravelTurn, radius: float, rigid_sigma: float, line_sigma: float) -> bool:
    """True when a 6-DoF track's orientation shows a revolute joint that the long-radius guard would call a slide.

    All of: the orientation turns with the travel by at least MIN_TRAVEL_TURN [rad], at
    least MIN_TURN_SNR times its scatter, the rigid revolute motion (positions predicted
    from the orientations) explains the positions within MAX_RIGID_LINE_SIGMA_RATIO x the
    line's residual scale (rigid_sigma, line_sigma [m]), and its radius [m] is at most
    MAX_TURN_RADIUS. A drawer pulled with a twisting wrist fails: its twist does not follow
    the travel, or (a twist about the pull direction) predicts no travel at all, or (a
    steady yaw) needs a radius of metres.
    """
    return (turn.turn >= MIN_TRAVEL_TURN and turn.snr >= MIN_TURN_SNR
            and rigid_motion_fits(radius, rigid_sigma, line_sigma))


def rigid_motion_fits(radius: float, rigid_sigma: float, line_sigma: float) -> bool:
    """The positions' part of turns_with_travel: the rigid revolute motion explains the positions within
    MAX_RIGID_LINE_SIGMA_RATIO x the line's residual scale (sigmas [m]) with a radius [m] of at most
    MAX_TURN_RADIUS. Cheap: a caller can test it before computing the TravelTurn."""
    return radius <= MAX_TURN_RADIUS and rigid_sigma <= MAX_RIGID_LINE_SIGMA_RATIO * line_sigma


def positions_refute_rigid(rigid_sigma: float, line_sigma: float) -> bool:
    """True when the rigid revolute motion predicts a 6-DoF track's positions worse than
    MAX_REVOLUTE_LINE_SIGMA_RATIO x the line does (position sigmas [m]): its orientation
    turns, but not as a revolute joint would move the tip."""
    return rigid_sigma > MAX_REVOLUTE_LINE_SIGMA_RATIO * line_sigma
