"""Tracking throughput: detect + PnP + Kalman filter per 640x480 frame on one core (rendering excluded)."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import cv2

RERUN = "python bench/bench_tracking.py --frames 60 --repeats 3"
TARGET_FPS = 200.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60, help="rendered frames (30 Hz)")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes; the best is reported")
    ap.add_argument("--refinement", default="edges", help="corner refinement (robots.tracking_sphere.REFINEMENTS)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_tracking import _render_demo  # the tests' renderer: a UMI sphere sweeping a door arc

    from artisg.demo import load_demo
    from artisg.tracking.pose_filter import PoseFilter
    from artisg.tracking.sphere_pose import SpherePoseEstimator

    with tempfile.TemporaryDirectory() as tmp:
        root, _ = _render_demo(Path(tmp) / "demo", args.frames, seed=7)
        demo = load_demo(root)
        images = [f.color() for f in demo.frames]  # decoded once: PNG decoding is I/O, not tracking
        T_world_cam, t = demo.T_world_cam, demo.t
        est = SpherePoseEstimator(demo.sphere_layout, demo.intrinsics, refinement=args.refinement)
        best = np.inf
        for _ in range(args.repeats):
            kf = PoseFilter()
            start = time.perf_counter()
            for k, img in enumerate(images):
                meas, _ = est.estimate(img)
                if kf.state is not None:
                    kf.predict(t[k] - t[k - 1])
                if meas is not None:
                    T, cov = meas.in_world(T_world_cam[k])
                    if kf.state is None:
                        kf.initialise(T, cov)
                    else:
                        kf.update(T, cov)
            best = min(best, time.perf_counter() - start)
    fps = len(images) / best
    print(f"tracking {len(images)} frames 640x480, refinement {args.refinement}, 1 thread: "
          f"{1e3 * best / len(images):.2f} ms/frame = {fps:.0f} fps (target >= {TARGET_FPS:.0f})")
    print(f"rerun: {RERUN}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
