"""Study: how much of the residual far field the deck-wide 2 % needs (issue 14), and what it costs.

The cut-off influence (``bridge.correction_radius``) and the global residual modes
(``bridge.correction_rank``) both miss the issue's target on the prototype: a parked heavy truck's
stresses within 2 % of the direct static solve at every element stressed above 10 % of the peak
(docs/local_stress.md).  The block low-rank residual of ``bridge.correction_tile``
(:mod:`cosim.bridge.residual_tiles`: exact from the loads of the 3 x 3 tiles around each output,
``k`` basis vectors per tile beyond) meets it; this script measures it for several tile sides and
ranks from one build of the full residual (30 modes, 5472 unit loads; about 25 s).

It parks the heavy truck (front axle at x = 36.85 m on the deck centreline, the case of
``tests/test_residual_lowrank.py``) and prints, for every tile side and rank, the two figures of
docs/local_stress.md (largest stress error / the component's peak; largest error / local value at the
elements stressed above 10 % of the component's peak) and the multiply-adds per structural step of the
far field for ``--wheels`` on-deck wheels (the main job has about 45): the coordinates of every tile
from every wheel (12 loads each, the dominant term), the tiles' bases at every row, and the near field
at every row.

Usage: python benchmarks/study_far_field.py [--tiles 3 4 5 6] [--ranks 20 30 40] [--wheels 45]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from cosim.bridge import residual as rmod
from cosim.bridge import residual_tiles as rt
from cosim.pipeline.bridge import build_structure, modal_model_from_config
from cosim.scenario.loading import load_scenario
from cosim.vehicles.models import vehicle_model

ROOT = Path(__file__).resolve().parents[1]


def errors(approx: np.ndarray, ref: np.ndarray, N: int, E: int) -> tuple[float, float]:
    """The two figures of docs/local_stress.md over the six stress components (as tests/test_residual_lowrank.py)."""
    worst = worst_local = 0.0
    for comp in range(6):
        idx = 3 * N + comp + 6 * np.arange(E)
        err = np.abs(approx[idx] - ref[idx])
        peak = np.max(np.abs(ref[idx]))
        big = np.abs(ref[idx]) > 0.1 * peak
        worst = max(worst, float(err.max() / peak))
        worst_local = max(worst_local, float(np.max(err[big] / np.abs(ref[idx])[big])))
    return worst, worst_local


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tiles", type=float, nargs="+", default=[3.0, 4.0, 5.0, 6.0], help="tile sides [m]")
    ap.add_argument("--ranks", type=int, nargs="+", default=[20, 30, 40], help="ranks per tile")
    ap.add_argument("--wheels", type=int, default=45, help="on-deck wheels per step for the cost figures")
    args = ap.parse_args()

    sc = load_scenario(ROOT / "scenarios" / "prototype.toml", [])
    modal = modal_model_from_config(sc.bridge)
    structure = build_structure(sc.bridge)
    mesh = structure.mesh
    N, E = mesh.node_ids.size, mesh.element_ids.size
    solver = rmod.StaticSolver(structure)
    t0 = time.perf_counter()
    R = rt.full_residual(structure, modal, solver)
    print(f"full residual {R.shape[0]} x {R.shape[1]} in {time.perf_counter() - t0:.1f} s")

    vm = vehicle_model("heavy_truck")
    x = mesh.grid_x[0] + 36.85 - vm.wheel_x
    y = 0.0 + vm.wheel_y
    P = np.asarray(vm.static_wheel_load, float)
    ref = rmod.static_deck_response(structure, x, y, P, solver)
    q = -(modal.shape_at(x, y).w.T @ P) / modal.omega**2
    modal_part = np.vstack([np.asarray(modal.shapes)[:, [2, 1, 3], :].reshape(3 * N, -1),
                            np.asarray(modal.stress).reshape(-1, modal.n_modes)]) @ q
    exact = modal_part + R @ rt.consistent_loads(mesh, x, y, P)
    print(f"check: modes + full residual vs the direct static solve {errors(exact, ref, N, E)[0]:.1e} of the peak")
    e0 = errors(modal_part, ref, N, E)
    print(f"modes alone: {100 * e0[0]:.1f} % of the peak, {100 * e0[1]:.0f} % of the local value")
    for a in args.tiles:
        near, far = rt.tiles_from_residual(mesh, R, a, max(args.ranks), modal.n_modes)
        near_part = modal_part + near.evaluate(mesh, x, y, P)
        print(f"tiles of {a:g} m: {far.n_tiles} tiles, near field {near.nnz / E:.0f} rows per element "
              f"({100 * near.nnz / (E * R.shape[0]):.0f} % of every row)")
        for k in sorted(args.ranks):
            fk = far.truncated(k)
            w0, w1 = errors(near_part + fk.evaluate(mesh, x, y, P), ref, N, E)
            coords = args.wheels * 12 * far.n_tiles * k
            print(f"  rank {k:3d} per tile: {100 * w0:.2f} % of the peak, {100 * w1:.2f} % of the local value; "
                  f"multiply-adds per step: coordinates {coords / 1e6:.2f} M, bases {R.shape[0] * k / 1e6:.2f} M, "
                  f"near field {args.wheels * 12 * near.nnz / E / 1e6:.2f} M")


if __name__ == "__main__":
    main()
