"""The Franka executor: retrieve a target from the graph memory, retarget, time and execute it."""

import artisg as _artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
