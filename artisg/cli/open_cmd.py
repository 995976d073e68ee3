"""``artisg open TARGET``: the robot opens what the target names, using the scene-graph memory, in simulation."""

from __future__ import annotations

import os
from pathlib import Path

from artisg.cli.run_record import add_record_options
from artisg.errors import InputError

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
    p.add_argument("--seed", type=int, default=0, help="scene seed (default 0); also seeds the planner")
    p.add_argument("--graph", type=Path, default=None,
                   help="the memory file of that scene (artisg memory); default: build one (cached, see --rebuild)")
    p.add_argument("--method", choices=METHODS, default="memory",
                   help="memory: the demonstrated path; static: the articulation guessed from appearance; "
                        "pull: straight back from the handle")
    p.add_argument("--rebuild", action="store_true", help="build the memory again even if a cached one exists")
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
    from artisg.memory import load_graph

    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    if not args.target.strip():
        raise InputError("the target is empty; name what to open, e.g. \"microwave\"")
    from artisg.cli.run_record import finish_run, open_run
    from artisg.eval.open_eval import run_open
    from artisg.recording.execution import record_open
    from artisg.sim.scene import build_scene

    scene = build_scene(args.scene, seed=args.seed)
    run, rec = open_run(args, "open")
    progress = not args.json
    if args.graph is not None:
        graph = load_graph(args.graph)
        _check_graph_scene(graph, args)
    else:
        graph = _memory_for(scene, args, progress)
    result = run_open(scene, graph, args.target, method=args.method, seed=args.seed, progress=progress)
    doc = result.as_dict()
    record_open(rec, result.plan, result.report, doc, graph=graph)
    finish_run(run, doc, summary=f"{'success' if result.success else 'failed'}: {args.method} open {args.target!r}")
    if run is not None and progress:
        import sys

        sys.stderr.write(f"run: {run.path} (artisg review {run.path})\n")
    if args.json:
        print_json(result.as_dict())
    else:
        _print(result)
    return EXIT_OK if result.success else EXIT_TASK_FAILED


def _check_graph_scene(graph, args) -> None:
    src = graph.meta.get("scan_source") or {}
    name, seed = src.get("scene"), src.get("seed")
    if name is not None and (name != args.scene or (seed is not None and seed != args.seed)):
        raise InputError(f"{args.graph} is the memory of scene {name!r} seed {seed}, not of --scene {args.scene!r} "
                         f"--seed {args.seed}; pass the matching --scene/--seed")


def _memory_for(scene, args, progress: bool):
    """The memory of `scene` with the target's object demonstrated: cached, or built (scan, graph, demos)."""
    import sys

    from artisg.memory import load_graph, save_graph
    from artisg.sim.memory_builder import build_memory, object_to_demonstrate

    obj = object_to_demonstrate(scene, args.target)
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
    t = r["timings_s"]
    if "plan" in t:
        print(f"planning        {t['plan']:.2f} s" + (f", execution {t['execute_wall']:.1f} s wall for "
                                                     f"{t['execute_sim']:.1f} s simulated "
                                                     f"({r['real_time_factor']:.1f}x real time)"
                                                     if "execute_wall" in t else ""))
    if r["reason"]:
        print(f"reason          {r['reason']}")
