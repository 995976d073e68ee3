"""The articulation-tracking benchmark of the paper's Table III: seeded demonstrations, tracked and scored.

Cases are articulated elements (handles and handle-less door edges; knobs and buttons
turn or press in place and are left out) drawn round-robin over object kinds from seeded
kitchen, pantry and tabletop scenes until each joint type has `n_per_type`. Every case is
demonstrated in the static and the dynamic view (and, for the fault set, in the dynamic
view with all three faults at once: sphere hidden 1 s, 10 % of frames dropped, a 2 cm
SLAM jump). Demonstrations are rendered once into a work folder and reused.

Methods, each reading only the demonstration folder (and, for registration, the
anchor's pose in the world frame, which a scan provides; here the simulator's, see below):

- ``artisg``: sphere tracking + Kalman smoother, anchor registration, the estimator.
- ``surface_flow``: the CoTracker row's stand-in (artisg.baselines.surface_flow), registered
  the same way; it tracks the moving surface, not the tip, so it has no T_err.

Metrics (per case, then averaged per view and joint type):

- ``t_err_cm``: RMS distance between tracked and true tip positions over the grasped frames,
  in the world frame after registration. ``t_err_tracking_cm``: the same with the true
  SLAM-to-world transform, i.e. the tracker alone without registration error.
  ``t_err_shape_cm``: the same with the mean offset removed (the path's shape: what the tracker
  itself gets wrong; the offset is SLAM drift on the walk from the anchor plus registration).
  ``t_err_seen_cm``: ``t_err_cm`` over the grasped frames from the first to the last measured
  one (the span the camera saw; gaps inside it are interpolated), and ``seen_fraction`` the
  share of grasped frames in that span. Frames outside it are predictions (a drop-down door
  ends with the hand under the door, out of sight): ``t_err_cm`` includes them.
  ``t_err_slam_floor_cm``: the RMS tip error the head camera's reported SLAM poses alone cause
  (true registration, a perfect measurement of the sphere in the camera): the error no tracking
  can remove without another absolute reference than the anchor at the start.
  ``t_err_slam_drift_cm``: the same error averaged over DRIFT_WINDOW_S about each frame before the
  RMS: its per-frame jitter averaged out (as a smoother could), the drift since the anchor look left.
- ``theta_err_deg``: angle between estimated and true axis directions, sign-free.
- ``d_err_cm`` (revolute): distance from the true axis, at its point nearest the true tip
  path's centroid, to the estimated axis line.
- ``type_accuracy``: share of cases whose joint type is right (failed estimates count wrong).

The anchor's world pose given to the tracker is the simulator's (T_world_anchor): Table III
measures demonstration tracking and demo-side registration; locating the anchor in a scan
is measured separately (``anchor_from_scan`` in docs/results.md).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Sequence

import numpy as np

from artisg.atomic import scratch_dir
from artisg.errors import ArtisgError, InputError
from artisg.progress import progress as progress_bar

SCENE_FAMILIES = ("kitchen", "pantry", "tabletop")
CASE_LABELS = ("handle", "edge")  # elements pulled along a joint; knobs turn and buttons press in place
JOINT_TYPES = ("prismatic", "revolute")
METHODS = ("artisg", "surface_flow")
VIEWS = ("static", "dynamic")
FAULT_SET = "dynamic_faults"
# Scene seeds searched for cases: a --seed S set draws its scenes from [S * MAX_SCENE_SEEDS, (S + 1) * MAX_SCENE_SEEDS).
MAX_SCENE_SEEDS = 200
# The demonstrations' random streams start from (DEMO_SEED_BASE + S, case, condition); a tag, not a scene seed.
DEMO_SEED_BASE = 7000
# The largest --seed: its scene seeds stay below numpy's 2**32 (scene seeds 7000 and up, --seed >= 35, are others').
MAX_CASE_SET_SEED = 2**32 // MAX_SCENE_SEEDS - 1
# The SLAM floor's drift part: the camera-pose error averaged over this window about each frame [s] (its
# 1.5 mm / 0.12 deg per-frame jitter drops by sqrt(15) at 30 Hz; the drift barely moves in 0.5 s).
DRIFT_WINDOW_S = 0.5
# Paper Table III, dynamic view (ArtiSG row).
PAPER_DYNAMIC = {"prismatic": {"t_err_cm": 0.820, "theta_err_deg": 1.314},
                 "revolute": {"t_err_cm": 0.899, "theta_err_deg": 2.322, "d_err_cm": 1.225}}


@dataclass(frozen=True)
class TrackingCase:
    """One demonstrated element: scene family and seed, element id, its object's kind and joint type."""

    index: int
    family: str
    seed: int
    element_id: str
    object_kind: str
    joint_type: str

    @property
    def name(self) -> str:
        return f"{self.index:03d}_{self.family}{self.seed}_{self.element_id.replace('/', '-')}"


