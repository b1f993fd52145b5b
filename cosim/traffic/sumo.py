"""SUMO traffic, in-process through libsumo.

:class:`SumoTraffic` builds the network and demand with :mod:`sumo_net`, starts
SUMO with libsumo, subscribes to every vehicle's edge, lane, position, lateral
offset, speed and acceleration, steps SUMO at ``traffic.step`` and hands out
:class:`~cosim.traffic.base.TrafficFrame` objects interpolated to any time
inside the current step (:mod:`cosim.traffic.interpolate`).

SUMO options used (and why):

* ``--step-method.ballistic true``: constant acceleration within a step, so the
  cubic Hermite interpolation between steps is exact and C1;
* ``--time-to-teleport -1``: no teleports (the ring keeps its density);
* ``--lanechange.duration D`` (default) or ``--lateral-resolution R``
  (sublane model): lane changes are continuous lateral motions;
* ``--seed``: from ``run.seed`` (:func:`cosim.seeds.sumo_seed`).

Vehicle types (``[traffic.sumo]``): ``sigmaStep`` (``sigma_step``, default 1 s) makes the Krauss driver
imperfection act over 1 s as in the model's formulation: SUMO applies it every simulation step by default,
so at a 0.1 s step the random decelerations are ten times shorter, average out, and every lane settles
into a rigid platoon at one speed (speed sd 0.09 m/s on the prototype ring).  ``lcAssertive``
(``lc_assertive``, default 3) divides the safe gaps a lane change needs on the target lane: with SUMO's
default 1 a dense ring never offers one, because in car-following equilibrium every gap is exactly the
safe gap of the follower (33 veh/km/lane: no lane change in 20 minutes).  ``lcSpeedGain`` and
``lcKeepRight`` set the incentives.

Detectors (``detectors=True``, site traffic): one induction loop per lane at the bridge entrance
(:func:`sumo_net.demand.detector_file`); :meth:`SumoTraffic.detections` lists every crossing.

Checkpoints (``run.checkpoint_every``): :meth:`SumoTraffic.get_state` saves the bookkeeping and the
last frames, not SUMO's own state; :meth:`SumoTraffic.set_state` replays SUMO from its start to the
checkpoint's step and checks the replay against the saved frame (:mod:`cosim.pipeline.checkpoint`).

Look-ahead: :meth:`SumoTraffic.step` runs SUMO :data:`LOOKAHEAD` traffic steps at a time and hands
the frames out one by one.  The traffic is one-way coupled (the bridge does not change how people
drive) and SUMO is deterministic, so the frames are the same to the bit; but SUMO's step costs five
times more when it runs between the loop's numerical work, which evicts SUMO's data from the caches
(88 us alone, 455 us inside the coupled loop on the prototype ring), than when its steps follow each
other.  The bookkeeping a caller sees (the step, the frames, the vehicles numbered, detections,
incident counts, :meth:`~SumoTraffic.get_state`) is that of the step handed out, not SUMO's.

libsumo holds one simulation per process.  Starting a second
:class:`SumoTraffic` while one is running raises :class:`~cosim.errors.TrafficError`.
"""

from __future__ import annotations

import itertools
import json
import logging
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.core import seeds
from cosim.core import state as _state
from cosim.core.errors import ConfigError, ResumeError, TrafficError
from cosim.road.path import RoadPath
from cosim.scenario.loading import RING_SLACK
from cosim.scenario.model import Scenario, SumoConfig
from cosim.traffic.base import (
    FRAME_FIELDS,
    Incidents,
    KinematicsFn,
    TrafficFrame,
    frame_of_state,
    frame_state,
)
from cosim.traffic.interpolate import StepInterpolant
from cosim.vehicles import library
from sumo_net.demand import (
    Placement,
    VType,
    detector_file,
    detector_lanes,
    open_flows,
    ring_routes,
)
from sumo_net.network import NetworkSpec, binary, build_network

log = logging.getLogger(__name__)

_ACTIVE: "SumoTraffic | None" = None


LOOKAHEAD: int = 50
"""Traffic steps SUMO runs ahead of the loop (module docstring: the same frames, warmer caches).  Measured on
the prototype ring, 60 s of the main job: SUMO's step with the reading of its frame 483 us per traffic step
one at a time, 262 / 210 / 182 us with 10 / 30 / 100 steps ahead."""


