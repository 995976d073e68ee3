"""Scan recording: colour and depth per frame on the `frame` timeline, the camera pose and frustum, the fused cloud.

Entities (world z-up, metres):
    world/scan/camera             Transform3D T_world_cam per frame
    world/scan/camera/image       Pinhole (OpenCV RDF) of the downsampled colour image, static; JPEG per frame
    world/scan/camera/depth       Pinhole of the (more) downsampled depth image, static; DepthImage (uint16 mm)
    world/scan/cloud              Points3D: the frames' depth fused at CLOUD_VOXEL_M, colour-averaged, static
    scan/info                     TextDocument: size, intrinsics, what was downsampled

Images are downsampled to keep recordings small: colour IMAGE_DOWNSAMPLE x per axis (320x240 for a 640x480
scan) as JPEG, depth DEPTH_DOWNSAMPLE x (160x120) nearest-sampled: about 60 kB per frame instead of 1.5 MB.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from artisg.graph.fusion import voxel_keys
from artisg.recording.recorder import FRAME, Recorder
from artisg.scan import Scan, load_scan

IMAGE_DOWNSAMPLE = 2  # logged colour images are 1/IMAGE_DOWNSAMPLE of the scan's size in each axis
DEPTH_DOWNSAMPLE = 4  # logged depth images: 1/4 (uncompressed uint16 dominates the size otherwise)
JPEG_QUALITY = 80
CLOUD_PIXEL_STRIDE = 2  # every 2nd pixel of the logged depth feeds the fused cloud (every 8th of the scan's)
CLOUD_VOXEL_M = 0.02  # [m]
CLOUD_MAX_DEPTH_M = 3.5  # [m] farther readings are too noisy to show
CLOUD_POINT_RADIUS_M = 0.006


def _downsampled_rays(scan: Scan, f: int) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    k = scan.intrinsics
    w, h = k.width // f, k.height // f
    # pixel centres of the downsampled image in full-resolution pixel coordinates
    fx, fy = k.fx / f, k.fy / f
    cx, cy = (k.cx + 0.5) / f - 0.5, (k.cy + 0.5) / f - 0.5
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    u = (np.arange(w, dtype=np.float32) - cx) / fx
    v = (np.arange(h, dtype=np.float32) - cy) / fy
    rays = np.ones((h, w, 3), np.float32)
    rays[:, :, 0] = u[None, :]
    rays[:, :, 1] = v[:, None]
    return K, (w, h), rays


def record_scan(recorder: Recorder, scan: Scan | str | os.PathLike, *, downsample: int = IMAGE_DOWNSAMPLE,
                depth_downsample: int = DEPTH_DOWNSAMPLE, images: bool = True, cloud: bool = True) -> None:
    """Record `scan` (a validated scan folder): per frame the camera pose, colour and depth, then the fused cloud.

    Args:
        recorder: where to log; returns at once when disabled.
        scan: the scan folder (a Scan, or its path: then read with artisg.scan.load_scan).
        downsample, depth_downsample: colour and depth image reduction per axis (>= 1).
        images: log the colour and depth images (False: poses and cloud only).
        cloud: log the fused cloud.
    """
    if not recorder.enabled:
        return
    if not isinstance(scan, Scan):
        scan = load_scan(scan)
    rr = recorder.rr
    fc, fd = max(1, int(downsample)), max(1, int(depth_downsample))
    Kc, (wc, hc), _ = _downsampled_rays(scan, fc)
    Kd, (wd, hd), rays = _downsampled_rays(scan, fd)
    s = CLOUD_PIXEL_STRIDE
    rays_c = rays[::s, ::s].reshape(-1, 3)
    for name, K, wh, dist in (("image", Kc, (wc, hc), 0.3), ("depth", Kd, (wd, hd), 0.25)):
        recorder.log(f"world/scan/camera/{name}", rr.Pinhole(image_from_camera=K, resolution=list(wh),
                                                             camera_xyz=rr.ViewCoordinates.RDF,
                                                             image_plane_distance=dist), static=True)
    pts, cols = [], []
    for frame in scan.frames:
        recorder.set_time(FRAME, sequence=frame.index)
        T = frame.T_world_cam
        recorder.log("world/scan/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        if not (images or cloud):
            continue
        color = cv2.imread(str(frame.color_path), cv2.IMREAD_COLOR)
        depth_mm = cv2.imread(str(frame.depth_path), cv2.IMREAD_UNCHANGED)
        # nearest sampling: averaging depth blurs object edges into the air behind them
        depth_mm = np.ascontiguousarray(depth_mm[fd // 2::fd, fd // 2::fd][:hd, :wd])
        small = cv2.resize(color, (wd, hd), interpolation=cv2.INTER_AREA)
        if fc > 1:
            color = cv2.resize(color, (wc, hc), interpolation=cv2.INTER_AREA)
        if images:
            _, jpg = cv2.imencode(".jpg", color, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            recorder.log("world/scan/camera/image", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
            recorder.log("world/scan/camera/depth", rr.DepthImage(depth_mm, meter=1000.0))
        if cloud:
            z = depth_mm[::s, ::s].reshape(-1).astype(np.float32) * 0.001
            ok = (z > 0) & (z < CLOUD_MAX_DEPTH_M)
            p_cam = rays_c[ok] * z[ok, None]
            pts.append(p_cam @ T[:3, :3].T.astype(np.float32) + T[:3, 3].astype(np.float32))
            cols.append(small[::s, ::s].reshape(-1, 3)[ok][:, ::-1])  # BGR -> RGB
    recorder.reset_time()
    if cloud and pts:
        points, colors = fuse_colored(np.concatenate(pts), np.concatenate(cols), CLOUD_VOXEL_M)
        recorder.log("world/scan/cloud", rr.Points3D(points, colors=colors, radii=CLOUD_POINT_RADIUS_M), static=True)
    k = scan.intrinsics
    recorder.log("scan/info", rr.TextDocument(
        f"# Scan {scan.root.name}\n\n{len(scan)} frames, {k.width}x{k.height}, fx {k.fx:.1f} fy {k.fy:.1f}\n\n"
        f"Colour logged at 1/{fc} size ({wc}x{hc}) as JPEG q{JPEG_QUALITY}; depth at 1/{fd} ({wd}x{hd}), "
        f"nearest-sampled, uint16 mm. Fused cloud: every {s * fd}th pixel, {CLOUD_VOXEL_M * 100:.0f} cm voxels, "
        f"depth < {CLOUD_MAX_DEPTH_M} m.\n", media_type="text/markdown"), static=True)


def fuse_colored(points: np.ndarray, colors: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel centroids (M, 3) float32 and mean colours (M, 3) uint8 of points (N, 3) with colours (N, 3)."""
    if len(points) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    _, inv, counts = np.unique(voxel_keys(points, voxel_m), return_inverse=True, return_counts=True)
    m = len(counts)
    p = np.stack([np.bincount(inv, weights=points[:, i], minlength=m) for i in range(3)], axis=1)
    c = np.stack([np.bincount(inv, weights=colors[:, i], minlength=m) for i in range(3)], axis=1)
    return (p / counts[:, None]).astype(np.float32), np.round(c / counts[:, None]).astype(np.uint8)
