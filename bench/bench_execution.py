"""Execution speed: real-time factor of `executor.execute` on the MuJoCo Panda, controller in the loop.

Run:  python bench/bench_execution.py [--repeats 7]

Prints the cost per 1 ms control period of each part (bare mj_step, the sim robot's
send_command, the controller) and the real-time factor of a whole drawer-opening
execution (approach, grasp, pull 0.2 m, release, retreat; 7.4 s of robot time with the
settle hold) and of a free-space move. Every figure is the median over `--repeats` runs
(min and max beside it); the load average is printed before and after. Figures depend on
the machine's load: compare runs taken under the same load.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from executor_scenarios import drawer_scenario, free_space_trajectory  # noqa: E402

from artisg.sim.franka_world import FrankaSimWorld  # noqa: E402
from executor.control import JointImpedanceController  # noqa: E402
from executor.execute import execute  # noqa: E402
from executor.robot_interface import JointCommand  # noqa: E402

N_MICRO = 3000


def per_call_us(fn, n: int = N_MICRO) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e6


def spread(values) -> str:
    return f"median {statistics.median(values):6.1f} (min {min(values):.1f}, max {max(values):.1f})"


def load() -> str:
    try:
        return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "load average n/a"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs per figure; the median is reported")
    args = parser.parse_args()
    n_rep = max(1, args.repeats)
    print(load())

    sc = drawer_scenario()
    world = FrankaSimWorld(sc.scene, sc.trajectory.T_world_base, q_start=sc.trajectory.q[0])
    m, d = world.model, world.data
    print(f"model: nq={m.nq} ngeom={m.ngeom} timestep={m.opt.timestep * 1e3:.1f} ms")
    us = [per_call_us(lambda: mujoco.mj_step(m, d)) for _ in range(n_rep)]
    print(f"mj_step (arm at rest, no contacts)       {spread(us)} us")
    world = FrankaSimWorld(sc.scene, sc.trajectory.T_world_base, q_start=sc.trajectory.q[0])
    world.connect()
    cmd = JointCommand(np.zeros(7), 0.08)
    us = [per_call_us(lambda: world.send_command(cmd)) for _ in range(n_rep)]
    print(f"FrankaSimWorld.send_command (step+state) {spread(us)} us")
    ctrl = JointImpedanceController()
    ctrl.reset(1e-3)
    s = world.read_state()
    z = np.zeros(7)
    us = [per_call_us(lambda: ctrl.torque(s.q, s.qd, s.q, z, z, 40.0)) for _ in range(n_rep)]
    print(f"JointImpedanceController.torque          {spread(us)} us")

    for label, traj in (("free-space move", free_space_trajectory(sc.trajectory.T_world_base)),
                        ("drawer open (grasp + pull)", sc.trajectory)):
        reports = []
        for _ in range(n_rep):
            world = FrankaSimWorld(sc.scene, traj.T_world_base, q_start=traj.q[0])
            reports.append(execute(traj, world, controller=ctrl))
        r = reports[0]
        per_step = [x.wall_time_s / len(x.t_s) * 1e6 for x in reports]
        print(f"execute, {label}: {r.sim_time_s:.2f} s robot time, completed={r.completed}, "
              f"max tracking error {r.max_tracking_error_rad * 1e3:.2f} mrad, peak hand force {r.peak_force_n:.1f} N")
        print(f"    us/period          {spread(per_step)}")
        print(f"    real-time factor   {spread([x.real_time_factor for x in reports])} x")
    print(load())


if __name__ == "__main__":
    main()
