"""Streamed cycle counting of load histories: rainflow (ASTM E1049-85) and passages.

Both counters work on all nodes at once, one compiled call per sample
(:func:`cosim.loads.counting_kernel.counters_step`); cycles are accumulated as they close.  Their
state lives in a :class:`CountingState` (float, bool and int rows of all nodes), which the
accumulator of :mod:`cosim.loads.emtl` shares between the envelope and both counters so that a step
is a single call.  The read-out (:meth:`StreamingRainflow.miner_sum` ...) does not change the state:
the rule is applied to a copy (:func:`cosim.loads.counting_kernel.rainflow_residue`), so counting
can go on.  See :mod:`cosim.loads.emtl` for the definitions of the two counts.
"""

from __future__ import annotations

import numpy as np

from cosim.core import state as _state
from cosim.loads import counting_kernel as _kf

P_REF = 1.0e5
"""Default normalising load of the Miner sums [N]."""


def _accumulate(Z: np.ndarray, count: np.ndarray, hist: np.ndarray | None, bins: np.ndarray | None,
                nodes: np.ndarray, ranges: np.ndarray, weights: np.ndarray, m: float, P_ref: float) -> None:
    """Add cycles ``weights * (ranges / P_ref)^m`` at ``nodes`` (repeats allowed, in order) to the read-out sums."""
    if nodes.size == 0:
        return
    np.add.at(Z, nodes, weights * (ranges / P_ref) ** m)
    np.add.at(count, nodes, weights)
    if hist is not None:
        np.add.at(hist, (nodes, np.searchsorted(bins, ranges, side="right")), weights)


