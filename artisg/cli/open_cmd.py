"""``artisg open TARGET``: the robot opens what the target names, using the scene-graph memory, in simulation."""

from __future__ import annotations

import os
from pathlib import Path

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options
from artisg.errors import InputError, UnknownTargetError

METHODS = ("memory", "static", "pull")
DEFAULT_SCENE = "kitchen"
MEMORY_FRAMES = 120  # scan frames when `open` builds the memory itself


def add_parser(verbs) -> None:
    p = verbs.add_parser(
        "open", help="open the element a target names with the simulated Franka, using the graph memory",
        description="Retrieve TARGET from the memory (a graph file, or one built here: scan, graph, a "
                    "demonstration of the named object, refinement), place the Franka, retarget and time the "
                    "demonstrated path, validate it, execute it in MuJoCo and report whether the joint opened.")
    p.add_argument("target", help='what to open, e.g. "microwave", "open the fridge", "the left cabinet door"')
    p.add_argument("--scene", default=DEFAULT_SCENE, help=f"built-in scene to act in (default {DEFAULT_SCENE})")
    p.add_argument("--seed", type=arguments.seed, default=0, help="scene seed (default 0); also seeds the planner")
    p.add_argument("--graph", type=Path, default=None,
                   help="the memory file of that scene (artisg memory); default: build one (cached, see --rebuild)")
    p.add_argument("--method", choices=METHODS, default="memory",
                   help="memory: the demonstrated path; static: the articulation guessed from appearance; "
                        "pull: straight back from the handle")
    p.add_argument("--rebuild", action="store_true", help="build the memory again even if a cached one exists")
    p.add_argument("--save", action="store_true",
                   help="write the memory (--graph) back with the opened element's joint state: the opening the "
                        "robot measured with its own joints, also after a partial open (the next plan on it sees "
                        "the part open); without it the memory is not changed")
    p.add_argument("--json", action="store_true", help="print one JSON document and no progress")
    add_record_options(p)
    p.set_defaults(run=_open)


