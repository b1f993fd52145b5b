"""``cosim report`` and the figures on unusual results files: real runs of a force on a 25 m beam."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.io.reader import Results
from cosim.pipeline.run import run_simulation
from cosim.scenario.loading import load_scenario
from cosim.viz.deck import history_figure

from conftest import force_on_beam_text

pytestmark = pytest.mark.e2e


def test_a_run_shorter_than_one_output_interval_is_warned_about_and_drawn(tmp_path, caplog) -> None:
    """3 ms recorded at 100 Hz: the scenario loads with a warning that the histories hold one sample, and the history
    figure draws that sample with a note; before, nothing warned and the figure was an empty 1 s axis."""
    out = tmp_path / "short.h5"
    toml = tmp_path / "short.toml"
    toml.write_text(force_on_beam_text("short", 0.003, f'output = "{out.as_posix()}"\n'))
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        sc = load_scenario(toml)
    msgs = [r.getMessage() for r in caplog.records if "output interval" in r.getMessage()]
    assert len(msgs) == 1 and "run.duration = 0.003 s" in msgs[0] and "output.rate = 100 Hz" in msgs[0], msgs
    run_simulation(sc, progress=False, figures=False, report=False)
    with Results(out) as r:
        t, w = r.history_time(), r.node_displacement[:, :, 0]
        w_min = r.get("nodes/displacement_min")[:, 0]
    assert t.size == 1 and t[0] == 0.0
    assert np.all(w_min < 0.0)  # the force is on the deck: the exact extremes over the 3 steps are there
    fig = history_figure(t, w, ["node"], "vertical", "vertical displacement", "m")
    ax = fig.axes[0]
    assert any("1 output sample" in x.get_text() for x in ax.texts)
    assert ax.lines[0].get_marker() == "o"  # the one sample is visible
    caplog.clear()
    toml.write_text(force_on_beam_text("longer", 0.01, f'output = "{(tmp_path / "l.h5").as_posix()}"\n'))
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        load_scenario(toml)
    assert not [r for r in caplog.records if "output interval" in r.getMessage()]  # two samples: no warning


def test_a_run_with_no_vehicle_on_the_road_has_no_mean_speed(tmp_path, caplog) -> None:
    """A listed force that enters after the recorded 0.2 s: no vehicle was on the road, so there is no space-mean
    speed; the file stores NaN, the log and the report say why (before: 0.00 m/s, a jam, in all three)."""
    from cosim.viz.report import write_report

    out = tmp_path / "empty.h5"
    toml = tmp_path / "empty.toml"
    toml.write_text(force_on_beam_text("empty", 0.2, f'output = "{out.as_posix()}"\n')
                    .replace("lane = 0\n", "lane = 0\nenter = 5.0\n"))
    with caplog.at_level("INFO", logger="cosim.response.traffic"):
        run_simulation(load_scenario(toml), progress=False, figures=False, report=False)
    with Results(out) as r:
        v = r.traffic_attrs["measured_mean_speed"]
        assert r.traffic_attrs["measured_density"] == 0.0
    assert np.isnan(v)
    line = next(m.getMessage() for m in caplog.records if m.getMessage().startswith("traffic:"))
    assert "no vehicle on the road" in line and "0.00 m/s" not in line, line
    page = write_report(out, tmp_path).read_text()
    assert "0.00 m/s" not in page and "none: no vehicle on the road in the recorded time" in page
