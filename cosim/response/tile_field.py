"""Compiled kernels of the tiled far field of the deck-wide static correction (``bridge.correction_tile``).

The far field of the rows of tile ``T`` at a step is ``U_T c_T`` with the tile's coordinates
``c_T = sum_wheels W_T g`` (``g`` the wheel's consistent nodal loads; :mod:`cosim.bridge.residual_tiles`).
In a run it is added to the float32 deck fields after the near field
(:mod:`cosim.response.correction`), in the same way whether every row is evaluated or only the
candidate rows of the skipping envelope, so both give the same bits:

* :func:`tile_coefficients`: ``c`` of every tile at every buffered step (float32), the contacts of a
  block grouped by deck element so that the element's 12 rows of ``W`` are gathered once per block;
* :func:`tile_bound`: ``sum_p |U_rp| max_t |c_Tp|`` of every row over a run of steps, times the
  rounding headroom of a float32 inner product of ``k`` terms (Higham, *Accuracy and Stability of
  Numerical Algorithms*, 2nd ed., 2002, eq. 3.5), added to the residual bound of the skipping envelope
  (:func:`cosim.response.envelope_kernel.block_candidates`, with one more float32 addition per row);
* :func:`tile_add`: ``Y[t, c] += fl(U_r . c_T(t))`` for the rows ``idx`` of the fields, the inner product
  of every row and step summed over ``p`` in order (the rows of a tile processed together).

Steps without on-deck contacts get nothing added (not even a zero, whose sign could change a -0.0).
"""

from __future__ import annotations

import numpy as np

from cosim.numerics import njit
from cosim.response.correction import _terms


@njit(cache=True, nogil=True)
def tile_coefficients(s, y, force, offsets, gx, gy, x0, y_mid, Cinv, group, enodes, W, C):
    """Coordinates ``C[b]`` (n_tiles k,) float32 of every tile at every step ``b`` of a block of contacts.

    Parameters
    ----------
    s, y, force, offsets
        The on-deck vertical contacts of the block (:func:`cosim.response.correction.selected_block`).
    gx, gy, x0, y_mid
        Deck grid lines [m], the deck start and centreline [m].
    Cinv
        (G, 12, 12) ``C^-1`` of the ACM element of each size group; ``group`` (E,) the element's group.
    enodes
        (E, 4) corner nodes of every element (the DOF order of ``Cinv``: 4 corners x (w, rx, ry)).
    W
        (3 N, n_tiles k) float32 coordinates per unit load on every plate DOF.
    C
        (nb, n_tiles k) float32, overwritten (``nb = len(offsets) - 1``).
    """
    nb = offsets.shape[0] - 1
    n = offsets[nb] - offsets[0]
    for b in range(nb):
        C[b, :] = np.float32(0.0)
    if n == 0:
        return
    # contacts sorted by element (counting sort; within an element, in step and contact order)
    E = enodes.shape[0]
    el = np.empty(n, np.int64)
    step = np.empty(n, np.int64)
    g = np.empty((n, 12))
    P = np.empty(12)
    k0 = offsets[0]
    for b in range(nb):
        for k in range(offsets[b], offsets[b + 1]):
            e = _terms(s[k] + x0, y[k] + y_mid, gx, gy, P)
            el[k - k0] = e
            step[k - k0] = b
            Ci = Cinv[group[e]]
            f = force[k]
            for j in range(12):
                acc = 0.0
                for i in range(12):
                    acc += P[i] * Ci[i, j]
                g[k - k0, j] = -f * acc
    count = np.zeros(E + 1, np.int64)
    for i in range(n):
        count[el[i] + 1] += 1
    for e in range(E):
        count[e + 1] += count[e]
    order = np.empty(n, np.int64)
    fill = count[:E].copy()
    for i in range(n):
        order[fill[el[i]]] = i
        fill[el[i]] += 1
    width = W.shape[1]
    Wl = np.empty((12, width), np.float32)  # the element's 12 rows of W, contiguous (read once per element)
    for e in range(E):
        a0, a1 = count[e], count[e + 1]
        if a0 == a1:
            continue
        for a in range(4):
            for d in range(3):
                Wl[3 * a + d, :] = W[3 * enodes[e, a] + d]
        W0, W1, W2, W3, W4, W5 = Wl[0], Wl[1], Wl[2], Wl[3], Wl[4], Wl[5]
        W6, W7, W8, W9, W10, W11 = Wl[6], Wl[7], Wl[8], Wl[9], Wl[10], Wl[11]
        for q in range(a0, a1):
            i = order[q]
            gi = g[i]
            v0, v1, v2, v3 = np.float32(gi[0]), np.float32(gi[1]), np.float32(gi[2]), np.float32(gi[3])
            v4, v5, v6, v7 = np.float32(gi[4]), np.float32(gi[5]), np.float32(gi[6]), np.float32(gi[7])
            v8, v9, v10, v11 = np.float32(gi[8]), np.float32(gi[9]), np.float32(gi[10]), np.float32(gi[11])
            Cb = C[step[i]]
            for c in range(width):
                Cb[c] += (v0 * W0[c] + v1 * W1[c] + v2 * W2[c] + v3 * W3[c] + v4 * W4[c] + v5 * W5[c]
                          + v6 * W6[c] + v7 * W7[c] + v8 * W8[c] + v9 * W9[c] + v10 * W10[c] + v11 * W11[c])


