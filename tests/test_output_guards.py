"""What a run must not replace, and outputs it cannot write: refused before any work (exit code 2).

The files a user has (a finished results file, the partial file and checkpoint of an interrupted run that
``--resume`` could continue, an earlier run's report and figures) are replaced only with ``--overwrite``;
an output path that is a folder or cannot be created is an error naming it, not a traceback after the run.
"""

from __future__ import annotations

import hashlib

import pytest
from conftest import ROOT

from cosim.cli.main import main

PROTO = ROOT / "scenarios" / "prototype.toml"
SHORT = ["--set", "run.duration=0.2", "--set", "run.warmup=1.0"]


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _mine(path, text: str = "mine") -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return _digest(path)


def test_interrupted_run_is_not_replaced_by_a_fresh_one(tmp_path, capsys) -> None:
    out = tmp_path / "kb.h5"
    part = _mine(tmp_path / "kb.partial.h5", "40 s of an interrupted run")
    ck = _mine(tmp_path / "kb.checkpoint.npz", "its checkpoint")
    assert main(["-q", "run", str(PROTO), "-o", str(out), *SHORT]) == 2
    err = capsys.readouterr().err
    assert "kb.partial.h5" in err and "--resume" in err and "--overwrite" in err
    assert _digest(tmp_path / "kb.partial.h5") == part and _digest(tmp_path / "kb.checkpoint.npz") == ck
    assert not out.exists()
    # the traffic command writes the same kind of file: the same guard
    assert main(["-q", "traffic", str(PROTO), "-o", str(out), *SHORT]) == 2
    assert _digest(tmp_path / "kb.partial.h5") == part


def test_partial_file_without_checkpoint_is_refused_too(tmp_path, capsys) -> None:
    _mine(tmp_path / "k.partial.h5")
    assert main(["-q", "run", str(PROTO), "-o", str(tmp_path / "k.h5"), *SHORT]) == 2
    err = capsys.readouterr().err
    assert "k.partial.h5" in err and "--overwrite" in err and "checkpoint" not in err