def tracking_cases(n_per_type: int, seed: int = 0) -> list[TrackingCase]:
    """`n_per_type` cases per joint type, round-robin over object kinds (deterministic), from the scene seeds
    of case set `seed`: [seed * MAX_SCENE_SEEDS, (seed + 1) * MAX_SCENE_SEEDS). Set 0 is the development set."""
    from artisg.sim.scene import build_scene

    if isinstance(n_per_type, bool) or not isinstance(n_per_type, int) or n_per_type < 1:
        raise InputError(f"cases per joint type must be an integer >= 1, got {n_per_type!r}")
    first = _check_case_set(seed) * MAX_SCENE_SEEDS
    pools: dict[str, dict[str, list[tuple]]] = {t: {} for t in JOINT_TYPES}
    for scene_seed in range(first, first + MAX_SCENE_SEEDS):
        for family in SCENE_FAMILIES:
            truth = build_scene(family, seed=scene_seed).truth
            for obj in truth.objects:
                joints = {j.name: j for j in obj.joints}
                for e in obj.elements:
                    if e.label in CASE_LABELS and e.joint in joints:
                        pools[joints[e.joint].type].setdefault(obj.kind, []).append((family, scene_seed, e.id))
        if all(sum(len(v) for v in pools[t].values()) >= 3 * n_per_type for t in JOINT_TYPES):
            break
    cases: list[TrackingCase] = []
    for jtype in JOINT_TYPES:
        kinds = sorted(pools[jtype])
        picked, depth = 0, 0
        while picked < n_per_type:
            progressed = False
            for kind in kinds:
                if depth < len(pools[jtype][kind]) and picked < n_per_type:
                    family, scene_seed, eid = pools[jtype][kind][depth]
                    cases.append(TrackingCase(len(cases), family, scene_seed, eid, kind, jtype))
                    picked += 1
                    progressed = True
            if not progressed:
                raise InputError(f"only {picked} {jtype} cases exist in scene seeds {first}..{first + MAX_SCENE_SEEDS - 1}")
            depth += 1
    return cases


