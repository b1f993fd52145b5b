"""Compiled (numba) kernels of the streamed fatigue counting: one call per structural step.

:func:`counters_step` does, node by node in one loop, the per-sample work of
:class:`cosim.loads.counting.StreamingRainflow`, :class:`cosim.loads.counting.PassageCounter` and the
envelope of :class:`cosim.loads.emtl.EMTLAccumulator`: the hysteresis gate and first-reversal band
rule, the ASTM E1049-85 three-point stack rule (:func:`_push`) and the Miner-sum, count and
histogram accumulation of every cycle as it closes.  A node whose load is exactly 0 at this and the
previous sample is skipped (a 0 after a 0 changes no state), which on a deck is most nodes.
:func:`rainflow_residue` is the read-out: the same stack rule on a copy of the state, closing the
running extreme and listing the residue as half cycles.

:func:`emtl_step` fuses a whole :meth:`cosim.loads.emtl.EMTLAccumulator.add`: the bilinear
distribution (:func:`cosim.numerics.grid.grid_distribute`, sign -1), then :func:`counters_step`, so a
step costs one dispatch.  The state travels packed (float rows ``F``, bool rows ``B``, int64
``info``; constants below) to keep the argument count, and so the dispatch cost, low.

The stack (n, depth) of the rainflow counter is not grown here: a sample pushes at most two points
per node and a step has at most ``1 + MAX_CROSSINGS`` samples of a node, so the kernels return a
negative count when a node comes within :data:`STACK_MARGIN` entries of the capacity and the caller
grows the stack before the next step.

Crossings (:func:`emtl_block` with wheel speeds): a wheel's bilinear share of a node is a hat function
of its position that peaks when the wheel is over the node's grid column, between two structural steps
in general.  Sampled at the steps only, a node's peak is missed by up to ``v dt / (2 dx)`` of the wheel
load, and the Miner sums (exponent 1 / C1 = 12.8) by much more, depending on where the steps fall.  So
at each crossing of a grid column inside a step, the nodes of that column and of its two neighbours
beside the wheel (the peak and the feet of the wheel's share, the kinks of their loads) are also
sampled: the node load interpolated linearly between the two steps, corrected by every wheel with a
kink at the node in the step (its share at its position then, of its load interpolated between the
steps, minus the part the interpolation holds; :func:`_kink_value`).  Each wheel is matched to itself
at the step before (same vehicle slot, moved forward by about ``v dt``); one that comes onto the deck
or leaves it within the step moves by ``v dt``.  These samples go into the envelope and the counters in
time order; with constant wheel loads a node's load is then exactly the piecewise-linear one of the
wheels' motion (``docs/fatigue.md``).  The batched numpy counters of
``tests/reference/counting_numpy.py`` are the test oracle (``tests/test_kernels_fatigue.py``).
"""

from __future__ import annotations

import numpy as np

from cosim.numerics import njit
from cosim.numerics.grid import cell, cell_scale, grid_distribute

__all__ = ["INFO_SIZE", "N_B", "N_F", "counters_step", "emtl_block", "emtl_step", "rainflow_residue"]

