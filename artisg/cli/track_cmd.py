"""``artisg track``: track the gripper tip through a demonstration folder and estimate the articulation."""

from __future__ import annotations

import io

import numpy as np

from artisg.cli.run_record import add_record_options

TRACK_COLUMNS = "x y z qx qy qz qw t quality"


def add_parser(verbs) -> None:
    p = verbs.add_parser("track", help="track the UMI tip through a demonstration folder (sphere PnP + Kalman filter)")
    p.add_argument("demo", metavar="DEMO_DIR", help="a demonstration folder (docs/demo_format.md)")
    p.add_argument("--graph", metavar="GRAPH",
                   help="register an anchor-registered demo to this graph's world frame (its scan located the "
                        "anchor marker); without it such a demo is tracked in its own SLAM frame")
    p.add_argument("--out", metavar="FILE",
                   help=f"write the grasped track as text rows '{TRACK_COLUMNS}' (readable by artisg estimate)")
    p.add_argument("--all-frames", action="store_true", help="with --out: write every frame, not only grasped ones")
    p.add_argument("--no-smooth", action="store_true", help="forward (causal) filter only, no RTS smoother")
    p.add_argument("--refinement", default="edges",
                   help="ArUco corner refinement: edges (default: edge-line fit), apriltag, subpix, contour, none")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_record_options(p)
    p.set_defaults(run=_track)


def track_text(trajectory) -> str:
    """Track-file text of a Trajectory: a header comment, then rows x y z qx qy qz qw t quality."""
    buf = io.StringIO()
    buf.write(f"# artisg track: T_world_tip per frame [m; quaternion xyzw; s; 0..1]\n# {TRACK_COLUMNS}\n")
    rows = np.concatenate([trajectory.poses, trajectory.t[:, None], trajectory.quality[:, None]], axis=1)
    np.savetxt(buf, rows, fmt=["%.6f"] * 3 + ["%.8f"] * 4 + ["%.6f", "%.4f"])
    return buf.getvalue()


def _track(args) -> int:
    from artisg.atomic import atomic_write_bytes, check_output
    from artisg.cli.estimate_cmd import estimate_document
    from artisg.cli.main import print_json
    from artisg.cli.run_record import finish_run, open_run
    from artisg.demo import load_demo
    from artisg.recording.tracking import record_tracking
    from artisg.tracking import TrackOptions, track_demo

    if args.out:
        check_output(args.out)  # a folder that refuses the track file fails now, not after tracking
    options = TrackOptions(refinement=args.refinement, smooth=not args.no_smooth)
    demo = load_demo(args.demo)
    run, recorder = open_run(args, "track")
    T_world_anchor = None
    if args.graph:
        from artisg.memory import load_graph
        from artisg.registration import anchor_pose_from_meta

        T_world_anchor = anchor_pose_from_meta(load_graph(args.graph).meta, args.graph)
    result = track_demo(demo, options=options, T_world_anchor=T_world_anchor,
                        progress=not (args.json or args.quiet))
    grasped = result.grasped_trajectory()
    if args.out:
        atomic_write_bytes(args.out, track_text(result.trajectory if args.all_frames else grasped).encode())
    # A track that does not move is an outcome (joint_error), not a failed command.
    articulation = None if result.joint is None else estimate_document(result.joint)
    problem = result.joint_error
    record_tracking(recorder, demo, result, articulation=articulation)
    doc = {
        "n_frames": len(result.status),
        "n_measured": result.count("measured"),
        "n_rejected": result.count("rejected"),
        "n_predicted": result.count("predicted"),
        "duration_s": result.duration_s,
        "frame": result.frame,
        "registration": result.registration.method,
        "out": args.out,
        "articulation": articulation,
    }
    if problem:
        doc["articulation_error"] = problem
    finish_run(run, doc, summary=f"{doc['n_measured']}/{doc['n_frames']} frames measured; "
                                 + (f"{articulation['type']} range {articulation['range']:.3f}" if articulation
                                    else "no articulation"))
    if args.json:
        print_json(doc)
        return 0
    print(f"frames          {doc['n_frames']} over {doc['duration_s']:.2f} s: {doc['n_measured']} measured, "
          f"{doc['n_rejected']} rejected, {doc['n_predicted']} predicted")
    ok = np.isfinite(result.reprojection_rms_px)
    if ok.any():
        print(f"reprojection    median {np.median(result.reprojection_rms_px[ok]):.3f} px, "
              f"markers per frame {int(np.median(result.n_markers[ok]))} (median)")
    reg = result.registration
    if reg.method == "anchor":
        a = reg.anchor_in_demo
        print(f"registration    anchor marker in {len(a.frames)} frames, reprojection {a.rms_px:.2f} px: "
              f"world (graph) frame")
    elif reg.method == "none":
        print("registration    none: the track is in the demo's own SLAM frame (pass --graph to register it)")
    if articulation:
        print(f"articulation    {articulation['type']}, range {articulation['range']:.4f}, "
              f"axis direction {np.round(articulation['axis']['direction'], 4).tolist()}")
    else:
        print(f"articulation    none: {problem}")
    if args.out:
        print(f"track           {args.out}")
    return 0
