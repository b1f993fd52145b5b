"""``cosim run`` end to end: the prototype with SUMO and with the CA, the results file, partial files."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from cosim.cli.main import main
from cosim.scenario.loading import load_scenario
from cosim.core.errors import DivergenceError

from conftest import ROOT

pytestmark = pytest.mark.e2e

PROTO = ROOT / "scenarios" / "prototype.toml"
DURATION = float(os.environ.get("COSIM_TEST_DURATION", "20.0"))

REQUIRED = {
    "time": "s", "modal/q": None, "nodes/ids": "-", "nodes/displacement": "m, m, rad", "points/xy": "m",
    "points/displacement": "m, m, rad", "elements/ids": "-", "elements/stress": "Pa",
    "vehicles/ids": "-", "vehicles/contact_force": "N", "bridge/frequencies": "Hz", "bridge/participation": None,
    "bridge/deck/node_ids": "-", "bridge/deck/node_xyz": "m", "bridge/deck/element_ids": "-",
    "bridge/deck/element_nodes": "-", "envelopes/displacement_min": "m, m, rad", "envelopes/displacement_max": "m, m, rad",
    "envelopes/stress_min": "Pa", "envelopes/stress_max": "Pa", "traffic/vehicles": None, "traffic/trajectories": None,
}


def _check_file(path, n_modes: int = 30) -> None:
    with h5py.File(path) as f:
        assert f.attrs["complete"] and f.attrs["format_version"] == 1
        for name, unit in REQUIRED.items():
            assert name in f, name
            assert "units" in f[name].attrs, name
            if unit is not None:
                assert f[name].attrs["units"] == unit, name
        for name in ("traffic/vehicles", "traffic/trajectories"):
            json.loads(f[name].attrs["units"])
        nt = len(f["time"])
        assert nt == int(round(DURATION * 200)) + 1
        np.testing.assert_allclose(np.diff(f["time"][...]), 1 / 200.0, rtol=1e-9)
        assert f["modal/q"].shape == (nt, n_modes)
        assert f["nodes/displacement"].shape == (nt, 3, 3)
        assert list(f["nodes/ids"][...]) == [1077, 1102, 1127]
        assert list(f["elements/ids"][...]) == [1062, 1087, 1112]
        d = f["nodes/displacement"][...]
        assert np.isfinite(d).all()
        # traffic loads the deck downward: the middle of the main span deflects down by about a millimetre
        assert -5e-3 < d[:, 1, 0].min() < -2e-4
        env = f["envelopes/displacement_min"][...]
        ids = list(f["bridge/deck/node_ids"][...])
        # the envelope is taken at every structural step: never above the sampled history
        assert env[ids.index(1102), 0] <= d[:, 1, 0].min() + 1e-12
        cf = f["vehicles/contact_force"][...]
        assert np.isfinite(cf).any() and np.nanmin(cf) > -1.0  # tyres push (a wheel may unload, not pull much)


@pytest.mark.slow
@pytest.mark.sumo
@pytest.mark.parametrize("source", ["sumo", "ca"])
def test_prototype_runs_with_sumo_and_ca(tmp_path, source: str) -> None:
    over = [f"run.duration={DURATION}", "run.warmup=30.0", f"traffic.source={source}"]
    if source == "ca":
        over.append("traffic.step=1.0")
    out = tmp_path / f"{source}.h5"
    rc = main(["-q", "run", str(PROTO), "-o", str(out), "--no-figures", "--no-report"] + [a for o in over
                                                                                      for a in ("--set", o)])
    assert rc == 0
    _check_file(out)


def test_refuses_to_overwrite_and_validates_first(tmp_path, capsys) -> None:
    out = tmp_path / "x.h5"
    out.write_bytes(b"mine")
    rc = main(["run", str(PROTO), "-o", str(out)])
    assert rc == 2 and out.read_bytes() == b"mine"
    assert "--overwrite" in capsys.readouterr().err
    rc = main(["run", str(PROTO), "-o", str(tmp_path / "y.h5"), "--set", "output.nodes=[99999]"])
    err = capsys.readouterr().err
    assert rc == 2 and "output.nodes" in err and "99999" in err
    assert not (tmp_path / "y.h5").exists()


def test_divergence_names_step_time_and_vehicle() -> None:
    from cosim.coupling.integrator import CoupledIntegrator
    from cosim.coupling.contact import DeckContact
    from cosim.vehicles.models import vehicle_model

    sc = load_scenario(ROOT / "scenarios" / "verification" / "sprung_mass_beam.toml")
    from cosim.pipeline.bridge import modal_model_from_config
    from cosim.scenario.model import road_path

    modal = modal_model_from_config(sc.bridge, sc.base_dir)
    integ = CoupledIntegrator(modal.omega, modal.damping, 1e-3, DeckContact(modal, road_path(sc), None))
    t = integ.register("car", vehicle_model("car"))
    integ.add(np.array([7]), np.array([t]), np.array([-5.0]), np.array([0.0]))
    integ.u[0, 0] = np.nan
    with pytest.raises(DivergenceError, match=r"step 12, t = 0\.012000 s: vehicle 7 \(car\)"):
        integ.check_finite(12, 0.012)


@pytest.mark.sumo
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_leaves_a_valid_partial_file(tmp_path, signum: int) -> None:
    """Ctrl-C or a scheduler's SIGTERM in the middle of SUMO traffic and compiled kernels: exit code 128 + signal,
    a partial file marked incomplete with where it stopped, and a checkpoint of that step for ``--resume``."""
    from cosim.pipeline.checkpoint import checkpoint_path, read_checkpoint

    out = tmp_path / "int.h5"
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "-q", "run", str(PROTO), "-o", str(out), "--no-figures", "--no-report",
         "--set", "run.duration=600.0", "--set", "run.warmup=10.0", "--set", "output.flush_interval=0.5"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    partial = tmp_path / "int.partial.h5"
    deadline = time.time() + 300
    streaming = False
    while not streaming and time.time() < deadline and proc.poll() is None:  # until results are streaming
        time.sleep(0.2)
        try:
            with h5py.File(partial, "r", swmr=True) as f:  # 2 s of samples: past the first-use compiles
                streaming = "time" in f and f["time"].shape[0] > 400
        except (OSError, FileNotFoundError):
            pass
    assert streaming and proc.poll() is None, "the run must be streaming (and not finished) when interrupted"
    time.sleep(2.0)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signum, err.decode()[-2000:]
    assert not out.exists() and partial.exists()
    with h5py.File(partial) as f:
        assert not f.attrs["complete"]
        error = str(f.attrs["error"])
        assert len(f["time"]) > 0 and np.isfinite(f["modal/q"][...]).all()
    name = signal.Signals(signum).name
    m = re.fullmatch(rf"Interrupted: {name}: stopped after step (\d+) \(t = ([0-9.]+) s\); checkpoint written, "
                     r"--resume continues from there", error)
    assert m, error
    cp = read_checkpoint(checkpoint_path(out))  # the stop's own checkpoint: of the step the message names
    # (where the run is when the signal arrives depends on the machine's speed: anywhere in the 600 s)
    assert cp.step == int(m[1]) and cp.time == pytest.approx(float(m[2])) and 0.0 < cp.time < 600.0


def _parked_truck(tmp_path, duration: float, vehicle_extra: str, output_extra: str):
    """Run a heavy truck parked at 16.5 m on a 25 m beam (4 modes, smooth road); the results file."""
    sc = tmp_path / "s.toml"
    sc.write_text(f'[run]\nduration = {duration}\nwarmup = 0.0\n[bridge]\nmodel = "beam"\nspans = [25.0]\n'
                  'n_modes = 4\n[road]\nroughness = "none"\napproach_length = 20.0\n[traffic]\nsource = "listed"\n'
                  'lanes = 1\nstep = 0.1\n[[traffic.vehicles]]\nmodel = "heavy_truck"\nspeed = 0.0\nposition = 16.5\n'
                  f'{vehicle_extra}[output]\nfigures = false\n{output_extra}')
    out = tmp_path / "r.h5"
    assert main(["-q", "run", str(sc), "-o", str(out), "--no-report"]) == 0
    return out


def test_a_vehicle_that_enters_later_keeps_all_its_wheels(tmp_path) -> None:
    """The stored tyre forces have a column for every wheel of the stored vehicles, also when none of them is on
    the road at t = 0 (a listed truck entering at 1 s kept only one of its 6 wheels)."""
    out = _parked_truck(tmp_path, 2.0, "enter = 1.0\n", "deck = false\n")
    with h5py.File(out, "r") as f:
        forces = f["vehicles/contact_force"][...]
        static = f["wheel_loads/static"][...]
    assert forces.shape[1:] == (1, 6)
    on = np.all(np.isfinite(forces[:, 0]), axis=1)
    assert on.any() and not on[0]  # on the road from t = 1 s only
    # parked on the beam, which it sets vibrating: its tyre forces swing about its weight
    assert np.mean(forces[on, 0].sum(axis=1)) == pytest.approx(300.8e3, rel=0.02)
    assert np.count_nonzero(np.isfinite(static)) == 6 and np.nansum(static) == pytest.approx(300.8e3, rel=2e-3)


@pytest.mark.parametrize("flow, warned", [(3000.0, True), (1000.0, False)])
def test_an_open_road_that_falls_short_of_its_inflow_says_so(tmp_path, flow: float, warned: bool) -> None:
    """SUMO's insertion saturates near 1800 veh/h/lane: 3000 asked for reached the bridge as about 1360, silently."""
    sc = tmp_path / "s.toml"
    sc.write_text('[run]\nduration = 30.0\nwarmup = 60.0\n[bridge]\nmodel = "beam"\nspans = [25.0]\nwidth = 12.0\n'
                  f'n_modes = 4\n[traffic]\nsource = "sumo"\nboundary = "open"\nflow = {flow}\n'
                  '[output]\nfigures = false\ndeck = false\n')
    out = tmp_path / "r.h5"
    assert main(["-q", "run", str(sc), "-o", str(out), "--no-report"]) == 0
    with h5py.File(out, "r") as f:
        text = str(f.attrs.get("warnings", ""))
    assert ("traffic.flow = " in text and "saturates" in text) == warned, text


