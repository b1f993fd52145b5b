"""Low-rank far field of the static correction (``cosim.bridge.residual_lowrank``), verified against
independent references:

* the randomized SVD against a dense SVD of the (small) far operator, formed column by column here:
  singular values, the spectral error against the optimal ``sigma_{r+1}`` (Eckart-Young), and the
  full rank reproducing the operator to round-off;
* the transpose product against the forward one (the residual flexibility is symmetric);
* near field + far field: exact within the radius for any rank, and with the full rank equal to the
  direct static FE solve (no modes involved) everywhere;
* the far-field error of a parked heavy truck on the 12 m plate against the direct static solve,
  measured for the ranks the docs quote (docs/local_stress.md);
* the deck envelope with the far-field columns through ``cosim run`` (full rank: the direct static solve).
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from test_static_correction import (
    PLATE,
    _plate_scenario,
    modal_static_outputs,
    truck_wheels,
)

from cosim.bridge import modal as mmod
from cosim.bridge import plate as plmod
from cosim.bridge import residual as rmod
from cosim.bridge import residual_lowrank as lr
from cosim.bridge.residual_io import read_lowrank, write_lowrank
from cosim.vehicles.models import vehicle_model

pytestmark = pytest.mark.verification

SMALL = plmod.PlateData(span=6.0, width=3.0, thickness=0.3, element_size=0.75)  # 8 x 4 elements, 45 nodes


@pytest.fixture(scope="module")
def small():
    st = plmod.build(SMALL)
    mm = mmod.modal_model_from_structure(st, n_modes=10)
    solver = rmod.StaticSolver(st)
    cut = rmod.build_residual(st, mm, radius=1.5, solver=solver)
    op = lr.FarOperator(st, mm, cut, solver)
    dense = op.matmat(np.eye(op.shape[1]))  # (R, 3 N): the scaled far operator, column by column
    return st, mm, solver, cut, op, dense


def test_output_operator_is_deck_outputs(small) -> None:
    st, *_ = small
    N = st.mesh.node_ids.size
    u = np.random.default_rng(3).standard_normal((N, 6, 4))
    ref = rmod.deck_outputs(st, u)
    assert np.max(np.abs(lr.output_operator(st) @ u.reshape(6 * N, 4) - ref)) < 1e-13 * np.max(np.abs(ref))


def test_transpose_product(small) -> None:
    *_, op, dense = small
    dense_t = op.rmatmat(np.eye(op.shape[0]))
    assert np.max(np.abs(dense_t.T - dense)) < 1e-12 * np.max(np.abs(dense))


def test_randomized_svd_against_dense_svd(small) -> None:
    """Rank 20, oversampling 10: with q = 2 power iterations the 10 leading singular values agree with
    LAPACK's to 1e-6 (measured 6e-8) and the spectral error is within 1 % of the optimal sigma_21
    (measured 0.1 %); q = 0 is off by 4 % and 90 % (Halko et al. 2011, section 10: q sharpens the decay)."""
    *_, op, dense = small
    s = np.linalg.svd(dense, compute_uv=False)
    U, sr, V = lr.randomized_svd(op.matmat, op.rmatmat, op.shape, 20, power=2)
    np.testing.assert_allclose(U.T @ U, np.eye(20), atol=1e-12)
    np.testing.assert_allclose(V.T @ V, np.eye(20), atol=1e-12)
    assert np.max(np.abs(sr[:10] - s[:10]) / s[:10]) < 1e-6
    assert np.max(np.abs(sr - s[:20]) / s[:20]) < 5e-3
    err = np.linalg.norm(dense - (U * sr) @ V.T, 2)
    assert s[20] <= err * (1 + 1e-10) and err < 1.01 * s[20]  # Eckart-Young: sigma_21 is the optimum
    U0, s0, V0 = lr.randomized_svd(op.matmat, op.rmatmat, op.shape, 20, power=0)
    assert np.linalg.norm(dense - (U0 * s0) @ V0.T, 2) > 1.2 * s[20]
    # full rank: the operator itself
    Uf, sf, Vf = lr.randomized_svd(op.matmat, op.rmatmat, op.shape, op.shape[1])
    assert np.max(np.abs((Uf * sf) @ Vf.T - dense)) < 1e-8 * np.max(np.abs(dense))


def _corrected(mm, near, low, mesh, x, y, P):
    return modal_static_outputs(mm, x, y, P) + near.evaluate(mesh, x, y, P) + low.U @ low.coordinates(mesh, x, y, P)


def test_full_rank_is_the_static_solution_and_near_field_is_exact(small) -> None:
    """Full rank: modes + near field + far field = the direct static FE solve at every row to 1e-8 of
    each kind's peak.  Rank 5: exact (1e-8) at every row within the radius of the wheel's element."""
    st, mm, solver, cut, op, _ = small
    mesh = st.mesh
    N = mesh.node_ids.size
    x, y, P = np.array([2.3]), np.array([0.4]), np.array([1.0e5])
    ref = rmod.static_deck_response(st, x, y, P, solver)
    full = lr.build_lowrank(st, mm, cut, op.shape[1], solver=solver)
    out = _corrected(mm, lr.near_minus_lowrank(cut, full), full, mesh, x, y, P)
    for sl in (slice(0, 3 * N, 3), slice(2, 3 * N, 3), slice(3 * N, None)):
        assert np.max(np.abs(out[sl] - ref[sl])) < 1e-8 * np.max(np.abs(ref[sl]))
    low = lr.build_lowrank(st, mm, cut, 5, solver=solver)
    out5 = _corrected(mm, lr.near_minus_lowrank(cut, low), low, mesh, x, y, P)
    e = int(mesh.locate(x, y)[0][0])
    near_rows = cut.element_block(e)[0]
    assert near_rows.size < 0.8 * ref.size
    for kind in range(9):
        sel = near_rows[lr.output_kinds(N, mesh.element_ids.size)[near_rows] == kind]
        peak = np.max(np.abs(ref[sel]))
        if peak > 0:
            assert np.max(np.abs(out5[sel] - ref[sel])) < 1e-8 * peak, kind
    far = np.setdiff1d(np.arange(ref.size), near_rows)
    assert np.max(np.abs(out5[far] - ref[far])) > 1e-4 * np.max(np.abs(ref[far]))  # rank 5 is not exact there


def test_lowrank_file_round_trip(small, tmp_path) -> None:
    st, mm, solver, cut, _, _ = small
    low = lr.build_lowrank(st, mm, cut, 4, solver=solver, attrs={"modes_key": "x"})
    back = read_lowrank(write_lowrank(low, tmp_path / "l.h5"))
    assert back.rank == 4 and back.radius == 1.5 and back.n_modes == 10 and back.attrs["modes_key"] == "x"
    for k in ("U", "W", "sigma"):
        np.testing.assert_array_equal(getattr(back, k), getattr(low, k))


@pytest.fixture(scope="module")
def plate30():
    st = plmod.build(PLATE)
    return st, mmod.modal_model_from_structure(st, n_modes=30), rmod.StaticSolver(st)


def stress_errors(approx: np.ndarray, ref: np.ndarray, N: int, E: int) -> tuple[float, float]:
    """Largest stress error / peak of each component, and the largest error / local value at the elements
    stressed above 10 % of the component's peak (the issue's metric), over the six components."""
    worst = worst_local = 0.0
    for comp in range(6):
        idx = 3 * N + comp + 6 * np.arange(E)
        err = np.abs(approx[idx] - ref[idx])
        peak = np.max(np.abs(ref[idx]))
        worst = max(worst, float(err.max() / peak))
        big = np.abs(ref[idx]) > 0.1 * peak
        worst_local = max(worst_local, float(np.max(err[big] / np.abs(ref[idx])[big])))
    return worst, worst_local


@pytest.mark.parametrize("radius, rank, bound, bound_local", [
    (2.5, 0, 0.05, 0.20),   # measured 4.3 %, 17.9 %
    (2.5, 40, 0.02, 0.06),  # measured 1.6 %, 4.7 %
    (2.5, 80, 0.006, 0.025),  # measured 0.48 %, 2.1 %
    (4.0, 80, 0.004, 0.03),  # measured 0.33 %, 2.6 %
])
def test_far_field_error_on_the_12m_plate(plate30, radius: float, rank: int, bound: float, bound_local: float) -> None:
    """Parked heavy truck on the 12 m x 6 m plate, 30 modes, against the direct static FE solve."""
    st, mm, solver = plate30
    mesh = st.mesh
    N, E = mesh.node_ids.size, mesh.element_ids.size
    x, y, P = truck_wheels(10.5, 0.3, mesh)
    ref = rmod.static_deck_response(st, x, y, P, solver)
    cut = rmod.build_residual(st, mm, radius=radius, solver=solver)
    if rank:
        low = lr.build_lowrank(st, mm, cut, rank, solver=solver)
        approx = _corrected(mm, lr.near_minus_lowrank(cut, low), low, mesh, x, y, P)
    else:
        approx = modal_static_outputs(mm, x, y, P) + cut.evaluate(mesh, x, y, P)
    worst, worst_local = stress_errors(approx, ref, N, E)
    assert worst < bound and worst_local < bound_local, (worst, worst_local)


def test_envelope_with_far_field_through_cosim_run(tmp_path) -> None:
    """``cosim run`` with a parked heavy truck on the 12 m plate, 10 modes, radius 1 m: with the far field
    of full rank the float32 deck envelopes equal the direct static solve (2e-6 of the peak) at every
    element and node; rank 0 (the cut-off) is far off; the stored histories are exact either way."""
    from cosim.pipeline.run import run_simulation

    st = plmod.build(PLATE)
    mesh = st.mesh
    N = mesh.node_ids.size
    solver = rmod.StaticSolver(st)
    truck = '[{ model = "heavy_truck", speed = 0.0, lane = 0, position = 10.5, offset = 0.3 }]'
    env = {}
    for rank in (0, 3 * N):
        sc = _plate_scenario(10, {"correction_radius": "1.0", "correction_rank": str(rank), "cache": "false"}, truck)
        out = run_simulation(sc, tmp_path / f"r{rank}.h5", progress=False, figures=False, report=False)
        with h5py.File(out) as f:
            assert f["bridge"].attrs.get("correction_rank", 0) == rank
        env[rank] = parked_envelope_errors(out, st, solver)
    assert env[3 * N][0] < 2e-6 and env[3 * N][1] < 2e-6 and env[3 * N][2] < 2e-6
    assert env[0][0] > 0.01
    assert math.isfinite(env[0][2])


def parked_envelope_errors(out, st, solver) -> tuple[float, float, float]:
    """Largest error / peak of the stress max, stress min and vertical displacement min envelopes of a run with
    the heavy truck parked at 10.5 m, 0.3 m off the centreline of the plate ``st``, against the direct static
    solve under the tyre forces the run stored."""
    mesh = st.mesh
    N = mesh.node_ids.size
    with h5py.File(out) as f:
        force = f["vehicles/contact_force"][-1, 0]
        env = (f["envelopes/stress_max"][...], f["envelopes/stress_min"][...], f["envelopes/displacement_min"][:, 0])
    vm = vehicle_model("heavy_truck")
    x, y, _ = truck_wheels(10.5 + float(np.min(vm.wheel_x)), 0.3, mesh)
    ref = rmod.static_deck_response(st, x, y, force, solver)
    ref_s, ref_w = ref[3 * N:].reshape(-1, 2, 3), ref[0:3 * N:3]

    def err(a, b):
        return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))

    return err(env[0], ref_s), err(env[1], ref_s), err(env[2], ref_w)


def prototype_static():
    """The prototype's 30 modes, its assembled structure and a factorisation of it: ``(modal, structure, solver)``."""
    from conftest import ROOT

    from cosim.pipeline.bridge import build_structure, modal_model_from_config
    from cosim.scenario.loading import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "prototype.toml", [])
    st = build_structure(sc.bridge)
    return modal_model_from_config(sc.bridge), st, rmod.StaticSolver(st)


