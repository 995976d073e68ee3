"""Rerun recordings of command runs and the logs/ folder that keeps them (docs/recording.md).

Importing this package loads neither rerun nor the simulator. Recorder functions live in modules
named after what they record: artisg.recording.scan.record_scan, .graph.record_graph,
.demo.record_demo, .tracking.record_tracking, .refine.record_refinement, .execution.record_execution /
record_open, .rollouts.record_rollouts, .eval.record_graph_eval / record_tracking_eval, .world.record_collision_world /
record_clearance (the memory's collision world and the plan's clearance to it; record_graph and record_open call them).
"""

from artisg.recording.recorder import CASE, FRAME, SIM_TIME, NullRecorder, Recorder
from artisg.recording.run_dir import LOGS_ENV, RunDir, latest_run, list_runs, logs_root

__all__ = ["CASE", "FRAME", "LOGS_ENV", "NullRecorder", "Recorder", "RunDir", "SIM_TIME", "latest_run", "list_runs",
           "logs_root"]