INFO_MAX_DEPTH, INFO_N_FRESH, INFO_STARTED = 0, 1, 2
"""Slots of the int64 ``info`` vector of a rainflow state: running maximum stack depth, nodes
without a reversal yet, 1 once the first sample is in."""
INFO_DO_RF, INFO_DO_PC, INFO_HAS_HR, INFO_HAS_HP, INFO_DO_ENV = 3, 4, 5, 6, 7
"""Flags in ``info``: run the rainflow / passage counter, keep their histograms, update the envelope."""
INFO_SIZE = 8
F_EMIN, F_EMIN_T, F_S, F_CS, F_LO, F_ZR, F_CR, F_PEAK, F_ZP, F_CP = range(10)
"""Rows of the float state (10, n) of :func:`emtl_step`: envelope minimum [N] and its time [s];
rainflow direction, s * running extreme [N], band minimum [N], Miner sum, cycle count; passage peak
[N], Miner sum, cycle count."""
N_F = 10
B_FRESH, B_INSIDE, B_IDLE = 0, 1, 2
"""Rows of the bool state (3, n): no rainflow reversal yet; passage open; the last sample was exactly
0 (a second 0 changes nothing: the node is skipped)."""
N_B = 3
PAR_GATE, PAR_THRESHOLD, PAR_M, PAR_PREF = 0, 1, 2, 3
"""Float parameters of :func:`emtl_step`: gate [N], passage threshold [N], 1 / C1, P_ref [N]."""
MAX_CROSSINGS = 6
"""Kinks of one node's load in one structural step that :func:`emtl_block` samples (more are dropped: a
crossing wheel kinks the nodes of three columns, so this is two wheels crossing near one node in one step)."""
STACK_MARGIN = 2 * (1 + MAX_CROSSINGS)
_NO_T = np.zeros(0)
"""Free rainflow stack entries kept per node: a sample pushes at most two turning points, and a step has
at most ``1 + MAX_CROSSINGS`` samples of a node."""


@njit(cache=True, nogil=True, inline="always")
def _add(Z, count, hist, has_hist, bins, i, r, w, m, P_ref):
    """One cycle of range / peak ``r`` [N] with weight ``w`` at node ``i``: Z += w (r / P_ref)^m, count += w, histogram."""
    Z[i] += w * (r / P_ref) ** m
    count[i] += w
    if has_hist:
        hist[i, np.searchsorted(bins, r, side="right")] += w


@njit(cache=True, nogil=True, inline="always")
def _push(stack, depth, i, val, Z, count, hist, has_hist, bins, m, P_ref, ev_node, ev_r, ev_w, ne):
    """Push turning point ``val`` at node ``i`` and apply the three-point rule to the cycles it closes.

    ``ne < 0``: every cycle is accumulated at once (:func:`_add`); ``ne >= 0``: it is listed as
    event ``ne, ne + 1, ...`` (node, range, weight) in ``ev_node, ev_r, ev_w`` instead (the read-out).

    Returns
    -------
    (depth, ne): the new stack depth of node ``i`` and the next free event.
    """
    d = depth[i]
    if d == 1 and val == stack[i, 0]:  # a first move down confirms the starting point itself
        return d, ne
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
            w = 0.5
            stack[i, 0] = x2
            stack[i, 1] = x3
            d = 2
        else:  # full cycle: drop its peak and valley
            w = 1.0
            stack[i, d - 3] = x3
            d -= 2
        if ne < 0:
            _add(Z, count, hist, has_hist, bins, i, Y, w, m, P_ref)
        else:
            ev_node[ne] = i
            ev_r[ne] = Y
            ev_w[ne] = w
            ne += 1
    depth[i] = d
    return d, ne


@njit(cache=True, nogil=True)
def counters_step(loads, t, F, B, stack, depth, hr, hp, bins, par, info):
    """One sample (n,) [N] of every node into the envelope and counter states: :func:`counters_nodes` of
    all nodes."""
    return counters_nodes(loads, t, F, B, stack, depth, hr, hp, bins, par, info, np.empty(0, np.int64), -1, _NO_T)


