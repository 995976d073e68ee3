"""Where the anchor marker hangs in a camera stream's world frame: detection, per-frame PnP, multi-frame refinement.

A posed image stream (a scan or a demonstration: colour frames with SLAM poses
``T_world_cam`` in OpenCV convention) sees the wall marker in some frames. Each sighting
gives the marker corners in the image; one marker alone is a planar target whose PnP
has two solutions (IPPE), so the estimate is made robust across frames:

1. per frame, both IPPE solutions are mapped to the world (``T_world_cam T_cam_anchor``);
2. the candidate that most other frames agree with (within CONSENSUS_M / CONSENSUS_DEG)
   seeds the estimate, and each frame keeps its candidate nearest that seed;
3. one pose ``T_world_anchor`` is refined by least squares on the reprojection of all
   inlier frames' corners at once (soft-L1 loss, so a frame with a bad SLAM pose
   cannot pull it far).

The result carries its own uncertainty (the refinement's covariance), which the
registration reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from artisg.errors import ArtisgError, InputError
from artisg.registration.anchor_marker import AnchorMarker
from robots.camera import PinholeIntrinsics
from robots.tracking_sphere import APRILTAG_CORNER_OFFSET_PX, aruco_dictionary

MIN_SIGHTINGS = 3  # frames that must see the marker for a pose
MIN_SIDE_PX = 24.0  # a marker imaged smaller than this is too coarse to use [px]
CONSENSUS_M = 0.03  # candidates this close in position ...
CONSENSUS_DEG = 5.0  # ... and rotation agree [m], [deg]
LOSS_SCALE_PX = 1.0  # soft-L1 knee of the refinement [px]
MAX_RMS_PX = 3.0  # a refined pose reprojecting worse than this is refused [px]
# Edge occlusion (with depth): something in front of the wall just outside a detected edge means that edge
# may be the occluder's, not the marker's. Samples lie OCCLUDER_BAND (fractions of the side) outside each
# edge; one is bad when nearer than the marker's plane by OCCLUDER_IN_FRONT_M or without a depth reading
# (an occluder seen edge-on reads none); an edge with more than OCCLUDED_FRACTION of its in-image samples
# bad rejects the sighting.
OCCLUDER_BAND = (0.03, 0.1)  # within the white quiet zone a marker needs around it
OCCLUDER_IN_FRONT_M = 0.02
OCCLUDED_FRACTION = 0.15
MIN_PLANE_SAMPLES = 12
# The anchor is a large marker: sub-pixel corner refinement is as good as AprilTag's there and ~10x faster.
ANCHOR_REFINEMENTS = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX, "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG}


class AnchorNotFound(ArtisgError):
    """The anchor marker is not seen well enough in the stream to locate it."""


@dataclass(frozen=True)
class AnchorObservation:
    """The anchor marker's pose in a stream's world frame.

    Attributes:
        T_world_anchor: 4x4 pose of the marker frame in the stream's world frame [m].
        frames: indices of the frames that support it, shape (K,).
        n_sightings: frames in which the marker was detected (inliers or not).
        rms_px: corner reprojection RMS over the supporting frames [px].
        position_std_m: 1-sigma position uncertainty from the refinement [m].
        rotation_std_deg: 1-sigma rotation uncertainty from the refinement [deg].
    """

    T_world_anchor: np.ndarray
    frames: np.ndarray
    n_sightings: int
    rms_px: float
    position_std_m: float
    rotation_std_deg: float

    def as_dict(self) -> dict:
        return {"T_world_anchor": self.T_world_anchor.reshape(-1).tolist(), "frames": self.frames.tolist(),
                "n_sightings": self.n_sightings, "rms_px": self.rms_px, "position_std_m": self.position_std_m,
                "rotation_std_deg": self.rotation_std_deg}


class AnchorDetector:
    """Finds one anchor marker's corners in images (AprilTag corner refinement, pixel-centre convention)."""

    def __init__(self, marker: AnchorMarker, refinement: str = "subpix"):
        if not isinstance(marker, AnchorMarker):
            raise InputError(f"expected an AnchorMarker, got {type(marker).__name__}")
        if refinement not in ANCHOR_REFINEMENTS:
            raise InputError(f"unknown anchor corner refinement {refinement!r}; choose one of "
                             f"{', '.join(ANCHOR_REFINEMENTS)}")
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = ANCHOR_REFINEMENTS[refinement]
        self.marker = marker
        self._offset = APRILTAG_CORNER_OFFSET_PX if refinement == "apriltag" else 0.0
        self._detector = cv2.aruco.ArucoDetector(aruco_dictionary(marker.dictionary), params)

    def corners(self, image: np.ndarray) -> np.ndarray | None:
        """The marker's 4 corners [px] (4, 2) in cv2.aruco order, or None when it is not seen (or seen twice)."""
        img = np.asarray(image)
        grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detector.detectMarkers(grey)
        if ids is None:
            return None
        hits = [c for c, i in zip(corners, np.asarray(ids).reshape(-1)) if int(i) == self.marker.marker_id]
        if len(hits) != 1:
            return None
        c = np.asarray(hits[0], dtype=float).reshape(4, 2) - self._offset
        sides = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
        return c if sides.min() >= MIN_SIDE_PX else None