def _check_case_set(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_CASE_SET_SEED:
        raise InputError(f"the case-set seed must be an integer in 0..{MAX_CASE_SET_SEED}, got {seed!r}")
    return seed


def _demo_paths(work_dir: Path, case: TrackingCase, condition: str) -> tuple[Path, Path]:
    folder = work_dir / condition
    return folder / case.name, folder / f"{case.name}.truth.json"


def render_case(case: TrackingCase, condition: str, work_dir: Path,
                seed_base: int = DEMO_SEED_BASE, draw: int | None = None) -> tuple[Path, Path]:
    """Demonstrate `case` under `condition` (a view, or FAULT_SET) unless already in `work_dir`; another
    `seed_base` draws another person's walk and hand (bench/bench_fault_holdout.py).

    Each condition has its own seed, so the eval's fault demonstration is another person's than its
    dynamic-view one. With `draw`, the seed is (seed_base, case, draw) whatever the condition: the fault
    demonstration and the dynamic-view one of the same draw share the walk, the hand and the sensor noise,
    the faults (drawn from their own stream) coming on top: a paired comparison."""
    from artisg.sim.demonstrator import DemoFaults, demonstrate
    from artisg.sim.scene import build_scene

    demo_dir, truth_path = _demo_paths(work_dir, case, condition)
    if (demo_dir / "demo.json").is_file() and truth_path.is_file():
        return demo_dir, truth_path
    demo_dir.parent.mkdir(parents=True, exist_ok=True)
    view = "dynamic" if condition == FAULT_SET else condition
    faults = DemoFaults.evaluation() if condition == FAULT_SET else DemoFaults()
    condition_index = (*VIEWS, FAULT_SET).index(condition)
    rng = np.random.default_rng([seed_base, case.index, condition_index if draw is None else draw])
    scene = build_scene(case.family, seed=case.seed)
    demonstrate(scene, demo_dir, element_id=case.element_id, view=view, rng=rng, faults=faults,
                progress=False, truth_path=truth_path, sphere_visibility=False)
    return demo_dir, truth_path


def axis_errors(direction, point, true_direction, true_point, path_centroid) -> tuple[float, float]:
    """(theta_err [deg] sign-free, d_err [m]): the angle between two axes, and the distance from the
    true axis's point nearest `path_centroid` to the estimated axis line."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    dt = np.asarray(true_direction, float) / np.linalg.norm(true_direction)
    theta = math.degrees(math.acos(min(1.0, abs(float(d @ dt)))))
    pt = np.asarray(true_point, float)
    foot = pt + dt * float((np.asarray(path_centroid, float) - pt) @ dt)
    r = foot - np.asarray(point, float)
    return theta, float(np.linalg.norm(r - d * float(r @ d)))


def score_case(demo_dir: Path, truth_path: Path, methods: Sequence[str], seed: int) -> dict:
    """Track and estimate one demonstration with each method; per-method metrics (NaN where undefined)."""
    from artisg.baselines.surface_flow import estimate_from_surface_flow
    from artisg.demo import load_demo
    from artisg.tracking import TrackingError, track_demo
    from artisg.tracking.pose_filter import STATUS_MEASURED

    truth = json.loads(Path(truth_path).read_text())
    demo = load_demo(demo_dir)
    joint = truth["joint"]
    stored = [f for f in truth["frames"] if f["stored"] is not None and f["grasped"]]
    idx = np.array([f["stored"] for f in stored], dtype=int)
    tip_true = np.array([f["T_world_tip"]["p"] for f in stored])
    centroid = tip_true.mean(axis=0)
    T_world_anchor = np.array(truth["T_world_anchor"], float).reshape(4, 4) if truth["T_world_anchor"] else None
    T_world_slam_true = np.array(truth["T_world_slam"], float).reshape(4, 4)
    camera_err = slam_errors(demo, stored, idx, T_world_slam_true)
    slam_floor_cm = 100 * _rms(camera_err)
    slam_drift_cm = 100 * slam_drift_floor(camera_err, np.asarray(demo.t, float)[idx])
    out: dict[str, dict] = {}
    registration, p1_slam = None, None
    if "artisg" in methods:
        m = {"type_ok": False, "t_err_cm": math.nan, "t_err_seen_cm": math.nan, "seen_fraction": math.nan,
             "t_err_tracking_cm": math.nan, "theta_err_deg": math.nan,
             "d_err_cm": math.nan, "t_err_slam_floor_cm": slam_floor_cm,
             "t_err_slam_drift_cm": slam_drift_cm, "error": None}
        try:
            res = track_demo(demo, T_world_anchor=T_world_anchor)
            registration = res.registration
            k0 = int(np.flatnonzero(demo.grasped)[0])
            T_sw = np.linalg.inv(registration.T_world_slam)
            p1_slam = T_sw[:3, :3] @ res.trajectory.positions[k0] + T_sw[:3, 3]
            p = res.trajectory.positions[idx]
            err = p - tip_true
            m["t_err_cm"] = 100 * float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
            m["t_err_shape_cm"] = 100 * float(np.sqrt(np.mean(np.sum((err - err.mean(axis=0)) ** 2, axis=1))))
            measured = np.flatnonzero(res.grasped & (res.status == STATUS_MEASURED))
            seen = (idx >= measured[0]) & (idx <= measured[-1]) if len(measured) else np.zeros(len(idx), bool)
            m["seen_fraction"] = float(seen.mean())
            if seen.any():
                m["t_err_seen_cm"] = 100 * float(np.sqrt(np.mean(np.sum(err[seen] ** 2, axis=1))))
            T_fix = T_world_slam_true @ np.linalg.inv(registration.T_world_slam)
            p_track = p @ T_fix[:3, :3].T + T_fix[:3, 3]
            m["t_err_tracking_cm"] = 100 * float(np.sqrt(np.mean(np.sum((p_track - tip_true) ** 2, axis=1))))
            m["registration_at_element_cm"] = 100 * float(np.linalg.norm(T_fix[:3, :3] @ centroid + T_fix[:3, 3]
                                                                      - centroid))
            if res.joint is None:
                raise TrackingError(res.joint_error)
            _fill_axis(m, res.joint.type, res.joint.axis_direction, res.joint.axis_point, joint, centroid)
        except ArtisgError as exc:
            m["error"] = f"{type(exc).__name__}: {exc}"
        out["artisg"] = m
    if "surface_flow" in methods:
        m = {"type_ok": False, "t_err_cm": math.nan, "theta_err_deg": math.nan, "d_err_cm": math.nan, "error": None}
        try:
            if registration is None:
                from artisg.registration import register_demo

                registration = register_demo(demo, T_world_anchor)
            est = estimate_from_surface_flow(demo, rng=np.random.default_rng(seed), p1_slam=p1_slam)
            R, t = registration.T_world_slam[:3, :3], registration.T_world_slam[:3, 3]
            _fill_axis(m, est.type, R @ est.axis_direction, R @ est.axis_point + t, joint, centroid)
        except ArtisgError as exc:
            m["error"] = f"{type(exc).__name__}: {exc}"
        out["surface_flow"] = m
    return out


def slam_errors(demo, truth_frames: list[dict], stored: np.ndarray, T_world_slam_true: np.ndarray) -> np.ndarray:
    """(M, 3) [m]: for each of ``truth_frames`` (their demo frame indices ``stored``) the tip's displacement by
    the error of the reported camera pose: E = T_world_cam_reported T_world_cam_true^-1 applied to the true
    tip, the reported pose taken to the world with the true SLAM-to-world transform. Evaluator-only (reads truth)."""
    from scipy.spatial.transform import Rotation

    T_slam_cam = demo.T_world_cam  # (N, 4, 4), built per access
    err = np.zeros((len(truth_frames), 3))
    for i, (f, k) in enumerate(zip(truth_frames, stored)):
        T_true = np.eye(4)
        T_true[:3, :3] = Rotation.from_quat(f["T_world_cam"]["q_xyzw"]).as_matrix()
        T_true[:3, 3] = f["T_world_cam"]["p"]
        E = T_world_slam_true @ T_slam_cam[k] @ np.linalg.inv(T_true)
        p = np.asarray(f["T_world_tip"]["p"], float)
        err[i] = E[:3, :3] @ p + E[:3, 3] - p
    return err


def _rms(vectors: np.ndarray) -> float:
    """RMS norm of vectors (M, 3); NaN without any."""
    return float(np.sqrt(np.mean(np.sum(vectors ** 2, axis=1)))) if len(vectors) else math.nan


def slam_floor(demo, truth_frames: list[dict], stored: np.ndarray, T_world_slam_true: np.ndarray) -> float:
    """RMS [m] of `slam_errors` (NaN without frames)."""
    return _rms(slam_errors(demo, truth_frames, stored, T_world_slam_true))


def slam_drift_floor(errors: np.ndarray, t: np.ndarray, window_s: float = DRIFT_WINDOW_S) -> float:
    """RMS [m] of the camera-pose tip errors (M, 3) [m] at times t (M,) [s], each first averaged over the
    frames within window_s / 2 of it: the white per-frame jitter averages out, the drift (a random walk
    with the distance walked) stays (NaN without frames)."""
    if len(errors) == 0:
        return math.nan
    t = np.asarray(t, float)
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    c = np.concatenate([np.zeros((1, 3)), np.cumsum(errors, axis=0)])
    return _rms((c[hi] - c[lo]) / (hi - lo)[:, None])


def _fill_axis(m: dict, est_type: str, direction, point, joint: dict, centroid) -> None:
    m["type_ok"] = est_type == joint["type"]
    theta, d = axis_errors(direction, point, joint["direction_world"], joint["point_world"], centroid)
    m["theta_err_deg"] = theta
    if joint["type"] == "revolute":
        m["d_err_cm"] = 100 * d


def _job(args) -> tuple[int, str, dict]:
    case, condition, work_dir, methods, seed_base = args
    demo_dir, truth_path = render_case(case, condition, Path(work_dir), seed_base=seed_base)
    return case.index, condition, score_case(demo_dir, truth_path, methods, seed=case.index)


def _mean(values) -> float | None:
    v = np.array([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    return None if len(v) == 0 else round(float(v.mean()), 4)


def _summarise(rows: list[tuple[TrackingCase, dict]], method: str) -> dict:
    summary: dict = {}
    for jtype in JOINT_TYPES:
        ms = [r[method] for c, r in rows if c.joint_type == jtype and method in r]
        keys = ["t_err_cm", "theta_err_deg"] + (["d_err_cm"] if jtype == "revolute" else [])
        if method == "artisg":
            keys += ["t_err_seen_cm", "seen_fraction", "t_err_shape_cm", "t_err_tracking_cm",
                     "registration_at_element_cm", "t_err_slam_floor_cm", "t_err_slam_drift_cm"]
        entry = {k: _mean(m.get(k) for m in ms) for k in keys}
        entry["theta_err_deg_max"] = None if not ms else _max(m["theta_err_deg"] for m in ms)
        entry["n"] = len(ms)
        entry["failed"] = sum(m["error"] is not None for m in ms)
        summary[jtype] = entry
    all_ms = [r[method] for _, r in rows if method in r]
    summary["type_accuracy"] = round(sum(m["type_ok"] for m in all_ms) / max(len(all_ms), 1), 4)
    return summary


def _max(values) -> float | None:
    v = [x for x in values if np.isfinite(x)]
    return round(float(max(v)), 4) if v else None


def run_tracking_suite(n_per_type: int = 20, *, n_fault_per_type: int = 10, methods: Sequence[str] = METHODS,
                       views: Sequence[str] = VIEWS, work_dir: str | os.PathLike | None = None, workers: int = 1,
                       seed: int = 0, progress: bool = True) -> dict:
    """Render (or reuse), track and score the benchmark; the report document (see `tracking_table`).

    `n_fault_per_type` cases per joint type (the first of each type) are also demonstrated
    with all three faults (0 = no fault set). `workers` processes render and score in parallel.
    `seed` picks the case set: other scenes (`tracking_cases`) and other people's demonstrations
    (DEMO_SEED_BASE + seed); 0 is the set the benchmark's figures and the tracker's tuning used.
    """
    for m in methods:
        if m not in METHODS:
            raise InputError(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
    for v in views:
        if v not in VIEWS:
            raise InputError(f"unknown view {v!r}; choose from {', '.join(VIEWS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be an integer >= 1, got {workers!r}")
    if not 0 <= n_fault_per_type <= n_per_type:
        raise InputError(f"fault cases per type must be in 0..{n_per_type}, got {n_fault_per_type}")
    cases = tracking_cases(n_per_type, seed)
    seed_base = DEMO_SEED_BASE + seed
    scratch = contextlib.ExitStack()  # a scratch folder (work_dir None) goes in the finally, also on KeyboardInterrupt
    results: dict[tuple[int, str], dict] = {}
    try:
        if work_dir is None:
            work_dir = scratch.enter_context(scratch_dir(name="artisg-eval-tracking"))
        work = Path(work_dir)
        work.mkdir(parents=True, exist_ok=True)
        jobs = [(c, v, str(work), tuple(methods), seed_base) for v in views for c in cases]
        fault_cases = [c for t in JOINT_TYPES for c in [c for c in cases if c.joint_type == t][:n_fault_per_type]]
        jobs += [(c, FAULT_SET, str(work), tuple(methods), seed_base) for c in fault_cases]
        if workers == 1:
            it = map(_job, jobs)
            for index, condition, scores in progress_bar(it, total=len(jobs), label="eval tracking", enabled=progress):
                results[(index, condition)] = scores
        else:
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                it = pool.map(_job, jobs)
                for index, condition, scores in progress_bar(it, total=len(jobs), label="eval tracking",
                                                             enabled=progress):
                    results[(index, condition)] = scores
    finally:
        scratch.close()
    by_index = {c.index: c for c in cases}
    conditions = [*views] + ([FAULT_SET] if fault_cases else [])
    report = {"settings": {"seed": seed, "n_per_type": n_per_type, "n_fault_per_type": len(fault_cases) // len(JOINT_TYPES),
                           "views": list(views), "methods": list(methods),
                           "faults": "hide-sphere 1 s + drop 10 % + SLAM jump 2 cm (dynamic view)",
                           "kinds": {t: sorted({c.object_kind for c in cases if c.joint_type == t})
                                     for t in JOINT_TYPES}},
              "methods": {}, "cases": []}
    for method in methods:
        report["methods"][method] = {
            cond: _summarise([(by_index[i], r) for (i, c), r in sorted(results.items()) if c == cond], method)
            for cond in conditions}
    for (i, cond), r in sorted(results.items()):
        report["cases"].append({**asdict(by_index[i]), "condition": cond, "scores": _clean(r)})
    report["paper"] = {"artisg": {"dynamic": PAPER_DYNAMIC}}
    return report


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, float):
        return None if not math.isfinite(x) else round(x, 5)
    return x


def tracking_table(report: dict) -> str:
    """The report as a text table (cm, deg, %) beside the paper's dynamic-view row."""
    lines = [f"{'method':14s} {'condition':15s} {'P T_err':>8s} {'P theta':>8s} {'R T_err':>8s} {'R theta':>8s} "
             f"{'R d_err':>8s} {'type %':>7s}  (cm, deg)"]

    def f(v):
        return f"{v:8.3f}" if v is not None else f"{'-':>8s}"

    for method, conds in report["methods"].items():
        for cond, s in conds.items():
            p, r = s["prismatic"], s["revolute"]
            lines.append(f"{method:14s} {cond:15s} {f(p['t_err_cm'])} {f(p['theta_err_deg'])} {f(r['t_err_cm'])} "
                         f"{f(r['theta_err_deg'])} {f(r.get('d_err_cm'))} {100 * s['type_accuracy']:7.1f}")
    pp, pr = PAPER_DYNAMIC["prismatic"], PAPER_DYNAMIC["revolute"]
    lines.append(f"{'paper ArtiSG':14s} {'dynamic':15s} {f(pp['t_err_cm'])} {f(pp['theta_err_deg'])} "
                 f"{f(pr['t_err_cm'])} {f(pr['theta_err_deg'])} {f(pr['d_err_cm'])} {'-':>7s}")
    if "artisg" in report["methods"]:
        for key, what in (("t_err_seen_cm", "over the span the camera saw"),
                          ("t_err_tracking_cm", "true SLAM-to-world registration"),
                          ("t_err_shape_cm", "mean offset removed (path shape)"),
                          ("t_err_slam_floor_cm", "SLAM camera-pose error alone (floor)"),
                          ("t_err_slam_drift_cm", "its drift, jitter averaged over 0.5 s")):
            lines.append(f"artisg T_err, {what}, P / R [cm]: " + ", ".join(
                f"{cond} {f(s['prismatic'][key]).strip()} / {f(s['revolute'][key]).strip()}"
                for cond, s in report["methods"]["artisg"].items()))
    return "\n".join(lines)
