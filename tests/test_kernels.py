"""The compiled step (cosim.coupling.kernel) against independent evaluations and the numpy oracles.

* shape rows against the numpy contact evaluation (tests/reference/integrator_numpy.py), against
  ModalModel.shape_at (cosim.bridge.deck) and a central difference of it;
* roughness against the numpy Hermite (tests/reference/interpolation_numpy.py) and the profile's
  own Eq. 4 sum (RoadProfile.direct_sum);
* the LU solve against LAPACK (numpy) on matrices that need pivoting;
* whole steps against the numpy step (tests/reference/integrator_numpy.py, the former numpy
  backend; the integrator is verified against Fryba, solve_ivp and energy conservation in
  test_integrator.py) on random fleets: vehicles on and off the deck, partly beside it, lateral
  contacts, moving forces only, random states, the ring seam, vehicles entering and leaving; the
  iterative modal solve against the direct one;
* the verification problems of test_integrator.py run by both in lockstep;
* the traffic frames and fast paths (StepInterpolant, CATraffic) against their numpy forms and the
  Hermite form of the step cubic; the EMTL distribution against its numpy form;
* the backend switch (COSIM_BACKEND) and the road types the compiled step accepts.

Tolerance: 1e-10 relative (max-norm) for whole steps; the observed agreement is ~1e-13.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from reference import distribution_numpy, integrator_numpy, interpolation_numpy
from reference.integrator_numpy import NumpyIntegrator

from cosim import numerics
from cosim.bridge import modal as modal_mod
from cosim.bridge import prototype
from cosim.bridge.prototype import PrototypeData
from cosim.core.errors import ConfigError
from cosim.core.units import G
from cosim.coupling import kernel as kernels
from cosim.coupling.contact import DeckContact
from cosim.coupling.fleet import Fleet
from cosim.coupling.integrator import CoupledIntegrator
from cosim.numerics import grid, hermite, linalg
from cosim.pipeline.bridge import modal_model_from_config
from cosim.pipeline.setup import road_profile
from cosim.road.path import RoadPath
from cosim.road.roughness import RoadProfile
from cosim.scenario.loading import loads_scenario
from cosim.scenario.model import ListedVehicle
from cosim.traffic.base import TrafficFrame
from cosim.traffic.interpolate import StepInterpolant
from cosim.traffic.listed import ListedTraffic
from cosim.vehicles.models import vehicle_model

pytestmark = pytest.mark.consistency

SMALL = PrototypeData(spans=(12.0, 15.0), elements_per_span=(6, 8), n_girders=3, strips_between_girders=2)
TOL = 1e-10
CLASSES = ("car", "light_truck", "heavy_truck")


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """Max-norm relative difference of ``a`` from ``b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, (a.shape, b.shape)
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.fixture(scope="module")
def small():
    return modal_mod.modal_model_from_structure(prototype.build(SMALL), n_modes=8)


@pytest.fixture(scope="module")
def beam():
    sc = loads_scenario("[bridge]\nmodel = \"beam\"\nspans = [25.0]\nEI = 4.865e10\nmass_per_length = 18358.0\n"
                        "n_modes = 12\ndamping_ratio = 0.0\n", "beam.toml")
    return modal_model_from_config(sc.bridge, sc.base_dir)


def ring(modal, approach: float = 15.0, lanes: int = 2) -> RoadPath:
    length = float(modal.mesh.grid_x[-1] - modal.mesh.grid_x[0])
    return RoadPath(approach=approach, bridge=length, exit=approach, lanes=lanes, lane_width=3.0, periodic=True)


def pair(modal, path, road, dt=0.002):
    """The numpy oracle and the compiled integrator on the same model, both with linear tyres (the oracle's
    model: the random states below pull some wheels; unilateral contact is verified in test_contact.py)."""
    return [cls(modal.omega, modal.damping, dt, DeckContact(modal, path, road), unilateral=False)
            for cls in (NumpyIntegrator, CoupledIntegrator)]


