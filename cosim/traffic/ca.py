"""Cellular-automaton traffic on the roadway-bridge-roadway ring (``traffic.source = "ca"``).

:class:`CATraffic` runs the :mod:`ca_reference` automaton on one ring per lane
and serves :class:`~cosim.traffic.base.TrafficFrame` s at any time, following the
:class:`~cosim.traffic.base.TrafficSource` protocol.

Geometry
    The ring has ``L = round(path.length / cell_length)`` cells (the prototype
    path 75 + 73.7 + 75 = 223.7 m gives 30 cells).  So that the ring closes
    exactly on the path, cells are mapped to metres with
    ``scale = path.length / L`` (7.4567 m for the prototype, not 7.5 m): the
    front bumper of a vehicle whose front is in cell ``x`` is at the front edge
    of that cell, ``s = wrap(-approach + (x + 1) * scale)``.  CA speeds map to
    ``v * scale / 1 s`` (vmax = 4 cells/step is 29.83 m/s on the prototype ring).

Time
    One CA update per 1 s traffic step.  At :meth:`CATraffic.reset` the CA is
    placed at random (exact type counts by the largest-remainder method, speeds
    0) and an internal warm-up of ``warmup_steps`` (default 300) updates is
    discarded; the traffic clock then reads 0.  The automaton runs one update
    ahead of the clock so that the interpolation below is local.

Longitudinal interpolation
    Between updates the unwrapped front position is a cubic Hermite polynomial
    through the CA positions ``X_k`` at the update instants.  The node slope is
    the centred difference limited for monotonicity,
    ``m_k = min((X_{k+1} - X_{k-1}) / 2, 3 min(X_k - X_{k-1}, X_{k+1} - X_k))``,
    so ``alpha, beta = m / (X_{k+1} - X_k)`` stay in ``[0, 3]`` (de Boor-Swartz
    box, sufficient for a monotone cubic): no backward motion, and position and
    speed are continuous (C1) across updates; a vehicle that stands in an
    update has zero speed at both ends of it.  The acceleration is piecewise
    linear (it jumps at updates, as the CA's speed does).  Positions are
    unwrapped across the ring seam, interpolated, and wrapped back with
    :meth:`RoadPath.wrap`.

Lateral motion
    A lane change made in the update from ``k`` to ``k + 1`` starts at ``t_k``;
    ``y`` follows the cubic Hermite from ``(y(t_k), y'(t_k))`` to the new lane
    centre with zero lateral speed after ``lane_change_duration`` (3 s by
    default; the smoothstep ``3u^2 - 2u^3`` when starting at rest), so ``y`` is
    C1 even when a vehicle changes again before it has finished.  ``lane`` is
    the target lane from ``t_k`` on.

Ids are ``0 .. N-1`` in order of creation (the CA never creates or removes a
vehicle); source ids are ``"ca.<id>"``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from ca_reference import CAError, CAModel, CAParams, VehicleType
from cosim.core import state as _state
from cosim.core.errors import ConfigError
from cosim.numerics.hermite import lane_changes
from cosim.road.path import RoadPath
from cosim.traffic.base import TrafficFrame
from cosim.traffic.kinematics import ca_kinematics, ca_kinematics_many
from cosim.vehicles.library import CLASS_ORDER

if TYPE_CHECKING:
    from cosim.scenario.model import Scenario, TrafficConfig

log = logging.getLogger(__name__)

_TOL = 1e-9


def _limited_slope(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Monotone node slope from three consecutive positions [m per step]."""
    d0 = b - a
    d1 = c - b
    return np.minimum(0.5 * (d0 + d1), 3.0 * np.minimum(d0, d1))