@njit(cache=True, nogil=True)
def tile_bound(trows, tptr, UabsT, C, i0, i1, offsets, k, extra):
    """Add to ``extra`` (R,) the bound of the far field of every row over the steps ``i0 .. i1 - 1``.

    ``sum_p |U[r, p]| max_t |C[t, T(r) k + p]|`` over the steps with contacts, times ``(1 + 1.01 gamma_k)
    (1 + 1e-12)``: the float32 inner product :func:`tile_add` computes is within that of zero (the float64
    rounding of the bound itself, ``k`` terms, is far inside the ``1e-12``).  The rows are taken tile by tile
    (``trows``, ``tptr``; ``UabsT`` (k, R) their ``|U|`` in that order), the sum over ``p`` vectorised over the
    tile's rows.  Returns False (nothing added) when no step of the run has a contact.
    """
    width = C.shape[1]
    cmax = np.zeros(width)
    anyc = False
    for t in range(i0, i1):
        if offsets[t + 1] == offsets[t]:
            continue
        anyc = True
        Ct = C[t]
        for c in range(width):
            cmax[c] = max(cmax[c], abs(np.float64(Ct[c])))
    if not anyc:
        return False
    u = 2.0 ** -24
    grow = (1.0 + 1.01 * k * u / (1.0 - k * u)) * (1.0 + 1e-12)
    n_tiles = tptr.shape[0] - 1
    nmax = 0
    for T in range(n_tiles):
        nmax = max(nmax, tptr[T + 1] - tptr[T])
    acc = np.empty(max(nmax, 1))
    for T in range(n_tiles):
        a0, a1 = tptr[T], tptr[T + 1]
        m = a1 - a0
        if m == 0:
            continue
        for q in range(m):
            acc[q] = 0.0
        base = T * k
        for p in range(k):
            cp = cmax[base + p]
            if cp == 0.0:
                continue
            Up = UabsT[p, a0:a1]
            for q in range(m):
                acc[q] += Up[q] * cp
        for q in range(m):
            extra[trows[a0 + q]] += acc[q] * grow
    return True


@njit(cache=True, nogil=True)
def tile_add(Y, idx, i0, i1, offsets, U, row_tile, C, k, n_tiles):
    """``Y[t - i0, c] += fl(sum_p U[idx[c], p] C[t, T k + p])`` (float32, summed over ``p`` in order) for the
    steps ``t`` of ``i0 .. i1 - 1`` that have contacts; ``T`` the row's tile.

    The rows of ``idx`` are taken tile by tile (each tile's basis rows gathered transposed, so the sum for
    all its rows at a step is a run of vectorised axpys); every value has the bits of the plain loop.
    """
    nc = idx.shape[0]
    count = np.zeros(n_tiles + 1, np.int64)
    for c in range(nc):
        count[row_tile[idx[c]] + 1] += 1
    for T in range(n_tiles):
        count[T + 1] += count[T]
    cols = np.empty(nc, np.int64)
    fill = count[:n_tiles].copy()
    for c in range(nc):
        T = row_tile[idx[c]]
        cols[fill[T]] = c
        fill[T] += 1
    nmax = 0
    for T in range(n_tiles):
        nmax = max(nmax, count[T + 1] - count[T])
    nmax = (nmax + 7) // 8 * 8  # whole vectors: the rows of a tile padded with zero basis rows
    UT = np.zeros((k, max(nmax, 8)), np.float32)
    acc = np.empty(max(nmax, 8), np.float32)
    for T in range(n_tiles):
        a0, a1 = count[T], count[T + 1]
        m = a1 - a0
        if m == 0:
            continue
        mp = (m + 7) // 8 * 8
        for q in range(m):
            r = idx[cols[a0 + q]]
            for p in range(k):
                UT[p, q] = U[r, p]
        for q in range(m, mp):
            for p in range(k):
                UT[p, q] = np.float32(0.0)
        base = T * k
        for t in range(i0, i1):
            if offsets[t + 1] == offsets[t]:
                continue
            Ct = C[t]
            for q in range(mp):
                acc[q] = np.float32(0.0)
            for p in range(k):
                cp = Ct[base + p]
                Up = UT[p, :mp]
                for q in range(mp):
                    acc[q] += cp * Up[q]
            Yt = Y[t - i0]
            for q in range(m):
                Yt[cols[a0 + q]] += acc[q]
