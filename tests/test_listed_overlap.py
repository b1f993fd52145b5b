"""Listed vehicles that overlap (stacked, or one driving through another) are reported before and after the run.

Listed vehicles keep their speeds and do not interact, so the check is the kinematics of constant speeds:
the times are computed here by hand from the vehicles' lengths and checked against
:func:`cosim.traffic.listed.first_overlap`.
"""

from __future__ import annotations

import pytest

from cosim.cli.main import main
from cosim.road.path import RoadPath
from cosim.scenario.model import ListedVehicle
from cosim.traffic.listed import first_overlap
from cosim.vehicles.models import vehicle_model

PATH = RoadPath(approach=60.0, bridge=25.0, exit=60.0, lanes=2, lane_width=3.66, periodic=False)
TRUCK = vehicle_model(ListedVehicle(model="heavy_truck")).length
CAR = vehicle_model(ListedVehicle(model="car")).length


def _v(**kw) -> ListedVehicle:
    return ListedVehicle(**{"model": "heavy_truck", **kw})


def test_a_faster_truck_behind_catches_up() -> None:
    # fronts 30 m apart, closing at 5 m/s: the follower's front reaches the leader's rear after (30 - L) / 5 s
    a, b = _v(position=0.0, speed=20.0), _v(position=-30.0, speed=25.0)
    i, j, t, s = first_overlap((a, b), PATH, 60.0)
    assert (i, j) == (0, 1) and t == pytest.approx((30.0 - TRUCK) / 5.0, rel=1e-9)
    assert s == pytest.approx(vehicle_model(a).wheel_x.min() + 20.0 * t, rel=1e-9)  # the leader's front then
    # the same, listed the other way round: the leader's front at the follower's front + L
    i, j, t2, _ = first_overlap((b, a), PATH, 60.0)
    assert (i, j) == (0, 1) and t2 == pytest.approx(t, rel=1e-9)
    assert first_overlap((a, b), PATH, 0.9 * t) is None  # the run ends before


def test_vehicles_that_never_meet() -> None:
    assert first_overlap((_v(position=0.0, speed=25.0), _v(position=-30.0, speed=20.0)), PATH, 60.0) is None  # apart
    assert first_overlap((_v(lane=0), _v(lane=1)), PATH, 60.0) is None  # side by side in two lanes
    forces = tuple(ListedVehicle(model="moving_force", weight=1e5) for _ in range(2))  # point loads may coincide
    assert first_overlap(forces, PATH, 60.0) is None
    assert first_overlap((forces[0], _v(position=0.0)), PATH, 60.0) is None  # a force has no body to overlap
    # the first leaves the path (rear past the exit road's end) before the second arrives there
    late = _v(position=-60.0, speed=25.0, enter=(PATH.s_max + TRUCK + 60.0) / 25.0 + 1.0)
    assert first_overlap((_v(position=-60.0, speed=25.0), late), PATH, 60.0) is None


def test_stacked_and_parked() -> None:
    assert first_overlap((_v(position=5.0), _v(position=5.0)), PATH, 10.0)[2] == 0.0  # the same place
    # a car at 10 m/s runs into a truck parked 40 m ahead of its front: after (40 - L_truck) / 10 s
    car, truck = ListedVehicle(model="car", position=-40.0, speed=10.0), _v(position=0.0, speed=0.0)
    off = vehicle_model(truck).wheel_x.min() - vehicle_model(car).wheel_x.min()  # the fronts' offsets differ
    _, _, t, _ = first_overlap((truck, car), PATH, 60.0)
    assert t == pytest.approx((40.0 + off - TRUCK) / 10.0, rel=1e-9)
    # a truck entering later where the parked one stands
    assert first_overlap((truck, _v(position=0.0, speed=10.0, enter=3.0)), PATH, 60.0)[2] == pytest.approx(3.0)


def test_run_and_validate_report_overlapping_listed_vehicles(tmp_path, caplog) -> None:
    """A warning, not an error (the loads superpose; verification cases stack forces on purpose): in the log of
    ``validate`` and ``run`` and in the run's warnings (the summary line, the report)."""
    import h5py

    sc = tmp_path / "s.toml"
    sc.write_text('[run]\nduration = 10.0\nwarmup = 0.0\n[bridge]\nmodel = "beam"\nspans = [25.0]\nn_modes = 4\n'
                  '[road]\nroughness = "none"\napproach_length = 60.0\n[traffic]\nsource = "listed"\nlanes = 1\n'
                  '[[traffic.vehicles]]\nmodel = "heavy_truck"\nspeed = 20.0\nposition = 0.0\n'
                  '[[traffic.vehicles]]\nmodel = "heavy_truck"\nspeed = 25.0\nposition = -30.0\n'
                  '[output]\nfigures = false\ndeck = false\n')
    when = f"t = {(30.0 - TRUCK) / 5.0:.2f} s"
    out = tmp_path / "r.h5"
    for cmd in (["validate", str(sc)], ["-q", "run", str(sc), "-o", str(out), "--no-report"]):
        caplog.clear()
        with caplog.at_level("WARNING"):
            assert main(cmd) == 0
        msgs = [r.getMessage() for r in caplog.records if "drive through each other" in r.getMessage()]
        assert msgs and str(sc) in msgs[0] and "traffic.vehicles[1]" in msgs[0] and "traffic.vehicles[0]" in msgs[0]
        assert when in msgs[0]
    with h5py.File(out, "r") as f:
        warnings = str(f.attrs["warnings"])
    assert "drive through each other" in warnings and when in warnings
