"""Sequential tasks in one scene: open every articulated element of a room one after another, each left open.

A household robot opens the fridge, then the freezer drawer beside it with the fridge door still open. Per
scene (a seeded kitchen or pantry) the memory is built once with every element that opens a door, drawer or
lid demonstrated (artisg.sim.memory_builder.build_memory), a seeded random order of those elements is drawn,
and the robot opens each in turn in one persistent simulated room: each run starts with the scene's joints
where the earlier runs left them (the simulator's state, ``run_open(scene_joints=...)``). The executor learns
what stands open only through the memory: after each run the opening it measured from its own joints
(executor.opened_parts.measured_opening) is written as that element's joint state, and the next plan sees
the room through executor.opened_parts (the moving parts cut out of the scanned collision world where they
were and marked where they stand).

Success of one step is run_open's (the joint reached 80 % of the demonstrated opening without a reflex), and no
other part of the room moved by more than DISTURB_SHARE of its range (the simulated lift column shuts an open
door standing where the base was placed without any reflex: the arm never feels it). The report gives it per
position in the sequence, per kind and overall, with 95 % Wilson intervals.

Case set S (``seed``) draws scene seeds from its block 1000 S .. 1000 S + 999 as the rollouts do
(artisg.eval.rollouts.scene_seed_block): scene k of the run is family ``families[k % len(families)]`` at scene
seed 1000 S + k; set 0 is the development set (seeds from 0 up). The order, the scan, the demonstrations and
the executor are seeded by the scene seed.
"""

from __future__ import annotations

import copy
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from typing import Sequence

import numpy as np

from artisg.errors import ArtisgError, InputError
from artisg.eval.rollouts import SCENE_SEEDS_PER_SET, group, openers, scene_seed_block, wilson_interval
from artisg.progress import progress as progress_bar

DEFAULT_FAMILIES = ("kitchen", "pantry")
FAMILIES = ("kitchen", "pantry", "tabletop")
SCAN_FRAMES = 80  # as the rollouts' memories
ORDER_RNG_TAG = 0x5E0  # the order's random stream: (tag, scene seed)
METHOD = "memory"
# A run that moves another part of the room by more than this share of its joint's range knocked it (the lift
# column of a base placed in an open door's way shuts it without a reflex: the arm never feels it): not a success.
DISTURB_SHARE = 0.05
# How a scene's order is run: "aware" (the memory told what stands open, each run in the room the earlier ones
# left), and for comparison "blind" (the same room, the memory never told: the executor before joint states) and
# "alone" (each element from the closed room, as a rollout case: what the element costs by itself).
MODES = ("aware", "blind", "alone")


@dataclass(frozen=True)
class SequenceCase:
    """One scene of a run: its family and seed, and the true element ids in the order they are opened."""

    index: int
    family: str
    seed: int
    order: tuple[str, ...]


def sequence_cases(n_scenes: int, families: Sequence[str] = DEFAULT_FAMILIES, seed: int = 0) -> list[SequenceCase]:
    """`n_scenes` scenes of case set `seed` (module doc), each with its seeded order of openers."""
    from artisg.sim.scene import build_scene

    if isinstance(n_scenes, bool) or not isinstance(n_scenes, int) or not 1 <= n_scenes <= SCENE_SEEDS_PER_SET:
        raise InputError(f"the number of scenes must be an integer in 1..{SCENE_SEEDS_PER_SET}, got {n_scenes!r}")
    families = list(families)
    bad = [f for f in families if f not in FAMILIES]
    if bad or not families:
        raise InputError(f"--scenes: unknown {', '.join(map(repr, bad)) or '(none given)'}; choose from "
                         f"{', '.join(FAMILIES)}")
    first, _ = scene_seed_block(seed)
    cases = []
    for k in range(n_scenes):
        family, scene_seed = families[k % len(families)], first + k
        ids = [e.id for _, e in openers(build_scene(family, seed=scene_seed))]
        order = [ids[i] for i in np.random.default_rng([ORDER_RNG_TAG, scene_seed]).permutation(len(ids))]
        cases.append(SequenceCase(k, family, scene_seed, tuple(order)))
    return cases


def _say(text: str, enabled: bool) -> None:
    if enabled:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()


