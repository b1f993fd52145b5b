"""Site traffic with the real SUMO: the contract, the fit on the shipped example, per-record models, errors.

The fit is measured by the virtual detector against the site's own files; the criteria are the usual
model-validation ones (GEH < 5 for at least 95 % of the counts, the total within 2 %), speed means per
lane and class within 5 % where the hour has enough vehicles for a mean to mean something (30), and the
heavy vehicles' gross weights against the WIM records (KS D) over a whole day (slow).
"""

from __future__ import annotations

import textwrap

import h5py
import numpy as np
import pytest
import traffic_contract as tc
from conftest import ROOT, site_beam_text

from cosim.core.errors import ConfigError
from cosim.pipeline.traffic_only import run_traffic
from cosim.scenario.loading import load_scenario, loads_scenario
from cosim.site.compare import summary
from cosim.traffic.base import TrafficSource
from cosim.traffic.site import SiteTraffic
from cosim.vehicles.models import VehicleModel

pytestmark = pytest.mark.sumo

SITE = ROOT / "scenarios" / "site.toml"


def _scenario(*sets: str):
    return load_scenario(SITE, list(sets))


def test_contract_suite_on_the_open_road() -> None:
    """The checks every source passes (CA, SUMO ring): vehicles enter and leave the open road here.

    On the open road a vehicle stays in the frames until its rear leaves the exit road (as listed
    vehicles do: its rear axles still load the road), so the front may pass ``s_max`` by up to the
    vehicle's length; every other check is the suite's, with the ring's tolerances."""
    sc = _scenario("run.duration=120.0", "run.warmup=60.0")
    made = []

    def make() -> SiteTraffic:
        src = SiteTraffic(sc)
        src.reset()
        made.append(src)
        return src

    assert isinstance(SiteTraffic(sc), TrafficSource)
    rec = tc.record(make, n_steps=600, samples_per_step=10, warmup_steps=300)
    assert len({int(i) for f in rec.frames for i in f.ids}) > 5  # vehicles entered and left
    tc.check_arrays(rec)
    tc.check_ids_stable(rec)
    tc.check_monotone(rec)
    tc.check_speed_consistent(rec, 0.05)
    tc.check_update_continuity(rec, 1e-6, 1e-6, 1e-6)
    tc.check_lateral(rec, 3.0, 1.0)
    src = made[0]
    for f in rec.frames:  # on the path: the front from s_min, the rear before s_max
        if len(f):
            rear = f.s - np.array([src.vehicle_length(int(i)) for i in f.ids])
            assert f.s.min() >= rec.path.s_min - 1e-9 and rear.max() < rec.path.s_max + 1e-9, f.time


@pytest.fixture(scope="module")
def hour(tmp_path_factory):
    """``cosim traffic scenarios/site.toml``: the recorded hour 07:00-08:00 of the example."""
    out = tmp_path_factory.mktemp("site") / "hour.h5"
    return run_traffic(_scenario(), out, progress=False, figures=False)


def test_the_hour_reproduces_the_counts(hour) -> None:
    with h5py.File(hour) as f:
        fit = f["traffic/fit"][...]
        assert f["traffic"].attrs["teleports"] == 0 and f["traffic"].attrs["collisions"] == 0
    s = summary(fit)
    assert s["n_cells"] == 3 * 3 * 4  # lanes x model classes x 15-min intervals
    assert s["geh_share_below_5"] >= 0.95
    assert abs(s["total_flow"]) <= 0.02
    assert s["lane_share_max"] <= 0.02  # vehicles keep their counted lane to the bridge


def test_the_hour_reproduces_the_speeds(hour) -> None:
    with h5py.File(hour) as f:
        fit = f["traffic/fit"][...]
    m = fit[fit["metric"] == b"speed_mean"]
    big = m[m["n_sim"] >= 30]
    assert len(big) >= 3  # the cars of the three lanes
    rel = np.abs(big["statistic"] / big["site"])
    assert rel.max() < 0.05, big
    # within a lane speeds vary as the site's do (no rigid platoons): the sd within 20 %
    sd = fit[(fit["metric"] == b"speed_sd") & (fit["n_sim"] >= 30)]
    np.testing.assert_allclose(sd["sim"], sd["site"], rtol=0.2)