def compare(ref: CoupledIntegrator, fast: CoupledIntegrator, r_ref, r_fast, slots=None) -> None:
    """The oracle and the compiled step agree to TOL.  Displacements and forces are compared relative to their own size;
    velocities and accelerations, which Newmark forms from differences of displacements
    (qd = 2/h dq - qd, qdd = 4/h^2 dq - 4/h qd - qdd), relative to the scale that round-off in the
    displacements reaches them with (2/h |q| and 4/h^2 |q|), since that is their conditioning."""
    h = ref.dt
    for x, xd, xdd in (("q", "qd", "qdd"), ("u", "v", "a")):
        X, Xd, Xdd = (np.abs(getattr(ref, n)).max(initial=0.0) for n in (x, xd, xdd))
        for name, scale in ((x, X), (xd, max(Xd, 2.0 / h * X)), (xdd, max(Xdd, 4.0 / h * Xd, 4.0 / h**2 * X))):
            a, b = getattr(fast, name), getattr(ref, name)
            assert a.shape == b.shape
            assert np.abs(a - b).max(initial=0.0) <= TOL * max(scale, 1e-300), name
    np.testing.assert_array_equal(r_fast.deck_vehicle, r_ref.deck_vehicle)
    for name in ("deck_s", "deck_y", "deck_force"):
        assert rel(getattr(r_fast, name), getattr(r_ref, name)) <= TOL, name
    if ref.count:
        slots = np.arange(ref.count) if slots is None else slots
        fr, ff = ref.contact_forces(slots), fast.contact_forces(slots)
        np.testing.assert_array_equal(np.isnan(ff), np.isnan(fr))
        ok = ~np.isnan(fr)
        assert rel(ff[ok], fr[ok]) <= TOL


# -- pieces ------------------------------------------------------------------------------------


def test_shape_rows_match_the_modal_model(small) -> None:
    """Kernel rows = the numpy contact evaluation = ModalModel.shape_at (vertical w, lateral v), and
    speed x dw/dx of both = speed x a central difference of w."""
    path = ring(small)
    contact = DeckContact(small, path, None)
    Xd, Xdi = contact.kernel_data()
    rng = np.random.default_rng(3)
    n = 400
    s = rng.uniform(0.0, contact.length, n)
    s[:4] = [0.0, contact.length, contact.length / 2, 12.0]  # ends and the interior support
    y = rng.uniform(contact.y_lo, contact.y_hi, n)
    y[4:6] = [contact.y_lo, contact.y_hi]
    speed = rng.uniform(0.0, 30.0, n)
    vert = rng.random(n) < 0.5
    phi, phiv = kernels.deck_shapes(s, y, vert, speed, Xd, Xdi)
    x, yy = s + contact.x0, y + contact.y_mid
    sh = small.shape_at(x, yy)
    assert sh.on_deck.all()
    ref = np.where(vert[:, None], sh.w, sh.v)
    assert rel(phi, ref) <= 1e-12
    w, dwdx, v = integrator_numpy.deck_shapes(contact, s, y)
    assert rel(phi, np.where(vert[:, None], w, v)) <= 1e-12
    assert rel(phiv[vert], (speed[:, None] * dwdx)[vert]) <= 1e-12
    eps = 1e-5
    inner = vert & (s > eps) & (s < contact.length - eps)
    fd = (small.shape_at(x + eps, yy).w - small.shape_at(x - eps, yy).w) / (2 * eps)
    assert rel(phiv[inner], (speed[:, None] * fd)[inner]) <= 1e-6  # O(eps^2) central difference
    assert np.all(phiv[~vert] == 0.0)


def test_roughness_matches_the_spectral_sum() -> None:
    rng = np.random.default_rng(5)
    road = RoadProfile.generate(2e-5, 223.7, rng, origin=-75.0, tracks="independent")
    s = rng.uniform(-200.0, 400.0, 300)  # outside one period too (periodic profile)
    for track in (0, 1):
        r = np.array([hermite.periodic_hermite(si, track, road._r, road._d, road.origin, road.dx)[0] for si in s])
        d = np.array([hermite.periodic_hermite(si, track, road._r, road._d, road.origin, road.dx)[1] for si in s])
        r_ref, d_ref = interpolation_numpy.periodic_hermite(road, s, track)  # the numpy oracle
        assert rel(r, r_ref) <= 1e-12 and rel(d, d_ref) <= 1e-10
        r_arr, d_arr = road.evaluate(s, track)  # the array wrapper: the same compiled function
        assert np.array_equal(r_arr, r) and np.array_equal(d_arr, d)
        # and the independent sum of Eq. 4, within the a-priori cubic Hermite bound h^4 / 384 max|r^(4)|
        bound = road.dx**4 / 384.0 * np.sum(road.amplitudes * (2 * np.pi * road.frequencies) ** 4)
        assert np.max(np.abs(r - road.direct_sum(s, track))) <= bound


def test_lu_solve_with_pivoting() -> None:
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 30):
        A = rng.normal(size=(n, n))
        A[np.arange(n), np.arange(n)] = 0.0  # no pivot-free elimination possible
        if n == 1:
            A[0, 0] = 3.0
        b = rng.normal(size=n)
        x = linalg.lu_solve(A.copy(), b.copy())
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
        assert np.max(np.abs(A @ x - b)) < 1e-12 * np.max(np.abs(A)) * np.max(np.abs(x)) * n