def build_scene_memory(case: SequenceCase, *, scan_frames: int = SCAN_FRAMES, demo_fps: float | None = None,
                       max_elements: int | None = None):
    """The memory of the case's scene with the first `max_elements` (None: all) of its order demonstrated: scan
    (`scan_frames`), graph, one demonstration each (at `demo_fps`, None: the demonstrator's), refinement."""
    from artisg.sim.demonstrator import DEFAULT_FPS
    from artisg.sim.memory_builder import build_memory
    from artisg.sim.scene import build_scene

    order = list(case.order if max_elements is None else case.order[:max_elements])
    return build_memory(build_scene(case.family, seed=case.seed), seed=case.seed, n_frames=scan_frames,
                        elements=order, demo_fps=DEFAULT_FPS if demo_fps is None else demo_fps, progress=False).graph


def run_sequence(case: SequenceCase, *, scan_frames: int = SCAN_FRAMES, demo_fps: float | None = None,
                 max_elements: int | None = None, memory=None, mode: str = "aware", log: bool = False) -> dict:
    """Build the scene's memory (every opener demonstrated), then open the first `max_elements` (None: all) of
    the case's order in turn in one simulated room (module doc). {"case", "steps": [...], "memory_error"?}.
    `memory`: the scene's memory already built so (build_scene_memory; a SceneGraph, changed in place: its joint
    states); None: built here with `scan_frames` scan frames and demonstrations at `demo_fps`.
    `mode` (MODES): "aware" as above; "blind": the executor as before joint states, the memory never told what stands
    open (each step's measured joint_state is reported, not written), plans see the room as scanned, the simulated
    room is the same; "alone": as blind, but every step starts from the closed room.

    Each step: position (1-based), element (true id), kind, node (the memory's element), success, reason,
    opening_fraction (the simulator's, the score), joint_state (what the executor measured and the memory now
    holds, or None where it held nothing), open_before (the true elements the simulator had open, > 2 % of
    their range, when the step started), believed_open (those the memory said were open) and swing_blocked_by
    ([element, opening] the memory says the target's own part meets on its way open: opened_parts.swing_conflicts),
    disturbed ({scene joint: [before, after]} the run moved by more than DISTURB_SHARE of its range: such a step is
    no success, whatever the target reached) and room_after (every scene joint where the run left it).
    """
    from artisg.eval.open_eval import MATCH_DISTANCE_M, run_open, task_opening
    from artisg.sim.scene import build_scene
    from executor.opened_parts import as_scanned, measured_opening, record_joint_state, swing_conflicts
    from robots.panda import load_pinocchio

    if mode not in MODES:
        raise InputError(f"unknown sequence mode {mode!r}; choose from {', '.join(MODES)}")
    blind = mode != "aware"
    t0 = time.perf_counter()
    scene = build_scene(case.family, seed=case.seed)
    truth = {e.id: e for e in scene.truth.elements}
    objects = {o.id: o for o in scene.truth.objects}
    joints = {j.name: j for j in scene.truth.joints}
    order = list(case.order if max_elements is None else case.order[:max_elements])
    out: dict = {"case": asdict(case) | {"order": order}, "steps": []}
    where = f"{case.family} seed {case.seed}"
    if not order:
        return out
    if memory is None:
        _say(f"{where}: building the memory ({len(order)} demonstrations)", log)
        try:
            memory = build_scene_memory(case, scan_frames=scan_frames, demo_fps=demo_fps, max_elements=max_elements)
        except ArtisgError as exc:
            out["memory_error"] = f"{type(exc).__name__}: {exc}"
            for k, eid in enumerate(order):
                obj = objects[truth[eid].object_id]
                out["steps"].append({"position": k + 1, "element": eid, "kind": group(obj.kind, truth[eid].label),
                                     "success": False, "reason": f"memory: {exc}"})
            return out
    out["timings_s"] = {"memory": round(time.perf_counter() - t0, 1)}
    sim_joints: dict[str, float] = {}  # the simulator's room, carried from run to run
    pin = load_pinocchio()
    node_of: dict[str, str] = {}
    for k, eid in enumerate(order):
        if mode == "alone":  # every element from the closed room
            sim_joints = {}
        el_truth = truth[eid]
        obj = objects[el_truth.object_id]
        joint = joints[el_truth.joint]
        step = {"position": k + 1, "element": eid, "kind": group(obj.kind, el_truth.label), "node": None,
                "open_before": sorted(e for e, n in node_of.items() if _open_share(sim_joints, joints[truth[e].joint])
                                      > 0.02),
                "believed_open": sorted(e for e, n in node_of.items() if memory.elements[n].joint_state > 0)}
        demonstrated = [el for el in memory.elements.values() if el.trajectory is not None
                        and np.linalg.norm(el.centroid - el_truth.grasp_point_world) < MATCH_DISTANCE_M]
        node = min(demonstrated, key=lambda el: float(np.linalg.norm(el.centroid - el_truth.grasp_point_world)),
                   default=None)
        if node is None:
            step.update(success=False, reason=f"no demonstrated element at {eid}")
            out["steps"].append(step)
            _say(f"{where}: {k + 1}/{len(order)} {eid}: FAILED ({step['reason']})", log)
            continue
        step["node"] = node.id
        # What the memory says the target's own part would run into on its way open (none blind: it knows nothing).
        owner = {n: e for e, n in node_of.items()}
        step["swing_blocked_by"] = [[owner.get(n, n), round(t, 3)] for n, t in swing_conflicts(memory, node.id)]
        t1 = time.perf_counter()
        before = dict(sim_joints)
        # Aware, the planner plans round what the memory's joint states say stands open (executor.opened_parts, the
        # target excepted); blind, it plans on the memory as scanned.
        plan_graph = as_scanned(memory) if blind else memory
        believed = sum(el.joint_state > 0 and el.articulation is not None for el in memory.elements.values()
                       if el.id != node.id)
        try:
            r = run_open(scene, plan_graph, obj.label, method=METHOD, seed=case.seed, intended_element=el_truth,
                         opening_target=task_opening(node, joint), element_id=node.id, scene_joints=sim_joints)
        except ArtisgError as exc:
            step.update(success=False, reason=f"{type(exc).__name__}: {exc}")
            out["steps"].append(step)
            continue
        d = r.as_dict()
        step.update({key: d[key] for key in ("success", "reason", "opening", "opening_target", "opening_fraction",
                                             "peak_force_n", "stances", "grip_roll_deg", "contacts")})
        step["disturbed"] = _disturbed(joints, before, sim_joints, joint.name)
        if step["disturbed"] and step["success"]:
            step["success"] = False
            step["reason"] = "moved other parts of the room: " + ", ".join(
                f"{name} {a:.3f} -> {b:.3f}" for name, (a, b) in step["disturbed"].items())
        step["room_after"] = {name: round(v, 4) for name, v in sim_joints.items()}
        step["timings_s"] = {"plan": round(d["timings_s"].get("plan", 0.0), 2), "step": 0.0}
        measured = None if r.report is None or node.articulation is None else \
            measured_opening(r.report, node.articulation, pin)
        if measured is not None and not blind:
            measured = record_joint_state(memory, node.id, measured)
        step["joint_state"] = None if measured is None else round(measured, 4)
        node_of[eid] = node.id
        step["timings_s"]["step"] = round(time.perf_counter() - t1, 2)
        out["steps"].append(step)
        belief = mode if blind else f"{believed} open in the memory"
        why = "" if step["success"] else ": " + str(step["reason"])[:300]
        _say(f"{where}: {k + 1}/{len(order)} {eid}: {'success' if step['success'] else 'FAILED'} "
             f"({100 * (step['opening_fraction'] or 0):.0f} %, measured {step['joint_state']}, {belief}){why}", log)
    out["timings_s"]["total"] = round(time.perf_counter() - t0, 1)
    return out


