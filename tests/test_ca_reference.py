"""ca_reference: exact results of the NaSch family, invariants, lane-use symmetry, the conflict rule.

Statistical tolerances: flows are time averages over >= 1000 steps of a
10 000-cell ring (batch-means standard error ~1e-4 veh/step, printed by the
CLI); the stated tolerances are 5-10 times the observed errors.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ca_reference import CAError, CAModel, CAParams, VehicleType, largest_remainder
from ca_reference import __main__ as cli
from ca_reference import stats

pytestmark = pytest.mark.verification

MIXED = (VehicleType("car", 1, 4, 0.25), VehicleType("light_truck", 2, 4, 0.25), VehicleType("heavy_truck", 3, 3, 0.25))
SHARES = np.array([0.5, 0.3, 0.2])


def occupancy(model: CAModel) -> np.ndarray:
    """Cell occupancy counts (lanes, L) rebuilt in the test, vehicle by vehicle."""
    s = model.by_ident()
    occ = np.zeros((model.n_lanes, model.L), dtype=int)
    ell = np.array([t.cells for t in model.params.types])[s["typ"]]
    for lane, x, e in zip(s["lane"], s["x"], ell):
        occ[lane, (x - np.arange(e)) % model.L] += 1
    return occ


# ---------------------------------------------------------------- exact results
@pytest.mark.parametrize("rho", [0.05, 0.1, 0.15, 0.3, 0.5, 0.8])
def test_deterministic_single_cell(rho):
    """p = 0, one lane, one-cell vehicles: J = min(rho vmax, 1 - rho) to 1e-3 (10 000 cells)."""
    p = CAParams(cells=10_000, lanes=1, types=(VehicleType("car", 1, 5, 0.0),))
    m = stats.measure(p, 11, warmup=1500, steps=500, density=rho)
    exact = float(stats.deterministic_flow(m.density, 5))
    assert abs(m.flow - exact) < 1e-3, (rho, m.flow, exact)


@pytest.mark.parametrize("rho", [0.05, 0.1, 0.2, 0.3, 0.45])
def test_deterministic_mixed_lengths(rho):
    """p = 0, lengths 1/2/3 cells (50/30/20 %), equal vmax = 4: J = min(rho vmax, 1 - rho lbar)."""
    types = tuple(VehicleType(t.name, t.cells, 4, 0.0) for t in MIXED)
    p = CAParams(cells=10_000, lanes=1, types=types)
    m = stats.measure(p, 12, warmup=2500, steps=500, density=rho, shares=SHARES)
    n = round(rho * 10_000)
    lbar = float((largest_remainder(n, SHARES) * [1, 2, 3]).sum() / n)
    exact = float(stats.deterministic_flow(m.density, 4, lbar))
    assert abs(m.flow - exact) < 1e-3, (rho, lbar, m.flow, exact)


@pytest.mark.parametrize("rho,p", [(0.1, 0.25), (0.3, 0.5), (0.5, 0.25), (0.5, 0.5), (0.8, 0.75)])
def test_vmax1_exact(rho, p):
    """vmax = 1 (parallel update): J = (1 - sqrt(1 - 4 (1 - p) rho (1 - rho))) / 2 within 0.005."""
    par = CAParams(cells=10_000, lanes=1, types=(VehicleType("car", 1, 1, p),))
    m = stats.measure(par, 13, warmup=500, steps=1000, density=rho)
    exact = float(stats.vmax1_flow(rho, p))
    assert abs(m.flow - exact) < 0.005, (rho, p, m.flow, exact)
    assert m.flow_se < 0.001


@pytest.mark.parametrize("vmax,p", [(5, 0.25), (5, 0.5), (4, 0.25)])
def test_free_flow_branch(vmax, p):
    """Low density: J = rho (vmax - p) to 0.5 % at rho = 0.01 (interactions lower it by O(rho))."""
    par = CAParams(cells=10_000, lanes=1, types=(VehicleType("car", 1, vmax, p),))
    m = stats.measure(par, 14, warmup=500, steps=2000, density=0.01)
    exact = float(stats.free_flow(0.01, vmax, p))
    assert abs(m.flow / exact - 1.0) < 0.005, (m.flow, exact)
    assert m.flow <= exact + 3 * m.flow_se  # interactions can only slow vehicles down


def test_nasch_vmax5_p05_maximum():
    """Single lane, vmax = 5, p = 0.5: maximum flow about 0.32 veh/step near rho = 0.08."""
    par = CAParams(cells=10_000, lanes=1, types=(VehicleType("car", 1, 5, 0.5),))
    rhos = [0.04, 0.06, 0.08, 0.10, 0.14, 0.2]
    fd = stats.fundamental_diagram(par, rhos, warmup=1000, steps=1000, seed=15)
    k = int(np.argmax(fd["flow"]))
    assert 0.31 <= fd["flow"][k] <= 0.33, fd["flow"]
    assert rhos[k] in (0.08, 0.10), fd["flow"]


# ---------------------------------------------------------------- invariants
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    lanes=st.sampled_from([1, 2, 3, 4]),
    fill=st.floats(0.05, 0.95),
)
def test_conservation_10000_steps(seed, lanes, fill):
    """10 000 steps, mixed fleet, p_change = 1: no overlap ever, count per type constant.

    ``fill`` is the share of cells covered at the mean vehicle length; near full, a lane's random
    mix can be longer than the ring, and the model refuses it (CAError): such draws are not the
    property's inputs (``assume``)."""
    L = 60
    par = CAParams(cells=L, lanes=lanes, types=MIXED, p_change=1.0)
    model = CAModel(par, seed)
    lbar = float((SHARES * [1, 2, 3]).sum())
    try:
        model.init_random(density=fill / lbar, shares=SHARES)
    except CAError as exc:
        assert "do not fit" in str(exc)
        assume(False)
    counts0 = np.bincount(model.by_ident()["typ"], minlength=3)
    for block in range(10):
        model.run(1000, check=True, record=False)  # check(): occupancy <= 1 and counts after every step
        occ = occupancy(model)
        assert occ.max() <= 1
        assert np.array_equal(np.bincount(model.by_ident()["typ"], minlength=3), counts0)
    assert model.step_index == 10_000


