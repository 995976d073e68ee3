"""The scene-graph benchmark of the paper's Tables I/II: scan, build and score seeded scenes, with ablations
and the "with human" row (the static build refined with one demonstration per articulated element).

Case set S (``--seed S``) runs scene seeds SCENE_SEEDS_PER_SET * S + each of the given seeds (0..999
for S > 0: the set's own block); the scan, the build, the queries and the "human" variant's
demonstrations are all seeded by the scene seed, so a new set also draws other demonstrations.
Set 0, the default, runs the given seeds as they are (the development set: seeds 0 and 1)."""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np

from artisg.atomic import scratch_dir
from artisg.errors import InputError
from artisg.eval.graph_eval import EVAL_VOXEL_M, OBJECT_TOLERANCE_M, TruthPoints, evaluate_graph, truth_points
from artisg.features import embed_graph, get_encoder
from artisg.graph.builder import build_graph
from artisg.graph.fusion import voxel_keys
from artisg.graph.segmenter import GeometricSegmenter, LabelReadingSegmenter
from artisg.query import query_graph
from artisg.query.query_set import NodeDescription, Query, generate_query_set
from artisg.scan import load_scan
from artisg.sim.demonstrator import DEFAULT_FPS, articulated_elements
from artisg.sim.ground_truth import SceneTruth
from artisg.sim.memory_builder import record_demonstrations, refine_with_demos
from artisg.sim.scanner import scan_scene
from artisg.sim.scene import build_scene
from artisg.sim.sensor_noise import SensorNoise
from artisg.sim.sim_scene import SimScene

# Ablations of Table I: name -> (segmenter, frame selection) of the static build.
VARIANTS: dict[str, tuple[str, str]] = {
    "artisg": ("labels", "topk"),
    "no_topk": ("labels", "random"),
    "geometric": ("geometric", "topk"),
    "human": ("labels", "topk"),
}
# Variants whose static build is refined with one demonstration per articulated element (paper IV-C).
HUMAN_VARIANTS = ("human",)
# What runs when no variant is named: the static rows (demonstrations take ~15-40 s each).
DEFAULT_VARIANTS = ("artisg", "no_topk", "geometric")
DEFAULT_SCENES = ("kitchen", "pantry", "tabletop")
QUERIES_PER_NODE = 3
TOP_N = 5
# A knob whose joint axis passes this close to its grasp point turns in place [m].
TURN_IN_PLACE_M = 0.02
# Samples per metre along each side of an inconspicuous element's box geom.
HIDDEN_SAMPLES_PER_M = 200
# Scene seeds of one case set, as artisg.eval.rollouts': set S > 0 runs 1000 S + each seed in 0..999.
SCENE_SEEDS_PER_SET = 1000
# Scene seeds' range (a scene seed is numpy's, stored in JSON and printed; artisg.cli.arguments.SEED_MAX).
SCENE_SEED_MAX = 2**32 - 1
# The largest case set: its last scene seed, 1000 S + 999, stays within SCENE_SEED_MAX.
MAX_CASE_SET_SEED = (SCENE_SEED_MAX + 1) // SCENE_SEEDS_PER_SET - 1


@dataclass(frozen=True)
class SuiteSettings:
    """What the benchmark ran with (reported alongside the figures)."""

    scenes: tuple[str, ...]
    seeds: tuple[int, ...]
    variants: tuple[str, ...]
    n_frames: int
    noise: str
    k: int
    encoder: str
    element_voxel_m: float = EVAL_VOXEL_M
    object_tolerance_m: float = OBJECT_TOLERANCE_M
    demo_fps: float = DEFAULT_FPS
    demo_open_s: float | None = None
    case_set: int = 0


