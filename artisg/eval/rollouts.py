"""Rollouts: randomised single-object scenes, each method opening the same element; success rates with intervals.

A case is one seeded kitchen, pantry or tabletop scene, one element in it that opens a door,
drawer or lid, and the target text (its object's label). Per case the memory is built once
(scan, graph, one demonstration of that element, refinement) and every method plans from it,
for the same element (the evaluator names it: rollouts measure how the element is opened;
retrieval is measured by Table I's R@k): "memory" follows the demonstration, "static" the articulation guessed from
appearance (artisg.baselines.static_inference), "pull" pulls straight back. All methods are
held to the same target opening: the one the demonstration showed.

Case set S (``--seed S``) draws its scenes from its own block of scene seeds,
[SCENE_SEEDS_PER_SET * S, SCENE_SEEDS_PER_SET * S + SCENE_SEEDS_PER_SET - 1]; every seeded draw
of a case (the scan, the demonstration, the executor's) is seeded by its scene seed, so a new set
also draws other demonstrations. Set 0 is the development set.

The paper's deceptive cases (Fig. 6) are in every case set of 3 or more: a microwave with no
visible handle (its door is pulled at the edge), a flip-down box that looks like a drawer, and a
cabinet with a knob, which does not show on which side the door hinges.
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from typing import Sequence

import numpy as np

from artisg.errors import ArtisgError, InputError
from artisg.progress import progress as progress_bar

KINDS = ("cabinet", "drawer", "microwave", "refrigerator", "dishwasher", "flip_box", "wall_cabinet",
         "sliding_door", "stove")
METHODS = ("memory", "static", "pull")
DECEPTIVE = {"microwave": "no visible handle", "flip_box": "looks like a drawer",
             "cabinet_knob": "a knob does not show the hinge side"}
TURN_IN_PLACE_M = 0.05  # an element this close to its joint axis turns in place (a stove knob): not a case
SCAN_FRAMES = 80
SCENE_FAMILIES = ("kitchen", "pantry", "tabletop")
MAX_SEED_TRIES = 50
# Scene seeds of one case set: set S draws from [1000 S, 1000 S + 999] (set 0: seeds 0..999, the development range
# rollouts always drew from; 100 cases search about 40 scenes, so a set holds thousands of cases).
SCENE_SEEDS_PER_SET = 1000
# The largest case set: its last scene seed, 1000 S + 999, stays within scene seeds' 0..2**32-1.
MAX_CASE_SET_SEED = 2**32 // SCENE_SEEDS_PER_SET - 1
Z95 = 1.959964


@dataclass(frozen=True)
class RolloutCase:
    """One case: scene family and seed, the element to open, its object's kind, and the text that asks for it."""

    index: int
    family: str
    seed: int
    element_id: str
    kind: str
    element_label: str
    target: str
    deceptive: str | None

    @property
    def group(self) -> str:
        """The kind, with knob-opened cabinets apart ("cabinet_knob")."""
        return group(self.kind, self.element_label)


def openers(scene) -> list[tuple]:
    """(object, element) of the scene's elements that open a door, drawer or lid (not a knob turning in place,
    not a button), in scene order: the rollouts' cases and the scene sequences' steps."""
    out = []
    for obj in scene.truth.objects:
        joints = {j.name: j for j in obj.joints}
        for e in obj.elements:
            j = joints.get(e.joint)
            if j is None:
                continue
            if j.type == "revolute":
                r = np.asarray(e.grasp_point_world) - j.point_world
                if np.linalg.norm(r - j.direction_world * (r @ j.direction_world)) < TURN_IN_PLACE_M:
                    continue
            out.append((obj, e))
    return out


def group(kind: str, label: str) -> str:
    """The kind of a case or step as the figures group it: cabinets opened by a knob apart ("cabinet_knob")."""
    return "cabinet_knob" if kind == "cabinet" and label == "knob" else kind