@njit(cache=True, nogil=True)
def counters_nodes(loads, t, F, B, stack, depth, hr, hp, bins, par, info, nodes, nn, tn):
    """One sample (n,) [N] of every node, or of the nodes ``nodes[:nn]`` only (``nn >= 0``), into the
    envelope and counter states (in place).

    Per node, in one loop: the envelope (rows F_EMIN, F_EMIN_T of ``F``, when ``info[INFO_DO_ENV]``),
    the streaming rainflow counter (``info[INFO_DO_RF]``; rows F_S .. F_CR, B_FRESH of ``B``,
    ``stack`` (n, K), ``depth`` (n,), histogram ``hr``) and the passage counter
    (``info[INFO_DO_PC]``; rows F_PEAK .. F_CP, B_INSIDE, histogram ``hp``), exactly as
    :meth:`cosim.loads.counting.StreamingRainflow.update` and :meth:`cosim.loads.counting.PassageCounter.update`
    describe.

    Parameters
    ----------
    loads
        (n,) node loads [N].
    t
        Time of the sample [s] (envelope).
    F, B
        (N_F, n) float and (N_B, n) bool state (module constants F_*, B_*).  A node whose sample and
        previous sample are both exactly 0 is skipped: processing a 0 after a 0 leaves every state
        unchanged (envelope <= 0; rainflow: no move; passage: not loaded).
    stack, depth
        Rainflow turning-point stack (n, K) and its depth (n,) (int64).
    hr, hp, bins
        Range / peak histograms (n, len(bins) + 1) (touched only when INFO_HAS_HR / INFO_HAS_HP)
        and their bin edges [N].
    par
        Gate [N], passage threshold [N], 1 / C1, P_ref [N].
    info
        int64 (INFO_SIZE,): running max stack depth, fresh nodes, started flag, flags (updated).
    nodes, nn
        ``nn < 0``: every node in turn; else the distinct nodes ``nodes[:nn]`` (the others must have
        a 0 after a 0: skipped anyway; the nodes do not interact, so their order changes nothing).
        The first sample of the rainflow counter sets up every node whatever ``nn``.
    tn
        (n,) the time of each node's sample [s] (envelope), or empty: ``t`` for all.

    Returns
    -------
    r >= 0: turning points confirmed by this sample (n for the first one); r < 0: -(r + 1) of
    them, and the stack must grow before the next sample (a node is within two entries of its
    capacity: a sample pushes at most two points per node).
    """
    emin, emin_t = F[F_EMIN], F[F_EMIN_T]
    s, cs, lo, Zr, cr = F[F_S], F[F_CS], F[F_LO], F[F_ZR], F[F_CR]
    peak, Zp, cp = F[F_PEAK], F[F_ZP], F[F_CP]
    fresh, inside = B[B_FRESH], B[B_INSIDE]
    gate, threshold, m, P_ref = par[PAR_GATE], par[PAR_THRESHOLD], par[PAR_M], par[PAR_PREF]
    has_hr, has_hp = info[INFO_HAS_HR] != 0, info[INFO_HAS_HP] != 0
    n = loads.shape[0]
    do_env = info[INFO_DO_ENV] != 0
    do_rf = info[INFO_DO_RF] != 0
    do_pc = info[INFO_DO_PC] != 0
    rev = 0
    if do_rf and info[INFO_STARTED] == 0:  # first sample: every node starts rising at its load
        for i in range(n):
            stack[i, 0] = loads[i]
            depth[i] = 1
            cs[i] = loads[i]
            lo[i] = loads[i]
            fresh[i] = True
        info[INFO_MAX_DEPTH] = max(info[INFO_MAX_DEPTH], 1)
        info[INFO_N_FRESH] = n
        info[INFO_STARTED] = 1
        rev = n
        do_rf = False
    dmax = info[INFO_MAX_DEPTH]
    nfresh = info[INFO_N_FRESH]
    idle = B[B_IDLE]
    dense = nn < 0
    has_tn = tn.shape[0] > 0
    for q in range(n if dense else nn):
        i = q if dense else nodes[q]
        xi = loads[i]
        zero = xi == 0.0
        if zero and idle[i]:  # state after a 0 is a fixed point of a 0: nothing to do (most nodes)
            continue
        idle[i] = zero
        if do_env and xi < emin[i]:
            emin[i] = xi
            emin_t[i] = tn[i] if has_tn else t
        if do_rf:
            si = s[i]
            y = si * xi
            c = cs[i]
            if y > c:  # np.maximum(cs, y): the excursion goes on
                cs[i] = y
            elif y - c < -gate:  # moved back from the running extreme by more than the gate
                if fresh[i]:  # first reversal (from rising): the band minimum before the peak comes first
                    lw = lo[i]
                    if lw < stack[i, 0] and c - lw > gate:
                        d, _ = _push(stack, depth, i, lw, Zr, cr, hr, has_hr, bins, m, P_ref, depth, Zr, cr, -1)
                        dmax = max(dmax, d)
                    fresh[i] = False
                    nfresh -= 1
                # (no events: depth, Zr, cr stand in for the unused event arrays)
                d, _ = _push(stack, depth, i, si * c, Zr, cr, hr, has_hr, bins, m, P_ref, depth, Zr, cr, -1)
                dmax = max(dmax, d)
                rev += 1
                s[i] = -si
                cs[i] = -y  # the new excursion starts at this sample
            elif y != y:  # NaN propagates as in np.maximum
                cs[i] = y
            if fresh[i] and (xi < lo[i] or xi != xi):  # np.minimum
                lo[i] = xi
        if do_pc:
            a = abs(xi)
            p = peak[i]
            if a > p or a != a:  # np.maximum
                p = a
                peak[i] = a
            loaded = a > threshold
            if inside[i] != loaded:
                if not loaded:  # the run ends: one cycle of its peak
                    _add(Zp, cp, hp, has_hp, bins, i, p, 1.0, m, P_ref)
                    peak[i] = 0.0
                inside[i] = loaded
    info[INFO_MAX_DEPTH] = dmax
    info[INFO_N_FRESH] = nfresh
    if info[INFO_DO_RF] != 0 and dmax + STACK_MARGIN > stack.shape[1]:
        return -(rev + 1)
    return rev


