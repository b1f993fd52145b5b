"""The site demand plan and the fit of a run (cosim.site.demand, cosim.site.compare), without SUMO.

Checked against what the rules say exactly: the speed factors are the spot speeds over the limit, the
Krauss loss is sigma accel T / 2 (mean) and sigma accel T / sqrt(12) (sd) of a uniform draw, every
arrival in the window becomes one vehicle inserted distance / speed earlier, bootstrap draws come
from their lane's records, replay is the records themselves; a detector that saw exactly the counts
gives GEH 0, no flow difference, the site's lane shares and KS 0.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.site import demand as D
from cosim.site import fit as F
from cosim.site.compare import Detections, site_fit, summary, wim_reference
from cosim.site.data import load_site
from cosim.site.trucks import model_class
from cosim.viz.site import geh_band

from conftest import ROOT

SITE = ROOT / "scenarios" / "site"


@pytest.fixture(scope="module")
def site():
    return load_site(SITE / "counts.csv", 3, speeds=SITE / "speeds.csv", wim=SITE / "wim.csv")


def test_speed_factor_is_the_spot_speed_over_the_limit() -> None:
    m, s, lo, hi = D.speed_factor(21.0, 2.2, 22.22)
    assert m == pytest.approx(21.0 / 22.22) and s == pytest.approx(2.2 / 22.22)
    assert lo == pytest.approx(m - 4 * s) and hi == pytest.approx(m + 4 * s)
    assert D.normc(21.0, 2.2, 22.22).startswith("normc(0.945")
    assert D.speed_factor(5.0, 3.0, 30.0)[2] == 0.1  # the lower bound never goes below 0.1


def test_krauss_loss_of_a_uniform_dawdle() -> None:
    # U(0, 1) sigma a T: mean sigma a T / 2, sd sigma a T / sqrt(12)
    m, s = D.dawdle(0.5, 2.6, 1.0)
    assert m == pytest.approx(0.65) and s == pytest.approx(1.3 / math.sqrt(12.0))
    # desired speeds whose spot speeds, after the loss, have the measured mean and sd
    dm, ds = D.desired_speed(21.0, 2.2, (m, s))
    assert dm - m == pytest.approx(21.0)
    assert math.hypot(ds, s) == pytest.approx(2.2)
    assert D.desired_speed(21.0, 0.1, (m, s))[1] == 0.0


def test_geh_band_is_where_geh_is_five() -> None:
    from cosim.viz import site as viz_site

    assert viz_site.GEH_LIMIT == F.GEH_LIMIT
    c = np.array([0.0, 4.0, 100.0, 1000.0])
    lo, hi = geh_band(c)
    np.testing.assert_allclose(F.geh(hi, c), 5.0, rtol=1e-12)
    ok = lo > 0
    np.testing.assert_allclose(F.geh(lo[ok], c[ok]), 5.0, rtol=1e-12)


def test_counted_intervals_cover_the_window(site) -> None:
    iv = D.counted(site.counts, 7 * 3600.0 - 120.0, 8 * 3600.0)
    c = site.counts.by_model_class()
    # 06:45-07:00 overlaps the warm-up, then the four intervals of the hour
    for (lane, cls), rows in iv.items():
        assert [a for a, _, _ in rows] == [6.75 * 3600 + 900 * k for k in range(5)]
        j = c.classes.index(cls)
        k0 = int(np.searchsorted(c.start, 6.75 * 3600))
        assert [n for *_, n in rows] == c.count[lane, j, k0:k0 + 5].tolist()


def _arrivals(site, t0, t1, rng):
    """Uniform arrivals, exactly the counts of each interval (what routeSampler writes)."""
    out = {}
    for key, rows in D.counted(site.counts, t0, t1).items():
        out[key] = sorted(float(t) for a, b, n in rows for t in rng.uniform(a, b, n))
    return out


def test_plan_bootstrap(site) -> None:
    rng = np.random.default_rng(3)
    t0, t1, dist = 7 * 3600.0 - 120.0, 8 * 3600.0, 375.0
    arr = _arrivals(site, t0, t1, rng)
    plan = D.plan(site, arr, t0, t1, dist, np.random.default_rng(4))
    assert plan.wim_classes == ("heavy_truck",)
    n_in = sum(sum(1 for t in ts if t0 <= t < t1) for ts in arr.values())
    early = sum(1 for v in plan.vehicles if v.depart < 0)
    assert early == 0 and len(plan.vehicles) <= n_in
    assert n_in - len(plan.vehicles) < 20  # only those due at the bridge before t0 + travel are missing
    pools = D.lane_pools(site.fleet.records, 3, ("heavy_truck",), site.class_map)
    for v in plan.vehicles:
        assert t0 <= v.t_bridge < t1
        assert v.depart == pytest.approx(v.t_bridge - t0 - dist / v.speed)  # each at its own speed
        if v.record < 0:
            assert v.cls != "heavy_truck"
        else:
            rec = plan.records[v.record]
            assert v.cls == "heavy_truck" == model_class(rec, site.class_map)
            assert plan.models[v.record].weight == pytest.approx(rec.gross_weight, rel=1e-9)
            assert any(site.fleet.records[int(k)] is rec for k in pools[(v.lane, "heavy_truck")])
            if rec.lane == v.lane:
                assert v.speed == rec.speed
            else:  # a record from another lane drives at a speed of one of this lane's records
                assert v.speed in {r.speed for r in site.fleet.records if r.lane == v.lane}
    # the same seed plans the same demand
    again = D.plan(site, arr, t0, t1, dist, np.random.default_rng(4))
    assert again.vehicles == plan.vehicles and again.records == plan.records


def test_stratified_speeds_are_the_truncated_normal_one_per_slice() -> None:
    """Each of n speeds lies in its own slice of equal probability of N(mean, sd^2) truncated at 4 sd
    (so every slice is used once), and pooled over many draws they are that distribution (KS against the
    closed-form truncated-normal CDF below the 1 % critical value 1.63 / sqrt(N))."""
    from scipy.special import ndtr

    m, sd, n = 22.0, 1.8, 7
    lo, hi = ndtr(-D.SPEED_BOUND), ndtr(D.SPEED_BOUND)
    rng = np.random.default_rng(11)
    pooled = []
    for _ in range(400):
        v = D.stratified_speeds(m, sd, n, rng)
        u = (ndtr((v - m) / sd) - lo) / (hi - lo)  # the truncated CDF of each speed
        assert sorted(np.floor(u * n).astype(int).tolist()) == list(range(n))
        pooled.append(v)
    x = np.sort(np.concatenate(pooled))
    F = (ndtr((x - m) / sd) - lo) / (hi - lo)
    i = np.arange(1, len(x) + 1)
    d = max(np.max(i / len(x) - F), np.max(F - (i - 1) / len(x)))
    assert d < 1.63 / math.sqrt(len(x))
    assert np.all(np.abs(x - m) <= D.SPEED_BOUND * sd + 1e-9)
    # the mean of n vehicles scatters less than sd / sqrt(n) (independent draws): measured 0.46 x for
    # n = 3 (the wide tail slices), 0.15 x for n = 16, 0.03 x for n = 200
    for k, ratio in ((3, 0.5), (16, 0.2)):
        means = [D.stratified_speeds(m, sd, k, rng).mean() for _ in range(2000)]
        assert np.std(means) < ratio * sd / math.sqrt(k), k
    assert D.stratified_speeds(m, 0.0, 2, rng).tolist() == [m, m] and len(D.stratified_speeds(m, sd, 0, rng)) == 0


def test_library_vehicles_take_their_lanes_spot_speeds(site) -> None:
    """The planned speeds of a lane and class have the site's mean and the sd that the driver's loss
    leaves (sd^2 - loss_sd^2): stratified, so the sample mean of hundreds is within a few hundredths of
    a m/s (independent draws: sd / sqrt(n), about 0.1 m/s)."""
    t0, t1, dist = 6 * 3600.0, 20 * 3600.0, 375.0
    loss = {"car": (0.65, 0.375), "light_truck": (0.0, 0.0)}
    plan = D.plan(site, _arrivals(site, t0, t1, np.random.default_rng(0)), t0, t1, dist, np.random.default_rng(5),
                  loss=loss)
    mean, sd = D.speed_tables(site, plan.classes)
    checked = 0
    for lane in range(3):
        for cls in ("car", "light_truck"):
            j = plan.classes.index(cls)
            v = np.array([p.speed for p in plan.vehicles if p.lane == lane and p.cls == cls])
            if len(v) < 30:
                continue
            want_sd = math.sqrt(sd[lane, j] ** 2 - loss[cls][1] ** 2)
            assert abs(v.mean() - mean[lane, j]) < 0.05 * want_sd, (lane, cls)
            assert v.std(ddof=1) == pytest.approx(want_sd, rel=0.05), (lane, cls)
            checked += 1
    assert checked >= 5


def test_balanced_draws_use_every_record_once_per_cycle() -> None:
    """Every cycle of len(pool) draws is a permutation of the pool; each draw is uniform over the pool
    (chi-square of the first draw's frequencies over 3000 decks, 9 degrees of freedom, below its
    0.1 % critical value 27.9)."""
    pool = np.arange(10, 20)
    rng = np.random.default_rng(3)
    deck = D.BalancedDraws(pool, rng)
    draws = [deck.draw() for _ in range(35)]
    for c in range(3):
        assert sorted(draws[10 * c:10 * c + 10]) == pool.tolist()
    assert len(set(draws[30:])) == 5
    first = np.bincount([D.BalancedDraws(pool, rng).draw() - 10 for _ in range(3000)], minlength=10)
    assert np.sum((first - 300.0) ** 2 / 300.0) < 27.9


def test_a_lanes_heavy_vehicles_are_distinct_records_until_its_pool_is_used_up(site) -> None:
    t0, t1 = 6 * 3600.0, 18 * 3600.0
    plan = D.plan(site, _arrivals(site, t0, t1, np.random.default_rng(0)), t0, t1, 375.0, np.random.default_rng(8))
    pools = D.lane_pools(site.fleet.records, 3, ("heavy_truck",), site.class_map)
    for lane in range(3):
        recs = [plan.records[v.record] for v in sorted(plan.vehicles, key=lambda v: v.t_bridge)
                if v.record >= 0 and v.lane == lane]  # in the order drawn
        ids = [id(r) for r in recs]
        n = min(len(ids), len(pools[(lane, "heavy_truck")]))
        assert n > 10 and len(set(ids[:n])) == n, lane


def test_lane_pools_fall_back_to_every_lane(site) -> None:
    pools = D.lane_pools(site.fleet.records, 3, ("heavy_truck",), site.class_map)
    lanes = np.array([r.lane for r in site.fleet.records])
    assert (lanes[pools[(0, "heavy_truck")]] == 0).all() and (lanes[pools[(1, "heavy_truck")]] == 1).all()
    # lane 3 (index 2) has 16 heavy records < MIN_POOL: every lane's
    assert (lanes == 2).sum() < D.MIN_POOL and len(pools[(2, "heavy_truck")]) == len(site.fleet.records)


def test_plan_replay_is_the_records(site) -> None:
    t0, t1, dist = 7 * 3600.0 - 120.0, 9 * 3600.0, 375.0
    plan = D.plan(site, _arrivals(site, t0, t1, np.random.default_rng(0)), t0, t1, dist, np.random.default_rng(1),
                  trucks="replay")
    heavy = [v for v in plan.vehicles if v.record >= 0]
    want = [r for r in site.fleet.records if t0 + dist / r.speed <= r.time < t1]
    assert sorted(v.t_bridge for v in heavy) == sorted(r.time for r in want)
    for v in heavy:
        rec = plan.records[v.record]
        assert (v.t_bridge, v.lane, v.speed) == (rec.time, rec.lane, rec.speed)


def test_garage_kernel_draws_have_their_own_models(site) -> None:
    from cosim.site.sampling import GarageKernel

    t0, t1 = 7 * 3600.0, 8 * 3600.0
    plan = D.plan(site, _arrivals(site, t0, t1, np.random.default_rng(0)), t0 - 60, t1, 375.0,
                  np.random.default_rng(2), kernel=GarageKernel())
    heavy = [v for v in plan.vehicles if v.record >= 0]
    assert len({v.record for v in heavy}) == len(heavy)  # every draw perturbed: its own record
    for v in heavy:
        rec, model = plan.records[v.record], plan.models[v.record]
        assert model.weight == pytest.approx(rec.gross_weight, rel=1e-9)
        np.testing.assert_allclose(model.axle_loads()[1], rec.axle_weights, rtol=1e-6)


def _perfect_detections(site, t0, t1, rng) -> Detections:
    """A detector that saw exactly the counts (uniform times), the WIM vehicles the records themselves."""
    c = site.counts.by_model_class()
    t, lane, cls, gross, axles, wim, speed = [], [], [], [], [], [], []
    recs = [r for r in site.fleet.records]
    k = 0
    for i in range(len(c.start)):
        if c.start[i] < t0 or c.end[i] > t1:
            continue
        for ln in range(3):
            for j, name in enumerate(c.classes):
                for _ in range(int(c.count[ln, j, i])):
                    t.append(rng.uniform(c.start[i], c.end[i]))
                    lane.append(ln)
                    cls.append(name)
                    if name == "heavy_truck":
                        r = recs[k % len(recs)]
                        k += 1
                        gross.append(r.gross_weight)
                        axles.append(r.n_axles)
                        wim.append(True)
                    else:
                        gross.append(1.0e4)
                        axles.append(2)
                        wim.append(False)
                    speed.append(20.0)
    n = len(t)
    return Detections(np.array(t), np.array(lane), np.array(cls, dtype=str), np.array(speed), np.array(gross),
                      np.array(axles), np.array(wim), np.arange(n))


def test_a_detector_that_saw_the_counts_fits_them_exactly(site) -> None:
    t0, t1 = 0.0, 86400.0
    det = _perfect_detections(site, t0, t1, np.random.default_rng(5))
    table = site_fit(site, det, t0, t1, ("heavy_truck",))
    s = summary(table)
    assert s["geh_share_below_5"] == 1.0 and s["total_flow"] == 0.0 and s["lane_share_max"] == 0.0
    counts = table[table["metric"] == b"count_hourly"]
    assert len(counts) == 3 * 3 * 96 and (counts["statistic"] == 0.0).all()
    assert s["gross_weight_ks"] == 0.0 and s["n_heavy_sim"] == s["n_heavy_site"] == 589
    assert table[table["metric"] == b"wim_skipped"]["statistic"][0] == 0


def test_fit_window_takes_whole_intervals_only(site) -> None:
    det = _perfect_detections(site, 0.0, 86400.0, np.random.default_rng(6))
    table = site_fit(site, det, 7 * 3600.0 + 60.0, 9 * 3600.0, ("heavy_truck",))
    counts = table[table["metric"] == b"count_hourly"]
    assert sorted(set(counts["t_start"].tolist())) == [7.25 * 3600 + 900 * k for k in range(7)]
    # replay compares with the records of the window only
    ref = wim_reference(site, ("heavy_truck",), "replay", 7 * 3600.0, 8 * 3600.0)
    assert ref and all(7 * 3600.0 <= r.time < 8 * 3600.0 for r in ref)


def test_replay_of_records_outside_the_window_is_reported(tmp_path, caplog) -> None:
    """A WIM file of other hours than the run: the replay runs the records of the window (here none) and says
    that the counts had heavy vehicles there (a record at 00:23 and a run at 07:00 ran none, silently)."""
    lines = (SITE / "wim.csv").read_text().splitlines(keepends=True)
    head = [ln for ln in lines if ln.startswith("#") or ln.startswith("id,")]
    night = [ln for ln in lines if ln[:1].isdigit() and ln.split(",")[1] < "03:00"]  # records before 03:00 only
    (tmp_path / "wim.csv").write_text("".join(head + night))
    site = load_site(SITE / "counts.csv", 3, speeds=SITE / "speeds.csv", wim=tmp_path / "wim.csv")
    t0, t1 = 7 * 3600.0 - 120.0, 8 * 3600.0
    arrivals = _arrivals(site, t0, t1, np.random.default_rng(0))
    wim = [c for c in site.counts.by_model_class().classes if c in site.class_map.wim_classes]
    counted = sum(sum(1 for t in ts if t0 <= t < t1) for (_, cls), ts in arrivals.items() if cls in wim)
    with caplog.at_level("WARNING", logger="cosim.site.demand"):
        plan = D.plan(site, arrivals, t0, t1, 375.0, np.random.default_rng(1), trucks="replay")
    assert not [v for v in plan.vehicles if v.record >= 0]
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1 and "0 WIM records" in msgs[0] and "06:58-08:00" in msgs[0] and f"against {counted} " in msgs[0]
    caplog.clear()
    with caplog.at_level("WARNING", logger="cosim.site.demand"):  # the whole day's records: no warning
        D.plan(load_site(SITE / "counts.csv", 3, speeds=SITE / "speeds.csv", wim=SITE / "wim.csv"), arrivals, t0, t1,
               375.0, np.random.default_rng(1), trucks="replay")
    assert not caplog.records