def test_acm_polynomial_matches_the_numpy_monomials() -> None:
    """acm.basis (compiled, products of s2, t2, st) = the monomials s**k t**l of the numpy oracle, to 1 ulp."""
    from reference.acm_numpy import acm_basis

    from cosim.numerics import acm

    rng = np.random.default_rng(37)
    s = np.concatenate([rng.uniform(-1.0, 1.0, 500), [-1.0, 0.0, 1.0, 0.5]])
    t = np.concatenate([rng.uniform(-1.0, 1.0, 500), [1.0, 0.0, -1.0, -0.25]])
    B = acm.basis(s, t)
    assert B.shape == (504, 6, 12)
    for row, ref in enumerate(acm_basis(s, t)):
        np.testing.assert_allclose(B[:, row], ref, rtol=4.5e-16, atol=1e-300)
    np.testing.assert_array_equal(B[-4:], np.stack(acm_basis(s[-4:], t[-4:]), axis=1))  # exact at dyadic points
    assert acm.basis(0.3, -0.7).shape == (6, 12)


def test_grid_lookup_equals_searchsorted(small) -> None:
    """grid.locate (a guess on the mean spacing and a walk) = np.searchsorted, on and between grid lines,
    off the grid; the bilinear weights = the numpy corner products, to the bit."""
    gx = np.asarray(small.mesh.grid_x, float)
    gy = np.asarray(small.mesh.grid_y, float)
    rng = np.random.default_rng(41)
    x = np.concatenate([rng.uniform(gx[0] - 3.0, gx[-1] + 3.0, 400), gx, gx[:-1] + 1e-12])
    y = np.concatenate([rng.uniform(gy[0] - 3.0, gy[-1] + 3.0, 400), np.resize(gy, gx.size), np.resize(gy, gx.size - 1)])
    for got, want in zip(grid.locate(gx, gy, x, y), distribution_numpy.locate(gx, gy, x, y)):
        np.testing.assert_array_equal(got, want)
    _, a, b, _ = grid.locate(gx, gy, x, y)
    np.testing.assert_array_equal(grid.bilinear_weights(a, b), distribution_numpy.bilinear_weights(a, b))
    uneven = np.array([0.0, 0.1, 5.0, 5.2, 9.0, 30.0])  # far from uniform: long walks
    z = rng.uniform(-1.0, 31.0, 300)
    np.testing.assert_array_equal(grid.locate(uneven, uneven, z, z[::-1])[0],
                                  distribution_numpy.locate(uneven, uneven, z, z[::-1])[0])


def test_correction_lookup_equals_searchsorted(small) -> None:
    """The static correction's element lookup (``correction._local``, and ``contact_cells`` over many contacts) =
    the cell of ``np.searchsorted(g, x, "right") - 1`` clipped to the grid and the local coordinates of that
    cell, to the bit: on and between grid lines, off the grid, on an uneven grid, and for NaN and infinities."""
    from cosim.response import correction as cm

    def want(x, y, gx, gy):
        i = min(max(int(np.searchsorted(gx, x, side="right")) - 1, 0), gx.size - 2)
        j = min(max(int(np.searchsorted(gy, y, side="right")) - 1, 0), gy.size - 2)
        a = min(max(2.0 * (x - gx[i]) / (gx[i + 1] - gx[i]) - 1.0, -1.0), 1.0)
        b = min(max(2.0 * (y - gy[j]) / (gy[j + 1] - gy[j]) - 1.0, -1.0), 1.0)
        return j * (gx.size - 1) + i, a, b

    rng = np.random.default_rng(43)
    uneven = np.array([0.0, 0.1, 5.0, 5.2, 9.0, 30.0])
    for gx, gy in ((np.asarray(small.mesh.grid_x, float), np.asarray(small.mesh.grid_y, float)), (uneven, np.array([0.0, 2.0, 2.5, 7.0, 7.1, 12.0]))):
        x = np.concatenate([rng.uniform(gx[0] - 3.0, gx[-1] + 3.0, 300), gx, gx + 1e-12, gx - 1e-12,
                            [np.nan, np.inf, -np.inf, 0.5]])
        y = np.concatenate([rng.uniform(gy[0] - 3.0, gy[-1] + 3.0, 300), np.resize(gy, 3 * gx.size),
                            [0.5, np.nan, 1.0, -np.inf]])
        ce, ca, cb = np.empty(x.size, np.int64), np.empty(x.size), np.empty(x.size)
        cm.contact_cells(x, y, gx, gy, 0.0, 0.0, ce, ca, cb)
        for k in range(x.size):
            w = want(x[k], y[k], gx, gy)
            got = cm._local(x[k], y[k], gx, gy)
            assert got[0] == ce[k] == w[0]
            np.testing.assert_array_equal([got[1], got[2], ca[k], cb[k]], [w[1], w[2], w[1], w[2]])


