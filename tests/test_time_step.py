"""A ``run.dt`` too coarse for the road's roughness is warned about, and the warning's premise holds.

The count of structural steps over the shortest roughness wavelength is ``1 / (v n_max dt)``: on the main job
(30 m/s, ISO band to 2.83 cycle/m) 5.889 at the default 2 ms and 2.944 at 4 ms.  The slow test runs the main job
on the poor road at three steps and checks the measured loss that the warning quotes: the largest hourly damage
of 4 ms is more than 15 % below that of 0.5 ms, while 1 ms stays within 3 % of it.
"""

from __future__ import annotations

import h5py
import pytest

from cosim.cli.main import main
from cosim.scenario.loading import load_scenario
from cosim.scenario.time_step import steps_per_wavelength, suggested_step, time_step_warning
from conftest import ROOT

PROTO = ROOT / "scenarios" / "prototype.toml"


def _sc(*sets: str):
    return load_scenario(PROTO, list(sets))


def test_steps_per_wavelength_and_the_threshold() -> None:
    assert steps_per_wavelength(_sc()) == pytest.approx(1.0 / (30.0 * 2.83 * 0.002), rel=1e-12)  # 5.889
    assert time_step_warning(_sc()) is None  # the default step is not warned about
    text = time_step_warning(_sc("run.dt=0.004"))
    assert text is not None and "run.dt = 0.004 s" in text and "2.9 steps" in text and "0.353 m at 30 m/s" in text
    assert "run.dt = 0.001 s gives 12 steps" in text
    # a faster limit or a wider band need a finer step: 5 steps at 2 ms is 35.3 m/s on the ISO band
    assert time_step_warning(_sc("traffic.speed_limit=35.0")) is None
    assert time_step_warning(_sc("traffic.speed_limit=36.0")) is not None
    assert time_step_warning(_sc("road.n_max=3.5")) is not None
    # no random roughness, nothing to resolve
    assert steps_per_wavelength(_sc("run.dt=0.01", "output.rate=100.0", 'road.roughness="none"')) is None


def test_listed_traffic_counts_its_fastest_vehicle() -> None:
    sets = ('traffic.source="listed"', 'traffic.boundary="open"', "run.dt=0.004",
            'traffic.vehicles=[{model="car", speed=5.0}, {model="car", speed=%s}]')
    assert steps_per_wavelength(_sc(*sets[:3], sets[3] % "10.0")) == pytest.approx(1.0 / (10.0 * 2.83 * 0.004))
    assert time_step_warning(_sc(*sets[:3], sets[3] % "10.0")) is None  # 8.8 steps
    assert time_step_warning(_sc(*sets[:3], sets[3] % "25.0")) is not None  # 3.5 steps


def test_the_suggested_step_divides_the_traffic_step() -> None:
    sc = _sc("run.dt=0.01", "output.rate=100.0")
    assert suggested_step(sc) == 0.001  # 10 steps need 1.18 ms
    assert suggested_step(_sc("traffic.speed_limit=50.0")) == 0.0005  # 0.71 ms
    odd = _sc("traffic.step=0.07", "run.dt=0.007", "output.rate=100.0", "run.duration=7.0", "run.warmup=7.0")
    dt = suggested_step(odd)
    assert dt <= 1.0 / (30.0 * 2.83 * 10.0) and abs(0.07 / dt - round(0.07 / dt)) < 1e-9


def test_validate_and_the_results_file_carry_the_warning(tmp_path, caplog) -> None:
    out = tmp_path / "r.h5"
    sets = ["--set", "run.dt=0.004", "--set", "run.duration=0.2", "--set", "run.warmup=1.0",
            "--set", "output.deck=false"]
    with caplog.at_level("WARNING"):
        assert main(["validate", str(PROTO), *sets]) == 0
    assert any("run.dt = 0.004 s" in r.getMessage() and str(PROTO) in r.getMessage() for r in caplog.records)
    assert main(["-q", "run", str(PROTO), *sets, "-o", str(out), "--no-report", "--no-figures"]) == 0
    with h5py.File(out, "r") as f:
        assert "run.dt = 0.004 s takes 2.9 steps" in str(f.attrs["warnings"])


@pytest.mark.slow
@pytest.mark.verification
@pytest.mark.sumo
def test_a_coarse_step_loses_fatigue_damage_on_the_poor_road(tmp_path) -> None:
    """10 s of the main job on the poor road (measured: 1 ms -1.4 %, 4 ms -26 % against 0.5 ms)."""
    damage = {}
    for dt in ("0.0005", "0.001", "0.004"):
        out = tmp_path / f"{dt}.h5"
        assert main(["-q", "run", str(PROTO), "-o", str(out), "--no-report", "--no-figures",
                     "--set", f"run.dt={dt}", "--set", 'road.roughness="poor"', "--set", "run.duration=10.0",
                     "--set", "run.warmup=30.0"]) == 0
        with h5py.File(out, "r") as f:
            damage[dt] = float(f.attrs["max_damage_per_hour"])
    assert damage["0.0005"] > 0.0
    assert abs(damage["0.001"] / damage["0.0005"] - 1.0) < 0.03, damage
    assert damage["0.004"] / damage["0.0005"] < 0.85, damage
