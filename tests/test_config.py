"""Scenario files: loading, defaults, overrides and every bad-input case (no SUMO needed)."""

from __future__ import annotations

import dataclasses

import pytest

from cosim.scenario.model import Scenario
from cosim.scenario.loading import load_scenario, loads_scenario
from cosim.core.errors import ConfigError
from cosim.core.schema import build, opt

from conftest import ROOT, scenario_text


def _err(text: str, overrides=()) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        loads_scenario(text, "bad.toml", overrides)
    return info.value


def test_prototype_scenario_loads_with_report_values() -> None:
    sc = load_scenario(ROOT / "scenarios" / "prototype.toml")
    assert sc.traffic.lanes == 3
    assert sc.traffic.density == 33.0
    assert sc.traffic.composition == {"heavy_truck": 0.2, "light_truck": 0.3, "car": 0.5}
    assert sc.traffic.speed_limit == 30.0
    assert sc.traffic.boundary == "periodic"
    assert sc.road.roughness == "good"
    assert sc.bridge.length == pytest.approx(73.7)
    assert sc.path_length == pytest.approx(223.7)


def test_empty_file_gives_defaults() -> None:
    sc = loads_scenario("", "empty.toml")
    assert sc == Scenario()


def test_effective_toml_round_trips() -> None:
    sc = load_scenario(ROOT / "scenarios" / "prototype.toml", ["traffic.density=22", "run.seed=3"])
    again = loads_scenario(sc.to_toml(), "again.toml")
    assert again == sc
    assert sc.traffic.density == 22.0 and sc.run.seed == 3


def test_overrides_nested_and_bare_strings() -> None:
    sc = loads_scenario("", "x.toml", ["traffic.sumo.lane_change=sublane", "road.roughness=poor",
                                        "traffic.composition={car=1.0}"])
    assert sc.traffic.sumo.lane_change == "sublane"
    assert sc.road.roughness == "poor"
    assert sc.traffic.composition == {"car": 1.0}


@pytest.mark.parametrize(
    "text, key, value",
    [
        (scenario_text(run={"durashun": "3.0"}), "run.durashun", "3.0"),
        (scenario_text(tarffic={"lanes": "3"}), "tarffic", None),
        (scenario_text(run={"duration": '"long"'}), "run.duration", "long"),
        (scenario_text(traffic={"lanes": "2.5"}), "traffic.lanes", "2.5"),
        (scenario_text(traffic={"lanes": "0"}), "traffic.lanes", "0"),
        (scenario_text(run={"dt": "-0.001"}), "run.dt", "-0.001"),
        (scenario_text(traffic={"source": '"vissim"'}), "traffic.source", "vissim"),
        (scenario_text(traffic={"composition": "{ car = 0.5, heavy_truck = 0.2 }"}), "traffic.composition", "0.7"),
        (scenario_text(traffic={"composition": "{ car = 0.5, bus = 0.5 }"}), "traffic.composition.bus", "0.5"),
        (scenario_text(traffic={"step": "0.105"}, run={"dt": "0.002"}), "traffic.step", "0.105"),
        (scenario_text(traffic={"density": "200.0"}), "traffic.density", "200.0"),
        (scenario_text(traffic={"boundary": '"open"'}), "traffic.flow", None),  # missing: named, no "= None"
        (scenario_text(road={"roughness": '"bumpy"'}), "road.roughness", "bumpy"),
        (scenario_text(road={"iri": "2.0", "age_years": "12"}), "road.iri", "2.0"),
        (scenario_text(bridge={"model": '"modal-file"'}), "bridge.path", None),
        (scenario_text(bridge={"model": '"modal-file"', "path": '"nowhere.h5"'}), "bridge.path", "nowhere.h5"),
        (scenario_text(output={"rate": "1000.0"}), "output.rate", "1000.0"),
        (scenario_text(traffic={"source": '"ca"'}), "traffic.step", "0.1"),
        (scenario_text(traffic={"source": '"listed"'}), "traffic.vehicles", "[]"),
        (scenario_text(fatigue={"strength": '"sloppy"'}), "fatigue.strength", "sloppy"),
        (scenario_text(run={"warmup": "10.05"}), "run.warmup", "10.05"),
        ("format_version = 2\n", "format_version", "2"),
    ],
)
def test_bad_input_names_file_key_and_value(text: str, key: str, value: str | None) -> None:
    err = _err(text)
    msg = str(err)
    assert msg.startswith("bad.toml")
    assert err.key == key, msg
    assert key in msg
    if value is not None:
        assert value in msg, msg


def test_listed_vehicle_errors() -> None:
    text = "[traffic]\nsource = \"listed\"\n[[traffic.vehicles]]\nmodel = \"unicycle\"\n"
    err = _err(text)
    assert err.key == "traffic.vehicles[0].model" and "unicycle" in str(err)
    text = "[traffic]\nsource = \"listed\"\n[[traffic.vehicles]]\nmodel = \"moving_force\"\n"
    err = _err(text)
    assert err.key == "traffic.vehicles[0].weight"
    text = "[traffic]\nsource = \"listed\"\n[[traffic.vehicles]]\nmodel = \"car\"\nlane = 5\n"
    err = _err(text)
    assert err.key == "traffic.vehicles[0].lane" and "5" in str(err)