def test_modes_without_vertical_bending_are_reported(tmp_path) -> None:
    """One mode of the prototype is its longitudinal sway: a parked 300 kN truck moved node 1102 by 1.6e-10 m."""
    out = tmp_path / "r.h5"
    args = ["-q", "run", str(ROOT / "scenarios" / "prototype.toml"), "-o", str(out), "--no-report", "--no-figures",
            "--set", "run.duration=0.2", "--set", "bridge.static_correction=false", "--set", "output.deck=false"]
    assert main([*args, "--set", "bridge.n_modes=1"]) == 0
    with h5py.File(out, "r") as f:
        assert "none of the 1 modes kept (longitudinal) is a vertical bending mode" in str(f.attrs["warnings"])
    assert main([*args, "--set", "bridge.n_modes=5", "--overwrite"]) == 0
    with h5py.File(out, "r") as f:
        assert "vertical bending" not in str(f.attrs.get("warnings", ""))


def test_the_first_sample_holds_the_static_start(tmp_path) -> None:
    """The t = 0 sample is the static start, not a gap: the stored tyre forces are the coupled static wheel
    loads (they sum to the truck's weight) and the stored EMTL is the static wheel loads' share of each node
    (continuous with the next sample). Before, t = 0 held NaN forces
    and an EMTL of 0, so an external rainflow count saw a spurious half cycle."""
    out = _parked_truck(tmp_path, 0.2, "", "rate = 500.0\n")
    with h5py.File(out, "r") as f:
        forces = f["vehicles/contact_force"][...]
        emtl = f["emtl/nodes"][...]
    assert np.isfinite(forces[0, 0]).all()
    assert forces[0, 0].sum() == pytest.approx(30676.0 * 9.80665, rel=1e-9)  # the static equilibrium carries the weight
    # parked and released in equilibrium: the first step moves the loads by little
    np.testing.assert_allclose(forces[0, 0], forces[1, 0], rtol=1e-3)
    assert np.all(emtl[0] <= 0.0) and emtl[0].min() < -1e3
    np.testing.assert_allclose(emtl[0], emtl[1], rtol=1e-3, atol=1.0)