class CATraffic:
    """Cellular-automaton traffic source on a periodic roadway-bridge-roadway path.

    The frames' speeds are the interpolation's (C1, monotone): at an update instant a vehicle that stood in
    either neighbouring update has speed 0 there.  So the traffic's measured speeds are the distances moved
    between frames over the time (:data:`interpolated_speeds`, :func:`cosim.traffic.base.measured_speeds`).

    Parameters
    ----------
    path
        The ring geometry (must be periodic, ``path.lanes == traffic.lanes``).
    traffic
        ``[traffic]`` settings: density [veh/km/lane], composition, ``ca`` table.
    seed_or_generator
        An int seed, a ``numpy.random.Generator`` (one integer seed is drawn from
        it at construction, so :meth:`reset` restarts identically) or None.
    warmup_steps
        CA updates discarded at :meth:`reset` (>= 0; default 300).

    Notes
    -----
    The number of vehicles is ``N = round(density * path.length / 1000 * lanes)``
    (22 for the prototype at 33 veh/km/lane, i.e. 32.8 veh/km/lane), split over
    the lanes as evenly as possible.
    """

    traffic_step: float = 1.0
    classes: tuple[str, ...] = CLASS_ORDER

    interpolated_speeds = True
    """The frame speeds are the interpolation's node slopes, not the automaton's speeds (class docstring)."""

    def __init__(
        self,
        path: RoadPath,
        traffic: "TrafficConfig",
        seed_or_generator: int | np.random.Generator | None = None,
        warmup_steps: int = 300,
    ) -> None:
        if not path.periodic:
            raise ConfigError(None, "traffic.boundary", "open", 'the CA runs on a periodic ring: use boundary = "periodic"')
        if path.lanes != traffic.lanes:
            raise ConfigError(None, "traffic.lanes", traffic.lanes, f"the road path has {path.lanes} lanes")
        if abs(traffic.step - 1.0) > 1e-12:
            raise ConfigError(None, "traffic.step", traffic.step, "the CA runs at a 1 s step: set traffic.step = 1.0")
        if traffic.density is None:
            raise ConfigError(None, "traffic.density", None, "the CA ring needs a density [veh/km/lane]")
        if warmup_steps < 0:
            raise ConfigError(None, "warmup_steps", warmup_steps, "must be >= 0")
        self.path = path
        self.traffic = traffic
        ca = traffic.ca
        self.lane_change_duration = float(ca.lane_change_duration)
        self.cells = int(round(path.length / ca.cell_length))
        if self.cells < 2:
            raise ConfigError(None, "traffic.ca.cell_length", ca.cell_length, f"the {path.length} m path has < 2 cells")
        self.scale = path.length / self.cells
        self.class_names = tuple(c for c in CLASS_ORDER if traffic.composition.get(c, 0.0) > 0.0)
        unknown = [c for c in traffic.composition if c not in CLASS_ORDER]
        if unknown:
            raise ConfigError(None, f"traffic.composition.{unknown[0]}", traffic.composition[unknown[0]],
                              f"unknown vehicle class; known: {', '.join(CLASS_ORDER)}")
        types = []
        for c in self.class_names:
            row = ca.types.get(c)
            if row is None:
                raise ConfigError(None, f"traffic.ca.types.{c}", None, "the CA type table has no row for this class")
            types.append(VehicleType(c, row.cells, row.vmax, row.p))
        self._shares = np.array([traffic.composition[c] for c in self.class_names], dtype=float)
        self._codes = np.array([CLASS_ORDER.index(c) for c in self.class_names], dtype=np.int16)
        self.params = CAParams(cells=self.cells, lanes=path.lanes, types=tuple(types), p_change=ca.p_change)
        self.n_total = int(round(traffic.density * path.length / 1000.0 * path.lanes))
        self.warmup_steps = int(warmup_steps)
        if isinstance(seed_or_generator, np.random.Generator):
            self._seed = int(seed_or_generator.integers(0, 2**63 - 1))
        elif seed_or_generator is None:
            self._seed = int(np.random.SeedSequence().entropy % (2**63))
        else:
            self._seed = int(seed_or_generator)
        self.reset()

    @classmethod
    def from_scenario(cls, scenario: "Scenario", rng: int | np.random.Generator | None = None) -> "CATraffic":
        """Build the CA traffic of a :class:`~cosim.config.Scenario` (its road path and ``[traffic]``)."""
        from cosim.scenario.model import road_path

        path = dataclasses.replace(road_path(scenario), periodic=True)
        return cls(path, scenario.traffic, rng)

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Place the vehicles at random, discard the warm-up, set the clock to 0."""
        self.model = CAModel(self.params, np.random.default_rng(self._seed))
        try:
            self.model.init_random(n_total=self.n_total, shares=self._shares)
        except CAError as exc:
            raise ConfigError(None, "traffic.density", self.traffic.density,
                              f"{self.n_total} vehicles do not fit on the CA ring: {exc.message}") from None
        self.model.run(self.warmup_steps, record=False)
        n = self.model.n_vehicles
        self._u = np.zeros((4, n))  # unwrapped front cell at times t-2, t-1, t, t+1
        self._lane = np.zeros((4, n), dtype=np.int16)
        snap = self.model.by_ident()
        self._x0 = snap["x"] - snap["odo"]  # front cell at placement (unwrapped origin)
        self._typ = snap["typ"]
        self._store(3, snap)
        for k in range(3):
            self._shift_and_advance()
        self._step_count = 0
        self._lc_t0 = np.full(n, -math.inf)
        self._lc_y0 = self.path.lane_center(self._lane[1])
        self._lc_vy0 = np.zeros(n)
        self._lc_y1 = self._lc_y0.copy()
        self._prepare_interval()
        self._ids = np.arange(n, dtype=np.int64)
        self._cls = self._codes[self._typ]

    def _store(self, k: int, snap: dict[str, np.ndarray]) -> None:
        self._u[k] = self._x0 + snap["odo"]
        self._lane[k] = snap["lane"]

    def _shift_and_advance(self) -> None:
        self._u[:3] = self._u[1:]
        self._lane[:3] = self._lane[1:]
        self.model.step()
        self._store(3, self.model.by_ident())

    def _prepare_interval(self) -> None:
        """Cubic coefficients on [time - 1, time] and lane changes starting at time - 1."""
        X = self.path.s_min + (self._u + 1.0) * self.scale  # unwrapped front bumper [m]
        p0, p1 = X[1], X[2]
        m0 = _limited_slope(X[0], X[1], X[2])
        m1 = _limited_slope(X[1], X[2], X[3])
        self._c = np.stack([p0, m0, 3.0 * (p1 - p0) - 2.0 * m0 - m1, 2.0 * (p0 - p1) + m0 + m1])
        t_s = self.time - self.traffic_step
        changed = np.flatnonzero(self._lane[2] != self._lane[1])
        if changed.size:
            y, vy = self._lateral(t_s)
            self._lc_t0[changed] = t_s
            self._lc_y0[changed] = y[changed]
            self._lc_vy0[changed] = vy[changed]
            self._lc_y1[changed] = self.path.lane_center(self._lane[2, changed])

    def _lateral(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Lateral position [m] and speed [m/s] of every vehicle at time ``t`` (:func:`cosim.numerics.hermite.lane_change`)."""
        return lane_changes(t, self._lc_t0, self._lc_y0, self._lc_vy0, self._lc_y1, self.lane_change_duration)

    def step(self) -> None:
        """Advance the traffic by one CA update (1 s)."""
        self._shift_and_advance()
        self._step_count += 1
        self._prepare_interval()

    def warm_up(self, n: int) -> None:
        """Advance ``n`` traffic steps (``n`` calls of :meth:`step`)."""
        for _ in range(n):
            self.step()

    @property
    def step_index(self) -> int:
        """CA updates since :meth:`reset` (after its internal warm-up)."""
        return self._step_count

    @property
    def time(self) -> float:
        """Current traffic time [s] (0 after :meth:`reset`, +1 s per :meth:`step`)."""
        return self._step_count * self.traffic_step

    @property
    def current(self) -> TrafficFrame:
        """The frame at the current traffic time (:meth:`frame_at` of :attr:`time`)."""
        return self.frame_at(self.time)

    def frame_at(self, t: float) -> TrafficFrame:
        """The traffic at time ``t`` in ``[time - 1 s, time]`` (cubic interpolation).

        Raises
        ------
        ValueError
            If ``t`` is outside the current traffic step.
        """
        h = self.traffic_step
        t_end = self.time
        if not (t_end - h - _TOL <= t <= t_end + _TOL):
            raise ValueError(f"frame_at({t}): only times in [{t_end - h}, {t_end}] s are available")
        tau = min(max((t - (t_end - h)) / h, 0.0), 1.0)
        out = np.empty((4, self.n_vehicles))  # s, y, speed, acceleration
        ca_kinematics(np.ascontiguousarray(self._c, np.float64), self._lc_t0, self._lc_y0, self._lc_vy0, self._lc_y1,
                      self._ids, float(t), tau, h, float(self.lane_change_duration), float(self.path.s_min),
                      float(self.path.length), out)
        return TrafficFrame(
            time=float(t),
            ids=self._ids,
            cls=self._cls,
            s=out[0],
            y=out[1],
            lane=self._lane[2].copy(),  # frames do not copy; the history buffer is reused
            speed=out[2],
            accel=out[3],
        )

    def kinematics_fn(self, frame: TrafficFrame, rows: np.ndarray,
                      t_last: float) -> "Callable[[float], np.ndarray]":
        """``t -> (3, k)`` position [m], lateral position [m] and speed [m/s] of ``rows`` over the current step.

        The lockstep loop's fast path (:meth:`TrafficSource.kinematics_fn`): the values of
        :meth:`frame_at` (``s``, ``y``, ``speed`` of the rows), with the same arithmetic, by one
        compiled call (:func:`cosim.traffic.kinematics.ca_kinematics`) and no frame.  Valid until the
        next :meth:`step`; the returned array is reused by every call.  Its attribute ``many(times, dest)``
        writes the values at every time of ``times`` (nb,) [s] into ``dest`` (nb, 3, k) in one compiled call
        (:func:`cosim.traffic.kinematics.ca_kinematics_many`, the same arithmetic).

        Parameters
        ----------
        frame
            A :meth:`frame_at` of the current step (the CA's vehicles never change: its rows are the ids).
        rows
            (k,) indices of the vehicles wanted (the order of the frames' ``ids``).
        t_last
            Not needed (no vehicle enters or leaves the ring).
        """
        rows = np.ascontiguousarray(rows, np.int64)
        out = np.empty((3, len(rows)))
        h = self.traffic_step
        t_start = self.time - h
        c = np.ascontiguousarray(self._c, np.float64)
        lc = tuple(np.ascontiguousarray(a, np.float64) for a in (self._lc_t0, self._lc_y0, self._lc_vy0, self._lc_y1))
        D, s_min, plen = float(self.lane_change_duration), float(self.path.s_min), float(self.path.length)
        kin = ca_kinematics

        def fn(t: float) -> np.ndarray:
            tau = min(max((t - t_start) / h, 0.0), 1.0)
            kin(c, lc[0], lc[1], lc[2], lc[3], rows, t, tau, h, D, s_min, plen, out)
            return out

        def many(times: np.ndarray, dest: np.ndarray) -> None:
            ca_kinematics_many(c, lc[0], lc[1], lc[2], lc[3], rows, times, t_start, h, D, s_min, plen, dest)

        fn.many = many  # (nb,) times -> dest (nb, 3, k): fn at each time, one compiled call
        return fn

    def vehicle_info(self) -> dict[int, tuple[str, str]]:
        """``{id: (class name, "ca.<id>")}`` of every vehicle."""
        return {int(i): (CLASS_ORDER[int(c)], f"ca.{int(i)}") for i, c in zip(self._ids, self._cls)}

    def ca_state(self) -> dict[str, np.ndarray]:
        """The CA state at the current time (by id): ``lane``, ``x`` [cell], ``u`` (unwrapped cell)."""
        return {"lane": self._lane[2].copy(), "x": np.mod(self._u[2], self.cells).astype(np.int64), "u": self._u[2].copy()}

    _STATE = ("_u", "_lane", "_x0", "_typ", "_step_count", "_lc_t0", "_lc_y0", "_lc_vy0", "_lc_y1", "_c", "_ids",
              "_cls")
    _MODEL_STATE = ("lane", "x", "v", "typ", "ident", "odo", "step_index", "type_counts0")

    def get_state(self) -> dict:
        """Plain-data state (:mod:`cosim.core.state`): the automaton's lattice (lane, cell, speed, type, id,
        odometer of every vehicle), its step count and random generator (JSON), and this source's history
        of unwrapped cells, lane changes and interpolation coefficients of the current step."""
        out = _state.collect(self, self._STATE)
        m = self.model
        out.update(_state.nest("model", _state.collect(m, self._MODEL_STATE)))
        out["model/rng"] = _state.rng_state(m.rng)
        out["model/last_changes"] = np.array(m.last_changes, np.int64)
        out["model/last_moves0"], out["model/last_moves1"] = (np.array(x) for x in m.last_moves)
        return out

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state` (on a source of the same scenario)."""
        _state.apply(self, state, self._STATE)
        m, ms = self.model, _state.part("model", state)
        _state.apply(m, ms, self._MODEL_STATE)
        _state.set_rng_state(m.rng, ms["rng"])
        m.last_changes = tuple(int(x) for x in np.asarray(ms["last_changes"]).tolist())
        m.last_moves = (np.asarray(ms["last_moves0"]).copy(), np.asarray(ms["last_moves1"]).copy())

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles on the ring."""
        return len(self._ids)

    def incidents(self) -> None:
        """``None``: the automaton has no teleports and no collisions."""

    def vehicle_model_spec(self, vehicle_id: int) -> None:
        """``None``: every CA vehicle has the library model of its class."""

    def close(self) -> None:
        """Nothing to release (kept for the protocol)."""