@dataclass(frozen=True, slots=True)
class _Step:
    """What the caller sees of one SUMO step run ahead: its frame and the bookkeeping just after it."""

    k: int
    frame: TrafficFrame
    teleports: int
    collisions: int
    n_ids: int  # vehicles numbered (the first n_ids of the numbering, which only grows)
    n_det: int  # detections
    pending: dict  # departed, not yet on the path
    on_loop: dict  # vehicles on each detector loop
    sumo_time: float


def vtypes_for(classes: list[str], sumo: SumoConfig) -> list[VType]:
    """SUMO vehicle types of the library classes ``classes`` with the lane-change settings of ``sumo``."""
    out = []
    for name in classes:
        t = library.traffic_type(name)
        out.append(VType(name, t.length, t.min_gap, t.accel, t.decel, t.max_speed, t.sigma, t.tau, t.speed_dev,
                         t.vclass, sumo.car_follow_model, sigma_step=sumo.sigma_step,
                         lane_change=sumo.lane_change_attrs()))
    return out


def exact_counts(total: int, shares: dict[str, float]) -> dict[str, int]:
    """Integer counts summing to ``total`` closest to ``shares`` (largest remainder)."""
    names = list(shares)
    raw = np.array([shares[n] * total for n in names])
    counts = np.floor(raw).astype(int)
    rest = total - counts.sum()
    order = np.argsort(-(raw - counts), kind="stable")
    counts[order[:rest]] += 1
    return {n: int(c) for n, c in zip(names, counts)}


def ring_placements(spec: NetworkSpec, density: float, shares: dict[str, float],
                    rng: np.random.Generator) -> list[Placement]:
    """Place ``density`` [veh/km/lane] vehicles on the ring at fixed positions.

    The total count is ``round(density * ring * lanes)``; class counts follow the
    shares exactly up to rounding (largest remainder); the class order is shuffled
    and dealt to the lanes in turn; in each lane the vehicles are spaced so that the
    free space beyond every vehicle's length and minimum gap is equal, starting at a
    random offset.
    """
    total = int(round(density * 1e-3 * spec.ring_length * spec.lanes))
    counts = exact_counts(total, shares)
    kinds = [n for n in shares for _ in range(counts[n])]
    kinds = [kinds[i] for i in rng.permutation(len(kinds))]
    edges = spec.edges
    starts = np.cumsum([0.0] + [spec.edge_lengths[e] for e in edges])
    out: list[Placement] = []
    counter = {n: 0 for n in shares}
    for lane in range(spec.lanes):
        lane_kinds = kinds[lane :: spec.lanes]
        if not lane_kinds:
            continue
        types = [library.traffic_type(k) for k in lane_kinds]
        need = sum(t.length + t.min_gap for t in types)
        extra = (spec.ring_length - need) / len(types)
        if extra < RING_SLACK:
            counts = ", ".join(f"{lane_kinds.count(n)} {n}" for n in shares if n in lane_kinds)
            raise TrafficError(
                f"lane {lane}: {len(types)} vehicles ({counts}) "
                f"need {need:.1f} m (length + min_gap) of the {spec.ring_length:.1f} m ring"
            )
        front = rng.uniform(0.0, spec.ring_length)
        for i, (k, t) in enumerate(zip(lane_kinds, types)):
            if i > 0:
                prev = types[i - 1]
                front -= prev.length + t.min_gap + extra
            arc = front % spec.ring_length
            j = int(np.searchsorted(starts, arc, side="right") - 1)
            j = min(j, len(edges) - 1)
            vid = f"{k}.{counter[k]}"
            counter[k] += 1
            out.append(Placement(vid, k, edges[j], float(arc - starts[j]), lane))
    return out