def test_every_heavy_vehicle_is_a_wim_record_with_its_own_model(hour) -> None:
    with h5py.File(hour) as f:
        det = f["traffic/detections"][...]
        veh = f["traffic/vehicles"][...]
        wim = f["traffic/site_wim"][...]
    heavy = det[det["wim"] == 1]
    assert len(heavy) > 10 and (heavy["class"] == b"heavy_truck").all()
    assert set(heavy["gross_weight"].tolist()) <= set(wim["gross_weight"].tolist())  # plain bootstrap: records
    mass = dict(zip(veh["id"].tolist(), veh["mass"].tolist()))
    np.testing.assert_allclose([mass[v] for v in heavy["vehicle"].tolist()], heavy["gross_weight"] / 9.80665,
                               rtol=1e-9)


def test_the_site_figures_and_the_report(hour, tmp_path) -> None:
    from matplotlib.figure import Figure

    from cosim.io.reader import Results
    from cosim.viz.report import write_report
    from cosim.viz.site import count_figure, site_figures, speed_figure, weight_figure

    with Results(hour) as res:
        fit, det, wim = res.traffic_fit, res.detections, res.site_wim
        for fig in (count_figure(fit), speed_figure(fit, det, wim), weight_figure(fit, det, wim)):
            assert isinstance(fig, Figure) and all(ax.get_xlabel() for ax in fig.axes if ax.axison)
        files = site_figures(res, tmp_path)
    assert [f.name for f in files] == ["site_counts.png", "site_speeds.png", "site_weights.png"]
    assert all(f.stat().st_size > 10_000 for f in files)
    page = write_report(hour, tmp_path).read_text()
    assert "Fit to the site data" in page and "counts with GEH &lt; 5" in page and "site_weights" in page


def test_the_fleet_gets_each_vehicle_its_records_model() -> None:
    from cosim.pipeline.setup import _model_factory

    sc = _scenario("run.duration=300.0")
    src = SiteTraffic(sc)
    try:
        src.reset()
        src.warm_up(round((sc.run.warmup + 300.0) / 0.1))
        key_of = _model_factory(src)
        keys = {}
        for vid, (cname, sid) in src.vehicle_info().items():
            key, make = key_of(vid, cname)
            model = make()
            if sid.startswith("wim"):
                rec = src.demand.records[src._record_of[sid]]
                assert isinstance(model, VehicleModel) and model.weight == pytest.approx(rec.gross_weight, rel=1e-9)
                assert model.length == pytest.approx(src.vehicle_length(vid))
                keys.setdefault(key, set()).add(id(rec))
            else:
                assert key == cname
        assert keys and all(len(v) == 1 for v in keys.values())  # one integrator type per record
    finally:
        src.close()


def test_replay_drives_the_records(tmp_path) -> None:
    sc = _scenario('traffic.site.trucks="replay"', "run.duration=1800.0")
    out = run_traffic(sc, tmp_path / "replay.h5", progress=False, figures=False)
    with h5py.File(out) as f:
        det = f["traffic/detections"][...]
        wim = f["traffic/site_wim"][...]
        start = f["traffic"].attrs["site_start"]
    heavy = det[det["wim"] == 1]
    # the records of the half hour (those at its very start entered in the warm-up: all reach the bridge)
    assert sorted(heavy["gross_weight"].tolist()) == sorted(wim["gross_weight"].tolist())
    t_rec = np.sort(wim["time_of_day"] - start)
    t_sim = np.sort(heavy["time"])
    assert np.abs(t_sim - t_rec).max() < 3.0  # at the bridge within seconds of the WIM time


def test_a_bad_site_file_fails_at_load_with_file_line_and_column(tmp_path) -> None:
    counts = (ROOT / "scenarios" / "site" / "counts.csv").read_text().splitlines()
    counts[10] = counts[10].rsplit(",", 1)[0] + ",-3"
    (tmp_path / "counts.csv").write_text("\n".join(counts) + "\n")
    text = textwrap.dedent(f"""
        [traffic]
        source = "site"
        speed_limit = 22.22
        [traffic.site]
        counts = "counts.csv"
        wim = "{(ROOT / 'scenarios' / 'site' / 'wim.csv').as_posix()}"
        start = "07:00"
        """)
    with pytest.raises(ConfigError) as e:
        loads_scenario(text, tmp_path / "s.toml")
    assert "counts.csv line 11" in str(e.value.source) and e.value.key == "count" and e.value.value == "-3"


