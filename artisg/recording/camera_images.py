"""Head-camera images in a recording: the pinhole of a downsampled stream and its frames as JPEG blobs."""

from __future__ import annotations

import cv2
import numpy as np

from artisg.recording.recorder import Recorder

IMAGE_DOWNSAMPLE = 2
IMAGE_STRIDE = 3  # every 3rd frame's image (10 Hz of a 30 Hz stream): decoding one costs ~half a frame's tracking
JPEG_QUALITY = 80
IMAGE_PLANE_DISTANCE_M = 0.2


def log_pinhole(recorder: Recorder, entity_path: str, intrinsics, downsample: int) -> tuple[int, int, int]:
    """Log the static Pinhole of `intrinsics` (robots.camera.PinholeIntrinsics) shrunk `downsample` times
    per axis (pixel-centre convention) at `entity_path`; (factor, width, height) of the logged images."""
    rr = recorder.rr
    f = max(1, int(downsample))
    K = intrinsics.K
    w, h = intrinsics.width // f, intrinsics.height // f
    Ks = np.array([[K[0, 0] / f, 0, (K[0, 2] + 0.5) / f - 0.5], [0, K[1, 1] / f, (K[1, 2] + 0.5) / f - 0.5], [0, 0, 1]])
    recorder.log(entity_path, rr.Pinhole(image_from_camera=Ks, resolution=[w, h], camera_xyz=rr.ViewCoordinates.RDF,
                                         image_plane_distance=IMAGE_PLANE_DISTANCE_M), static=True)
    return f, w, h


def jpeg_frames(frames, indices, factor: int, width: int, height: int) -> list[bytes]:
    """The colour images of `frames[k]` for k in `indices` (folder frames with ``color_path``), resized to
    width x height when `factor` > 1, as JPEG bytes."""
    blobs = []
    for k in indices:
        color = cv2.imread(str(frames[k].color_path), cv2.IMREAD_COLOR)
        if factor > 1:
            color = cv2.resize(color, (width, height), interpolation=cv2.INTER_AREA)
        blobs.append(cv2.imencode(".jpg", color, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1].tobytes())
    return blobs
