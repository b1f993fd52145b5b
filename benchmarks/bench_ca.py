"""Benchmark of the ca_reference update: 3 lanes x 10 000 cells at rho = 0.2, 1000 steps.

Prints the figures and ends with ``ca_vehicle_updates_per_s=<number>`` (vehicle
updates = vehicles x steps, for the one-cell fleet; target >= 5e6 on a 2-core
machine).  The rate is per second of this process's CPU time (best of the
repeats), so other load on a shared machine does not distort it; the wall-clock
rate is printed as well (equal on an idle machine, the update is single-threaded).
The mixed 50/30/20 % fleet of the reference type table is timed too.

Run: ``python benchmarks/bench_ca.py [--steps 1000] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ca_reference import CAModel, CAParams, VehicleType


def bench(types, shares, steps: int, repeat: int, seed: int = 1) -> tuple[float, float, int, float]:
    """Best CPU and wall times [s] of ``steps`` updates, the vehicle count and the mean flow."""
    best = np.inf
    best_wall = np.inf
    flow = 0.0
    n = 0
    for r in range(repeat):
        m = CAModel(CAParams(cells=10_000, lanes=3, types=types, p_change=0.8), seed + r)
        m.init_random(density=0.2, shares=shares)
        m.run(100, record=False)  # leave the initial jam transients out of the timing
        c0, t0 = time.process_time(), time.perf_counter()
        m.run(steps, record=False)
        best = min(best, time.process_time() - c0)
        best_wall = min(best_wall, time.perf_counter() - t0)
        n = m.n_vehicles
        flow = float(m.v.sum() / (m.L * m.n_lanes))
    return best, best_wall, n, flow


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cases = {
        "one-cell vmax=5 p=0.25": ((VehicleType("car", 1, 5, 0.25),), None),
        "mixed 1/2/3 cells 50/30/20 %": (
            (VehicleType("car", 1, 4, 0.25), VehicleType("light_truck", 2, 4, 0.25), VehicleType("heavy_truck", 3, 3, 0.25)),
            np.array([0.5, 0.3, 0.2]),
        ),
    }
    rate = 0.0
    for i, (name, (types, shares)) in enumerate(cases.items()):
        t, wall, n, flow = bench(types, shares, args.steps, args.repeat)
        r = n * args.steps / t
        print(f"{name}: {n} vehicles, {args.steps} steps in {t:.3f} s CPU / {wall:.3f} s wall (best of "
              f"{args.repeat}), {1e6 * t / args.steps:.0f} us/step, {r:.3g} vehicle updates/s "
              f"({n * args.steps / wall:.3g} by wall clock), flow {flow:.3f} veh/step/lane")
        if i == 0:
            rate = r
    print(f"ca_vehicle_updates_per_s={rate:.4g}")


if __name__ == "__main__":
    main()