def test_site_keys_are_checked(tmp_path) -> None:
    base = '[traffic]\nsource = "site"\n'
    with pytest.raises(ConfigError, match="needs site"):
        loads_scenario(base, tmp_path / "a.toml")
    with pytest.raises(ConfigError, match="site file not found"):
        loads_scenario(base + 'site = "nope.toml"\n', tmp_path / "a.toml")
    site = ROOT / "scenarios" / "site"
    (tmp_path / "site.toml").write_text(f'counts = "{(site / "counts.csv").as_posix()}"\nstart = "25:00"\n')
    with pytest.raises(ConfigError) as e:
        loads_scenario(base + 'site = "site.toml"\n', tmp_path / "a.toml")
    assert e.value.key == "start" and str(e.value.source).endswith("site.toml")
    (tmp_path / "site.toml").write_text(f'counts = "{(site / "counts.csv").as_posix()}"\nstart = "23:30"\n')
    with pytest.raises(ConfigError, match="after the last count interval"):
        loads_scenario(base + 'site = "site.toml"\n[run]\nduration = 3600.0\n', tmp_path / "a.toml")
    sc = loads_scenario(base + 'site = "site.toml"\n[run]\nduration = 600.0\nwarmup = 10.0\n', tmp_path / "a.toml")
    with pytest.raises(ConfigError, match="warm-up of at least"):
        SiteTraffic(sc)
    with pytest.raises(ConfigError, match="only used with"):
        loads_scenario('[traffic]\nsite = "site.toml"\n', tmp_path / "a.toml")


@pytest.mark.slow
def test_a_whole_day_matches_the_wim_weights(tmp_path) -> None:
    """The whole example day (about 75 s): every heavy vehicle that crossed against the 589 WIM records
    of the heavy classes, and the speed means of every lane and class with 30 or more vehicles
    (measured, benchmarks/bench_site_fit.py, seeds 1-3: KS D 0.003-0.012 against the 5 % critical value
    0.079, balanced bootstrap; speed means within 1.1 % where 53 or more vehicles, 2.5 % in the smallest
    cells, 6 and 16 vehicles)."""
    sc = _scenario('traffic.site.start="00:02"', "run.duration=86280.0")
    out = run_traffic(sc, tmp_path / "day.h5", progress=False, figures=False)
    with h5py.File(out) as f:
        s = summary(f["traffic/fit"][...])
    assert s["n_heavy_sim"] >= 580
    assert s["gross_weight_ks"] < 0.05
    assert s["speed_mean_rel_max_30"] < 0.05
    assert s["geh_share_below_5"] >= 0.95 and abs(s["total_flow"]) <= 0.02


def test_the_wheel_load_summary_of_a_coupled_run_holds_the_wim_record_models(tmp_path) -> None:
    """A coupled site run of 6 s (replay, a 25 m beam) in which the 7-axle WIM record of 10:08:16.77
    (FHWA class 13, 14 wheels; the library heavy truck has 6) enters the path after the setup: its
    /wheel_loads row holds 14 static wheel loads that sum to the record's gross weight (the CSV's sum of
    its axle weights), and the class summary lists the WIM-record models (no index error, no class -1)."""
    from cosim.pipeline.run import run_simulation
    from cosim.scenario import site as scenario_site

    text = site_beam_text(6.0, "replay", "10:08:10")
    sc = loads_scenario(text, tmp_path / "s.toml")
    rec = next(r for r in scenario_site.load(sc).fleet.records if r.n_axles == 7 and abs(r.time - 36496.77) < 0.01)
    out = run_simulation(sc, tmp_path / "r.h5", progress=False, figures=False, report=False)
    with h5py.File(out) as f:
        wl = f["wheel_loads"]
        classes = [c.decode() for c in wl["classes"][...]]
        types = [t.decode() for t in wl["type"][...]]
        static = wl["static"][...]
        n_cls = dict(zip(classes, wl["class_vehicles"][...].tolist()))
        det = f["traffic/detections"][...]
    assert static.shape[1] >= 14
    assert {"car", "light_truck", "heavy_truck"} <= set(classes)
    # a row's type is the integrator's key: a library class name, or "model.<model name>.<hash>"
    names = [t.split(".")[1] if t.startswith("model.") else t for t in types]
    wim = [i for i, n in enumerate(names) if n.startswith("wim_")]
    assert wim, types  # WIM vehicles ran
    for i in wim:  # every WIM-record model that ran is a class of the summary, and counted there
        assert names[i] in classes and n_cls[names[i]] >= 1, (names[i], classes)
    big = [i for i in range(len(types)) if np.isfinite(static[i]).sum() == 14]
    assert len(big) == 1 and names[big[0]] == "wim_class13_7axle", types
    assert np.nansum(static[big[0]]) == pytest.approx(rec.gross_weight, rel=1e-9)
    assert rec.gross_weight == pytest.approx(sum(rec.axle_weights), rel=1e-6)
    assert (det["axles"] == 7).sum() == 1  # it crossed the detector at the bridge entrance
