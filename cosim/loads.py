"""Equivalent moving traffic load (EMTL, report 2.5) at the deck nodes and streamed cycle counting.

EMTL
----
Every wheel's equivalent load P (tyre force including its static share, positive downward,
Eq. 10-11; ``StepResult.deck_force`` of :mod:`cosim.integrator`) is distributed to the four nodes of
the deck element under it by bilinear weights (longitudinal x lateral, as
:meth:`DeckMesh.bilinear_weights`; :class:`GridDistributor` is the fast path on the structured grid).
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

Both work on all nodes at once with a handful of numpy operations per step.  Turning points and
closed passages are buffered and counted in batches (vectorised over the nodes of a batch, in time
order per node), so the stack work costs little per step and the result does not depend on the batch.

Backends
--------
With numba installed (``backend="auto"``, the default) the per-step work is compiled
(:mod:`cosim.kernels_fatigue`): one loop over the nodes does the turning-point detection, the stack
rule and the passage counting at once (cycles are counted when they close, the same operations per
node in the same order as the batched numpy path, so the sums agree to the bit), and on a structured
grid :meth:`EMTLAccumulator.add` is a single call (distribution, envelope, both counters; nodes
whose load stays exactly 0 are skipped).  ``backend="numpy"`` selects the numpy code, the reference
(also used without numba).  The read-out is the numpy one in both cases.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cosim.config import FatigueConfig

P_REF = 1.0e5
"""Default normalising load of the Miner sums [N]."""

try:  # compiled per-step counting (cosim.kernels_fatigue); the numpy code below is the reference
    from cosim import kernels_fatigue as _kf

    _HAVE_FATIGUE_KERNELS = bool(_kf.HAVE_NUMBA)
except ImportError:  # pragma: no cover
    _kf = None
    _HAVE_FATIGUE_KERNELS = False

BACKENDS = ("auto", "numba", "numpy")
"""Per-step counting backends: ``"numba"`` (the compiled kernels of :mod:`cosim.kernels_fatigue`),
``"numpy"`` (the reference implementation) or ``"auto"`` (numba when it is installed)."""


def _resolve_backend(backend: str) -> str:
    """``"numba"`` or ``"numpy"`` for a ``backend`` argument (see :data:`BACKENDS`)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "numba" and not _HAVE_FATIGUE_KERNELS:
        raise ValueError("backend='numba' needs numba (pip install numba)")
    if backend == "auto":
        return "numba" if _HAVE_FATIGUE_KERNELS else "numpy"
    return backend