def memory_cache_dir() -> Path:
    """Where `open` keeps memories it built: $ARTISG_CACHE or $XDG_CACHE_HOME/artisg or ~/.cache/artisg."""
    root = os.environ.get("ARTISG_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "artisg")
    return Path(root) / "memory"


def _open(args) -> int:
    from artisg.cli.main import EXIT_OK, EXIT_TASK_FAILED, print_json

    if not args.target.strip():
        raise InputError("the target is empty; name what to open, e.g. \"microwave\"")
    if args.save and args.graph is None:
        raise InputError("--save writes the opened element's joint state into the memory given with --graph; without "
                         "--graph the memory is a cache built for one object: pass --graph MEMORY")
    from artisg.cli.query_cmd import check_target
    from artisg.cli.run_record import finish_run, open_run
    from artisg.eval.open_eval import run_open
    from artisg.memory import load_graph
    from artisg.query import graph_encoder_name
    from artisg.recording.execution import record_open
    from artisg.sim.scene import build_scene
    from executor.retrieve import cached_encoder

    # The target is checked against the memory, or the scene, before any planning or building.
    if args.graph is not None:
        graph = load_graph(args.graph)
        _check_graph_scene(graph, args)
        check_target(graph, args.target, cached_encoder(graph_encoder_name(graph)), where=str(args.graph))
        scene = build_scene(args.scene, seed=args.seed)
    else:
        scene = build_scene(args.scene, seed=args.seed)
        obj = scene_object(scene, args.target)
    run, rec = open_run(args, "open")
    progress = not args.json
    if args.graph is None:
        graph = _memory_for(scene, obj, args, progress)
    # The planner plans round what the memory's joint states say stands open (executor.opened_parts), the target
    # excepted; the recording shows the world it planned against.
    result = run_open(scene, graph, args.target, method=args.method, seed=args.seed, progress=progress)
    plan_graph = _as_planned(graph, args, result.element_id)
    doc = result.as_dict()
    if args.save:
        doc["memory"] = save_joint_state(graph, result, args.graph)
        if progress:
            import sys

            sys.stderr.write(f"memory: {doc['memory']['note']}\n")
    record_open(rec, result.plan, result.report, doc, graph=plan_graph)
    finish_run(run, doc, summary=f"{'success' if result.success else 'failed'}: {args.method} open {args.target!r}")
    if run is not None and progress:
        import sys

        sys.stderr.write(f"run: {run.path} (artisg review {run.path})\n")
    if args.json:
        print_json(doc)
    else:
        _print(result)
    return EXIT_OK if result.success else EXIT_TASK_FAILED


def _as_planned(graph, args, element_id):
    """The memory as the planner saw it, for the recording: what its joint states say stands open cut out of the
    collision world and marked where it stands (executor.opened_parts.with_opened_parts, as plan_open applies it:
    the same world, from its cache), the target's element `element_id` excepted (None: planning failed before
    the plan had one; the target is resolved here, if it can be). The memory itself is not changed."""
    from artisg.errors import ArtisgError
    from executor.opened_parts import with_opened_parts
    from executor.planner import resolve_element

    if not any(el.joint_state > 0 for el in graph.elements.values()):
        return graph
    if element_id is None:
        try:
            element_id = resolve_element(graph, args.target, method=args.method).element_id
        except ArtisgError:  # the plan reported it
            pass
    return with_opened_parts(graph, exclude=() if element_id is None else (element_id,))[0]


def save_joint_state(graph, result, path) -> dict:
    """After an open (successful or not): the opened element's joint state, the opening the executor measured
    from the arm's joints while it held the part (executor.opened_parts.measured_opening), written into
    `graph` and the memory saved atomically at `path`. {"saved": path or None, "element_id", "joint_state",
    "note"}: nothing is saved where nothing was executed, the hand never held the part, or the element has no
    articulation to measure along."""
    from artisg.memory import save_graph
    from executor.opened_parts import measured_opening, record_joint_state

    out = {"saved": None, "element_id": result.element_id, "joint_state": None}
    el = None if result.element_id is None else graph.elements.get(result.element_id)
    if result.report is None or el is None:
        return out | {"note": "unchanged: nothing was executed"}
    if el.articulation is None:
        return out | {"note": f"unchanged: element {el.id} has no articulation to measure its opening along"}
    measured = measured_opening(result.report, el.articulation)
    if measured is None:
        return out | {"note": f"unchanged: the hand never held element {el.id}"}
    value = record_joint_state(graph, el.id, measured)
    save_graph(graph, path)
    unit = "rad" if el.articulation.type == "revolute" else "m"
    return out | {"saved": str(path), "joint_state": value,
                  "note": f"saved {path}: element {el.id} stands {value:.3f} {unit} open"}


def _check_graph_scene(graph, args) -> None:
    src = graph.meta.get("scan_source") or {}
    name, seed = src.get("scene"), src.get("seed")
    if name is not None and (name != args.scene or (seed is not None and seed != args.seed)):
        raise InputError(f"{args.graph} is the memory of scene {name!r} seed {seed}, not of --scene {args.scene!r} "
                         f"--seed {args.seed}; pass the matching --scene/--seed")


def scene_object(scene, target: str):
    """The object of `scene` (truth) that `target` names, for the simulated person to demonstrate: the best
    match of the target's phrases (as artisg.query parses them) against the names each object's category goes
    by (artisg.features.object_text), with MiniLM and the planner's match threshold.

    Raises:
        UnknownTargetError: no object matches well enough.
        InputError: the scene has nothing to open, or the object named has nothing to open.
    """
    import numpy as np

    from artisg.features.node_text import object_text
    from artisg.query import parse_query
    from executor.retrieve import MATCH_THRESHOLD, cached_encoder

    openable = sorted({o.label for o in scene.truth.objects if any(e.joint for e in o.elements)})
    if not openable:
        raise InputError(f"scene {scene.name!r} has no articulated object to open")
    where = f"scene {scene.name!r} (seed {scene.truth.seed})"
    enc = cached_encoder("minilm")
    parsed = parse_query(target, sorted({e.label for e in scene.truth.elements}))
    phrases = [p for p in (parsed.text, parsed.object_term) if p]
    objects = list(scene.truth.objects)
    cos = (enc.encode(phrases) @ enc.encode([object_text(o) for o in objects]).T).max(axis=0)
    best = int(np.argmax(cos))
    obj, score, threshold = objects[best], float(cos[best]), MATCH_THRESHOLD["minilm"]
    if score < threshold:
        raise UnknownTargetError(
            f"{target!r} names nothing in {where}: the best match, the {obj.label} ({obj.id}), has cosine "
            f"{score:.2f} < {threshold:.2f}; objects that open: {', '.join(openable)}",
            target=target, best=obj.id, best_score=score, threshold=threshold)
    if not any(e.joint for e in obj.elements):
        raise InputError(f"{target!r} names the {obj.label} ({obj.id}) of {where}, which has nothing to open; "
                         f"objects that open: {', '.join(openable)}")
    return obj


def _memory_for(scene, obj, args, progress: bool):
    """The memory of `scene` with `obj` demonstrated: cached, or built (scan, graph, demos)."""
    import sys

    from artisg.memory import load_graph, save_graph
    from artisg.sim.memory_builder import build_memory

    cache = memory_cache_dir() / f"{args.scene}-s{args.seed}-{obj.id}.npz"
    if cache.is_file() and not args.rebuild:
        if progress:
            sys.stderr.write(f"memory: {cache} (cached; --rebuild to build it again)\n")
        return load_graph(cache)
    if progress:
        sys.stderr.write(f"memory: building it for {args.scene} seed {args.seed}: scan, graph, and a demonstration "
                         f"of the {obj.label} ({obj.id})\n")
    built = build_memory(scene, seed=args.seed, n_frames=MEMORY_FRAMES, elements=[obj.id], progress=progress)
    cache.parent.mkdir(parents=True, exist_ok=True)
    save_graph(built.graph, cache)
    if progress:
        sys.stderr.write(f"memory: saved {cache}\n")
    return built.graph


def _print(result) -> None:
    r = result.as_dict()
    status = "SUCCESS" if r["success"] else "FAILED"
    print(f"{status}: {r['method']} open {r['target']!r} -> element {r['element_id']} (joint {r['joint']})")
    if r["opening"] is not None and r["opening_fraction"] is not None:
        print(f"opening         {r['opening']:.3f} of target {r['opening_target']:.3f} "
              f"({100 * r['opening_fraction']:.0f} %), peak contact force {r['peak_force_n']:.1f} N")
    if r["stances"] > 1:
        split = result.plan.split
        print(f"stances         {r['stances']}: pulled {100 * split:.0f} % of the path, let go, drove the base, "
              f"took the door again")
    if any(r["grip_roll_deg"]):
        print(f"grip            the handle turned up to {max(r['grip_roll_deg']):.0f} deg between the fingers "
              f"(a bar along its hinge; the hand held its grasp orientation)")
    t = r["timings_s"]
    if "plan" in t:
        print(f"planning        {t['plan']:.2f} s" + (f", execution {t['execute_wall']:.1f} s wall for "
                                                     f"{t['execute_sim']:.1f} s simulated "
                                                     f"({r['real_time_factor']:.1f}x real time)"
                                                     if "execute_wall" in t else ""))
    if r["reason"]:
        print(f"reason          {r['reason']}")
