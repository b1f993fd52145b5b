"""SUMO traffic with the real SUMO (libsumo from the eclipse-sumo/libsumo wheels)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from cosim.core.errors import TrafficError
from cosim.pipeline.traffic_only import run_traffic
from cosim.traffic.sumo import SumoTraffic, exact_counts
from cosim.vehicles import library

from conftest import make_scenario

pytestmark = [pytest.mark.sumo, pytest.mark.verification]


def ring(duration: float = 600.0, warmup: float = 60.0, seed: int = 1, **traffic):
    t = {"density": "33.0", "step": "0.1"}
    t.update({k: str(v) for k, v in traffic.items()})
    return make_scenario(run={"duration": str(duration), "warmup": str(warmup), "seed": str(seed)}, traffic=t)


def test_ring_keeps_count_density_and_no_teleports(tmp_path) -> None:
    sc = ring(duration=600.0)
    path = run_traffic(sc, tmp_path / "ring.h5", progress=False, figures=False)
    with h5py.File(path) as f:
        g = f["traffic"]
        n_expected = round(33.0e-3 * 223.7 * 3)
        assert g.attrs["min_vehicles_on_path"] == g.attrs["max_vehicles_on_path"] == n_expected
        density = g.attrs["measured_density"]
        assert abs(density / 33.0 - 1.0) < 0.02, density
        assert g.attrs["teleports"] == 0 and g.attrs["collisions"] == 0
        # mean speed and flow are stored, and consistent: q = k v on a ring (fundamental relation)
        v, q = g.attrs["measured_mean_speed"], g.attrs["measured_flow"]
        assert 5.0 < v < 30.0
        assert q == pytest.approx(density * v * 3.6, rel=0.05)
        traj = g["trajectories"][...]
        per_step = np.bincount(np.round(traj["time"] / 0.1).astype(int))
        assert (per_step == n_expected).all()
        assert traj["x"].min() >= -75.0 and traj["x"].max() < 148.7
        assert len(f["traffic/time"]) == 6001


def test_ring_composition_is_exact_up_to_rounding(tmp_path) -> None:
    sc = ring(duration=1.0, warmup=0.0)
    path = run_traffic(sc, tmp_path / "c.h5", progress=False, figures=False)
    with h5py.File(path) as f:
        classes = [c.decode() for c in f["traffic/vehicles"]["class"]]
    counts = {c: classes.count(c) for c in ("car", "light_truck", "heavy_truck")}
    assert counts == exact_counts(22, {"heavy_truck": 0.2, "light_truck": 0.3, "car": 0.5})
    assert counts == {"car": 11, "light_truck": 7, "heavy_truck": 4}


def test_open_road_flow_and_composition(tmp_path) -> None:
    sc = make_scenario(
        run={"duration": "600.0", "warmup": "60.0"},
        traffic={"boundary": '"open"', "flow": "600.0", "density": "33.0"},
    )
    path = run_traffic(sc, tmp_path / "open.h5", progress=False, figures=False)
    with h5py.File(path) as f:
        q = f["traffic"].attrs["measured_flow"]
        assert abs(q / 600.0 - 1.0) < 0.05, q
        assert f["traffic"].attrs["teleports"] == 0
        veh = f["traffic/vehicles"][...]
        traj = f["traffic/trajectories"][...]
    # t_exit: the last record a vehicle is in; NaN exactly for those in the final record
    last = traj["time"].max()
    in_last = set(traj["vehicle"][traj["time"] == last].tolist())
    assert in_last and {int(v) for v in veh["id"][np.isnan(veh["t_exit"])]} >= in_last
    for vid, t_exit in zip(veh["id"].tolist(), veh["t_exit"].tolist()):
        seen = traj["time"][traj["vehicle"] == vid]
        if len(seen):
            assert (vid in in_last) == np.isnan(t_exit), vid
            assert np.isnan(t_exit) or t_exit == seen.max(), vid
    classes = np.array([c.decode() for c in veh["class"]])
    n = len(classes)
    assert n >= 300  # 600 veh/h/lane x 3 lanes x 660 s = 330 inserted
    for c, p in {"heavy_truck": 0.2, "light_truck": 0.3, "car": 0.5}.items():
        # binomial: 4 standard deviations
        assert abs((classes == c).sum() - p * n) < 4.0 * np.sqrt(n * p * (1 - p)), c
    entered = veh[np.isfinite(veh["t_exit"])]
    assert len(entered) > 0 and (entered["t_exit"] >= entered["t_enter"]).all()


def test_same_seed_identical_other_seed_different(tmp_path) -> None:
    def traj(seed: int, name: str) -> np.ndarray:
        p = run_traffic(ring(duration=30.0, warmup=10.0, seed=seed), tmp_path / name, progress=False, figures=False)
        with h5py.File(p) as f:
            return f["traffic/trajectories"][...]

    a, b, c = traj(5, "a.h5"), traj(5, "b.h5"), traj(6, "c.h5")
    assert a.tobytes() == b.tobytes()
    assert a.shape != c.shape or a.tobytes() != c.tobytes()


def _sample(src: SumoTraffic, steps: int, sub: int) -> list:
    frames = []
    for _ in range(steps):
        t0 = src.time
        src.step()
        for j in range(sub):
            frames.append(src.frame_at(t0 + (j + 1) * src.traffic_step / sub))
    return frames


def test_interpolation_is_continuous_and_consistent_with_speed() -> None:
    sc = ring(duration=60.0, warmup=0.0, seed=3)
    sub = 50  # dt = 0.002 s inside the 0.1 s traffic step
    import libsumo

    with SumoTraffic(sc) as src:
        for _ in range(300):
            src.step()
        # make sure lane changes happen inside the sampled window: ask two vehicles to change
        # (SUMO performs them with its own lane-change model over --lanechange.duration)
        info = src.vehicle_info()
        for num in list(info)[:2]:
            sid = info[num][1]
            lane = libsumo.vehicle.getLaneIndex(sid)
            libsumo.vehicle.changeLane(sid, 1 if lane != 1 else 0, 5.0)
        frames = _sample(src, 400, sub)
    dt = 0.1 / sub
    ids = frames[0].ids
    assert all(np.array_equal(f.ids, ids) for f in frames)
    s = np.array([f.s for f in frames])
    v = np.array([f.speed for f in frames])
    y = np.array([f.y for f in frames])
    L = 223.7
    ds = np.diff(s, axis=0)
    ds = np.mod(ds + L / 2, L) - L / 2  # unwrap the ring seam
    assert (ds >= -1e-9).all(), "a vehicle moved backwards"
    # no jumps: the step never exceeds what the top speed allows
    assert ds.max() <= 31.0 * 1.3 * dt
    # |ds/dt - v| small: the midpoint speed matches the secant to second order
    vmid = 0.5 * (v[1:] + v[:-1])
    assert np.abs(ds / dt - vmid).max() < 0.05
    # speeds are continuous across traffic steps (C1 interpolation): no jump larger than a_max * dt
    dv = np.abs(np.diff(v, axis=0))
    assert dv.max() < 9.0 * dt * 1.01
    # lateral motion is continuous (lane changes over --lanechange.duration), and some did happen
    dy = np.abs(np.diff(y, axis=0))
    assert dy.max() < 3.66 / 3.0 * dt * 2.0
    lanes = np.array([f.lane for f in frames])
    assert (np.diff(lanes, axis=0) != 0).any(), "no lane change: the lateral check saw nothing"


def test_sublane_model_lateral_positions_continuous() -> None:
    sc = make_scenario(run={"duration": "30.0", "warmup": "0.0", "seed": "2"},
                       traffic={"density": "33.0", "sumo": '{ lane_change = "sublane" }'})
    with SumoTraffic(sc) as src:
        frames = _sample(src, 300, 10)
    y = np.array([f.y for f in frames])
    assert np.abs(np.diff(y, axis=0)).max() < 0.5
    half = 3 * 3.66 / 2
    assert (np.abs(y) < half).all()


def test_second_simulation_in_process_is_a_clear_error() -> None:
    sc = ring(duration=5.0, warmup=0.0)
    with SumoTraffic(sc):
        with pytest.raises(TrafficError, match="one simulation per process"):
            SumoTraffic(sc).reset()
    # after closing, a new one starts fine
    with SumoTraffic(sc) as again:
        again.step()
        assert len(again.current) == 22


def test_vtypes_come_from_the_vehicle_table() -> None:
    sc = ring(duration=2.0, warmup=0.0)
    import libsumo

    with SumoTraffic(sc) as src:
        for vid_num, (cname, sid) in src.vehicle_info().items():
            t = library.traffic_type(cname)
            assert libsumo.vehicle.getLength(sid) == pytest.approx(t.length)
            assert libsumo.vehicle.getMaxSpeed(sid) == pytest.approx(t.max_speed)
            assert libsumo.vehicle.getVehicleClass(sid) == t.vclass


def test_kinematics_fn_equals_the_frames_and_warm_up_equals_steps() -> None:
    """The fast path of the lockstep loop gives the values of ``frame_at`` to the bit, on SUMO's ring
    and on its open road (vehicles inserted and removed); a chunked warm-up is the traffic of single
    steps (the same states at the end, the same vehicles seen)."""
    from cosim.traffic.base import TrafficSource

    rng = np.random.default_rng(5)
    for sc in (ring(duration=30.0, warmup=0.0, seed=4),
               make_scenario(run={"duration": "30.0", "warmup": "0.0", "seed": "4"},
                             traffic={"boundary": '"open"', "flow": "1500.0"})):
        with SumoTraffic(sc) as src:
            assert isinstance(src, TrafficSource) and src.vehicle_model_spec(0) is None
            src.warm_up(150)
            checked = 0
            for _ in range(50):
                src.step()
                t_start = src.time - src.traffic_step
                frame = src.frame_at(t_start + 0.002)
                if not len(frame):
                    continue
                rows = rng.permutation(len(frame))[: max(1, len(frame) - 2)].astype(np.int64)
                fn = src.kinematics_fn(frame, rows, src.time)
                for t in t_start + np.array([0.004, 0.05, 0.098, 0.1]):
                    f = src.frame_at(t)
                    assert np.array_equal(f.ids, frame.ids)
                    assert np.array_equal(fn(t), np.stack([f.s[rows], f.y[rows], f.speed[rows]]))
                    checked += 1
            assert checked > 100
            warm = (src.current, src.frame_at(src.time - 0.05), src.vehicle_info(), src.incidents())
        with SumoTraffic(sc) as src:
            for _ in range(200):
                src.step()
            assert src.step_index == 200
            assert src.current.time == warm[0].time
            for a, b in ((src.current, warm[0]), (src.frame_at(src.time - 0.05), warm[1])):
                for name in ("ids", "s", "y", "speed", "lane"):
                    assert np.array_equal(getattr(a, name), getattr(b, name)), name
            assert src.vehicle_info() == warm[2] and src.incidents() == warm[3]


def test_run_and_traffic_write_the_same_traffic(tmp_path) -> None:
    """``cosim run`` and ``cosim traffic`` record the same traffic and the same traffic summary
    (measured statistics, teleports, collisions) for the same scenario."""
    from cosim.pipeline.run import run_simulation
    from cosim.scenario.loading import load_scenario

    from conftest import ROOT

    sc = load_scenario(ROOT / "scenarios" / "prototype.toml", ["run.duration=4.0", "run.warmup=10.0",
                                                              "output.deck=false"])
    a = run_traffic(sc, tmp_path / "traffic.h5", progress=False, figures=False)
    b = run_simulation(sc, tmp_path / "run.h5", progress=False, figures=False, report=False)
    with h5py.File(a) as fa, h5py.File(b) as fb:
        ga, gb = fa["traffic"], fb["traffic"]
        assert gb.attrs["teleports"] == ga.attrs["teleports"] == 0
        assert gb.attrs["collisions"] == ga.attrs["collisions"] == 0
        for key in ga.attrs:
            assert np.array_equal(ga.attrs[key], gb.attrs[key]), key
        assert set(ga.attrs) == set(gb.attrs)
        for name in ("trajectories", "vehicles", "time", "on_bridge", "bridge_mass"):
            x, y = ga[name][...], gb[name][...]
            assert x.dtype == y.dtype and len(x) > 0, name
            if x.dtype.names:
                for col in x.dtype.names:
                    assert np.array_equal(x[col], y[col], equal_nan=x[col].dtype.kind == "f"), (name, col)
            else:
                assert np.array_equal(x, y), name


def test_look_ahead_hands_out_the_frames_and_bookkeeping_of_single_steps() -> None:
    """SUMO run 50 steps ahead (the default, :data:`cosim.traffic.sumo.LOOKAHEAD`) against one step at a time:
    every frame, the vehicles seen, the incident counts, the detections and the checkpoint state (taken in
    the middle of a batch run ahead, then after its end) are those of single steps, to the bit; on the ring
    and on an open road with detectors (vehicles entering and leaving)."""
    from cosim.traffic import sumo as S

    def same(a, b) -> bool:
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind == "f" and b.dtype.kind == "f":
            return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
        return a.shape == b.shape and bool(np.all(a == b))

    for sc, detectors in ((ring(duration=60.0, warmup=0.0, seed=4), False),
                          (make_scenario(run={"duration": "60.0", "warmup": "0.0", "seed": "4"},
                                         traffic={"boundary": '"open"', "flow": "1500.0"}), True)):
        runs = []
        for ahead in (1, S.LOOKAHEAD):
            with SumoTraffic(sc, detectors=detectors) as src:
                src.lookahead = ahead
                src.warm_up(400)  # 40 s: the open road's first vehicles have reached the bridge
                frames, states = [], []
                for k in range(130):
                    src.step()
                    frames.append(src.current)
                    if k in (72, 129):  # inside the second batch of 50 run ahead; and after the third began
                        st = src.get_state()
                        st["veh_len"] = st["veh_len"][:len(src.vehicle_info())]  # (its capacity may differ)
                        states.append(st)
                        if k == 72:
                            assert ahead == 1 or src._ks > src._k  # SUMO is ahead of the step handed out
                runs.append((frames, states, src.vehicle_info(), src.incidents(), src.detections()))
        (f1, s1, i1, n1, d1), (f2, s2, i2, n2, d2) = runs
        assert all(a.time == b.time and same(a.ids, b.ids) and same(a.s, b.s) and same(a.y, b.y)
                   and same(a.speed, b.speed) and same(a.lane, b.lane) and same(a.cls, b.cls) for a, b in zip(f1, f2))
        assert all(same(a, b) for a, b in zip(s1, s2)) and len(s1) == 2
        assert i1 == i2 and n1 == n2 and all(same(a, b) for a, b in zip(d1, d2))
        if detectors:
            assert len(d1[0]) > 3, "vehicles crossed the detectors"
