"""Compiled (numba) kernels of the streamed fatigue counting: one call per structural step.

:func:`rainflow_step` and :func:`passage_step` do, node by node in one loop, what
:meth:`cosim.loads.StreamingRainflow.update` and :meth:`cosim.loads.PassageCounter.update` do with
numpy (the reference implementation): the same hysteresis gate and first-reversal band rule, the
same ASTM E1049-85 stack rule and the same Miner-sum, count and histogram accumulation.  The numpy
path buffers turning points / closed passages and counts them in batches, in time order per node;
the kernels count them at once, which is the same sequence of operations per node, so the Miner
sums, counts and histograms agree to the bit (tested to <= 1e-12 relative in
``tests/test_kernels_fatigue.py``).  The read-out (residue as half cycles) stays the numpy one on
the same state arrays.

:func:`emtl_step` fuses a whole :meth:`cosim.loads.EMTLAccumulator.add`: the bilinear distribution
(:func:`cosim.kernels.grid_distribute`, sign -1), the envelope and both counters, so a step costs one
dispatch.

The stack (n, depth) of the rainflow counter is not grown here: a step pushes at most two points per
node, so the caller keeps ``stack.shape[1] >= max depth + 2`` (the running maximum depth is written
to ``info[0]``).  Without numba :data:`HAVE_NUMBA` is False and :mod:`cosim.loads` uses numpy.
"""

from __future__ import annotations

import numpy as np

from cosim.kernels import HAVE_NUMBA, grid_distribute, njit

__all__ = ["HAVE_NUMBA", "rainflow_step", "passage_step", "envelope_step", "emtl_step",
           "INFO_MAX_DEPTH", "INFO_N_FRESH", "INFO_REVERSALS", "INFO_SIZE"]

INFO_MAX_DEPTH, INFO_N_FRESH, INFO_REVERSALS = 0, 1, 2
"""Slots of the int64 ``info`` vector: running maximum stack depth, nodes without a reversal yet,
turning points confirmed by the last rainflow step."""
INFO_SIZE = 4


@njit(cache=True, nogil=True, inline="always")
def _add(Z, count, hist, has_hist, bins, i, r, w, m, P_ref):
    """One cycle of range / peak ``r`` [N] with weight ``w`` at node ``i`` (as ``_Sums.add``)."""
    Z[i] += w * (r / P_ref) ** m
    count[i] += w
    if has_hist:
        hist[i, np.searchsorted(bins, r, side="right")] += w


@njit(cache=True, nogil=True, inline="always")
def _push(stack, depth, i, val, Z, count, hist, has_hist, bins, m, P_ref):
    """Push turning point ``val`` at node ``i`` and count the cycles the three-point rule closes."""
    d = depth[i]
    if d == 1 and val == stack[i, 0]:  # a first move down confirms the starting point itself
        return d
    stack[i, d] = val
    d += 1
    while d >= 3:
        x1 = stack[i, d - 3]
        x2 = stack[i, d - 2]
        x3 = stack[i, d - 1]
        Y = abs(x2 - x1)
        if not (abs(x3 - x2) >= Y):
            break
        if d == 3:  # Y contains the starting point: half cycle, drop the first point
            _add(Z, count, hist, has_hist, bins, i, Y, 0.5, m, P_ref)
            stack[i, 0] = x2
            stack[i, 1] = x3
            d = 2
        else:  # full cycle: drop its peak and valley
            _add(Z, count, hist, has_hist, bins, i, Y, 1.0, m, P_ref)
            stack[i, d - 3] = x3
            d -= 2
    depth[i] = d
    return d


