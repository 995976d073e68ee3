"""``artisg demo``: simulate a person opening an element with the tracked UMI gripper; write a demonstration folder."""

from __future__ import annotations

from pathlib import Path

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options

# The demo's random streams are drawn from (DEMO_RNG_TAG, demo seed): not the scene's, not the scan's.
DEMO_RNG_TAG = 0xDE30
# Mirrors of artisg.sim.demonstrator / artisg.demo constants, so that building the parser imports no renderer
# (tests/test_sim_demonstrator.py checks they agree).
VIEWS = ("static", "dynamic")
REGISTRATIONS = ("anchor", "shared")
FAULT_CHOICES = ("hide-sphere", "drop-frames", "pose-jump", "all")
NOISE_CHOICES = ("default", "none")
OPEN_DURATION_LIMITS_S = arguments.OPEN_DURATION_LIMITS_S


def add_parser(verbs) -> None:
    demo = verbs.add_parser("demo", help="simulate a demonstration: a person opens one element with the UMI gripper",
                            description="Simulate a person opening one articulated element of SCENE with the "
                                        "tracked UMI gripper, filmed by a head-mounted 640x480 RGB-D camera at "
                                        "30 Hz, and write a demonstration folder (format: docs/demo_format.md).")
    demo.add_argument("scene", help="a built-in scene name (see 'artisg scene list') or a user MJCF file")
    which = demo.add_mutually_exclusive_group(required=True)
    which.add_argument("--element", metavar="ID", help="articulated element id, e.g. cabinet_0/handle_0")
    which.add_argument("--object", metavar="LABEL",
                       help="object id or label (e.g. microwave): its only articulated element")
    demo.add_argument("--view", default="dynamic", choices=VIEWS,
                      help="'static': the person stands still; 'dynamic': side steps, head turns (default)")
    demo.add_argument("--registration", default="anchor", choices=REGISTRATIONS,
                      help="'anchor': the demo's SLAM has its own origin and the person first looks at the wall "
                           "marker (default); 'shared': the demo's SLAM world frame is the scan's")
    demo.add_argument("--seed", type=arguments.seed, default=0, help="scene seed (default 0)")
    demo.add_argument("--demo-seed", type=arguments.seed, default=None,
                      help="seed of the person's motion and the noise (default: --seed)")
    demo.add_argument("--noise", default="default", choices=NOISE_CHOICES,
                      help="sensor and SLAM noise: 'default' or 'none' (default: default)")
    demo.add_argument("--fault", action="append", default=[], choices=FAULT_CHOICES,
                      help="inject an evaluation fault (repeatable): hide-sphere (1 s mid-grasp), drop-frames "
                           "(10 %%), pose-jump (one 2 cm SLAM jump), all")
    demo.add_argument("--duration", type=arguments.float_in(*OPEN_DURATION_LIMITS_S, unit="s"), default=None, metavar="S",
                      help="opening duration [s] (default: seeded in 2-4 s)")
    demo.add_argument("--out", type=Path, required=True, help="demonstration folder to write (replaced if it is one)")
    demo.add_argument("--truth", type=Path, default=None,
                      help="also write the ground truth (tip and camera poses, joint, visibility) to this JSON file, "
                           "outside the demonstration folder (for evaluators)")
    demo.add_argument("--json", action="store_true", help="print one JSON document and no progress bar")
    add_record_options(demo)
    demo.set_defaults(run=_demo)


def _demo(args) -> int:
    from artisg.cli.main import print_json

    demo_seed = args.seed if args.demo_seed is None else args.demo_seed

    import numpy as np

    from artisg.atomic import check_output, write_errors
    from artisg.demo.folder import DemoError

    check_output(args.out, folder=True, error=DemoError)  # a folder that refuses the demo fails before rendering
    if args.truth is not None:
        check_output(args.truth)

    from artisg.cli.run_record import finish_run, open_run
    from artisg.demo import load_demo
    from artisg.recording.demo import record_demo
    from artisg.sim.demonstrator import DemoFaults, demonstrate, resolve_element
    from artisg.sim.scene import build_scene
    from artisg.sim.sensor_noise import SensorNoise

    scene = build_scene(args.scene, seed=args.seed)
    element = resolve_element(scene, element_id=args.element, object_label=args.object)
    faults = DemoFaults.from_names(args.fault)
    run, recorder = open_run(args, "demo")
    with write_errors(args.out, DemoError):  # a disk that fills or fails mid-demo: one line, the old folder kept
        out = demonstrate(scene, args.out, element_id=element.id, view=args.view, registration=args.registration,
                          rng=np.random.default_rng([DEMO_RNG_TAG, demo_seed]), faults=faults,
                          noise=SensorNoise.preset(args.noise), open_duration_s=args.duration,
                          progress=not args.json, truth_path=args.truth)
    if recorder.enabled:  # what the folder holds, read back as perception reads it (no ground truth)
        record_demo(recorder, load_demo(out))
    doc = {"demo": str(out), "scene": args.scene, "seed": args.seed, "demo_seed": demo_seed,
           "element": element.id, "view": args.view, "registration": args.registration, "noise": args.noise,
           "faults": sorted(set(args.fault))}
    if args.truth is not None:
        doc["truth"] = str(args.truth)
    finish_run(run, doc, summary=f"{args.scene} seed {args.seed}: {element.id} ({args.view}, {args.registration}) "
                                 f"-> {out}")
    if args.json:
        print_json(doc)
    else:
        print(f"{args.scene} (seed {args.seed}): demonstrated {element.id} ({args.view} view, "
              f"{args.registration} registration) into {out}"
              + (f"; ground truth in {args.truth}" if args.truth is not None else ""))
    return 0