@pytest.mark.parametrize("which", ["report", "figures"])
def test_earlier_report_and_figures_are_not_replaced(tmp_path, capsys, which: str) -> None:
    out = tmp_path / "foo.h5"
    target = (tmp_path / "foo_report.html") if which == "report" else (tmp_path / "foo_figures" / "deck.png")
    digest = _mine(target, "<html>my notes</html>" if which == "report" else "my figure")
    args = ["-q", "run", str(PROTO), "-o", str(out), *SHORT, "--set", "output.figures=true"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert target.name in err or target.parent.name in err
    assert _digest(target) == digest and not out.exists()
    # without the output that would replace it, the run goes ahead (and leaves the user's file alone)
    skip = "--no-report" if which == "report" else "--no-figures"
    assert main([*args, skip, "--no-figures" if which == "report" else "--no-report"]) == 0
    assert out.exists() and _digest(target) == digest


def test_output_that_is_a_folder_or_cannot_be_created(tmp_path, capsys) -> None:
    folder = tmp_path / "adir.h5"
    folder.mkdir()
    assert main(["-q", "run", str(PROTO), "-o", str(folder), "--overwrite", *SHORT]) == 2
    err = capsys.readouterr().err
    assert "adir.h5" in err and "is a folder" in err
    blocked = tmp_path / "file"
    blocked.write_text("a file where a folder should be")
    assert main(["-q", "run", str(PROTO), "-o", str(blocked / "sub" / "x.h5"), *SHORT]) == 2
    err = capsys.readouterr().err
    assert "x.h5" in err and "cannot be created" in err


SITE = ROOT / "scenarios" / "site.toml"


@pytest.mark.parametrize("scenario, sets, key", [
    (SITE, ["run.warmup=10"], "run.warmup"),  # site traffic: the slowest class cannot reach the bridge
    (PROTO, ["traffic.lanes=6"], "traffic.lanes"),  # 6 lanes of 3.66 m on an 18.76 m deck
    # a beam 10 m wide: the outer wheels of a fourth lane would load nothing (a truck's EMTL was half its weight)
    (PROTO, ["bridge.model=beam", "bridge.spans=[25.0]", "bridge.width=10.0", "traffic.lanes=4", "output.nodes=[2]",
             "output.elements=[2]"], "traffic.lanes"),
    # a listed truck whose offset puts its wheels beyond the prototype's deck edge
    (PROTO, ["traffic.source=listed", 'traffic.vehicles=[{model="heavy_truck",lane=2,offset=5.5,position=-10.0}]'],
     "traffic.vehicles[0].offset"),
    (PROTO, ["output.points=[[500.0, 3.0]]"], "output.points[0]"),  # beyond the 73.7 m deck
    (PROTO, ["bridge.correction_tile=0.1"], "bridge.correction_tile"),  # hundreds of GiB
    # a beam whose lowest mode (4.1 Hz) is above max_frequency: no mode would be kept
    (PROTO, ["bridge.model=beam", "bridge.spans=[25.0]", "bridge.max_frequency=0.5", "output.nodes=[2]",
             "output.elements=[2]", "traffic.lanes=2"], "bridge.max_frequency"),
])
def test_validate_refuses_what_run_refuses(tmp_path, capsys, scenario, sets: list[str], key: str) -> None:
    """``cosim validate`` gives the verdict of ``cosim run``, and ``run`` refuses before it writes anything."""
    args = [a for s in sets for a in ("--set", s)]
    assert main(["validate", str(scenario), *args]) == 2
    err_validate = capsys.readouterr().err
    assert key in err_validate and str(scenario) in err_validate
    out = tmp_path / "r.h5"
    assert main(["-q", "run", str(scenario), "-o", str(out), *args, "--no-figures", "--no-report"]) == 2
    err_run = capsys.readouterr().err
    assert key in err_run and "<scenario>" not in err_run
    assert not out.exists() and not (tmp_path / "r.partial.h5").exists()


@pytest.mark.parametrize("rows, expect", [
    ("distance,left,right\n0,0,0\n1,abc,0\n2,0,0\n3,0,0\n4,0,0\n", "left"),
    ("distance,left,right\n0,0,0\n2,0,0\n1,0,0\n3,0,0\n", "increase"),
    ("distance,left,right\n0,0,0\n1,0,0\n2,0,0\n", "4 samples"),
])
def test_validate_reads_a_measured_profile(tmp_path, capsys, rows: str, expect: str) -> None:
    prof = tmp_path / "profile.csv"
    prof.write_text(rows)
    toml = tmp_path / "measured.toml"  # the prototype on this profile (no random roughness)
    toml.write_text(PROTO.read_text().replace('roughness = "good"', f'profile = "{prof.as_posix()}"'))
    assert main(["validate", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "profile.csv" in err and expect in err


@pytest.mark.parametrize("content", [b"not an hdf5 file", None])
def test_modal_file_that_is_not_one_is_a_clear_error(tmp_path, capsys, content) -> None:
    bad = tmp_path / "modes.h5"
    if content is None:  # an HDF5 file, but not a modal file
        import h5py

        with h5py.File(bad, "w") as f:
            f["x"] = [1.0]
    else:
        bad.write_bytes(content)
    sets = ["--set", "bridge.model=modal-file", "--set", f'bridge.path="{bad.as_posix()}"',
            "--set", "bridge.static_correction=false"]
    for cmd in (["validate", str(PROTO)], ["-q", "run", str(PROTO), "-o", str(tmp_path / "m.h5")]):
        assert main([*cmd, *sets]) == 2
        err = capsys.readouterr().err
        assert "bridge.path" in err and "modes.h5" in err and "cannot be read as a cosim modal file" in err


def test_an_implausible_measured_profile_is_reported(tmp_path, caplog) -> None:
    """Elevations in millimetres read as metres (here +-5 m waves): the run says so (IRI in the thousands)."""
    import logging

    import numpy as np

    x = np.arange(0.0, 400.0, 0.25)
    z = 5.0 * np.sin(2 * np.pi * x / 3.0)
    prof = tmp_path / "mm_as_m.csv"
    prof.write_text("distance,left,right\n" + "".join(f"{a:.3f},{b:.6f},{b:.6f}\n" for a, b in zip(x, z)))
    toml = tmp_path / "measured.toml"
    toml.write_text(PROTO.read_text().replace('roughness = "good"', f'profile = "{prof.as_posix()}"'))
    with caplog.at_level(logging.WARNING):
        main(["-q", "run", str(toml), "-o", str(tmp_path / "m.h5"), *SHORT, "--no-figures", "--no-report"])
    assert any("mm_as_m.csv" in r.getMessage() and "in metres" in r.getMessage() for r in caplog.records)


def test_a_ring_whose_lanes_cannot_hold_the_vehicles_dealt_to_them_is_refused_before_any_work(tmp_path, capsys) -> None:
    """Half heavy trucks (16.5 m + 2.5 m gap), half cars (4.5 m + 2.5 m) at 73 veh/km/lane on the 223.7 m ring of 3
    lanes: 49 vehicles, 25 trucks and 24 cars, dealt to the lanes in the seed's shuffled order.  On average a lane
    of 17 needs 17 x 13 m = 221 m and fits, but with seed 1 one lane is dealt more trucks than that and needs more
    than the ring.  SUMO's placement said so only once the results file was created, naming no key; validate and
    run name the file, traffic.density and the seed, and run writes nothing."""
    sets = ["--set", "traffic.density=73.0", "--set", "traffic.composition={heavy_truck = 0.5, car = 0.5}"]
    out = tmp_path / "r.h5"
    for cmd in (["validate", str(PROTO), *sets], ["-q", "run", str(PROTO), *sets, "-o", str(out)],
                ["-q", "traffic", str(PROTO), *sets, "-o", str(out)]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert f"{PROTO}" in err and "traffic.density = 73.0" in err and "run.seed = 1" in err, err
    assert not any(tmp_path.iterdir())


def test_a_ca_ring_whose_lanes_cannot_hold_the_vehicles_dealt_to_them_is_refused_by_validate(capsys) -> None:
    """Half heavy trucks (3 cells of 7.5 m), half cars (1 cell) at 62 veh/km/lane on the CA ring of 30 cells a lane:
    13.9 vehicles a lane of 2 cells on average need 27.7 cells and fit, but the seed's random placement gives one
    lane 14 vehicles of 34 cells.  run refused it (naming traffic.density) after the modes; validate called it
    valid."""
    sets = ["--set", "traffic.source=ca", "--set", "traffic.step=1.0", "--set", "traffic.density=62.0",
            "--set", "traffic.composition={heavy_truck = 0.5, car = 0.5}"]
    assert main(["validate", str(PROTO), *sets]) == 2
    err = capsys.readouterr().err
    assert f"{PROTO}" in err and "traffic.density = 62.0" in err and "do not fit on the CA ring" in err, err


def test_scenario_checks_at_load(tmp_path, capsys, caplog) -> None:
    """A folder given as the scenario, a ring density that places no vehicle (and one that rounds far from
    what was asked), a listed vehicle placed beyond the end of the road: named at load, before any work."""
    import logging

    assert main(["validate", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert main(["validate", str(PROTO), "--set", "traffic.density=0.5"]) == 2
    err = capsys.readouterr().err
    assert "traffic.density = 0.5" in err and "round to none" in err
    with caplog.at_level(logging.WARNING):
        assert main(["validate", str(PROTO), "--set", "traffic.density=1.0"]) == 0
    assert any("places 1 vehicle" in r.getMessage() for r in caplog.records)
    listed = tmp_path / "listed.toml"
    listed.write_text(PROTO.read_text().replace('source = "sumo"', 'source = "listed"').replace(
        "boundary = \"periodic\"", "boundary = \"open\"")
        + '\n[[traffic.vehicles]]\nmodel = "heavy_truck"\nlane = 0\nspeed = 20.0\nposition = 500.0\n')
    assert main(["validate", str(listed)]) == 2
    err = capsys.readouterr().err
    assert "traffic.vehicles[0].position = 500.0" in err and "end of the road" in err


BEAM = ROOT / "scenarios" / "verification" / "moving_force_beam.toml"


def test_no_mode_below_max_frequency_is_bad_input(tmp_path, capsys) -> None:
    """A max_frequency below the bridge's first mode (the beam's is 4.1 Hz) is named, not a reshape traceback."""
    args = ["-q", "run", str(BEAM), "-o", str(tmp_path / "b.h5"), "--set", "bridge.max_frequency=1.0",
            "--set", "bridge.cache=false", "--no-figures", "--no-report"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "bridge.max_frequency = 1.0" in err and "no mode at or below 1 Hz" in err and str(BEAM) in err


def test_a_beam_needs_two_elements_a_span(capsys) -> None:
    assert main(["validate", str(BEAM), "--set", "bridge.elements_per_span=1"]) == 2
    assert "bridge.elements_per_span" in capsys.readouterr().err


def test_ca_reference_refuses_a_negative_seed(capsys) -> None:
    from ca_reference.__main__ import main as ca_main

    rc = ca_main(["fd", "--densities", "0.1", "--seed", "-1", "--steps", "10", "--warmup", "0"])
    assert rc == 2 and "--seed" in capsys.readouterr().err
    rc = ca_main(["fd", "--densities", "0.1", "--warmup", "-5", "--steps", "10"])
    assert rc == 2 and "--warmup = -5" in capsys.readouterr().err


def test_a_modal_file_bridge_says_its_outputs_are_modal_only(tmp_path) -> None:
    """The static correction cannot be had without a stiffness matrix: the finished file's warnings say so."""
    import h5py

    modes = tmp_path / "beam_modes.h5"
    assert main(["-q", "modes", str(BEAM), "-o", str(modes)]) == 0
    out = tmp_path / "mf.h5"
    assert main(["-q", "run", str(BEAM), "-o", str(out), "--set", "bridge.model=modal-file",
                 "--set", f'bridge.path="{modes.as_posix()}"', "--no-figures", "--no-report"]) == 0
    with h5py.File(out) as f:
        assert "modal only" in str(f.attrs["warnings"])


def test_time_of_day_before_midnight_and_unknown_history_ids() -> None:
    from cosim.io.reader import _lookup
    from cosim.scenario.site import _hms

    assert _hms(-20.0) == "-00:00:20.00" and _hms(27000.0) == "07:30:00.00"
    with pytest.raises(KeyError, match=r"unknown history node ids: \[1\] \(this file has 2: 1077, 1102\)"):
        _lookup({1077: 0, 1102: 1}, [1], "history node")


@pytest.mark.parametrize("name, edit, key", [
    ("wim.csv", ("weight=kN ", ""), "gross_weight"),  # kN read as N: 35 kg trucks
    ("speeds.csv", ("# units: speed=km/h\n", ""), "mean"),  # km/h read as m/s: cars at 272 km/h
])
def test_site_data_in_the_wrong_unit_is_refused(tmp_path, capsys, name: str, edit, key: str) -> None:
    import shutil

    site = tmp_path / "site"
    shutil.copytree(ROOT / "scenarios" / "site", site)
    f = site / name
    text = f.read_text()
    assert edit[0] in text
    f.write_text(text.replace(edit[0], edit[1]))
    toml = tmp_path / "site.toml"
    toml.write_text((ROOT / "scenarios" / "site.toml").read_text().replace('"site/', f'"{site.as_posix()}/'))
    assert main(["validate", str(toml)]) == 2
    err = capsys.readouterr().err
    assert name in err and key in err and ("kN" in err or "km/h" in err)