def _disturbed(joints: dict, before: dict[str, float], after: dict[str, float], target: str) -> dict[str, list]:
    """The scene joints other than `target` that a run moved by more than DISTURB_SHARE of their range:
    {name: [before, after]} [rad or m] (a joint absent from a state stands closed)."""
    out = {}
    for name, j in joints.items():
        if name == target:
            continue
        lo, hi = j.range
        a, b = before.get(name, lo), after.get(name, lo)
        if abs(b - a) > DISTURB_SHARE * abs(hi - lo):
            out[name] = [round(a, 4), round(b, 4)]
    return out


def _open_share(sim_joints: dict[str, float], joint) -> float:
    """How far the simulator has `joint` (JointTruth) open, as a share of its range."""
    lo, hi = joint.range
    return 0.0 if joint.name not in sim_joints or hi == lo else (sim_joints[joint.name] - lo) / (hi - lo)


def _rate(steps: list[dict]) -> dict:
    n = len(steps)
    s = sum(bool(x.get("success")) for x in steps)
    lo, hi = wilson_interval(s, n)
    return {"n": n, "successes": s, "success_rate": round(s / n, 4) if n else None,
            "ci95": [round(lo, 4), round(hi, 4)]}


def command_line(families: Sequence[str], n_scenes: int, seed: int, workers: int, scan_frames: int,
                 demo_fps: float | None, max_elements: int | None, compare: Sequence[str] = (),
                 keep_memories: str | None = None) -> str:
    """The ``artisg eval scene`` command that reruns these settings."""
    parts = ["artisg eval scene --scenes", *families, f"--n-scenes {n_scenes} --seed {seed} --workers {workers}"]
    if scan_frames != SCAN_FRAMES:
        parts.append(f"--frames {scan_frames}")
    if demo_fps is not None:
        parts.append(f"--demo-fps {demo_fps:g}")
    if max_elements is not None:
        parts.append(f"--max-elements {max_elements}")
    if compare:
        parts += ["--compare", *compare]
    if keep_memories is not None:
        parts.append(f"--keep-memories {keep_memories}")
    return " ".join(parts)