@pytest.mark.slow
def test_far_field_on_the_prototype() -> None:
    """Parked heavy truck on the prototype's main span (front axle at x = 36.85 m, on the deck centreline),
    30 modes, radius 2.5 m, against the direct static FE solve; and one wheel with rank 20: exact within
    the radius.  Measured (docs/local_stress.md, sweep): largest stress error / component peak 47.6 % with
    the cut-off alone, 36.3 / 35.8 / 28.5 / 14.4 % with 10 / 20 / 40 / 80 residual modes; relative to the
    local value at the elements above 10 % of the peak 244 % -> 66 % (r = 80): the issue's 2 % is NOT met."""
    mm, st, solver = prototype_static()
    mesh = st.mesh
    N, E = mesh.node_ids.size, mesh.element_ids.size
    cut = rmod.build_residual(st, mm, radius=2.5, solver=solver)
    low = lr.build_lowrank(st, mm, cut, 80, solver=solver)
    near = lr.near_minus_lowrank(cut, low)
    x, y, P = truck_wheels(36.85, 0.0, mesh)
    ref = rmod.static_deck_response(st, x, y, P, solver)
    err0 = stress_errors(modal_static_outputs(mm, x, y, P) + cut.evaluate(mesh, x, y, P), ref, N, E)
    err80 = stress_errors(_corrected(mm, near, low, mesh, x, y, P), ref, N, E)
    assert err0[0] > 0.4 and err80[0] < 0.16 and err80[0] < 0.35 * err0[0], (err0, err80)
    assert err80[1] < 0.8, err80
    # one wheel: exact within the radius of its element
    x1, y1, P1 = np.array([37.3]), np.array([-1.1]), np.array([6.8e4])
    ref1 = rmod.static_deck_response(st, x1, y1, P1, solver)
    out1 = _corrected(mm, near, low, mesh, x1, y1, P1)
    rows = cut.element_block(int(mesh.locate(x1, y1)[0][0]))[0]
    kinds = lr.output_kinds(N, E)[rows]
    for kind in range(9):
        sel = rows[kinds == kind]
        if np.max(np.abs(ref1[sel])) > 0:
            assert np.max(np.abs(out1[sel] - ref1[sel])) < 1e-8 * np.max(np.abs(ref1[sel])), kind