def test_history_extremes_equal_argmin_argmax() -> None:
    """``column_extremes`` (the selected histories' extremes over every step) = the numpy expression it replaces:
    ``argmin``/``argmax`` along the steps (first step attaining the extreme, ties included), then a strict
    comparison with the running value; a column with a NaN is left alone.  Several blocks in a row."""
    from cosim.response.envelope_kernel import column_extremes

    rng = np.random.default_rng(47)
    n = 12
    lo, hi, tlo, thi = np.full(n, np.inf), np.full(n, -np.inf), np.zeros(n), np.zeros(n)
    want = [lo.copy(), hi.copy(), tlo.copy(), thi.copy()]
    for block in range(6):
        k = [1, 50, 7, 50, 3, 50][block]
        a = np.round(rng.normal(0.0, 1.0 + block, (k, n)), 1)  # rounded: ties between steps
        a[:, 3] = 0.25  # a constant column: the first step keeps the time
        if block == 2:  # a NaN beside a new extreme: the column is left alone
            a[0, 5], a[1, 5], a[2, 5] = -100.0, np.nan, 100.0
        t = 0.002 * (block * 100 + np.arange(k))
        column_extremes(a, t, lo, hi, tlo, thi)
        wlo, whi, wtlo, wthi = want
        i = a.argmin(axis=0)
        v = np.take_along_axis(a, i[None], axis=0)[0]
        u = v < wlo
        wlo[u], wtlo[u] = v[u], t[i][u]
        i = a.argmax(axis=0)
        v = np.take_along_axis(a, i[None], axis=0)[0]
        u = v > whi
        whi[u], wthi[u] = v[u], t[i][u]
        for got, w in zip((lo, hi, tlo, thi), want):
            np.testing.assert_array_equal(got, w)
    assert tlo[3] == 0.0 and thi[3] == 0.0
    assert -100.0 < lo[5] and hi[5] < 100.0


def test_gather_rows_equals_take() -> None:
    """The skipping envelope's row gather = ``np.take(A, idx, axis=0)``: repeated, unsorted and edge rows."""
    from cosim.response.envelope_kernel import gather_rows

    A = np.random.default_rng(53).normal(size=(97, 30)).astype(np.float32)
    for idx in (np.array([0, 96, 5, 5, 40]), np.arange(97), np.zeros(0, np.int64)):
        out = np.empty((len(idx), 30), np.float32)
        gather_rows(A, idx.astype(np.int64), out)
        np.testing.assert_array_equal(out, np.take(A, idx, axis=0))


# -- whole steps against the numpy oracle ----------------------------------------------------


def _random_fleet(integs, path, rng, nv, models):
    types = rng.integers(0, len(models), nv)
    s = rng.uniform(path.s_min, path.s_max, nv)
    y = rng.uniform(-5.0, 5.0, nv)  # some contacts beside the deck (lateral edge at ~ +-3.4 m)
    for it in integs:
        idx = [it.register(name, vehicle_model(spec)) for name, spec in models]
        it.add(np.arange(nv), np.array([idx[t] for t in types]), s, y)
        it.static_solve(s, y)
    return s, y


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_states_one_step(small, seed: int) -> None:
    """Random fleet, random modal and vehicle states (every term of the step excited), road on both tracks."""
    rng = np.random.default_rng(seed)
    path = ring(small)
    road = RoadProfile.generate(1e-4, path.length, rng, origin=path.s_min, tracks="independent")
    ref, fast = pair(small, path, road)
    models = [(c, c) for c in CLASSES] + [("force", ListedVehicle(model="moving_force", weight=5e4))]
    s, y = _random_fleet((ref, fast), path, rng, 12, models)
    q = rng.normal(0, 1e-3, ref.m)
    u = rng.normal(0, 1e-3, ref.u.shape) * (ref.u != 0)  # padded DOFs stay zero
    for it in (ref, fast):
        it.q, it.qd, it.qdd = q.copy(), 10 * q.copy(), 100 * q.copy()
        it.u, it.v, it.a = u.copy(), 10 * u.copy(), 100 * u.copy()
    speed = rng.uniform(0.0, 30.0, len(s))
    r0, r1 = ref.step(s, y, speed), fast.step(s, y, speed)
    assert len(r0.deck_s) > 0
    compare(ref, fast, r0, r1)


