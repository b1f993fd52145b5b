"""``cosim report`` and the figures on unusual results files: real runs of a force on a 25 m beam."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.io.reader import Results
from cosim.pipeline.run import run_simulation
from cosim.scenario.loading import load_scenario
from cosim.viz.deck import history_figure

from conftest import ROOT, force_on_beam_text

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
    wheels = page[page.index('<section id="wheels">'):]
    wheels = wheels[:wheels.index("</section>")]
    assert "No vehicle was on the road in the recorded time: no dynamic wheel loads." in wheels, wheels
    assert "<th>DLC" not in wheels  # no empty table


class _Stop(Exception):
    pass


def test_the_report_of_a_stopped_run_names_what_is_written_at_the_end(tmp_path, monkeypatch) -> None:
    """A run stopped after its first checkpoint (its real partial file): the traffic statistics, the wheel-load table
    and the footprint's contact lengths are written when a run ends, so the report says so; before it showed an
    empty traffic table, an empty wheel-load table with "smallest tyre force n/a N; n/a lift-offs" and
    "contact lengths  m"."""
    from cosim.io.writer import partial_path
    from cosim.pipeline import checkpoint as ckp
    from cosim.viz.report import write_report

    out = tmp_path / "stopped.h5"
    toml = tmp_path / "stopped.toml"
    toml.write_text(force_on_beam_text("stopped", 1.0, f'checkpoint_every = 0.2\noutput = "{out.as_posix()}"\n')
                    .replace('roughness = "none"', 'roughness = "good"'))

    def stop(path, step) -> None:
        raise _Stop(step)

    monkeypatch.setattr(ckp, "after_write", stop)
    with pytest.raises(_Stop):
        run_simulation(load_scenario(toml), progress=False, figures=False, report=False)
    monkeypatch.setattr(ckp, "after_write", None)
    part = partial_path(out)
    with Results(part) as r:
        assert not r.complete and not r.traffic_attrs
    page = write_report(part, tmp_path).read_text()
    sec = {k: page[page.index(f'<section id="{k}">'):] for k in ("traffic", "wheels")}
    sec = {k: v[:v.index("</section>")] for k, v in sec.items()}
    assert "the traffic statistics (/traffic attributes, written when the run ends)" in sec["traffic"]
    assert "dynamic wheel loads (/wheel_loads, written when the run ends)" in sec["wheels"]
    assert "n/a lift-offs" not in sec["wheels"] and "<th>DLC" not in sec["wheels"]
    assert "contact lengths  m" not in sec["wheels"] and "written when the run ends" in sec["wheels"]


def test_a_scenario_that_stores_no_deck_response_is_warned_about(tmp_path, caplog) -> None:
    """``output.nodes = []``, ``output.elements = []``, no points and ``output.deck = false``: the run solves the
    bridge and keeps nothing of it; the scenario now loads with a warning (before: "valid scenario", and a report
    whose every deck section was "Not in this file").  Keeping either list, or the deck, is not warned about."""
    toml = tmp_path / "nothing.toml"
    toml.write_text(force_on_beam_text("nothing", 0.1))
    warned = {}
    for name, sets in {"nothing": ["output.nodes=[]", "output.elements=[]", "output.deck=false"],
                       "nodes": ["output.elements=[]", "output.deck=false"],
                       "deck": ["output.nodes=[]", "output.elements=[]"]}.items():
        caplog.clear()
        with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
            load_scenario(toml, sets)
        warned[name] = [r.getMessage() for r in caplog.records if "no deck response" in r.getMessage()]
    assert len(warned["nothing"]) == 1 and str(toml) in warned["nothing"][0], warned
    assert not warned["nodes"] and not warned["deck"], warned


def test_the_report_names_the_bridge_model_not_only_the_deck_kind(tmp_path) -> None:
    """The prototype's modal table said "model kind: plate" (its deck is of plate elements), which reads as
    ``bridge.model = "plate"``, another bridge; the report now gives ``bridge.model`` and what the deck is made of."""
    from cosim.viz.report import write_report

    out = tmp_path / "proto.h5"
    sc = load_scenario(ROOT / "scenarios" / "prototype.toml",
                       ["run.duration=0.05", "run.warmup=1.0", "output.deck=false", "bridge.static_correction=false",
                        f'run.output="{out.as_posix()}"'])
    run_simulation(sc, progress=False, figures=False, report=False)
    page = write_report(out, tmp_path).read_text()
    modes = page[page.index('<section id="modes">'):]
    modes = modes[:modes.index("</section>")]
    assert "<td>bridge model (bridge.model)</td><td>prototype</td>" in modes.replace(' class="l"', ""), modes[:600]
    assert "plate (shell) elements" in modes and "model kind" not in modes
