"""An infinite number where none makes sense is refused with the key and the value (``run.duration = inf``
ended ``cosim validate`` with an OverflowError traceback, ``bridge.EI = inf`` or ``road.approach_length = inf``
passed validation); ``bridge.correction_radius = inf`` (no cut-off) stays allowed.  The real command line on a
real scenario file."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.cli.main import main
from cosim.core.errors import ConfigError
from cosim.scenario.loading import load_scenario

SCENARIO = """
format_version = 1
[run]
duration = 1.0
warmup = 10.0
[bridge]
model = "beam"
spans = [25.0]
n_modes = 4
[traffic]
source = "sumo"
lanes = 2
[output]
figures = false
"""


@pytest.fixture()
def scenario(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    p = tmp_path / "s.toml"
    p.write_text(SCENARIO)
    return p


@pytest.mark.parametrize("key", ["run.duration", "run.warmup", "traffic.density", "bridge.EI",
                                 "bridge.mass_per_length", "road.approach_length", "run.checkpoint_every"])
def test_inf_is_refused_naming_the_key(scenario, key, capsys) -> None:
    assert main(["validate", str(scenario), "--set", f"{key}=inf"]) == 2
    err = capsys.readouterr().err
    assert f"{key} = inf: must be a finite number" in err and "Traceback" not in err


def test_inf_in_the_file_is_refused_too(tmp_path) -> None:
    p = tmp_path / "f.toml"
    p.write_text(SCENARIO.replace("duration = 1.0", "duration = inf"))
    with pytest.raises(ConfigError, match=r"run\.duration = inf: must be a finite number"):
        load_scenario(p)


def test_an_infinite_correction_radius_stays_allowed(scenario) -> None:
    sc = load_scenario(scenario, ["bridge.correction_radius=inf"])
    assert sc.bridge.correction_radius == float("inf")
