"""Compiled kernels of the tiled far field of the deck-wide static correction (``bridge.correction_tile``).

The far field of the rows of tile ``T`` at a step is ``U_T c_T`` with the tile's coordinates
``c_T = sum_wheels W_T g`` (``g`` the wheel's consistent nodal loads; :mod:`cosim.bridge.residual_tiles`).
In a run it is added to the float32 deck fields after the near field
(:mod:`cosim.response.correction`), in the same way whether every row is evaluated or only the
candidate rows of the skipping envelope, so both give the same bits:

* :func:`tile_coefficients`: ``c`` of every tile at every buffered step (float32), the contacts of a
  block grouped by deck element and lateral coordinate, so that 4 combinations of the element's 12 rows
  of ``W`` are formed once per group and each contact adds 4 of them;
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
from cosim.response.correction import _local

CHUNK = 512
"""Columns of the coordinates per pass of :func:`tile_coefficients`: 2 KiB of every buffered step's row, 1 MiB for
the 512 steps of an envelope block, which stay in the second-level cache while every contact adds to them
(256 to 2048 measured alike; whole rows, 7.6 MiB, do not fit)."""


@njit(cache=True, nogil=True)
def _power_rows(Ci, b, G):
    """``G[d] = sum over the ACM terms a^d b^e of b^e Ci[term]`` (4, 12): the wheel's consistent loads per unit
    force are ``-sum_d a^d G[d]`` on a line ``b = const`` of an element (:mod:`cosim.numerics.acm` order of the
    terms: with ``a^0`` the terms 0, 2, 5, 9 (1, b, b^2, b^3), with ``a^1`` the terms 1, 4, 8, 11, with ``a^2``
    the terms 3, 7 and with ``a^3`` the terms 6, 10)."""
    b2 = b * b
    b3 = b2 * b
    for j in range(12):
        G[0, j] = Ci[0, j] + b * Ci[2, j] + b2 * Ci[5, j] + b3 * Ci[9, j]
        G[1, j] = Ci[1, j] + b * Ci[4, j] + b2 * Ci[8, j] + b3 * Ci[11, j]
        G[2, j] = Ci[3, j] + b * Ci[7, j]
        G[3, j] = Ci[6, j] + b * Ci[10, j]


@njit(cache=True, nogil=True, inline="always")
def _distinct4(a, b, c, d):
    """Four different steps (their rows of the coordinates can be updated in one pass)."""
    return a != b and a != c and a != d and b != c and b != d and c != d


@njit(cache=True, nogil=True)
def tile_coefficients(s, y, force, offsets, gx, gy, x0, y_mid, Cinv, group, enodes, W, C):
    """Coordinates ``C[b]`` (n_tiles k,) float32 of every tile at every step ``b`` of a block of contacts.

    A wheel at normalised coordinates ``(a, b)`` of element ``e`` puts the consistent loads
    ``g = -f P(a, b) C_e^-1`` (12,) on the element's plate DOFs, so its coordinates are ``g W_e`` (``W_e``
    the element's 12 rows of ``W``).  On a line ``b = const`` the ACM polynomial is a cubic in ``a``
    (:func:`_power_rows`), so ``g W_e = -f sum_d a^d Omega_d`` with ``Omega_d = G_d W_e`` (4 rows of the
    coordinate width): the contacts of a block are grouped by element and lateral coordinate ``b`` (a wheel
    keeps its lateral position for many steps), ``Omega`` is formed once per group (48 multiply-adds per
    coordinate) and each contact adds 4 multiply-adds per coordinate instead of 12.  The result is
    ``sum over contacts of g W_e`` to float32 rounding (the order of the sums differs from the plain
    product; the skipping and the full envelope both use these coordinates, so they keep the same bits).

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
    E = enodes.shape[0]
    el = np.empty(n, np.int64)
    step = np.empty(n, np.int64)
    av = np.empty(n)
    bv = np.empty(n)
    k0 = offsets[0]
    for b in range(nb):
        for k in range(offsets[b], offsets[b + 1]):
            e, a_, b_ = _local(s[k] + x0, y[k] + y_mid, gx, gy)
            el[k - k0] = e
            step[k - k0] = b
            av[k - k0] = a_
            bv[k - k0] = b_
    # contacts sorted by element (counting sort; within an element, in step and contact order)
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
    # the groups (element, lateral coordinate b) in element order, each with its contacts in step order
    done = np.zeros(n, np.bool_)
    g_e = np.empty(n, np.int64)
    g_b = np.empty(n)
    gptr = np.zeros(n + 1, np.int64)
    gcon = np.empty(n, np.int64)
    ng = 0
    nq = 0
    for e in range(E):
        a0, a1 = count[e], count[e + 1]
        for q0 in range(a0, a1):
            if done[order[q0]]:
                continue
            bq = bv[order[q0]]
            g_e[ng] = e
            g_b[ng] = bq
            for q in range(q0, a1):
                i = order[q]
                if done[i] or bv[i] != bq:
                    continue
                done[i] = True
                gcon[nq] = i
                nq += 1
            ng += 1
            gptr[ng] = nq
    # the power rows of every group and the four weights of every contact (float32, as they are used)
    Gf = np.empty((ng, 4, 12), np.float32)
    G = np.empty((4, 12))
    for g in range(ng):
        _power_rows(Cinv[group[g_e[g]]], g_b[g], G)
        for d in range(4):
            for j in range(12):
                Gf[g, d, j] = np.float32(G[d, j])
    wts = np.empty((max(nq, 1), 4), np.float32)
    for q in range(nq):
        i = gcon[q]
        a = av[i]
        f = -force[i + k0]
        wts[q, 0] = np.float32(f)
        wts[q, 1] = np.float32(f * a)
        wts[q, 2] = np.float32(f * a * a)
        wts[q, 3] = np.float32(f * a * a * a)
    # By chunks of CHUNK columns: a chunk of every row of C stays in the cache while all the groups add to it,
    # and up to four contacts of a group at as many steps share one pass over its Omega.  Every C[t, c]
    # receives the same additions, in the same order, as over whole rows one contact at a time (the same bits).
    width = W.shape[1]
    Om = np.empty((4, CHUNK), np.float32)
    for c0 in range(0, width, CHUNK):
        cw = min(CHUNK, width - c0)
        c1 = c0 + cw
        for g in range(ng):
            e = g_e[g]
            n0, n1, n2, n3 = 3 * enodes[e, 0], 3 * enodes[e, 1], 3 * enodes[e, 2], 3 * enodes[e, 3]
            W0, W1, W2 = W[n0, c0:c1], W[n0 + 1, c0:c1], W[n0 + 2, c0:c1]
            W3, W4, W5 = W[n1, c0:c1], W[n1 + 1, c0:c1], W[n1 + 2, c0:c1]
            W6, W7, W8 = W[n2, c0:c1], W[n2 + 1, c0:c1], W[n2 + 2, c0:c1]
            W9, W10, W11 = W[n3, c0:c1], W[n3 + 1, c0:c1], W[n3 + 2, c0:c1]
            for d in range(4):  # two passes of six terms (a loop writing one of more than 8 arrays is not vectorised)
                g0, g1, g2, g3, g4, g5 = Gf[g, d, 0], Gf[g, d, 1], Gf[g, d, 2], Gf[g, d, 3], Gf[g, d, 4], Gf[g, d, 5]
                g6, g7, g8 = Gf[g, d, 6], Gf[g, d, 7], Gf[g, d, 8]
                g9, g10, g11 = Gf[g, d, 9], Gf[g, d, 10], Gf[g, d, 11]
                Od = Om[d, :cw]
                for c in range(cw):
                    Od[c] = g0 * W0[c] + g1 * W1[c] + g2 * W2[c] + g3 * W3[c] + g4 * W4[c] + g5 * W5[c]
                for c in range(cw):
                    Od[c] = Od[c] + g6 * W6[c] + g7 * W7[c] + g8 * W8[c] + g9 * W9[c] + g10 * W10[c] + g11 * W11[c]
            O0, O1, O2, O3 = Om[0, :cw], Om[1, :cw], Om[2, :cw], Om[3, :cw]
            q = gptr[g]
            q1 = gptr[g + 1]
            while q < q1:
                ta = step[gcon[q]]
                w0, w1, w2, w3 = wts[q, 0], wts[q, 1], wts[q, 2], wts[q, 3]
                Ca = C[ta, c0:c1]
                if q + 3 < q1 and _distinct4(ta, step[gcon[q + 1]], step[gcon[q + 2]], step[gcon[q + 3]]):
                    # the next three contacts at three other steps: all four in one pass
                    v0, v1, v2, v3 = wts[q + 1, 0], wts[q + 1, 1], wts[q + 1, 2], wts[q + 1, 3]
                    x0_, x1, x2, x3 = wts[q + 2, 0], wts[q + 2, 1], wts[q + 2, 2], wts[q + 2, 3]
                    z0, z1, z2, z3 = wts[q + 3, 0], wts[q + 3, 1], wts[q + 3, 2], wts[q + 3, 3]
                    Cb = C[step[gcon[q + 1]], c0:c1]
                    Cc = C[step[gcon[q + 2]], c0:c1]
                    Cd = C[step[gcon[q + 3]], c0:c1]
                    for c in range(cw):
                        o0, o1, o2, o3 = O0[c], O1[c], O2[c], O3[c]
                        Ca[c] += w0 * o0 + w1 * o1 + w2 * o2 + w3 * o3
                        Cb[c] += v0 * o0 + v1 * o1 + v2 * o2 + v3 * o3
                        Cc[c] += x0_ * o0 + x1 * o1 + x2 * o2 + x3 * o3
                        Cd[c] += z0 * o0 + z1 * o1 + z2 * o2 + z3 * o3
                    q += 4
                elif q + 1 < q1 and step[gcon[q + 1]] != ta:  # the next contact at another step: both in one pass
                    v0, v1, v2, v3 = wts[q + 1, 0], wts[q + 1, 1], wts[q + 1, 2], wts[q + 1, 3]
                    Cb = C[step[gcon[q + 1]], c0:c1]
                    for c in range(cw):
                        o0, o1, o2, o3 = O0[c], O1[c], O2[c], O3[c]
                        Ca[c] += w0 * o0 + w1 * o1 + w2 * o2 + w3 * o3
                        Cb[c] += v0 * o0 + v1 * o1 + v2 * o2 + v3 * o3
                    q += 2
                else:
                    for c in range(cw):
                        Ca[c] += w0 * O0[c] + w1 * O1[c] + w2 * O2[c] + w3 * O3[c]
                    q += 1


