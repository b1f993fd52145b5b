"""Compiled (numba) kernels of the exact skipping envelope (:class:`cosim.response.envelope.DeckEnvelope`).

The deck fields of a run of ``n`` consecutive steps are ``Y = A Q^T`` (``A`` (R, m) float32 output
rows per unit modal coordinate, ``Q`` (n, m) float32 modal coordinates), evaluated by a float32
BLAS product.  Most rows cannot reach a new extreme in a short run of steps, and a rigorous bound
says which: with ``q_ref = (max_t Q + min_t Q) / 2`` per mode and ``D = (max_t Q - min_t Q) / 2``,

    |y_rt - A_r q_ref| = |sum_p A_rp (Q_tp - q_ref,p)| <= sum_p |A_rp| D_p

for the exact products, and the float32 product differs from the exact one by at most
``gamma_m sum_p |A_rp| |Q_tp|`` with ``gamma_m = m u / (1 - m u)``, ``u = 2^-24`` (the standard bound
of an inner product in any summation order, fused multiply-adds included: Higham, *Accuracy and
Stability of Numerical Algorithms*, 2nd ed., 2002, eq. 3.5).  So every computed value of row ``r``
lies in ``A_r q_ref -+ (sum_p |A_rp| (D_p + gamma_m M_p) + margin)`` with ``M_p = max_t |Q_tp|``
(``margin`` covers the float64 rounding of the bound itself, 1e-12 relative).  A row whose interval
lies inside its running ``[min, max]`` cannot set a new (strict) extreme: it is skipped, and the
others are evaluated by the same BLAS product on the candidate rows only, which gives the same bits
as the product on all rows (each element of a float32 GEMM with two or more rows and columns is
computed alike whatever the other rows; ``tests/test_envelope_skip.py`` checks it on this machine's
BLAS).  The envelopes are therefore those of evaluating every row at every step, to the bit.

:func:`block_candidates` marks the candidate rows of a run of steps; :func:`update_cols` takes the
extremes of the candidate fields (steps x rows, the layout in which the static correction,
:mod:`cosim.response.correction`, adds its residual) into the running envelopes, the first step of
a run that attains a new extreme giving its time (as ``argmin`` / ``argmax``).
"""

from __future__ import annotations

import numpy as np

from cosim.numerics import njit

GAMMA_MARGIN: float = 1.01
"""Factor on ``gamma_m`` (headroom over the textbook constant)."""


TILE = 256
"""Rows per tile of :func:`block_candidates` (its partial sums stay in the first-level cache)."""


@njit(cache=True, nogil=True)
def block_candidates(AT, Q, i0, i1, vmin, vmax, mark, extra, use_extra, pmax, idx):
    """Mark (``mark[r] = 1``, else 0) the rows that may set a new extreme over the steps ``i0 .. i1 - 1`` of ``Q``,
    and list them in ``idx`` (ascending: ``idx[:count]`` is ``np.flatnonzero(mark)``).

    The interval ``y_r -+ B_r`` of the module docstring is evaluated in float32 (8 rows a vector
    instruction) with its own rounding bounded: ``q_ref`` rounded to float32 and the float32 sums
    of ``y_r`` and ``B_r`` err by at most ``gamma_m`` (relative, Higham eq. 3.5), so ``B_r`` takes
    ``3 gamma_m |q_ref|`` more per mode and is multiplied by ``1 + 4 gamma_m``; ``w`` is rounded up.

    Parameters
    ----------
    AT
        (m, R) float32 output rows per unit modal coordinate, transposed (the loops run over the rows
        for each mode in turn: vectorised, with every row's sum taken over the modes in order).
    Q
        (k, m) float32 modal coordinates of the buffered steps.
    i0, i1
        The run of steps.
    vmin, vmax
        (R,) float64 running extremes.
    mark
        (R,) uint8 output.
    extra, use_extra, pmax
        With ``use_extra``: ``extra`` (R,) bounds what the static correction adds to each row at any
        step of the run (:func:`cosim.response.correction.residual_run`), as float32 sums of at most
        ``pmax`` terms: the interval widens by ``extra (1 + 1e-5)`` and by the rounding of those
        additions, ``(pmax + 2) u (|y| + B + extra)``.
    idx
        (R,) int64 output: the marked rows in ascending order in ``idx[:count]`` (the rest untouched).

    Returns
    -------
    int
        Number of rows marked (all of them when a modal coordinate of the run is not finite).
    """
    m, R = AT.shape
    qref = np.empty(m, np.float32)
    w = np.empty(m, np.float32)
    u = 2.0 ** -24
    gamma = GAMMA_MARGIN * m * u / (1.0 - m * u)
    finite = True
    for p in range(m):
        mx = -np.inf
        mn = np.inf
        am = 0.0
        for t in range(i0, i1):
            v = np.float64(Q[t, p])
            if not np.isfinite(v):
                finite = False
            mx = max(mx, v)
            mn = min(mn, v)
            am = max(am, abs(v))
        qr = 0.5 * (mx + mn)
        qref[p] = np.float32(qr)
        # deviation from q_ref (its float64 rounding included), the float32 product's error, the float32
        # rounding of q_ref and of the sum y_r; rounded up to float32
        wp = 0.5 * (mx - mn) * (1.0 + 1e-12) + 1e-15 * abs(qr) + gamma * am + 3.0 * gamma * abs(qr)
        w[p] = np.float32(wp * (1.0 + 4.0 * u))
    if not finite:
        for r in range(R):
            mark[r] = 1
            idx[r] = r
        return R
    grow = 1.0 + 4.0 * gamma
    y = np.empty(TILE, np.float32)
    b = np.empty(TILE, np.float32)
    count = 0
    for r0 in range(0, R, TILE):
        nt = min(TILE, R - r0)
        for i in range(nt):
            y[i] = np.float32(0.0)
            b[i] = np.float32(0.0)
        for p in range(m):
            Ap = AT[p, r0:r0 + nt]
            qp = qref[p]
            wp = w[p]
            for i in range(nt):
                a = Ap[i]
                y[i] += a * qp
                b[i] += abs(a) * wp
        for i in range(nt):
            r = r0 + i
            yi = np.float64(y[i])
            bi = np.float64(b[i]) * grow
            if use_extra:
                ex = extra[r] * (1.0 + 1e-5)
                bi += ex + (pmax + 2) * u * (abs(yi) + bi + ex) * 1.01
            c = (yi + bi > vmax[r]) or (yi - bi < vmin[r])
            mark[r] = c
            idx[count] = r
            count += c
    return count


