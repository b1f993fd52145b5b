"""The fatigue summary of a run that did not finish: its damage and life are written at the end (NaN in the
partial file), so the summary has no value and names no node (it named node 1, "at (0.00, -5.00)", as where
the largest damage occurs), and neither it nor ``cosim report`` prints a numpy "All-NaN slice" warning.
A real run stopped after its first checkpoint, its real partial HDF5 file.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest

from cosim.io.reader import Results
from cosim.io.summary import fatigue_summary
from cosim.io.writer import partial_path
from cosim.pipeline import checkpoint as ckp
from cosim.pipeline.run import run_simulation
from cosim.scenario.loading import load_scenario
from cosim.viz.report import run_report

from conftest import force_on_beam_text

pytestmark = pytest.mark.e2e


class _Stop(Exception):
    pass


@pytest.fixture()
def partial(tmp_path, monkeypatch) -> Path:
    out = tmp_path / "force.h5"
    toml = tmp_path / "force.toml"
    run_extra = f'checkpoint_every = 0.2\noutput = "{out.as_posix()}"\n'
    toml.write_text(force_on_beam_text("partial-fatigue", 1.0, run_extra))

    def stop(path: Path, step: int) -> None:
        raise _Stop(step)

    monkeypatch.setattr(ckp, "after_write", stop)
    with pytest.raises(_Stop):
        run_simulation(load_scenario(toml), progress=False, figures=False, report=False)
    monkeypatch.setattr(ckp, "after_write", None)
    assert partial_path(out).exists() and not out.exists()
    return partial_path(out)


def test_fatigue_summary_of_a_partial_file_names_no_node(partial) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Results(partial) as r:
            assert not r.complete
            fs = fatigue_summary(r)
    assert fs is not None
    assert math.isnan(fs["max_damage_per_hour"])
    assert "max_damage_node" not in fs and "max_damage_x" not in fs and "min_life_node" not in fs
    assert math.isnan(fs["min_life_years"])
    assert all(math.isnan(fs[k]) for k in fs if k.startswith("max_damage_per_hour_"))


def test_report_of_a_partial_file_has_no_node_of_the_largest_damage(partial, tmp_path, capfd) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert run_report(partial, tmp_path / "rep") == 0
    captured = capfd.readouterr()
    assert "RuntimeWarning" not in captured.err and "All-NaN" not in captured.err
    page = next((tmp_path / "rep").glob("*_report.html")).read_text(encoding="utf-8")
    assert "NOT COMPLETE" in page
    assert ">at node</td>" not in page and "shortest life at node" not in page
