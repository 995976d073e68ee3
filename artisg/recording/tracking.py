"""Demonstration tracking recording: head-camera images with the sphere's markers, raw vs filtered tip, quality.

Entities (on the `frame` timeline unless static):
    world/demo/camera                   Transform3D: the head camera (registered to the world) per frame
    world/demo/camera/image             Pinhole, static; colour (JPEG, 1/IMAGE_DOWNSAMPLE size), every
                                        IMAGE_STRIDE-th frame
    world/demo/camera/image/detected/corners    Points2D: the marker corners the detector found in the frame
                                        (TrackResult.detected_corners_px), in the logged image's pixels
    world/demo/camera/image/detected/outlines   LineStrips2D: the detected markers' quadrilaterals
    world/demo/camera/image/reprojected LineStrips2D: outlines of the sphere markers facing the camera, reprojected
                                        with the frame's raw PnP pose (frames with a pose)
    (overlays go with the images, every IMAGE_STRIDE-th frame; an empty row clears the previous frame's)
    world/demo/tip/raw                  Points3D: the raw PnP tip position (frames with a pose)
    world/demo/tip/filtered             Points3D: the filtered tip position; quality-coloured
    world/demo/path/raw, .../filtered   the whole raw (Points3D) and filtered (LineStrips3D) tracks, static
    world/demo/axis                     Arrows3D: the fitted articulation axis, static (when given)
    tracking/reprojection_rms_px, tracking/quality, tracking/n_markers, tracking/mahalanobis2, tracking/grasped
                                        Scalars
    tracking/status                     TextLog at each change of measured / rejected / predicted
"""

from __future__ import annotations

import numpy as np

from artisg.recording.camera_images import IMAGE_DOWNSAMPLE, IMAGE_STRIDE, jpeg_frames, log_pinhole
from artisg.recording.palette import FILTERED_COLOR, JOINT_TYPE_COLORS, RAW_COLOR
from artisg.recording.recorder import FRAME, Recorder
from artisg.tracking.pose_filter import poses_from_xyzw

AXIS_LENGTH_M = 0.3
MARKER_COLOR = (0, 255, 0)  # detected corners and outlines
REPROJECTED_COLOR = (255, 160, 0)  # outlines reprojected with the raw PnP pose
MIN_VIEW_COSINE = 0.15  # markers seen more obliquely than ~80 deg are rarely detected: not drawn


