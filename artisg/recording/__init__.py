"""Rerun recordings of command runs and the logs/ folder that keeps them (docs/recording.md).

Importing this package loads neither rerun nor the simulator. Recorder functions live in modules
named after what they record: artisg.recording.scan.record_scan, .graph.record_graph,
.tracking.record_tracking, .execution.record_execution / record_open, .rollouts.record_rollouts.
"""

from artisg.recording.recorder import CASE, FRAME, SIM_TIME, NullRecorder, Recorder
from artisg.recording.run_dir import LOGS_ENV, RunDir, latest_run, list_runs, logs_root

__all__ = ["CASE", "FRAME", "LOGS_ENV", "NullRecorder", "Recorder", "RunDir", "SIM_TIME", "latest_run", "list_runs",
           "logs_root"]
