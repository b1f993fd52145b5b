"""Guards of the command line: existing outputs kept, bad input refused with the file, the key and the value.

``cosim modes`` never replaces a modes file or mode-shape plots without ``overwrite``; ``cosim report`` refuses a
file that is not a cosim results file; ``compare-traffic --densities`` says what is wrong with a sweep; an
unquoted time in ``traffic.site.start`` is named as such; a night-time site run prints no numpy warning; a
study refuses tabulated results that its runs cannot have.  Real files throughout (HDF5, SUMO, the mesh).
"""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import ROOT, site_beam_text

from cosim.cli.main import main
from cosim.cli.modes import run_modes
from cosim.core.errors import ConfigError
from cosim.io.writer import OutputExistsError, ResultsWriter
from cosim.pipeline.compare import parse_range
from cosim.scenario.loading import load_scenario, loads_scenario
from cosim.viz.report import run_report

PROTO = ROOT / "scenarios" / "prototype.toml"
SITE = ROOT / "scenarios" / "site.toml"
CI_STUDY = ROOT / "scenarios" / "studies" / "ci.toml"

BEAM = '[bridge]\nmodel = "beam"\nspans = [25.0]\nn_modes = 4\n'
"""A bridge whose four modes solve in a fraction of a second."""


@pytest.fixture()
def beam_file(tmp_path, monkeypatch) -> Path:
    """A beam scenario file, with a mode cache of its own (empty: nothing solved yet)."""
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    p = tmp_path / "beam.toml"
    p.write_text(BEAM)
    return p


def _solved_anything(tmp_path: Path) -> bool:
    cache = tmp_path / "cache"
    return cache.exists() and any(cache.iterdir())


# ---------------------------------------------------------------------------------------------
# 1. cosim modes: -o FILE and -d DIR are not overwritten without overwrite
# ---------------------------------------------------------------------------------------------

def test_modes_refuses_an_existing_export_file_before_solving(beam_file, tmp_path) -> None:
    mine = tmp_path / "mine.h5"
    mine.write_text("mine\n")
    with pytest.raises(OutputExistsError, match="mine.h5"):
        run_modes(load_scenario(beam_file), export=mine)
    assert mine.read_text() == "mine\n"
    assert not _solved_anything(tmp_path)  # refused before any mode was solved (the cache is still empty)


def test_modes_refuses_a_plot_folder_holding_its_plots_but_not_other_files(beam_file, tmp_path, capsys) -> None:
    sc = load_scenario(beam_file)
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "modes_overview.png").write_bytes(b"mine")
    with pytest.raises(OutputExistsError, match="modes_overview.png"):
        run_modes(sc, plot_dir=plots)
    assert (plots / "modes_overview.png").read_bytes() == b"mine"
    assert not _solved_anything(tmp_path)
    # a folder with files modes does not write (notes, the plot of a mode this 4-mode beam does not have) is fine
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    (other / "mode_07.png").write_bytes(b"mine")
    assert run_modes(sc, plot_dir=other) == 0
    assert sorted(p.name for p in other.iterdir()) == ["mode_01.png", "mode_02.png", "mode_03.png", "mode_04.png",
                                                       "mode_07.png", "modes_overview.png", "notes.txt"]
    assert (other / "mode_07.png").read_bytes() == b"mine" and (other / "notes.txt").read_text() == "keep"
    assert "RuntimeWarning" not in capsys.readouterr().err


