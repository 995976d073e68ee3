"""ArtiSG: functional 3D scene graphs with articulation memory, and a Franka executor that uses them.

Pipeline, one subpackage per stage: ``sim`` (the simulated world and its ground
truth, read only by the simulator and the evaluators), ``memory`` (the scene
graph and its on-disk store), ``cli`` (the ``artisg`` command).
"""

import os as _os

# MuJoCo picks its GL backend when first imported; there is no display here, so
# default to EGL unless the user chose otherwise.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