def test_check_detects_overlap():
    par = CAParams(cells=20, lanes=1, types=MIXED)
    m = CAModel(par, 0)
    with pytest.raises(AssertionError):
        m.set_state(lane=[0, 0], x=[5, 6], v=[0, 0], typ=[0, 2])  # truck 4..6 overlaps car at 5


def test_initial_state():
    par = CAParams(cells=30, lanes=3, types=MIXED)
    m = CAModel(par, 3)
    m.init_random(n_total=22, shares=SHARES)
    s = m.by_ident()
    assert np.array_equal(np.bincount(s["typ"], minlength=3), [11, 7, 4])  # largest remainder of 11, 6.6, 4.4
    assert sorted(np.bincount(s["lane"], minlength=3)) == [7, 7, 8]
    assert np.all(s["v"] == 0)
    assert occupancy(m).max() <= 1
    # a completely full ring is placeable
    full = CAModel(CAParams(cells=17, lanes=1, types=MIXED), 4)
    full.init_random(n_per_lane=10, shares=SHARES)  # 5 + 2*3 + 3*2 = 17 cells
    assert occupancy(full).sum() == 17
    with pytest.raises(CAError):
        CAModel(CAParams(cells=16, lanes=1, types=MIXED), 4).init_random(n_per_lane=10, shares=SHARES)


def test_initial_positions_uniform():
    """Front cells of random placements are uniform over the ring (chi-square over 4000 placements)."""
    par = CAParams(cells=20, lanes=1, types=MIXED)
    m = CAModel(par, 5)
    hist = np.zeros(20)
    for _ in range(4000):
        m.init_random(n_per_lane=3, shares=SHARES)
        hist += np.bincount(m.x, minlength=20)
    expected = hist.sum() / 20
    chi2 = ((hist - expected) ** 2 / expected).sum()
    assert chi2 < 45.3  # 99.9 % quantile of chi-square with 19 degrees of freedom


# ---------------------------------------------------------------- lane changes
def _conflict_state(x_b: int, step_index: int) -> CAModel:
    """Lanes 0 and 2 blocked right ahead; lane 1 empty: both want the middle lane."""
    par = CAParams(cells=50, lanes=3, types=(VehicleType("car", 1, 5, 0.0),), p_change=1.0)
    m = CAModel(par, 0)
    # vehicle 0: lane 0 at 10, blocker (1) at 11; vehicle 2: lane 2 at x_b, blocker (3) at x_b + 1
    m.set_state(lane=[0, 0, 2, 2], x=[10, 11, x_b, x_b + 1], v=[0, 0, 0, 0], typ=[0, 0, 0, 0])
    m.step_index = step_index
    return m


@pytest.mark.parametrize("x_b", [10, 13])
def test_middle_lane_conflict_alternates(x_b):
    """Entrants from lanes 0 and 2 closer than vmax_max in lane 1: right wins on even, left on odd steps."""
    even = _conflict_state(x_b, 0)
    even.step(check=True)
    lanes = even.by_ident()["lane"]
    assert lanes[0] == 1 and lanes[2] == 2, lanes
    odd = _conflict_state(x_b, 1)
    odd.step(check=True)
    lanes = odd.by_ident()["lane"]
    assert lanes[0] == 0 and lanes[2] == 1, lanes