def test_override_errors_name_the_override() -> None:
    err = _err("", ["traffic.density=abc"])
    assert "--set" in err.source and err.key == "traffic.density" and "abc" in str(err)
    err = _err("", ["nonsense"])
    assert "nonsense" in str(err)
    # one element of an array of tables ([[traffic.vehicles]]) cannot be reached by a dotted key
    listed = '[traffic]\nsource = "listed"\n[[traffic.vehicles]]\nmodel = "car"\nspeed = 20.0\n'
    err = _err(listed, ["traffic.vehicles.0.enter=5"])
    assert err.key == "traffic.vehicles" and "is an array" in str(err) and "traffic.vehicles.0.enter=5" in str(err)
    assert "--set 'traffic.vehicles=[" in str(err)


def test_invalid_toml_and_missing_file(tmp_path) -> None:
    err = _err("[run\nname=1")
    assert "not valid TOML" in str(err)
    with pytest.raises(ConfigError) as info:
        load_scenario(tmp_path / "missing.toml")
    assert "missing.toml" in str(info.value)


def test_density_check_uses_vehicle_lengths() -> None:
    # all heavy trucks (16.5 m + 2.5 m gap) on the 223.7 m ring of 3 lanes: whole vehicles dealt to the lanes in
    # turn, so the fullest lane holds ceil(round(223.7e-3 * 3 * k) / 3): 49 veh/km/lane are 33 vehicles, 11 a lane
    # (209 m); 50 are 34, 12 in lane 0 (228 m), which do not fit although 50 x 19 m = 950 m < 1 km
    ok = scenario_text(traffic={"composition": "{ heavy_truck = 1.0 }", "density": "49.0"})
    loads_scenario(ok, "ok.toml")
    for k in ("50.0", "60.0"):
        err = _err(scenario_text(traffic={"composition": "{ heavy_truck = 1.0 }", "density": k}))
        assert err.key == "traffic.density" and k in str(err)
    assert "12 vehicles in the fullest lane" in str(_err(scenario_text(traffic={"composition": "{ heavy_truck = 1.0 }",
                                                                                 "density": "50.0"})))


@dataclasses.dataclass(frozen=True)
class _Inner:
    rate: float = opt(1.0, "a rate", min=0.0)


@dataclasses.dataclass(frozen=True)
class _Outer:
    inner: _Inner | str | None = opt(None, "a table or a file name")


def test_a_table_in_a_union_gives_its_own_error() -> None:
    """``Inner | str | None`` given a table with a bad key: the error names that key, not 'expected table or str'."""
    assert build(_Outer, {"inner": "file.toml"}, "x.toml").inner == "file.toml"
    assert build(_Outer, {"inner": {"rate": 2.0}}, "x.toml").inner == _Inner(2.0)
    with pytest.raises(ConfigError) as err:
        build(_Outer, {"inner": {"rate": -1.0}}, "x.toml")
    assert err.value.key == "inner.rate" and "-1.0" in str(err.value)
    with pytest.raises(ConfigError, match="expected"):
        build(_Outer, {"inner": 3}, "x.toml")


def test_checkpoint_interval_below_the_traffic_step_is_refused() -> None:
    with pytest.raises(ConfigError) as err:
        loads_scenario("[run]\ncheckpoint_every = 0.05\n[traffic]\nstep = 0.1\n", source="s.toml")
    assert "s.toml" in str(err.value) and "run.checkpoint_every" in str(err.value) and "0.05" in str(err.value)
    for ok in ("0.0", "0.1", "60.0"):
        assert loads_scenario(f"[run]\ncheckpoint_every = {ok}\n").run.checkpoint_every == float(ok)


def test_fatigue_keys_without_deck_outputs_are_reported(caplog) -> None:
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        loads_scenario("[output]\ndeck = false\n[fatigue]\ncounting = \"passage\"\n", source="s.toml")
    assert any("output.deck = false" in r.message and "counting" in r.message for r in caplog.records)
    caplog.clear()
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        loads_scenario("[output]\ndeck = false\n", source="s.toml")
        loads_scenario("[fatigue]\ncounting = \"passage\"\n", source="s.toml")
    assert not caplog.records


