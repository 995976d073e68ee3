"""From a demonstration folder to the evidence refinement reads: track the tip, keep the grasped part, estimate the joint."""

from __future__ import annotations

from dataclasses import dataclass

from artisg.demo import Demonstration
from artisg.errors import InputError
from artisg.memory.refine import DemonstrationEvidence
from artisg.tracking import TrackOptions, track_demo


@dataclass(frozen=True)
class TrackedEvidence:
    """A demonstration's evidence and how it was obtained.

    Attributes:
        evidence: the grasped trajectory (the tracker's world frame) and the estimated joint.
        n_frames, n_measured: frames in the demo and frames with a sphere measurement.
        estimate_error: why no joint was estimated (e.g. the track does not move), else None.
    """

    evidence: DemonstrationEvidence
    n_frames: int
    n_measured: int
    estimate_error: str | None = None


def evidence_from_demo(demo: Demonstration, *, name: str | None = None, options: TrackOptions | None = None,
                       T_world_anchor=None, progress: bool = False) -> TrackedEvidence:
    """Track ``demo`` (artisg.tracking.track_demo), take its grasped trajectory and estimate its joint.

    The trajectory is in the frame track_demo returns (the scan/world frame for a demo that
    shares the scan's SLAM frame or is registered by the tracker). A failed estimate is an
    outcome: the evidence then has no articulation and ``estimate_error`` says why.

    `T_world_anchor` (the graph's ``meta["anchor"]`` pose, artisg.registration.anchor_pose_from_meta)
    registers a demo recorded with anchor registration to the graph's frame.

    Raises:
        TrackingError: the sphere is never seen, or fewer than 2 grasped frames.
        InputError: an anchor-registered demo without `T_world_anchor` (its poses would be in
            its own SLAM frame, not the graph's).
    """
    result = track_demo(demo, options=options, T_world_anchor=T_world_anchor, progress=progress)
    if result.frame != "world":
        raise InputError(f"{name or demo.root}: recorded with anchor registration; refining a graph with it needs "
                         "the graph's anchor pose (a graph whose scan located the anchor marker)")
    trajectory = result.grasped_trajectory()
    articulation = None if result.joint is None else result.joint.to_articulation()
    problem = result.joint_error
    evidence = DemonstrationEvidence(trajectory, articulation, name if name is not None else str(demo.root))
    return TrackedEvidence(evidence, len(result.status), result.count("measured"), problem)


__all__ = ["TrackedEvidence", "evidence_from_demo"]