@pytest.mark.parametrize("seed", [3, 4])
def test_runs_across_the_deck_and_the_ring_seam(small, seed: int) -> None:
    rng = np.random.default_rng(seed)
    path = ring(small)
    road = RoadProfile.generate(1e-4, path.length, rng, origin=path.s_min, tracks="identical")
    ref, fast = pair(small, path, road)
    s0, y = _random_fleet((ref, fast), path, rng, 9, [(c, c) for c in CLASSES])
    speed = rng.uniform(15.0, 30.0, len(s0))
    lane_change = rng.normal(0, 0.5, len(s0))
    counts = []
    for k in range(1, 301):
        t = 0.002 * k
        s = path.wrap(s0 + speed * t)
        yk = y + lane_change * np.sin(t)
        r0, r1 = ref.step(s, yk, speed), fast.step(s, yk, speed)
        counts.append(len(r0.deck_s))
        if k % 50 == 0:
            compare(ref, fast, r0, r1)
    compare(ref, fast, r0, r1)
    assert max(counts) > min(counts)  # wheels came onto and left the deck
    sweeps, direct, steps = fast.solver_stats[1:]
    assert direct == 0 and steps == 300 and sweeps <= 6 * steps


def test_moving_forces_only_and_empty_deck(small) -> None:
    rng = np.random.default_rng(11)
    path = ring(small)
    ref, fast = pair(small, path, None)
    models = [("f1", ListedVehicle(model="moving_force", weight=3e4)),
              ("f2", ListedVehicle(model="moving_force", weight=9e4))]
    s0, y = _random_fleet((ref, fast), path, rng, 5, models)
    y[:] = 0.0
    speed = np.full(5, 20.0)
    for k in range(1, 201):
        s = path.wrap(s0 + speed * 0.002 * k)
        r0, r1 = ref.step(s, y, speed), fast.step(s, y, speed)
    compare(ref, fast, r0, r1)
    # everything off the deck
    off = np.full(5, path.s_min + 1.0)
    r0, r1 = ref.step(off, y, speed), fast.step(off, y, speed)
    assert len(r1.deck_s) == 0
    compare(ref, fast, r0, r1)


def test_direct_solve_equals_iterative(small) -> None:
    rng = np.random.default_rng(12)
    path = ring(small)
    road = RoadProfile.generate(1e-4, path.length, rng, origin=path.s_min)
    _, it_iter = pair(small, path, road)
    _, it_direct = pair(small, path, road)
    it_direct.solver_stats[0] = 0  # sweep limit 0: always the LU solve
    s0, y = _random_fleet((it_iter, it_direct), path, rng, 10, [(c, c) for c in CLASSES])
    speed = rng.uniform(15.0, 30.0, len(s0))
    for k in range(1, 101):
        s = path.wrap(s0 + speed * 0.002 * k)
        r0, r1 = it_direct.step(s, y, speed), it_iter.step(s, y, speed)
    compare(it_direct, it_iter, r0, r1)
    assert it_direct.solver_stats[2] == 100 and it_iter.solver_stats[2] == 0


def test_vehicles_entering_and_leaving(small) -> None:
    """Listed vehicles on an open road through Fleet: slots appear and disappear mid-run."""
    length = float(small.mesh.grid_x[-1] - small.mesh.grid_x[0])
    path = RoadPath(approach=10.0, bridge=length, exit=10.0, lanes=2, lane_width=3.0, periodic=False)
    rng = np.random.default_rng(13)
    road = road_profile(loads_scenario("[road]\nroughness = \"poor\"\n", "r.toml").road, path, rng)
    vehicles = (ListedVehicle(model="heavy_truck", speed=25.0, lane=0, position=-10.0),
                ListedVehicle(model="car", speed=30.0, lane=1, enter=0.3, position=-5.0),
                ListedVehicle(model="sprung_mass", weight=5e4, stiffness=1.6e6, damping=1e3, speed=20.0, lane=1,
                              enter=0.6, position=-8.0),
                ListedVehicle(model="moving_force", weight=4e4, speed=28.0, lane=0, enter=0.9, position=-10.0))
    src = ListedTraffic(path, vehicles, 0.01)
    integs = pair(small, path, road)
    fleets = [Fleet(it, lambda vid, c: (f"v{vid}", lambda vid=vid: vehicle_model(vehicles[vid]))) for it in integs]
    frame = src.frame_at(0.0)
    for f, it in zip(fleets, integs):
        f.sync(frame)
        it.static_solve(*f.kinematics(frame)[:2])
    seen = set()
    for k in range(1, 1251):
        frame = src.frame_at(0.002 * k)
        res = []
        for f, it in zip(fleets, integs):
            f.sync(frame)
            res.append(it.step(*f.kinematics(frame)))
        seen.add(integs[0].count)
        if k % 125 == 0:
            compare(integs[0], integs[1], res[0], res[1])
    assert fleets[0].entered == fleets[1].entered == 4 and fleets[0].left == fleets[1].left >= 1
    assert len(seen) >= 3