def run_scene_sequences(n_scenes: int, *, families: Sequence[str] = DEFAULT_FAMILIES, seed: int = 0,
                        workers: int = 1, scan_frames: int = SCAN_FRAMES, demo_fps: float | None = None,
                        max_elements: int | None = None, compare: Sequence[str] = (), keep_memories=None,
                        progress: bool = True) -> dict:
    """Run the sequences of `n_scenes` scenes of case set `seed` (module doc). {"settings", "overall",
    "by_position": {"1": rate, ...}, "by_kind": {kind: rate}, "by_open_before": {"0", "1", "2", "3+": rate},
    "scenes": [run_sequence's], "command"}; a rate is {"n", "successes", "success_rate", "ci95"}.
    `compare`: modes ("blind", "alone": run_sequence) each scene's order also runs in, on the same memory; each
    one's figures under its name (overall, by_position, by_kind, by_open_before), its steps as each scene's
    entry of that name. `keep_memories`: an existing folder to save each scene's memory in (as built, closed),
    ``<family>-s<seed>.npz``, to rerun a step from; a memory already there is loaded instead of built (the caller
    vouches that it was built with the same frames, demonstration rate and elements)."""
    compare = tuple(compare)
    bad = [m for m in compare if m not in MODES[1:]]
    if bad:
        raise InputError(f"--compare: unknown {', '.join(map(repr, bad))}; choose from {', '.join(MODES[1:])}")
    if keep_memories is not None:
        from pathlib import Path

        if not Path(keep_memories).is_dir():
            raise InputError(f"--keep-memories {keep_memories} is not an existing folder")
        keep_memories = str(keep_memories)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers must be an integer >= 1, got {workers!r}")
    if max_elements is not None and (isinstance(max_elements, bool) or not isinstance(max_elements, int)
                                     or max_elements < 1):
        raise InputError(f"max_elements must be an integer >= 1 or None, got {max_elements!r}")
    cases = sequence_cases(n_scenes, families, seed)
    args = [(c, scan_frames, demo_fps, max_elements, progress, compare, keep_memories) for c in cases]
    if workers == 1:
        rows = list(progress_bar((_run_args(a) for a in args), total=len(args), label="scenes", enabled=progress))
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            rows = list(progress_bar(pool.map(_run_args, args), total=len(args), label="scenes", enabled=progress))
    report = {
        "settings": {"families": list(families), "n_scenes": n_scenes, "seed": seed,
                     "scene_seed_block": list(scene_seed_block(seed)), "workers": workers, "scan_frames": scan_frames,
                     "demo_fps": demo_fps, "max_elements": max_elements, "method": METHOD,
                     "compare": list(compare), "keep_memories": keep_memories,
                     "success": "the joint reaches 80 % of the demonstrated opening without a reflex, no other part "
                                "moved by more than 5 % of its range; every earlier one left open"},
        **_figures([s for r in rows for s in r["steps"]]),
        "scenes": rows,
        "command": command_line(families, n_scenes, seed, workers, scan_frames, demo_fps, max_elements, compare,
                                keep_memories),
    }
    for mode in compare:
        report[mode] = _figures([s for r in rows for s in r.get(mode, ())])
    return report