@pytest.mark.parametrize("phi0, iri", [(1e-2, 86), (1.28e-3, 31)])
def test_a_roughness_beyond_any_road_is_reported(caplog, phi0: float, iri: int) -> None:
    """A numeric road.roughness whose IRI exceeds 20 m/km (1e-2 for 1e-5, say) is named with its IRI. The IRI of
    phi0 on the default band grows as sqrt(phi0): 15.46 m/km for the report's poor class (3.2e-4), so 4 and
    31.25 times that phi0 give 31 and 86 m/km."""
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        loads_scenario(f"[road]\nroughness = {phi0}\n", source="s.toml")
    msgs = [r.message for r in caplog.records]
    assert len(msgs) == 1 and "s.toml" in msgs[0] and "road.roughness" in msgs[0] and f"IRI of {iri} m/km" in msgs[0]
    caplog.clear()
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        for ok in ('"poor"', "3.2e-4", "0.0", "1.6e-3"):  # 1.6e-3: 10.7 m/km on a band of long waves only
            loads_scenario(f"[road]\nroughness = {ok}\n" + ("n_max = 0.1\n" if ok == "1.6e-3" else ""))
    assert not caplog.records


def test_keys_that_listed_traffic_ignores_are_reported(caplog) -> None:
    listed = '[traffic]\nsource = "listed"\n{}[[traffic.vehicles]]\nmodel = "heavy_truck"\n'
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        loads_scenario(listed.format('boundary = "periodic"\ndensity = 40.0\n'), source="s.toml")
    msgs = [r.message for r in caplog.records]
    assert len(msgs) == 1 and "s.toml" in msgs[0] and "traffic.boundary, traffic.density have no effect" in msgs[0]
    caplog.clear()
    with caplog.at_level("WARNING", logger="cosim.scenario.loading"):
        loads_scenario(listed.format(""), source="s.toml")
        loads_scenario('[traffic]\nsource = "sumo"\ndensity = 40.0\n', source="s.toml")
    assert not caplog.records


def test_a_duration_that_is_not_a_multiple_of_dt_is_refused() -> None:
    """1.003 s at dt = 2 ms was run as 501 steps (1.002 s) while the summary said 1.003 s."""
    with pytest.raises(ConfigError) as err:
        loads_scenario("[run]\nduration = 1.003\ndt = 0.002\n", source="s.toml")
    assert "run.duration" in str(err.value) and "1.003" in str(err.value) and "501.5 steps" in str(err.value)
    assert loads_scenario("[run]\nduration = 1.004\ndt = 0.002\n").run.duration == 1.004


def test_a_plate_mesh_without_an_interior_node_is_refused() -> None:
    """element_size = 20 m on the 10 x 12 m plate gives ceil(10 / 20) x ceil(12 / 20) = 1 x 1 elements: every node
    lies on a supported edge, no free DOF is left (the modal solve raised a numpy traceback); 6 m gives 2 x 2, one
    interior node, and loads."""
    text = scenario_text(bridge={"model": '"plate"'}, **{"bridge.plate": {"element_size": "20.0"}})
    err = _err(text)
    assert err.key == "bridge.plate.element_size" and err.value == 20.0 and "1 x 1 elements" in str(err)
    err = _err(scenario_text(bridge={"model": '"plate"'}, **{"bridge.plate": {"element_size": "10.5"}}))
    assert "1 x 2 elements" in str(err)  # along x a single element: every node on a supported end
    loads_scenario(scenario_text(bridge={"model": '"plate"'}, **{"bridge.plate": {"element_size": "6.0"}}), "ok.toml")


@pytest.mark.parametrize("road, key, value", [("iri = 15.0", "road.iri", 15.0), ("iri = 6.0", "road.iri", 6.0),
                                               ("age_years = 10.0\niri0 = 5.0", "road.age_years", 10.0)])
def test_an_iri_that_eq_6a_turns_into_a_road_rougher_than_any_is_refused(road: str, key: str, value: float) -> None:
    """Eq. 6a, phi0 = 6.1972e-9 exp(IRI / 0.428) + 2e-6, is an exponential fit: road.iri = 15 m/km gave phi0 =
    6.1972e-9 e^35.05 = 1.03e7 m^3/cycle, a generated profile of IRI 2.8e6 m/km, and the run went on; 6 m/km gives
    7.6e-3 (IRI 77 m/km, as sqrt(7.6e-3 / 3.2e-4) x 15.46).  Ten years from an initial IRI of 5 m/km (Eq. 6b:
    1.04 e^0.23 x 5 = 6.5 m/km) the same.  The message names Eq. 6a and the phi0 whose profile has the IRI asked
    for: 3.2e-4 (IRI / 15.46)^2 (the poor class's profile has 15.46 m/km), 3.0e-4 for 15 m/km."""
    err = _err(f"[road]\n{road}\n")
    assert err.key == key and err.value == value and "Eq. 6a" in str(err), str(err)
    if key == "road.iri":
        import re

        suggested = float(re.search(r"road\.roughness = ([0-9.e+-]+)", str(err)).group(1))
        assert suggested == pytest.approx(3.2e-4 * (value / 15.46) ** 2, rel=0.05)
    for ok in ("iri = 4.0", "iri = 2.0", "age_years = 12.0"):  # 4 m/km: phi0 7.3e-5, a profile of 7.6 m/km
        loads_scenario(f"[road]\n{ok}\n", "ok.toml")