@njit(cache=True, nogil=True)
def rainflow_step(x, first, gate, s, cs, lo, fresh, stack, depth, Z, count, hist, has_hist, bins, m, P_ref,
                  info):
    """One sample (n,) [N] of every node into the streaming rainflow state (in place).

    Parameters
    ----------
    x
        (n,) loads [N].
    first
        True for the first sample (initialises the state as ``StreamingRainflow.update`` does).
    gate
        Hysteresis gate [N].
    s, cs, lo, fresh, stack, depth
        State of :class:`cosim.loads.StreamingRainflow` (direction, s * running extreme, band minimum,
        no-reversal-yet flag, turning-point stack (n, K), its depth).
    Z, count, hist, has_hist, bins
        Accumulators (``_Sums``); ``hist`` is only touched when ``has_hist``.
    m, P_ref
        Miner exponent 1 / C1 and normalising load [N].
    info
        int64 (INFO_SIZE,): running max depth, fresh-node count, reversals of this step (written).

    Returns
    -------
    Number of turning points confirmed by this sample.
    """
    n = x.shape[0]
    if first:
        for i in range(n):
            stack[i, 0] = x[i]
            depth[i] = 1
            cs[i] = x[i]
            lo[i] = x[i]
            fresh[i] = True
        info[INFO_MAX_DEPTH] = max(info[INFO_MAX_DEPTH], 1)
        info[INFO_N_FRESH] = n
        info[INFO_REVERSALS] = n
        return n
    rev = 0
    dmax = info[INFO_MAX_DEPTH]
    nfresh = info[INFO_N_FRESH]
    for i in range(n):
        xi = x[i]
        si = s[i]
        y = si * xi
        c = cs[i]
        back = y - c
        if y > c or y != y:  # np.maximum (NaN propagates)
            c = y
        if back < -gate:
            if fresh[i]:  # first reversal (from rising): the band minimum before the peak comes first
                lw = lo[i]
                if lw < stack[i, 0] and c - lw > gate:
                    d = _push(stack, depth, i, lw, Z, count, hist, has_hist, bins, m, P_ref)
                    dmax = max(dmax, d)
                fresh[i] = False
                nfresh -= 1
            d = _push(stack, depth, i, si * c, Z, count, hist, has_hist, bins, m, P_ref)
            dmax = max(dmax, d)
            rev += 1
            s[i] = -si
            c = -y  # the new excursion starts at this sample
        cs[i] = c
        if fresh[i]:
            lw = lo[i]
            if xi < lw or xi != xi:  # np.minimum
                lo[i] = xi
    info[INFO_MAX_DEPTH] = dmax
    info[INFO_N_FRESH] = nfresh
    info[INFO_REVERSALS] = rev
    return rev


@njit(cache=True, nogil=True)
def passage_step(x, threshold, inside, peak, Z, count, hist, has_hist, bins, m, P_ref):
    """One sample (n,) [N] of every node into the passage counter state (in place).

    A node whose run of ``|x| > threshold`` ends counts one cycle of its peak |x| (as
    :meth:`cosim.loads.PassageCounter.update`).  Returns the number of passages closed.
    """
    closed = 0
    for i in range(x.shape[0]):
        a = abs(x[i])
        p = peak[i]
        if a > p or a != a:
            p = a
        loaded = a > threshold
        if inside[i] and not loaded:
            _add(Z, count, hist, has_hist, bins, i, p, 1.0, m, P_ref)
            p = 0.0
            closed += 1
        peak[i] = p
        inside[i] = loaded
    return closed


@njit(cache=True, nogil=True)
def envelope_step(loads, t, emin, emin_t):
    """Running minimum ``emin`` (n,) [N] of ``loads`` and its time ``emin_t`` [s] (in place)."""
    for i in range(loads.shape[0]):
        if loads[i] < emin[i]:
            emin[i] = loads[i]
            emin_t[i] = t


@njit(cache=True, nogil=True)
def emtl_step(x, y, P, t, gx, gy, loads, emin, emin_t,
              do_rf, first, gate, s, cs, lo, fresh, stack, depth, Zr, cr, hr, has_hr, br, info,
              do_pc, threshold, inside, peak, Zp, cp, hp, has_hp, bp, m, P_ref):
    """A whole :meth:`cosim.loads.EMTLAccumulator.add` step (distribution, envelope, counters).

    ``loads`` (n,) [N] receives the EMTL (negative downward) of wheel loads P (p,) [N, + down] at
    (x, y) (p,) [m]; the rest as :func:`envelope_step`, :func:`rainflow_step` (when ``do_rf``) and
    :func:`passage_step` (when ``do_pc``).  Returns the turning points confirmed by this step.
    """
    grid_distribute(x, y, P, gx, gy, -1.0, loads)
    envelope_step(loads, t, emin, emin_t)
    rev = 0
    if do_rf:
        rev = rainflow_step(loads, first, gate, s, cs, lo, fresh, stack, depth, Zr, cr, hr, has_hr, br, m, P_ref,
                            info)
    if do_pc:
        passage_step(loads, threshold, inside, peak, Zp, cp, hp, has_hp, bp, m, P_ref)
    return rev
