"""``artisg scan``: walk a simulated person with a head-mounted RGB-D camera through a scene and write a scan folder."""

from __future__ import annotations

from pathlib import Path

from artisg.cli import arguments
from artisg.cli.run_record import add_record_options

# The scan's random streams are drawn from (SCAN_RNG_TAG, seed): the same --seed gives the same scene and scan,
# and the scan's draws are not the scene's.
SCAN_RNG_TAG = 0x5CA7
# Mirrors of artisg.sim.scanner / sensor_noise constants, so that building the parser imports no renderer
# (tests/test_sim_scanner.py checks they agree).
DEFAULT_FRAMES = 160
MAX_FRAMES = arguments.SCAN_FRAMES_MAX
NOISE_CHOICES = ("default", "none")


def add_parser(verbs) -> None:
    scan = verbs.add_parser("scan", help="scan a simulated scene into a posed RGB-D scan folder",
                            description="Walk a simulated person with a head-mounted 640x480 RGB-D camera through "
                                        "SCENE and write a scan folder (format: docs/scan_format.md).")
    scan.add_argument("scene", help="a built-in scene name (see 'artisg scene list') or a user MJCF file")
    scan.add_argument("--seed", type=arguments.seed, default=0, help="scene and scan seed (default 0)")
    scan.add_argument("--frames", type=arguments.int_in(1, MAX_FRAMES), default=DEFAULT_FRAMES,
                      help=f"number of frames, 1..{MAX_FRAMES} (default {DEFAULT_FRAMES})")
    scan.add_argument("--noise", default="default", choices=NOISE_CHOICES,
                      help="sensor and pose noise: 'default' (consumer RGB-D camera + SLAM) or 'none' (default: "
                           "default)")
    scan.add_argument("--no-instances", action="store_true",
                      help="do not write the per-pixel object-instance images (the instance segmenter's output)")
    scan.add_argument("--out", type=Path, required=True, help="scan folder to write (replaced if it is a scan)")
    scan.add_argument("--truth", type=Path, default=None,
                      help="also write the true camera poses to this JSON file, outside the scan folder "
                           "(for evaluators)")
    scan.add_argument("--json", action="store_true", help="print one JSON document and no progress bar")
    add_record_options(scan)
    scan.set_defaults(run=_scan)


def _scan(args) -> int:
    from artisg.cli.main import print_json


    import numpy as np

    from artisg.atomic import check_output, write_errors
    from artisg.scan.folder import ScanError

    check_output(args.out, folder=True, error=ScanError)  # a folder that refuses the scan fails before rendering
    if args.truth is not None:
        check_output(args.truth)

    from artisg.cli.run_record import finish_run, open_run
    from artisg.recording.scan import record_scan
    from artisg.sim.scanner import scan_scene
    from artisg.sim.scene import build_scene
    from artisg.sim.sensor_noise import SensorNoise

    noise = SensorNoise.preset(args.noise)
    scene = build_scene(args.scene, seed=args.seed)
    run, recorder = open_run(args, "scan")
    with write_errors(args.out, ScanError):  # a disk that fills or fails mid-scan: one line, the old scan kept
        out = scan_scene(scene, args.out, n_frames=args.frames, noise=noise,
                         rng=np.random.default_rng([SCAN_RNG_TAG, args.seed]), with_instances=not args.no_instances,
                         progress=not args.json, truth_path=args.truth)
    record_scan(recorder, out)
    doc = {"scan": str(out), "frames": args.frames, "scene": args.scene, "seed": args.seed, "noise": args.noise}
    if args.truth is not None:
        doc["truth"] = str(args.truth)
    finish_run(run, doc, summary=f"{args.frames} frames of {args.scene} (seed {args.seed}) -> {out}")
    if args.json:
        print_json(doc)
    else:
        print(f"{args.scene} (seed {args.seed}): wrote {args.frames} frames to {out}"
              + (f"; true poses in {args.truth}" if args.truth is not None else ""))
    return 0
