"""Build time, memory and coverage of the collision world carved from a scan; saves a top-down picture.

    artisg scan kitchen --out /tmp/kitchen-scan          # 160 frames by default
    python bench/bench_collision_world.py --scan /tmp/kitchen-scan --out /tmp/collision_world.png

The issue's budget: <= 5 s for a 160-frame kitchen scan.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc

import numpy as np

from artisg.graph.collision_world import CollisionWorldParams, VoxelState, build_collision_world
from artisg.scan import load_scan

BUDGET_S = 5.0  # issue 19: building the collision world of a 160-frame kitchen scan
# Height bands [m] of the top-down picture: under the counters, counter tops, wall cabinets, above them.
BANDS_M = ((0.05, 0.6), (0.6, 1.0), (1.0, 1.5), (1.5, 2.2))


def _picture(world, path: str) -> None:
    """Per height band, top-down: occupied anywhere in the band (black), else free anywhere (white), else
    unknown (grey); the cameras' band marks nothing special (the grid is in the world frame, x right, y up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vs, (x0, y0, z0) = world.voxel_size_m, world.origin_m
    fig, axes = plt.subplots(1, len(BANDS_M), figsize=(4.2 * len(BANDS_M), 4.2), constrained_layout=True)
    extent = (x0, world.upper_m[0], y0, world.upper_m[1])
    for ax, (lo, hi) in zip(axes, BANDS_M):
        k0, k1 = (int(np.clip(round((z - z0) / vs), 0, world.shape[2])) for z in (lo, hi))
        band = world.state_grid[:, :, k0:k1]
        image = np.full(band.shape[:2], 0.6)
        image[(band == VoxelState.FREE).any(axis=2)] = 1.0
        image[(band == VoxelState.OCCUPIED).any(axis=2)] = 0.0
        ax.imshow(image.T, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(f"z in [{lo}, {hi}) m: occupied black, free white, unknown grey", fontsize=8)
        ax.set_xlabel("world x [m]")
        ax.set_ylabel("world y [m]")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scan", default="/tmp/x-scan", help="a scan folder (160-frame kitchen: artisg scan kitchen)")
    parser.add_argument("--out", default="/tmp/collision_world.png", help="PNG picture to write")
    parser.add_argument("--repeats", type=int, default=3, help="builds timed; the median is reported")
    parser.add_argument("--voxel", type=float, default=CollisionWorldParams.voxel_size_m, help="voxel edge [m]")
    parser.add_argument("--stride", type=int, default=CollisionWorldParams.pixel_stride, help="pixel stride")
    args = parser.parse_args(argv)
    params = CollisionWorldParams(voxel_size_m=args.voxel, pixel_stride=args.stride)
    scan = load_scan(args.scan)
    print(f"scan {args.scan}: {len(scan)} frames {scan.intrinsics.width}x{scan.intrinsics.height}, "
          f"scene {scan.source.get('scene', '?')}")
    print(f"params {params}")

    times, cpu = [], []
    for _ in range(args.repeats):  # each build reads the frames from disk, as the graph build would
        t0, c0 = time.perf_counter(), time.process_time()
        world = build_collision_world(scan, params)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    median = statistics.median(times)
    tracemalloc.start()  # a separate build: tracing slows numpy's allocations
    build_collision_world(scan, params)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    t0 = time.perf_counter()
    world.without_points(world.voxel_centres(np.argwhere(world.state_grid == VoxelState.OCCUPIED)[:2000]), 0.03)
    cut_s = time.perf_counter() - t0
    arrays = world.to_arrays()

    verdict = "within" if median <= BUDGET_S else "OVER"
    print(f"build time: median {median:.2f} s of {args.repeats} ({', '.join(f'{t:.2f}' for t in times)}); "
          f"{verdict} the {BUDGET_S:.0f} s budget; CPU time median {statistics.median(cpu):.2f} s")
    print(f"memory: peak {peak / 2**20:.0f} MiB during the build; the world holds "
          f"{world.state_grid.nbytes / 2**20:.1f} MiB states + {world.sdf_m.nbytes / 2**20:.1f} MiB distances; "
          f"to_arrays {sum(a.nbytes for a in arrays.values()) / 2**20:.1f} MiB")
    print(f"grid: shape {world.shape} = {world.state_grid.size / 1e6:.2f} M voxels of {world.voxel_size_m} m, "
          f"origin {np.round(world.origin_m, 3).tolist()} m, upper {np.round(world.upper_m, 3).tolist()} m")
    print("fractions: " + ", ".join(f"{k} {v:.3f}" for k, v in world.fractions().items()))
    print(f"without_points (2000 occupied voxel centres, r = 3 cm): {cut_s:.2f} s")
    _picture(world, args.out)
    print(f"picture: {args.out}")
    print("rerun: python bench/bench_collision_world.py " + " ".join(sys.argv[1:] if argv is None else argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
