"""SimScene: a built scene (its MjSpec, compiled model and ground truth) and the placement of each object.

World frame: z up, floor at z = 0, the room interior spans ``room_bounds``;
metres. Quaternions at this border are MuJoCo's [w, x, y, z] only inside the spec;
poses here are 4x4 matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from artisg.errors import SceneError
from artisg.sim.ground_truth import SceneTruth
from artisg.sim.records import ObjectRecord, closed_data, measure_truth


@dataclass(frozen=True)
class Placement:
    """Where a catalogue object stands.

    Attributes:
        object_id: e.g. "microwave_0".
        kind: catalogue kind.
        T_world_obj: 4x4 pose of the object frame (origin at the bottom centre of its
            closed box, +x the front normal, +z up) in the world.
        size: (depth, width, height) of the closed box without handles [m].
        support: what it stands on: "floor", "counter", "table" or "wall" (hung).
    """

    object_id: str
    kind: str
    T_world_obj: np.ndarray
    size: np.ndarray
    support: str

    @property
    def front_normal_world(self) -> np.ndarray:
        """Unit outward normal of the object's front, shape (3,)."""
        return self.T_world_obj[:3, 0].copy()

    @property
    def front_center_world(self) -> np.ndarray:
        """Centre of the closed front face [m], shape (3,)."""
        return self.T_world_obj[:3, :3] @ np.array([self.size[0] / 2, 0.0, self.size[2] / 2]) + self.T_world_obj[:3, 3]


class SimScene:
    """A scene ready to simulate or to extend: attach a robot to `spec`, then call `compile()`.

    Attributes:
        name: family name ("kitchen", ...) or the MJCF path of a user scene.
        seed: seed it was generated with (0 for user scenes).
        spec: the MjSpec; the ground truth stays valid when bodies are attached to it.
        truth: ground truth, measured at the closed state when the scene was built.
        placements: catalogue objects' placements (empty for user scenes).
        room_bounds: (2, 2) [[x_min, y_min], [x_max, y_max]] of the free floor inside the walls [m],
            or None for user scenes.
        anchor_pose_world: 4x4 pose of the wall anchor plate (geom "room/anchor"): origin at the
            centre of its visible face, x right and y up as seen facing it, z out of the wall; or None.
    """

    def __init__(self, name: str, seed: int, spec: mujoco.MjSpec, records: tuple[ObjectRecord, ...],
                 placements: tuple[Placement, ...] = (), room_bounds: np.ndarray | None = None,
                 anchor_pose_world: np.ndarray | None = None):
        self.name = name
        self.seed = seed
        self.spec = spec
        self.records = tuple(records)
        self.placements = tuple(placements)
        self.room_bounds = room_bounds
        self.anchor_pose_world = anchor_pose_world
        self._model: mujoco.MjModel | None = None
        try:
            model = self.compile()
        except ValueError as exc:
            raise SceneError(f"scene {name!r} does not compile: {exc}") from exc
        self.truth: SceneTruth = measure_truth(model, self.records, name, seed)

    def compile(self) -> mujoco.MjModel:
        """Compile the spec as it is now (e.g. with a robot attached) and keep the model as `model`."""
        self._model = self.spec.compile()
        return self._model

    @property
    def model(self) -> mujoco.MjModel:
        """The last compiled model."""
        if self._model is None:
            return self.compile()
        return self._model

    def make_data(self) -> mujoco.MjData:
        """Fresh MjData of `model` with every object closed, after mj_forward."""
        return closed_data(self.model, self.records)

    def placement(self, object_id: str) -> Placement:
        for p in self.placements:
            if p.object_id == object_id:
                return p
        raise SceneError(f"no placed object {object_id!r} in scene {self.name!r}; placed: "
                         f"{', '.join(p.object_id for p in self.placements) or 'none'}")

    def __repr__(self) -> str:
        return f"SimScene({self.name!r}, seed={self.seed}, objects={[o.id for o in self.truth.objects]})"
