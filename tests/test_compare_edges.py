"""``cosim compare-traffic`` near the densest ring the CA holds (real SUMO and the CA)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from cosim.io.comparison import load_comparison
from cosim.pipeline.compare import compare_traffic
from cosim.scenario.loading import load_scenario
from cosim.viz.traffic import compare_figures

from conftest import ROOT

pytestmark = [pytest.mark.e2e, pytest.mark.sumo]


def test_distributions_near_jam_density_draw_without_a_nan_density(tmp_path) -> None:
    """75 veh/km/lane (the CA's ring holds 78): in 30 s one CA vehicle crosses the bridge start, so the CA has one
    time headway, beyond the bins of SUMO's; numpy's density of no value in the bins was 0/0 ("RuntimeWarning:
    invalid value encountered in divide", printed to the user) and the legend showed a CA line that was not drawn.
    Now the figures draw without a warning and the legend counts each source's values."""
    sc = load_scenario(ROOT / "scenarios" / "prototype.toml", ["run.warmup=30.0", "traffic.density=75.0"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        path = compare_traffic(sc, tmp_path, duration=30.0, progress=False)
    h = load_comparison(path)
    assert len(h["ca/headway"]) == 1 and len(h["sumo/headway"]) > 5  # the CA's near-jammed ring barely moves
    assert np.all(h["ca/headway"] > np.percentile(np.concatenate([h["ca/headway"], h["sumo/headway"]]), 99.5))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        files = compare_figures(path, tmp_path / "again")
    assert (tmp_path / "again" / "distributions.png") in files


def test_the_ca_on_a_ring_shorter_than_two_updates_is_measured_forward(tmp_path) -> None:
    """The 45 m ring of a 25 m beam (10 m of road each side: 6 cells) with one CA car: it moves up to 30 m per 1 s
    update, more than half the ring, and the symmetric wrap of the displacement read that as 15 m backwards: mean
    speed -16.75 m/s (-60 km/h) and no crossing (flow 0).  Now the car's mean speed is the automaton's free-flow
    (vmax - p) x 7.5 m/s, and the flow counted at the bridge start is k v."""
    from conftest import force_on_beam_text

    from cosim.io.reader import Results
    from cosim.pipeline.traffic_only import run_traffic

    toml = tmp_path / "tiny.toml"
    toml.write_text(force_on_beam_text("tiny", 60.0))
    sc = load_scenario(toml, ["traffic.source=ca", "traffic.step=1.0", "traffic.boundary=periodic",
                              "run.warmup=10.0", "traffic.composition={car=1.0}"])
    out = run_traffic(sc, tmp_path / "tiny.h5", progress=False, figures=False)
    with Results(out) as r:
        a = r.traffic_attrs
    assert a["periodic"] and a["approach"] + a["bridge"] + a["exit"] == pytest.approx(45.0)
    car = sc.traffic.ca.types["car"]
    free = (car.vmax - car.p) * sc.traffic.ca.cell_length  # 28.1 m/s
    assert a["measured_mean_speed"] == pytest.approx(free, rel=0.05)
    k_v = a["measured_density"] * a["measured_mean_speed"] * 3.6
    assert a["measured_flow"] == pytest.approx(k_v, rel=0.05)


@pytest.mark.parametrize("which", ["site", "listed"])
def test_compare_traffic_of_a_site_or_listed_scenario_says_what_it_compares(tmp_path, caplog, which) -> None:
    """``cosim compare-traffic scenarios/site.toml`` ran both rings at the default 33 veh/km/lane and composition
    and said nothing of the site it left out; now a warning says what is compared and what is not used."""
    from conftest import force_on_beam_text

    if which == "site":
        sc = load_scenario(ROOT / "scenarios" / "site.toml", ["run.warmup=20.0"])
    else:
        toml = tmp_path / "listed.toml"
        toml.write_text(force_on_beam_text("listed", 5.0))
        sc = load_scenario(toml, ["run.warmup=5.0"])
    with caplog.at_level("WARNING", logger="cosim.pipeline.compare"):
        compare_traffic(sc, tmp_path / "cmp", duration=5.0, progress=False)
    msgs = [r.getMessage() for r in caplog.records if r.name == "cosim.pipeline.compare"]
    assert len(msgs) == 1 and f"traffic.source = '{which}'" in msgs[0] and "are not used" in msgs[0], msgs
    assert "traffic.density = 33 veh/km/lane" in msgs[0]
