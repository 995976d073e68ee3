"""Package conventions: MUJOCO_GL defaults to egl, heavy modules stay out of light imports."""

import os
import subprocess
import sys


def _run(code, env):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout.strip()


def test_mujoco_gl_defaults_to_egl_and_respects_the_user():
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    for pkg in ("artisg", "robots", "executor"):
        assert _run(f"import {pkg}, os; print(os.environ['MUJOCO_GL'])", env) == "egl"
    assert _run("import artisg, os; print(os.environ['MUJOCO_GL'])", {**env, "MUJOCO_GL": "osmesa"}) == "osmesa"


def test_memory_store_does_not_start_mujoco():
    out = _run("import sys, artisg.memory, artisg.cli.main; print('mujoco' in sys.modules)", dict(os.environ))
    assert out == "False"