@pytest.mark.parametrize("step_index", [0, 1])
def test_conflicts_on_five_lanes(step_index):
    """Inner lanes 1 and 3 each entered from both sides in the same step: same parity rule in each."""
    par = CAParams(cells=50, lanes=5, types=(VehicleType("car", 1, 5, 0.0),), p_change=1.0)
    m = CAModel(par, 0)
    # A: lane 0 -> 1, B: lane 2 -> 1 (lane 3 blocked beside it), D: lane 2 -> 3 (lane 1 blocked), C: lane 4 -> 3
    m.set_state(lane=[0, 0, 2, 2, 2, 2, 4, 4, 3, 1], x=[10, 11, 10, 11, 20, 21, 20, 21, 10, 20], v=[0] * 10, typ=[0] * 10)
    m.step_index = step_index
    m.step(check=True)
    lanes = m.by_ident()["lane"]
    if step_index == 0:  # entrants from the right (A, D) win
        assert (lanes[0], lanes[2], lanes[4], lanes[6]) == (1, 2, 3, 4), lanes
    else:  # entrants from the left (B, C) win
        assert (lanes[0], lanes[2], lanes[4], lanes[6]) == (0, 1, 2, 3), lanes


def test_middle_lane_no_conflict_when_far_apart():
    """Gap between the two entrants >= vmax_max = 5: both move, on even and odd steps."""
    for k in (0, 1):
        m = _conflict_state(16, k)  # entrant from lane 2 has its rear at 16: 5 empty cells 11..15
        m.step(check=True)
        lanes = m.by_ident()["lane"]
        assert lanes[0] == 1 and lanes[2] == 1, (k, lanes)


def test_lane_change_rules_single_vehicle():
    """Incentive, gap-other and safety rules on a hand-made two-lane state (p = 0, p_change = 1)."""
    car = (VehicleType("car", 1, 3, 0.0),)
    par = CAParams(cells=40, lanes=2, types=car, p_change=1.0)
    # vehicle 0 in lane 0 at 10, v=2, leader at 12 (gap 1 < v+1): wants to change; lane 1 free -> changes
    m = CAModel(par, 0)
    m.set_state(lane=[0, 0], x=[10, 12], v=[2, 0], typ=[0, 0])
    m.step()
    assert m.by_ident()["lane"][0] == 1
    # a follower in lane 1 at 8 (gap_back = 1 < vmax_max = 3): unsafe -> stays
    m.set_state(lane=[0, 0, 1], x=[10, 12, 8], v=[2, 0, 0], typ=[0, 0, 0])
    m.step()
    assert m.by_ident()["lane"][0] == 0
    # follower at 6 (gap_back = 3): safe -> changes
    m.set_state(lane=[0, 0, 1], x=[10, 12, 6], v=[2, 0, 0], typ=[0, 0, 0])
    m.step()
    assert m.by_ident()["lane"][0] == 1
    # lane 1 no better (leader at 12 there too, gap_other = 1 = gap): stays
    m.set_state(lane=[0, 0, 1], x=[10, 12, 12], v=[2, 0, 0], typ=[0, 0, 0])
    m.step()
    assert m.by_ident()["lane"][0] == 0
    # no incentive (gap 5 >= v + 1): stays
    m.set_state(lane=[0, 0], x=[10, 16], v=[2, 0], typ=[0, 0])
    m.step()
    assert m.by_ident()["lane"][0] == 0


def _symmetry_runs(lanes, n_per_lane, seeds):
    par = CAParams(cells=400, lanes=lanes, types=MIXED, p_change=0.8)
    return [stats.measure(par, s, warmup=1000, steps=3000, n_per_lane=np.array(n_per_lane), shares=SHARES) for s in seeds]


@pytest.mark.parametrize("lanes,n_per_lane", [(2, [120, 40]), (3, [144, 72, 24])])
def test_lane_use_symmetric(lanes, n_per_lane):
    """Started lopsided, the symmetric rules give mirror-symmetric lane use.

    Error estimate: the difference d = share(lane 0) - share(last lane) of each
    of 6 independent runs (different seeds); |mean(d)| must be below
    4 standard errors of the mean across runs, and that standard error below
    0.005 so that a 2 % asymmetry would be detected.  On three lanes the
    changes 0 -> 1 and 2 -> 1 (and 1 -> 2 and 1 -> 0) are compared the same way,
    relative to their mean.
    """
    runs = _symmetry_runs(lanes, n_per_lane, range(21, 27))
    d = np.array([r.share[0] - r.share[-1] for r in runs])
    se = d.std(ddof=1) / np.sqrt(len(d))
    assert se < 0.005, se
    assert abs(d.mean()) < 4 * se + 1e-4, (d.mean(), se)
    if lanes == 3:
        for a, b in (
            ([r.out_left[0] for r in runs], [r.out_right[2] for r in runs]),
            ([r.out_left[1] for r in runs], [r.out_right[1] for r in runs]),
        ):
            rel = (np.array(a) - np.array(b)) / (0.5 * (np.array(a) + np.array(b)))
            se = rel.std(ddof=1) / np.sqrt(len(rel))
            assert abs(rel.mean()) < 4 * se + 1e-4, (rel.mean(), se)
            assert np.mean(a) > 1000  # plenty of changes in each direction


