"""CATraffic: the TrafficSource contract and the stated interpolation on the prototype ring."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

import traffic_contract as tc
from cosim.scenario.model import CAConfig, CATypeConfig, TrafficConfig
from cosim.scenario.loading import loads_scenario
from cosim.core.errors import ConfigError
from cosim.road.path import RoadPath
from cosim.traffic.base import TrafficSource
from cosim.traffic.ca import CATraffic

pytestmark = pytest.mark.verification

PATH = RoadPath()  # 75 + 73.7 + 75 m, 3 lanes of 3.66 m
CONF = TrafficConfig(source="ca", step=1.0)  # 33 veh/km/lane, 50/30/20 %
COMPOSITION = {"car": 0.5, "light_truck": 0.3, "heavy_truck": 0.2}
SAMPLES = 50  # frames per 1 s step (0.02 s apart)


def make(seed=1, conf=CONF, path=PATH):
    return CATraffic(path, conf, seed)


@functools.lru_cache(maxsize=None)
def _recording(seed: int = 1, n_steps: int = 200) -> tc.Recording:
    return tc.record(lambda: make(seed), n_steps=n_steps, samples_per_step=SAMPLES)


# ---------------------------------------------------------------- contract
def test_protocol():
    assert isinstance(make(), TrafficSource)


@pytest.mark.parametrize("seed", [0, 1])
def test_contract_suite(seed):
    """Arrays, ids, s on the path, monotone, |ds/dt - speed|, no jumps at updates, lateral, count, composition.

    Speed tolerance 0.05 m/s: the trapezoid error of a cubic over 0.02 s is
    dt^2 |s'''| / 12 <= 0.02 m/s for |s'''| <= 630 m/s^3 (a 4-cell step).
    Lateral: a CA vehicle may change lane in two consecutive 1 s updates while
    its 3 s lateral motion is under way, so it can be up to two lane widths from
    the centre of its target lane, and the re-targeted Hermite reaches lateral
    speeds above the 1.83 m/s smoothstep peak (2.86 m/s was the largest seen
    over 6 seeds x 600 s); the bounds here are 2 lane widths and 4 m/s.
    """
    rec = _recording(seed, 200)
    tc.check_all(rec, COMPOSITION, periodic=True, speed_tol=0.05, continuity_tol=1e-9,
                 max_lateral_speed=4.0, max_lane_offset=2.0)


def test_contract_is_not_vacuous():
    """The recording crosses the ring seam, has lane changes and stopping vehicles."""
    rec = _recording()
    ends = [f for f, k in zip(rec.frames, rec.step_of) if abs(f.time - k * rec.traffic_step) < 1e-12]
    s = np.array([f.s for f in ends])
    lane = np.array([f.lane for f in ends])
    v = np.array([f.speed for f in ends])
    assert np.any(np.diff(s, axis=0) < -100.0)  # wrapped from the exit road to the approach
    assert np.count_nonzero(np.diff(lane, axis=0)) >= 10
    assert np.any(v == 0.0) and v.max() > 29.0


def test_vehicles_and_info():
    src = make()
    f = src.frame_at(0.0)
    n = round(33.0 * PATH.length / 1000.0 * 3)
    assert len(f) == n == 22
    assert np.array_equal(f.ids, np.arange(22))
    names = f.class_names()
    assert [int(np.count_nonzero(names == c)) for c in ("car", "light_truck", "heavy_truck")] == [11, 7, 4]
    info = src.vehicle_info()
    assert info[5] == (names[5], "ca.5") and len(info) == 22


def test_cells_map_exactly_onto_the_path():
    """30 cells of 223.7/30 m; at update instants s is the front edge of the vehicle's front cell."""
    src = make()
    assert src.cells == 30 and src.scale == pytest.approx(223.7 / 30, rel=1e-15)
    for _ in range(20):
        src.step()
        f = src.frame_at(src.time)
        x = src.ca_state()["x"]
        expect = PATH.s_min + np.mod((x + 1) * src.scale, PATH.length)
        assert np.allclose(f.s, expect, atol=1e-9)
        assert np.array_equal(f.lane, src.ca_state()["lane"])


