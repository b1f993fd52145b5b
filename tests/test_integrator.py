"""The coupled integrator against closed forms and independent solutions.

* moving force on a simply supported beam vs Fryba's series (computed here);
* second-order convergence in dt;
* sprung mass crossing the beam vs scipy's solve_ivp on the same modal equations;
* energy conservation in undamped free vibration; a parked vehicle settles to the
  static deflection of the modal model.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim.pipeline.bridge import modal_model_from_config
from cosim.scenario.model import ListedVehicle
from cosim.scenario.loading import loads_scenario
from cosim.coupling.integrator import CoupledIntegrator
from cosim.coupling.contact import DeckContact
from cosim.coupling.fleet import Fleet
from cosim.road.path import RoadPath
from cosim.traffic.listed import ListedTraffic
from cosim.core.units import G
from cosim.vehicles.models import vehicle_model

pytestmark = pytest.mark.verification

L, EI, MBAR = 25.0, 4.865e10, 18358.0
P = 56407.5  # N
W_STATIC = P * L**3 / (48.0 * EI)


@pytest.fixture(scope="module")
def beam():
    sc = loads_scenario(
        f"[bridge]\nmodel = \"beam\"\nspans = [{L}]\nEI = {EI}\nmass_per_length = {MBAR}\nn_modes = 12\n"
        "damping_ratio = 0.0\n", "beam.toml")
    return modal_model_from_config(sc.bridge, sc.base_dir)


def f1() -> float:
    return (np.pi / L) ** 2 * np.sqrt(EI / MBAR) / (2.0 * np.pi)


def fryba_midspan(alpha: float, n_terms: int = 99, n_theta: int = 40001) -> tuple[np.ndarray, np.ndarray]:
    """Midspan deflection / (P L^3 / 48 EI) of an undamped SS beam under a force crossing at alpha = v/(2 f1 L).

    Modal series with sin(n pi x / L) shapes (Fryba 1972), during the crossing and for
    one fundamental period after it.  Returns (theta = omega_1 t, ratio), deflection positive down.
    """
    te = np.pi / alpha  # omega_1 * L / v
    theta = np.linspace(0.0, te + 2.0 * np.pi, n_theta)
    out = np.zeros_like(theta)
    on = theta <= te
    for n in range(1, n_terms + 1, 2):  # even modes have a node at midspan
        r = alpha / n  # Omega_n / omega_n
        wn2 = n * n  # omega_n / omega_1
        amp = (96.0 / np.pi**4) * np.sin(n * np.pi / 2) / (n**4 * (1.0 - r * r))
        forced = amp * (np.sin(n * alpha * theta[on]) - r * np.sin(wn2 * theta[on]))
        out[on] += forced
        # free vibration after the force leaves: continue from the state at theta_e
        qe = amp * (np.sin(n * alpha * te) - r * np.sin(wn2 * te))
        vqe = amp * (n * alpha * np.cos(n * alpha * te) - r * wn2 * np.cos(wn2 * te))
        tt = theta[~on] - te
        out[~on] += qe * np.cos(wn2 * tt) + vqe / wn2 * np.sin(wn2 * tt)
    return theta, out


def simulate(modal, vehicles: list[ListedVehicle], duration: float, dt: float, approach: float = 10.0,
             record=None, static_start: bool = True):
    """Run listed vehicles over a modal model in memory; ``record(k, t, integ, fleet, result)`` per step."""
    path = RoadPath(approach=approach, bridge=float(modal.mesh.grid_x[-1]), exit=approach, lanes=1,
                    lane_width=3.66, periodic=False)
    src = ListedTraffic(path, tuple(vehicles), 0.01)
    integ = CoupledIntegrator(modal.omega, modal.damping, dt, DeckContact(modal, path, None))
    fleet = Fleet(integ, lambda vid, c: (f"v{vid}", lambda: vehicle_model(vehicles[vid])))
    frame = src.frame_at(0.0)
    fleet.sync(frame)
    if static_start:
        integ.static_solve(*fleet.kinematics(frame)[:2])
    n = int(round(duration / dt))
    for k in range(1, n + 1):
        t = k * dt
        frame = src.frame_at(t)
        fleet.sync(frame)
        res = integ.step(*fleet.kinematics(frame))
        if record is not None:
            record(k, t, integ, fleet, res)
    return integ, fleet


def midspan_row(modal) -> np.ndarray:
    return modal.shape_at(np.array([L / 2]), np.array([0.0])).w[0]


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.5])
def test_moving_force_matches_fryba_series(beam, alpha: float) -> None:
    v = 2.0 * alpha * f1() * L
    phi_mid = midspan_row(beam)
    hist = []
    dt = 1.0 / (f1() * 400)
    simulate(beam, [ListedVehicle(model="moving_force", weight=P, speed=v, position=0.0)],
             duration=L / v + 1.0 / f1(), dt=dt, record=lambda k, t, i, f, r: hist.append(-phi_mid @ i.q))
    peak = max(hist) / W_STATIC
    _, ref = fryba_midspan(alpha)
    print(f"alpha = {alpha}: DAF {peak:.5f} vs Fryba {ref.max():.5f} ({peak / ref.max() - 1:+.2e})")
    assert peak == pytest.approx(ref.max(), rel=0.01), (peak, ref.max())
    # and tighter than the 1 % required: report the actual agreement
    assert abs(peak / ref.max() - 1.0) < 0.005


def test_second_order_convergence_in_dt(beam) -> None:
    """Halving dt divides the error by 4.  Three modes keep omega_max dt small enough to be in the
    asymptotic range at these steps (with 12 modes the 590 Hz mode has omega dt ~ 5 at the coarsest step)."""
    beam = beam.select(np.arange(3))
    alpha = 0.3
    v = 2.0 * alpha * f1() * L
    phi_mid = midspan_row(beam)
    t_obs = 0.7 * L / v  # a fixed instant during the crossing
    vals = []
    for div in (50, 100, 200, 400):
        dt = t_obs / (div * 4)
        out = {}

        def rec(k, t, i, f, r, out=out, dt=dt):
            if abs(t - t_obs) < 0.25 * dt:
                out["w"] = -phi_mid @ i.q

        simulate(beam, [ListedVehicle(model="moving_force", weight=P, speed=v)], duration=t_obs + 0.5 * dt,
                 dt=dt, record=rec)
        vals.append(out["w"])
    vals = np.array(vals)
    e = np.abs(np.diff(vals))
    orders = np.log2(e[:-1] / e[1:])
    assert np.all(orders > 1.8) and np.all(orders < 2.2), orders


def test_sprung_mass_matches_solve_ivp(beam) -> None:
    m_v, k_v, v = 5750.0, 1.595e6, 27.7778
    phi_mid = midspan_row(beam)
    dt = 2.0e-4
    rows = []

    def rec(k, t, integ, fleet, res):
        acc = integ.a[0, 0] if integ.count else np.nan
        rows.append((t, -phi_mid @ integ.q, acc))

    duration = L / v
    simulate(beam, [ListedVehicle(model="sprung_mass", weight=m_v * G, stiffness=k_v, damping=0.0, speed=v,
                                  position=0.0)], duration=duration, dt=dt, record=rec, static_start=True)
    t_c, w_c, a_c = np.array(rows).T

    # independent: the modal equations of the Euler-Bernoulli beam with its exact modes
    # sin(n pi x / L) sqrt(2 / (m L)) and omega_n = (n pi / L)^2 sqrt(EI / m), integrated by DOP853
    m = beam.n_modes
    nn = np.arange(1, m + 1)
    om = (nn * np.pi / L) ** 2 * np.sqrt(EI / MBAR)
    norm = np.sqrt(2.0 / (MBAR * L))
    phi_mid_ref = norm * np.sin(nn * np.pi / 2)

    def shapes(x):
        return norm * np.sin(nn * np.pi * x / L)

    def rhs(t, y):
        q, qd, u, ud = y[:m], y[m:2 * m], y[2 * m], y[2 * m + 1]
        phi = shapes(min(max(v * t, 0.0), L))
        Pw = m_v * G - k_v * (u - phi @ q)  # tyre force on the deck, + down
        qdd = -om**2 * q - phi * Pw
        udd = -k_v * (u - phi @ q) / m_v
        return np.concatenate([qd, qdd, [ud, udd]])

    sol = solve_ivp(rhs, (0.0, t_c[-1]), np.zeros(2 * m + 2), method="DOP853", rtol=1e-10, atol=1e-13,
                    t_eval=t_c, max_step=1e-3)
    w_ref = -(np.array([phi_mid_ref]) @ sol.y[:m])[0]
    u_dd_ref = np.array([rhs(t, sol.y[:, i])[2 * m + 1] for i, t in enumerate(t_c)])
    # peak midspan deflection within 0.5 % (the issue), histories close throughout
    print(f"sprung mass: peak deflection {w_c.max():.6e} vs {w_ref.max():.6e} m, "
          f"peak acceleration {np.abs(a_c).max():.4f} vs {np.abs(u_dd_ref).max():.4f} m/s2")
    assert w_c.max() == pytest.approx(w_ref.max(), rel=0.005)
    assert np.abs(w_c - w_ref).max() < 0.01 * np.abs(w_ref).max()
    assert np.abs(a_c).max() == pytest.approx(np.abs(u_dd_ref).max(), rel=0.01)
    assert np.abs(a_c - u_dd_ref).max() < 0.03 * np.abs(u_dd_ref).max()


def test_undamped_free_vibration_conserves_energy(beam) -> None:
    v = 25.0
    energies = []
    t_exit = (L + 10.0) / v

    def rec(k, t, integ, fleet, res):
        if t > t_exit + 0.05:
            energies.append(integ.bridge_energy())

    integ, fleet = simulate(beam, [ListedVehicle(model="sprung_mass", weight=5750 * G, stiffness=1.595e6,
                                                 damping=2000.0, speed=v)],
                            duration=t_exit + 1.0, dt=5e-4, record=rec)
    e = np.array(energies)
    assert e[0] > 0
    assert np.abs(e / e[0] - 1.0).max() < 1e-9
    assert fleet.left == 1


def test_parked_vehicle_settles_to_static_deflection() -> None:
    sc = loads_scenario(
        f"[bridge]\nmodel = \"beam\"\nspans = [{L}]\nEI = {EI}\nmass_per_length = {MBAR}\nn_modes = 12\n"
        "damping_ratio = 0.2\n", "beam.toml")
    modal = modal_model_from_config(sc.bridge, sc.base_dir)
    phi_mid = midspan_row(modal)
    x = 0.3 * L
    spec = ListedVehicle(model="sprung_mass", weight=P, stiffness=1.595e6, damping=5.0e4, speed=0.0,
                         position=x)
    integ, _ = simulate(modal, [spec], duration=4.0, dt=2e-3, static_start=False)
    # static deflection of the modal model under P at x, and Euler-Bernoulli beam theory
    phi_x = modal.shape_at(np.array([x]), np.array([0.0])).w[0]
    w_modal = -(phi_mid * phi_x / modal.omega**2).sum() * P
    a, xo = x, L / 2  # load at a, observed at xo > a: w = P a (L - xo) (L^2 - a^2 - (L - xo)^2) / (6 EI L)
    w_beam = -P * a * (L - xo) * (L**2 - a**2 - (L - xo) ** 2) / (6 * EI * L)
    w = phi_mid @ integ.q
    assert w == pytest.approx(w_modal, rel=1e-4)
    assert w == pytest.approx(w_beam, rel=2e-3)


def test_rest_forces_after_the_static_start(beam) -> None:
    """The tyre forces of the static start (the run's t = 0 sample): each vehicle's vertical tyre forces sum to its
    weight, on the bridge and off it; on the bridge they are those :meth:`deck_contacts` gives; and the first step
    from rest changes them by little (the start is an equilibrium)."""
    truck = ListedVehicle(model="heavy_truck", speed=0.0, position=12.0)
    car = ListedVehicle(model="car", speed=0.0, position=-3.0)  # on the approach road
    vehicles = [truck, car]
    path = RoadPath(approach=10.0, bridge=float(beam.mesh.grid_x[-1]), exit=10.0, lanes=1, lane_width=3.66,
                    periodic=False)
    src = ListedTraffic(path, tuple(vehicles), 0.01)
    integ = CoupledIntegrator(beam.omega, beam.damping, 2e-3, DeckContact(beam, path, None))
    fleet = Fleet(integ, lambda vid, c: (f"v{vid}", lambda: vehicle_model(vehicles[vid])))
    frame = src.frame_at(0.0)
    fleet.sync(frame)
    s, y, _ = fleet.kinematics(frame)
    integ.static_solve(s, y)
    F = integ.rest_forces(s, y)
    for slot, vid in enumerate(integ.ids.tolist()):
        vm = vehicle_model(vehicles[vid])
        assert np.nansum(F[slot]) == pytest.approx(vm.mass * G, rel=1e-9)
        assert np.count_nonzero(np.isfinite(F[slot])) == vm.n_wheels
    deck = integ.deck_contacts(s, y)
    truck_slot = int(np.flatnonzero(integ.ids == 0)[0])
    on = np.sort(deck.deck_force[deck.deck_vehicle == truck_slot])
    np.testing.assert_allclose(on, np.sort(F[truck_slot][np.isfinite(F[truck_slot])]), rtol=1e-12)
    frame = src.frame_at(2e-3)
    fleet.sync(frame)
    integ.step(*fleet.kinematics(frame))
    np.testing.assert_allclose(integ.contact_forces(np.arange(integ.count)), F, rtol=1e-3)