def case_set_seeds(seeds: Sequence[int], case_set: int = 0) -> tuple[int, ...]:
    """The scene seeds case set `case_set` runs for `seeds`: for set 0 the seeds themselves (any scene seed, as
    before sets existed); for set S > 0, SCENE_SEEDS_PER_SET * S + each seed, the seeds being offsets
    0..SCENE_SEEDS_PER_SET-1 in the set's block (a larger one would run another set's scenes)."""
    if isinstance(case_set, bool) or not isinstance(case_set, (int, np.integer)) or not 0 <= case_set <= MAX_CASE_SET_SEED:
        raise InputError(f"the case-set seed must be an integer in 0..{MAX_CASE_SET_SEED}, got {case_set!r}")
    hi = SCENE_SEED_MAX if case_set == 0 else SCENE_SEEDS_PER_SET - 1
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 0 <= s <= hi:
            where = "" if case_set == 0 else f" (with case set {case_set}: offsets in its scene seeds " \
                f"{SCENE_SEEDS_PER_SET * case_set}..{SCENE_SEEDS_PER_SET * case_set + SCENE_SEEDS_PER_SET - 1})"
            raise InputError(f"scene seeds must be integers in 0..{hi}{where}, got {s!r}")
    return tuple(SCENE_SEEDS_PER_SET * int(case_set) + int(s) for s in seeds)


def element_action(scene: SimScene, truth: SceneTruth, element_id: str) -> str | None:
    """What acting on a true element does: "press", "turn" (a knob turning in place) or "open"."""
    el = next(e for e in truth.elements if e.id == element_id)
    if el.joint is None:
        return "press" if el.label == "button" else None
    joint = next(j for o in truth.objects for j in o.joints if j.name == el.joint)
    r = el.grasp_point_world - joint.point_world
    off_axis = np.linalg.norm(r - (r @ joint.direction_world) * joint.direction_world)
    if joint.type == "revolute" and off_axis < TURN_IN_PLACE_M:
        return "turn"
    return "open"


def hidden_element_points(scene: SimScene) -> dict[str, np.ndarray]:
    """World points [m] sampled in the box geoms of inconspicuous (not visible) elements, at the closed state."""
    model = scene.model
    data = scene.make_data()
    out = {}
    for el in scene.truth.elements:
        if el.visible:
            continue
        parts = []
        for g in el.geom_names:
            geom = model.geom(g)
            half = model.geom_size[geom.id] if model.geom_type[geom.id] == mujoco.mjtGeom.mjGEOM_BOX else \
                np.full(3, model.geom_rbound[geom.id] / np.sqrt(3))
            axes = [np.linspace(-h, h, max(2, int(2 * h * HIDDEN_SAMPLES_PER_M))) for h in half]
            local = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            R = data.geom_xmat[geom.id].reshape(3, 3)
            parts.append(local @ R.T + data.geom_xpos[geom.id])
        out[el.id] = np.concatenate(parts).astype(np.float32)
    return out


def _match_hidden(graph, hidden: dict[str, np.ndarray], taken_pred: set[str]) -> dict[str, str]:
    """Unmatched predicted elements that share a voxel with an inconspicuous element: pred id -> true id."""
    true_keys = {tid: set(np.unique(voxel_keys(p, EVAL_VOXEL_M)).tolist()) for tid, p in hidden.items()}
    out, used = {}, set()
    for el in graph.elements.values():
        if el.id in taken_pred or not len(el.points):
            continue
        keys = set(np.unique(voxel_keys(el.points, EVAL_VOXEL_M)).tolist())
        for tid, tk in true_keys.items():
            if tid not in used and keys & tk:
                out[el.id] = tid
                used.add(tid)
                break
    return out


def query_set_for(scene: SimScene, truth_pts: TruthPoints, rng: np.random.Generator) -> list[Query]:
    """Queries generated from the ground truth: every object, and every visible element the scan saw."""
    truth = scene.truth
    labels = {o.id: o.label for o in truth.objects}
    nodes = [NodeDescription(o.id, "object", o.label) for o in truth.objects if len(truth_pts.objects.get(o.id, ()))]
    for e in truth.elements:
        if e.id in truth_pts.elements:
            nodes.append(NodeDescription(e.id, "element", e.label, labels[e.object_id], element_action(scene, truth, e.id)))
    return generate_query_set(nodes, rng, per_node=QUERIES_PER_NODE)


def _ratio(num: int, den: int) -> float:
    return num / den if den else 1.0


def _prf(matched: int, n_true: int, n_pred: int) -> dict:
    r, p = _ratio(matched, n_true), _ratio(matched, n_pred)
    return {"recall": r, "precision": p, "f1": 2 * r * p / (r + p) if r + p else 0.0,
            "matched": matched, "n_true": n_true, "n_pred": n_pred}


