"""The EMTL sampled where wheels cross the node columns (``output.emtl_sampling = "crossings"``).

A wheel's bilinear share of a node is a hat function of its position: the node's load peaks when the wheel is
over the node's grid column, which is in general between two structural steps.  Sampled at the steps only, a
node's peak is missed by up to ``v dt / (2 dx)`` of the wheel load and the Miner sums (exponent 1 / C1 = 12.8)
by much more, depending on dt and on where the steps fall.  Checked here against:

* the closed form: a constant force at constant speed gives every node on its row lines the peak ``-F w_y``
  (to round-off), at any dt and start offset, the first and last columns included;
* an independent construction: the per-node load sequences built in numpy (the step samples and, at each
  crossing, the exact bilinear distribution of every wheel at its interpolated position) through the numpy
  counters of ``tests/reference/counting_numpy.py`` give the same envelope and Miner sums;
* convergence: with a time-varying wheel load, the damage with crossings at a coarse dt equals the damage of
  step sampling at a dt 100 times finer (which tends to the continuous one), while step sampling at the coarse
  dt is far off.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from reference import counting_numpy

from cosim.bridge.deck import DeckMesh
from cosim.loads.emtl import EMTLAccumulator

pytestmark = pytest.mark.verification

GX = np.concatenate([np.linspace(0.0, 6.0, 7), np.linspace(6.0, 12.0, 4)[1:]])  # 1 m, then 2 m cells
GY = np.array([-3.0, -1.0, 0.5, 3.0])
C1 = 0.0784


def mesh() -> DeckMesh:
    return DeckMesh.structured(GX, GY)


def drive(acc: EMTLAccumulator, wheels, dt: float, n_steps: int, crossings: bool, block: int = 7):
    """Feed ``acc`` block by block; ``wheels`` = [(x0, y, v, F(t))]: position x0 + v t [m], load F(t) [N]."""
    rng = np.random.default_rng(3)
    k = 1
    while k <= n_steps:
        nb = min(int(rng.integers(1, block + 1)), n_steps - k + 1)  # blocks of varying length
        xs, ys, Ps, vs, slots, offs, times = [], [], [], [], [], [0], []
        for b in range(nb):
            t = (k + b) * dt
            times.append(t)
            for i, (x0, y, v, F) in enumerate(wheels):  # each wheel its own vehicle slot
                x = x0 + v * t
                if GX[0] <= x <= GX[-1]:
                    xs.append(x)
                    ys.append(y)
                    Ps.append(F(t))
                    vs.append(v)
                    slots.append(i)
            offs.append(len(xs))
        res = types.SimpleNamespace(deck_s=np.array(xs, float) - GX[0], deck_y=np.array(ys, float),
                                    deck_force=np.array(Ps, float), offsets=np.array(offs),
                                    deck_vehicle=np.array(slots, np.int64))
        acc.add_block(res, np.array(times), np.array(vs, float) if crossings else None, dt)
        k += nb
    return acc


def hat(g: np.ndarray, i: int, x: float) -> float:
    """The bilinear weight of grid line ``i`` at ``x`` (0 outside its two cells)."""
    if i > 0 and g[i - 1] <= x <= g[i]:
        return (x - g[i - 1]) / (g[i] - g[i - 1])
    if i + 1 < g.size and g[i] <= x <= g[i + 1]:
        return (g[i + 1] - x) / (g[i + 1] - g[i])
    return 0.0


def exact_loads(wheels, t: float) -> np.ndarray:
    """Node loads (negative downward) of the wheels at time t, from the hat functions (independent of the code)."""
    out = np.zeros((GY.size, GX.size))
    for x0, y, v, F in wheels:
        x = x0 + v * t
        if not (GX[0] <= x <= GX[-1] and GY[0] <= y <= GY[-1]):
            continue
        for j in range(GY.size):
            wy = hat(GY, j, y)
            if wy:
                for i in range(GX.size):
                    out[j, i] -= F(t) * wy * hat(GX, i, x)
    return out.ravel()


@pytest.mark.parametrize("dt", [0.0005, 0.002, 0.005, 0.02])
@pytest.mark.parametrize("x0", [-0.613, -1.0, -2.777])  # off the deck at the first step (no step before it)
def test_a_moving_force_gives_every_node_its_full_share(dt, x0) -> None:
    F, v, y = 100e3, 25.0, 0.2  # y between rows 1 (-1.0) and 2 (0.5): weights 0.2 and 0.8
    wheels = [(x0, y, v, lambda t: F)]
    n = round((GX[-1] - x0 + 1.0) / v / dt)
    cross = drive(EMTLAccumulator(mesh(), C1=C1, dt=dt), wheels, dt, n, True)
    steps = drive(EMTLAccumulator(mesh(), C1=C1, dt=dt), wheels, dt, n, False)
    wy = {1: (0.5 - y) / 1.5, 2: (y + 1.0) / 1.5}
    for j, w in wy.items():
        row = slice(j * GX.size, (j + 1) * GX.size)
        np.testing.assert_allclose(cross.emtl_min[row], -F * w, rtol=1e-12)
        assert np.all(steps.emtl_min[row] >= -F * w * (1 + 1e-12))
    # the time of each peak: when the wheel is over the column
    np.testing.assert_allclose(cross.emtl_min_time[GX.size:2 * GX.size], (GX - x0) / v, atol=1e-9)
    # a node's whole history is one hat: one passage of load F w_y, one rainflow half cycle 0 -> peak -> 0 (the
    # residue), the same at every node of a row whatever dt
    z = cross.miner_sums()
    for j, w in wy.items():
        row = slice(j * GX.size, (j + 1) * GX.size)
        np.testing.assert_allclose(z["passage"][row], (F * w / cross.P_ref) ** (1 / C1), rtol=1e-9)
        np.testing.assert_allclose(z["rainflow"][row], z["rainflow"][row][3], rtol=1e-9)
    if dt >= 0.002 and x0 != -1.0:  # steps miss the peaks (x0 = -1.0 puts the steps on the 1 m columns)
        assert steps.emtl_min[GX.size:2 * GX.size].max() > -F * wy[1] * (1 - 1e-4)


def test_the_counters_see_the_crossings_in_time_order() -> None:
    """Per node, the samples are the step values and, at each crossing of its column or a neighbour column inside
    a step (the kinks of its load: the peak and the feet of a wheel's share), the exact load there (two axles,
    two wheel lines, a faster wheel between them, constant loads): through the numpy counters they give the
    kernel's envelope and sums."""
    dt, n = 0.004, 260
    wheels = [(-0.37, -2.1, 23.0, lambda t: 70e3), (-0.37, 1.3, 23.0, lambda t: 70e3),
              (-1.67, -2.1, 23.0, lambda t: 45e3), (-1.67, 1.3, 23.0, lambda t: 45e3),
              (-4.05, 0.6, 31.0, lambda t: 30e3)]
    acc = drive(EMTLAccumulator(mesh(), C1=C1, gate=1.0, passage_threshold=1.0, dt=dt), wheels, dt, n, True)
    N = GX.size * GY.size
    seqs: list[list[tuple[float, float]]] = [[] for _ in range(N)]
    prev = None
    for k in range(1, n + 1):
        t1 = k * dt
        now = exact_loads(wheels, t1)
        if prev is not None:  # the crossings of the columns inside (t1 - dt, t1)
            events = []
            for x0, y, v, _F in wheels:
                xa, xb = x0 + v * (t1 - dt), x0 + v * t1
                for i in np.flatnonzero((GX > xa) & (GX < xb)):
                    ts = t1 - dt + (GX[i] - xa) / v
                    L = exact_loads(wheels, ts)
                    for j in range(GY.size):  # the peak of column i's hat, the feet of its neighbours'
                        for c in range(max(i - 1, 0), min(i + 2, GX.size)):
                            if GY[0] <= y <= GY[-1] and hat(GY, j, y) > 0:
                                events.append((ts, j * GX.size + c, L[j * GX.size + c]))
            for ts, node, val in sorted(events):
                seqs[node].append((ts, val))
        for node in range(N):
            seqs[node].append((t1, now[node]))
        prev = now
    rf_ref, pc_ref, emin = np.zeros(N), np.zeros(N), np.zeros(N)
    for node, s in enumerate(seqs):
        vals = np.array([v for _, v in s])
        rf = counting_numpy.StreamingRainflow(1, C1=C1, gate=1.0)
        pc = counting_numpy.PassageCounter(1, C1=C1, threshold=1.0)
        for v in vals:
            rf.update(np.array([v]))
            pc.update(np.array([v]))
        rf_ref[node], pc_ref[node] = rf.miner_sum()[0], pc.miner_sum()[0]
        emin[node] = min(0.0, vals.min())
    z = acc.miner_sums()
    np.testing.assert_allclose(acc.emtl_min, emin, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(z["rainflow"], rf_ref, rtol=1e-8, atol=1e-30)
    np.testing.assert_allclose(z["passage"], pc_ref, rtol=1e-8, atol=1e-30)
    assert z["rainflow"].max() > 0 and z["passage"].max() > 0


def test_the_damage_with_crossings_does_not_depend_on_dt() -> None:
    """A wheel whose load varies (10 Hz, +-25 %): with crossings the Miner sums at dt = 2 ms and 5 ms are within
    2.4 % and 6.5 % of step sampling at 0.05 ms (the continuous limit; the rest is the load's own variation
    between the steps), step sampling at 2 ms and 5 ms is 30 % and 51 % off."""
    v, y = 24.0, -0.4

    def F(t):
        return 80e3 * (1.0 + 0.25 * np.sin(2 * np.pi * 10.0 * t + 0.3))

    wheels = [(-0.55, y, v, F)]
    T = (GX[-1] + 1.0) / v

    def sums(dt, crossings):
        acc = drive(EMTLAccumulator(mesh(), C1=C1, dt=dt), wheels, dt, round(T / dt), crossings, block=50)
        return acc.miner_sums(), acc.emtl_min

    fine, fine_min = sums(0.00005, False)
    loaded = fine["passage"] > 0.01 * fine["passage"].max()
    for dt, tol_cross, min_err_steps in ((0.002, 0.03, 0.25), (0.005, 0.07, 0.45)):
        cross, cross_min = sums(dt, True)
        coarse, _ = sums(dt, False)
        for kind in ("passage", "rainflow"):
            err_cross = np.abs(cross[kind][loaded] / fine[kind][loaded] - 1).max()
            err_steps = np.abs(coarse[kind][loaded] / fine[kind][loaded] - 1).max()
            assert err_cross < tol_cross, (dt, kind, err_cross)
            assert err_steps > min_err_steps, (dt, kind, err_steps)
        np.testing.assert_allclose(cross_min[loaded], fine_min[loaded], rtol=6e-3)
