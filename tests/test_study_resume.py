"""A study rerun after a crash continues a killed run from its checkpoint (README: "a worker killed mid-run is
replaced and its run retried, from the run's last checkpoint if it wrote one"); ``--overwrite`` starts it again.

The killed attempt is made in this process (stopped right after its first checkpoint), then ``run_study`` runs
on a real Dask LocalCluster.  A resumed run copies the rows before the checkpoint from the killed attempt's
partial file, so a marker written into that file shows whether the study resumed (it stays) or started over
(it is gone).  Real CA traffic, real HDF5.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import pytest

from cosim.io.writer import partial_path
from cosim.pipeline import checkpoint as ckp
from cosim.pipeline.run import run_simulation
from cosim.scenario.loading import loads_scenario
from cosim.study.execute import run_study
from cosim.study.spec import load_study

pytestmark = pytest.mark.e2e

BASE = """
format_version = 1
[run]
name = "ca-study-resume"
duration = 20.0
warmup = 10.0
dt = 0.002
seed = 3
checkpoint_every = 5.0
[bridge]
model = "beam"
spans = [22.1, 29.5, 22.1]
n_modes = 8
[road]
roughness = "good"
[traffic]
source = "ca"
lanes = 2
density = 30.0
step = 1.0
[output]
rate = 100.0
figures = false
flush_interval = 0.2
"""

STUDY = """
format_version = 1
[study]
name = "resume"
scenario = "base.toml"
tabulate = ["extreme_emtl"]
[axes]
road.roughness = ["good"]
"""

MARK = 12345.0


class _Stop(Exception):
    pass


def _killed_attempt(study, monkeypatch) -> Path:
    """Run the study's only run in this process and stop it right after its first checkpoint, as a killed
    worker leaves it; mark the first row of its partial file.  Returns the run's results path."""
    run = study.runs[0]
    out = study.run_path(run).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    sc = loads_scenario(run.text, str(Path(study.base_source).resolve()))

    def stop(path: Path, step: int) -> None:
        raise _Stop(step)

    monkeypatch.setattr(ckp, "after_write", stop)
    with pytest.raises(_Stop):
        run_simulation(sc, out, progress=False, figures=False, report=False)
    monkeypatch.setattr(ckp, "after_write", None)
    assert ckp.checkpoint_path(out).exists() and partial_path(out).exists()
    with h5py.File(partial_path(out), "r+") as f:
        f["modal/q"][0, 0] = MARK
    return out


def _study(tmp_path: Path):
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "study.toml").write_text(STUDY)
    return load_study(tmp_path / "study.toml", output=tmp_path / "out")


def test_a_rerun_study_resumes_a_killed_run_from_its_checkpoint(tmp_path, monkeypatch) -> None:
    study = _study(tmp_path)
    out = _killed_attempt(study, monkeypatch)
    outcome = run_study(study, workers=1, progress=False, figures=False)
    assert [r["status"] for r in outcome.rows] == ["complete"], [r.get("error") for r in outcome.rows]
    with h5py.File(out, "r") as f:
        assert bool(f.attrs["complete"])
        assert f["modal/q"][0, 0] == MARK  # the rows before the checkpoint are the killed attempt's: resumed
    assert not ckp.checkpoint_path(out).exists() and not partial_path(out).exists()


def test_overwrite_runs_a_killed_run_from_the_start(tmp_path, monkeypatch) -> None:
    study = _study(tmp_path)
    out = _killed_attempt(study, monkeypatch)
    outcome = run_study(study, workers=1, progress=False, figures=False, overwrite=True)
    assert [r["status"] for r in outcome.rows] == ["complete"], [r.get("error") for r in outcome.rows]
    with h5py.File(out, "r") as f:
        assert f["modal/q"][0, 0] != MARK
    assert not ckp.checkpoint_path(out).exists()