def test_an_open_road_empty_at_the_start_stores_the_first_of_each_class(tmp_path) -> None:
    """On an open road that is empty at t = 0 (a night, no warm-up), the stored tyre forces are those of the
    first vehicle of each class to come (before, none were stored): ``/vehicles/ids`` names it, as the traffic
    table's first vehicle of its class, and its forces are there from the first step after it enters, summing
    to its weight (no roughness: the dynamic share is small)."""
    sc = tmp_path / "s.toml"
    sc.write_text('[run]\nduration = 30.0\nwarmup = 0.0\n[bridge]\nmodel = "beam"\nspans = [25.0]\nn_modes = 4\n'
                  '[road]\nroughness = "none"\napproach_length = 20.0\n[traffic]\nsource = "sumo"\nboundary = "open"\n'
                  'flow = 1200.0\nlanes = 1\ncomposition = {car = 0.5, heavy_truck = 0.5}\n'
                  '[output]\nfigures = false\ndeck = false\n')
    out = tmp_path / "r.h5"
    assert main(["-q", "run", str(sc), "-o", str(out), "--no-report"]) == 0
    with h5py.File(out, "r") as f:
        ids = f["vehicles/ids"][...]
        forces = f["vehicles/contact_force"][...]
        t = f["time"][...]
        table = f["traffic/vehicles"][...]
    cls = np.array([c.decode() for c in table["class"]])
    first = {c: int(table["id"][cls == c][np.argmin(table["t_enter"][cls == c])]) for c in ("car", "heavy_truck")}
    assert sorted(ids.tolist()) == sorted(first.values())
    for j, vid in enumerate(ids.tolist()):
        row = table[table["id"] == vid][0]
        on = np.isfinite(forces[:, j]).any(axis=1)
        assert not on[0] and on.any()
        assert t[on][0] == pytest.approx(row["t_enter"], abs=0.1 + 1e-9)  # from the traffic step it entered at
        assert np.nanmean(np.nansum(forces[on, j], axis=1)) == pytest.approx(row["mass"] * 9.81, rel=0.02)