@njit(cache=True, nogil=True)
def tile_bound(trows, tptr, UabsT, C, i0, i1, offsets, k, extra):
    """Add to ``extra`` (R,) the bound of the far field of every row over the steps ``i0 .. i1 - 1``.

    ``sum_p |U[r, p]| max_t |C[t, T(r) k + p]|`` over the steps with contacts, times ``(1 + 1.01 gamma_k)
    (1 + 1e-12)``: the float32 inner product :func:`tile_add` computes is within that of zero (the float64
    rounding of the bound itself, ``k`` terms, is far inside the ``1e-12``).  The rows are taken tile by tile
    (``trows``, ``tptr``; ``UabsT`` (k, R) float32 their ``|U|`` in that order), the sum over ``p`` (float64)
    vectorised over the tile's rows.  Returns False (nothing added) when no step of the run has a contact.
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
                acc[q] += np.float64(Up[q]) * cp
        for q in range(m):
            extra[trows[a0 + q]] += acc[q] * grow
    return True


@njit(cache=True, nogil=True)
def tile_add(Y, idx, i0, i1, offsets, U, row_tile, C, k, n_tiles):
    """``Y[t - i0, c] += fl(sum_p U[idx[c], p] C[t, T k + p])`` (float32, summed over ``p`` in order) for the
    steps ``t`` of ``i0 .. i1 - 1`` that have contacts; ``T`` the row's tile.

    The rows of ``idx`` are taken tile by tile (each tile's basis rows gathered transposed, so the sum for
    all its rows at a step is a run of vectorised axpys); every value has the bits of the plain loop.  A column
    whose ``idx`` is negative is left as it is (its far field is not needed).
    """
    nc = idx.shape[0]
    count = np.zeros(n_tiles + 1, np.int64)
    for c in range(nc):
        if idx[c] >= 0:
            count[row_tile[idx[c]] + 1] += 1
    for T in range(n_tiles):
        count[T + 1] += count[T]
    cols = np.empty(nc, np.int64)
    fill = count[:n_tiles].copy()
    for c in range(nc):
        if idx[c] < 0:
            continue
        T = row_tile[idx[c]]
        cols[fill[T]] = c
        fill[T] += 1
    nmax = 0
    for T in range(n_tiles):
        nmax = max(nmax, count[T + 1] - count[T])
    nmax = (nmax + 7) // 8 * 8  # whole vectors: the rows of a tile padded with zero basis rows
    UT = np.zeros((k, max(nmax, 8)), np.float32)
    acc = np.empty(max(nmax, 8), np.float32)
    acc2 = np.empty(max(nmax, 8), np.float32)
    acc3 = np.empty(max(nmax, 8), np.float32)
    acc4 = np.empty(max(nmax, 8), np.float32)
    steps = np.empty(max(i1 - i0, 1), np.int64)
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
        nt = 0  # the steps with contacts, four (then two, one) per pass over the tile's basis rows
        for t in range(i0, i1):
            if offsets[t + 1] != offsets[t]:
                steps[nt] = t
                nt += 1
        j = 0
        while j + 3 < nt:  # four steps per pass over the basis rows, then two, then one
            ta, tb, tc, td = steps[j], steps[j + 1], steps[j + 2], steps[j + 3]
            Ca, Cb, Cc, Cd = C[ta], C[tb], C[tc], C[td]
            for q in range(mp):
                acc[q] = np.float32(0.0)
                acc2[q] = np.float32(0.0)
                acc3[q] = np.float32(0.0)
                acc4[q] = np.float32(0.0)
            for p in range(k):
                ca, cb, cc, cd = Ca[base + p], Cb[base + p], Cc[base + p], Cd[base + p]
                Up = UT[p, :mp]
                for q in range(mp):
                    u = Up[q]
                    acc[q] += ca * u
                    acc2[q] += cb * u
                    acc3[q] += cc * u
                    acc4[q] += cd * u
            Ya, Yb, Yc, Yd = Y[ta - i0], Y[tb - i0], Y[tc - i0], Y[td - i0]
            for q in range(m):
                c = cols[a0 + q]
                Ya[c] += acc[q]
                Yb[c] += acc2[q]
                Yc[c] += acc3[q]
                Yd[c] += acc4[q]
            j += 4
        for jj in range(j, nt - 1, 2):
            ta, tb = steps[jj], steps[jj + 1]
            Ca, Cb = C[ta], C[tb]
            for q in range(mp):
                acc[q] = np.float32(0.0)
                acc2[q] = np.float32(0.0)
            for p in range(k):
                ca = Ca[base + p]
                cb = Cb[base + p]
                Up = UT[p, :mp]
                for q in range(mp):
                    u = Up[q]
                    acc[q] += ca * u
                    acc2[q] += cb * u
            Ya, Yb = Y[ta - i0], Y[tb - i0]
            for q in range(m):
                Ya[cols[a0 + q]] += acc[q]
            for q in range(m):
                Yb[cols[a0 + q]] += acc2[q]
        if nt % 2:
            t = steps[nt - 1]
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