class CountingState:
    """Packed state of the compiled counting of ``n`` nodes (:func:`cosim.loads.counting_kernel.counters_step`).

    The envelope of an accumulator and the counters attached to the state read and write its rows
    (views); ``kargs`` are the kernel arguments after ``(loads, t)``.  The counters sharing a state
    share its Miner exponent ``m = 1 / C1``, normalising load and histogram bins.

    Parameters
    ----------
    n
        Number of nodes.
    C1
        S-N exponent: cycles weigh (range / P_ref)^(1/C1).
    P_ref
        Normalising load [N].
    bins
        Optional increasing bin edges [N] of the counters' histograms.
    """

    def __init__(self, n: int, C1: float, P_ref: float, bins: np.ndarray | None) -> None:
        kf = _kf
        self.n = int(n)
        self.m = 1.0 / float(C1)
        self.P_ref = float(P_ref)
        self.bins = None if bins is None else np.ascontiguousarray(bins, dtype=float)
        self.F = np.zeros((kf.N_F, self.n))
        self.F[kf.F_EMIN] = np.inf
        self.F[kf.F_EMIN_T] = np.nan
        self.F[kf.F_S] = 1.0  # rainflow direction of the current excursion: +1 rising, -1 falling
        self.B = np.zeros((kf.N_B, self.n), dtype=bool)
        self.B[kf.B_FRESH] = True  # no reversal yet: rising from the start, band [lo, cs]
        self.info = np.zeros(kf.INFO_SIZE, dtype=np.int64)
        self.par = np.zeros(4)
        self.par[kf.PAR_M], self.par[kf.PAR_PREF] = self.m, self.P_ref
        nb = 0 if self.bins is None else self.bins.size + 1
        self.hr = np.zeros((self.n, nb)) if nb else np.zeros((1, 1))
        self.hp = np.zeros((self.n, nb)) if nb else np.zeros((1, 1))
        self.stack = np.zeros((self.n, 16))
        self.depth = np.zeros(self.n, dtype=np.int64)
        self._refresh()

    def _refresh(self) -> None:
        kf = _kf
        self.n_parts = int(sum(self.info[k] != 0 for k in (kf.INFO_DO_ENV, kf.INFO_DO_RF, kf.INFO_DO_PC)))
        self.kargs = (self.F, self.B, self.stack, self.depth, self.hr, self.hp,
                      np.zeros(0) if self.bins is None else self.bins, self.par, self.info)

    _STATE = ("F", "B", "stack", "depth", "hr", "hp", "info", "par")

    def get_state(self) -> dict:
        """Plain-data state: the kernels' arrays (envelope, rainflow stacks and depths, Miner sums,
        histograms, flags)."""
        return _state.collect(self, self._STATE)

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state` (and the kernels' argument tuple)."""
        _state.apply(self, state, self._STATE)
        self._refresh()

    def enable(self, flag: int, hist_flag: int | None = None) -> None:
        """Switch on the part ``flag`` (``INFO_DO_ENV``, ``INFO_DO_RF``, ``INFO_DO_PC``) and its histogram."""
        if self.info[flag]:
            raise ValueError("this part of the counting state is already in use")
        self.info[flag] = 1
        if hist_flag is not None and self.bins is not None:
            self.info[hist_flag] = 1
        self._refresh()

    def step(self, x: np.ndarray, t: float = 0.0) -> int:
        """One sample (n,) [N] into every part that is on; the kernel's return value (see :meth:`grow`)."""
        return _kf.counters_step(x, t, *self.kargs)

    def step_only(self, flag: int, x: np.ndarray) -> int:
        """One sample into the part ``flag`` only.

        When the state is shared with other parts (an accumulator's counter fed directly), the
        others are switched off for the call and the idle flags are cleared afterwards (the other
        parts have not seen the sample).
        """
        kf = _kf
        if self.n_parts == 1:  # a counter's own state
            return self.step(x)
        info = self.info
        others = [k for k in (kf.INFO_DO_ENV, kf.INFO_DO_RF, kf.INFO_DO_PC) if k != flag and info[k]]
        saved = [int(info[k]) for k in others]
        info[others] = 0
        try:
            return self.step(x)
        finally:
            info[others] = saved
            self.B[kf.B_IDLE] = False

    def grow(self) -> None:
        """Grow the rainflow stack so that the next step fits (at most two pushes per node and sample, and
        ``1 + MAX_CROSSINGS`` samples of a node in a step: :data:`cosim.loads.counting_kernel.STACK_MARGIN`).

        The kernels return a negative count when a node has come within that many entries of the capacity.
        """
        need = int(self.info[_kf.INFO_MAX_DEPTH]) + _kf.STACK_MARGIN
        if need > self.stack.shape[1]:
            grown = np.zeros((self.n, max(2 * self.stack.shape[1], need)))
            grown[:, :self.stack.shape[1]] = self.stack
            self.stack = grown
            self._refresh()


def _check_shared(state: CountingState, C1: float, P_ref: float, bins: np.ndarray | None) -> None:
    same_bins = (bins is None) == (state.bins is None) and (bins is None or np.array_equal(bins, state.bins))
    if state.m != 1.0 / float(C1) or state.P_ref != float(P_ref) or not same_bins:
        raise ValueError("counters sharing a counting state need the same C1, P_ref and bins")


class _Counter:
    """What both counters share: parameters, the counting state, feeding samples and the read-out."""

    _part: int
    _hist_part: int

    def __init__(self, n: int, C1: float, P_ref: float, bins: np.ndarray | None,
                 state: CountingState | None) -> None:
        self.n = int(n)
        self.P_ref = float(P_ref)
        self.C1 = float(C1)
        self.n_samples = 0
        if state is None:
            state = CountingState(self.n, C1, P_ref, bins)
        else:
            _check_shared(state, C1, P_ref, bins)
        self.state = state

    def _attach(self) -> None:
        """Switch this counter's part of the state on (after its parameters are in ``state.par``)."""
        self.state.enable(self._part, self._hist_part)

    def _step(self, x: np.ndarray) -> int:
        """One sample (n,) [N] into this counter's part of the state (the kernel's return value)."""
        return self.state.step_only(self._part, np.ascontiguousarray(x, dtype=float).reshape(self.n))

    def update_many(self, X: np.ndarray) -> None:
        """Feed samples (k, n) [N], oldest first."""
        X = np.asarray(X, dtype=float)
        for row in X.reshape(-1, self.n):
            self.update(row)

    def _closed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        raise NotImplementedError

    def miner_sum(self) -> np.ndarray:
        """Z = sum n_i (load_i / P_ref)^(1/C1) per node (n,) [-] (load: the cycle's range or the passage's peak;
        cycles still open at read-out count 0.5)."""
        return self._closed()[0]

    def cycle_count(self) -> np.ndarray:
        """Number of cycles per node (n,) (half cycles count 0.5)."""
        return self._closed()[1]

    def histogram(self) -> np.ndarray | None:
        """Per-node histogram of the cycles' ranges or peaks (n, n_bins + 1), or None without bins."""
        return self._closed()[2]


class StreamingRainflow(_Counter):
    """Per-node streaming rainflow counter (ASTM E1049-85) with a hysteresis gate.

    Parameters
    ----------
    n
        Number of nodes (signals).
    C1
        S-N slope; cycles are weighted by (range / P_ref)^(1/C1).
    gate
        Hysteresis gate g [N] (see :mod:`cosim.loads.emtl`); 0 reproduces ``rainflow`` exactly.
    P_ref
        Normalising load [N] of :meth:`miner_sum`.
    bins
        Optional increasing range bin edges [N]; :meth:`histogram` then gives per-node counts in the
        ``bins.size + 1`` bins (-inf, e0), [e0, e1), ..., [e_last, inf).
    state
        A :class:`CountingState` to share (with an envelope and a passage counter); default: its own.

    Notes
    -----
    Per node the state is the direction s (+1 / -1) of the current excursion, its running extreme
    and the stack of confirmed turning points (the rainflow residue, a few entries; it grows on
    demand).  Until its first reversal a node tracks the band [lo, hi] of its samples since the
    first one: it is taken as rising (hi is the running extreme); a first move down by more than g
    confirms the starting point (or a small rise within g) as the peak, and at the first reversal
    from rising the band minimum comes first when it lies below the start by enough to span more
    than g with the peak.  ``n_turning_points`` counts confirmed turning points.
    """

    _part, _hist_part = _kf.INFO_DO_RF, _kf.INFO_HAS_HR

    def __init__(self, n: int, C1: float = 0.0784, gate: float = 1.0, P_ref: float = P_REF,
                 bins: np.ndarray | None = None, state: CountingState | None = None) -> None:
        if gate < 0:
            raise ValueError(f"gate must be >= 0, got {gate}")
        super().__init__(n, C1, P_ref, bins, state)
        self.gate = float(gate)
        self.n_turning_points = 0
        self.state.par[_kf.PAR_GATE] = self.gate
        self._attach()

    # -- streaming -----------------------------------------------------------------------------
    def counted(self, r: int) -> None:
        """Book a kernel step of the state that included this counter (its return value ``r``)."""
        if r < 0:
            r = -r - 1
            self.state.grow()
        self.n_samples += 1
        self.n_turning_points += r

    def update(self, x: np.ndarray) -> None:
        """Feed one sample (n,) [N] of every node."""
        self.counted(self._step(x))

    # -- read-out (non-destructive) ------------------------------------------------------------
    def _closed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Miner sums, counts and histogram with the running extreme as the last point and the residue
        as half cycles (the state is not changed)."""
        st, kf = self.state, _kf
        Z, count = st.F[kf.F_ZR].copy(), st.F[kf.F_CR].copy()
        hist = st.hr.copy() if st.bins is not None else None
        if self.n_samples == 0:
            return Z, count, hist
        depth = st.depth.copy()
        stack = np.zeros((self.n, st.stack.shape[1] + 2))
        stack[:, :st.stack.shape[1]] = st.stack
        cap = 2 * int(depth.sum() + 2 * self.n)
        nodes, ranges, weights = np.empty(cap, np.int64), np.empty(cap), np.empty(cap)
        ne = kf.rainflow_residue(st.F, st.B, stack, depth, self.gate, nodes, ranges, weights)
        _accumulate(Z, count, hist, st.bins, nodes[:ne], ranges[:ne], weights[:ne], st.m, st.P_ref)
        return Z, count, hist

    def residue_depth(self) -> np.ndarray:
        """Stack depth per node (n,): the residue kept in memory."""
        return self.state.depth.astype(np.intp)


class PassageCounter(_Counter):
    """One cycle per wheel passage at its peak |EMTL| (see :mod:`cosim.loads.emtl`).

    Parameters
    ----------
    n
        Number of nodes.
    C1
        S-N slope.
    threshold
        A node is loaded while |x| > threshold [N].
    P_ref
        Normalising load [N] of :meth:`miner_sum`.
    bins
        Optional increasing peak bin edges [N] for :meth:`histogram`.
    state
        A :class:`CountingState` to share (with an envelope and a rainflow counter); default: its own.
    """

    _part, _hist_part = _kf.INFO_DO_PC, _kf.INFO_HAS_HP

    def __init__(self, n: int, C1: float = 0.0784, threshold: float = 1.0, P_ref: float = P_REF,
                 bins: np.ndarray | None = None, state: CountingState | None = None) -> None:
        super().__init__(n, C1, P_ref, bins, state)
        self.threshold = float(threshold)
        self.state.par[_kf.PAR_THRESHOLD] = self.threshold
        self._attach()

    def update(self, x: np.ndarray) -> None:
        """Feed one sample (n,) [N] of every node."""
        self.n_samples += 1
        self._step(x)

    def _closed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        st, kf = self.state, _kf
        Z, count = st.F[kf.F_ZP].copy(), st.F[kf.F_CP].copy()
        hist = st.hp.copy() if st.bins is not None else None
        idx = np.flatnonzero(st.B[kf.B_INSIDE])
        _accumulate(Z, count, hist, st.bins, idx, st.F[kf.F_PEAK][idx], np.full(idx.size, 0.5), st.m, st.P_ref)
        return Z, count, hist
