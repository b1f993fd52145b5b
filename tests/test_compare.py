"""cosim compare-traffic: the statistics (invariants, identities) and a short end-to-end run with real SUMO."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cosim.pipeline.compare import TrafficSample, _space_gaps, comparison_table, compare_traffic, parse_range
from cosim.scenario.loading import load_scenario
from cosim.road.path import RoadPath
from cosim.traffic.base import TrafficFrame

from conftest import ROOT

pytestmark = pytest.mark.e2e


def test_parse_range() -> None:
    np.testing.assert_allclose(parse_range("5:60:5"), np.arange(5, 61, 5))
    np.testing.assert_allclose(parse_range("10,20,33"), [10, 20, 33])
    with pytest.raises(ValueError):
        parse_range("5:1:1")


def test_space_gaps_and_lengths_fill_the_ring() -> None:
    path = RoadPath(periodic=True)
    rng = np.random.default_rng(0)
    n = 7
    s = np.sort(rng.uniform(-75.0, 148.7, n))
    lengths = np.array([4.5, 8.0, 16.5])
    cls = rng.integers(0, 3, n)
    f = TrafficFrame(0.0, np.arange(n), cls, s, np.zeros(n), np.zeros(n), np.ones(n), np.zeros(n))
    gaps = _space_gaps(f, path, lengths)
    assert gaps.sum() + lengths[cls].sum() == pytest.approx(path.length, rel=1e-12)


def test_identical_samples_have_zero_difference() -> None:
    rng = np.random.default_rng(1)
    a = TrafficSample("sumo", 33.0, 60.0, 22, speed={"car": rng.normal(20, 2, 500)}, gap=rng.exponential(20, 400),
                      headway=rng.exponential(2, 100), lane_share=np.array([0.3, 0.3, 0.4]),
                      on_bridge=rng.integers(5, 10, 60).astype(float), heavy_on_bridge=rng.integers(0, 3, 60) * 1.0,
                      bridge_weight=rng.normal(8e5, 1e5, 60), mean_speed=20.0, flow=2000.0,
                      lane_speed_sd=rng.uniform(0.0, 2.0, 180))
    rows = comparison_table(a, a)
    for r in rows:
        assert r["sumo"] == r["ca"]
        assert r["rel_diff"] == 0.0 or math.isnan(r["rel_diff"])
        if not math.isnan(r["ks"]):
            assert r["ks"] == 0.0


@pytest.mark.sumo
def test_compare_traffic_on_the_prototype(tmp_path) -> None:
    sc = load_scenario(ROOT / "scenarios" / "prototype.toml", ["run.warmup=30.0"])
    path = compare_traffic(sc, tmp_path, densities=np.array([15.0, 45.0]), duration=30.0, progress=False)
    assert path.exists()
    with (tmp_path / "summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    names = [r["statistic"] for r in rows]
    for needed in ("speed, all vehicles (mean)", "space gap (mean)", "time headway at bridge start (mean)",
                   "lane use share, lane 0", "lane changes per vehicle-hour", "vehicles on the bridge (mean)",
                   "heavy trucks on the bridge (mean)", "weight on the bridge (mean)", "flow (k v)",
                   "speed sd within a lane (mean)"):
        assert needed in names
    for r in rows:
        assert math.isfinite(float(r["sumo"])) and math.isfinite(float(r["ca"])), r
    # both sources carry the same vehicles: the mean space gap is fixed by geometry
    gap = next(r for r in rows if r["statistic"] == "space gap (mean)")
    assert float(gap["sumo"]) == pytest.approx(float(gap["ca"]), rel=0.02)
    for f in ("fundamental_diagram.png", "distributions.png", "bridge_load_time.png", "lane_use.png"):
        assert (tmp_path / f).stat().st_size > 10_000


@pytest.mark.sumo
def test_fundamental_diagram_is_at_the_density_the_ring_holds(tmp_path) -> None:
    """At low densities the ring holds a whole number of vehicles: 1 and 2 veh/km/lane on the 223.7 m ring of 3
    lanes both place round(0.67) = round(1.34) = 1 vehicle, 1 / (0.2237 km x 3) = 1.490 veh/km/lane.  The diagram's
    points are at that density, so that its flow is k v (q = k v by hand: every point's flow over density times
    speed is 1)."""
    sc = load_scenario(ROOT / "scenarios" / "prototype.toml", ["run.warmup=0.0", "traffic.density=2.0"])
    ring_km = (75.0 + 73.7 + 75.0) / 1000.0
    path = compare_traffic(sc, tmp_path, densities=np.array([1.0, 2.0]), duration=5.0, progress=False)
    from cosim.io.comparison import load_comparison

    d = load_comparison(path)
    np.testing.assert_allclose(d["fd/density"], [1.0 / (ring_km * 3)] * 2, rtol=1e-12)
    np.testing.assert_allclose(d["fd/density_requested"], [1.0, 2.0])
    for s in ("sumo", "ca"):
        np.testing.assert_allclose(d[f"fd/{s}_flow"] / (d["fd/density"] * d[f"fd/{s}_speed"] * 3.6), 1.0, rtol=1e-12)


def test_a_sweep_density_the_ring_cannot_hold_is_refused_before_any_run(tmp_path) -> None:
    """80 veh/km/lane on the 223.7 m ring are 17.9 vehicles a lane of 1.7 CA cells on average (car 1, light truck 2,
    heavy truck 3 cells at 50 / 30 / 20 %): 30.4 cells, and the ring has 30.  The sweep is checked before the
    scenario's own density runs, and the error names the option and the value."""
    from cosim.core.errors import ConfigError

    sc = load_scenario(ROOT / "scenarios" / "prototype.toml")
    with pytest.raises(ConfigError) as info:
        compare_traffic(sc, tmp_path, densities=np.array([20.0, 80.0]), duration=5.0, progress=False)
    assert str(info.value).startswith("--densities: densities = 80.0: ")
    assert not any(tmp_path.iterdir())  # nothing ran, nothing written


def test_a_sweep_density_whose_deal_does_not_fit_a_lane_is_refused_before_any_run(tmp_path) -> None:
    """Half heavy trucks (3 CA cells), half cars (1 cell) at 62 veh/km/lane: 13.9 vehicles a lane of 2 cells on
    average need 27.7 of the CA ring's 30 cells, but the seed's random placement gives one lane 14 vehicles of 34
    cells (the CA's placement, checked before any run)."""
    from cosim.core.errors import ConfigError

    sc = load_scenario(ROOT / "scenarios" / "prototype.toml",
                       ["traffic.composition={heavy_truck = 0.5, car = 0.5}", "traffic.density=20.0"])
    with pytest.raises(ConfigError) as info:
        compare_traffic(sc, tmp_path, densities=np.array([30.0, 62.0]), duration=5.0, progress=False)
    msg = str(info.value)
    assert msg.startswith("--densities: densities = 62.0: ") and "do not fit on the CA ring" in msg, msg
    assert not any(tmp_path.iterdir())
