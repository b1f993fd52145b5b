"""Deck figures (cosim.viz.deck, cosim.viz.traffic.run_figures) and the HTML report (cosim.viz.report).

The synthetic results files come from ``test_results_api.make_results``; the numbers the report
must show are computed here independently from the arrays written into those files.
"""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cosim.viz import deck as plots_deck
from cosim.viz.traffic import run_figures
from cosim.viz.report import SECTIONS, run_report, write_report
from cosim.io.reader import Results
from test_results_api import SPANS, Synthetic, make_results

pytestmark = pytest.mark.e2e

TRAFFIC_PNG = {"space_time.png", "vehicles_on_bridge.png"}
# the report's Figs. 3.9/3.15 (plan), 3.10-3.14, 3.16-3.27, 3.28-3.31
DECK_PNG = {"vehicle_contact_force.png", "deck_plan.png", "deck_extreme_vertical.png", "deck_extreme_torsional.png",
            "emtl_history.png",
            "deck_emtl_min.png", "deck_damage.png", "deck_damage_log10.png"}
DECK_PNG |= {f"disp_{c}_history.png" for c in ("vertical", "lateral", "torsional")}
DECK_PNG |= {f"stress_{s}_{c}_history.png" for s in ("top", "bottom") for c in ("sxx", "syy", "txy")}
DECK_PNG |= {f"deck_top_min_{c}.png" for c in ("sxx", "syy", "txy")}
DECK_PNG |= {f"deck_bottom_max_{c}.png" for c in ("sxx", "syy", "txy")}


