"""A study of one complete run whose only axis is run.seed draws no figure (figures are against the road
class, the density or another axis); its report says so instead of "no figures (no complete run)".  A real
study on a real Dask LocalCluster, a real run and its HDF5 file."""

from __future__ import annotations

import pytest

from cosim.study.execute import run_study
from cosim.study.spec import load_study

from conftest import force_on_beam_text

pytestmark = pytest.mark.e2e


STUDY = """
format_version = 1
[study]
name = "one"
scenario = "base.toml"
tabulate = ["extreme_emtl"]
[axes]
run.seed = [1]
"""


def test_study_of_one_run_says_why_it_has_no_figures(tmp_path) -> None:
    (tmp_path / "base.toml").write_text(force_on_beam_text("one-force", 0.2))
    (tmp_path / "study.toml").write_text(STUDY)
    study = load_study(tmp_path / "study.toml", output=tmp_path / "out")
    outcome = run_study(study, workers=1, progress=False)
    assert [r["status"] for r in outcome.rows] == ["complete"]
    assert outcome.figures == []
    page = (tmp_path / "out" / "one_study.html").read_text(encoding="utf-8")
    assert "1 of 1 runs complete" in page
    assert "no complete run" not in page
    assert "no such axis" in page
