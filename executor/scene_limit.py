"""mink's view of the scanned scene: a kinematic limit that keeps the arm's spheres off the collision world.

For each sphere within SCENE_DETECTION_DISTANCE_M of the scene, the signed distance d(q) = sdf(c(q)) - r is
linearised at the current configuration: d + n . J_c dq >= d_min, with n the field's gradient (unit, away
from the scene) and J_c the sphere centre's translational Jacobian (mj_jac). As mink's QP reads
``G dq <= h``: G = -n . J_c, h = SCENE_LIMIT_GAIN (d - d_min), and 0 once within d_min (come no closer),
the convention of mink's CollisionAvoidanceLimit. Frames: the planning model's world is the robot base; the
field is in the world; n is turned into the base frame.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from executor.scene_collision import ARM_LINKS, FLOOR_BAND_M, SceneCollision

SCENE_MIN_DISTANCE_M = 0.01  # spheres keep at least this from the scene (as the links from the boxes) [m]
SCENE_DETECTION_DISTANCE_M = 0.05  # spheres closer than this enter the QP [m]
# Share of the remaining gap a step may close (mink's collision limit's default gain).
SCENE_LIMIT_GAIN = 0.85


class SceneCollisionLimit(mink.Limit):
    """Keep the spheres of ``bodies`` SCENE_MIN_DISTANCE_M off the scene of ``scene`` (its base pose set)."""

    def __init__(self, scene: SceneCollision, bodies: tuple[str, ...] = ARM_LINKS):
        self.scene = scene
        self.index = scene.index(bodies)
        self._jac = np.zeros((3, scene.model.nv))

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.Constraint:
        del dt  # displacement units: the gap itself bounds the step
        sc, idx = self.scene, self.index
        data = configuration.data
        sp = sc.spheres
        centres_base = sp.centres_in(data, idx)
        R, t = sc.T_world_base[:3, :3], sc.T_world_base[:3, 3]
        centres = centres_base @ R.T + t
        r = sp.radii_m[idx]
        clear = sc.world.distance(centres) - r
        near = np.flatnonzero((clear < SCENE_DETECTION_DISTANCE_M) & (centres[:, 2] - r >= FLOOR_BAND_M))
        if not len(near):
            return mink.Constraint()
        grad = sc.world.gradient(centres[near]) @ R  # world -> base frame
        norm = np.linalg.norm(grad, axis=1)
        G = np.zeros((len(near), configuration.model.nv))
        h = np.zeros(len(near))
        for row, (k, n, g) in enumerate(zip(near, norm, grad)):
            if n < 1e-9:
                h[row] = np.inf
                continue
            mujoco.mj_jac(configuration.model, data, self._jac, None, centres_base[k], int(sp.body_ids[idx[k]]))
            G[row] = -(g / n) @ self._jac
            gap = clear[k] - SCENE_MIN_DISTANCE_M
            h[row] = SCENE_LIMIT_GAIN * gap if gap > 0 else 0.0
        keep = np.isfinite(h)
        return mink.Constraint(G=G[keep], h=h[keep]) if keep.any() else mink.Constraint()