class _Packed:
    """Packed state of the compiled counting (:func:`cosim.kernels_fatigue.counters_step`).

    The attached counters' state attributes become views of its rows, so their numpy read-out works
    on the compiled state; ``kargs`` are the kernel arguments after (loads, t).
    """

    def __init__(self, n: int) -> None:
        kf = _kf
        self.F = np.zeros((kf.N_F, n))
        self.F[kf.F_EMIN] = np.inf
        self.F[kf.F_EMIN_T] = np.nan
        self.F[kf.F_S] = 1.0
        self.B = np.zeros((kf.N_B, n), dtype=bool)
        self.info = np.zeros(kf.INFO_SIZE, dtype=np.int64)
        self.par = np.zeros(4)
        self.hr = self.hp = np.zeros((1, 1))
        self.bins = np.zeros(0)
        self.rf: StreamingRainflow | None = None
        self.stack, self.depth = np.zeros((1, 1)), np.zeros(1, dtype=np.int64)
        self._refresh()

    def _refresh(self) -> None:
        kf = _kf
        self.n_parts = int(sum(self.info[k] != 0 for k in (kf.INFO_DO_ENV, kf.INFO_DO_RF, kf.INFO_DO_PC)))
        self.kargs = (self.F, self.B, self.stack, self.depth, self.hr, self.hp, self.bins, self.par, self.info)

    def _sums(self, sums: "_Sums", Z: int, count: int) -> np.ndarray | None:
        kf = _kf
        if self.info[kf.INFO_DO_RF] or self.info[kf.INFO_DO_PC]:
            if sums.m != self.par[kf.PAR_M] or sums.P_ref != self.par[kf.PAR_PREF]:
                raise ValueError("counters sharing a packed state need the same C1 and P_ref")
        self.par[kf.PAR_M], self.par[kf.PAR_PREF] = sums.m, sums.P_ref
        self.F[Z], self.F[count] = sums.Z, sums.count
        sums.Z, sums.count = self.F[Z], self.F[count]
        if sums.hist is not None:
            if self.bins.size and not np.array_equal(self.bins, sums.bins):
                raise ValueError("counters sharing a packed state need the same bins")
            self.bins = np.ascontiguousarray(sums.bins, dtype=float)
        return sums.hist

    def attach_rainflow(self, rf: "StreamingRainflow") -> None:
        kf = _kf
        h = self._sums(rf._sums, kf.F_ZR, kf.F_CR)
        F, B = self.F, self.B
        F[kf.F_S], F[kf.F_CS], F[kf.F_LO], B[kf.B_FRESH] = rf._s, rf._cs, rf._lo, rf._fresh
        rf._s, rf._cs, rf._lo, rf._fresh = F[kf.F_S], F[kf.F_CS], F[kf.F_LO], B[kf.B_FRESH]
        self.info[:3] = rf._info[:3]
        rf._info = self.info
        self.par[kf.PAR_GATE] = rf.gate
        self.info[kf.INFO_DO_RF] = 1
        if h is not None:
            self.hr = h
            self.info[kf.INFO_HAS_HR] = 1
        self.rf = rf
        rf._packed = self
        self.stack, self.depth = rf._stack, rf._depth
        self._refresh()

    def attach_passage(self, pc: "PassageCounter") -> None:
        kf = _kf
        h = self._sums(pc._sums, kf.F_ZP, kf.F_CP)
        self.F[kf.F_PEAK], self.B[kf.B_INSIDE] = pc._peak, pc._inside
        pc._peak, pc._inside = self.F[kf.F_PEAK], self.B[kf.B_INSIDE]
        self.par[kf.PAR_THRESHOLD] = pc.threshold
        self.info[kf.INFO_DO_PC] = 1
        if h is not None:
            self.hp = h
            self.info[kf.INFO_HAS_HP] = 1
        pc._packed = self
        self._refresh()

    def attach_envelope(self, acc: "EMTLAccumulator") -> None:
        kf = _kf
        self.F[kf.F_EMIN], self.F[kf.F_EMIN_T] = acc.emtl_min, acc.emtl_min_time
        acc.emtl_min, acc.emtl_min_time = self.F[kf.F_EMIN], self.F[kf.F_EMIN_T]
        self.info[kf.INFO_DO_ENV] = 1
        self._refresh()

    def step_only(self, flag: int, x: np.ndarray) -> int:
        """:func:`cosim.kernels_fatigue.counters_step` of one sample for the part ``flag`` only.

        When the state is shared with other parts (an accumulator's counter fed directly), the
        others are switched off for the call and the idle flags are cleared afterwards (the other
        parts have not seen the sample).
        """
        kf = _kf
        if self.n_parts == 1:  # a counter's own state
            return kf.counters_step(x, 0.0, *self.kargs)
        info = self.info
        others = [k for k in (kf.INFO_DO_ENV, kf.INFO_DO_RF, kf.INFO_DO_PC) if k != flag and info[k]]
        saved = [int(info[k]) for k in others]
        info[others] = 0
        try:
            return kf.counters_step(x, 0.0, *self.kargs)
        finally:
            info[others] = saved
            self.B[kf.B_IDLE] = False

    def grow(self) -> None:
        """Grow the rainflow stack (the kernel asked for it before the next sample)."""
        self.rf._ensure_capacity()
        self.stack = self.rf._stack
        self._refresh()


