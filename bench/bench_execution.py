"""Execution speed: real-time factor of `executor.execute` on the MuJoCo Panda, controller in the loop.

Run:  python bench/bench_execution.py [--repeats 3]

Prints the cost per 1 ms control period of each part (bare mj_step, the sim robot's
send_command, the controller) and the real-time factor of a whole drawer-opening
execution (approach, grasp, pull 0.2 m, release, retreat; 6.7 s of robot time) and of a
free-space move. Figures depend on the machine's load: run it on an idle machine.
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="executions per case; the best is reported")
    args = parser.parse_args()

    sc = drawer_scenario()
    world = FrankaSimWorld(sc.scene, sc.trajectory.T_world_base, q_start=sc.trajectory.q[0])
    m, d = world.model, world.data
    print(f"model: nq={m.nq} ngeom={m.ngeom} timestep={m.opt.timestep * 1e3:.1f} ms")
    print(f"mj_step (arm at rest, no contacts)      {per_call_us(lambda: mujoco.mj_step(m, d)):7.1f} us")
    world = FrankaSimWorld(sc.scene, sc.trajectory.T_world_base, q_start=sc.trajectory.q[0])
    world.connect()
    cmd = JointCommand(np.zeros(7), 0.08)
    print(f"FrankaSimWorld.send_command (step+state) {per_call_us(lambda: world.send_command(cmd)):7.1f} us")
    ctrl = JointImpedanceController()
    ctrl.reset(1e-3)
    s = world.read_state()
    z = np.zeros(7)
    print(f"JointImpedanceController.torque          "
          f"{per_call_us(lambda: ctrl.torque(s.q, s.qd, s.q, z, z, 40.0)):7.1f} us")

    for label, traj in (("free-space move", free_space_trajectory(sc.trajectory.T_world_base)),
                        ("drawer open (grasp + pull)", sc.trajectory)):
        best = None
        for _ in range(args.repeats):
            world = FrankaSimWorld(sc.scene, traj.T_world_base, q_start=traj.q[0])
            report = execute(traj, world, controller=ctrl)
            if best is None or report.wall_time_s < best.wall_time_s:
                best = report
        per_step = best.wall_time_s / len(best.t_s) * 1e6
        print(f"execute, {label:28s} {best.sim_time_s:5.2f} s robot time in {best.wall_time_s:5.2f} s wall: "
              f"{per_step:6.1f} us/period, real-time factor {best.real_time_factor:5.1f}x "
              f"(completed={best.completed}, max tracking error {best.max_tracking_error_rad * 1e3:.2f} mrad, "
              f"peak hand force {best.peak_force_n:.1f} N)")


if __name__ == "__main__":
    main()