@njit(cache=True, nogil=True)
def emtl_step(x, y, P, t, gx, gy, loads, F, B, stack, depth, hr, hp, bins, par, info):
    """A whole :meth:`cosim.loads.emtl.EMTLAccumulator.add` step in one call.

    ``loads`` (n,) [N] receives the EMTL (negative downward) of wheel loads P (p,) [N, + down] at
    (x, y) (p,) [m] (:func:`cosim.numerics.grid.grid_distribute`, as
    :class:`cosim.loads.emtl.GridDistributor`); the rest and the return value as :func:`counters_step`.
    """
    grid_distribute(x, y, P, gx, gy, -1.0, loads)
    return counters_step(loads, t, F, B, stack, depth, hr, hp, bins, par, info)


@njit(cache=True, nogil=True, inline="always")
def _hat(gx, c, x):
    """The bilinear weight of grid column ``c`` at ``x`` (0 outside its two cells and off the grid)."""
    if c > 0 and gx[c - 1] <= x <= gx[c]:
        return (x - gx[c - 1]) / (gx[c] - gx[c - 1])
    if c + 1 < gx.shape[0] and gx[c] <= x <= gx[c + 1]:
        return (gx[c + 1] - x) / (gx[c + 1] - gx[c])
    return 0.0


@njit(cache=True, nogil=True)
def _wheel_kinks(wid, xp, xb, Pp, Pb, yw, onb, onn, h, gx, gy, fsy, tol, pr, ev, npr, ne):
    """The pairs (node, wheel) and events of one wheel that moves from ``xp`` to ``xb`` within the step.

    For every grid column ``gx[c]`` strictly between ``xp`` and ``xb``, the nodes of the columns ``c - 1, c,
    c + 1`` beside the wheel (rows ``j, j + 1``, lateral weight > 0) have a kink of the wheel's share there
    (the peak of column ``c``'s hat, the feet of its neighbours'): one event each at the step fraction of the
    crossing, and one pair per node and wheel (the wheel's loads before and after the step, ``Pp`` and
    ``Pb``, times its lateral weight; its two positions; whether its share is in the loads before / after the
    step: ``onb``, ``onn``).  ``pr`` (8, cap) pairs: node, xp, xb, Pb w_y, onb, onn, the wheel's number
    ``wid`` in the step, Pp w_y; ``ev`` (2, cap) events: node, fraction.
    Returns the new counts ``(npr, ne)``.
    """
    nx = gx.shape[0]
    j = cell(gy, yw, fsy)
    fy = min(max((yw - gy[j]) / (gy[j + 1] - gy[j]), 0.0), 1.0)
    c = 0
    while c < nx and gx[c] <= xp + tol:
        c += 1
    while c < nx and gx[c] < xb - tol:
        a = (gx[c] - xp) / (xb - xp)
        for cc in range(max(c - 1, 0), min(c + 2, nx)):
            for r_ in range(2):
                wy = 1.0 - fy if r_ == 0 else fy
                if wy == 0.0 or ne >= ev.shape[1]:
                    continue
                node = (j + r_) * nx + cc
                ev[0, ne] = node
                ev[1, ne] = a
                ne += 1
                found = False
                for q in range(npr):  # one pair per node and wheel (this wheel's pairs are the last ones)
                    if pr[0, q] == node and pr[6, q] == wid:
                        found = True
                if not found and npr < pr.shape[1]:
                    pr[0, npr] = node
                    pr[1, npr] = xp
                    pr[2, npr] = xb
                    pr[3, npr] = Pb * wy
                    pr[4, npr] = 1.0 if onb else 0.0
                    pr[5, npr] = 1.0 if onn else 0.0
                    pr[6, npr] = wid
                    pr[7, npr] = Pp * wy
                    npr += 1
        c += 1
    return npr, ne


