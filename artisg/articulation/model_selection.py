"""Choosing between the prismatic and revolute models: BIC on truncated residuals, and the long-radius guard."""

from __future__ import annotations

import numpy as np

from artisg.articulation.prismatic_fit import PRISMATIC_PARAMETERS
from artisg.articulation.revolute_fit import REVOLUTE_PARAMETERS
from artisg.articulation.rigid_revolute_fit import RIGID_REVOLUTE_PARAMETERS

# k of BIC = n ln(RSS / n) + k ln(n), n the fitted poses. Both models also hold one latent
# value per pose (the position along the line, the angle on the circle or of the
# orientation); those cancel in the comparison.
MODEL_PARAMETERS = {"prismatic": PRISMATIC_PARAMETERS, "revolute": REVOLUTE_PARAMETERS}
# With orientations: the line plus a constant orientation (3), and the rigid revolute motion.
MODEL_PARAMETERS_6DOF = {"prismatic": PRISMATIC_PARAMETERS + 3, "revolute": RIGID_REVOLUTE_PARAMETERS}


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
