"""Shared fixtures: an isolated cache folder and small scenario builders."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cosim.scenario.model import Scenario
from cosim.scenario.loading import loads_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Keep generated SUMO files and modal caches out of the user's cache.

    The pytest-xdist workers of one session share the folder (``cosim-cache`` beside their own base temporary
    folders), so the prototype's modes and residuals are built once per session, not once per worker.  Every
    cache file is written under a temporary name and renamed when complete, so two workers that build the same
    file at once both end with a whole file (the same bits: the same machine and BLAS threads)."""
    if "COSIM_CACHE_DIR" not in os.environ:
        base = tmp_path_factory.getbasetemp()
        path = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "cosim-cache"
        path.mkdir(exist_ok=True)
        os.environ["COSIM_CACHE_DIR"] = str(path)
    return Path(os.environ["COSIM_CACHE_DIR"])


def scenario_text(**sections: dict) -> str:
    """TOML text with the given sections (dicts of key -> TOML value text)."""
    lines = []
    for name, keys in sections.items():
        lines.append(f"[{name}]")
        for k, v in keys.items():
            lines.append(f"{k} = {v}")
        lines.append("")
    return "\n".join(lines)


def make_scenario(source: str = "<test>", **sections: dict) -> Scenario:
    """A validated scenario from section dicts of TOML value text."""
    return loads_scenario(scenario_text(**sections), source)


def site_beam_text(duration: float, trucks: str, start: str, run_extra: str = "", output_extra: str = "") -> str:
    """A coupled run of the example site's traffic (scenarios/site/) over a 25 m beam with 4 modes: the
    scenario TOML (``run_extra`` / ``output_extra``: more lines of [run] / [output])."""
    site = (ROOT / "scenarios" / "site").as_posix()
    return (f"[run]\nduration = {duration}\nwarmup = 40.0\ndt = 0.002\n{run_extra}"
            "[bridge]\nmodel = \"beam\"\nspans = [25.0]\nn_modes = 4\n"
            "[road]\nroughness = \"good\"\napproach_length = 75.0\n"
            "[traffic]\nsource = \"site\"\nlanes = 3\nspeed_limit = 22.22\n"
            f"[traffic.site]\ncounts = \"{site}/counts.csv\"\nspeeds = \"{site}/speeds.csv\"\n"
            f"wim = \"{site}/wim.csv\"\ntrucks = \"{trucks}\"\nstart = \"{start}\"\n"
            f"[output]\nfigures = false\n{output_extra}")


def force_on_beam_text(name: str, duration: float, run_extra: str = "") -> str:
    """A listed 50 kN moving force at 25 m/s over a 25 m beam with 4 modes, smooth road, dt = 1 ms, output at
    100 Hz, no figures: the smallest coupled run (``run_extra``: more lines of [run])."""
    return (f'format_version = 1\n[run]\nname = "{name}"\nduration = {duration}\nwarmup = 0.0\ndt = 0.001\n{run_extra}'
            '[bridge]\nmodel = "beam"\nspans = [25.0]\nn_modes = 4\n'
            '[road]\nroughness = "none"\napproach_length = 10.0\n'
            '[traffic]\nsource = "listed"\nlanes = 1\nstep = 0.01\n'
            '[[traffic.vehicles]]\nmodel = "moving_force"\nweight = 50000.0\nspeed = 25.0\nlane = 0\n'
            '[output]\nrate = 100.0\nfigures = false\n')