@njit(cache=True, nogil=True)
def _crossings(x, y, P, vel, slot, i0, i1, qx, qy, qP, qvel, qslot, j0, j1, h, gx, gy, fsy, pr, ev, matched):
    """The kinks inside the step that ends with the wheels ``i0:i1`` (``x, y, P, vel, slot``), whose step
    before had the wheels ``j0:j1`` of ``qx, qy, qP, qvel, qslot``: pairs and events of :func:`_wheel_kinks`.

    Each wheel is matched to itself at the step before: the wheel of the same vehicle slot (both lists are in
    slot order) within 0.25 m laterally that moved forward by 0.5 to 1.5 ``vel h``, the nearest to ``vel h``.
    A matched wheel moved from its earlier position; an unmatched one came onto the deck within the step, from
    ``x - vel h``.  A wheel of the step before that nothing matched left the deck within the step: it moves to
    ``x + vel h``.  Returns ``(npr, ne)``; ``matched`` (>= j1 - j0) is work space.
    """
    nx = gx.shape[0]
    tol = 1e-9 * (gx[nx - 1] - gx[0])
    npr = 0
    ne = 0
    for q in range(j1 - j0):
        matched[q] = False
    m0 = j0  # the first wheel of the step before whose slot is not below the current one's
    for k in range(i0, i1):
        xk, yk, v = x[k], y[k], vel[k]
        if not (np.isfinite(xk) and np.isfinite(yk) and v > 0.0):
            continue
        if yk < gy[0] or yk > gy[gy.shape[0] - 1]:
            continue  # off the deck laterally: loads nothing
        while m0 < j1 and qslot[m0] < slot[k]:
            m0 += 1
        best = -1
        dbest = np.inf
        m = m0
        while m < j1 and qslot[m] == slot[k]:
            dx = xk - qx[m]
            if (not matched[m - j0] and abs(qy[m] - yk) < 0.25 and 0.5 * v * h <= dx <= 1.5 * v * h
                    and abs(dx - v * h) < dbest):
                dbest = abs(dx - v * h)
                best = m
            m += 1
        if best >= 0:
            matched[best - j0] = True
            npr, ne = _wheel_kinks(k, qx[best], xk, qP[best], P[k], yk, True, True, h, gx, gy, fsy, tol, pr, ev,
                                   npr, ne)
        else:
            npr, ne = _wheel_kinks(k, xk - v * h, xk, P[k], P[k], yk, False, True, h, gx, gy, fsy, tol, pr, ev,
                                   npr, ne)
    for m in range(j0, j1):
        xm, ym, v = qx[m], qy[m], qvel[m]
        if matched[m - j0] or not (np.isfinite(xm) and np.isfinite(ym) and v > 0.0):
            continue
        if ym < gy[0] or ym > gy[gy.shape[0] - 1]:
            continue
        npr, ne = _wheel_kinks(i1 + m - j0, xm, xm + v * h, qP[m], qP[m], ym, True, False, h, gx, gy, fsy, tol, pr,
                               ev, npr, ne)
    return npr, ne


