"""Robot and tool models: the Franka Panda (Pinocchio and MuJoCo from one URDF) and the UMI gripper."""

import artisg as _artisg  # noqa: F401  (sets MUJOCO_GL before any robot module imports mujoco)