def test_listed_vehicles_record_the_mass_of_their_weight(tmp_path) -> None:
    """A listed heavy truck scaled to 400 kN is 400 000 / 9.80665 = 40 789 kg (not its class's 30 676 kg) and a
    100 kN moving force stands for 10 197 kg: the vehicles table and the mass on the bridge carry them."""
    sc = tmp_path / "s.toml"
    sc.write_text('[run]\nduration = 0.1\nwarmup = 0.0\n[bridge]\nmodel = "beam"\nspans = [25.0]\nn_modes = 4\n'
                  '[road]\nroughness = "none"\napproach_length = 30.0\n[traffic]\nsource = "listed"\nlanes = 1\n'
                  'step = 0.01\n[[traffic.vehicles]]\nmodel = "heavy_truck"\nweight = 400000.0\nspeed = 10.0\n'
                  'position = 12.0\n[[traffic.vehicles]]\nmodel = "moving_force"\nweight = 100000.0\nspeed = 10.0\n'
                  'position = 20.0\n[output]\nfigures = false\ndeck = false\n')
    out = tmp_path / "r.h5"
    assert main(["-q", "run", str(sc), "-o", str(out), "--no-report"]) == 0
    with h5py.File(out, "r") as f:
        mass = f["traffic/vehicles"]["mass"]
        on_bridge = f["traffic/bridge_mass"][...]
    np.testing.assert_allclose(mass, [400000.0 / 9.80665, 100000.0 / 9.80665], rtol=1e-12)
    np.testing.assert_allclose(on_bridge, 500000.0 / 9.80665, rtol=1e-12)