@njit(cache=True, nogil=True, inline="always")
def _tally(rc):
    """A :func:`counters_nodes` return value as (turning points, whether the stack must grow)."""
    if rc < 0:
        return -rc - 1, True
    return rc, False


@njit(cache=True, nogil=True)
def _kink_value(node, a, prev, now, gx, pr, npr):
    """The load of ``node`` at the fraction ``a`` of the step: the linear interpolation of its loads ``prev``
    (before) and ``now`` (after), corrected by every wheel with a kink at the node within the step (its
    share at its position then, of its load interpolated between the steps, minus the part of it the
    interpolation holds)."""
    nx = gx.shape[0]
    c = node % nx
    val = (1.0 - a) * prev + a * now
    for q in range(npr):
        if pr[0, q] != node:
            continue
        xp, xb = pr[1, q], pr[2, q]
        share = _hat(gx, c, xp + a * (xb - xp))
        lin = (1.0 - a) * pr[4, q] * pr[7, q] * _hat(gx, c, xp) + a * pr[5, q] * pr[3, q] * _hat(gx, c, xb)
        val -= ((1.0 - a) * pr[7, q] + a * pr[3, q]) * share - lin
    return val


@njit(cache=True, nogil=True)
def emtl_block(x, y, P, offsets, times, b0, selected, sel_out, gx, gy, loads, F, B, stack, depth, hr, hp, bins,
               par, info, counts, vel, slot, h, has_prev, px, py, pP, pvel, pslot):
    """:func:`emtl_step` for the steps ``b0, b0 + 1, ...`` of a block of contacts, in one call.

    Step ``b`` has the wheel loads ``offsets[b]:offsets[b + 1]`` of ``x, y, P`` and the time
    ``times[b]``; after it ``sel_out[b] = loads[selected]``.  Without speeds (``vel`` empty) every step
    is that of :func:`emtl_step` to the bit, but visits only the nodes it can change (:func:`counters_nodes`):
    those that were not idle after the last sample (the ``B_IDLE`` flag, read once per call) and the four nodes of the cell of
    every wheel (:func:`cosim.numerics.grid.grid_distribute` loads no other node).  Every other node
    has a 0 after a 0, which :func:`counters_step` skips; the nodes do not interact, so the order in
    which they are visited changes nothing.  A first sample (rainflow not started) is a whole
    :func:`emtl_step`.  With speeds, the crossings of the node columns inside each step are sampled
    before the step (:func:`_crossings`, module docstring), in time order.

    Parameters
    ----------
    x, y, P
        (P,) deck-plan coordinates [m] and loads [N, + down] of the block's wheels, step after step.
    offsets
        (nb + 1,) int64: step ``b`` has the entries ``offsets[b]:offsets[b + 1]``.
    times
        (nb,) time of each step [s].
    b0
        First step to process.
    selected
        (n_sel,) int64 node indices recorded in ``sel_out``.
    sel_out
        (nb, n_sel) output.
    loads
        (n,) the EMTL of every node after the step before ``b0`` on entry (used for the crossings), after
        the last step processed on return [N].
    counts
        (nb,) int64 output: the :func:`counters_step` return value of every step processed (crossing
        samples included).
    gx, gy, F, B, stack, depth, hr, hp, bins, par, info
        As :func:`emtl_step`.
    vel, slot
        (P,) speed of every wheel along +x [m/s] and its vehicle slot (int64, ascending within a step), or
        empty: no crossing samples.
    h
        The structural step [s].
    has_prev
        Whether ``loads`` holds a sampled step before step 0 of the block (not at the run's first step).
    px, py, pP, pvel, pslot
        The wheels of that step before the block (as ``x, y, P, vel, slot``), for the block's first step.

    Returns
    -------
    int
        The step after the last one processed: ``nb`` when all are done, or ``b + 1`` when step ``b``
        returned a negative count (the stack must grow before the next step).
    """
    nb = times.shape[0]
    n = loads.shape[0]
    nx = gx.shape[0]
    fsx, fsy = cell_scale(gx), cell_scale(gy)
    idle = B[B_IDLE]
    do_rf = info[INFO_DO_RF] != 0
    live = np.empty(n, np.int64)  # the nodes not idle after the last sample
    cand = np.empty(n, np.int64)
    stamp = np.full(n, -1, np.int64)
    kinks = vel.shape[0] > 0 or pvel.shape[0] > 0  # speeds given (a block may have no wheel on the deck)
    ncap = 0
    if kinks:
        ncap = px.shape[0]
        for b in range(b0, nb):
            ncap = max(ncap, offsets[b + 1] - offsets[b])
    matched = np.empty(ncap + 1, np.bool_)
    ncap *= 6 * 3  # six nodes a crossed column, up to three columns a wheel and step (more are dropped)
    pr = np.empty((8, ncap))
    ev = np.empty((2, ncap))
    prev = np.empty(ncap)
    kcount = np.zeros(n if kinks else 0, np.int64)
    kv = np.zeros(n if kinks else 0)
    kt = np.zeros(n if kinks else 0)
    rnd = np.empty(ncap, np.int64)  # the nodes of one round of crossing samples
    rnd_of = np.empty(ncap, np.int64)  # the round of each event
    nlive = 0
    for i in range(n):
        if not idle[i]:
            live[nlive] = i
            nlive += 1
    for b in range(b0, nb):
        i0, i1 = offsets[b], offsets[b + 1]
        t = times[b]
        if do_rf and info[INFO_STARTED] == 0:  # the first sample: every node
            r = emtl_step(x[i0:i1], y[i0:i1], P[i0:i1], t, gx, gy, loads, F, B, stack, depth, hr, hp, bins, par, info)
            nlive = 0
            for i in range(n):
                if not idle[i]:
                    live[nlive] = i
                    nlive += 1
        else:
            ne = 0
            npr = 0
            if kinks and (b > 0 or has_prev):
                if b > 0:
                    npr, ne = _crossings(x, y, P, vel, slot, i0, i1, x, y, P, vel, slot, offsets[b - 1], i0, h, gx,
                                         gy, fsy, pr, ev, matched)
                else:
                    npr, ne = _crossings(x, y, P, vel, slot, i0, i1, px, py, pP, pvel, pslot, 0, px.shape[0], h, gx,
                                         gy, fsy, pr, ev, matched)
                for q in range(ne):
                    prev[q] = loads[np.int64(ev[0, q])]  # the node's load at the step before
            grid_distribute(x[i0:i1], y[i0:i1], P[i0:i1], gx, gy, -1.0, loads)
            r = 0
            neg = False
            if ne > 0:
                # in time order per node (nodes do not interact): round 1 takes each node's first sample, round 2
                # its second, ...; one counters call a round (usually one round a step)
                order = np.argsort(ev[1, :ne], kind="mergesort")
                rounds = 0
                for q in range(ne):
                    e = order[q]
                    i = np.int64(ev[0, e])
                    rnd_of[e] = kcount[i]  # this event is the node's (kcount + 1)-th sample in the step
                    kcount[i] += 1
                    rounds = max(rounds, kcount[i])
                for rr in range(min(rounds, MAX_CROSSINGS)):
                    nr = 0
                    for q in range(ne):
                        e = order[q]
                        if rnd_of[e] != rr:
                            continue
                        i = np.int64(ev[0, e])
                        a = ev[1, e]
                        kv[i] = _kink_value(i, a, prev[e], loads[i], gx, pr, npr)
                        kt[i] = t - (1.0 - a) * h
                        rnd[nr] = i
                        nr += 1
                    rk, grow = _tally(counters_nodes(kv, t, F, B, stack, depth, hr, hp, bins, par, info, rnd, nr, kt))
                    r += rk
                    neg = neg or grow
                for q in range(ne):
                    kcount[np.int64(ev[0, q])] = 0
            nc = 0
            for q in range(nlive):
                i = live[q]
                stamp[i] = b
                cand[nc] = i
                nc += 1
            for k in range(i0, i1):
                xk, yk = x[k], y[k]
                if not (np.isfinite(xk) and np.isfinite(yk)):
                    continue
                base = cell(gy, yk, fsy) * nx + cell(gx, xk, fsx)
                for o in (base, base + 1, base + nx, base + nx + 1):
                    if stamp[o] != b:
                        stamp[o] = b
                        cand[nc] = o
                        nc += 1
            for q in range(ne):  # a node sampled at a crossing is sampled at the step too
                o = np.int64(ev[0, q])
                if stamp[o] != b:
                    stamp[o] = b
                    cand[nc] = o
                    nc += 1
            rs, grow = _tally(counters_nodes(loads, t, F, B, stack, depth, hr, hp, bins, par, info, cand, nc, _NO_T))
            r += rs
            neg = neg or grow
            if neg:
                r = -(r + 1)
            nlive = 0
            for q in range(nc):
                i = cand[q]
                if not idle[i]:
                    live[nlive] = i
                    nlive += 1
        counts[b] = r
        for i in range(selected.shape[0]):
            sel_out[b, i] = loads[selected[i]]
        if r < 0:
            return b + 1
    return nb