def test_modes_overwrite_replaces_the_export_and_the_plots(beam_file, tmp_path) -> None:
    from cosim.bridge.modal_io import read_modal

    mine, plots = tmp_path / "mine.h5", tmp_path / "plots"
    mine.write_text("mine\n")
    plots.mkdir()
    (plots / "mode_01.png").write_bytes(b"mine")
    assert run_modes(load_scenario(beam_file), plot_dir=plots, export=mine, overwrite=True) == 0
    assert read_modal(mine).n_modes == 4
    assert (plots / "mode_01.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_modes_refusal_through_the_cli_exits_2(beam_file, tmp_path, capsys) -> None:
    mine = tmp_path / "mine.h5"
    mine.write_text("mine\n")
    assert main(["-q", "modes", str(beam_file), "-o", str(mine)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cosim: error: ") and str(mine) in err and "--overwrite" in err
    assert mine.read_text() == "mine\n"


# ---------------------------------------------------------------------------------------------
# 2. cosim report: only cosim results files
# ---------------------------------------------------------------------------------------------

def _modal_file(path: Path) -> Path:
    from cosim.bridge.modal_io import write_modal
    from cosim.pipeline.bridge import modal_model_from_config

    return write_modal(modal_model_from_config(loads_scenario(BEAM).bridge), path)


def _other_h5(path: Path) -> Path:
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(3.0)
        f.attrs["complete"] = True  # looks like a results file's attribute, but no format_version
    return path


def _not_h5(path: Path) -> Path:
    path.write_text("mine\n")
    return path


@pytest.mark.parametrize(("make", "key"), [(_modal_file, "format = 'cosim-modes'"), (_other_h5, "format_version"),
                                           (_not_h5, "not an HDF5 file")])
def test_report_refuses_a_file_that_is_not_a_results_file(tmp_path, monkeypatch, capsys, caplog, make, key) -> None:
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    p = make(tmp_path / "file.h5")
    capsys.readouterr()
    out = tmp_path / "report"
    assert run_report(p, out) == 2
    err = capsys.readouterr().err
    assert err.count("not a cosim results file") == 1 and err.count("\n") == 1  # one message, once
    assert str(p) in err and key in err
    assert not [r for r in caplog.records if r.levelname == "ERROR"]
    assert not out.exists()  # nothing written


def test_report_cli_refuses_a_modal_file_and_still_reports_a_results_file(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    modes = _modal_file(tmp_path / "modes.h5")
    assert main(["-q", "report", str(modes), "-d", str(tmp_path / "r1")]) == 2
    assert "not a cosim results file" in capsys.readouterr().err
    assert not (tmp_path / "r1").exists()
    compare = ResultsWriter(tmp_path / "compare.h5", "", {"kind": "compare-traffic"}).finish()
    assert main(["-q", "report", str(compare), "-d", str(tmp_path / "r2")]) == 2
    assert "kind = 'compare-traffic'" in capsys.readouterr().err
    # the partial results file of a failed traffic run (no data) is a results file: reported, NOT COMPLETE
    partial = ResultsWriter(tmp_path / "run.h5", "", {"kind": "traffic"}).fail("stopped")
    assert main(["-q", "report", str(partial), "-d", str(tmp_path / "r3")]) == 0
    assert "NOT COMPLETE" in capsys.readouterr().out
    assert (tmp_path / "r3" / "run.partial_report.html").exists()


# ---------------------------------------------------------------------------------------------
# 3. compare-traffic --densities
# ---------------------------------------------------------------------------------------------

def test_density_range_says_stop_is_below_start() -> None:
    with pytest.raises(ValueError) as info:
        parse_range("60:10:5")
    msg = str(info.value)
    assert msg.startswith("STOP 10 is below START 60") and "STEP > 0" not in msg
    with pytest.raises(ValueError, match="STEP 0 must be > 0"):
        parse_range("5:60:0")
    np.testing.assert_allclose(parse_range("5:20:5"), [5, 10, 15, 20])
    np.testing.assert_allclose(parse_range("10,20,33"), [10, 20, 33])


@pytest.mark.parametrize("text", ["0:10:5", "-5:10:5", "10,0,20", "0"])
def test_density_range_refuses_densities_at_or_below_zero(text) -> None:
    with pytest.raises(ValueError, match=r"must be > 0 veh/km/lane: a ring needs at least one vehicle"):
        parse_range(text)


def test_compare_traffic_cli_names_the_option_and_the_value(capsys) -> None:
    assert main(["-q", "compare-traffic", str(PROTO), "--densities", "60:10:5"]) == 2
    err = capsys.readouterr().err
    assert "--densities: densities = '60:10:5': STOP 10 is below START 60" in err
    assert main(["-q", "compare-traffic", str(PROTO), "--densities", "0:10:5"]) == 2
    assert "START 0 must be > 0" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# 4. an unquoted time in traffic.site.start
# ---------------------------------------------------------------------------------------------

def test_unquoted_site_start_in_the_scenario_file(tmp_path) -> None:
    text = site_beam_text(60.0, "bootstrap", "07:30:00")
    assert 'start = "07:30:00"' in text
    p = tmp_path / "s.toml"
    p.write_text(text.replace('start = "07:30:00"', "start = 07:30:00"))
    with pytest.raises(ConfigError) as info:
        load_scenario(p)
    e = info.value
    assert e.key == "traffic.site.start" and e.value == "07:30:00"
    assert str(e) == f'{p}: traffic.site.start = 07:30:00: write the time as a quoted string, e.g. "07:30:00"'
    p.write_text(text)  # quoted, it loads
    assert load_scenario(p).traffic.site.start == "07:30:00"


def test_unquoted_site_start_with_set_and_in_a_site_file(tmp_path) -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(SITE, ["traffic.site.start=02:00:00"])
    assert str(info.value).endswith('traffic.site.start = 02:00:00: write the time as a quoted string, e.g. "02:00:00"')
    assert "--set traffic.site.start" in info.value.source
    site = (ROOT / "scenarios" / "site").as_posix()
    (tmp_path / "site.toml").write_text(f'counts = "{site}/counts.csv"\nspeeds = "{site}/speeds.csv"\n'
                                        f'wim = "{site}/wim.csv"\nstart = 07:30:00\n')
    scen = tmp_path / "s.toml"
    scen.write_text('[run]\nduration = 60.0\nwarmup = 40.0\n[bridge]\nmodel = "beam"\nspans = [25.0]\nn_modes = 4\n'
                    '[traffic]\nsource = "site"\nsite = "site.toml"\n')
    with pytest.raises(ConfigError) as info:
        load_scenario(scen)
    assert info.value.source == str(tmp_path / "site.toml") and info.value.key == "start"
    assert "write the time as a quoted string" in str(info.value)


def test_a_bad_key_of_an_inline_site_table_is_named_not_the_whole_table(tmp_path) -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(SITE, ["traffic.site.keep_right=-1"])
    assert info.value.key == "traffic.site.keep_right" and info.value.value == -1
    assert "expected table" not in str(info.value)


# ---------------------------------------------------------------------------------------------
# 5. a night-time site run: no numpy warning
# ---------------------------------------------------------------------------------------------

def test_site_summary_of_a_fit_without_any_lane_share_is_nan_without_warning() -> None:
    from cosim.site import fit as F
    from cosim.site.compare import summary

    table = F.fit_table(F.lane_share_fit(["car", "heavy_truck"], np.zeros((3, 2)), np.zeros((3, 2))))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = summary(table)
    assert math.isnan(s["lane_share_max"])
    some = F.fit_table(F.lane_share_fit(["car"], np.array([[3.0], [1.0]]), np.array([[1.0], [1.0]])))
    assert summary(some)["lane_share_max"] == pytest.approx(0.25)  # |0.5 - 0.75|


@pytest.mark.sumo
@pytest.mark.e2e
@pytest.mark.parametrize("bridge", ["beam", pytest.param("prototype", marks=pytest.mark.slow)])  # ~25 s: its modes
def test_night_time_site_run_prints_no_runtime_warning(tmp_path, bridge) -> None:
    """The README's repro (``cosim -q run scenarios/site.toml`` at 03:00: no vehicle reaches the bridge), on the
    site example over a 4-mode beam and over the prototype."""
    scenario = SITE
    if bridge == "beam":
        scenario = tmp_path / "night.toml"
        scenario.write_text(site_beam_text(10.0, "bootstrap", "07:00"))
    out = tmp_path / "night.h5"
    r = subprocess.run([sys.executable, "-W", "default", "-m", "cosim", "-q", "run", str(scenario),
                        "--set", "run.duration=10", "--set", "run.warmup=20", "--set", "traffic.site.start=03:00",
                        "-o", str(out), "--no-report", "--no-figures"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=300, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "RuntimeWarning" not in r.stderr and "All-NaN" not in r.stderr
    from cosim.io.reader import Results

    with Results(out) as res:  # the empty case it is about: nobody crossed the bridge entrance
        assert res.complete and sum(res.traffic_attrs["crossings_per_lane"]) == 0


# ---------------------------------------------------------------------------------------------
# 6. study tabulate
# ---------------------------------------------------------------------------------------------

def _ci_study(tabulate: str) -> str:
    text = CI_STUDY.read_text()
    text = text.replace('scenario = "../prototype.toml"', f'scenario = "{PROTO.as_posix()}"')
    return text.replace('output = "results/ci-study"', f'output = "results/ci-study"\ntabulate = {tabulate}')


def test_study_tabulates_the_implied_iri_of_the_results_file(tmp_path) -> None:
    from cosim.io import layout as L
    from cosim.road.iri import implied_iri_of_phi0
    from cosim.study.spec import loads_study, result_unit
    from cosim.study.worker import tabulate

    study = loads_study(_ci_study('["road.iri_implied", "dlc.heavy_truck", "peak_factor.car"]'), CI_STUDY)
    assert study.tabulate == ("road.iri_implied", "dlc.heavy_truck", "peak_factor.car")
    assert result_unit("road.iri_implied") == "m/km"
    w = ResultsWriter(tmp_path / "r.h5", "")
    w.set_attrs(L.ROAD, phi0=32e-6, iri_implied=implied_iri_of_phi0(32e-6))
    path = w.finish()
    assert tabulate(path, ["road.iri_implied"])["road.iri_implied"] == pytest.approx(
        0.4280 * math.log(30e-6 / 6.1972e-9))  # Eq. 6a inverted


def test_study_unknown_result_lists_the_wheel_load_forms() -> None:
    from cosim.study.spec import loads_study

    with pytest.raises(ConfigError) as info:
        loads_study(_ci_study('["dlc"]'), CI_STUDY)
    assert info.value.key == "study.tabulate" and "dlc.CLASS" in str(info.value)
    assert "peak_factor.CLASS" in str(info.value) and "road.iri_implied" in str(info.value)


@pytest.mark.parametrize(("name", "why"), [("node.99999.vertical", "no deck node 99999"),
                                           ("element.99999.top.tau_xy", "no deck element 99999"),
                                           ("dlc.bus", "no vehicle class 'bus'"),
                                           ("peak_factor.bus", "known: car, light_truck, heavy_truck")])
def test_study_refuses_results_its_runs_cannot_have(name, why) -> None:
    from cosim.study.spec import loads_study

    with pytest.raises(ConfigError) as info:
        loads_study(_ci_study(f'["extreme_emtl", "{name}"]'), CI_STUDY)
    e = info.value
    assert e.source == str(CI_STUDY) and e.key == "study.tabulate" and e.value == name and why in e.message


def test_study_dry_run_refuses_a_node_not_in_the_mesh(tmp_path, capsys) -> None:
    bad = tmp_path / "bad_study.toml"
    bad.write_text(_ci_study('["node.99999.vertical"]'))
    assert main(["-q", "study", str(bad), "--dry-run", "-d", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "bad_study.toml" in err and "node.99999.vertical" in err and "node ids 1 .. 1824" in err
    good = tmp_path / "good_study.toml"
    good.write_text(_ci_study('["node.1102.vertical", "element.1087.bottom.tau_xy", "dlc.heavy_truck"]'))
    assert main(["-q", "study", str(good), "--dry-run", "-d", str(tmp_path / "out")]) == 0
    assert "valid study, 4 runs" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()
