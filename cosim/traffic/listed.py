"""Explicitly listed vehicles at constant speed (``traffic.source = "listed"``).

For verification and simple studies: every ``[[traffic.vehicles]]`` entry is one
vehicle whose front axle is at ``position`` [m from the bridge start] at time
``enter`` [s] after the start of the recorded run (the end of ``run.warmup``: a
listed vehicle never crosses the bridge unseen during a warm-up) and which moves
at constant ``speed`` [m/s] in its lane (plus ``offset`` to the left).  The vehicle exists from ``enter`` until its rear has
left the exit road.  Positions are exact at any time (no interpolation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.vehicles.models import VERIFICATION_MODELS
from cosim.scenario.model import ListedVehicle, Scenario
from cosim.road.path import RoadPath
from cosim.traffic.base import KinematicsFn, TrafficFrame
from cosim.vehicles.library import CLASS_ORDER

LISTED_CLASSES: tuple[str, ...] = CLASS_ORDER + VERIFICATION_MODELS
"""Class names of listed vehicles: the library classes and the verification models."""


def _front_overhang(model: str) -> tuple[float, float]:
    """(front bumper to front axle [m], vehicle length [m]) of a listed model."""
    if model in VERIFICATION_MODELS:
        return 0.0, 0.0
    from cosim.vehicles.models import vehicle_model

    vm = vehicle_model(model)
    return float(np.min(vm.wheel_x)), float(vm.length)


def first_overlap(vehicles: tuple[ListedVehicle, ...], path: RoadPath,
                  t_end: float) -> tuple[int, int, float, float] | None:
    """The first two listed vehicles whose bodies overlap while both are on the path before ``t_end``:
    ``(i, j, t, s)`` with the time [s from the start of the recorded run] and the front position of ``i`` [m],
    or None.

    Listed vehicles do not interact (each keeps its speed), so a faster one behind a slower one in the same lane
    drives through it, and two given the same place are stacked.  Vehicle ``k`` covers ``[f_k - L_k, f_k]``
    (front bumper ``f_k(t)``, linear in t, and length ``L_k``) from ``enter_k`` until its rear leaves the path;
    two of them in the same lane (centre lines closer than the path's lane width) overlap when ``-L_j < f_i - f_j < L_i``
    at some time both exist.  Point loads (``moving_force``, ``sprung_mass``: no length) have no body and are not
    checked.
    """
    geo = [_front_overhang(v.model) for v in vehicles]
    out = None
    for i, vi in enumerate(vehicles):
        for j in range(i + 1, len(vehicles)):
            vj = vehicles[j]
            Li, Lj = geo[i][1], geo[j][1]
            if Li <= 0.0 or Lj <= 0.0:
                continue
            yi, yj = float(path.lane_center(vi.lane)) + vi.offset, float(path.lane_center(vj.lane)) + vj.offset
            if abs(yi - yj) >= path.lane_width - 1e-9:
                continue

            def front(v, g, t):
                return v.position + g[0] + v.speed * (t - v.enter)

            def leaves(v, g):  # the rear past the path's end
                return v.enter + (path.s_max + g[1] - v.position - g[0]) / v.speed if v.speed > 0 else np.inf

            ta = max(vi.enter, vj.enter)
            tb = min(t_end, leaves(vi, geo[i]), leaves(vj, geo[j]))
            if tb < ta:
                continue
            da = front(vi, geo[i], ta) - front(vj, geo[j], ta)
            db = front(vi, geo[i], tb) - front(vj, geo[j], tb)
            lo, hi = -Lj + 1e-9, Li - 1e-9
            if max(da, db) <= lo or min(da, db) >= hi:
                continue
            # the first time the gap d(t) is inside (lo, hi): d linear from da at ta to db at tb
            if lo < da < hi or da == db:
                t = ta
            else:
                edge = lo if da <= lo else hi
                t = ta + (edge - da) / (db - da) * (tb - ta)
            if out is None or t < out[2]:
                out = (i, j, float(t), float(front(vi, geo[i], t)))
    return out


def _axles_behind_front(model: str) -> np.ndarray:
    """Distances of a listed model's axles behind its front axle [m] (0 for a point load)."""
    if model in VERIFICATION_MODELS:
        return np.zeros(1)
    from cosim.vehicles.models import vehicle_model

    wx = np.unique(np.round(np.asarray(vehicle_model(model).wheel_x, float), 9))
    return wx - wx[0]


def first_entry_on_deck(vehicles: tuple[ListedVehicle, ...], path: RoadPath,
                        t_end: float) -> tuple[int, float, list[float]] | None:
    """The first listed vehicle that appears after the start (``0 < enter < t_end``) with an axle on the deck:
    ``(i, enter, x)`` with the positions of its axles on the deck [m from the bridge start], or None.

    The bridge and the vehicles present at the start begin at static equilibrium; a vehicle appearing later
    is placed at its own static equilibrium on a bridge that does not yet carry it, so an axle that appears
    on the deck (``0 < x < path.bridge``; on a support it loads nothing) is a load applied at once: a step
    load, which an undamped bridge answers with up to twice its static response.
    """
    out = None
    for i, v in enumerate(vehicles):
        if not 0.0 < v.enter < t_end:
            continue
        x = v.position - _axles_behind_front(v.model)
        on = x[(x > 0.0) & (x < path.bridge)]
        if len(on) and (out is None or v.enter < out[1]):
            out = (i, float(v.enter), [float(a) for a in on])
    return out


@dataclass
class ListedTraffic:
    """A :class:`~cosim.traffic.base.TrafficSource` of explicitly listed vehicles.

    Parameters
    ----------
    path
        The (open) road path.
    vehicles
        The listed vehicles.
    traffic_step
        Step of :meth:`step` [s] (positions are exact in between).
    t_start
        Traffic time of the start of the recorded run (the warm-up) [s]: ``enter`` counts from it.
    """

    path: RoadPath
    vehicles: tuple[ListedVehicle, ...]
    traffic_step: float = 0.1
    t_start: float = 0.0

    def __post_init__(self) -> None:
        self.classes = LISTED_CLASSES
        geo = [_front_overhang(v.model) for v in self.vehicles]
        self._overhang = np.array([g[0] for g in geo])
        self._length = np.array([g[1] for g in geo])
        self._pos = np.array([v.position for v in self.vehicles])
        self._speed = np.array([v.speed for v in self.vehicles])
        self._enter = np.array([v.enter for v in self.vehicles]) + self.t_start
        self._cls = np.array([self.classes.index(v.model) for v in self.vehicles], dtype=np.int16)
        self._lane = np.array([v.lane for v in self.vehicles], dtype=np.int16)
        self._y = self.path.lane_center(self._lane) + np.array([v.offset for v in self.vehicles])
        self._k = 0

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> "ListedTraffic":
        """The listed vehicles of a scenario on its open path."""
        from cosim.scenario.model import road_path

        return cls(road_path(scenario), scenario.traffic.vehicles, scenario.traffic.step, scenario.run.warmup)

    def reset(self) -> None:
        """Back to time 0."""
        self._k = 0

    def step(self) -> None:
        """Advance the clock by one traffic step."""
        self._k += 1

    def warm_up(self, n: int) -> None:
        """Advance the clock by ``n`` traffic steps."""
        self._k += n

    @property
    def step_index(self) -> int:
        """Traffic steps since :meth:`reset`."""
        return self._k

    @property
    def time(self) -> float:
        """Current traffic time [s] (``step_index * traffic_step``)."""
        return self._k * self.traffic_step

    def frame_at(self, t: float) -> TrafficFrame:
        """Exact positions at time ``t`` [s] (ids: the indices of the listed vehicles)."""
        s, idx = self._state(t)
        zeros = np.zeros(len(idx))
        return TrafficFrame(t, idx, self._cls[idx], s[idx], self._y[idx], self._lane[idx], self._speed[idx], zeros,
                            self.classes)

    def _state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Front positions [m] of all listed vehicles at ``t`` and the indices of those on the path."""
        s = self._pos + self._overhang + self._speed * (t - self._enter)
        return s, np.flatnonzero((t >= self._enter - 1e-12) & (s - self._length <= self.path.s_max))

    def kinematics_fn(self, frame: TrafficFrame, rows: np.ndarray, t_last: float) -> KinematicsFn | None:
        """``t -> (3, k)`` position [m], lateral position [m] and speed [m/s] of ``frame.ids[rows]`` up to ``t_last``.

        The lockstep loop's fast path (:meth:`TrafficSource.kinematics_fn`): the values are those of
        :meth:`frame_at` (same arithmetic).  ``None`` when the vehicles on the path at ``t_last`` are
        not those of ``frame`` (a vehicle enters or leaves: then the loop takes a frame at every
        structural step, so vehicles enter at their exact step; a vehicle enters once and leaves
        once, so the same vehicles at both ends are the same vehicles throughout).  The returned
        array is reused by every call.
        """
        idx = np.asarray(frame.ids, np.intp)
        if not np.array_equal(self._state(t_last)[1], idx):
            return None
        sel = idx[np.asarray(rows, np.intp)]
        base = self._pos[sel] + self._overhang[sel]
        speed, enter, y = self._speed[sel], self._enter[sel], self._y[sel]
        out = np.empty((3, len(sel)))
        out[1], out[2] = y, speed

        def fn(t: float) -> np.ndarray:
            out[0] = base + speed * (t - enter)
            return out

        return fn

    @property
    def current(self) -> TrafficFrame:
        """The frame at the current traffic time."""
        return self.frame_at(self.time)

    def vehicle_info(self) -> dict[int, tuple[str, str]]:
        """``{id: (model, "listed.<i>")}``."""
        return {i: (v.model, f"listed.{i}") for i, v in enumerate(self.vehicles)}

    def incidents(self) -> None:
        """``None``: listed vehicles neither teleport nor collide."""

    def vehicle_model_spec(self, vehicle_id: int) -> ListedVehicle:
        """The scenario entry of a listed vehicle (model, weight, stiffness, ...): every listed vehicle
        gets its own dynamic model."""
        return self.vehicles[vehicle_id]

    def get_state(self) -> dict:
        """Plain-data state: the traffic step count (which vehicles have entered and left follows from it:
        positions are exact functions of time)."""
        return {"k": self._k}

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        self._k = int(state["k"])

    def close(self) -> None:
        """Nothing to release."""