def rollout_cases(n: int, seed: int = 0) -> list[RolloutCase]:
    """`n` seeded cases from kitchen, pantry and tabletop scenes, cycling through the kinds (a shuffled
    order, the deceptive ones first); each case is one element of one scene.

    Case set `seed` (S) draws its scene seeds from its block (`scene_seed_block`): from a seeded
    start in the block upwards, wrapping round to the block's first seed; a set that needs more
    scenes than its block holds raises InputError. Set 0 is the set rollouts always drew (the same
    cases while they fit in seeds 0..999, i.e. up to about two thousand). The demonstrations
    shift with the scenes: run_case seeds build_memory (scan and demonstration draws) and the
    executor with the case's scene seed."""
    from artisg.sim.scene import build_scene

    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"number of rollouts must be an integer >= 1, got {n!r}")
    first, last = scene_seed_block(seed)
    rng = np.random.default_rng(seed)
    others = [k for k in KINDS if k not in ("microwave", "flip_box")]
    order = ["microwave", "flip_box", "cabinet_knob"] + [str(k) for k in rng.permutation(others)]
    pool: dict[str, list[tuple]] = {}
    used: set[tuple] = set()
    cases: list[RolloutCase] = []
    start = int(rng.integers(0, SCENE_SEEDS_PER_SET))  # the first scene searched: first + start
    searched = 0  # scene seeds of the block searched so far
    i = 0
    while len(cases) < n:
        kind_group = order[i % len(order)]
        tries = 0
        while not [c for c in pool.get(kind_group, []) if c[:3] not in used]:
            if tries == MAX_SEED_TRIES:
                raise InputError(f"no {kind_group} case in {MAX_SEED_TRIES} more scene seeds")
            if searched == SCENE_SEEDS_PER_SET:
                raise InputError(f"case set {seed} ran out of scene seeds: {n} cases need more than its "
                                 f"{first}..{last} hold (no {kind_group} case left); ask for fewer")
            scene_seed = first + (start + searched) % SCENE_SEEDS_PER_SET
            family = SCENE_FAMILIES[scene_seed % len(SCENE_FAMILIES)]
            for obj, e in openers(build_scene(family, seed=scene_seed)):
                pool.setdefault(group(obj.kind, e.label), []).append((family, scene_seed, e.id, obj.kind, e.label,
                                                                        obj.label))
            searched += 1
            tries += 1
        options = [c for c in pool[kind_group] if c[:3] not in used]
        family, sseed, eid, kind, label, obj_label = options[int(rng.integers(len(options)))]
        used.add((family, sseed, eid))
        cases.append(RolloutCase(len(cases), family, sseed, eid, kind, label, obj_label, DECEPTIVE.get(kind_group)))
        i += 1
    return cases


