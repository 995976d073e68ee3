"""Benchmark of articulation estimation: time for a 300-pose track, accuracy on synthetic and real tracks."""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from artisg.articulation import estimate_articulation, load_track
from artisg.articulation.synthetic import (
    axis_angle_error,
    axis_line_distance,
    prismatic_track,
    random_unit,
    revolute_track,
)

COMMAND = "python bench/bench_estimation.py"
DEFAULT_DATA = "/work/shared/data/real-tracks"
TIMING_POSES = 300
SWEEP = [(0.45, 90, (0, 0, 1)), (0.30, 75, (0.3, 0.2, 1)), (0.65, 60, (1, 0, 0)), (0.25, 120, None),
         (0.60, 80, None), (0.35, 150, None)]


def _time(fn, repeats: int) -> tuple[np.ndarray, float]:
    """Wall time of each run [ms], and the mean process CPU time per run [ms] (less sensitive to a busy machine)."""
    fn()  # warm-up: imports, caches
    out = np.empty(repeats)
    cpu = time.process_time()
    for i in range(repeats):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return out * 1e3, (time.process_time() - cpu) / repeats * 1e3


def timing(repeats: int) -> None:
    rng = np.random.default_rng(0)
    door = revolute_track(rng, radius=0.45, angle=np.radians(90), axis=(0, 0, 1), n=TIMING_POSES,
                          outlier_fraction=0.05, drift=0.001)
    slide = prismatic_track(rng, length=0.4, direction=random_unit(rng), n=TIMING_POSES, outlier_fraction=0.05)
    six = revolute_track(rng, radius=0.2, angle=np.radians(70), axis=random_unit(rng), n=TIMING_POSES,
                         noise=0.005, with_quaternions=True, rotation_noise=np.radians(0.5))
    print(f"timing: {TIMING_POSES}-pose tracks, {repeats} runs each after a warm-up [ms]")
    print(f"  {'track':<37}{'median':>8}{'p90':>8}{'min':>8}{'cpu':>8}")
    for name, fn in [
        ("revolute, 1 mm noise, 5 % outliers", lambda: estimate_articulation(door.positions)),
        ("prismatic, 1 mm noise, 5 % outliers", lambda: estimate_articulation(slide.positions)),
        ("revolute 6-DoF, 5 mm / 0.5 deg", lambda: estimate_articulation(six.positions, six.quaternions)),
    ]:
        t, cpu = _time(fn, repeats)
        print(f"  {name:<37}{np.median(t):8.2f}{np.percentile(t, 90):8.2f}{t.min():8.2f}{cpu:8.2f}")


def synthetic(seeds: int) -> None:
    ang, line, wrong = [], [], 0
    for seed in range(seeds):
        for radius, angle, axis in SWEEP:
            rng = np.random.default_rng(seed)
            axis = random_unit(rng) if axis is None else np.asarray(axis, float) / np.linalg.norm(axis)
            tr = revolute_track(rng, radius=radius, angle=np.radians(angle), axis=axis, outlier_fraction=0.05,
                                drift=0.001)
            e = estimate_articulation(tr.positions)
            wrong += e.type != "revolute"
            ang.append(np.degrees(axis_angle_error(e.axis_direction, tr.truth.axis_direction)))
            line.append(1e3 * axis_line_distance(e.axis_point, tr.truth.axis_point, tr.truth.axis_direction))
    pris, pwrong = [], 0
    for seed in range(seeds):
        for length in (0.2, 0.35, 0.5):
            rng = np.random.default_rng(seed)
            tr = prismatic_track(rng, length=length, direction=random_unit(rng), outlier_fraction=0.05, drift=0.001)
            e = estimate_articulation(tr.positions)
            pwrong += e.type != "prismatic"
            pris.append(np.degrees(axis_angle_error(e.axis_direction, tr.truth.axis_direction)))
    n = len(ang)
    print(f"synthetic (1 mm noise, 5 % outliers, 1 mm drift, {seeds} seeds):")
    print(f"  revolute  {n} tracks: type wrong {wrong}; axis angle median {np.median(ang):.2f} / worst "
          f"{max(ang):.2f} deg; axis line median {np.median(line):.2f} / worst {max(line):.2f} mm")
    print(f"  prismatic {len(pris)} tracks: type wrong {pwrong}; direction median {np.median(pris):.2f} / worst "
          f"{max(pris):.2f} deg")


def real(data: Path) -> None:
    pr2 = data / "mechanisms_iros_2010"
    if not pr2.is_dir():
        print(f"real tracks: not found at {data} (pass --data)")
        return
    expected = {"left_door": "revolute", "right_door": "revolute", "dishwasher": "revolute", "drawer": "prismatic"}
    print("real PR2 runs (Sturm et al.): angle of the axis to +z (doors) or to the floor (dishwasher) [deg]")
    print(f"  {'folder':<12}{'runs':>5}{'type ok':>8}{'median':>8}{'worst':>8}  {'worst run':<10}{'slips':>6}"
          f"{'radius / travel spread':>24}")
    for folder, kind in expected.items():
        runs = sorted((pr2 / folder).glob("*.log"))
        ests = [estimate_articulation(*load_track(p)) for p in runs]
        ok = sum(e.type == kind for e in ests)
        to_z = np.degrees([np.arccos(min(1.0, abs(e.axis_direction[2]))) for e in ests])
        if folder == "dishwasher":
            err = 90.0 - to_z
        elif folder == "drawer":
            err = 90.0 - to_z  # the slide's angle to the floor
        else:
            err = to_z
        w = int(np.argmax(err))
        spread = np.ptp([e.range if kind == "prismatic" else e.radius for e in ests]) * 1e3
        print(f"  {folder:<12}{len(runs):>5}{ok:>5}/{len(runs):<2}{np.median(err):8.2f}{err[w]:8.2f}  "
              f"{runs[w].stem:<10}{sum(e.slip_detected for e in ests):>6}{spread:>21.1f} mm")
    for name, kind in (("door.txt", "revolute"), ("drawer.txt", "prismatic")):
        P, Q = load_track(data / name)
        six, pos = estimate_articulation(P, Q), estimate_articulation(P)
        margin = six.bic["prismatic"] - six.bic["revolute"]
        print(f"  {name:<11} {len(P):>4} poses: with orientations {six.type} (BIC prismatic - revolute "
              f"{margin:+.1f}), positions only {pos.type}; expected {kind}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=200, help="timed runs per track (default 200)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds of the synthetic sweep (default 5)")
    parser.add_argument("--data", default=os.environ.get("ARTISG_REAL_TRACKS", DEFAULT_DATA),
                        help=f"real-tracks folder (default {DEFAULT_DATA})")
    args = parser.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    timing(args.repeats)
    synthetic(args.seeds)
    real(Path(args.data))
    print(f"rerun: {COMMAND}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