class _Sums:
    """Per-node cycle accumulators: Miner sum, cycle count and optional range histogram."""

    def __init__(self, n: int, m: float, P_ref: float, bins: np.ndarray | None) -> None:
        self.m = m
        self.P_ref = P_ref
        self.Z = np.zeros(n)
        self.count = np.zeros(n)
        self.bins = None if bins is None else np.asarray(bins, float)
        self.hist = None if self.bins is None else np.zeros((n, self.bins.size + 1))

    def copy(self) -> "_Sums":
        out = _Sums.__new__(_Sums)
        out.m, out.P_ref, out.bins = self.m, self.P_ref, self.bins
        out.Z, out.count = self.Z.copy(), self.count.copy()
        out.hist = None if self.hist is None else self.hist.copy()
        return out

    def add(self, nodes: np.ndarray, ranges: np.ndarray, weight: float | np.ndarray) -> None:
        """Add cycles of ``ranges`` [N] with ``weight`` (1 or 0.5) at distinct ``nodes``."""
        if nodes.size == 0:
            return
        w = np.broadcast_to(weight, ranges.shape)
        self.Z[nodes] += w * (ranges / self.P_ref) ** self.m
        self.count[nodes] += w
        if self.hist is not None:
            self.hist[nodes, np.searchsorted(self.bins, ranges, side="right")] += w

    def add_at(self, nodes: np.ndarray, ranges: np.ndarray, weight: np.ndarray) -> None:
        """Like :meth:`add` with repeated nodes allowed."""
        if nodes.size == 0:
            return
        np.add.at(self.Z, nodes, weight * (ranges / self.P_ref) ** self.m)
        np.add.at(self.count, nodes, weight)
        if self.hist is not None:
            np.add.at(self.hist, (nodes, np.searchsorted(self.bins, ranges, side="right")), weight)