# -- the verification problems, oracle and compiled step in lockstep -------------------------------------------


@pytest.mark.parametrize("kind", ["moving_force", "sprung_mass"])
def test_verification_problems_lockstep(beam, kind: str) -> None:
    """The undamped 12-mode beam of test_integrator.py, oracle and compiled step in lockstep over the whole run.

    Histories are compared normwise (largest difference / largest value over the run): on this
    undamped problem round-off differences are carried along without decay, and one-ulp noise
    added to the reference's own state each step moves it by the same ~1e-11.
    """
    L = 25.0
    spec = (ListedVehicle(model="moving_force", weight=56407.5, speed=20.0) if kind == "moving_force"
            else ListedVehicle(model="sprung_mass", weight=5750 * G, stiffness=1.595e6, damping=2000.0, speed=25.0))
    path = RoadPath(approach=10.0, bridge=L, exit=10.0, lanes=1, lane_width=3.66, periodic=False)
    src = ListedTraffic(path, (spec,), 0.01)
    integs = pair(beam, path, None, dt=5e-4)
    fleets = [Fleet(it, lambda vid, c: ("v", lambda: vehicle_model(spec))) for it in integs]
    frame = src.frame_at(0.0)
    for f, it in zip(fleets, integs):
        f.sync(frame)
        it.static_solve(*f.kinematics(frame)[:2])
    hist = {name: ([], []) for name in ("q", "u", "force")}
    for k in range(1, int((L + 20.0) / spec.speed / 5e-4) + 200):
        frame = src.frame_at(5e-4 * k)
        for side, (f, it) in enumerate(zip(fleets, integs)):
            f.sync(frame)
            res = it.step(*f.kinematics(frame))
            hist["q"][side].append(it.q.copy())
            if it.count:
                hist["u"][side].append(it.u[0].copy())
                hist["force"][side].append(np.nan_to_num(it.contact_forces(np.array([0]))[0]))
    for name, (ref, fast) in hist.items():
        ref, fast = np.array(ref), np.array(fast)
        assert rel(fast, ref) <= TOL, name
    assert fleets[0].left == fleets[1].left == 1


# -- traffic fast path -------------------------------------------------------------------------------


def _frames(rng, path, n=15):
    ids = np.arange(n)
    s0 = rng.uniform(path.s_min, path.s_max, n)
    v0 = rng.uniform(0.0, 30.0, n)
    v1 = np.maximum(v0 + rng.normal(0.0, 3.0, n), 0.0)
    v0[0] = v1[0] = 0.0  # a stopped vehicle
    s1 = path.wrap(s0 + 0.05 * (v0 + v1))
    z = np.zeros(n)
    f0 = TrafficFrame(10.0, ids, z, s0, rng.normal(0, 3, n), z, v0, z)
    f1 = TrafficFrame(10.1, ids, z, s1, rng.normal(0, 3, n), z, v1, z)
    return f0, f1


def test_kinematics_equal_the_interpolated_frames() -> None:
    """StepInterpolant.at (compiled) = its numpy form; kinematics and the fast path (also its block form)
    = the frame's values."""
    rng = np.random.default_rng(17)
    for periodic in (True, False):
        path = RoadPath(periodic=periodic)
        f0, f1 = _frames(rng, path)
        interp = StepInterpolant(f0, f1, path)
        ref = interpolation_numpy.StepFrames(f0, f1, path)
        rows = rng.permutation(len(f1))[:10].astype(np.int64)
        fn = interp.kinematics_fn(rows)
        for t in np.linspace(10.0, 10.1, 11):
            f = interp.at(t)
            for got, want in zip((f.s, f.y, f.speed, f.accel), ref.at(t)):
                np.testing.assert_array_equal(got, want)  # the same arithmetic
            want = np.stack([f.s[rows], f.y[rows], f.speed[rows]])
            np.testing.assert_array_equal(interp.kinematics(t, rows), want)
            np.testing.assert_array_equal(fn(t), want)
        # the block form of the fast path: every time of a block in one call, the same values
        times = 10.0 + 0.002 * np.arange(1, 51)
        dest = np.empty((len(times), 3, len(rows)))
        fn.many(times, dest)
        for b, t in enumerate(times):
            np.testing.assert_array_equal(dest[b], fn(t))


# -- the backend switch and the roads of the compiled step ------------------------------------------