def _demo_folder(scene_name: str, seed: int, fps: float, open_s: float | None) -> str:
    return f"{scene_name}-{seed}-demos-{fps:g}fps" + ("" if open_s is None else f"-{open_s:g}s")


def _with_human(scene: SimScene, graph, demo_root: Path, seed: int, noise: str, fps: float, open_s: float | None,
                encoder, progress: bool):
    """The static graph refined with one demonstration per articulated element; and what refinement did."""
    t0 = time.perf_counter()
    # Demonstrations depend on the scene, seed, rate and duration only (the folder name): reused when there.
    folders = record_demonstrations(scene, demo_root, articulated_elements(scene), seed=seed,
                                    noise=SensorNoise.preset(noise), fps=fps, open_duration_s=open_s, reuse=True,
                                    progress=progress)
    demo_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    refined, decisions, demos = refine_with_demos(graph, folders, encoder=encoder)
    info = {"demo_s": demo_s, "track_refine_s": time.perf_counter() - t0,
            "n_demos": len(folders), "n_frames": sum(d["n_frames"] for d in demos),
            "decisions": [{**d.as_dict(), "demo": Path(d.demo).name} for d in decisions]}
    return refined, info


def run_graph_suite(scenes: Sequence[str] = DEFAULT_SCENES, seeds: Sequence[int] = (0,), *,
                    variants: Sequence[str] = DEFAULT_VARIANTS, n_frames: int = 120, noise: str = "default",
                    k: int = 5, encoder: str = "minilm", demo_fps: float = DEFAULT_FPS,
                    demo_open_s: float | None = None, work_dir: str | Path | None = None,
                    case_set: int = 0, progress: bool = True) -> dict:
    """Scan, build and evaluate every (scene, seed) with every variant; return the report (docs/cli.md keys).

    Counting: element recall/precision/F1 at IoU > 0 on EVAL_VOXEL_M voxels, summed over all
    scenes (micro average). ``elements_visible`` counts visible elements seen by the scan;
    ``elements`` also counts inconspicuous ones (never visible: the static build is not
    expected to find them). Queries: R@1/R@5 over QUERIES_PER_NODE generated phrasings per
    true node, a hit when a top-k node is matched to an accepted true node.

    Variant "human": the "artisg" build refined (artisg.memory.refine) with one demonstration
    of every articulated element, rendered at `demo_fps` with an opening of `demo_open_s`
    seconds (seeded 2-4 s if None), registration "shared"; tracked, estimated and refined
    from the rendered folders only. With `work_dir` the scans and demonstrations are kept
    there (default: a temporary folder), and demonstration folders already there for the
    same scene, seed, rate and duration are reused.

    `case_set` (the CLI's --seed S) shifts the scenes to scene seeds case_set_seeds(seeds, S); the
    scan, build, query and demonstration draws are seeded by the scene seed and shift with it. The
    report's settings "seeds" and the cases' "seed" are the scene seeds run.
    """
    for v in variants:
        if v not in VARIANTS:
            raise InputError(f"variant {v!r} is not one of {', '.join(VARIANTS)}")
    if not scenes or not seeds:
        raise InputError("need at least one scene and one seed")
    scene_seeds = case_set_seeds(seeds, case_set)
    text_encoder = get_encoder(encoder)
    settings = SuiteSettings(tuple(scenes), scene_seeds, tuple(variants), int(n_frames), noise, int(k),
                             text_encoder.name, demo_fps=float(demo_fps), demo_open_s=demo_open_s,
                             case_set=int(case_set))
    totals = {v: {"vis": [0, 0, 0], "all": [0, 0, 0], "q1": [], "q5": [], "obj": [0, 0, 0], "build_s": 0.0}
              for v in variants}
    cases = []
    if work_dir is not None and not Path(work_dir).is_dir():
        raise InputError(f"work folder {work_dir} does not exist")
    with contextlib.nullcontext(str(work_dir)) if work_dir is not None else scratch_dir(name="artisg-eval") as tmp:
        for scene_name in scenes:
            for seed in settings.seeds:
                scene = build_scene(scene_name, seed)
                scan_dir = Path(tmp) / f"{scene_name}-{seed}"
                scan_scene(scene, scan_dir, n_frames=n_frames, noise=SensorNoise.preset(noise),
                           rng=np.random.default_rng([0x5CA7, seed]), progress=progress)
                scan = load_scan(scan_dir)
                truth_pts = truth_points(scene, scan)
                hidden = hidden_element_points(scene)
                queries = query_set_for(scene, truth_pts, np.random.default_rng(seed))
                case = {"scene": scene_name, "seed": seed, "variants": {}}
                builds: dict[tuple[str, str], tuple] = {}
                for v in variants:
                    seg_name, selection = VARIANTS[v]
                    if (seg_name, selection) not in builds:  # "human" refines the "artisg" build: build once
                        segmenter = LabelReadingSegmenter() if seg_name == "labels" else GeometricSegmenter()
                        t0 = time.perf_counter()
                        graph = build_graph(scan, segmenter=segmenter, k=k, selection=selection,
                                            rng=np.random.default_rng(seed), progress=progress)
                        builds[(seg_name, selection)] = (graph, time.perf_counter() - t0)
                        embed_graph(graph, text_encoder)
                    graph, build_s = builds[(seg_name, selection)]
                    refine_info = None
                    if v in HUMAN_VARIANTS:
                        graph, refine_info = _with_human(scene, graph, Path(tmp) / _demo_folder(scene_name, seed, demo_fps, demo_open_s),
                                                         seed, noise, demo_fps, demo_open_s, text_encoder, progress)
                    ev = evaluate_graph(graph, truth_pts)
                    hidden_matches = _match_hidden(graph, hidden, set(ev.element_matches))
                    to_true = {**ev.object_matches, **ev.element_matches, **hidden_matches}
                    hits1 = hits5 = 0
                    for q in queries:
                        ranked = [to_true.get(r.id) for r in query_graph(graph, q.text, text_encoder, top=TOP_N)]
                        hits1 += bool(set(ranked[:1]) & set(q.accepted_ids))
                        hits5 += bool(set(ranked[:TOP_N]) & set(q.accepted_ids))
                    t = totals[v]
                    n_pred = ev.n_pred_elements
                    for key, add in (("vis", (ev.n_matched_elements, ev.n_true_elements, n_pred)),
                                     ("all", (ev.n_matched_elements + len(hidden_matches),
                                              ev.n_true_elements + len(hidden), n_pred)),
                                     ("obj", (ev.n_matched_objects, ev.n_true_objects, ev.n_pred_objects))):
                        t[key] = [a + b for a, b in zip(t[key], add)]
                    t["q1"].append(hits1)
                    t["q5"].append(hits5)
                    t["build_s"] += build_s
                    case["variants"][v] = {
                        "elements_visible": _prf(ev.n_matched_elements, ev.n_true_elements, n_pred),
                        "queries": {"r_at_1": _ratio(hits1, len(queries)), "r_at_5": _ratio(hits5, len(queries)),
                                    "n": len(queries)},
                        "missed": list(ev.missed), "false_positives": list(ev.false_positives),
                        "per_label_recall": ev.per_label_recall, "build_s": build_s,
                        "hidden_found": sorted(hidden_matches.values()),
                    }
                    if refine_info is not None:
                        case["variants"][v]["refine"] = refine_info
                cases.append(case)
    n_queries = sum(len(c["variants"][variants[0]]["queries"]) and c["variants"][variants[0]]["queries"]["n"]
                    for c in cases)
    report_variants = {}
    for v in variants:
        t = totals[v]
        report_variants[v] = {
            "elements": _prf(*t["all"]),
            "elements_visible": _prf(*t["vis"]),
            "objects": _prf(*t["obj"]),
            "queries": {"r_at_1": _ratio(sum(t["q1"]), n_queries), "r_at_5": _ratio(sum(t["q5"]), n_queries),
                        "n": n_queries},
            "build_s_per_frame": t["build_s"] / (len(cases) * n_frames),
        }
    main = report_variants[variants[0]]
    return {
        "elements": {k2: main["elements"][k2] for k2 in ("recall", "precision", "f1")},
        "elements_visible": {k2: main["elements_visible"][k2] for k2 in ("recall", "precision", "f1")},
        "queries": {"r_at_1": main["queries"]["r_at_1"], "r_at_5": main["queries"]["r_at_5"]},
        "variant": variants[0],
        "variants": report_variants,
        "settings": settings.__dict__,
        "cases": cases,
    }