def test_skipping_envelope_with_the_far_field() -> None:
    """The deck envelope with near field + 40 residual modes (``correction.lowrank``) under a truck crossing
    the 12 m plate: the same bits with and without skipping (the bound takes the far-field columns as
    modes), and every extreme equal to the float64 evaluation of modes + near + far field to float32
    rounding (1e-5 of the row's largest value)."""
    from test_envelope_skip import _fill, _modal_history

    from cosim.response.correction import StaticCorrection
    from cosim.response.envelope import DeckEnvelope

    st = plmod.build(PLATE)
    mm = mmod.modal_model_from_structure(st, n_modes=12)
    mesh = st.mesh
    solver = rmod.StaticSolver(st)
    cut = rmod.build_residual(st, mm, radius=rmod.DEFAULT_RADIUS, solver=solver)
    low = lr.build_lowrank(st, mm, cut, 40, solver=solver)
    corr = StaticCorrection(mesh, lr.near_minus_lowrank(cut, low))
    corr.lowrank = low
    n = 700  # a flush of 512 steps and one of 188
    t = 0.002 * np.arange(n)
    Q = _modal_history(mm, n, 5)
    length = float(mesh.grid_x[-1] - mesh.grid_x[0])
    base_x = np.array([0.0, -1.3, -5.0, -6.3])
    base_y = np.array([-0.9, 0.9, -0.9, 0.9])
    contacts = []
    for k in range(n):
        s = base_x + 12.0 * t[k] + 3.0
        on = (s >= 0.0) & (s <= length)
        f = 5e4 * (1 + 0.2 * np.sin(2 * math.pi * 3.0 * t[k] + np.arange(4)))
        contacts.append((s[on], base_y[on], f[on]))
    full = DeckEnvelope(mm, block=512, correction=corr, skip=False)
    fast = DeckEnvelope(mm, block=512, correction=corr, skip=True, run=40)
    assert full.A.shape[1] == mm.n_modes + 40
    _fill(full, t, Q, contacts, 4)
    _fill(fast, t, Q, contacts, 4)
    for a in ("vmin", "vmax", "tmin", "tmax"):
        assert np.array_equal(getattr(full, a), getattr(fast, a)), a
    # float64 reference: A q + near + U c at every step
    N = mesh.node_ids.size
    A = np.vstack([mm.shapes[:, [2, 1, 3], :].reshape(N * 3, -1), mm.stress.reshape(-1, mm.n_modes)])
    near = corr.influence
    x0, ymid = mesh.grid_x[0], 0.5 * (mesh.grid_y[0] + mesh.grid_y[-1])
    ref = np.empty((n, A.shape[0]))
    for k, (s, yy, f) in enumerate(contacts):
        ref[k] = A @ Q[k] + near.evaluate(mesh, s + x0, yy + ymid, f) + low.U @ low.coordinates(mesh, s + x0, yy + ymid, f)
    scale = np.max(np.abs(ref), axis=0)
    ok = scale > 0
    assert np.max(np.abs(fast.vmax - ref.max(axis=0))[ok] / scale[ok]) < 1e-5
    assert np.max(np.abs(fast.vmin - ref.min(axis=0))[ok] / scale[ok]) < 1e-5
