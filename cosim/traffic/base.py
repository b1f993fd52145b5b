"""Traffic frames, the road path and the protocol every traffic source follows.

Coordinates: ``s`` is the path position of a vehicle's front bumper [m],
measured from the start of the bridge along the direction of traffic (negative
on the approach road, ``bridge_length .. bridge_length + exit`` on the exit
road).  ``y`` is the lateral position of the vehicle centreline [m] from the
deck centreline, positive to the left of traffic.  Lanes are numbered from 0 at
the right (SUMO's convention); lane centres are at
``(lane - (lanes - 1) / 2) * lane_width``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cosim.road.path import RoadPath
from cosim.vehicles.library import CLASS_ORDER


def _ro(a: np.ndarray, dtype: type) -> np.ndarray:
    """A read-only view of ``a`` as ``dtype`` (copied only when the dtype differs).

    Frames do not copy: a source hands over fresh arrays and never modifies them afterwards.
    """
    view = np.asarray(a, dtype=dtype).view()
    view.setflags(write=False)
    return view


@dataclass(frozen=True)
class TrafficFrame:
    """The traffic at one instant: immutable arrays, one entry per vehicle.

    Attributes
    ----------
    time
        Time of the frame [s] (traffic clock, warm-up included).
    ids
        Vehicle ids (int64, unique over a run; order of first appearance).
    cls
        Vehicle class codes (index into ``classes``).
    s
        Path position of the front bumper from the bridge start [m].
    y
        Lateral position of the vehicle centreline [m], positive to the left.
    lane
        Lane index (0 = rightmost); during a lane change the target lane.
    speed
        Speed along the path [m/s].
    accel
        Acceleration along the path [m/s^2].
    classes
        Names of the class codes.
    """

    time: float
    ids: np.ndarray
    cls: np.ndarray
    s: np.ndarray
    y: np.ndarray
    lane: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    classes: tuple[str, ...] = field(default=CLASS_ORDER)

    def __post_init__(self) -> None:
        n = len(self.ids)
        object.__setattr__(self, "ids", _ro(self.ids, np.int64))
        object.__setattr__(self, "cls", _ro(self.cls, np.int16))
        object.__setattr__(self, "s", _ro(self.s, np.float64))
        object.__setattr__(self, "y", _ro(self.y, np.float64))
        object.__setattr__(self, "lane", _ro(self.lane, np.int16))
        object.__setattr__(self, "speed", _ro(self.speed, np.float64))
        object.__setattr__(self, "accel", _ro(self.accel, np.float64))
        for name in ("cls", "s", "y", "lane", "speed", "accel"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"TrafficFrame.{name} has {len(getattr(self, name))} entries, ids has {n}")

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls, time: float = 0.0) -> "TrafficFrame":
        """A frame with no vehicles."""
        z = np.zeros(0)
        return cls(time, z, z, z, z, z, z, z)

    def class_names(self) -> np.ndarray:
        """Class name of every vehicle (object array)."""
        return np.asarray(self.classes, dtype=object)[self.cls] if len(self) else np.zeros(0, dtype=object)


FRAME_FIELDS = ("ids", "cls", "s", "y", "lane", "speed", "accel")
"""The array fields of a :class:`TrafficFrame` (its state in a checkpoint, with ``time`` and ``classes``)."""


def frame_state(frame: TrafficFrame | None) -> dict[str, Any]:
    """A frame as plain data (``{"none": True}`` for ``None``): its time, class names (JSON) and arrays."""
    if frame is None:
        return {"none": True}
    out: dict[str, Any] = {"none": False, "time": float(frame.time), "classes": json.dumps(list(frame.classes))}
    out.update({f: np.array(getattr(frame, f)) for f in FRAME_FIELDS})
    return out


def frame_of_state(state: dict[str, Any]) -> TrafficFrame | None:
    """The inverse of :func:`frame_state`."""
    if state["none"]:
        return None
    return TrafficFrame(float(state["time"]), *(np.asarray(state[f]) for f in FRAME_FIELDS),
                        classes=tuple(json.loads(state["classes"])))


RING_ROUND_OFF: float = 1.0e-6
"""Largest backward step [m] of a ring vehicle that is round-off (:func:`ring_advance`)."""


def ring_advance(s0: np.ndarray, s1: np.ndarray, length: float) -> np.ndarray:
    """Distance [m] each vehicle moved forward from ``s0`` to ``s1`` on a ring of ``length`` [m].

    Vehicles on a ring only move forward, so a difference below ``-RING_ROUND_OFF`` is a pass of the seam (plus
    ``length``); any forward step shorter than the ring is read right.  (The symmetric wrap to ``[-L/2, L/2)``
    read a step of more than half the ring, a CA car's 30 m in one 1 s update on a 45 m ring, as a step back.)
    """
    ds = np.asarray(s1, float) - np.asarray(s0, float)
    return np.where(ds < -RING_ROUND_OFF, ds + length, ds)


def interval_speeds(f0: TrafficFrame | None, f1: TrafficFrame, path: RoadPath) -> np.ndarray:
    """(n1,) mean speed [m/s] of every vehicle of ``f1`` over the interval since ``f0``: the distance it moved
    (across the ring's seam on a periodic path) over the time between the frames; NaN for a vehicle that is not
    in ``f0``, or for all without ``f0``."""
    out = np.full(len(f1.ids), np.nan)
    dt = f1.time - f0.time if f0 is not None else 0.0
    if f0 is None or not dt > 0.0 or not len(f1.ids):
        return out
    _, i0, i1 = np.intersect1d(f0.ids, f1.ids, assume_unique=True, return_indices=True)
    ds = ring_advance(f0.s[i0], f1.s[i1], path.length) if path.periodic else f1.s[i1] - f0.s[i0]
    out[i1] = ds / dt
    return out


def measured_speeds(source: Any, f0: TrafficFrame | None, f1: TrafficFrame, path: RoadPath) -> np.ndarray:
    """The speeds [m/s] to measure traffic by at frame ``f1``: the frame's own speeds, or, for a source whose
    frame speeds are those of an interpolation (``source.interpolated_speeds``: the CA, whose monotone
    interpolation has zero slope next to any standstill), the mean speeds since ``f0``
    (:func:`interval_speeds`; NaN where unknown)."""
    if getattr(source, "interpolated_speeds", False):
        return interval_speeds(f0, f1, path)
    return np.asarray(f1.speed, float)


KinematicsFn = Callable[[float], np.ndarray]
"""``t -> (3, k)`` front position [m], lateral position [m] and speed [m/s] of ``k`` vehicles at time
``t`` [s] (the output array may be reused by the next call)."""


@dataclass(frozen=True)
class Incidents:
    """Incidents a microscopic traffic simulator counts since :meth:`TrafficSource.reset`.

    Attributes
    ----------
    teleports
        Vehicles the simulator moved (teleported) to resolve a jam.
    collisions
        Collisions it detected.
    """

    teleports: int
    collisions: int


@runtime_checkable
class TrafficSource(Protocol):
    """What the lockstep loop needs from a traffic source.

    The source owns a traffic clock, an integer :attr:`step_index` that :meth:`step` advances by one;
    its time is ``step_index * traffic_step``.  :meth:`frame_at` returns the traffic at any time of
    the current traffic step ``[time - traffic_step, time]`` (interpolated), so the structural
    integrator can sample it at its own, finer step.

    Required: the attributes :attr:`path`, :attr:`traffic_step`, :attr:`classes` and the methods
    :meth:`reset`, :meth:`step`, :meth:`warm_up`, :attr:`step_index`, :attr:`time`,
    :meth:`frame_at`, :attr:`current`, :meth:`vehicle_info` and :meth:`close`.

    Optional capabilities are methods every source has, answering ``None`` when it does not offer
    the capability (or not at this moment):

    * :meth:`kinematics_fn` -- positions of the same vehicles over the rest of a traffic step
      without frames (the fast path of the loop: one compiled call per traffic step);
    * :meth:`incidents` -- teleports and collisions (SUMO);
    * :meth:`vehicle_model_spec` -- an individual vehicle specification instead of the library
      model of the vehicle's class (listed vehicles).

    The properties answer before :meth:`reset` too (``isinstance`` reads them on Python 3.11).
    """

    path: RoadPath
    """The road path (the loop sets the path of its bridge model before :meth:`reset`)."""
    traffic_step: float
    """Length of a traffic step [s]."""
    classes: tuple[str, ...]
    """Names of the class codes of the frames (``TrafficFrame.classes``)."""

    def reset(self) -> None:
        """Start (or restart) the traffic at step 0 (time 0) with the source's seed."""

    def step(self) -> None:
        """Advance the traffic by one traffic step."""

    def warm_up(self, n: int) -> None:
        """Advance ``n`` traffic steps: the same traffic as ``n`` calls of :meth:`step` (a source may
        skip work nobody looks at, e.g. reading the states of the steps before the last two)."""

    @property
    def step_index(self) -> int:
        """Traffic steps since :meth:`reset` (the integer clock)."""

    @property
    def time(self) -> float:
        """Current traffic time [s]: ``step_index * traffic_step``."""

    def frame_at(self, t: float) -> TrafficFrame:
        """The traffic at time ``t`` in ``[time - traffic_step, time]`` [s]."""

    @property
    def current(self) -> TrafficFrame:
        """The traffic at the current traffic step as the source holds it (what is recorded)."""

    def vehicle_info(self) -> dict[int, tuple[str, str]]:
        """``{id: (class name, source id)}`` of every vehicle seen so far."""

    def close(self) -> None:
        """Release the source (SUMO connection, buffers)."""

    def kinematics_fn(self, frame: TrafficFrame, rows: np.ndarray, t_last: float) -> KinematicsFn | None:
        """Positions of the vehicles ``frame.ids[rows]`` up to ``t_last``, without building frames.

        Parameters
        ----------
        frame
            A :meth:`frame_at` of the current traffic step.
        rows
            (k,) int64 rows of ``frame``.
        t_last
            The last time [s] the function will be called at (at most the end of the current traffic
            step, up to the round-off of the caller's ``t0 + k dt``).

        Returns
        -------
        KinematicsFn or None
            ``t -> (3, k)`` with the values ``frame_at(t)`` would give (the same arithmetic), valid
            for ``frame.time <= t <= t_last`` until the source steps; ``None`` when the source offers
            no fast path, or when vehicles enter or leave before ``t_last`` (then the loop takes a
            frame at every structural step).
        """

    def incidents(self) -> Incidents | None:
        """Teleports and collisions since :meth:`reset`; ``None`` for a source without them (a
        cellular automaton or listed vehicles cannot collide or teleport)."""

    def vehicle_model_spec(self, vehicle_id: int) -> Any:
        """What :func:`cosim.vehicles.models.vehicle_model` builds the vehicle's dynamic model from, when
        the vehicle is specified individually (a listed vehicle); ``None``: the library model of its
        class."""
