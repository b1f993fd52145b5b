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
