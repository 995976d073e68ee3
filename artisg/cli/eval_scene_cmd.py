"""``artisg eval scene``: open every articulated element of whole scenes one after another, each left open."""

from __future__ import annotations

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options
from artisg.errors import InputError

# Scene families a sequence runs in (artisg.eval.scene_sequence.FAMILIES; not imported: it loads numpy).
FAMILIES = ("kitchen", "pantry", "tabletop")
DEFAULT_FAMILIES = ("kitchen", "pantry")
# Case sets (artisg.eval.rollouts.MAX_CASE_SET_SEED: set S draws scene seeds 1000 S..1000 S+999).
CASE_SETS_MAX = 2**32 // 1000 - 1
SCENES_MAX = 1000  # one case set's block of scene seeds
SCAN_FRAMES = 80  # as the rollouts' memories (artisg.eval.scene_sequence.SCAN_FRAMES)
ELEMENTS_MAX = 1000  # far more than a scene has
COMPARE_MODES = ("blind", "alone")  # artisg.eval.scene_sequence.MODES beside "aware"


def add_parser(sub) -> None:
    """Register ``scene`` under the ``eval`` subcommands `sub`."""
    s = sub.add_parser(
        "scene", help="open every articulated element of whole scenes in turn, each left open (sequential tasks)",
        description="Per scene: build the memory with every door, drawer and lid demonstrated, draw a seeded "
                    "order, and open each in turn in one simulated room, the earlier ones left open; the memory "
                    "learns each opening from the robot's own measurement. Success per position in the "
                    "sequence, per kind and overall, with 95 % Wilson intervals.")
    s.add_argument("--scenes", nargs="+", default=list(DEFAULT_FAMILIES),
                   help=f"scene families, taken in turn (default {' '.join(DEFAULT_FAMILIES)}; also tabletop)")
    s.add_argument("--n-scenes", type=arguments.int_in(1, SCENES_MAX), default=10, help="scenes (default 10)")
    s.add_argument("--seed", type=arguments.int_in(0, CASE_SETS_MAX), default=0, metavar="S",
                   help="case set: scene k is at scene seed 1000*S + k (default 0, the development set; scene "
                        "seeds 7000 and up, S >= 7, are reserved for evaluation by others)")
    s.add_argument("--workers", type=arguments.workers, default=1, help="parallel worker processes, one scene each "
                                                                        "(default 1)")
    s.add_argument("--frames", type=arguments.int_in(2, arguments.SCAN_FRAMES_MAX), default=SCAN_FRAMES,
                   help=f"scan frames per scene (default {SCAN_FRAMES})")
    s.add_argument("--demo-fps", type=arguments.float_in(1, arguments.DEMO_FPS_MAX, unit="Hz"), default=None,
                   help="demonstration camera rate [Hz] (default the demonstrator's 30; 15 renders in half the time)")
    s.add_argument("--max-elements", type=arguments.int_in(1, ELEMENTS_MAX), default=None,
                   help="open only the first N elements of each scene's order (default all)")
    s.add_argument("--compare", nargs="+", choices=COMPARE_MODES, default=[],
                   help="also run each scene's order on the same memory blind (the same rooms, the memory never told "
                        "what stands open: the executor before joint states) and/or alone (each element from the "
                        "closed room), and report them beside it")
    s.add_argument("--keep-memories", metavar="DIR", default=None,
                   help="save each scene's memory (as built) in this existing folder as <family>-s<seed>.npz; one "
                        "already there is used instead of building it (same --frames, --demo-fps, --max-elements)")
    s.add_argument("--json", action="store_true", help="print one JSON document and no progress")
    add_record_options(s)
    s.set_defaults(run=_scene)


def _scene(args) -> int:
    from artisg.cli.main import print_json

    bad = [f for f in args.scenes if f not in FAMILIES]
    if bad or not args.scenes:
        raise InputError(f"--scenes: unknown scene family {', '.join(map(repr, bad)) or '(none given)'}; choose "
                         f"from {', '.join(FAMILIES)}")
    import os

    if args.keep_memories is not None and not os.path.isdir(args.keep_memories):
        raise InputError(f"--keep-memories {args.keep_memories} is not an existing folder")
    from artisg.cli.run_record import finish_run, open_run
    from artisg.eval.scene_sequence import run_scene_sequences, sequence_table

    run, _ = open_run(args, "eval-scene")
    report = run_scene_sequences(args.n_scenes, families=args.scenes, seed=args.seed, workers=args.workers,
                                 scan_frames=args.frames, demo_fps=args.demo_fps, max_elements=args.max_elements,
                                 compare=args.compare, keep_memories=args.keep_memories, progress=not args.json)
    o = report["overall"]
    finish_run(run, report, summary=f"{args.n_scenes} scene(s), {o['successes']}/{o['n']} openings in sequence")
    if args.json:
        print_json(report)
    else:
        print(sequence_table(report))
    return 0
