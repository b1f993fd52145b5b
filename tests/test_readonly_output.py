"""An output folder that exists but cannot be written is refused with a clear error, not a traceback.

``cosim run`` / ``cosim traffic`` refuse it before any work (the key, the path and why, exit code 2, nothing
written); ``cosim report -d``, ``cosim modes -d`` and ``cosim study -d`` name the path they could not write
(exit code 2).  The folder is a read-only tmpfs when the tests run as root (permissions do not stop root),
else a folder without write permission: a real file system either way.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from cosim.cli.main import main
from cosim.core.errors import ConfigError
from cosim.pipeline.run import run_simulation
from cosim.scenario.loading import load_scenario

from conftest import force_on_beam_text

pytestmark = pytest.mark.e2e


@pytest.fixture()
def readonly(tmp_path) -> Path:
    """A folder that exists and cannot be written."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        ro.chmod(0o555)
        yield ro
        ro.chmod(0o755)
        return
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "none", str(ro)], capture_output=True,
                          check=False)
    if done.returncode != 0:
        pytest.skip(f"root without a read-only folder to test with: {done.stderr.decode().strip()}")
    try:
        yield ro
    finally:
        subprocess.run(["umount", str(ro)], check=False)


@pytest.fixture()
def scenario_file(tmp_path, readonly, monkeypatch) -> Path:
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    p = tmp_path / "force.toml"
    p.write_text(force_on_beam_text("ro-force", 0.2, f'output = "{(readonly / "force.h5").as_posix()}"\n'))
    return p


def test_run_into_a_folder_that_cannot_be_written_is_refused_before_any_work(scenario_file, readonly, capsys) -> None:
    with pytest.raises(ConfigError, match=r"run\.output.*cannot be written"):
        run_simulation(load_scenario(scenario_file), progress=False, figures=False, report=False)
    assert not (scenario_file.parent / "cache").exists()  # refused before the modes were solved
    assert main(["run", str(scenario_file)]) == 2
    err = capsys.readouterr().err
    assert "run.output" in err and str(readonly) in err and "cannot be written" in err and "Traceback" not in err
    assert main(["traffic", str(scenario_file)]) == 2
    assert "cannot be written" in capsys.readouterr().err
    assert list(readonly.iterdir()) == []


def test_report_modes_and_study_name_the_path_they_cannot_write(scenario_file, readonly, tmp_path, capsys) -> None:
    res = tmp_path / "force.h5"
    assert main(["run", str(scenario_file), "-o", str(res)]) == 0
    capsys.readouterr()
    assert main(["report", str(res), "-d", str(readonly)]) == 2
    err = capsys.readouterr().err
    assert "cannot write the report" in err and str(readonly / "force_report.html") in err
    assert "cannot read" not in err
    assert main(["modes", str(scenario_file), "-d", str(readonly)]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and str(readonly) in err and "Traceback" not in err
    study = tmp_path / "s.toml"
    study.write_text(f'format_version = 1\n[study]\nscenario = "{scenario_file.as_posix()}"\n'
                     '[axes]\nrun.seed = [1]\n')
    assert main(["study", str(study), "-d", str(readonly / "st"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and str(readonly / "st") in err