def _figures(steps: list[dict]) -> dict:
    """overall, by_position, by_kind, by_open_before of a run's steps."""
    positions = sorted({s["position"] for s in steps})
    bins = {"0": lambda n: n == 0, "1": lambda n: n == 1, "2": lambda n: n == 2, "3+": lambda n: n >= 3}
    return {
        "overall": _rate(steps),
        "by_position": {str(p): _rate([s for s in steps if s["position"] == p]) for p in positions},
        "by_kind": {k: _rate([s for s in steps if s["kind"] == k]) for k in sorted({s["kind"] for s in steps})},
        "by_open_before": {name: _rate([s for s in steps if test(len(s.get("open_before", ())))])
                           for name, test in bins.items()},
    }


def _run_args(a) -> dict:
    """One scene: its sequence, and the same order in each of the `compare` modes on the same memory."""
    case, scan_frames, demo_fps, max_elements, log, compare, keep_memories = a
    kw = dict(scan_frames=scan_frames, demo_fps=demo_fps, max_elements=max_elements, log=log)
    memory = None
    if compare or keep_memories is not None:
        from pathlib import Path

        from artisg.memory import load_graph, save_graph

        t0 = time.perf_counter()
        kept = None if keep_memories is None else Path(keep_memories) / f"{case.family}-s{case.seed}.npz"
        if kept is not None and kept.is_file():  # built before with these settings (the caller vouches)
            memory = load_graph(kept)
        else:
            try:
                memory = build_scene_memory(case, scan_frames=scan_frames, demo_fps=demo_fps,
                                            max_elements=max_elements)
            except ArtisgError:  # run_sequence builds it again and reports the failure per step
                memory = None
            if memory is not None and kept is not None:
                save_graph(memory, kept)
        built_s = time.perf_counter() - t0
    out = run_sequence(case, memory=None if memory is None else copy.deepcopy(memory), **kw)
    if memory is not None:
        out.setdefault("timings_s", {})["memory"] = round(built_s, 1)
        for mode in compare:
            out[mode] = run_sequence(case, memory=copy.deepcopy(memory), mode=mode, **kw)["steps"]
    return out


def sequence_table(report: dict) -> str:
    """Success per position, per kind, by how many stood open before, and overall, with 95 % intervals."""

    def cell(e):
        if not e["n"]:
            return f"{'-':>24s}"
        return (f"{e['successes']:3d}/{e['n']:<3d} {100 * e['success_rate']:5.1f} % "
                f"[{100 * e['ci95'][0]:3.0f}-{100 * e['ci95'][1]:3.0f}]")

    lines = [f"{'position':16s} {'success':>24s}"]
    lines += [f"{p:16s} {cell(e)}" for p, e in report["by_position"].items()]
    lines.append(f"{'kind':16s}")
    lines += [f"{k:16s} {cell(e)}" for k, e in report["by_kind"].items()]
    lines.append(f"{'open before':16s}")
    lines += [f"{k:16s} {cell(e)}" for k, e in report["by_open_before"].items()]
    lines.append(f"{'all':16s} {cell(report['overall'])}")
    notes = {"blind": "the same orders and rooms, the memory never told what stands open",
             "alone": "each element from the closed room"}
    for mode, note in notes.items():
        if mode in report:
            lines.append(f"{'all, ' + mode:16s} {cell(report[mode]['overall'])}   ({note})")
    lines.append(f"rerun: {report['command']}")
    return "\n".join(lines)


__all__ = ["DEFAULT_FAMILIES", "MODES", "SequenceCase", "build_scene_memory", "command_line", "openers", "run_scene_sequences", "run_sequence",
           "sequence_cases", "sequence_table"]
