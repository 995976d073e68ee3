"""Whole-demonstration tracking time: artisg.tracking.track_demo on demo folders, with the gaps bridged on the
joint, the SLAM-step check by the images (visual odometry) and the door-leaf follow switched on one by one. PNG decoding is included (the
checks read depth images the sphere tracking does not)."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import cv2

RERUN = "python bench/bench_track_demo.py DEMO_DIR [DEMO_DIR ...] (e.g. logs/eval-tracking/dynamic_faults/*[0-9])"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("demos", nargs="+", help="demonstration folders (artisg demo); a sibling NAME.truth.json, if any, "
                                             "gives the anchor's pose")
    ap.add_argument("--repeats", type=int, default=2, help="timed passes per setting; the best is reported")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    from artisg.demo import load_demo
    from artisg.tracking import TrackOptions, track_demo

    settings = {"sphere only": dict(check_odometry=False, follow_leaf=False, fill_gaps=False),
                "+ gaps bridged on the joint": dict(check_odometry=False, follow_leaf=False),
                "+ images check SLAM": dict(check_odometry=True, follow_leaf=False),
                "+ door leaf": dict(check_odometry=True, follow_leaf=True)}
    totals = {name: 0.0 for name in settings}
    frames = 0
    for d in args.demos:
        demo = load_demo(d)
        truth = Path(str(d).rstrip("/") + ".truth.json")
        T_world_anchor = None
        if truth.exists():
            doc = json.loads(truth.read_text())
            T_world_anchor = None if doc.get("T_world_anchor") is None else np.array(doc["T_world_anchor"]).reshape(4, 4)
        frames += len(demo.frames)
        row = []
        for name, opts in settings.items():
            best = np.inf
            for _ in range(args.repeats):
                start = time.perf_counter()
                track_demo(demo, T_world_anchor=T_world_anchor, options=replace(TrackOptions(), **opts))
                best = min(best, time.perf_counter() - start)
            totals[name] += best
            row.append(f"{name} {best:.2f} s")
        print(f"{Path(d).name}: {len(demo.frames)} frames; " + ", ".join(row))
    print(f"{len(args.demos)} demonstrations, {frames} frames, 1 thread:")
    for name, total in totals.items():
        print(f"  {name:28s} {total / len(args.demos):.2f} s a demonstration = {frames / total:.0f} frames/s")
    print(f"rerun: {RERUN}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