class StreamingRainflow:
    """Per-node streaming rainflow counter (ASTM E1049-85) with a hysteresis gate.

    Parameters
    ----------
    n
        Number of nodes (signals).
    C1
        S-N slope; cycles are weighted by (range / P_ref)^(1/C1).
    gate
        Hysteresis gate g [N] (see module docstring); 0 reproduces ``rainflow`` exactly.
    P_ref
        Normalising load [N] of :meth:`miner_sum`.
    bins
        Optional increasing range bin edges [N]; :meth:`histogram` then gives per-node counts in the
        ``bins.size + 1`` bins (-inf, e0), [e0, e1), ..., [e_last, inf).
    flush_size
        Turning points are buffered and counted in batches of about this many (vectorised over the
        nodes of a batch); the result does not depend on it.  Numpy backend only.
    backend
        ``"auto"`` (compiled when numba is installed), ``"numba"`` or ``"numpy"`` (the reference);
        the compiled :func:`cosim.kernels_fatigue.counters_step` counts every turning point at once,
        with the same sums to the bit.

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

    def __init__(self, n: int, C1: float = 0.0784, gate: float = 1.0, P_ref: float = P_REF,
                 bins: np.ndarray | None = None, flush_size: int = 65536, backend: str = "auto") -> None:
        if gate < 0:
            raise ValueError(f"gate must be >= 0, got {gate}")
        self.n = int(n)
        self.gate = float(gate)
        self.P_ref = float(P_ref)
        self.C1 = float(C1)
        self.flush_size = int(flush_size)
        self.n_samples = 0
        self.n_turning_points = 0
        self._sums = _Sums(self.n, 1.0 / C1, self.P_ref, bins)
        self._s = np.ones(self.n)  # direction of the current excursion: +1 rising, -1 falling
        self._cs = np.zeros(self.n)  # s * running extreme
        self._stack = np.zeros((self.n, 16))
        self._depth = np.zeros(self.n, dtype=np.intp)
        self._pend_idx: list[np.ndarray] = []
        self._pend_val: list[np.ndarray] = []
        self._n_pend = 0
        self._fresh = np.ones(self.n, dtype=bool)  # no reversal yet: rising from the start, band [lo, cs]
        self._lo = np.zeros(self.n)
        self._n_fresh = self.n
        self.backend = _resolve_backend(backend)
        self._info = np.zeros(8, dtype=np.int64)  # kernel: max depth, fresh nodes, started (kernels_fatigue)
        self._packed: _Packed | None = None
        if self.backend == "numba":
            _Packed(self.n).attach_rainflow(self)

    def _ensure_capacity(self) -> None:
        """Grow the stack so that one compiled step (at most two pushes per node) fits."""
        need = int(self._info[0]) + 2
        if need > self._stack.shape[1]:
            grown = np.zeros((self.n, max(2 * self._stack.shape[1], need)))
            grown[:, :self._stack.shape[1]] = self._stack
            self._stack = grown

    # -- streaming -----------------------------------------------------------------------------
    def update(self, x: np.ndarray) -> None:
        """Feed one sample (n,) [N] of every node."""
        if self.backend == "numba":
            pk = self._packed
            r = pk.step_only(_kf.INFO_DO_RF, np.ascontiguousarray(x, dtype=float).reshape(self.n))
            if r < 0:
                r = -r - 1
                pk.grow()
            self.n_samples += 1
            self.n_turning_points += r
            return
        if self.n_samples == 0:
            x = np.array(x, dtype=float).reshape(self.n)
            self._stack[:, 0] = x
            self._depth[:] = 1
            self._cs[:] = x
            self._lo = x.copy()
            self._fresh = np.ones(self.n, dtype=bool)
            self._n_fresh = self.n
            self.n_samples = 1
            self.n_turning_points += self.n
            return
        self.n_samples += 1
        s, cs = self._s, self._cs
        y = s * x
        back = y - cs  # < -gate: moved back from the running extreme by more than the gate
        np.maximum(cs, y, out=cs)
        idx = np.flatnonzero(back < -self.gate)
        if idx.size:
            sv = s[idx]
            if self._n_fresh:
                fr = self._fresh[idx]
                if fr.any():  # first reversal (from rising): the band minimum before the peak comes first
                    f = idx[fr]
                    lo = self._lo[f]
                    new = (lo < self._stack[f, 0]) & (cs[f] - lo > self.gate)
                    if new.any():
                        self._pend_idx.append(f[new])
                        self._pend_val.append(lo[new])
                        self._n_pend += int(new.sum())
                    self._fresh[f] = False
                    self._n_fresh -= f.size
            self._pend_idx.append(idx)
            self._pend_val.append(sv * cs[idx])
            self._n_pend += idx.size
            self.n_turning_points += idx.size
            s[idx] = -sv
            cs[idx] = -y[idx]  # the new excursion starts at this sample
            if self._n_pend >= self.flush_size:
                self._flush()
        if self._n_fresh:
            np.minimum(self._lo, x, out=self._lo)

    def update_many(self, X: np.ndarray) -> None:
        """Feed samples (k, n) [N], oldest first."""
        X = np.asarray(X, dtype=float)
        for row in X.reshape(-1, self.n):
            self.update(row)

    def _flush(self) -> None:
        """Count the buffered turning points (in time order per node, vectorised over nodes)."""
        if not self._n_pend:
            return
        idx = np.concatenate(self._pend_idx)
        val = np.concatenate(self._pend_val)
        self._pend_idx, self._pend_val, self._n_pend = [], [], 0
        order = np.argsort(idx, kind="stable")
        idx, val = idx[order], val[order]
        first = np.ones(idx.size, dtype=bool)
        first[1:] = idx[1:] != idx[:-1]
        starts = np.flatnonzero(first)
        rank = np.arange(idx.size) - np.repeat(starts, np.diff(np.append(starts, idx.size)))
        by_rank = np.argsort(rank, kind="stable")
        bounds = np.searchsorted(rank[by_rank], np.arange(rank.max() + 2))
        for r in range(bounds.size - 1):
            sel = by_rank[bounds[r]:bounds[r + 1]]
            self._stack = self._push(self._stack, self._depth, idx[sel], val[sel], self._sums)

    @staticmethod
    def _push(stack: np.ndarray, depth: np.ndarray, idx: np.ndarray, vals: np.ndarray, sums: _Sums) -> np.ndarray:
        """Push turning points ``vals`` at distinct nodes ``idx`` and count the cycles the rule closes.

        Returns the stack (a grown copy when it was full).
        """
        if not idx.size:
            return stack
        d = depth[idx]
        dup = (d == 1) & (vals == stack[idx, 0])  # a first move down confirms the starting point itself
        if dup.any():
            keep = ~dup
            idx, vals, d = idx[keep], vals[keep], d[keep]
            if not idx.size:
                return stack
        if d.max() >= stack.shape[1]:
            grown = np.zeros((stack.shape[0], 2 * stack.shape[1]))
            grown[:, :stack.shape[1]] = stack
            stack = grown
        stack[idx, d] = vals
        d += 1
        depth[idx] = d
        act = idx
        while act.size:
            ok = d >= 3
            if not ok.all():
                act, d = act[ok], d[ok]
                if not act.size:
                    break
            x1, x2, x3 = stack[act, d - 3], stack[act, d - 2], stack[act, d - 1]
            Y = np.abs(x2 - x1)
            go = np.abs(x3 - x2) >= Y
            if not go.any():
                break
            act, d, x2, x3, Y = act[go], d[go], x2[go], x3[go], Y[go]
            half = d == 3
            if half.any():  # Y contains the starting point: half cycle, drop the first point
                h = act[half]
                sums.add(h, Y[half], 0.5)
                stack[h, 0] = x2[half]
                stack[h, 1] = x3[half]
                d[half] = 2
            full = ~half
            if full.any():  # full cycle: drop its peak and valley
                k, dk = act[full], d[full]
                sums.add(k, Y[full], 1.0)
                stack[k, dk - 3] = x3[full]
                d[full] = dk - 2
            depth[act] = d
        return stack

    # -- read-out (non-destructive) ------------------------------------------------------------
    def _closed(self) -> _Sums:
        """Sums including the running extreme as the last point and the residue as half cycles."""
        self._flush()
        sums = self._sums.copy()
        if self.n_samples == 0:
            return sums
        depth = self._depth.copy()
        stack = self._stack.copy()
        last = self._s * self._cs
        live = np.ones(self.n, dtype=bool)
        f = np.flatnonzero(self._fresh)
        if f.size:  # no reversal yet: count the band [lo, hi] only when it exceeds the gate
            lo, hi = self._lo[f], self._cs[f]
            wide = hi - lo > self.gate
            live[f[~wide]] = False
            w = f[wide & (lo < stack[f, 0])]
            if w.size:
                stack = self._push(stack, depth, w, self._lo[w], sums)
        nodes = np.flatnonzero(live)
        stack = self._push(stack, depth, nodes, last[nodes], sums)
        j = np.arange(stack.shape[1] - 1)[None, :]
        rng = np.abs(np.diff(stack, axis=1))
        mask = j < (depth[:, None] - 1)
        nodes = np.broadcast_to(np.arange(self.n)[:, None], mask.shape)[mask]
        sums.add_at(nodes, rng[mask], np.full(nodes.size, 0.5))
        return sums

    def miner_sum(self) -> np.ndarray:
        """Z = sum n_i (range_i / P_ref)^(1/C1) per node (n,) [-], residue counted as half cycles."""
        return self._closed().Z

    def cycle_count(self) -> np.ndarray:
        """Number of cycles per node (n,) (half cycles count 0.5)."""
        return self._closed().count

    def histogram(self) -> np.ndarray | None:
        """Per-node range histogram (n, n_bins + 1) or None without bins."""
        return self._closed().hist

    def residue_depth(self) -> np.ndarray:
        """Stack depth per node (n,): the residue kept in memory."""
        self._flush()
        return self._depth.copy()


class PassageCounter:
    """One cycle per wheel passage at its peak |EMTL| (see module docstring).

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
    flush_size
        Closed passages are buffered and accumulated in batches of this many (numpy backend).
    backend
        ``"auto"``, ``"numba"`` (:func:`cosim.kernels_fatigue.counters_step`) or ``"numpy"``.
    """

    def __init__(self, n: int, C1: float = 0.0784, threshold: float = 1.0, P_ref: float = P_REF,
                 bins: np.ndarray | None = None, flush_size: int = 65536, backend: str = "auto") -> None:
        self.n = int(n)
        self.flush_size = int(flush_size)
        self._pend_idx: list[np.ndarray] = []
        self._pend_val: list[np.ndarray] = []
        self._n_pend = 0
        self.threshold = float(threshold)
        self.P_ref = float(P_ref)
        self.C1 = float(C1)
        self.n_samples = 0
        self._sums = _Sums(self.n, 1.0 / C1, self.P_ref, bins)
        self._inside = np.zeros(self.n, dtype=bool)
        self._peak = np.zeros(self.n)
        self.backend = _resolve_backend(backend)
        self._packed: _Packed | None = None
        if self.backend == "numba":
            _Packed(self.n).attach_passage(self)

    def update(self, x: np.ndarray) -> None:
        """Feed one sample (n,) [N] of every node."""
        self.n_samples += 1
        if self.backend == "numba":
            self._packed.step_only(_kf.INFO_DO_PC, np.ascontiguousarray(x, dtype=float).reshape(self.n))
            return
        a = np.abs(x)
        np.maximum(self._peak, a, out=self._peak)  # unloaded nodes keep a stale peak <= threshold: harmless
        loaded = a > self.threshold
        ended = np.greater(self._inside, loaded)
        self._inside = loaded
        if ended.any():
            idx = np.flatnonzero(ended)
            self._pend_idx.append(idx)
            self._pend_val.append(self._peak[idx])
            self._peak[idx] = 0.0
            self._n_pend += idx.size
            if self._n_pend >= self.flush_size:
                self._flush()

    def update_many(self, X: np.ndarray) -> None:
        """Feed samples (k, n) [N], oldest first."""
        X = np.asarray(X, dtype=float)
        for row in X.reshape(-1, self.n):
            self.update(row)

    def _flush(self) -> None:
        if self._n_pend:
            idx = np.concatenate(self._pend_idx)
            self._sums.add_at(idx, np.concatenate(self._pend_val), np.ones(idx.size))
            self._pend_idx, self._pend_val, self._n_pend = [], [], 0

    def _closed(self) -> _Sums:
        self._flush()
        sums = self._sums.copy()
        idx = np.flatnonzero(self._inside)
        sums.add(idx, self._peak[idx], 0.5)
        return sums

    def miner_sum(self) -> np.ndarray:
        """Z = sum n_i (peak_i / P_ref)^(1/C1) per node (n,) [-] (an open passage counts 0.5)."""
        return self._closed().Z

    def cycle_count(self) -> np.ndarray:
        """Number of passages per node (n,) (an open one counts 0.5)."""
        return self._closed().count

    def histogram(self) -> np.ndarray | None:
        """Per-node peak histogram (n, n_bins + 1) or None without bins."""
        return self._closed().hist


try:  # the compiled distribution (same arithmetic, bit-identical); numpy below otherwise
    from cosim.kernels import HAVE_NUMBA as _HAVE_NUMBA
    from cosim.kernels import grid_distribute as _grid_distribute

    _KERNEL = _grid_distribute if _HAVE_NUMBA else None
except ImportError:  # pragma: no cover
    _KERNEL = None


class GridDistributor:
    """Bilinear distribution of point loads to the nodes of a structured deck grid (fast path).

    Gives the same node loads as summing ``DeckMesh.bilinear_weights`` (to round-off) with a third
    of the numpy operations: node (row j, column i) receives ``P (1 - fx)(1 - fy)``, (j, i+1)
    ``P fx (1 - fy)``, (j+1, i) ``P (1 - fx) fy`` and (j+1, i+1) ``P fx fy`` with fx, fy in [0, 1]
    the position inside the element.  Points off the deck (outside [grid_x[0], grid_x[-1]] x
    [grid_y[0], grid_y[-1]]) load nothing; a point within round-off (~1e-14 m) outside an edge may
    count as on it.

    Parameters
    ----------
    mesh
        A structured :class:`~cosim.bridge.deck.DeckMesh` (node index = row * nc + column).
    """

    def __init__(self, mesh) -> None:
        gx = np.asarray(mesh.grid_x, dtype=float)
        gy = np.asarray(mesh.grid_y, dtype=float)
        self._gx, self._gy = np.ascontiguousarray(gx), np.ascontiguousarray(gy)
        self.n = int(gx.size * gy.size)
        self._gx_in, self._gy_in = gx[1:-1], gy[1:-1]
        self._x0, self._dx = gx[:-1], np.diff(gx)
        self._y0, self._dy = gy[:-1], np.diff(gy)
        self._box = (gx[0], gx[-1], gy[0], gy[-1])
        nc = gx.size
        self._nc = nc
        self._off = np.array([0, 1, nc, nc + 1])[:, None]

    def __call__(self, x: np.ndarray, y: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Node loads (N,) [N] (same sign as P) of point loads P (p,) [N] at (x, y) (p,) [m].

        With numba the compiled :func:`cosim.kernels.grid_distribute` does the same arithmetic in
        the same order (bit-identical, tested); otherwise the numpy form below.
        """
        if _KERNEL is not None:
            out = np.empty(self.n)
            _KERNEL(np.ascontiguousarray(x, dtype=float).ravel(), np.ascontiguousarray(y, dtype=float).ravel(),
                    np.ascontiguousarray(P, dtype=float).ravel(), self._gx, self._gy, 1.0, out)
            return out
        return self.numpy(x, y, P)

    def numpy(self, x: np.ndarray, y: np.ndarray, P: np.ndarray) -> np.ndarray:
        """The pure-numpy distribution (reference of the compiled one)."""
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        i = np.searchsorted(self._gx_in, x, side="right")
        j = np.searchsorted(self._gy_in, y, side="right")
        fx = (x - self._x0[i]) / self._dx[i]  # exactly 0 / 1 on the first / last grid line
        fy = (y - self._y0[j]) / self._dy[j]
        Pon = P * ((np.minimum(fx, fy) >= 0.0) & (np.maximum(fx, fy) <= 1.0))  # nothing off the deck
        b = Pon * fy  # share of row j + 1
        a = Pon - b
        a1 = a * fx
        b1 = b * fx
        W = np.concatenate((a - a1, a1, b - b1, b1))
        nodes = (j * self._nc + i) + self._off
        return np.bincount(nodes.ravel(), weights=W, minlength=self.n)