@njit(cache=True, nogil=True)
def update_cols(Y, idx, T, t0, vmin, vmax, tmin, tmax):
    """Take the extremes of the fields ``Y`` (n, nc) float32 (one row per step, columns the rows ``idx`` (nc,))
    at times ``T[t0 + j]`` into the running envelopes (R,) float64, in place.

    As ``argmin``/``argmax`` along the steps (the first step that attains the extreme), then a strict
    comparison in float64 with the running values.  Not-a-number values are passed over (a run with
    one raises a divergence error before its envelopes are written).
    """
    n, nc = Y.shape
    bmin = np.empty(nc, np.float32)
    bmax = np.empty(nc, np.float32)
    imin = np.zeros(nc, np.int32)
    imax = np.zeros(nc, np.int32)
    Y0 = Y[0]
    for c in range(nc):
        bmin[c] = Y0[c]
        bmax[c] = Y0[c]
    for j in range(1, n):
        Yj = Y[j]
        jj = np.int32(j)
        for c in range(nc):
            v = Yj[c]
            lt = v < bmin[c]
            gt = v > bmax[c]
            bmin[c] = v if lt else bmin[c]
            imin[c] = jj if lt else imin[c]
            bmax[c] = v if gt else bmax[c]
            imax[c] = jj if gt else imax[c]
    for c in range(nc):
        r = idx[c]
        lo = np.float64(bmin[c])
        hi = np.float64(bmax[c])
        if lo < vmin[r]:
            vmin[r] = lo
            tmin[r] = T[t0 + imin[c]]
        if hi > vmax[r]:
            vmax[r] = hi
            tmax[r] = T[t0 + imax[c]]