def test_check_backend(monkeypatch) -> None:
    assert numerics.check_backend() == numerics.BACKEND == "numba"
    for ok in ("numba", " NUMBA "):
        monkeypatch.setenv("COSIM_BACKEND", ok)
        assert numerics.check_backend() == "numba"
    monkeypatch.setenv("COSIM_BACKEND", "python")  # valid, but only before import
    with pytest.raises(ConfigError, match="before Python starts"):
        numerics.check_backend()
    monkeypatch.setenv("COSIM_BACKEND", "bogus")
    with pytest.raises(ConfigError) as err:
        numerics.check_backend()
    assert err.value.key == "COSIM_BACKEND" and err.value.value == "bogus"
    assert "'numba', 'python'" in str(err.value)
    with pytest.raises(ConfigError, match="COSIM_BACKEND"):
        CoupledIntegrator(np.ones(2), np.zeros(2), 0.002, None)


def test_cli_rejects_a_bad_backend_at_once() -> None:
    """``COSIM_BACKEND=bogus cosim ...``: exit code 2 and one line naming the variable (no traceback)."""
    env = dict(os.environ, COSIM_BACKEND="bogus", PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "cosim", "vehicles"], env=env, capture_output=True, text=True,
                       check=False, cwd=ROOT, timeout=120)
    assert p.returncode == 2
    assert "COSIM_BACKEND" in p.stderr and "'numba', 'python'" in p.stderr and "Traceback" not in p.stderr


PYTHON_BACKEND_SCRIPT = """
import numpy as np
from cosim import numerics
from cosim.coupling import kernel
from cosim.numerics import acm, grid, hermite
assert numerics.check_backend() == "python" and not hasattr(kernel.coupled_step, "py_func")
rng = np.random.default_rng(1)
s, t = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
gx, gy = np.cumsum(rng.uniform(0.5, 1.5, 9)), np.cumsum(rng.uniform(0.5, 1.5, 5))
x, y = rng.uniform(gx[0], gx[-1], 7), rng.uniform(gy[0], gy[-1], 7)
rr, rd = rng.normal(size=(2, 50)), rng.normal(size=(2, 50))
out = np.empty(45)
grid.grid_distribute(x, y, rng.uniform(1, 2, 7), gx, gy, -1.0, out)
np.save({path!r}, np.concatenate([acm.basis(s, t).ravel(), np.concatenate(grid.locate(gx, gy, x, y)[1:3]), out,
                                  np.concatenate(hermite.periodic_hermite_many(x, np.arange(7) % 2, rr, rd, 0.3, 0.1)),
                                  hermite.step_cubics(s, s + 1.0, t, t, 0.1).ravel()]))
"""


def test_python_backend_runs_the_same_kernels(tmp_path) -> None:
    """``COSIM_BACKEND=python``: the kernels run uncompiled and give the compiled results (polynomial, lookup,
    EMTL distribution, roughness, step cubics)."""
    path = tmp_path / "python.npy"
    env = dict(os.environ, COSIM_BACKEND="python", PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-c", PYTHON_BACKEND_SCRIPT.format(path=str(path))], env=env, check=True,
                   cwd=ROOT, timeout=300)
    env["COSIM_BACKEND"] = "numba"
    path_c = tmp_path / "numba.npy"
    subprocess.run([sys.executable, "-c", PYTHON_BACKEND_SCRIPT.replace('== "python" and not', '== "numba" and')
                    .format(path=str(path_c))], env=env, check=True, cwd=ROOT, timeout=300)
    np.testing.assert_array_equal(np.load(path), np.load(path_c))  # the same IEEE operations: to the bit


def test_python_backend_runs_a_whole_case_to_the_bit(tmp_path) -> None:
    """The moving-force verification case under ``COSIM_BACKEND=python`` and ``numba``: every dataset equal."""
    import h5py

    out = {}
    for backend in ("python", "numba"):
        out[backend] = tmp_path / f"{backend}.h5"
        env = dict(os.environ, COSIM_BACKEND=backend, PYTHONPATH=str(ROOT))
        subprocess.run([sys.executable, "-m", "cosim", "-q", "run",
                        str(ROOT / "scenarios" / "verification" / "moving_force_beam.toml"), "-o", str(out[backend]),
                        "--no-figures", "--no-report"], env=env, check=True, cwd=tmp_path, timeout=600,
                       capture_output=True)
    with h5py.File(out["python"]) as a, h5py.File(out["numba"]) as b:
        names = []
        a.visititems(lambda k, o: names.append(k) if isinstance(o, h5py.Dataset) else None)
        assert {"modal/q", "vehicles/contact_force", "emtl/nodes", "fatigue/damage_per_hour"} <= set(names)
        for k in names:
            x, y = a[k][()], b[k][()]
            if x.dtype.names:
                assert all(np.array_equal(x[f], y[f], equal_nan=x[f].dtype.kind == "f") for f in x.dtype.names), k
            else:
                assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), k


