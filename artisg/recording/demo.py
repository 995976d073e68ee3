"""Demonstration-folder recording (``artisg demo``): the head camera's images and SLAM poses, the grasp flags.

Only what the folder holds is recorded (docs/demo_format.md): no simulator truth (the person's
phase, the true camera or tip), so the recording shows what perception gets.

Entities (on the `frame` timeline, the stored frame index, unless static):
    demo_slam                   ViewCoordinates z-up, static: the demo's SLAM frame (the scan's world frame
                                for registration "shared"; its own origin for "anchor")
    demo_slam/camera            Transform3D T_slam_cam per frame (the folder's SLAM poses)
    demo_slam/camera/image      Pinhole (OpenCV RDF), static; colour (JPEG, 1/IMAGE_DOWNSAMPLE size) every
                                IMAGE_STRIDE-th frame
    demo_slam/camera_path       LineStrips3D of the camera centres, static
    demo/grasped                Scalars 0/1 per frame (the folder's grasp flags)
    demo/info                   TextDocument: frames, rate, registration, recording conditions, static
"""

from __future__ import annotations

import json

import numpy as np

from artisg.recording.camera_images import IMAGE_DOWNSAMPLE, IMAGE_STRIDE, JPEG_QUALITY, jpeg_frames, log_pinhole
from artisg.recording.recorder import FRAME, Recorder

CAMERA_PATH_RADIUS_M = 0.003
CAMERA_PATH_COLOR = (200, 200, 210)


def record_demo(recorder: Recorder, demo, *, image_stride: int = IMAGE_STRIDE,
                downsample: int = IMAGE_DOWNSAMPLE) -> None:
    """Record the demonstration folder `demo` (artisg.demo.Demonstration): entities in the module docstring.

    Args:
        recorder: where to log; returns at once when disabled.
        demo: the loaded folder (frames with colour images and SLAM poses T_world_cam, grasp flags, intrinsics).
        image_stride: log the colour image of every image_stride-th frame (>= 1); poses and flags go every frame.
        downsample: image reduction per axis (>= 1).
    """
    if not recorder.enabled:
        return
    rr = recorder.rr
    stride = max(1, int(image_stride))
    k_in = demo.intrinsics
    recorder.log("demo_slam", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    f, w, h = log_pinhole(recorder, "demo_slam/camera/image", k_in, downsample)
    T_slam_cam = np.asarray(demo.T_world_cam, dtype=float)
    n = len(demo.frames)
    frames = np.arange(n)
    recorder.send_columns("demo_slam/camera", FRAME, frames,
                          rr.Transform3D.columns(translation=T_slam_cam[:, :3, 3], mat3x3=T_slam_cam[:, :3, :3]))
    recorder.log("demo_slam/camera_path", rr.LineStrips3D([T_slam_cam[:, :3, 3]], colors=CAMERA_PATH_COLOR,
                                                          radii=CAMERA_PATH_RADIUS_M, labels=["head camera"]),
                 static=True)
    shown = frames[::stride]
    blobs = jpeg_frames(demo.frames, shown, f, w, h)
    if blobs:
        recorder.send_columns("demo_slam/camera/image", FRAME, shown,
                              rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)))
    recorder.send_columns("demo/grasped", FRAME, frames,
                          rr.Scalars.columns(scalars=np.asarray(demo.grasped, dtype=float)))
    t = np.asarray(demo.t, dtype=float)
    info = (f"# Demonstration {demo.root.name}\n\n{n} frames over {t[-1] - t[0]:.2f} s at {demo.fps:g} Hz, "
            f"{k_in.width}x{k_in.height}; {int(np.sum(demo.grasped))} grasped. Registration {demo.registration!r} "
            f"(poses in the demo's SLAM frame). Images: every {stride}th frame at 1/{f} size, JPEG q{JPEG_QUALITY}."
            f"\n\nRecording conditions: `{json.dumps(demo.recording, sort_keys=True, default=str)}`\n")
    recorder.log("demo/info", rr.TextDocument(info, media_type="text/markdown"), static=True)
