"""``artisg memory``: the one-shot memory of a simulated scene: scan, build, demonstrate, track, estimate, refine, save."""

from __future__ import annotations

from pathlib import Path

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options
from artisg.errors import MemoryFileError

# Mirrors of artisg.sim.memory_builder / demonstrator constants, so that building the parser imports no renderer.
DEFAULT_FRAMES = 160
DEFAULT_DEMO_FPS = 30.0
REGISTRATIONS = ("shared", "anchor")


def add_parser(verbs) -> None:
    p = verbs.add_parser(
        "memory", help="build a scene's memory in one go: scan, graph, one demonstration per element, refine",
        description="Scan SCENE, build its functional scene graph, demonstrate each selected articulated element "
                    "once with the tracked gripper, track the demonstrations, estimate their joints and refine "
                    "the graph with them (docs/refine.md); write the memory file.")
    p.add_argument("scene", help="a built-in scene name (see 'artisg scene list') or a user MJCF file")
    p.add_argument("--seed", type=arguments.seed, default=0, help="scene, scan and demonstration seed (default 0)")
    p.add_argument("--frames", type=arguments.int_in(2, arguments.SCAN_FRAMES_MAX), default=DEFAULT_FRAMES, help=f"scan frames (default {DEFAULT_FRAMES})")
    p.add_argument("--elements", nargs="+", default=["articulated"], metavar="SEL",
                   help="which elements to demonstrate: 'articulated' or 'all' (every element that opens; the "
                        "default), or element ids / labels / object ids / object labels")
    p.add_argument("--out", type=Path, required=True, help="memory file (.npz) to write; written atomically")
    p.add_argument("--work-dir", type=Path, default=None,
                   help="keep the scan and demonstration folders here (default: a temporary folder, removed)")
    p.add_argument("--demo-fps", type=arguments.float_in(1, arguments.DEMO_FPS_MAX, unit="Hz"), default=DEFAULT_DEMO_FPS,
                   help=f"demonstration camera rate [Hz] (default {DEFAULT_DEMO_FPS:g}; lower renders faster)")
    p.add_argument("--registration", choices=REGISTRATIONS, default="shared",
                   help="'shared': demos in the scan's SLAM frame; 'anchor': registered by the wall marker")
    p.add_argument("--encoder", default="minilm", help="text encoder: minilm (default), hashing, or none")
    p.add_argument("--json", action="store_true", help="print one JSON document and no progress")
    add_record_options(p)
    p.set_defaults(run=_memory)


def _memory(args) -> int:
    from artisg.cli.main import print_json


    from artisg.atomic import check_output

    check_output(args.out, error=MemoryFileError)  # a folder that refuses the file fails now, not after the build
    from artisg.cli.graph_cmd import graph_document
    from artisg.cli.run_record import finish_run, open_run
    from artisg.memory import save_graph
    from artisg.memory.scene_graph import collision_world_line
    from artisg.recording.graph import record_graph
    from artisg.recording.refine import record_refinement
    from artisg.sim.memory_builder import build_memory
    from artisg.sim.scene import build_scene

    scene = build_scene(args.scene, seed=args.seed)
    run, recorder = open_run(args, "memory")
    result = build_memory(scene, seed=args.seed, n_frames=args.frames, elements=args.elements,
                          work_dir=args.work_dir, encoder=None if args.encoder == "none" else args.encoder,
                          registration=args.registration, demo_fps=args.demo_fps, progress=not args.json,
                          scratch_beside=args.out)  # scratch on the output's disk, swept there if a run is killed
    save_graph(result.graph, args.out)
    record_graph(recorder, result.static_graph, root="graph_built")  # the scan's graph, before refinement
    record_graph(recorder, result.graph)  # refined: the demonstrated trajectories and axes attached
    record_refinement(recorder, result.decisions)
    g = result.graph
    doc = {"graph": str(args.out), "scene": args.scene, "seed": args.seed, "frames": args.frames,
           "work_dir": None if result.work_dir is None else str(result.work_dir),
           "timings_s": {k: round(v, 2) for k, v in result.timings_s.items()},
           "demos": list(result.demos), "decisions": [d.as_dict() for d in result.decisions],
           **graph_document(g)}
    n_int = sum(e.source == "interaction" for e in g.elements.values())
    finish_run(run, doc, summary=f"{args.scene} seed {args.seed}: {len(g.objects)} objects, {len(g.elements)} "
                                 f"elements ({n_int} by interaction), {len(result.demos)} demonstrations -> {args.out}")
    if args.json:
        print_json(doc)
        return 0
    from artisg.cli.refine_cmd import decision_text

    for demo, d in zip(result.demos, result.decisions):
        print(f"{demo['element']}: " + decision_text(d, result.graph).split(": ", 1)[1])
    print(f"wrote {args.out}: {len(g.objects)} objects, {len(g.elements)} elements ({n_int} discovered by "
          f"interaction) in {sum(result.timings_s.values()):.0f} s"
          + ("" if result.work_dir is None else f"; folders in {result.work_dir}"))
    print(collision_world_line(g.collision_world, g.meta.get("collision_world")))
    return 0