class _Tables(HTMLParser):
    """Collects the text of every table cell, per table, per section id."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[list[str]]]] = {}
        self.imgs: list[str] = []
        self.links: list[str] = []
        self._sec = ""
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self._sec = a.get("id", "")
        elif tag == "table":
            self.tables.setdefault(self._sec, []).append([])
        elif tag == "tr":
            self.tables[self._sec][-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self.imgs.append(a.get("src", ""))
        for k in ("href", "src"):
            if k in a and tag != "img":
                self.links.append(a[k])

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[self._sec][-1][-1].append("".join(self._cell))
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _parse(html: str) -> _Tables:
    p = _Tables()
    p.feed(html)
    return p


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> tuple[Synthetic, list[Path], Path]:
    d = tmp_path_factory.mktemp("full")
    syn = make_results(d / "run.h5")
    files = run_figures(syn.path, d / "figs")
    page = write_report(syn.path, d / "report", figures=files)
    return syn, files, page


def test_every_figure_is_written_as_150_dpi_png(full) -> None:
    syn, files, _ = full
    assert {f.name for f in files} == DECK_PNG | TRAFFIC_PNG
    assert {s.name for s in plots_deck.FIGURES} == DECK_PNG
    for f in files:
        with Image.open(f) as im:
            assert im.format == "PNG" and im.size[0] > 600
            assert im.info["dpi"] == pytest.approx((150, 150), abs=0.5)


def test_deck_plan_axes_are_to_scale_with_supports_and_girders(tmp_path) -> None:
    syn = make_results(tmp_path / "a.h5", traffic=False)
    with Results(syn.path) as r:
        fig, ax, cax = plots_deck._plan_figure(r, "t")
        plots_deck.decorate_plan(ax, r)
        assert ax.get_aspect() == 1.0
        assert ax.get_xlabel() == "x along the bridge [m]" and ax.get_ylabel() == "y across [m]"
        xs = sorted({round(float(ln.get_xdata()[0]), 6) for ln in ax.lines if ln.get_linestyle() == "-."})
        ys = sorted({round(float(ln.get_ydata()[0]), 6) for ln in ax.lines if ln.get_linestyle() == "--"})
    np.testing.assert_allclose(xs, np.concatenate([[0], np.cumsum(SPANS)]), atol=1e-9)
    np.testing.assert_allclose(ys, syn.girder_y)


def test_structure_lines_fall_back_to_scenario_then_grid(tmp_path) -> None:
    syn = make_results(tmp_path / "b.h5", traffic=False, attrs_lines=False,
                       scenario='[bridge]\nmodel = "beam"\nspans = [22.1, 29.5, 22.1]\n')
    with Results(syn.path) as r:
        lines = plots_deck.structure_lines(r)
    assert lines.source == "scenario"
    np.testing.assert_allclose(lines.support_x, [0.0, 22.1, 51.6, 73.7])
    # spans that do not match the stored grid are not drawn: only the deck ends
    syn = make_results(tmp_path / "c.h5", traffic=False, attrs_lines=False,
                       scenario='[bridge]\nmodel = "beam"\nspans = [30.0, 43.7]\n')
    with Results(syn.path) as r:
        lines = plots_deck.structure_lines(r)
    assert lines.source == "grid"
    np.testing.assert_allclose(lines.support_x, [0.0, 73.7])


def test_maps_show_the_envelope_values(tmp_path) -> None:
    """The plotted field of the vertical map is the minimum over time, on the deck grid (mm)."""
    syn = make_results(tmp_path / "m.h5", traffic=False)
    captured = {}
    orig = plots_deck._field_plot

    def spy(ax, res, values, where, cmap=None):
        captured["values"], captured["where"] = np.array(values), where
        return orig(ax, res, values, where, cmap)

    plots_deck._field_plot = spy
    try:
        with Results(syn.path) as r:
            assert plots_deck.extreme_displacement_map(r, tmp_path / "v.png", "vertical").exists()
            np.testing.assert_allclose(captured["values"], 1e3 * syn.disp[:, :, 0].min(axis=0))
            assert captured["where"] == "nodes"
            plots_deck.extreme_stress_map(r, tmp_path / "s.png", "bottom", "tau_xy")
            np.testing.assert_allclose(captured["values"], 1e-3 * syn.stress[:, :, 1, 2].max(axis=0))
            assert captured["where"] == "elements"
            plots_deck.damage_map(r, tmp_path / "d.png", log10=True)
            pos = syn.damage[syn.damage > 0]
            np.testing.assert_allclose(captured["values"].max(), np.log10(pos.max()))
            assert captured["values"].min() == pytest.approx(np.log10(pos.max()) - 8.0)
    finally:
        plots_deck._field_plot = orig


def test_contact_force_figure_sums_the_present_wheels(tmp_path, monkeypatch) -> None:
    syn = make_results(tmp_path / "f.h5")
    seen = {}

    def spy(t, y, labels, out, title, ylabel, unit):
        seen.update(t=t, y=y, labels=labels, unit=unit)
        return out

    monkeypatch.setattr(plots_deck, "_history_figure", spy)
    with Results(syn.path) as r:
        plots_deck.contact_force_history(r, tmp_path / "c.png")
    g = 9.80665 / 4 * (1 + 0.05 * np.sin(2 * np.pi * 3 * syn.t))
    np.testing.assert_allclose(seen["y"][:, 0], 4 * 30e3 * g)  # four wheels of the truck
    np.testing.assert_allclose(seen["y"][syn.t >= 0.2, 1], 3 * 1.5e3 * g[syn.t >= 0.2])  # three present wheels
    assert np.all(np.isnan(seen["y"][syn.t < 0.2, 1]))  # not on the system yet
    assert seen["labels"] == ["vehicle 0 (heavy_truck)", "vehicle 1 (car)"] and seen["unit"] == "N"


def test_a_history_figure_of_many_columns_shows_the_largest(tmp_path, monkeypatch) -> None:
    """Of 1800 columns the figure draws the 12 with the largest peak magnitude, in their order, and says so."""
    from matplotlib.axes import Axes

    drawn, plot = [], Axes.plot

    def spy(self, x, y, **kw):
        drawn.append((np.asarray(y), kw["label"]))
        return plot(self, x, y, **kw)

    monkeypatch.setattr(Axes, "plot", spy)
    t = np.linspace(0.0, 1.0, 50)
    k = np.arange(1800)
    peak = np.where(k % 150 == 7, 10.0 + k / 1800.0, 1.0)  # columns 7, 157, ..., 1657: the 12 largest
    y = np.sin(np.pi * t)[:, None] * peak[None, :] * np.where(k % 2, -1.0, 1.0)[None, :]
    y[3, 0] = np.nan
    out = plots_deck._history_figure(t, y, [f"c{i}" for i in k], tmp_path / "h.png", "Many", "load", "N")
    assert out.exists()
    assert [lab for _, lab in drawn] == [f"c{i}" for i in range(7, 1800, 150)]
    assert len(drawn) == plots_deck.MAX_HISTORY_LINES == 12
    assert np.nanmax(np.abs(drawn[-1][0])) == pytest.approx(10.0 + 1657 / 1800.0, rel=1e-2)  # unscaled (N)


def test_html_is_self_contained_with_every_section(full) -> None:
    syn, files, page = full
    text = page.read_text(encoding="utf-8")
    assert page.name == "run_report.html"
    assert not re.search(r"https?://", text) and "<link" not in text and "<script" not in text
    p = _parse(text)
    assert len(p.imgs) == len(files)
    for src in p.imgs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert all(link.startswith("#") for link in p.links)
    for key, title in SECTIONS:
        assert f'<section id="{key}"><h2>{title}</h2>' in text.replace("&#x27;", "'")
    assert "COMPLETE: the run finished cleanly" in text and "NOT COMPLETE" not in text
    assert "synthetic-deck" in text and "[bridge]" in text  # the scenario text
    assert "SUMO version" in text and "1.20.0" in text and "12345" in text


def _num(cell: str) -> float:
    return float(cell.replace("−", "-"))


def test_extremes_table_matches_independent_maxima(full) -> None:
    syn, _, page = full
    tables = _parse(page.read_text(encoding="utf-8")).tables["extremes"]
    nodes_t, elems_t, t41 = tables
    assert nodes_t[0][:4] == ["node", "x [m]", "y [m]", "|vertical| max [m]"]
    for row, n in zip(nodes_t[1:], syn.nodes):
        assert int(row[0]) == n
        h = syn.disp[:, n - 1]
        for c in range(3):
            k = int(np.argmax(np.abs(h[:, c])))
            assert _num(row[3 + 2 * c]) == pytest.approx(abs(h[k, c]), rel=5e-4)
            assert _num(row[4 + 2 * c]) == pytest.approx(syn.t[k], abs=1e-9)
    assert len(elems_t) == 1 + 2 * syn.elements.size
    for row in elems_t[1:]:
        e, j = int(row[0]), ("top", "bottom").index(row[1])
        h = syn.stress[:, e - 1, j]
        for c in range(3):
            k = int(np.argmax(np.abs(h[:, c])))
            assert _num(row[4 + 2 * c]) == pytest.approx(abs(h[k, c]), rel=5e-4)
            assert _num(row[5 + 2 * c]) == pytest.approx(syn.t[k], abs=1e-9)
    # Table 4.1 style: largest over the representative nodes / elements
    hdr, row = t41
    sel_d = syn.disp[:, syn.nodes - 1]
    sel_s = syn.stress[:, syn.elements - 1]
    assert _num(row[hdr.index("vertical [m]")]) == pytest.approx(np.abs(sel_d[..., 0]).max(), rel=5e-4)
    assert _num(row[hdr.index("torsional [rad]")]) == pytest.approx(np.abs(sel_d[..., 2]).max(), rel=5e-4)
    assert _num(row[hdr.index("normal stress [Pa]")]) == pytest.approx(np.abs(sel_s[..., :2]).max(), rel=5e-4)
    assert _num(row[hdr.index("shear stress [Pa]")]) == pytest.approx(np.abs(sel_s[..., 2]).max(), rel=5e-4)


def test_modal_traffic_and_fatigue_tables(full) -> None:
    syn, _, page = full
    tables = _parse(page.read_text(encoding="utf-8")).tables
    modal = tables["modes"][1]
    assert modal[1][:5] == ["1", "1.704", "0.5869", "2", "longitudinal"]  # T = 1 / f
    assert _num(modal[4][2]) == pytest.approx(1 / 6.513, rel=5e-4) and modal[4][4] == "transverse"
    traffic = dict(r for r in tables["traffic"][0][1:])
    assert traffic["measured space-mean speed"] == "25.00 m/s (90.0 km/h)"
    assert traffic["measured density [veh/km/lane]"] == "33.10" and traffic["teleports (SUMO)"] == "0"
    by_class = {r[0]: r[1] for r in tables["traffic"][1][1:]}
    assert by_class == {"car": "2", "heavy_truck": "1", "total": "3"}
    fat = dict(r for r in tables["fatigue"][0][1:])
    i = int(np.argmax(syn.damage))
    assert _num(fat["maximum hourly damage factor γ0 [1/h]"]) == pytest.approx(syn.damage[i], rel=5e-4)
    assert fat["at node"] == str(i + 1)
    assert fat["at (x, y) [m]"] == f"({syn.xyz[i, 0]:.2f}, {syn.xyz[i, 1]:.2f})"
    assert _num(fat["shortest fatigue life [years]"]) == pytest.approx(1 / syn.damage[i] / 8760, rel=5e-4)
    assert fat["strength preset"] == "consistent" and fat["cycle counting"] == "passage"
    assert fat["fatigue punching-shear strength P_f0 [N]"].startswith("2.149e+05")


def test_emtl_section_states_the_extreme_as_a_number(full) -> None:
    """The EMTL section gives the extreme EMTL over the deck, its node, place and time (from the full field)."""
    syn, _, page = full
    rows = dict(r for r in _parse(page.read_text(encoding="utf-8")).tables["emtl"][0][1:])
    n, k = np.unravel_index(int(np.argmin(syn.emtl.T)), syn.emtl.T.shape)
    value = rows["extreme (most negative) EMTL over the deck [N]"]
    assert _num(value.split()[0]) == pytest.approx(syn.emtl[k, n], rel=5e-4)
    assert value.endswith(f"({syn.emtl[k, n] / 1e3:.1f} kN)")
    assert rows["at node"] == str(n + 1)
    assert rows["at (x, y) [m]"] == f"({syn.xyz[n, 0]:.2f}, {syn.xyz[n, 1]:.2f})"
    assert _num(rows["time [s]"]) == pytest.approx(syn.t[k], abs=1e-9)


def test_incomplete_run_is_reported_as_not_complete(tmp_path) -> None:
    syn = make_results(tmp_path / "bad.h5", complete=False)
    assert syn.path.name == "bad.partial.h5"
    page = write_report(syn.path, tmp_path / "out")
    text = page.read_text(encoding="utf-8")
    assert '<div class="status bad">NOT COMPLETE' in text
    assert "RuntimeError: bridge energy grew 1e9-fold by step 1200" in text
    assert "COMPLETE: the run finished cleanly" not in text
    # figures were drawn in a temporary folder and embedded: only the page is left
    assert [p.name for p in (tmp_path / "out").iterdir()] == [page.name]
    assert text.count("data:image/png;base64,") == len(DECK_PNG | TRAFFIC_PNG)


def test_traffic_only_file(tmp_path) -> None:
    syn = make_results(tmp_path / "tr.h5", deck=False)
    files = run_figures(syn.path, tmp_path / "figs")
    assert {f.name for f in files} == TRAFFIC_PNG
    with Results(syn.path) as r:
        assert plots_deck.extreme_emtl_map(r, tmp_path / "x.png") is None
        assert plots_deck.displacement_history(r, tmp_path / "y.png", "vertical") is None
        assert plots_deck.deck_plan(r, tmp_path / "z.png") is None
    assert not (tmp_path / "x.png").exists()
    text = write_report(syn.path, tmp_path).read_text(encoding="utf-8")
    for key, title in SECTIONS:
        assert f'<section id="{key}">' in text
    assert "Not in this file: bridge modes" in text and "Not in this file: fatigue results" in text
    assert "33.10" in text and text.count("data:image/png;base64,") == 2


def test_beam_model_and_file_without_fatigue(tmp_path) -> None:
    syn = make_results(tmp_path / "beam.h5", kind="beam", fatigue=False, attrs_lines=False)
    files = run_figures(syn.path, tmp_path / "figs")
    assert {f.name for f in files} == (DECK_PNG | TRAFFIC_PNG) - {"deck_damage.png", "deck_damage_log10.png"}
    text = write_report(syn.path, tmp_path, figures=files).read_text(encoding="utf-8")
    assert "Not in this file: fatigue results" in text


def test_run_report_entry_point(tmp_path, capsys) -> None:
    syn = make_results(tmp_path / "r.h5", traffic=False)
    assert run_report(syn.path, tmp_path / "o") == 0
    assert (tmp_path / "o" / "r_report.html").exists()
    assert "report:" in capsys.readouterr().out
    assert run_report(tmp_path / "missing.h5") == 2
    assert f"results file not found: {tmp_path / 'missing.h5'}" in capsys.readouterr().err
    assert not (tmp_path / "missing_report.html").exists()
