"""Site traffic at the edges a user meets: a night-time window with no heavy vehicle and no whole count interval,
mismatched units, a counts file that leaves a lane out (the real SUMO and the shipped example's files)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from conftest import ROOT

from cosim.io.reader import Results
from cosim.pipeline.traffic_only import run_traffic
from cosim.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

SITE = ROOT / "scenarios" / "site.toml"


@pytest.fixture(scope="module")
def last_minute(tmp_path_factory):
    """``cosim traffic`` of the example's last minute, 23:59-24:00: a car or two, no heavy vehicle, and no count
    interval wholly inside the window (the log records are kept)."""
    out = tmp_path_factory.mktemp("site_edges") / "last_minute.h5"
    sc = load_scenario(SITE, ['traffic.site.start="23:59"', "run.duration=60.0", "run.warmup=60.0"])
    return _traffic_with_log(sc, out)


def _traffic_with_log(sc, out) -> tuple:
    """``cosim traffic`` of ``sc`` into ``out``: the results file and the messages of ``cosim.pipeline.site``'s
    log (at INFO, whatever the logging set-up)."""
    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append  # type: ignore[method-assign]
    logger = logging.getLogger("cosim.pipeline.site")
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        path = run_traffic(sc, out, progress=False, figures=False)
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    return path, [r.getMessage() for r in records]


def _fit_line(sc, out) -> str:
    """The "site fit:" log line of ``cosim traffic`` of ``sc`` into ``out``."""
    return next(m for m in _traffic_with_log(sc, out)[1] if m.startswith("site fit:"))


def test_a_site_without_wim_records_is_not_said_to_have_no_heavy_vehicle(tmp_path) -> None:
    """Counts alone (no speeds, no WIM file): the heavy vehicles are library trucks and cross the bridge, but there
    are no records to weigh them against; the log line says that, not "no heavy vehicle crossed" nor "nan"."""
    site = ROOT / "scenarios" / "site"
    toml = tmp_path / "counts_only.toml"
    toml.write_text(f'format_version = 1\n[run]\nduration = 900.0\nwarmup = 60.0\n[traffic]\nsource = "site"\n'
                    f'lanes = 3\nspeed_limit = 22.22\n[traffic.site]\ncounts = "{(site / "counts.csv").as_posix()}"\n'
                    'start = "07:00"\n[output]\ntrajectories = false\n')
    out = tmp_path / "counts_only.h5"
    line = _fit_line(load_scenario(toml), out)
    with Results(out) as res:
        cls = res.detections["class"]
    assert np.sum(cls == b"heavy_truck") > 0  # library heavy trucks did cross
    assert "no WIM records" in line and "no heavy vehicle crossed" not in line and "nan" not in line.lower(), line


def test_a_window_without_heavy_vehicles_says_so_instead_of_nan(last_minute, tmp_path) -> None:
    """The fit of a window no count interval lies inside and no heavy vehicle crossed: the log line, the report and
    the weight figure say what is missing; before, they printed "GEH < 5 for nan % of 0 ...", "KS D nan"."""
    from cosim.viz.report import write_report
    from cosim.viz.site import weight_figure

    path, messages = last_minute
    with Results(path) as res:
        fit, det, wim = res.traffic_fit, res.detections, res.site_wim
        assert res.group_attrs("traffic")["fit_n_heavy"] == 0
        assert not np.any(det["wim"] == 1)  # no heavy vehicle crossed
        fig = weight_figure(fit, det, wim)
    line = next(m for m in messages if m.startswith("site fit:"))
    assert "nan" not in line.lower(), line
    assert "no count interval lies wholly inside the recorded time" in line and "no heavy vehicle crossed" in line
    titles = [ax.get_title() for ax in fig.axes]
    assert not any("nan" in t for t in titles), titles
    assert "no heavy vehicle" in titles[1]
    page = write_report(path, tmp_path).read_text()
    fit_part = page[page.index("Fit to the site data"):page.index("Speeds at the bridge entrance")]
    assert "nan" not in fit_part, fit_part
    assert "no heavy vehicle crossed in the recorded time" in fit_part
    assert "no count interval lies wholly inside the recorded time" in fit_part


def test_the_speed_sd_of_a_single_vehicle_is_not_zero(last_minute, tmp_path) -> None:
    """A lane and class with one vehicle at the bridge has no sample standard deviation: the fit stores NaN and the
    report shows '-' (before: 0 m/s, a perfectly uniform speed, beside the site's 2.2 m/s)."""
    from cosim.viz.report import write_report

    path, _ = last_minute
    with Results(path) as res:
        fit = res.traffic_fit
    sd = fit[fit["metric"] == b"speed_sd"]
    one = sd[sd["n_sim"] == 1]
    assert len(one), sd  # the last minute has single vehicles
    assert np.all(np.isnan(one["sim"])) and np.all(np.isnan(one["statistic"]))
    assert np.all(np.isfinite(one["site"]) & (one["site"] > 0))  # the site's spread is known
    page = write_report(path, tmp_path).read_text()
    speeds = page[page.index("Speeds at the bridge entrance"):page.index("Lane shares per class")]
    assert "<td>0</td>" not in speeds, speeds


def test_wim_speeds_in_km_h_read_as_m_s_are_refused(tmp_path) -> None:
    """The example's WIM file with its units line saying m/s for its km/h speeds: refused at load, naming the file,
    the column and the median (before: valid, and every heavy vehicle drove at 67-69 m/s, 250 km/h, over the bridge
    while the site's limit is 22 m/s)."""
    from cosim.core.errors import ConfigError

    text = (ROOT / "scenarios" / "site" / "wim.csv").read_text()
    assert "# units: weight=kN length=m speed=km/h" in text
    wim = tmp_path / "wim.csv"
    wim.write_text(text.replace("speed=km/h", "speed=m/s"))
    with pytest.raises(ConfigError) as e:
        load_scenario(SITE, [f'traffic.site.wim="{wim.as_posix()}"', "run.duration=60.0"])
    msg = str(e.value)
    assert str(wim) in msg and "speed = " in msg and "km/h" in msg, msg
    assert 60.0 < float(msg.split("speed = ")[1].split(":")[0]) < 90.0  # the trucks' median, 75 km/h as a number


def test_the_report_of_a_traffic_only_run_claims_no_smooth_road(last_minute, tmp_path) -> None:
    """``cosim report`` of a ``cosim traffic`` file (site.toml: roughness "good"): the road section says the run had
    no road; before it said "Smooth road (no roughness)"."""
    from cosim.viz.report import write_report

    path, _ = last_minute
    with Results(path) as res:
        assert res.attrs["kind"] == "traffic"
    page = write_report(path, tmp_path).read_text()
    road = page[page.index('<section id="wheels">'):]
    road = road[:road.index("</section>")]
    assert "Smooth road" not in road, road
    assert "traffic-only run" in road


@pytest.mark.parametrize("drop_lane, lanes", [(3, 3), (None, 4)])
def test_a_lane_the_counts_never_name_is_warned_about(tmp_path, caplog, drop_lane, lanes) -> None:
    """The example's counts without lane 3's lines, or with ``traffic.lanes = 4`` on its three lanes: the scenario
    loads (a lane may be empty) but the log names the file and the lane that no vehicle will use; before, nothing
    said so.  The example as shipped gives no such warning."""
    site = ROOT / "scenarios" / "site"
    counts = tmp_path / "counts.csv"
    lines = (site / "counts.csv").read_text().splitlines(keepends=True)
    counts.write_text("".join(x for x in lines if drop_lane is None or x.startswith("#") or
                              x.split(",")[2:3] != [str(drop_lane)]))
    with caplog.at_level("WARNING", logger="cosim.site.counts"):
        load_scenario(SITE, [f'traffic.site.counts="{counts.as_posix()}"', f"traffic.lanes={lanes}",
                             f'traffic.site.speeds="{(site / "speeds.csv").as_posix()}"',
                             f'traffic.site.wim="{(site / "wim.csv").as_posix()}"', "run.duration=60.0"])
    msgs = [r.getMessage() for r in caplog.records if r.name == "cosim.site.counts"]
    empty = drop_lane or lanes
    assert len(msgs) == 1 and str(counts) in msgs[0] and f"lane {empty} of the road's {lanes} lanes" in msgs[0], msgs
    caplog.clear()
    with caplog.at_level("WARNING", logger="cosim.site.counts"):
        load_scenario(SITE, ["run.duration=60.0"])
    assert not [r for r in caplog.records if r.name == "cosim.site.counts"]


@pytest.mark.parametrize("units, scale, what", [
    ("length=ft", 1.0, "shortest axle spacing is 0.39"),     # metres read as feet: tandems 0.39 m apart
    ("length=mm", 1.0, "shortest axle spacing is 0.0012"),   # metres read as millimetres
    ("length=m", 1000.0, "wheelbase is 1.667e+04 m"),        # millimetres read as metres: trucks 17 km long
])
def test_wim_axle_spacings_in_the_wrong_unit_are_refused(tmp_path, units, scale, what) -> None:
    """The example's WIM records with their spacings in the wrong length unit: refused at load, naming the file and
    the median (before: valid, and every heavy vehicle became a model with axles 0.4 m, 1 mm or 1.4 km apart)."""
    from cosim.core.errors import ConfigError

    lines = (ROOT / "scenarios" / "site" / "wim.csv").read_text().splitlines()
    out = []
    for x in lines:
        if x.startswith("# units:"):
            x = x.replace("length=m", units)
        elif x[:1].isdigit():
            f = x.split(",")
            f[8] = ";".join(f"{float(s) * scale:.2f}" for s in f[8].split(";"))
            x = ",".join(f)
        out.append(x)
    wim = tmp_path / "wim.csv"
    wim.write_text("\n".join(out) + "\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(SITE, [f'traffic.site.wim="{wim.as_posix()}"', "run.duration=60.0"])
    msg = str(e.value)
    assert str(wim) in msg and "axle_spacings = " in msg and what in msg and "units" in msg, msg


def test_validate_warns_of_a_replay_with_no_wim_record_in_the_window(tmp_path, caplog) -> None:
    """``trucks = "replay"`` with the example's morning counts (06:00-09:00) and its afternoon WIM records
    (12:00-18:00): the run would have no heavy vehicle at 07:00. ``cosim validate`` now says so, as the run does
    when it plans its demand; before, it said only "valid scenario". A replay of the example's own records, and a
    bootstrap of the afternoon records, are not warned about."""
    from cosim.cli.main import main

    site = ROOT / "scenarios" / "site"
    counts = [x for x in (site / "counts.csv").read_text().splitlines()
              if x.startswith(("#", "interval_start")) or x[11:13] in ("06", "07", "08")]
    (tmp_path / "counts.csv").write_text("\n".join(counts) + "\n")
    wim = [x for x in (site / "wim.csv").read_text().splitlines()
           if x.startswith(("#", "id")) or x.split(",")[1][:2] in ("12", "13", "14", "15", "16", "17")]
    (tmp_path / "wim.csv").write_text("\n".join(wim) + "\n")
    common = ["run.duration=900.0", "run.warmup=60.0", 'traffic.site.start="07:00"',
              f'traffic.site.speeds="{(site / "speeds.csv").as_posix()}"']
    cases = {
        "afternoon replay": [f'traffic.site.counts="{(tmp_path / "counts.csv").as_posix()}"',
                             f'traffic.site.wim="{(tmp_path / "wim.csv").as_posix()}"', "traffic.site.trucks=replay"],
        "afternoon bootstrap": [f'traffic.site.counts="{(tmp_path / "counts.csv").as_posix()}"',
                                f'traffic.site.wim="{(tmp_path / "wim.csv").as_posix()}"'],
        "own replay": ["traffic.site.trucks=replay"],
    }
    warned = {}
    for name, sets in cases.items():
        caplog.clear()
        with caplog.at_level("WARNING", logger="cosim.site.demand"):
            args = ["validate", str(SITE)] + [a for s in common + sets for a in ("--set", s)]
            assert main(args) == 0
        warned[name] = [r.getMessage() for r in caplog.records if r.name == "cosim.site.demand"]
    assert len(warned["afternoon replay"]) == 1, warned
    msg = warned["afternoon replay"][0]
    assert "0 WIM records" in msg and str(tmp_path / "wim.csv") in msg and "06:59-07:15" in msg, msg
    assert not warned["afternoon bootstrap"] and not warned["own replay"], warned


@pytest.mark.parametrize("sets, said", [
    (["traffic.site.trucks=replay", "traffic.site.garage_kernel=true"], "garage_kernel = true has no effect"),
    (["traffic.site.trucks=replay", 'traffic.site.wim=""'], 'trucks = "replay" without a WIM file'),
    (["traffic.site.garage_kernel=true"], None),  # a bootstrap perturbed: as documented
])
def test_site_keys_without_effect_are_warned_about_once(tmp_path, caplog, sets, said) -> None:
    """``garage_kernel`` with a replay, a replay without WIM records: the run ignored them silently; the scenario now
    loads with one warning each (once, though the site is checked three times by ``cosim validate``)."""
    from cosim.cli.main import main

    site = ROOT / "scenarios" / "site"
    toml = tmp_path / "site.toml"
    text = (SITE.read_text().replace('"site/', f'"{site.as_posix()}/'))
    if 'traffic.site.wim=""' in sets:
        text = text.replace(f'wim = "{site.as_posix()}/wim.csv"', "")
        sets = [s for s in sets if not s.startswith("traffic.site.wim")]
    toml.write_text(text)
    with caplog.at_level("WARNING", logger="cosim.scenario.site"):
        args = [a for s in sets for a in ("--set", s)]
        assert main(["validate", str(toml), "--set", "run.duration=60.0", *args]) == 0
    msgs = [r.getMessage() for r in caplog.records if r.name == "cosim.scenario.site"]
    if said is None:
        assert not msgs, msgs
    else:
        assert len(msgs) == 1 and said in msgs[0] and str(toml) in msgs[0], msgs