def test_roads_without_a_grid_are_refused(small) -> None:
    path = ring(small)

    class Smooth:  # a road object with evaluate() only: the compiled step cannot use it
        def evaluate(self, s, track=0):
            return np.zeros_like(s), np.zeros_like(s)

    with pytest.raises(TypeError, match="profile grid"):
        DeckContact(small, path, Smooth())


def test_step_interpolant_is_the_monotone_hermite_cubic() -> None:
    """The power-form coefficients of StepInterpolant equal hermite_positions (Hermite form) at every tau,
    with slopes limited (a nearly stopped vehicle) and stopped vehicles, across the ring seam."""
    from reference.interpolation_numpy import hermite_positions

    rng = np.random.default_rng(23)
    path = RoadPath()
    n = 40
    s0 = rng.uniform(path.s_min, path.s_max, n)
    v0 = rng.uniform(0.0, 30.0, n)
    v1 = np.maximum(v0 + rng.normal(0.0, 5.0, n), 0.0)
    v0[:2] = v1[:2] = 0.0
    d = 0.05 * (v0 + v1)
    d[2:6] *= 0.01  # Fritsch-Carlson limiting active
    z = np.zeros(n)
    f0 = TrafficFrame(1.0, np.arange(n), z, s0, z, z, v0, z)
    f1 = TrafficFrame(1.1, np.arange(n), z, path.wrap(s0 + d), z, z, v1, z)
    interp = StepInterpolant(f0, f1, path)
    for tau in np.linspace(0.0, 1.0, 9):
        f = interp.at(1.0 + 0.1 * tau)
        s, v, a = hermite_positions(s0, s0 + d, v0, v1, 0.1, tau)
        np.testing.assert_allclose(f.s, path.wrap(s), rtol=0, atol=1e-12)
        np.testing.assert_allclose(f.speed, v, rtol=0, atol=1e-11)
        np.testing.assert_allclose(f.accel, a, rtol=0, atol=1e-9)


def test_ca_kinematics_equal_the_ca_frames() -> None:
    """CATraffic.frame_at (compiled) = its numpy form; its fast path (kinematics_fn) = the frame's values."""
    from cosim.traffic.ca import CATraffic

    sc = loads_scenario('[traffic]\nsource = "ca"\nstep = 1.0\ndensity = 33.0\n[run]\nwarmup = 0.0\n', "ca.toml")
    ca = CATraffic.from_scenario(sc, 5)
    ca.reset()
    rng = np.random.default_rng(29)
    changed = 0
    for _ in range(30):
        ca.step()
        rows = rng.permutation(ca.n_vehicles).astype(np.int64)
        changed += int(np.isfinite(ca._lc_t0).sum())
        fn = ca.kinematics_fn(ca.frame_at(ca.time - 1.0), rows, ca.time)
        for t in ca.time - 1.0 + np.array([0.0, 0.002, 0.37, 0.5, 1.0]):
            f = ca.frame_at(t)
            for got, want in zip((f.s, f.y, f.speed, f.accel), interpolation_numpy.ca_frame(ca, t)):
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(fn(t), np.stack([f.s[rows], f.y[rows], f.speed[rows]]))
    assert changed > 0  # lane changes were exercised


def test_grid_distribute_equals_the_grid_distributor(small) -> None:
    """grid.grid_distribute (the EMTL) gives the numpy distribution's node loads to the bit."""
    mesh = small.mesh
    gx, gy = np.asarray(mesh.grid_x, float), np.asarray(mesh.grid_y, float)
    rng = np.random.default_rng(31)
    x = rng.uniform(gx[0] - 1.0, gx[-1] + 1.0, 200)  # some off the deck
    y = rng.uniform(gy[0] - 1.0, gy[-1] + 1.0, 200)
    x[:4] = [gx[0], gx[-1], gx[3], gx[-1]]  # on grid lines and corners
    y[:4] = [gy[0], gy[-1], gy[1], gy[0]]
    P = rng.uniform(1e3, 6e4, 200)
    out = np.empty(len(gx) * len(gy))
    for sign in (1.0, -1.0):
        grid.grid_distribute(x, y, P, gx, gy, sign, out)
        np.testing.assert_array_equal(out, sign * distribution_numpy.grid_distribute(gx, gy, x, y, P))
    on = (x >= gx[0]) & (x <= gx[-1]) & (y >= gy[0]) & (y <= gy[-1])
    assert out.sum() == pytest.approx(-P[on].sum(), rel=1e-12)  # loads are conserved
