"""Functional element detectors on object crops: the interface and a training-free depth-region detector.

The paper prompts Grounding DINO ("handle", "knob") and refines boxes with SAM. No such
weights are available offline, so ``DepthRegionDetector`` stands in: it fits the object's
front plane(s) in the crop's back-projected depth with RANSAC and keeps compact connected
regions that stand out of a plane towards the camera, classified by their metric shape.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from artisg.errors import InputError
from robots.camera import PinholeIntrinsics

ELEMENT_LABELS: tuple[str, ...] = ("handle", "knob", "button")


@dataclass(frozen=True)
class ElementMask:
    """One element found in a crop.

    Attributes:
        label: functional label, one of the prompts.
        mask: (H, W) bool pixel mask in the crop.
        score: confidence in [0, 1].
    """

    label: str
    mask: np.ndarray
    score: float


class ElementDetector(ABC):
    """Finds functional elements in an object crop."""

    name: str = "detector"

    @abstractmethod
    def detect(self, crop_rgb: np.ndarray, crop_depth_m: np.ndarray, prompts: Sequence[str],
               intrinsics: PinholeIntrinsics) -> list[ElementMask]:
        """Elements whose label is among `prompts` in one crop.

        Args:
            crop_rgb: (H, W, 3) uint8 RGB.
            crop_depth_m: (H, W) planar depth [m]; NaN = no reading or not the object.
            prompts: labels to look for, e.g. ("handle", "knob").
            intrinsics: pinhole intrinsics of the crop (principal point shifted into it); a
                detector that works on RGB alone may ignore them.
        """


@dataclass(frozen=True)
class DepthRegionParams:
    """Thresholds of the depth-region detector, metric so that they hold at any range.

    Attributes:
        max_planes: planes fitted per crop at most (a front, a side, a recessed panel).
        min_plane_fraction: a plane needs this share of the crop's valid pixels.
        plane_inlier_m: RANSAC inlier distance [m].
        ransac_iterations: hypotheses per plane.
        noise_sigma_base_m, noise_sigma_quad_m_per_m2, noise_sigma_z0_m: expected axial depth noise
            sigma(z) = base + quad * (z - z0)^2 [m] (a Kinect-class structured-light sensor);
            thresholds never go below 3 sigma.
        proud_min_m: least height above the plane of a raised element (handle, knob) [m].
        proud_max_m: most height above the plane of any element [m]; more is a neighbouring object.
        low_proud_min_m: least mean height of a low element (a push button) [m].
        low_proud_max_m: most mean height of a low element [m].
        smooth_m: box filter width for the low-relief height map [m].
        ring_m: width of the ring around a region that must lie on its plane [m].
        min_ring_inliers: share of the ring on the plane or behind it (past the object's silhouette).
        min_ring_on_plane: share of the ring that must lie on the plane itself.
        min_ring_valid: share of the ring that must lie on the object (not past its footprint).
        join_m: gaps up to this in a raised region are closed (pixels lost at a bar's edges) [m].
        handle_height_min_m: least median height of a bar handle's pixels [m] (bars stand 4-6 cm
            proud; counter edges and lips 0.5-2.5 cm).
        handle_length_m, handle_width_max_m, handle_aspect_min: bar handle shape [m].
        knob_diameter_m: (min, max) in-plane size of a knob [m].
        button_size_m: (min, max) in-plane size of a button [m].
        max_height_spread: a raised element's 90th-percentile height is at most this times its
            median (a bar or a cap stands at one height; a shelf in front of the plane is a ramp).
        round_aspect_max: knobs and buttons are at most this elongated.
        min_solidity: knobs and buttons fill at least this share of their convex hull.
        min_region_px: smaller regions are noise [px].
    """

    max_planes: int = 3
    min_plane_fraction: float = 0.12
    plane_inlier_m: float = 0.006
    ransac_iterations: int = 150
    noise_sigma_base_m: float = 0.0012
    noise_sigma_quad_m_per_m2: float = 0.0019
    noise_sigma_z0_m: float = 0.4
    proud_min_m: float = 0.012
    proud_max_m: float = 0.09
    low_proud_min_m: float = 0.0025
    low_proud_max_m: float = 0.012
    smooth_m: float = 0.012
    ring_m: float = 0.015
    min_ring_inliers: float = 0.6
    min_ring_on_plane: float = 0.35
    min_ring_valid: float = 0.3
    join_m: float = 0.01
    handle_height_min_m: float = 0.032
    handle_length_m: tuple[float, float] = (0.06, 1.0)
    handle_width_max_m: float = 0.045
    handle_aspect_min: float = 2.5
    knob_diameter_m: tuple[float, float] = (0.015, 0.065)
    button_size_m: tuple[float, float] = (0.012, 0.05)
    max_height_spread: float = 1.4
    round_aspect_max: float = 2.0
    min_solidity: float = 0.8
    min_region_px: int = 10

    def __post_init__(self):
        if not 0 < self.low_proud_min_m < self.low_proud_max_m:
            raise InputError("DepthRegionParams: need 0 < low_proud_min_m < low_proud_max_m, got "
                             f"{self.low_proud_min_m}, {self.low_proud_max_m}")
        if not 0 < self.proud_min_m < self.proud_max_m:
            raise InputError(f"DepthRegionParams: need 0 < proud_min_m < proud_max_m, got "
                             f"{self.proud_min_m}, {self.proud_max_m}")
        if not 0 < self.min_plane_fraction < 1:
            raise InputError(f"DepthRegionParams.min_plane_fraction must lie in (0, 1), got {self.min_plane_fraction}")


@dataclass(frozen=True)
class Plane:
    """A plane n . p = d in the camera frame, unit normal n (3,) pointing towards the camera."""

    normal: np.ndarray
    offset: float

    def height(self, points_cam: np.ndarray) -> np.ndarray:
        """Signed distance [m] of points (..., 3) from the plane, positive towards the camera."""
        return points_cam @ self.normal - self.offset


@dataclass(frozen=True)
class Region:
    """A candidate region standing out of a plane, measured in metres (for tuning and tests).

    Attributes:
        mask: (H, W) bool.
        plane: index of the plane it stands out of.
        height_m: median height above the plane [m]; height_max_m: 90th percentile [m].
        length_m, width_m: in-plane extents along and across its main axis [m].
        ring_inliers: share of the ring around it that supports it: on the plane, or behind it
            past the object's silhouette.
        ring_valid: share of the ring with a depth reading on the object (the rest is past the
            crop or the object's footprint).
        solidity: pixel area over convex hull area (a knob or button is a solid blob).
        relief: "raised" or "low".
    """

    mask: np.ndarray
    plane: int
    height_m: float
    height_max_m: float
    length_m: float
    width_m: float
    ring_inliers: float
    ring_valid: float
    solidity: float
    relief: str



@dataclass(frozen=True)
class DepthRegionDetector(ElementDetector):
    """Training-free element detector on depth: regions proud of the object's front plane(s).

    Raised regions (handles stand 4-6 cm proud, knobs 2-4 cm) come from the raw height map;
    low ones (push buttons a few mm proud) from a smoothed one, since depth
    noise is of the same order. Shape decides the label: an elongated bar is a "handle", a
    small round raised region a "knob", a small low one a "button".
    """

    params: DepthRegionParams = field(default_factory=DepthRegionParams)
    seed: int = 0
    name: str = "depth-regions"

    def detect(self, crop_rgb: np.ndarray, crop_depth_m: np.ndarray, prompts: Sequence[str],
               intrinsics: PinholeIntrinsics) -> list[ElementMask]:
        wanted = set(prompts)
        out = []
        for region in self.regions(crop_depth_m, intrinsics):
            label, score = self.classify(region)
            if label is not None and label in wanted:
                out.append(ElementMask(label, region.mask, score))
        return out

    # ------------------------------------------------------------------ steps, public for tuning and tests
    def planes(self, points_cam: np.ndarray, valid: np.ndarray) -> list[Plane]:
        """Up to max_planes planes, largest first, each with min_plane_fraction of the valid pixels."""
        p = self.params
        rng = np.random.default_rng(self.seed)
        pts = points_cam[valid].astype(np.float64)
        if len(pts) > 6000:
            pts = pts[rng.choice(len(pts), 6000, replace=False)]
        need = p.min_plane_fraction * len(pts)
        planes: list[Plane] = []
        free = np.ones(len(pts), bool)
        for _ in range(p.max_planes):
            idx = np.flatnonzero(free)
            if len(idx) < max(need, 3):
                break
            cand = pts[idx]
            tri = cand[rng.integers(0, len(cand), size=(p.ransac_iterations, 3))]
            normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            norm = np.linalg.norm(normals, axis=1)
            ok = norm > 1e-12
            normals, tri = normals[ok] / norm[ok, None], tri[ok]
            offsets = np.einsum("ij,ij->i", normals, tri[:, 0])
            tol = p.plane_inlier_m * np.maximum(1.0, cand[:, 2:3] ** 2)
            counts = (np.abs(cand @ normals.T - offsets) < tol).sum(axis=0)
            best = int(np.argmax(counts))
            if counts[best] < need:
                break
            inl = np.abs(cand @ normals[best] - offsets[best]) < tol[:, 0]
            c = cand[inl].mean(axis=0)
            n = np.linalg.svd(cand[inl] - c, full_matrices=False)[2][-1]
            if n @ c > 0:  # point the normal at the camera (the origin)
                n = -n
            plane = Plane(n, float(n @ c))
            planes.append(plane)
            free[idx[np.abs(plane.height(cand)) < tol[:, 0]]] = False
        return planes

    def regions(self, crop_depth_m: np.ndarray, intrinsics: PinholeIntrinsics) -> list[Region]:
        """Candidate regions proud of a plane, with their metric measures."""
        p = self.params
        depth = np.asarray(crop_depth_m, np.float32)
        valid = np.isfinite(depth) & (depth > 0)
        if valid.sum() < 50:
            return []
        points = intrinsics.backproject(np.where(valid, depth, np.nan))
        z_ref = float(np.median(depth[valid]))
        px_per_m = intrinsics.fx / z_ref
        sigma = (p.noise_sigma_base_m + p.noise_sigma_quad_m_per_m2 * (np.nan_to_num(depth, nan=z_ref)
                                                                      - p.noise_sigma_z0_m) ** 2)
        size = max(3, int(round(p.smooth_m * px_per_m)) | 1)
        raised_min = np.maximum(p.proud_min_m, 3 * sigma)
        low_min = np.maximum(p.low_proud_min_m, 3 * sigma / size)
        ring_px = max(2, int(round(p.ring_m * px_per_m)))
        close_px = max(3, int(round(p.join_m * px_per_m)) | 1)
        min_low_px = max(p.min_region_px, int(0.5 * (p.button_size_m[0] * px_per_m) ** 2))
        kernels = {
            "ring": cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring_px + 1,) * 2),
            "halo": cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size + 2,) * 2),
            "join": cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px,) * 2),
        }
        out: list[Region] = []
        claimed = np.zeros(depth.shape, bool)
        for k, plane in enumerate(self.planes(points, valid)):
            h = np.where(valid, plane.height(np.nan_to_num(points)), np.nan).astype(np.float32)
            # Raised regions from the raw heights (a median filter would erase a bar 2-3 px wide);
            # a closing joins a bar broken by pixels lost at its edges.
            raised = valid & (h > raised_min) & (h < p.proud_max_m)
            raised = cv2.morphologyEx(raised.astype(np.uint8), cv2.MORPH_CLOSE, kernels["join"]) > 0
            # Low regions: a normalised box filter averages the noise down; the smoothed halo
            # of a raised region is not one.
            num = cv2.boxFilter(np.nan_to_num(h, nan=0.0) * valid, -1, (size, size), normalize=False)
            den = cv2.boxFilter(valid.astype(np.float32), -1, (size, size), normalize=False)
            h_smooth = np.where(den > 0.3 * size * size, num / np.maximum(den, 1e-6), np.nan).astype(np.float32)
            low = valid & (h_smooth > low_min) & (h_smooth < p.low_proud_max_m)
            halo = cv2.dilate(raised.astype(np.uint8), kernels["halo"]) > 0
            low &= ~halo
            tests = {
                # On the plane within the raw noise; a low region's ring must be flat in the
                # smoothed map too (a step or a receding edge next to it is no button).
                "raised": (raised, valid & (np.abs(h) < np.maximum(p.plane_inlier_m, 2.5 * sigma)), h),
                # and a low region that borders a raised one is its skirt or a step between them.
                "low": (low, valid & ~halo & (np.abs(np.nan_to_num(h_smooth, nan=1.0)) < low_min), h_smooth),
            }
            for relief, (cand, inlier, h_ring) in tests.items():
                n_lab, lab, stats, _ = cv2.connectedComponentsWithStats(cand.astype(np.uint8), connectivity=8)
                min_px = p.min_region_px if relief == "raised" else min_low_px
                for i in range(1, n_lab):
                    if stats[i, cv2.CC_STAT_AREA] < min_px:
                        continue
                    region = self._measure(lab, i, stats[i, :4], ring_px, kernels["ring"], valid, cand, inlier,
                                           h, h_ring, points, plane, k, relief, claimed)
                    if region is not None:
                        out.append(region)
                        claimed |= region.mask
        return out

    def _measure(self, lab, i, box, ring_px, ring_kernel, valid, cand, inlier, h, h_ring, points, plane, k,
                 relief, claimed) -> Region | None:
        """The Region of connected component i, or None if it is mostly claimed or has no ring."""
        p = self.params
        x0, y0, bw, bh = (int(v) for v in box)
        pad = ring_px + 1
        H, W = lab.shape
        # Work in a padded window; pixels past the crop count as "not the object".
        ys, xs = slice(y0 - pad, y0 + bh + pad), slice(x0 - pad, x0 + bw + pad)

        def window(a, fill):
            out = np.full((bh + 2 * pad, bw + 2 * pad), fill, dtype=a.dtype)
            sy0, sx0 = max(0, ys.start), max(0, xs.start)
            sy1, sx1 = min(H, ys.stop), min(W, xs.stop)
            out[sy0 - ys.start:sy1 - ys.start, sx0 - xs.start:sx1 - xs.start] = a[sy0:sy1, sx0:sx1]
            return out

        mask_w = window(lab, 0) == i
        if (window(claimed, False) & mask_w).sum() > 0.5 * mask_w.sum():
            return None
        ring = cv2.dilate(mask_w.astype(np.uint8), ring_kernel).astype(bool) & ~mask_w & ~window(cand, False)
        usable = ring & window(valid, False)
        if ring.sum() == 0 or usable.sum() < 8:
            return None
        # Ring support: on the plane, or far behind it where the region overhangs the
        # object's silhouette (a handle near a door edge seen obliquely).
        on_plane = float(window(inlier, False)[usable].mean())
        behind = float((window(h_ring, np.float32(np.nan))[usable] < -p.proud_min_m).mean())
        support = on_plane + behind if on_plane >= p.min_ring_on_plane else on_plane
        mask = np.zeros(lab.shape, bool)
        mask[max(0, ys.start):ys.stop, max(0, xs.start):xs.stop] = mask_w[
            max(0, -ys.start):max(0, -ys.start) + min(H, ys.stop) - max(0, ys.start),
            max(0, -xs.start):max(0, -xs.start) + min(W, xs.stop) - max(0, xs.start)]
        inside = mask & valid
        heights = h[inside]
        if len(heights) < 3:
            return None
        length, width = _in_plane_extent(points[inside], plane)
        return Region(mask, k, float(np.median(heights)), float(np.percentile(heights, 90)), length, width,
                      support, float(usable.sum() / ring.sum()), _solidity(mask_w), relief)

    def classify(self, region: Region) -> tuple[str | None, float]:
        """(label, score) of a region by its shape and height; (None, 0) when it is no element."""
        p = self.params
        if region.ring_inliers < p.min_ring_inliers or region.ring_valid < p.min_ring_valid:
            return None, 0.0
        L, W = region.length_m, max(region.width_m, 1e-4)
        aspect = L / W
        if region.relief == "raised":
            if region.height_max_m > p.max_height_spread * region.height_m:
                return None, 0.0  # a ramp (a shelf or counter in front of the plane), not a part on it
            if (p.handle_length_m[0] <= L <= p.handle_length_m[1] and W <= p.handle_width_max_m
                    and aspect >= p.handle_aspect_min and region.height_m >= p.handle_height_min_m):
                return "handle", _score(region.ring_inliers, aspect / p.handle_aspect_min)
            if (p.knob_diameter_m[0] <= W and L <= p.knob_diameter_m[1] and aspect <= p.round_aspect_max
                    and region.solidity >= p.min_solidity):
                return "knob", _score(region.ring_inliers, p.round_aspect_max / aspect)
            return None, 0.0
        if not p.low_proud_min_m <= region.height_m <= p.low_proud_max_m:
            return None, 0.0
        if (p.button_size_m[0] <= W and L <= p.button_size_m[1] and aspect <= p.round_aspect_max
                and region.solidity >= p.min_solidity):
            return "button", _score(region.ring_inliers, p.round_aspect_max / aspect)
        return None, 0.0


def _score(ring_inliers: float, shape_margin: float) -> float:
    """Confidence in [0, 1] from how much of the ring is on the plane and how clearly the shape fits."""
    return float(np.clip(ring_inliers, 0, 1) * (1 - 0.5 * math.exp(-(max(shape_margin, 1.0) - 1.0))))


def _solidity(mask: np.ndarray) -> float:
    """Area of a pixel mask over the area of its convex hull (pixel centres grown by half a pixel)."""
    ys, xs = np.nonzero(mask)
    pts = np.stack([xs, ys], axis=1).astype(np.float32)
    corners = np.concatenate([pts + d for d in ((-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5))])
    hull = cv2.convexHull(corners.astype(np.float32))
    return float(min(1.0, len(xs) / max(cv2.contourArea(hull), 1.0)))


def _in_plane_extent(points_cam: np.ndarray, plane: Plane) -> tuple[float, float]:
    """(length, width) [m]: robust extents of points (N, 3) projected onto the plane, along and across
    their main axis."""
    n = plane.normal
    q = points_cam - np.outer(points_cam @ n - plane.offset, n)
    q = q - q.mean(axis=0)
    if len(q) < 3:
        return 0.0, 0.0
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    a, b = q @ vt[0], q @ vt[1]
    length = float(np.percentile(a, 98) - np.percentile(a, 2))
    width = float(np.percentile(b, 95) - np.percentile(b, 5))
    return length, width
