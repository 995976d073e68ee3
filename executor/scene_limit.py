"""mink's view of the scanned scene: a kinematic limit that keeps the arm's spheres off the collision world.

For each body whose spheres come within SCENE_DETECTION_DISTANCE_M of the scene, the distance d(q) of its hull point
nearest the measured surface is linearised at the current configuration: d + n . J_p dq >= d_min, with n the
field's gradient (unit, away from the scene) and J_p that point's translational Jacobian (mj_jac). As mink's QP reads
``G dq <= h``: G = -n . J_c, h = SCENE_LIMIT_GAIN (d - d_min), and 0 once within d_min (come no closer),
the convention of mink's CollisionAvoidanceLimit. Frames: the planning model's world is the robot base; the
field is in the world; n is turned into the base frame.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from executor.scene_collision import ARM_LINKS, FLOOR_BAND_M, SceneCollision, surface_distance

SCENE_MIN_DISTANCE_M = 0.01  # spheres keep this off the measured surface: half a 2 cm voxel (scene_collision) [m]
SCENE_DETECTION_DISTANCE_M = 0.05  # spheres closer than this enter the QP [m]
# Share of the remaining gap a step may close (mink's collision limit's default gain).
SCENE_LIMIT_GAIN = 0.85


class SceneCollisionLimit(mink.Limit):
    """Keep the bodies ``bodies`` SCENE_MIN_DISTANCE_M off the scene of ``scene`` (its base pose set).

    Per body whose spheres come within SCENE_DETECTION_DISTANCE_M of the scene, one row: at the body's hull point
    nearest the scene (the narrow phase of executor.scene_collision), as mink's collision limit takes the
    nearest points of two geoms.
    """

    def __init__(self, scene: SceneCollision, bodies: tuple[str, ...] = ARM_LINKS):
        self.scene = scene
        self.index = scene.index(bodies)
        self.bodies = tuple(dict.fromkeys(scene.spheres.body_names[k] for k in self.index))
        names = np.array([scene.spheres.body_names[k] for k in self.index])
        self._mine = {name: names == name for name in self.bodies}  # each body's spheres among self.index
        self._body_id = {name: scene.model.body(name).id for name in self.bodies}
        self._jac = np.zeros((3, scene.model.nv))

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.Constraint:
        del dt  # displacement units: the gap itself bounds the step
        sc, idx = self.scene, self.index
        data, model = configuration.data, configuration.model
        sp = sc.spheres
        R, t = sc.T_world_base[:3, :3], sc.T_world_base[:3, 3]
        centres = sp.centres_in(data, idx) @ R.T + t
        r = sp.radii_m[idx]
        clear = surface_distance(sc.world, centres) - r
        clear[centres[:, 2] - r < FLOOR_BAND_M] = np.inf
        near, pts_base, pts = [], [], []
        for name in self.bodies:
            if not np.any(clear[self._mine[name]] < SCENE_DETECTION_DISTANCE_M):
                continue
            body = self._body_id[name]
            p_base = sp.hull_points_body_m[name] @ data.xmat[body].reshape(3, 3).T + data.xpos[body]
            p_base = p_base[p_base @ R[2] + t[2] >= FLOOR_BAND_M]  # the floor band is the floor slab's
            if len(p_base):
                near.append(body)
                pts_base.append(p_base)
                pts.append(p_base @ R.T + t)
        rows, bounds = [], []
        if not near:
            return mink.Constraint()
        # The near bodies' hull points in one query, then each body's nearest point and the field's gradient there.
        per_body = np.split(surface_distance(sc.world, np.concatenate(pts)), np.cumsum([len(p) for p in pts])[:-1])
        nearest = [int(np.argmin(d)) for d in per_body]
        grads = sc.world.gradient(np.array([p[j] for p, j in zip(pts, nearest)])) @ R  # world -> base frame
        for body, p_base, j, d, g in zip(near, pts_base, nearest, per_body, grads):
            if d[j] >= SCENE_DETECTION_DISTANCE_M:
                continue
            n = float(np.linalg.norm(g))
            if n < 1e-9:
                continue
            mujoco.mj_jac(model, data, self._jac, None, p_base[j], body)
            rows.append(-(g / n) @ self._jac)
            gap = float(d[j]) - SCENE_MIN_DISTANCE_M
            bounds.append(SCENE_LIMIT_GAIN * gap if gap > 0 else 0.0)
        if not rows:
            return mink.Constraint()
        return mink.Constraint(G=np.array(rows), h=np.array(bounds))
