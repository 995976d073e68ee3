"""Benchmark the scene-graph build (issue 3, section 7): seconds per frame per stage and peak memory.

Scans a seeded scene (rendering is timed apart and excluded from the build figures),
then builds its graph with each segmenter and prints per-stage times, the total,
and the peak resident memory of the process.

Rerun: python bench/bench_graph_build.py --scene kitchen --seed 0 --frames 200
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import artisg  # noqa: F401  (MUJOCO_GL)
from artisg.features import embed_graph, get_encoder
from artisg.graph.builder import build_graph
from artisg.graph.segmenter import GeometricSegmenter, LabelReadingSegmenter
from artisg.scan import load_scan
from artisg.sim.scanner import scan_scene
from artisg.sim.scene import build_scene


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="kitchen")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args(argv)
    scene = build_scene(args.scene, args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        scan_scene(scene, Path(tmp) / "scan", n_frames=args.frames, rng=np.random.default_rng([0x5CA7, args.seed]),
                   progress=False)
        render_s = time.perf_counter() - t0
        scan = load_scan(Path(tmp) / "scan")
        print(f"scan: {args.scene} seed {args.seed}, {len(scan)} frames at {scan.intrinsics.width}x"
              f"{scan.intrinsics.height}, rendering {render_s:.1f} s ({1000 * render_s / len(scan):.0f} ms/frame, excluded)")
        print(f"peak memory after scanning: {peak_rss_mb():.0f} MB")
        encoder = get_encoder("minilm")
        for name, segmenter in (("labels", LabelReadingSegmenter()), ("geometric", GeometricSegmenter())):
            t0 = time.perf_counter()
            graph = build_graph(scan, segmenter=segmenter, progress=False)
            build_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            embed_graph(graph, encoder)
            embed_s = time.perf_counter() - t1
            stages = graph.meta["timing_s"]
            per_frame = "  ".join(f"{k} {1000 * v / len(scan):.1f}" for k, v in stages.items())
            print(f"build [{name}]: {build_s:.1f} s total for {len(scan)} frames "
                  f"({1000 * build_s / len(scan):.1f} ms/frame); per stage ms/frame: {per_frame}; "
                  f"features {embed_s:.2f} s; {len(graph.objects)} objects, {len(graph.elements)} elements")
            print(f"peak memory so far: {peak_rss_mb():.0f} MB")
    print(f"rerun: python bench/bench_graph_build.py --scene {args.scene} --seed {args.seed} --frames {args.frames}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