def test_interpolation_is_the_stated_cubic():
    """Over every step: Simpson's rule with the frame speeds gives ds exactly (the path is a cubic),
    the mean speed is ds / 1 s, node speeds satisfy the monotonicity box m <= 3 min(secants),
    and a vehicle that stands during a step has zero speed at both ends."""
    rec = _recording()
    h = rec.traffic_step
    by_step: dict[int, list] = {}
    for f, k in zip(rec.frames, rec.step_of):
        by_step.setdefault(k, []).append(f)
    secants = []
    node_v = []
    for k in sorted(by_step):
        fr = by_step[k]
        a, mid, b = fr[0], fr[len(fr) // 2], fr[-1]
        ds = tc._ds(rec.path, a.s, b.s)
        simpson = h / 6.0 * (a.speed + 4.0 * mid.speed + b.speed)
        assert np.allclose(ds, simpson, atol=1e-8), k
        secants.append(ds / h)
        node_v.append(a.speed)
        stand = ds == 0.0
        assert np.all(a.speed[stand] == 0.0) and np.all(b.speed[stand] == 0.0)
    sec = np.array(secants)
    nv = np.array(node_v)[1:]  # speed at the start of step j = node between secants j-1 and j
    bound = 3.0 * np.minimum(sec[:-1], sec[1:])
    assert np.all(nv <= bound + 1e-9)
    # centred difference where the limiter is inactive (most nodes)
    centred = 0.5 * (sec[:-1] + sec[1:])
    active = centred > bound + 1e-12
    assert np.allclose(nv[~active], centred[~active], atol=1e-9)
    assert np.mean(active) < 0.5


def test_free_running_vehicle_constant_speed():
    """One car alone (p = 0): speed vmax * scale = 4 * 223.7 / 30 m/s, constant, zero acceleration."""
    conf = TrafficConfig(
        source="ca", step=1.0, lanes=1, density=4.5, composition={"car": 1.0},
        ca=CAConfig(types={"car": CATypeConfig(cells=1, vmax=4, p=0.0)}),
    )
    src = make(3, conf, dataclasses.replace(PATH, lanes=1))
    assert src.n_vehicles == 1
    for _ in range(10):
        src.step()
        for t in np.linspace(src.time - 1.0, src.time, 7):
            f = src.frame_at(t)
            assert f.speed[0] == pytest.approx(4 * 223.7 / 30, rel=1e-12)
            assert abs(f.accel[0]) < 1e-9


def test_lane_changes_are_smooth():
    """Each lane change starts at the old lane centre with zero lateral speed (when the previous one
    has finished), reaches the new centre after lane_change_duration and never exceeds the smoothstep
    peak 1.5 * lane_width / duration; y is C1 (bounded second differences)."""
    rec = _recording()
    D = CONF.ca.lane_change_duration
    times = np.array([f.time for f in rec.frames])
    y = np.array([f.y for f in rec.frames])
    lane = np.array([f.lane for f in rec.frames])
    dt = times[1] - times[0]
    n_checked = 0
    for i in range(y.shape[1]):
        # lane switches: the frame lane changes at the start of the step that makes the change
        sw = np.flatnonzero(np.diff(lane[:, i]) != 0) + 1
        for j in sw:
            t0 = times[j - 1] if times[j] - times[j - 1] > 0 else times[j]
            prev = [s for s in sw if s < j]
            nxt = [s for s in sw if s > j]
            isolated = (not prev or times[j] - times[prev[-1]] >= D - 1e-9) and (not nxt or times[nxt[0]] - t0 >= D - 1e-9)
            if not isolated:
                continue
            old_c = float(PATH.lane_center(lane[j - 1, i]))
            new_c = float(PATH.lane_center(lane[j, i]))
            assert y[j - 1, i] == pytest.approx(old_c, abs=1e-9)
            k_end = np.flatnonzero(times >= t0 + D - 1e-9)
            if k_end.size:
                assert y[k_end[0], i] == pytest.approx(new_c, abs=1e-6)
                seg = slice(j - 1, k_end[0] + 1)
                vy = np.abs(np.diff(y[seg, i])) / dt
                assert vy.max() <= 1.5 * PATH.lane_width / D + 1e-6
                n_checked += 1
    assert n_checked >= 5
    # C1: the second difference of y is O(dt^2) everywhere (no kinks): |y''| <= 6 * lane_width / D^2 * 2
    keep = np.concatenate(([True], np.diff(times) > 0))  # drop the duplicate instants at updates
    d2 = np.abs(np.diff(y[keep], n=2, axis=0))
    assert d2.max() <= 12.0 * PATH.lane_width / D**2 * dt**2 * 1.5


def test_reproducible_and_reset():
    def trace(src, n=30):
        out = []
        for _ in range(n):
            src.step()
            f = src.frame_at(src.time - 0.3)
            out.append(np.concatenate([f.s, f.y, f.speed, f.lane]))
        return np.array(out)

    a = trace(make(5))
    b = trace(make(5))
    c = trace(make(6))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    src = make(5)
    trace(src, 10)
    src.reset()
    assert src.time == 0.0
    assert np.array_equal(trace(src), a)
    g1 = CATraffic(PATH, CONF, np.random.default_rng(9))
    g2 = CATraffic(PATH, CONF, np.random.default_rng(9))
    assert np.array_equal(trace(g1), trace(g2))


def test_warmup_and_clock():
    src = make()
    assert src.time == 0.0 and src.model.step_index == 300 + 3  # warm-up + one-step look-ahead history
    src.step()
    src.step()
    assert src.time == 2.0
    src.frame_at(1.0)
    src.frame_at(2.0)
    with pytest.raises(ValueError):
        src.frame_at(0.9)
    with pytest.raises(ValueError):
        src.frame_at(2.1)
    short = CATraffic(PATH, CONF, 1, warmup_steps=0)
    assert short.model.step_index == 3


def test_from_scenario():
    text = """
[run]
dt = 0.005
warmup = 10.0
[traffic]
source = "ca"
step = 1.0
density = 20.0
[traffic.ca]
cell_length = 5.0
"""
    sc = loads_scenario(text)
    src = CATraffic.from_scenario(sc, np.random.default_rng(1))
    assert src.cells == round(223.7 / 5.0) == 45
    assert src.n_vehicles == round(20.0 * 0.2237 * 3)
    assert src.path.length == pytest.approx(223.7)


def test_bad_input():
    with pytest.raises(ConfigError, match="traffic.boundary"):
        CATraffic(dataclasses.replace(PATH, periodic=False), CONF, 1)
    with pytest.raises(ConfigError, match="traffic.step"):
        CATraffic(PATH, TrafficConfig(source="ca"), 1)
    with pytest.raises(ConfigError, match="traffic.density"):
        CATraffic(PATH, dataclasses.replace(CONF, density=150.0), 1)
    with pytest.raises(ConfigError, match="traffic.lanes"):
        CATraffic(dataclasses.replace(PATH, lanes=2), CONF, 1)


# ---------------------------------------------------------------- the contract checks can fail
class _Tampered:
    """A CATraffic whose frames are altered by ``fn(frame, inner, t)`` (to show the checks bite)."""

    def __init__(self, fn):
        self.inner = make(1)
        self.fn = fn
        self.path = self.inner.path
        self.traffic_step = self.inner.traffic_step
        self.classes = self.inner.classes

    def reset(self):
        self.inner.reset()

    def step(self):
        self.inner.step()

    def warm_up(self, n):
        for _ in range(n):
            self.step()

    @property
    def step_index(self):
        return self.inner.step_index

    @property
    def time(self):
        return self.inner.time

    def frame_at(self, t):
        return self.fn(self.inner.frame_at(t), self.inner, t)

    @property
    def current(self):
        return self.frame_at(self.time)

    def vehicle_info(self):
        return self.inner.vehicle_info()

    def close(self):
        self.inner.close()

    def kinematics_fn(self, frame, rows, t_last):
        return None  # no fast path: the tampered frames only

    def incidents(self):
        return None

    def vehicle_model_spec(self, vehicle_id):
        return None


def _linear(f, inner, t):
    """Constant speed inside each step (the secant): speeds jump at updates."""
    a, b = inner.frame_at(inner.time - 1.0), inner.frame_at(inner.time)
    v = tc._ds(PATH, a.s, b.s) / 1.0
    return dataclasses.replace(f, s=PATH.wrap(a.s + v * (t - a.time)), speed=v)


def _backward(f, inner, t):
    return dataclasses.replace(f, s=PATH.wrap(f.s - 0.5 * np.sin(2 * np.pi * t / 0.7)))


def _wobble(f, inner, t):
    return dataclasses.replace(f, y=f.y + 0.3 * np.sin(20.0 * t))


@pytest.mark.parametrize(
    "fn,check",
    [
        (_linear, lambda r: tc.check_update_continuity(r, 1e-9, 1e-9, 1e-9)),
        (_backward, tc.check_monotone),
        (_backward, lambda r: tc.check_speed_consistent(r, 0.05)),
        (_wobble, lambda r: tc.check_lateral(r, 4.0, 2.0)),
    ],
)
def test_contract_checks_detect_violations(fn, check):
    rec = tc.record(lambda: _Tampered(fn), n_steps=40, samples_per_step=20)
    with pytest.raises(AssertionError):
        check(rec)
    tc.check_s_within_path(rec)  # still on the path: only the targeted property is broken


def test_measured_speeds_are_the_automatons_velocities():
    """The frames' node speeds are the monotone interpolation's (zero next to a standstill); the speeds the
    traffic is measured by (:func:`measured_speeds`: the recorder's mean speed, compare-traffic) are the
    automaton's own velocities, from its odometer (cells per update x cell length).  In a jam (75 veh/km/lane)
    the mean node speed was 27 times too low."""
    from cosim.traffic.base import measured_speeds

    src = make(3, dataclasses.replace(CONF, density=75.0))
    src.reset()
    f0 = src.current
    odo = [src.model.by_ident()["odo"].astype(float)]  # the automaton runs one update ahead of the frames
    node, measured, ca = [], [], []
    for _ in range(60):
        src.step()
        f1 = src.current
        odo.append(src.model.by_ident()["odo"].astype(float))
        if len(odo) >= 3:
            measured.append(measured_speeds(src, f0, f1, PATH))
            ca.append((odo[-2] - odo[-3]) * src.scale / CONF.step)  # the update that ends at f1's instant
            node.append(f1.speed)
        f0 = f1
    meas, vel = np.concatenate(measured), np.concatenate(ca)
    np.testing.assert_allclose(meas, vel, atol=1e-9)
    assert meas.mean() > 3.0 * np.concatenate(node).mean()  # stop-and-go: the node slopes are mostly 0
    plain = type("Plain", (), {})()  # a source with exact frame speeds (SUMO) keeps them
    np.testing.assert_array_equal(measured_speeds(plain, None, f1, PATH), f1.speed)