class SumoTraffic:
    """A :class:`~cosim.traffic.base.TrafficSource` backed by SUMO (libsumo).

    Parameters
    ----------
    scenario
        The scenario (traffic, road and bridge lengths, run seed and duration).
    cache_dir
        Cache root for generated network and demand files (default ``$COSIM_CACHE_DIR``
        or ``~/.cache/cosim``).
    detectors
        Put an induction loop in every lane at the bridge entrance and record every crossing
        (:meth:`detections`).
    """

    def __init__(self, scenario: Scenario, cache_dir: Path | None = None, detectors: bool = False) -> None:
        tc = scenario.traffic
        self.scenario = scenario
        self.traffic_step = tc.step
        self.path = RoadPath(
            approach=scenario.road.approach_length, bridge=scenario.bridge.length, exit=scenario.road.exit,
            lanes=tc.lanes, lane_width=tc.lane_width, periodic=tc.boundary == "periodic" and tc.source != "site",
        )
        self.spec = NetworkSpec(
            lanes=tc.lanes, lane_width=tc.lane_width, approach=self.path.approach, bridge=self.path.bridge,
            exit=self.path.exit, periodic=self.path.periodic, speed_limit=tc.speed_limit,
            lead_in=tc.sumo.lead_in, run_out=tc.sumo.run_out, disallow=self._disallow(),
            lead_in_keeps_lanes=self._lead_in_keeps_lanes(),
        )
        self.detectors = detectors
        self.cache_dir = cache_dir
        self.classes = tuple(library.CLASS_ORDER)
        self._shares = {k: v for k, v in tc.composition.items() if v > 0}
        self._offsets = self.spec.edge_offsets
        self._ids: dict[str, int] = {}
        self._veh_len = np.zeros(64)  # length [m] of every vehicle seen, by number
        self._det: list[tuple[float, int, int, float]] = []  # (SUMO time, lane, vehicle number, speed)
        self._pending: dict[str, tuple[str, float]] = {}  # departed, not yet on the path: (class, length [m])
        self._on_loop: dict[str, set[str]] = {}
        self._info: dict[int, tuple[str, str]] = {}
        self._k = 0  # the step handed out; SUMO's own is _ks (ahead by the steps queued in _ahead)
        self._ks = 0
        self._ahead: deque[_Step] = deque()
        self.lookahead = LOOKAHEAD
        self._prev: TrafficFrame | None = None
        self._cur: TrafficFrame | None = None
        self._view: _Step | None = None
        self._running = False
        self._interp: StepInterpolant | None = None
        self.teleports = 0  # at the step handed out; SUMO's running counts are _tele and _coll
        self.collisions = 0
        self._tele = self._coll = 0
        self.n_placed = 0
        self._placements = self._ring() if self.path.periodic else None

    def _ring(self) -> list[Placement]:
        """The ring's placements (:func:`ring_placements`, the run's seed), made when the source is made: a lane
        dealt more than it can hold is bad input, refused before any work.

        Raises
        ------
        ConfigError
            ``traffic.density``: the lane, its vehicles, the room they need and the seed.
        """
        tc = self.scenario.traffic
        assert tc.density is not None
        try:
            return ring_placements(self.spec, tc.density, self._shares, seeds.generator(self.scenario.run.seed,
                                                                                          "traffic"))
        except TrafficError as exc:
            raise ConfigError(self.scenario.source, "traffic.density", tc.density,
                              f"{exc}: the vehicles are dealt to the lanes in an order drawn from run.seed = "
                              f"{self.scenario.run.seed}; lower the density (or the share of long vehicles)") from None

    # -- what subclasses (site traffic) change -------------------------------
    def _disallow(self) -> tuple[tuple[int, str], ...]:
        """Lane permissions of the network (none)."""
        return ()

    def _lead_in_keeps_lanes(self) -> bool:
        """No lane changes on the open road's lead-in (no: the lead-in lets inflowing traffic settle)."""
        return False

    def _class_of_type(self, type_id: str) -> str:
        """Class name of a SUMO vehicle type (the types are named by their class)."""
        return type_id

    # -- life cycle -------------------------------------------------------
    def _files(self) -> tuple[Path, Path]:
        tc = self.scenario.traffic
        horizon = self.scenario.run.warmup + self.scenario.run.duration + 10.0
        net = build_network(self.spec, self.cache_dir)
        types = vtypes_for(list(self._shares), tc.sumo)
        if self.path.periodic:
            placements = self._placements if self._placements is not None else self._ring()
            self.n_placed = len(placements)
            rou = ring_routes(self.spec, types, placements, horizon, self.cache_dir)
        else:
            assert tc.flow is not None
            rou = open_flows(self.spec, types, self._shares, tc.flow, horizon, tc.arrivals, self.cache_dir)
        return net, rou

    def command(self) -> list[str]:
        """The SUMO command line (without the binary) used by :meth:`reset`."""
        tc = self.scenario.traffic
        net, rou = self._files()
        cmd = [
            "-n", str(net), "-r", str(rou),
            "--step-length", f"{tc.step:.6g}",
            "--step-method.ballistic", "true",
            "--time-to-teleport", "-1",
            "--seed", str(seeds.sumo_seed(self.scenario.run.seed)),
            "--no-step-log", "true",
            "--duration-log.disable", "true",
            "--collision.action", "warn",
            "--begin", "0",
        ]
        if tc.sumo.lane_change == "sublane":
            cmd += ["--lateral-resolution", f"{tc.sumo.lateral_resolution:.6g}"]
        else:
            cmd += ["--lanechange.duration", f"{tc.sumo.lane_change_duration:.6g}"]
        if self.detectors:
            cmd += ["-a", str(detector_file(self.spec, self.cache_dir))]
        cmd += list(tc.sumo.extra_args)
        return cmd

    def reset(self) -> None:
        """Start SUMO at time 0 (first step inserts the vehicles)."""
        global _ACTIVE
        if _ACTIVE is not None and _ACTIVE is not self:
            raise TrafficError(
                "libsumo runs one simulation per process and another SumoTraffic is running; "
                "close it first (or run the second simulation in another process)"
            )
        import libsumo

        if self._running:
            self.close()
        cmd = self.command()
        try:
            libsumo.start([binary("sumo")] + cmd)
        except Exception as exc:  # libsumo raises its own TraCIException
            raise TrafficError(f"SUMO failed to start: {exc}") from exc
        _ACTIVE = self
        self._running = True
        self._ids.clear()
        self._info.clear()
        self._det.clear()
        self._pending.clear()
        self._on_loop = {det: set() for det, _ in detector_lanes(self.spec)} if self.detectors else {}
        self._k = self._ks = 0
        self._ahead.clear()
        self._tele = self._coll = 0
        # SUMO's first step inserts the vehicles departing at 0: that state is traffic time 0.
        self._cur = self._advance()
        self._prev = self._cur
        self._show(self._snapshot(self._cur), shift=False)
        if self.path.periodic:
            n = len(libsumo.vehicle.getIDList())
            if n != self.n_placed:
                pending = len(libsumo.simulation.getPendingVehicles())
                self.close()
                raise TrafficError(f"SUMO inserted {n} of {self.n_placed} ring vehicles ({pending} pending)")
        log.info("SUMO started: %s vehicles, step %.3g s", len(self._cur), self.traffic_step)

    def close(self) -> None:
        """Close SUMO (idempotent)."""
        global _ACTIVE
        if self._running:
            import libsumo

            try:
                libsumo.close()
            finally:
                self._running = False
                if _ACTIVE is self:
                    _ACTIVE = None

    def __enter__(self) -> "SumoTraffic":
        self.reset()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- stepping ----------------------------------------------------------
    @property
    def step_index(self) -> int:
        """Traffic steps since :meth:`reset` (SUMO's first step, which inserts the vehicles, is step 0)."""
        return self._k

    @property
    def time(self) -> float:
        """Current traffic time [s] (``step_index * traffic_step``)."""
        return self._k * self.traffic_step

    def step(self) -> None:
        """Advance by one traffic step: the next frame (SUMO runs :attr:`lookahead` steps ahead at a time)."""
        if not self._running:
            raise TrafficError("SumoTraffic.step() before reset()")
        if not self._ahead:
            for _ in range(max(1, int(self.lookahead))):
                self._ks += 1
                self._ahead.append(self._snapshot(self._advance()))
        self._show(self._ahead.popleft())

    def warm_up(self, n: int) -> None:
        """Advance ``n`` traffic steps, reading the vehicle states only at the last two (warm-up: same
        traffic as ``n`` calls of :meth:`step`, without building frames nobody looks at)."""
        if self._ahead:
            raise TrafficError("SumoTraffic.warm_up() with steps run ahead (warm up before stepping)")
        for i in range(n):
            self._ks += 1
            frame = self._advance(read=i >= n - 2)
            if frame is not None:
                self._prev, self._cur = self._cur, frame
        self._show(self._snapshot(self._cur), shift=False)

    def _snapshot(self, frame: TrafficFrame | None) -> _Step:
        """SUMO's bookkeeping now, with the frame of its current step."""
        import libsumo

        return _Step(self._ks, frame, self._tele, self._coll, len(self._ids), len(self._det),
                     dict(self._pending) if self._pending else {},
                     {k: set(v) for k, v in self._on_loop.items()}, float(libsumo.simulation.getTime()))

    def _show(self, st: _Step, shift: bool = True) -> None:
        """Hand out step ``st``: its frame becomes the current one (the previous one before it, ``shift``)."""
        self._k = st.k
        if shift:
            self._prev, self._cur = self._cur, st.frame
        self.teleports, self.collisions = st.teleports, st.collisions
        self._view = st

    def _advance(self, read: bool = True) -> TrafficFrame | None:
        """One SUMO step (step ``_ks``): subscriptions, numbering, detections; its frame when ``read``."""
        import libsumo

        libsumo.simulationStep()
        self._tele += libsumo.simulation.getStartingTeleportNumber()
        self._coll += libsumo.simulation.getCollidingVehiclesNumber()
        variables = [libsumo.VAR_ROAD_ID, libsumo.VAR_LANEPOSITION, libsumo.VAR_LANE_INDEX,
                     libsumo.VAR_LANEPOSITION_LAT, libsumo.VAR_SPEED, libsumo.VAR_ACCELERATION]
        for vid in libsumo.simulation.getDepartedIDList():
            libsumo.vehicle.subscribe(vid, variables)
            if vid not in self._ids and vid not in self._pending:
                self._pending[vid] = (self._class_of_type(libsumo.vehicle.getTypeID(vid)),
                                      float(libsumo.vehicle.getLength(vid)))
                if self.path.periodic:  # on the ring every vehicle is on the path from its departure
                    self._number(vid)
        res = None
        if self._pending and not self.path.periodic:  # number the vehicles that entered the path (every step)
            res = libsumo.vehicle.getAllSubscriptionResults()
            self._number_entered(res)
        if self._on_loop:
            self._detect()
        return self._read_frame(self._ks * self.traffic_step, res) if read else None

    def _number(self, vid: str) -> int:
        """The id of SUMO vehicle ``vid``, numbered when it first appears on the path (or crosses a loop)."""
        num = self._ids.get(vid)
        if num is None:
            cname, length = self._pending.pop(vid)
            num = len(self._ids)
            self._ids[vid] = num
            self._info[num] = (cname, vid)
            if num >= len(self._veh_len):
                self._veh_len = np.concatenate([self._veh_len, np.zeros(len(self._veh_len))])
            self._veh_len[num] = length
        return num

    def _number_entered(self, res: dict) -> None:
        """Number the departed vehicles whose front has reached the path (``s >= s_min``), in SUMO's order:
        ids follow the order of first appearance on the path, whether the step's frame is built or not."""
        import libsumo

        K_ROAD, K_POS = libsumo.VAR_ROAD_ID, libsumo.VAR_LANEPOSITION
        for vid, r in res.items():
            if vid in self._pending:
                off = self._offsets.get(r[K_ROAD])
                if off is not None and off + r[K_POS] >= self.path.s_min:
                    self._number(vid)

    def _detect(self) -> None:
        """Record the vehicles that reached a bridge-entrance loop in the last SUMO step."""
        import libsumo

        for (det, lane) in detector_lanes(self.spec):
            data = libsumo.inductionloop.getVehicleData(det)
            now = {d[0] for d in data}
            seen = self._on_loop[det]
            for vid, _length, entry, _leave, _type in data:
                if vid not in seen and (vid in self._ids or vid in self._pending):
                    self._det.append((float(entry), lane, self._number(vid), float(libsumo.vehicle.getSpeed(vid))))
            self._on_loop[det] = now

    def detections(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every crossing of the bridge entrance since :meth:`reset` (``detectors=True``).

        Returns
        -------
        ``(time, lane, vehicle, speed)``: crossing time on the traffic clock [s] (SUMO's entry time on the
        loop, inside its step), lane (0 = rightmost), vehicle id (of the frames) and speed [m/s] at the end
        of the step of the crossing; in order of crossing.
        """
        det = self._det[:self._view.n_det] if self._view is not None else self._det  # up to the step handed out
        if not det:
            return np.zeros(0), np.zeros(0, np.int16), np.zeros(0, np.int64), np.zeros(0)
        t, lane, num, v = zip(*det)
        # SUMO's clock is one step ahead of the traffic clock (its first step is traffic time 0)
        return np.array(t) - self.traffic_step, np.array(lane, np.int16), np.array(num, np.int64), np.array(v)

    def vehicle_length(self, vehicle_id: int) -> float:
        """Length [m] of a vehicle seen so far (SUMO's, its type's length)."""
        return float(self._veh_len[vehicle_id])

    def _read_frame(self, t: float, res: dict | None = None) -> TrafficFrame:
        import libsumo

        if res is None:
            res = libsumo.vehicle.getAllSubscriptionResults()
        # Python lists first, one array per column at the end: a numpy item assignment per value cost
        # more than reading the value (the same float64 arithmetic either way)
        codes = {name: i for i, name in enumerate(self.classes)}
        K_ROAD, K_POS, K_LANE = libsumo.VAR_ROAD_ID, libsumo.VAR_LANEPOSITION, libsumo.VAR_LANE_INDEX
        K_LAT, K_V, K_A = libsumo.VAR_LANEPOSITION_LAT, libsumo.VAR_SPEED, libsumo.VAR_ACCELERATION
        centre, width = (self.path.lanes - 1) / 2.0, self.path.lane_width
        ids, cls, s, y, lane, v, a, length = [], [], [], [], [], [], [], []
        for vid, r in res.items():
            off = self._offsets.get(r[K_ROAD])
            if off is None:  # inside a junction: cannot happen without internal links
                continue
            num = self._ids.get(vid, -1)  # -1: not yet on the path (:meth:`_number_entered`)
            cname, ln = (self._info[num][0], self._veh_len[num]) if num >= 0 else self._pending[vid]
            ids.append(num)
            cls.append(codes[cname])
            length.append(ln)
            s.append(off + r[K_POS])
            lane.append(r[K_LANE])
            y.append((r[K_LANE] - centre) * width + r[K_LAT])
            v.append(r[K_V])
            a.append(r[K_A])
        ids_a = np.array(ids, np.int64)
        s_a = np.array(s, float)
        if self.path.periodic:
            s_a = self.path.wrap(s_a)
            keep = ids_a >= 0
        else:
            keep = (s_a >= self.path.s_min) & (s_a - np.array(length, float) < self.path.s_max) & (ids_a >= 0)
        sel = np.flatnonzero(keep)
        sel = sel[np.argsort(ids_a[sel], kind="stable")]
        return TrafficFrame(t, ids_a[sel], np.array(cls, np.int16)[sel], s_a[sel], np.array(y, float)[sel],
                            np.array(lane, np.int16)[sel], np.array(v, float)[sel], np.array(a, float)[sel],
                            self.classes)

    def frame_at(self, t: float) -> TrafficFrame:
        """The traffic at time ``t`` in ``[time - traffic_step, time]`` [s], interpolated."""
        assert self._cur is not None and self._prev is not None, "reset() first"
        tol = 1e-9 * max(1.0, abs(t))
        if t > self._cur.time + tol or t < self._prev.time - tol:
            raise ValueError(f"frame_at({t}) outside the current step [{self._prev.time}, {self._cur.time}]")
        return self._interpolant().at(t)

    def _interpolant(self) -> StepInterpolant:
        """The interpolant of the current traffic step (built once per step)."""
        assert self._cur is not None and self._prev is not None, "reset() first"
        if self._interp is None or self._interp.f1 is not self._cur:
            self._interp = StepInterpolant(self._prev, self._cur, self.path)
        return self._interp

    def kinematics_fn(self, frame: TrafficFrame, rows: np.ndarray, t_last: float) -> KinematicsFn | None:
        """``t -> (3, k)`` position [m], lateral position [m] and speed [m/s] of ``frame.ids[rows]``.

        The lockstep loop's fast path: the vehicles of the current step's interpolant do not change
        inside the step, so the values of :meth:`frame_at` (the same arithmetic) come from
        :meth:`StepInterpolant.kinematics_fn` without frames.  Valid until the next :meth:`step`;
        ``t_last`` is not needed (``frame`` is a :meth:`frame_at` of the current step).
        """
        return self._interpolant().kinematics_fn(np.ascontiguousarray(rows, np.int64))

    @property
    def current(self) -> TrafficFrame:
        """The frame at the current traffic time (not interpolated; an empty frame before :meth:`reset`)."""
        if self._cur is None:
            return TrafficFrame.empty(self.time)
        return self._cur

    def vehicle_info(self) -> dict[int, tuple[str, str]]:
        """``{id: (class name, SUMO id)}`` of every vehicle seen up to the step handed out."""
        n = self._view.n_ids if self._view is not None else len(self._info)
        return {k: v for k, v in self._info.items() if k < n}

    def incidents(self) -> Incidents:
        """Teleports and collisions SUMO reported since :meth:`reset` (warm-up included)."""
        return Incidents(teleports=int(self.teleports), collisions=int(self.collisions))

    def vehicle_model_spec(self, vehicle_id: int) -> None:
        """``None``: every SUMO vehicle has the library model of its class."""

    # -- checkpoint ---------------------------------------------------------
    def get_state(self) -> dict:
        """Plain-data state: the traffic step, SUMO's clock, the numbering of SUMO's vehicles and what is
        known of them (JSON), the detections, the last two frames and the incident counts.

        SUMO's own state is not saved: :meth:`set_state` replays SUMO from its start to this step instead
        (module docstring of :mod:`cosim.pipeline.checkpoint`: SUMO's state file does not restore every
        driver variable to the bit)."""
        st = self._view  # the step handed out (SUMO may be ahead of it: module docstring, look-ahead)
        veh_len = self._veh_len.copy()
        veh_len[st.n_ids:] = 0.0
        out = {"k": self._k, "ids": json.dumps(dict(itertools.islice(self._ids.items(), st.n_ids))),
               "veh_len": veh_len, "det": json.dumps(self._det[:st.n_det]), "pending": json.dumps(st.pending),
               "on_loop": json.dumps({k: sorted(v) for k, v in st.on_loop.items()}),
               "info": json.dumps([[k, *v] for k, v in self._info.items() if k < st.n_ids]),
               "teleports": int(self.teleports), "collisions": int(self.collisions), "n_placed": int(self.n_placed),
               "sumo_time": st.sumo_time}
        out.update(_state.nest("prev", frame_state(self._prev)))
        out.update(_state.nest("cur", frame_state(self._cur)))
        return out

    def set_state(self, state: dict) -> None:
        """Replay SUMO (started by :meth:`reset` and warmed up as in the interrupted run) to the traffic
        step of :meth:`get_state`, check that the replay reproduces the saved traffic, and restore it.

        SUMO is deterministic for a given network, demand, seed and version, and the coupled loop only
        reads from it, so stepping it from the setup's step to the checkpoint's gives the interrupted
        run's simulation bit for bit (measured: 0.09 ms per traffic step on the prototype ring, 3.2 s per
        simulated hour).

        Raises
        ------
        ResumeError
            The checkpoint is older than the setup's traffic step, or the replayed traffic differs from
            the saved one (another SUMO version, changed route files): the resume is refused.
        """
        import libsumo

        if not self._running:
            raise TrafficError("SumoTraffic.set_state() before reset()")
        target = int(state["k"])
        if target < self._k:
            raise ResumeError(f"the checkpoint's traffic step {target} is before the setup's ({self._k})")
        if target > self._k:
            log.info("resume: replaying SUMO from traffic step %d to %d", self._k, target)
        self.warm_up(target - self._k)
        saved = frame_of_state(_state.part("cur", state))
        same = (abs(float(libsumo.simulation.getTime()) - float(state["sumo_time"])) < 1e-9
                and self._ids == dict(json.loads(state["ids"])) and _same_frame(self._cur, saved))
        if not same:
            raise ResumeError(f"SUMO's replay to traffic step {target} (time {float(state['sumo_time']):.1f} s) "
                              "does not reproduce the checkpoint's traffic (another SUMO version or changed "
                              "route files?): start the run again without --resume")
        self._ids = dict(json.loads(state["ids"]))
        self._veh_len = np.asarray(state["veh_len"]).copy()
        self._det = [tuple(d) for d in json.loads(state["det"])]
        self._pending = {k: tuple(v) for k, v in json.loads(state["pending"]).items()}
        self._on_loop = {k: set(v) for k, v in json.loads(state["on_loop"]).items()}
        self._info = {int(r[0]): (r[1], r[2]) for r in json.loads(state["info"])}
        self._tele, self._coll = int(state["teleports"]), int(state["collisions"])
        self.n_placed = int(state["n_placed"])
        self._prev = frame_of_state(_state.part("prev", state))
        self._cur = saved
        self._show(self._snapshot(saved), shift=False)
        self._interp = None


def _same_frame(a: TrafficFrame | None, b: TrafficFrame | None) -> bool:
    """Two frames hold the same vehicles with the same values, to the bit."""
    if a is None or b is None:
        return a is b
    return a.time == b.time and all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FRAME_FIELDS)