def scene_seed_block(seed: int) -> tuple[int, int]:
    """The first and last scene seed case set `seed` draws from: SCENE_SEEDS_PER_SET * seed and the block's end."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_CASE_SET_SEED:
        raise InputError(f"the case-set seed must be an integer in 0..{MAX_CASE_SET_SEED}, got {seed!r}")
    first = int(seed) * SCENE_SEEDS_PER_SET
    return first, first + SCENE_SEEDS_PER_SET - 1


def run_case(case: RolloutCase, methods: Sequence[str] = METHODS, scan_frames: int = SCAN_FRAMES) -> dict:
    """Build the case's memory (scan, graph, one demonstration of the element, refinement), run every method
    on the same element and task; {"case", "opening_target", "methods": {name: OpenResult dict}}.

    The element each method acts on is the graph's node for the case's true element: for "memory"
    the demonstrated node nearest to it, for "static" and "pull" the nearest node the scan showed
    (within MATCH_DISTANCE_M; none: the method has nothing to act on). The task opening is the
    demonstrated one; generated paths are told the grasp-point travel it means.
    """
    from artisg.eval.open_eval import MATCH_DISTANCE_M, grasp_travel_m, run_open, task_opening
    from artisg.sim.memory_builder import build_memory
    from artisg.sim.scene import build_scene

    scene = build_scene(case.family, seed=case.seed)
    truth = {e.id: e for e in scene.truth.elements}[case.element_id]
    joint = {j.name: j for j in scene.truth.joints}[truth.joint]
    out: dict = {"case": asdict(case) | {"group": case.group}, "methods": {}}
    try:
        # work_dir None: build_memory's scratch folder, removed afterwards and swept if a killed run left it
        built = build_memory(scene, seed=case.seed, n_frames=scan_frames, elements=[case.element_id],
                             progress=False)
    except ArtisgError as exc:
        out["memory_error"] = f"{type(exc).__name__}: {exc}"
        for m in methods:
            out["methods"][m] = {"success": False, "reason": f"memory: {exc}"}
        return out
    graph = built.graph

    def nearest(elements):
        els = [el for el in elements if np.linalg.norm(el.centroid - truth.grasp_point_world) < MATCH_DISTANCE_M]
        return min(els, key=lambda el: float(np.linalg.norm(el.centroid - truth.grasp_point_world)), default=None)

    demonstrated = nearest([el for el in graph.elements.values() if el.trajectory is not None])
    seen = nearest([el for el in graph.elements.values() if el.source == "seen"])
    target_opening = task_opening(demonstrated, joint)
    out["opening_target"] = target_opening
    out["elements"] = {"memory": None if demonstrated is None else demonstrated.id,
                       "seen": None if seen is None else seen.id}
    travel = grasp_travel_m(truth, joint, target_opening)
    for m in methods:
        node = demonstrated if m == "memory" else seen
        if node is None:
            what = "no demonstrated element" if m == "memory" else "the scan shows no element"
            out["methods"][m] = {"success": False, "reason": f"{what} at {case.element_id}"}
            continue
        try:
            r = run_open(scene, graph, case.target, method=m, seed=case.seed, intended_element=truth,
                         opening_target=target_opening, element_id=node.id,
                         travel_m=None if m == "memory" else travel)
            out["methods"][m] = r.as_dict()
        except ArtisgError as exc:
            out["methods"][m] = {"success": False, "reason": f"{type(exc).__name__}: {exc}"}
    return out


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + Z95 ** 2 / n
    centre = (p + Z95 ** 2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95 ** 2 / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def _rate(results: list[dict]) -> dict:
    n = len(results)
    s = sum(bool(r.get("success")) for r in results)
    lo, hi = wilson_interval(s, n)
    return {"n": n, "successes": s, "success_rate": round(s / n, 4) if n else None, "ci95": [round(lo, 4), round(hi, 4)]}


def run_rollouts(n: int, *, methods: Sequence[str] = METHODS, seed: int = 0, workers: int = 1,
                 scan_frames: int = SCAN_FRAMES, progress: bool = True) -> dict:
    """Run `n` cases of case set `seed` (rollout_cases); {"settings", "methods": {name: {"n", "successes",
    "success_rate", "ci95", "by_kind"}}, "cases"}; settings' "scene_seed_block" is the set's [first, last] scene seed."""
    for m in methods:
        if m not in METHODS:
            raise InputError(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be an integer >= 1, got {workers!r}")
    cases = rollout_cases(n, seed)
    args = [(c, tuple(methods), scan_frames) for c in cases]
    rows: list[dict] = []
    if workers == 1:
        it = (run_case(*a) for a in args)
        rows = list(progress_bar(it, total=len(args), label="rollouts", enabled=progress))
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            it = pool.map(_run_case_args, args)
            rows = list(progress_bar(it, total=len(args), label="rollouts", enabled=progress))
    report = {"settings": {"n": n, "seed": seed, "scene_seed_block": list(scene_seed_block(seed)),
                           "methods": list(methods), "scan_frames": scan_frames,
                           "success": "the joint reaches 80 % of the demonstrated opening"},
              "methods": {}, "cases": rows}
    for m in methods:
        results = [r["methods"][m] for r in rows]
        entry = _rate(results)
        groups = sorted({r["case"]["group"] for r in rows})
        entry["by_kind"] = {g: _rate([r["methods"][m] for r in rows if r["case"]["group"] == g]) for g in groups}
        entry["deceptive"] = _rate([r["methods"][m] for r in rows if r["case"]["deceptive"]])
        report["methods"][m] = entry
    return report


def _run_case_args(a) -> dict:
    return run_case(*a)


def rollouts_table(report: dict) -> str:
    """Success rate per method and kind, with 95 % intervals."""
    methods = list(report["methods"])
    groups = sorted({g for m in methods for g in report["methods"][m]["by_kind"]})
    lines = [f"{'kind':16s} " + " ".join(f"{m:>22s}" for m in methods)]

    def cell(e):
        if not e["n"]:
            return f"{'-':>22s}"
        return f"{e['successes']:3d}/{e['n']:<3d} {100 * e['success_rate']:5.1f} % [{100 * e['ci95'][0]:3.0f}-{100 * e['ci95'][1]:3.0f}]"

    for g in groups:
        tag = " *" if g in DECEPTIVE else ""
        lines.append(f"{g + tag:16s} " + " ".join(cell(report["methods"][m]["by_kind"][g]) for m in methods))
    lines.append(f"{'deceptive *':16s} " + " ".join(cell(report["methods"][m]["deceptive"]) for m in methods))
    lines.append(f"{'all':16s} " + " ".join(cell(report["methods"][m]) for m in methods))
    return "\n".join(lines)