class EMTLAccumulator:
    """EMTL at every deck node, its envelope and streamed fatigue counting.

    Parameters
    ----------
    mesh
        The deck mesh (:class:`cosim.bridge.deck.DeckMesh`), N nodes.
    selected
        0-based node indices whose values the caller records as histories (``selected_loads``).
    fatigue
        ``[fatigue]`` inputs (C1, gate, passage_threshold); default :class:`FatigueConfig`.
    rainflow, passage
        Which counters to run.
    bins
        Optional range / peak bin edges [N] for the counters' histograms.
    P_ref
        Normalising load of the Miner sums [N].
    dt, t0
        Used for the time of a step when :meth:`add` gets no ``t``: the k-th call (k = 1, 2, ...)
        is at t0 + k dt [s].
    backend
        ``"auto"`` (compiled when numba is installed), ``"numba"`` or ``"numpy"`` (the reference).
        On a structured grid the compiled :func:`cosim.kernels_fatigue.emtl_step` does the whole
        :meth:`add` (distribution, envelope, both counters) in one call, with the same results.
    """

    def __init__(self, mesh, selected: np.ndarray | Sequence[int] | None = None, *,
                 fatigue: FatigueConfig | None = None, rainflow: bool = True, passage: bool = True,
                 bins: np.ndarray | None = None, P_ref: float = P_REF, dt: float | None = None,
                 t0: float = 0.0, backend: str = "auto") -> None:
        cfg = fatigue or FatigueConfig()
        self.mesh = mesh
        self.n = int(mesh.node_ids.size)
        structured = hasattr(mesh, "grid_x") and self.n == mesh.grid_x.size * mesh.grid_y.size
        self._grid = GridDistributor(mesh) if structured else None
        self._x0 = float(mesh.grid_x[0])
        self._y_mid = 0.5 * float(mesh.grid_y[0] + mesh.grid_y[-1])
        self.selected = np.asarray([] if selected is None else selected, dtype=np.intp)
        if self.selected.size and (self.selected.min() < 0 or self.selected.max() >= self.n):
            raise IndexError(f"selected node indices must be in [0, {self.n})")
        self.config = cfg
        self.backend = _resolve_backend(backend)
        self.rainflow = (StreamingRainflow(self.n, cfg.C1, cfg.gate, P_ref, bins, backend=self.backend)
                         if rainflow else None)
        self.passage = (PassageCounter(self.n, cfg.C1, cfg.passage_threshold, P_ref, bins, backend=self.backend)
                        if passage else None)
        self.P_ref = float(P_ref)
        self.dt = dt
        self.t0 = float(t0)
        self.n_steps = 0
        self.emtl_min = np.full(self.n, np.inf)
        self.emtl_min_time = np.full(self.n, np.nan)
        self.loads = np.zeros(self.n)
        self._fused = self.backend == "numba" and self._grid is not None
        if self._fused:  # one packed state for the envelope and both counters
            pk = _Packed(self.n)
            if self.rainflow is not None:
                pk.attach_rainflow(self.rainflow)
            if self.passage is not None:
                pk.attach_passage(self.passage)
            pk.attach_envelope(self)
            self._packed = pk
            self._gx, self._gy = self._grid._gx, self._grid._gy

    def distribute(self, x: np.ndarray, y: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Node loads (N,) [N], negative downward, of wheel loads P (p,) [N, + down] at deck (x, y) [m].

        Points off the deck load nothing.
        """
        P = np.asarray(P, dtype=float).ravel()
        if P.size == 0:
            return np.zeros(self.n)
        if self._grid is not None:
            return -self._grid(x, y, P)
        idx, w = self.mesh.bilinear_weights(x, y)
        return -np.bincount(idx.ravel(), weights=(w * P[:, None]).ravel(), minlength=self.n)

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
        self.n_steps += 1
        if t is None:
            t = self.t0 + self.n_steps * (self.dt if self.dt is not None else 1.0)
        if self._fused:  # one compiled call (cosim.kernels_fatigue.emtl_step)
            if type(x) is not np.ndarray or x.ndim != 1:
                x = np.asarray(x, dtype=float).ravel()
            if type(y) is not np.ndarray or y.ndim != 1:
                y = np.asarray(y, dtype=float).ravel()
            if type(P) is not np.ndarray or P.ndim != 1:
                P = np.asarray(P, dtype=float).ravel()
            loads = np.empty(self.n)
            pk = self._packed
            r = _kf.emtl_step(x, y, P, float(t), self._gx, self._gy, loads, *pk.kargs)
            rf = self.rainflow
            if rf is not None:
                if r < 0:
                    r = -r - 1
                    pk.grow()
                rf.n_samples += 1
                rf.n_turning_points += r
            if self.passage is not None:
                self.passage.n_samples += 1
            self.loads = loads
            return loads
        loads = self.distribute(x, y, P)
        self.loads = loads
        low = loads < self.emtl_min
        if low.any():
            self.emtl_min[low] = loads[low]
            self.emtl_min_time[low] = t
        if self.rainflow is not None:
            self.rainflow.update(loads)
        if self.passage is not None:
            self.passage.update(loads)
        return loads

    def add_step(self, result, t: float | None = None) -> np.ndarray:
        """:meth:`add` for a :class:`cosim.integrator.StepResult` (path s and lateral y of the deck contacts,
        placed on the deck as x = grid_x[0] + s, y = mid(grid_y) + y, as :class:`cosim.interaction.DeckContact`)."""
        x, y, P = wheel_loads(result, self._x0, self._y_mid)
        return self.add(x, y, P, t)

    def add_block(self, res, times: np.ndarray) -> np.ndarray:
        """:meth:`add_step` for every step of a :class:`cosim.integrator.BlockResult`.

        Parameters
        ----------
        res
            The block (its ``deck_s``, ``deck_y``, ``deck_force`` and ``offsets``).
        times
            (nb,) time of each step [s].

        Returns
        -------
        (nb, n_sel) EMTL of the selected nodes after each step [N], negative downward.
        """
        nb = len(times)
        out = np.empty((nb, len(self.selected)))
        x = np.asarray(res.deck_s, dtype=float) + self._x0  # as wheel_loads(), for all steps at once
        y = np.asarray(res.deck_y, dtype=float) + self._y_mid
        P = np.asarray(res.deck_force, dtype=float)
        offs = np.asarray(res.offsets).tolist()
        for b in range(nb):
            i0, i1 = offs[b], offs[b + 1]
            self.add(x[i0:i1], y[i0:i1], P[i0:i1], float(times[b]))
            out[b] = self.loads[self.selected]
        return out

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

    def fatigue(self, t0: float | None = None, cfg: FatigueConfig | None = None) -> dict:
        """{counting: :class:`cosim.fatigue.FatigueResult`} for every counter that runs.

        Parameters
        ----------
        t0
            Duration represented by the counted steps [s] (default n_steps * dt).
        cfg
            ``[fatigue]`` inputs (default the accumulator's).
        """
        from cosim.fatigue import fatigue_from_counts, matsui_strength

        cfg = cfg or self.config
        if t0 is None:
            if self.dt is None:
                raise ValueError("give t0 (or construct the accumulator with dt)")
            t0 = self.n_steps * self.dt
        st = matsui_strength(cfg)
        return {k: fatigue_from_counts(z, t0, cfg, P_ref=self.P_ref, counting=k, strength=st)
                for k, z in self.miner_sums().items()}


def wheel_loads(result, x0: float, y_mid: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deck-plan positions and loads of the vertical contacts on the deck at one step.

    Parameters
    ----------
    result
        A :class:`cosim.integrator.StepResult` (``deck_s``, ``deck_y`` [m], ``deck_force`` [N, + down]).
    x0, y_mid
        ``DeckContact.x0`` (= grid_x[0]) and ``DeckContact.y_mid`` (= mid(grid_y)) [m].

    Returns
    -------
    x = x0 + s, y = y_mid + y (p,) [m] and P (p,) [N, + down].
    """
    s = np.asarray(result.deck_s, dtype=float)
    return s + x0, np.asarray(result.deck_y, dtype=float) + y_mid, np.asarray(result.deck_force, dtype=float)
