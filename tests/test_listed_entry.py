"""A listed vehicle that appears on the deck after the start is reported: its weight is a step load.

The bridge and the vehicles present at t = 0 start at static equilibrium; a vehicle listed with ``enter > 0`` and
an axle already on the deck puts its whole weight on the bridge within one step, and an undamped bridge then swings
to twice its static deflection (the step response of every mode, 1 - cos(omega t)).  The axle positions are
computed here by hand from the front axle's position and the axle spacings (HS20-44: 4.267 m and 3.913 m).
"""

from __future__ import annotations

import h5py
import pytest

from cosim.cli.main import main
from cosim.road.path import RoadPath
from cosim.scenario.model import ListedVehicle
from cosim.traffic.listed import first_entry_on_deck

PATH = RoadPath(approach=30.0, bridge=25.0, exit=30.0, lanes=1, lane_width=3.66, periodic=False)


def _v(**kw) -> ListedVehicle:
    return ListedVehicle(**{"model": "heavy_truck", "speed": 20.0, **kw})


def test_which_entries_load_the_deck_at_once() -> None:
    # front axle at 16 m, rear axles at 16 - 4.267 = 11.733 m and 16 - 8.18 = 7.82 m: all on the 25 m deck
    i, t, xs = first_entry_on_deck((_v(position=-20.0), _v(position=16.0, enter=0.5)), PATH, 10.0)
    assert (i, t) == (1, 0.5)
    assert xs == pytest.approx([16.0, 11.733, 7.82], abs=1e-9)
    # the rear axle alone on the deck: front axle at 33 m, past the bridge end, rear at 33 - 8.18 = 24.82 m
    i, t, xs = first_entry_on_deck((_v(position=33.0, enter=1.0),), PATH, 10.0)
    assert xs == pytest.approx([24.82], abs=1e-9)
    assert first_entry_on_deck((_v(position=16.0, enter=0.0),), PATH, 10.0) is None  # the static start holds it
    assert first_entry_on_deck((_v(position=0.0, enter=0.5),), PATH, 10.0) is None  # front axle on the support
    assert first_entry_on_deck((_v(position=33.2, enter=0.5),), PATH, 10.0) is None  # all axles past the bridge
    assert first_entry_on_deck((_v(position=16.0, enter=12.0),), PATH, 10.0) is None  # after the run
    force = ListedVehicle(model="moving_force", weight=1e5, speed=0.0, position=12.5, enter=0.5)
    assert first_entry_on_deck((force,), PATH, 10.0)[2] == pytest.approx([12.5])


def test_a_force_appearing_at_midspan_is_reported_and_doubles_the_deflection(tmp_path, caplog) -> None:
    """100 kN parked at the middle of the undamped 25 m beam (EI 4.865e10 N m^2) from t = 0.5 s: the midspan
    deflection swings to 2 P L^3 / 48 EI = 1.3382 mm (the modes to twice their static share; the static
    correction's share, quasi-static, once: the 4 modes carry all but 0.3 % of it)."""
    sc = tmp_path / "s.toml"
    sc.write_text('[run]\nduration = 0.7\nwarmup = 0.0\ndt = 0.001\n[bridge]\nmodel = "beam"\nspans = [25.0]\n'
                  'n_modes = 4\ndamping_ratio = 0.0\n[road]\nroughness = "none"\napproach_length = 30.0\n'
                  '[traffic]\nsource = "listed"\nlanes = 1\nstep = 0.01\n'
                  '[[traffic.vehicles]]\nmodel = "moving_force"\nweight = 100000.0\nspeed = 0.0\nposition = 12.5\n'
                  'enter = 0.5\n[output]\nfigures = false\nrate = 1000.0\nnodes = [11]\n')
    out = tmp_path / "r.h5"
    for cmd in (["validate", str(sc)], ["-q", "run", str(sc), "-o", str(out), "--no-report"]):
        caplog.clear()
        with caplog.at_level("WARNING"):
            assert main(cmd) == 0
        msgs = [r.getMessage() for r in caplog.records if "appears on the deck" in r.getMessage()]
        assert msgs and str(sc) in msgs[0] and "traffic.vehicles[0]" in msgs[0] and "t = 0.50 s" in msgs[0]
    with h5py.File(out, "r") as f:
        assert "appears on the deck" in str(f.attrs["warnings"])
        w = f["nodes/displacement"][:, 0, 0]
    static = 1e5 * 25.0**3 / (48 * 4.865e10)
    assert -w.min() == pytest.approx(2 * static, rel=0.01)