def _ippe_candidates(corners_px: np.ndarray, marker: AnchorMarker, K: np.ndarray) -> list[np.ndarray]:
    """Both IPPE-square solutions T_cam_anchor (4x4) for one sighting."""
    obj = np.ascontiguousarray(marker.corners_anchor(), dtype=np.float64)
    ok, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, np.ascontiguousarray(corners_px, np.float64), K, None,
                                              flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out = []
    for rvec, tvec in zip(rvecs if ok else [], tvecs if ok else []):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = np.asarray(tvec).reshape(3)
        if T[2, 3] > 0:
            out.append(T)
    return out


def _agreement(C: np.ndarray) -> np.ndarray:
    """(M, M) bool: candidate poses within CONSENSUS_M and CONSENSUS_DEG of each other."""
    dp = np.linalg.norm(C[:, None, :3, 3] - C[None, :, :3, 3], axis=2)
    cos = (np.einsum("aij,bij->ab", C[:, :3, :3], C[:, :3, :3]) - 1.0) / 2.0  # trace(A^T B) = cos of the angle
    return (dp <= CONSENSUS_M) & (cos >= np.cos(np.radians(CONSENSUS_DEG)))


def locate_anchor(sightings: dict[int, np.ndarray], T_world_cam: np.ndarray, intrinsics: PinholeIntrinsics,
                  marker: AnchorMarker) -> AnchorObservation:
    """One pose of the anchor in the stream's world frame from its sightings.

    Args:
        sightings: frame index -> the marker's 4 image corners [px] (4, 2) in that frame.
        T_world_cam: camera poses of the stream (N, 4, 4), OpenCV convention.
        intrinsics: the colour camera's intrinsics (undistorted images).
        marker: the anchor marker (its side fixes the scale).

    Raises:
        AnchorNotFound: fewer than MIN_SIGHTINGS sightings, no consensus, or a poor fit.
    """
    if len(sightings) < MIN_SIGHTINGS:
        raise AnchorNotFound(f"the anchor marker (id {marker.marker_id}) is seen in {len(sightings)} frame(s); "
                             f"locating it needs at least {MIN_SIGHTINGS}")
    K = intrinsics.K
    idx = sorted(sightings)
    cands = {k: [T_world_cam[k] @ T for T in _ippe_candidates(sightings[k], marker, K)] for k in idx}
    owner = np.array([k for k in idx for _ in cands[k]], dtype=int)
    if len(owner) == 0:
        raise AnchorNotFound("no sighting of the anchor marker gives a pose in front of the camera")
    C = np.stack([T for k in idx for T in cands[k]])  # (M, 4, 4) candidates in the world frame
    agree = _agreement(C)  # (M, M)
    frames_of = owner[None, :] == np.array(idx)[:, None]  # (F, M): candidate m belongs to frame f
    support = (agree[:, None, :] & frames_of[None]).any(axis=2).sum(axis=1)  # frames agreeing with each
    best = int(np.argmax(support))
    seed = C[best]
    inliers = [k for f, k in enumerate(idx) if (agree[best] & frames_of[f]).any()]
    if len(inliers) < MIN_SIGHTINGS:
        raise AnchorNotFound(f"only {len(inliers)} of {len(idx)} anchor sightings agree on one pose")

    corners_anchor = marker.corners_anchor()
    T_cw = np.linalg.inv(T_world_cam[inliers])  # (K, 4, 4)
    observed = np.stack([sightings[k] for k in inliers])  # (K, 4, 2)

    def pose(x: np.ndarray) -> np.ndarray:
        T = seed.copy()
        T[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix() @ seed[:3, :3]
        T[:3, 3] = seed[:3, 3] + x[3:]
        return T

    def residual(x: np.ndarray) -> np.ndarray:
        T = pose(x)
        world = corners_anchor @ T[:3, :3].T + T[:3, 3]  # (4, 3)
        p = np.einsum("kij,nj->kni", T_cw[:, :3, :3], world) + T_cw[:, None, :3, 3]  # (K, 4, 3)
        uv = np.stack([K[0, 0] * p[..., 0] / p[..., 2] + K[0, 2], K[1, 1] * p[..., 1] / p[..., 2] + K[1, 2]], -1)
        return (uv - observed).reshape(-1)

    sol = least_squares(residual, np.zeros(6), loss="soft_l1", f_scale=LOSS_SCALE_PX, method="trf")
    T = pose(sol.x)
    r = residual(sol.x).reshape(-1, 2)
    rms = float(np.sqrt((r ** 2).sum(axis=1).mean()))
    if rms > MAX_RMS_PX:
        raise AnchorNotFound(f"the anchor sightings do not fit one pose (reprojection RMS {rms:.2f} px > "
                             f"{MAX_RMS_PX} px)")
    dof = max(r.size - 6, 1)
    sigma2 = float((r ** 2).sum() / dof)
    try:
        cov = sigma2 * np.linalg.inv(sol.jac.T @ sol.jac)
        rot_std = float(np.degrees(np.sqrt(np.trace(cov[:3, :3]) / 3.0)))
        pos_std = float(np.sqrt(np.trace(cov[3:, 3:]) / 3.0))
    except np.linalg.LinAlgError:
        rot_std = pos_std = float("nan")
    return AnchorObservation(T, np.array(inliers, dtype=int), len(idx), rms, pos_std, rot_std)


def edge_occluded(corners_px: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> bool:
    """Whether something stands in front of the wall just outside one of the marker's detected edges.

    The marker's plane is fitted to the depth inside the quad (`corners_px` (4, 2), depth image
    [m], NaN = no reading, intrinsics `K`); each edge is then probed outside, in OCCLUDER_BAND.
    A partly hidden marker can still decode, with an occluder's edge standing in for its own:
    such a sighting has wrong corners. Too little depth inside the quad to fit the plane: False.
    """
    c = np.asarray(corners_px, dtype=float)
    h, w = depth_m.shape
    Kinv = np.linalg.inv(K)

    def sample(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.rint(uv).astype(int)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        z = np.full(len(uv), np.nan)
        z[ok] = depth_m[ij[ok, 1], ij[ok, 0]]
        return np.column_stack([uv, np.ones(len(uv))]) @ Kinv.T, z  # rays with z = 1, depths

    s, t = np.meshgrid(np.linspace(0.15, 0.85, 8), np.linspace(0.15, 0.85, 8))
    s, t = s.ravel()[:, None], t.ravel()[:, None]
    inside = (1 - s) * (1 - t) * c[0] + s * (1 - t) * c[1] + s * t * c[2] + (1 - s) * t * c[3]
    rays, z = sample(inside)
    good = np.isfinite(z) & (z > 0)
    if good.sum() < MIN_PLANE_SAMPLES:
        return False
    P = rays[good] * z[good, None]
    centroid = P.mean(axis=0)
    normal = np.linalg.svd(P - centroid)[2][-1]
    centre = c.mean(axis=0)
    for i in range(4):
        a, b = c[i], c[(i + 1) % 4]
        side = float(np.linalg.norm(b - a))
        out = np.array([-(b - a)[1], (b - a)[0]]) / max(side, 1e-9)
        if out @ ((a + b) / 2 - centre) < 0:
            out = -out
        f = np.linspace(0.1, 0.9, 9)[:, None]
        d = np.linspace(*OCCLUDER_BAND, 3)[None, :, None] * side
        uv = (a + f * (b - a))[:, None, :] + d * out  # (9, 3, 2)
        rays, z = sample(uv.reshape(-1, 2))
        denom = rays @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            z_plane = (centroid @ normal) / denom
        in_image = (uv.reshape(-1, 2) >= 0).all(axis=1) & (uv.reshape(-1, 2)[:, 0] < w) \
            & (uv.reshape(-1, 2)[:, 1] < h)
        with np.errstate(invalid="ignore"):
            bad = ~(np.isfinite(z) & (z > 0)) | (z < z_plane - OCCLUDER_IN_FRONT_M)
        if in_image.sum() >= 5 and np.mean(bad[in_image]) > OCCLUDED_FRACTION:
            return True
    return False


def anchor_sightings(images, marker: AnchorMarker, *, stop_after_miss: int | None = None,
                     refinement: str = "subpix", depth_of=None, intrinsics: PinholeIntrinsics | None = None
                     ) -> dict[int, np.ndarray]:
    """Detect the marker in an iterable of images; frame index -> corners (4, 2) [px].

    With `stop_after_miss`, stop once the marker has been seen and then missed that many
    frames in a row (a demonstration looks at the anchor only at its start). With
    `depth_of` (frame index -> depth image [m]) and `intrinsics`, a sighting with an
    occluded edge (`edge_occluded`) is dropped (and counts as a miss).
    """
    detector = AnchorDetector(marker, refinement)
    found: dict[int, np.ndarray] = {}
    misses = 0
    for k, image in enumerate(images):
        c = detector.corners(image)
        if c is not None and depth_of is not None and edge_occluded(c, depth_of(k), intrinsics.K):
            c = None
        if c is not None:
            found[k] = c
            misses = 0
        elif found:
            misses += 1
            if stop_after_miss is not None and misses >= stop_after_miss:
                break
    return found
