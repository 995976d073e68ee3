"""Offscreen rendering of a SimScene to RGB images, and atomic PNG writing.

Images are (H, W, 3) uint8 RGB. Hidden geom groups (3-5: edge grip strips) are
not drawn. Needs ``MUJOCO_GL`` set before MuJoCo is first imported (``import artisg`` does it).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import mujoco
import numpy as np

from artisg.atomic import atomic_write_bytes
from artisg.errors import InputError, SceneError
from artisg.sim.sim_scene import SimScene

DEFAULT_WIDTH, DEFAULT_HEIGHT = 1280, 960  # [px]
MAX_SIDE = 4096  # largest image side [px]


def camera_names(model: mujoco.MjModel) -> list[str]:
    """Names of the model's cameras."""
    return [model.camera(i).name for i in range(model.ncam)]


def render_scene(scene: SimScene, camera: str = "overview", width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                 data: mujoco.MjData | None = None) -> np.ndarray:
    """Render `scene` from the named camera, at the state in `data` (None: everything closed).

    Returns an (height, width, 3) uint8 RGB image.
    """
    model = scene.model
    names = camera_names(model)
    if camera not in names:
        raise SceneError(f"unknown camera {camera!r} in scene {scene.name!r}; cameras: {', '.join(names)}")
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
        raise InputError(f"render size {width}x{height} px not allowed; each side 1..{MAX_SIDE}")
    # The offscreen buffer is sized from the model when a renderer is made: grow it if needed.
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    if data is None:
        data = scene.make_data()
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        renderer.update_scene(data, camera=camera)
        return renderer.render().copy()


def save_png(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 RGB image to `path` as PNG, atomically (temp file in the same folder, then rename)."""
    path = Path(path)
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise InputError(f"expected an (H, W, 3) uint8 RGB image, got shape {img.shape} dtype {img.dtype}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
    if not ok:
        raise InputError(f"could not encode a PNG for {path}")
    atomic_write_bytes(path, buf.tobytes())
    return path
