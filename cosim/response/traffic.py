"""Recording traffic into the results file (``cosim run`` and ``cosim traffic``).

The recorder writes, at every traffic step after the warm-up:

* ``/traffic/trajectories``: time [s] (from the end of the warm-up), vehicle id,
  x = path position of the front bumper [m] from the bridge start, y [m], lane,
  speed [m/s];
* ``/traffic/on_bridge``: the number of vehicles of each class with any part on
  the bridge, and ``/traffic/bridge_mass`` the total mass on the bridge [kg];

and at the end ``/traffic/vehicles`` (id, class, source id, mass, time of
entering and leaving the path).  The traffic summary -- measured statistics
(space-mean speed, density on the path, flow through the bridge start) and,
for a source that counts them (SUMO), ``teleports`` and ``collisions`` -- is
written as attributes of the ``/traffic`` group and logged, the same way by
``cosim run`` and ``cosim traffic``.  Paths, units and dtypes:
:mod:`cosim.io.layout`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from cosim.core import state as _state
from cosim.core.units import HOUR, KMH_PER_MS, PER_KM
from cosim.io import layout as L
from cosim.traffic.base import (
    TrafficFrame,
    TrafficSource,
    frame_of_state,
    frame_state,
    measured_speeds,
    ring_advance,
)
from cosim.vehicles import library

if TYPE_CHECKING:  # the writer (h5py) stays out of the physics packages at run time
    from cosim.io.writer import ResultsWriter

log = logging.getLogger(__name__)


def class_length(name: str) -> float:
    """Length of a vehicle class [m] (0 for the point-like verification models)."""
    return library.traffic_type(name).length if name in library.CLASS_ORDER else 0.0


def class_mass(name: str) -> float:
    """Gross mass of a library class [kg] from its dynamic model (NaN if it has none)."""
    if name not in library.CLASS_ORDER:
        return math.nan
    try:
        from cosim.vehicles.models import vehicle_model

        return float(vehicle_model(name).mass)
    except Exception:  # pragma: no cover - before the dynamic models exist
        return math.nan


def _spec_mass(spec: object) -> float:
    """Gross mass [kg] of an individually specified vehicle: a dynamic model's (a WIM record's), or the model a
    listed entry builds (a library class scaled to its ``weight``; a moving force: ``weight / g``)."""
    from cosim.vehicles.models import VehicleModel, vehicle_model

    return float((spec if isinstance(spec, VehicleModel) else vehicle_model(spec)).mass)


@dataclass
class TrafficStats:
    """Running traffic statistics over the recorded period."""

    lanes: int
    path_length: float
    steps: int = 0
    speed_sum: float = 0.0
    speed_n: int = 0
    count_sum: float = 0.0
    crossings: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    min_count: int = 1 << 30
    max_count: int = 0

    def summary(self, duration: float) -> dict[str, float]:
        """Measured mean speed [m/s] (NaN when no vehicle was on the path: no speed, not 0 m/s), density
        [veh/km/lane] and flow [veh/h/lane]."""
        mean_n = self.count_sum / max(1, self.steps)
        return {
            "measured_mean_speed": self.speed_sum / self.speed_n if self.speed_n else math.nan,
            "measured_density": mean_n / self.lanes / (self.path_length * PER_KM),
            "measured_flow": float(self.crossings.sum()) / self.lanes / max(duration, 1e-12) * HOUR,
            "min_vehicles_on_path": float(self.min_count if self.steps else 0),
            "max_vehicles_on_path": float(self.max_count),
        }


class TrafficRecorder:
    """Streams traffic frames into a :class:`~cosim.io.writer.ResultsWriter`.

    Parameters
    ----------
    writer
        The open results writer.
    source
        The traffic source (for the path and vehicle information).
    t0
        Traffic time of the start of recording [s] (end of the warm-up).
    trajectories
        Store the trajectories table (``output.trajectories``).
    """

    def __init__(self, writer: ResultsWriter, source: TrafficSource, t0: float, trajectories: bool = True) -> None:
        self.writer = writer
        self.source = source
        self.path = source.path
        self.t0 = t0
        self.classes = tuple(source.classes)
        self._len = np.array([class_length(c) for c in self.classes])
        self._mass = np.array([class_mass(c) for c in self.classes])
        self.traj = None
        if trajectories:
            self.traj = writer.table(L.TRAJECTORIES)
        self.time = writer.series(L.TRAFFIC_TIME, ())
        self.on_bridge = writer.series(L.ON_BRIDGE, (len(self.classes),), attrs={"classes": list(self.classes)})
        self.bridge_mass = writer.series(L.BRIDGE_MASS, ())
        self._vehicles = writer.table(L.VEHICLE_TABLE)  # filled at the end (created now: see cosim.io.writer)
        self.t_enter: dict[int, float] = {}
        self.t_exit: dict[int, float] = {}
        self.stats = TrafficStats(lanes=self.path.lanes, path_length=self.path.length,
                                  crossings=np.zeros(self.path.lanes, int))
        self._prev: TrafficFrame | None = None
        self._last_seen_t = 0.0
        self._own: dict[int, tuple[float, float]] = {}  # (length [m], mass [kg]) of every vehicle seen
        self._frame_len = self._frame_mass = np.zeros(0)

    def record(self, frame: TrafficFrame) -> None:
        """Record one frame (at a traffic step)."""
        t = frame.time - self.t0
        n = len(frame)
        if self.traj is not None and n:
            rows = np.empty(n, dtype=self.traj.dtype)
            rows["time"] = t
            rows["vehicle"] = frame.ids
            rows["x"] = frame.s
            rows["y"] = frame.y
            rows["lane"] = frame.lane
            rows["speed"] = frame.speed
            self.traj.append(rows)
        same = self._prev is not None and np.array_equal(frame.ids, self._prev.ids)
        if not same:
            self._frame_len, self._frame_mass = self._own_values(frame)
        length = self._frame_len
        on = (frame.s > 0.0) & (frame.s - length < self.path.bridge)
        counts = np.bincount(frame.cls[on], minlength=len(self.classes)).astype(np.int32) if n else np.zeros(
            len(self.classes), np.int32)
        self.time.append(np.array(t))
        self.on_bridge.append(counts[None])
        self.bridge_mass.append(np.array(np.nansum(self._frame_mass[on]) if on.any() else 0.0))
        if same:  # the same vehicles as at the last record: only the time they were last seen moves on
            self._last_seen_t = t
        else:
            if self._prev is not None:  # settle the last-seen time of the previous set
                for vid in self._prev.ids.tolist():
                    self.t_exit[vid] = self._last_seen_t
            for vid in frame.ids.tolist():
                if vid not in self.t_enter:
                    self.t_enter[vid] = t
                self.t_exit[vid] = t
            self._last_seen_t = t
        st = self.stats
        st.steps += 1
        st.count_sum += n
        st.min_count = min(st.min_count, n)
        st.max_count = max(st.max_count, n)
        v = measured_speeds(self.source, self._prev, frame, self.path)  # (the CA: distance over time)
        known = np.isfinite(v)
        if known.all():
            st.speed_sum += float(v.sum())
            st.speed_n += n
        else:
            st.speed_sum += float(v[known].sum())
            st.speed_n += int(known.sum())
        if self._prev is not None and n:
            self._count_crossings(self._prev, frame)
        self._prev = frame

    def get_state(self) -> dict:
        """Plain-data state (:mod:`cosim.core.state`): entry and last-seen times of every vehicle seen, the
        running statistics, the last recorded frame, the lengths and masses of the vehicles seen."""
        st = self.stats
        out: dict = {}
        out["enter_ids"], out["enter_t"] = _state.int_dict(self.t_enter)
        out["exit_ids"], out["exit_t"] = _state.int_dict(self.t_exit)
        out["own_ids"], out["own_vals"] = _state.int_dict(self._own)
        out["own_vals"] = out["own_vals"].reshape(-1, 2)
        out.update(_state.nest("stats", _state.collect(st, ("steps", "speed_sum", "speed_n", "count_sum", "crossings",
                                                              "min_count", "max_count"))))
        out.update(_state.nest("prev", frame_state(self._prev)))
        out.update(_state.collect(self, ("_last_seen_t", "_frame_len", "_frame_mass")))
        return out

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        self.t_enter = _state.int_dict_of(state["enter_ids"], state["enter_t"])
        self.t_exit = _state.int_dict_of(state["exit_ids"], state["exit_t"])
        self._own = _state.int_dict_of(state["own_ids"], state["own_vals"], tuple)
        _state.apply(self.stats, _state.part("stats", state), ("steps", "speed_sum", "speed_n", "count_sum",
                                                               "crossings", "min_count", "max_count"))
        self._prev = frame_of_state(_state.part("prev", state))
        _state.apply(self, state, ("_last_seen_t", "_frame_len", "_frame_mass"))

    def _own_values(self, frame: TrafficFrame) -> tuple[np.ndarray, np.ndarray]:
        """Length [m] and mass [kg] of every vehicle of ``frame``: its class's, or its own when the source
        models it individually (a site vehicle that is a WIM record: its model's mass, SUMO's length; a listed
        vehicle: the mass of its own model, a library class scaled to its ``weight`` or a moving force's
        ``weight / g``)."""
        from cosim.vehicles.models import VehicleModel

        own_length = getattr(self.source, "vehicle_length", None)
        for vid, c in zip(frame.ids.tolist(), frame.cls.tolist()):
            if vid not in self._own:
                length, mass = float(self._len[c]), float(self._mass[c])
                spec = self.source.vehicle_model_spec(vid)
                if spec is not None:
                    mass = _spec_mass(spec)
                if isinstance(spec, VehicleModel) and own_length is not None:
                    length = float(own_length(vid))
                self._own[vid] = (length, mass)
        if not len(frame):
            return np.zeros(0), np.zeros(0)
        vals = np.array([self._own[v] for v in frame.ids.tolist()])
        return vals[:, 0], vals[:, 1]

    def _count_crossings(self, f0: TrafficFrame, f1: TrafficFrame) -> None:
        if np.array_equal(f0.ids, f1.ids):
            i0 = i1 = slice(None)
        else:
            _, i0, i1 = np.intersect1d(f0.ids, f1.ids, assume_unique=True, return_indices=True)
        s0, s1 = f0.s[i0], f1.s[i1]
        if self.path.periodic:
            s1 = s0 + ring_advance(s0, s1, self.path.length)
            # a crossing of s = 0 (the bridge start) or of s = -L (its image one lap earlier)
            crossed = ((s0 < 0.0) & (s1 >= 0.0)) | ((s0 < self.path.length) & (s1 >= self.path.length))
        else:
            crossed = (s0 < 0.0) & (s1 >= 0.0)
        lanes = f1.lane[i1][crossed]
        self.stats.crossings += np.bincount(lanes, minlength=self.path.lanes)[: self.path.lanes]

    def finish(self, duration: float) -> dict[str, float]:
        """Write the vehicles table and the traffic summary; return the summary.

        The summary: the measured statistics of :meth:`TrafficStats.summary` and, when the source
        counts them (:meth:`TrafficSource.incidents`), ``teleports`` and ``collisions`` since the
        source's reset (warm-up included).
        """
        if self._prev is not None:
            for vid in self._prev.ids.tolist():
                self.t_exit[vid] = self._last_seen_t
        info = self.source.vehicle_info()
        ids = sorted(info)
        rows = np.empty(len(ids), dtype=L.VEHICLE_TABLE.column_dtype())
        for i, vid in enumerate(ids):
            cname, sid = info[vid]
            if vid in self._own:
                mass = self._own[vid][1]
            else:  # never recorded (a listed vehicle entering after the run): its own model's mass all the same
                spec = self.source.vehicle_model_spec(vid)
                mass = self._mass[self.classes.index(cname)] if spec is None else _spec_mass(spec)
            rows[i] = (vid, cname.encode(), sid.encode(), mass, self.t_enter.get(vid, math.nan), self._exit_time(vid))
        self._vehicles.append(rows)
        summary: dict[str, float] = dict(self.stats.summary(duration))
        incidents = self.source.incidents()
        if incidents is not None:
            summary["teleports"] = incidents.teleports
            summary["collisions"] = incidents.collisions
        self.writer.set_attrs(L.TRAFFIC, **summary, lanes=self.path.lanes, periodic=self.path.periodic,
                              approach=self.path.approach, bridge=self.path.bridge, exit=self.path.exit,
                              lane_width=self.path.lane_width, classes=list(self.classes),
                              class_lengths=self._len, crossings_per_lane=self.stats.crossings)
        v = summary["measured_mean_speed"]
        log.info(
            "traffic: %s, density %.2f veh/km/lane, flow %.0f veh/h/lane%s",
            f"mean speed {v:.2f} m/s ({v * KMH_PER_MS:.1f} km/h)" if math.isfinite(v) else
            "no vehicle on the road in the recorded time (no mean speed)", summary["measured_density"],
            summary["measured_flow"],
            "" if incidents is None else f", {incidents.teleports} teleports, {incidents.collisions} collisions",
        )
        return summary

    def _exit_time(self, vid: int) -> float:
        """Time the vehicle was last seen on the path, NaN if it was still on it at the end (in the
        last record: the same float, no tolerance)."""
        last = self.t_exit.get(vid)
        if last is None or self.path.periodic:
            return math.nan
        return last if last < self._last_seen_t else math.nan