@njit(cache=True, nogil=True)
def residual_needed(Y, idx, vmin, vmax, extra, pmax, keep):
    """Mark (``keep[c] = 1``, else 0) the columns of ``Y`` whose row may still set a new extreme once a residual is
    added to them; return how many.

    ``Y`` (n, nc) float32 holds the fields of the rows ``idx`` over a run of steps as computed so far, and what
    is still to be added to row ``r`` at a step is a sum of float32 terms whose magnitudes add up to at most
    ``extra[r]``, added to ``Y`` by at most ``pmax + 1`` float32 additions.  Their computed result at step ``t``
    lies within ``Y_t -+ (extra (1 + 1e-5) + 1.01 (pmax + 2) u (max_t |Y_t| + extra))`` (the
    recursive-summation bound, Higham 2002, eq. 4.4); a column whose interval over the run stays inside the
    row's running ``[min, max]`` cannot set a new (strict) extreme, so its residual need not be evaluated and the
    envelopes keep the bits of evaluating it.  Columns with a value that is not a number are kept.

    The skipping envelope uses it for the tiled far field (:func:`cosim.response.tile_field.tile_add`,
    ``pmax = 0``, ``extra`` its bound :func:`~cosim.response.tile_field.tile_bound`) once the modal product and
    the near field are in: about 70 % of the candidate row-steps of the main job then need no far field.
    (Before the near field, with the whole residual's bound, it passes over about half of the default's
    candidate row-steps, but those hold few influence entries: the near field's kernel took as long, so it is
    not used there.)
    """
    n, nc = Y.shape
    bmin = np.full(nc, np.inf, np.float32)  # (n >= 1: every column takes its values below; NaN counted in bad)
    bmax = np.full(nc, -np.inf, np.float32)
    bad = np.zeros(nc, np.bool_)
    for j in range(n):
        Yj = Y[j]
        for c in range(nc):
            v = Yj[c]
            bad[c] |= np.isnan(v)
            bmin[c] = min(bmin[c], v)
            bmax[c] = max(bmax[c], v)
    u = 2.0 ** -24
    count = 0
    for c in range(nc):
        r = idx[c]
        lo = np.float64(bmin[c])
        hi = np.float64(bmax[c])
        ex = extra[r] * (1.0 + 1e-5)
        w = ex + (pmax + 2) * u * (max(abs(lo), abs(hi)) + ex) * 1.01
        inside = (hi + w <= vmax[r]) and (lo - w >= vmin[r])
        k = not inside or bad[c]
        keep[c] = k
        count += k
    return count


@njit(cache=True, nogil=True)
def column_extremes(A, T, lo, hi, tlo, thi):
    """Take the extremes of every column of ``A`` (k, n) float64 at times ``T`` (k,) into the running ``lo``,
    ``hi`` (n,) and their times ``tlo``, ``thi``, in place: as ``argmin`` / ``argmax`` along the steps (the
    first step that attains the extreme) and then a strict comparison with the running value, the extremes of
    the selected histories (:meth:`cosim.response.recorders.ResponseRecorder.step_extremes`).

    A column holding a NaN is left as it is (``argmin`` would give the NaN, and no comparison with it holds).
    """
    k, n = A.shape
    if k == 0:
        return
    for c in range(n):
        vmin = A[0, c]
        vmax = vmin
        imin = 0
        imax = 0
        nan = np.isnan(vmin)
        for j in range(1, k):
            v = A[j, c]
            if v < vmin:
                vmin = v
                imin = j
            if v > vmax:
                vmax = v
                imax = j
            if np.isnan(v):
                nan = True
        if nan:
            continue
        if vmin < lo[c]:
            lo[c] = vmin
            tlo[c] = T[imin]
        if vmax > hi[c]:
            hi[c] = vmax
            thi[c] = T[imax]


@njit(cache=True, nogil=True)
def interpolate_rows(A, rows, alpha, prev, has_prev, out):
    """Output samples from the steps of a block: ``out[i] = (1 - a) A[r - 1] + a A[r]`` with ``r = rows[i]`` and
    ``a = alpha[i]`` when ``a < 1`` (``A[r - 1]`` is ``prev``, the step before the block, when ``r = 0``), else
    ``A[r]``; without a step before (``has_prev`` false) the row itself.  The arithmetic of the numpy
    expression it replaces, element by element (``(1 - a) * before + a * now``).

    Parameters
    ----------
    A
        (nb, w) float64 values of the block's steps.
    rows, alpha
        (n,) int64 step of each sample in the block, (n,) its weight on that step.
    prev
        (w,) the values of the step before the block.
    out
        (n, w) float64 output.
    """
    w = A.shape[1]
    for i in range(rows.shape[0]):
        r = rows[i]
        a = alpha[i]
        now = A[r]
        o = out[i]
        if has_prev and a < 1.0:
            before = A[r - 1] if r >= 1 else prev
            b = 1.0 - a
            for c in range(w):
                o[c] = b * before[c] + a * now[c]
        else:
            for c in range(w):
                o[c] = now[c]


@njit(cache=True, nogil=True)
def gather_rows(A, idx, out):
    """``out[i] = A[idx[i]]`` (rows of a C-ordered 2-D array): ``np.take(A, idx, axis=0, out=out)``, about twice
    as fast for the few thousand short rows of the skipping envelope's candidates (a copy: the same bits)."""
    m = A.shape[1]
    for i in range(idx.shape[0]):
        src = A[idx[i]]
        dst = out[i]
        for c in range(m):
            dst[c] = src[c]
