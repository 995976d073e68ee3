"""Benchmark the static-inference baseline (appearance only) against the true joints of built graphs.

Scans and builds seeded scenes, matches predicted elements to true ones (the graph
evaluator), infers each element's articulation from the static graph alone, and prints
joint-type accuracy and median axis error per object kind.

Rerun: python bench/bench_static_inference.py
"""
import collections
import tempfile

import numpy as np

import artisg  # noqa: F401  (MUJOCO_GL)
from pathlib import Path
from artisg.sim.scene import build_scene
from artisg.sim.scanner import scan_scene
from artisg.scan import load_scan
from artisg.graph.builder import build_graph
from artisg.eval.graph_eval import truth_points, evaluate_graph
from artisg.baselines.static_inference import infer_articulation
stats = collections.defaultdict(lambda: [0, 0, []])
for name in ("kitchen", "pantry", "tabletop"):
    for seed in (0, 1):
        scene = build_scene(name, seed)
        with tempfile.TemporaryDirectory() as tmp:
            scan_scene(scene, Path(tmp)/"s", n_frames=100, rng=np.random.default_rng(seed), progress=False)
            scan = load_scan(Path(tmp)/"s")
            g = build_graph(scan, progress=False)
            ev = evaluate_graph(g, truth_points(scene, scan))
        truth = scene.truth
        joints = {j.name: j for j in truth.joints}
        kinds = {o.id: o.kind for o in truth.objects}
        for pid, tid in ev.element_matches.items():
            el = next(e for e in truth.elements if e.id == tid)
            if el.joint is None: continue
            j = joints[el.joint]
            a = infer_articulation(g.elements[pid], g.objects[g.elements[pid].parent_id])
            kind = kinds[el.object_id]
            if kind == "stove" and el.label == "knob": kind = "stove knob"
            s = stats[kind]; s[1] += 1
            if a.type == j.type:
                s[0] += 1
                ang = np.degrees(np.arccos(min(1, abs(a.axis_direction @ j.direction_world))))
                s[2].append(ang)
for k, (ok, n, angs) in sorted(stats.items()):
    print(f"{k:14s} type {ok}/{n}  axis err median {np.median(angs) if angs else float('nan'):.1f} deg")
tot = sum(v[1] for v in stats.values()); okk = sum(v[0] for v in stats.values())
print("overall type accuracy", okk, "/", tot)
print("rerun: python bench/bench_static_inference.py")