def _marker_outlines(layout, T_cam_sphere: np.ndarray, K: np.ndarray, f: int) -> np.ndarray:
    """Pixel corners (M, 4, 2) in the 1/f image of the layout's markers facing the camera."""
    R, t = T_cam_sphere[:3, :3], T_cam_sphere[:3, 3]
    corners = np.asarray(layout.corners_sphere) @ R.T + t  # (N, 4, 3) camera frame
    normals = np.asarray(layout.normals_sphere) @ R.T
    centres = corners.mean(axis=1)
    cos = np.einsum("ij,ij->i", normals, -centres) / np.linalg.norm(centres, axis=1)
    facing = (cos > MIN_VIEW_COSINE) & np.all(corners[:, :, 2] > 0, axis=1)
    c = corners[facing]
    if len(c) == 0:
        return np.zeros((0, 4, 2))
    px = c[:, :, :2] / c[:, :, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    return (px + 0.5) / f - 0.5


def _axis_of(articulation):
    """(type, point, direction, range) from an Articulation/ArticulationEstimate or estimate_document dict."""
    if isinstance(articulation, dict):
        return (articulation["type"], np.asarray(articulation["axis"]["point"], float),
                np.asarray(articulation["axis"]["direction"], float), float(articulation.get("range", 0.0)))
    return (articulation.type, np.asarray(articulation.axis_point, float),
            np.asarray(articulation.axis_direction, float), float(articulation.range))


def record_tracking(recorder: Recorder, demo, result, *, articulation=None, image_stride: int = IMAGE_STRIDE,
                    downsample: int = IMAGE_DOWNSAMPLE) -> None:
    """Record the tracking of `demo` (artisg.demo.Demonstration) that gave `result` (artisg.tracking.TrackResult).

    Args:
        recorder: where to log; returns at once when disabled.
        demo: the demonstration folder (images, SLAM poses, intrinsics, sphere layout, T_sphere_tip).
        result: its TrackResult (trajectory, status, reprojection_rms_px, n_markers, raw_poses,
            mahalanobis2, grasped, registration).
        articulation: the fitted joint (Articulation, ArticulationEstimate or estimate_document dict), or None.
        image_stride: log the colour image of every image_stride-th frame (>= 1); poses and scalars go every frame.
        downsample: image reduction per axis (>= 1).
    """
    if not recorder.enabled:
        return
    rr = recorder.rr
    stride = max(1, int(image_stride))
    K = demo.intrinsics.K
    f, w, h = log_pinhole(recorder, "world/demo/camera/image", demo.intrinsics, downsample)
    T_world_cam = result.registration.T_world_slam @ demo.T_world_cam
    T_tip_sphere = np.linalg.inv(np.asarray(demo.T_sphere_tip, dtype=float))
    raw = np.asarray(result.raw_poses, dtype=float)
    has_raw = np.all(np.isfinite(raw), axis=1)
    filt = result.trajectory.positions
    quality = result.trajectory.quality
    n = len(demo.frames)
    frames = np.arange(n)
    # columns, not one log call per frame: a log call costs ~0.5 ms, a frame's tracking ~15 ms
    recorder.send_columns("world/demo/camera", FRAME, frames,
                          rr.Transform3D.columns(translation=T_world_cam[:, :3, 3], mat3x3=T_world_cam[:, :3, :3]))
    q_col = np.stack([255 * (1 - quality), 255 * quality, np.full(n, 80.0)], axis=1).astype(np.uint8)
    recorder.send_columns("world/demo/tip/filtered", FRAME, frames,
                          rr.Points3D.columns(positions=filt, colors=q_col, radii=np.full(n, 0.006)))
    if has_raw.any():
        m = int(has_raw.sum())
        recorder.send_columns("world/demo/tip/raw", FRAME, frames[has_raw],
                              rr.Points3D.columns(positions=raw[has_raw, :3], colors=np.tile(RAW_COLOR, (m, 1)),
                                                  radii=np.full(m, 0.004)))
    shown = frames[::stride]
    detected = getattr(result, "detected_corners_px", None)
    quads, found = [], []
    blobs = jpeg_frames(demo.frames, shown, f, w, h)
    T_raw = poses_from_xyzw(raw)  # NaN rows stay NaN
    for k in shown:
        if has_raw[k]:
            T_world_sphere = T_raw[k] @ T_tip_sphere
            quads.append(_marker_outlines(demo.sphere_layout, np.linalg.inv(T_world_cam[k]) @ T_world_sphere, K, f))
        else:  # an empty row clears the previous frame's overlay
            quads.append(np.zeros((0, 4, 2)))
        if detected is not None:
            px = np.asarray(detected[k], dtype=float).reshape(-1, 4, 2)
            found.append((px + 0.5) / f - 0.5)  # full-image pixels -> the logged image's
    recorder.send_columns("world/demo/camera/image", FRAME, shown,
                          rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)))
    _send_outlines(recorder, "world/demo/camera/image/reprojected", shown, quads, REPROJECTED_COLOR)
    if found:
        _send_outlines(recorder, "world/demo/camera/image/detected/outlines", shown, found, MARKER_COLOR)
        _send_corners(recorder, "world/demo/camera/image/detected/corners", shown, found, MARKER_COLOR)
    recorder.log("world/demo/path/filtered", rr.LineStrips3D([filt], colors=FILTERED_COLOR, radii=0.002,
                                                             labels=["filtered tip"]), static=True)
    if has_raw.any():
        recorder.log("world/demo/path/raw", rr.Points3D(raw[has_raw, :3], colors=RAW_COLOR, radii=0.002), static=True)
    rms = np.asarray(result.reprojection_rms_px, dtype=float)
    m2 = np.asarray(result.mahalanobis2, dtype=float)
    for name, values in (("reprojection_rms_px", rms), ("mahalanobis2", m2)):
        ok = np.isfinite(values)
        if ok.any():
            recorder.send_columns(f"tracking/{name}", FRAME, frames[ok], rr.Scalars.columns(scalars=values[ok]))
    recorder.send_columns("tracking/quality", FRAME, frames, rr.Scalars.columns(scalars=quality))
    recorder.send_columns("tracking/n_markers", FRAME, frames,
                          rr.Scalars.columns(scalars=np.asarray(result.n_markers, dtype=float)))
    recorder.send_columns("tracking/grasped", FRAME, frames,
                          rr.Scalars.columns(scalars=np.asarray(result.grasped, dtype=float)))
    status = np.asarray(result.status).astype(str)
    changes = np.r_[0, np.flatnonzero(status[1:] != status[:-1]) + 1]
    recorder.send_columns("tracking/status", FRAME, changes, rr.TextLog.columns(text=status[changes].tolist()))
    if articulation is not None:
        kind, point, direction, rng_ = _axis_of(articulation)
        d = direction / max(np.linalg.norm(direction), 1e-12)
        unit = "rad" if kind == "revolute" else "m"
        recorder.log("world/demo/axis", rr.Arrows3D(origins=[point], vectors=[d * AXIS_LENGTH_M], radii=0.006,
                                                    colors=[JOINT_TYPE_COLORS.get(kind, (255, 255, 255))],
                                                    labels=[f"{kind} {rng_:.3f} {unit}"]), static=True)


def _send_outlines(recorder: Recorder, path: str, shown: np.ndarray, quads: list[np.ndarray], color) -> None:
    """Closed marker outlines per shown frame: quads[i] (M_i, 4, 2) pixels; M_i = 0 clears the frame's overlay."""
    rr = recorder.rr
    counts = [len(q) for q in quads]
    strips = [np.vstack([q4, q4[:1]]) for fq in quads for q4 in fq]
    if not strips:
        return
    recorder.send_columns(path, FRAME, shown,
                          rr.LineStrips2D.columns(strips=strips, colors=np.tile(color, (len(strips), 1)),
                                                  radii=np.full(len(strips), 0.6)).partition(counts))


def _send_corners(recorder: Recorder, path: str, shown: np.ndarray, quads: list[np.ndarray], color) -> None:
    """The quads' corners (Points2D) per shown frame; a frame without corners gets an empty row."""
    rr = recorder.rr
    corners = np.concatenate([q.reshape(-1, 2) for q in quads])
    if not len(corners):
        return
    recorder.send_columns(path, FRAME, shown,
                          rr.Points2D.columns(positions=corners, colors=np.tile(color, (len(corners), 1)),
                                              radii=np.full(len(corners), 1.2)).partition([4 * len(q) for q in quads]))
