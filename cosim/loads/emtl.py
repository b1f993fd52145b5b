"""Equivalent moving traffic load (EMTL, report 2.5) at the deck nodes and streamed cycle counting.

EMTL
----
Every wheel's equivalent load P (tyre force including its static share, positive downward,
Eq. 10-11; ``StepResult.deck_force`` of :mod:`cosim.coupling.integrator`) is distributed to the four nodes of
the deck element under it by bilinear weights (longitudinal x lateral, as
:meth:`DeckMesh.bilinear_weights`; :class:`GridDistributor` on the structured grid,
:func:`cosim.numerics.grid.grid_distribute`).
The EMTL of a node is the sum over all wheels, **negative downward** (report Table 4.2).

Streamed counting (memory bounded over any duration)
----------------------------------------------------
:class:`StreamingRainflow`
    Per node, turning points are extracted on the fly with a hysteresis gate g [N]: the running
    extreme of the current excursion becomes a turning point once the load has moved back from it by
    more than g (g = 0: every strict reversal; plateaus are merged); the first sample is a turning point.
    Each turning point goes onto the node's stack and is counted by the ASTM E1049-85 rainflow rule
    (5.4.4, the three-point rule with the starting-point half cycle); cycles are accumulated at once
    into the normalised Miner sum ``Z = sum n_i (range_i / P_ref)^(1/C1)`` (n_i = 1 for a full cycle,
    0.5 for a half cycle), optionally into range histograms.  At read-out the running extreme is taken
    as the last point and the residue on the stack counts as half cycles (as the ``rainflow`` package
    does), without changing the state, so counting can go on.  With g = 0 the result equals
    ``rainflow.extract_cycles`` on the whole history (tested to round-off); with g > 0 it lies
    between the package's sum over its cycles of range > g and its sum over all cycles (tested), and
    wiggles smaller than g (round-off) no longer create cycles.
:class:`PassageCounter`
    One cycle per wheel passage (Matsui's tests counted passages): an *excursion* is a maximal run of
    samples with |EMTL| > threshold; it counts as one cycle of load P = max |EMTL| over the run when
    the load comes back to within the threshold of zero.  Wheels whose node influence zones overlap
    (tandem axles closer than two element lengths) make one excursion.  A run still open at read-out
    counts as half a cycle.

Both work on all nodes at once, one compiled call per step (:mod:`cosim.loads.counting_kernel`): one
loop over the nodes does the turning-point detection, the stack rule and the passage counting, and
cycles are counted when they close; on the structured deck grid :meth:`EMTLAccumulator.add` is a
single call (distribution, envelope, both counters; nodes whose load stays exactly 0 are skipped).
The batched numpy counters and distribution of ``tests/reference/`` are the test oracles.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cosim import numerics
from cosim.core import state as _state
from cosim.loads import counting_kernel as _kf
from cosim.loads.counting import P_REF, CountingState, PassageCounter, StreamingRainflow
from cosim.numerics.grid import grid_distribute

_NO_SPEED = np.zeros(0)
_NO_SLOT = np.zeros(0, np.int64)
_NO_LAST = (_NO_SPEED, _NO_SPEED, _NO_SPEED, _NO_SPEED, _NO_SLOT)
_LAST_NAMES = ("last_x", "last_y", "last_P", "last_speed", "last_slot")


class GridDistributor:
    """Bilinear distribution of point loads to the nodes of a structured deck grid.

    Node (row j, column i) receives ``P (1 - fx)(1 - fy)``, (j, i+1) ``P fx (1 - fy)``, (j+1, i)
    ``P (1 - fx) fy`` and (j+1, i+1) ``P fx fy`` with fx, fy in [0, 1] the position inside the
    element (:func:`cosim.numerics.grid.grid_distribute`; the same node loads as summing
    ``DeckMesh.bilinear_weights``, to round-off).  Points off the deck (outside [grid_x[0],
    grid_x[-1]] x [grid_y[0], grid_y[-1]]) load nothing; a point within round-off (~1e-14 m) outside
    an edge may count as on it.

    Parameters
    ----------
    mesh
        A structured :class:`~cosim.bridge.deck.DeckMesh` (node index = row * nc + column).
    """

    def __init__(self, mesh) -> None:
        self._gx = np.ascontiguousarray(mesh.grid_x, dtype=float)
        self._gy = np.ascontiguousarray(mesh.grid_y, dtype=float)
        self.n = int(self._gx.size * self._gy.size)

    def __call__(self, x: np.ndarray, y: np.ndarray, P: np.ndarray, sign: float = 1.0) -> np.ndarray:
        """Node loads (N,) [N] (``sign`` times the sign of P) of point loads P (p,) [N] at (x, y) (p,) [m]."""
        out = np.empty(self.n)
        grid_distribute(np.ascontiguousarray(x, dtype=float).ravel(), np.ascontiguousarray(y, dtype=float).ravel(),
                        np.ascontiguousarray(P, dtype=float).ravel(), self._gx, self._gy, float(sign), out)
        return out


class EMTLAccumulator:
    """EMTL at every deck node, its envelope and streamed fatigue counting.

    Parameters
    ----------
    mesh
        The deck mesh (:class:`cosim.bridge.deck.DeckMesh`), N nodes.
    selected
        0-based node indices whose values the caller records as histories (``selected_loads``).
    C1
        S-N exponent of the Miner sums, cycles weigh (range / P_ref)^(1/C1) (Matsui's dry slab: 0.0784).
    gate
        Rainflow hysteresis gate [N] (:class:`~cosim.loads.counting.StreamingRainflow`).
    passage_threshold
        Passage counting threshold [N] (:class:`~cosim.loads.counting.PassageCounter`).
    rainflow, passage
        Which counters to run.
    bins
        Optional range / peak bin edges [N] for the counters' histograms.
    P_ref
        Normalising load of the Miner sums [N].
    dt, t0
        Used for the time of a step when :meth:`add` gets no ``t``: the k-th call (k = 1, 2, ...)
        is at t0 + k dt [s].

    The compiled :func:`cosim.loads.counting_kernel.emtl_step` does the whole :meth:`add`
    (distribution, envelope, both counters) in one call on one :class:`~cosim.loads.counting.CountingState`.
    """

    def __init__(self, mesh, selected: np.ndarray | Sequence[int] | None = None, *,
                 C1: float = 0.0784, gate: float = 1.0, passage_threshold: float = 1.0,
                 rainflow: bool = True, passage: bool = True,
                 bins: np.ndarray | None = None, P_ref: float = P_REF, dt: float | None = None,
                 t0: float = 0.0) -> None:
        numerics.check_backend()
        self.mesh = mesh
        self.n = int(mesh.node_ids.size)
        if not (hasattr(mesh, "grid_x") and self.n == mesh.grid_x.size * mesh.grid_y.size):
            raise ValueError("EMTLAccumulator needs a structured deck mesh (grid_x x grid_y nodes)")
        self._grid = GridDistributor(mesh)
        self._gx, self._gy = self._grid._gx, self._grid._gy
        self._x0 = float(mesh.grid_x[0])
        self._y_mid = 0.5 * float(mesh.grid_y[0] + mesh.grid_y[-1])
        self.selected = np.asarray([] if selected is None else selected, dtype=np.intp)
        self._selected64 = self.selected.astype(np.int64)
        if self.selected.size and (self.selected.min() < 0 or self.selected.max() >= self.n):
            raise IndexError(f"selected node indices must be in [0, {self.n})")
        self.C1, self.gate, self.passage_threshold = float(C1), float(gate), float(passage_threshold)
        self.P_ref = float(P_ref)
        # one packed state for the envelope and both counters (one kernel call per step)
        self.state = CountingState(self.n, self.C1, self.P_ref, bins)
        self.state.enable(_kf.INFO_DO_ENV)
        self.rainflow = (StreamingRainflow(self.n, self.C1, self.gate, P_ref, bins, state=self.state)
                         if rainflow else None)
        self.passage = (PassageCounter(self.n, self.C1, self.passage_threshold, P_ref, bins, state=self.state)
                        if passage else None)
        self.dt = dt
        self.t0 = float(t0)
        self.n_steps = 0
        self.loads = np.zeros(self.n)
        self._last = _NO_LAST  # x, y, P, speed, slot of the wheels at the last step (with speeds)

    @property
    def emtl_min(self) -> np.ndarray:
        """Most negative (downward) EMTL of every node so far (N,) [N] (+inf before the first step; a view)."""
        return self.state.F[_kf.F_EMIN]

    @property
    def emtl_min_time(self) -> np.ndarray:
        """Time of :attr:`emtl_min` (N,) [s] (NaN before it is set; a view)."""
        return self.state.F[_kf.F_EMIN_T]

    def get_state(self) -> dict:
        """Plain-data state (:mod:`cosim.core.state`): steps counted, the loads of the last step, the shared
        counting state (envelope, rainflow stacks, Miner sums, histograms) and the counters' tallies."""
        out = {"n_steps": self.n_steps, "loads": self.loads.copy()}
        for name, arr in zip(_LAST_NAMES, self._last):
            out[name] = arr.copy()
        out.update(_state.nest("counting", self.state.get_state()))
        if self.rainflow is not None:
            out["rainflow/n_samples"], out["rainflow/n_turning_points"] = (self.rainflow.n_samples,
                                                                           self.rainflow.n_turning_points)
        if self.passage is not None:
            out["passage/n_samples"] = self.passage.n_samples
        return out

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        self.n_steps = int(state["n_steps"])
        self.loads = np.asarray(state["loads"]).copy()
        self._last = tuple(np.asarray(state.get(name, empty), empty.dtype).copy()
                           for name, empty in zip(_LAST_NAMES, _NO_LAST))
        self.state.set_state(_state.part("counting", state))
        if self.rainflow is not None:
            self.rainflow.n_samples = int(state["rainflow/n_samples"])
            self.rainflow.n_turning_points = int(state["rainflow/n_turning_points"])
        if self.passage is not None:
            self.passage.n_samples = int(state["passage/n_samples"])

    def distribute(self, x: np.ndarray, y: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Node loads (N,) [N], negative downward, of wheel loads P (p,) [N, + down] at deck (x, y) [m].

        Points off the deck load nothing.
        """
        P = np.asarray(P, dtype=float).ravel()
        if P.size == 0:
            return np.zeros(self.n)
        return self._grid(x, y, P, -1.0)

    def add(self, x: np.ndarray, y: np.ndarray, P: np.ndarray, t: float | None = None) -> np.ndarray:
        """Accumulate one step.

        Parameters
        ----------
        x, y
            Deck-plan coordinates of the wheels (p,) [m] (``grid_x[0] + s``, ``mid(grid_y) + y``).
        P
            Equivalent wheel loads (p,) [N], positive downward (tyre force including the static share).
        t
            Time of the step [s] (for the envelope); default t0 + k dt (k-th call), or k without dt.

        Returns
        -------
        loads (N,) [N]: EMTL of every node, negative downward (also kept as ``self.loads``).
        """
        if t is None:
            t = self.t0 + (self.n_steps + 1) * (self.dt if self.dt is not None else 1.0)
        if type(x) is not np.ndarray or x.ndim != 1:
            x = np.asarray(x, dtype=float).ravel()
        if type(y) is not np.ndarray or y.ndim != 1:
            y = np.asarray(y, dtype=float).ravel()
        if type(P) is not np.ndarray or P.ndim != 1:
            P = np.asarray(P, dtype=float).ravel()
        loads = np.empty(self.n)
        r = _kf.emtl_step(x, y, P, float(t), self._gx, self._gy, loads, *self.state.kargs)
        self._book(r)
        self.loads = loads
        return loads

    def add_step(self, result, t: float | None = None) -> np.ndarray:
        """:meth:`add` for a :class:`cosim.coupling.integrator.StepResult` (path s and lateral y of the deck
        contacts, placed on the deck as x = grid_x[0] + s, y = mid(grid_y) + y, as
        :class:`cosim.coupling.contact.DeckContact`)."""
        x, y, P = wheel_loads(result, self._x0, self._y_mid)
        return self.add(x, y, P, t)

    def add_block(self, res, times: np.ndarray, speed: np.ndarray | None = None,
                  dt: float | None = None) -> np.ndarray:
        """:meth:`add_step` for every step of a :class:`cosim.coupling.integrator.BlockResult`.

        Parameters
        ----------
        res
            The block (its ``deck_s``, ``deck_y``, ``deck_force`` and ``offsets``).
        times
            (nb,) time of each step [s].
        speed, dt
            With the speed of every wheel of the block (``(P,)`` [m/s], as ``res.deck_s``) and the structural
            step [s], every node is also sampled where a wheel crosses its grid column inside a step (the
            peak of its share: :func:`cosim.loads.counting_kernel.emtl_block`), for the envelope and the
            counters; without them the nodes are sampled at the steps only.

        Returns
        -------
        (nb, n_sel) EMTL of the selected nodes after each step [N], negative downward (at the steps).
        """
        nb = len(times)
        out = np.empty((nb, len(self.selected)))
        if nb == 0:
            return out
        x = np.asarray(res.deck_s, dtype=float) + self._x0  # as wheel_loads(), for all steps at once
        y = np.asarray(res.deck_y, dtype=float) + self._y_mid
        P = np.ascontiguousarray(res.deck_force, dtype=float)
        offsets = np.ascontiguousarray(res.offsets[: nb + 1], dtype=np.int64)
        times = np.ascontiguousarray(times, dtype=float)
        counts = np.zeros(nb, np.int64)
        loads = np.array(self.loads, dtype=float)  # the last step's loads (the crossings interpolate from them)
        vel = _NO_SPEED if speed is None else np.ascontiguousarray(speed, dtype=float)
        if vel.size and vel.shape != P.shape:
            raise ValueError(f"speed has shape {vel.shape}, the block's wheel loads {P.shape}")
        h = float(dt if dt is not None else (self.dt or 0.0))
        if vel.size and not h > 0.0:
            raise ValueError("crossing samples need the structural step dt > 0")
        slot = (np.ascontiguousarray(res.deck_vehicle, dtype=np.int64) if vel.size else _NO_SLOT)
        has_prev = self.n_steps > 0
        px, py, pP, pv, ps = self._last
        b = 0
        while b < nb:  # one compiled call, or a few when the rainflow stack must grow in between
            b1 = _kf.emtl_block(x, y, P, offsets, times, b, self._selected64, out, self._gx, self._gy, loads,
                                *self.state.kargs, counts, vel, slot, h, has_prev, px, py, pP, pv, ps)
            self._book_many(counts[b:b1])
            b = b1
        self.loads = loads
        i0, i1 = int(offsets[nb - 1]), int(offsets[nb])  # the last step's wheels (for the next block's exits)
        self._last = ((x[i0:i1].copy(), y[i0:i1].copy(), P[i0:i1].copy(), vel[i0:i1].copy(), slot[i0:i1].copy())
                      if vel.size else _NO_LAST)
        return out

    def _book_many(self, rs: np.ndarray) -> None:
        """:meth:`_book` of several kernel steps at once (the same tallies; a stack growth per negative value)."""
        n = len(rs)
        n_neg = int((rs < 0).sum()) if n and rs.min() < 0 else 0  # (a stack growth: rare)
        self.n_steps += n
        if self.rainflow is not None:
            rf = self.rainflow
            rf.n_samples += n
            rf.n_turning_points += int(np.where(rs < 0, -rs - 1, rs).sum() if n_neg else rs.sum())
            for _ in range(n_neg):
                rf.state.grow()
        else:
            for _ in range(n_neg):
                self.state.grow()
        if self.passage is not None:
            self.passage.n_samples += n

    def _book(self, r: int) -> None:
        """Book one kernel step (its return value ``r``) in the counters' tallies."""
        self.n_steps += 1
        if self.rainflow is not None:
            self.rainflow.counted(r)
        elif r < 0:
            self.state.grow()
        if self.passage is not None:
            self.passage.n_samples += 1

    @property
    def selected_loads(self) -> np.ndarray:
        """EMTL of the selected nodes at the last step (n_sel,) [N]."""
        return self.loads[self.selected]

    def miner_sums(self) -> dict[str, np.ndarray]:
        """{"rainflow": Z (N,), "passage": Z (N,)} for the counters that run (see :class:`StreamingRainflow`)."""
        out = {}
        if self.rainflow is not None:
            out["rainflow"] = self.rainflow.miner_sum()
        if self.passage is not None:
            out["passage"] = self.passage.miner_sum()
        return out

    @property
    def duration(self) -> float:
        """Duration represented by the accumulated steps, n_steps * dt [s] (NaN without dt)."""
        return self.n_steps * self.dt if self.dt is not None else float("nan")


def wheel_loads(result, x0: float, y_mid: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deck-plan positions and loads of the vertical contacts on the deck at one step.

    Parameters
    ----------
    result
        A :class:`cosim.coupling.integrator.StepResult` (``deck_s``, ``deck_y`` [m], ``deck_force`` [N, + down]).
    x0, y_mid
        ``DeckContact.x0`` (= grid_x[0]) and ``DeckContact.y_mid`` (= mid(grid_y)) [m].

    Returns
    -------
    x = x0 + s, y = y_mid + y (p,) [m] and P (p,) [N, + down].
    """
    s = np.asarray(result.deck_s, dtype=float)
    return s + x0, np.asarray(result.deck_y, dtype=float) + y_mid, np.asarray(result.deck_force, dtype=float)