@njit(cache=True, nogil=True)
def rainflow_residue(F, B, stack, depth, gate, ev_node, ev_r, ev_w):
    """The cycles the rainflow read-out adds to the accumulated sums, as events (node, range, weight).

    Per node, on the copies ``stack``/``depth`` (modified; ``stack`` needs two free columns): a node
    without a reversal yet counts only when its band ``[lo, hi]`` exceeds the gate (its minimum is
    pushed first when it lies below the start); the running extreme is pushed as the last turning
    point (cycles the three-point rule closes: weight 1 or 0.5), then every pair of consecutive
    points left on the stack is a half cycle (weight 0.5), in stack order.

    Parameters
    ----------
    F, B
        The float and bool state of :func:`counters_step` (read only).
    stack, depth
        Copies of the turning-point stack and its depth, changed here.
    gate
        Hysteresis gate [N].
    ev_node, ev_r, ev_w
        Event outputs, large enough for ``sum(depth + 2) * 2`` events.

    Returns
    -------
    int
        Number of events, node by node, each node's in the order they are counted.
    """
    s, cs, lo = F[F_S], F[F_CS], F[F_LO]
    fresh = B[B_FRESH]
    ne = 0
    for i in range(depth.shape[0]):
        if fresh[i]:  # no reversal yet: count the band [lo, hi] only when it exceeds the gate
            lw, hi = lo[i], cs[i]
            if not (hi - lw > gate):
                continue
            if lw < stack[i, 0]:
                _, ne = _push(stack, depth, i, lw, s, s, stack, False, s, 0.0, 1.0, ev_node, ev_r, ev_w, ne)
        _, ne = _push(stack, depth, i, s[i] * cs[i], s, s, stack, False, s, 0.0, 1.0, ev_node, ev_r, ev_w, ne)
        for j in range(depth[i] - 1):
            ev_node[ne] = i
            ev_r[ne] = abs(stack[i, j + 1] - stack[i, j])
            ev_w[ne] = 0.5
            ne += 1
    return ne