# ---------------------------------------------------------------- reproducibility
def test_reproducible_by_seed():
    par = CAParams(cells=200, lanes=3, types=MIXED, p_change=0.8)

    def run(seed):
        m = CAModel(par, np.random.default_rng(seed))
        m.init_random(density=0.15, shares=SHARES)
        m.run(500)
        return m.by_ident()

    a, b, c = run(7), run(7), run(8)
    for k in a:
        assert np.array_equal(a[k], b[k])
    assert any(not np.array_equal(a[k], c[k]) for k in ("x", "lane"))


def test_largest_remainder():
    assert largest_remainder(22, np.array([0.5, 0.3, 0.2])).tolist() == [11, 7, 4]
    assert largest_remainder(10, np.array([1, 1, 1])).tolist() == [4, 3, 3]
    assert largest_remainder(0, np.array([0.5, 0.5])).tolist() == [0, 0]


# ---------------------------------------------------------------- CLI
def test_cli_json(capsys):
    rc = cli.main(["fd", "--lanes", "1", "--vmax", "5", "--p", "0", "--cells", "1000", "--densities", "0.1,0.5",
                   "--warmup", "500", "--steps", "100", "--seed", "1", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"density", "flow", "speed", "lane_changes"}
    assert out["density"] == [0.1, 0.5]
    assert np.allclose(out["flow"], [0.5, 0.5], atol=1e-3)  # min(0.1 * 5, 0.9) and min(2.5, 0.5)


def test_cli_types_toml_and_errors(tmp_path, capsys):
    f = tmp_path / "types.toml"
    f.write_text('[car]\ncells = 1\nvmax = 4\np = 0.0\nshare = 0.5\n[truck]\ncells = 2\nvmax = 4\np = 0.0\nshare = 0.5\n')
    rc = cli.main(["fd", "--lanes", "2", "--cells", "500", "--types", str(f), "--densities", "0.1", "--warmup", "300",
                   "--steps", "50", "--json", "--check"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["flow"][0] - 0.4) < 1e-3  # free flow rho * vmax
    rc = cli.main(["fd", "--types", '{"car": {"cells": 1, "vmax": 4, "p": 1.5, "share": 1}}'])
    assert rc == 2
    err = capsys.readouterr().err
    assert "car.p" in err and "1.5" in err
    rc = cli.main(["fd", "--types", '{"car": {"cells": 1, "vmax": 4, "p": 0.1, "share": 1, "colour": 2}}'])
    assert rc == 2 and "car.colour" in capsys.readouterr().err
    rc = cli.main(["fd", "--types", str(tmp_path / "missing.toml")])
    assert rc == 2 and "missing.toml" in capsys.readouterr().err


def test_cli_shares_that_do_not_sum_to_one_are_normalised_aloud(capsys):
    rc = cli.main(["fd", "--cells", "200", "--densities", "0.1", "--warmup", "10", "--steps", "10", "--types",
                   '{"car": {"cells": 1, "vmax": 4, "p": 0.25, "share": 0.5}, '
                   '"truck": {"cells": 2, "vmax": 3, "p": 0.25, "share": 0.2}}'])
    assert rc == 0
    cap = capsys.readouterr()
    assert "shares sum to 0.7" in cap.err and "car 0.7143" in cap.err and "truck 0.2857" in cap.err
    assert "car(cells=1, vmax=4, p=0.25, share=0.7143)" in cap.out
    rc = cli.main(["fd", "--cells", "200", "--densities", "0.1", "--warmup", "10", "--steps", "10", "--types",
                   '{"car": {"cells": 1, "vmax": 4, "p": 0.25, "share": 0.25}, '
                   '"truck": {"cells": 2, "vmax": 3, "p": 0.25, "share": 0.75}}'])
    assert rc == 0 and "shares sum" not in capsys.readouterr().err


def test_cli_table_runs_as_module():
    r = subprocess.run([sys.executable, "-m", "ca_reference", "fd", "--cells", "300", "--densities", "0.1",
                        "--warmup", "50", "--steps", "50"], capture_output=True, text=True, check=True)
    assert "flow J" in r.stdout


def test_no_cosim_import():
    code = ("import sys, ca_reference, ca_reference.stats, ca_reference.__main__; "
            "assert not [m for m in sys.modules if m.split('.')[0] == 'cosim']")
    subprocess.run([sys.executable, "-c", code], check=True)
