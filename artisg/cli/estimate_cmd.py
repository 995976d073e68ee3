"""``artisg estimate``: estimate a prismatic or revolute joint from a track file."""

from __future__ import annotations

import numpy as np


def add_parser(verbs) -> None:
    e = verbs.add_parser("estimate", help="estimate the articulation (prismatic or revolute) of a demonstrated track")
    e.add_argument("track", metavar="TRACK_FILE",
                   help="text rows 'x y z' or 'x y z qx qy qz qw' [m; xyzw], '#' comments (see docs/articulation.md)")
    e.add_argument("--json", action="store_true", help="print one JSON document")
    e.set_defaults(run=_estimate)


def estimate_document(estimate) -> dict:
    """The JSON view of an ArticulationEstimate (stable keys, documented in docs/articulation.md)."""
    return {
        "type": estimate.type,
        "axis": {"point": [float(v) for v in estimate.axis_point],
                 "direction": [float(v) for v in estimate.axis_direction]},
        "range": float(estimate.range),
        "residual": float(estimate.residual),
        "bic": {k: float(v) for k, v in estimate.bic.items()},
        "n_poses": int(estimate.n_poses),
        "inlier_fraction": float(estimate.inlier_fraction),
    }


def estimate_text(estimate) -> str:
    """A readable summary of an ArticulationEstimate."""
    unit = "m" if estimate.type == "prismatic" else "rad"
    rng = f"{estimate.range:.4f} {unit}"
    if estimate.type == "revolute":
        rng += f" ({np.degrees(estimate.range):.1f} deg), radius {estimate.radius:.4f} m"
    lines = [
        f"type            {estimate.type} (by {estimate.selection.replace('_', ' ')})",
        f"axis point      {_vec(estimate.axis_point)} m",
        f"axis direction  {_vec(estimate.axis_direction)}",
        f"range           {rng}",
        f"residual        {estimate.residual * 1000:.2f} mm RMS over inliers",
        f"inliers         {estimate.inlier_fraction * 100:.1f} % of {estimate.n_poses} poses",
        f"BIC             prismatic {estimate.bic['prismatic']:.1f}, revolute {estimate.bic['revolute']:.1f}"
        " (lower wins)",
    ]
    if estimate.slip_detected:
        lines.append("note            the tip slid along the axis; axis taken from the velocity")
    return "\n".join(lines)


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:+.4f}" for x in v) + "]"


def _estimate(args) -> int:
    from artisg.articulation import estimate_track_file
    from artisg.cli.main import print_json

    estimate = estimate_track_file(args.track)
    if args.json:
        print_json(estimate_document(estimate))
    else:
        print(estimate_text(estimate))
    return 0
