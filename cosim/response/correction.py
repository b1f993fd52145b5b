"""Static correction of the deck outputs during a run: the residual of the truncated modes under the wheels.

Every deck output is its modal part plus the quasi-static response of the modes left out to the
tyre forces of the step (:mod:`cosim.bridge.residual`, mode acceleration):

    y(t) = S Phi q(t) + sum_wheels P_k(t) H_e(k) P_acm(s_k, t_k)

with ``P_k`` the tyre force [N, + down] the coupled solve computed at the step, ``e(k)`` the deck
element under the wheel and ``(s_k, t_k)`` its local coordinates.  The correction is one-way: the
contact stays on the modal surface (the wheels ride on ``Phi q``; the local slab deflection under
them is not fed back into the vehicle dynamics).

Two evaluations, both compiled (numba) and fed with the on-deck vertical contacts of a block of
steps (:class:`cosim.coupling.integrator.BlockResult`: ``deck_s`` from the bridge start, ``deck_y``
from the deck centreline, ``deck_force``, ``offsets``):

* :func:`selected_block`: the exact residual (no cut-off) of the selected node and element outputs,
  ``(nb, ns)`` per block, for the stored histories;
* :func:`field_block`: the residual of every output row with the cut-off of the
  :class:`~cosim.bridge.residual.ResidualInfluence`, added in place to the float32 deck fields of
  the envelope (``(k, R)``, one row per step), followed by :func:`envelope_update`.

On a line ``b = const`` of an element the ACM polynomial is a cubic in ``a``, and a wheel keeps its lateral
position for many steps: the contacts of a block are grouped by element and lateral coordinate
(:func:`_groups`), each group's four lines of the element's influence are formed once (:func:`_lines`), and
each contact then costs 4 multiply-adds per output instead of 12 (:func:`_apply`).
"""

from __future__ import annotations

import time

import numpy as np

from cosim.numerics import njit
from cosim.numerics.grid import cell, cell_scale

# ----------------------------------------------------------------------------------------------
# compiled kernels
# ----------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _cell(x, g, scale):
    """Cell index of ``x`` on grid lines ``g``: ``clip(searchsorted(g, x, "right") - 1, 0, len(g) - 2)``, by the
    guess and walk of :func:`cosim.numerics.grid.cell` (``scale`` its :func:`~cosim.numerics.grid.cell_scale`;
    NaN: the last cell, as ``searchsorted`` gives)."""
    if np.isnan(x):
        return g.shape[0] - 2
    return cell(g, x, scale)


@njit(cache=True, nogil=True, inline="always")
def _local_s(x, y, gx, gy, fx, fy):
    """:func:`_local` with the grids' :func:`~cosim.numerics.grid.cell_scale` ``fx``, ``fy`` given."""
    i = _cell(x, gx, fx)
    j = _cell(y, gy, fy)
    a = min(max(2.0 * (x - gx[i]) / (gx[i + 1] - gx[i]) - 1.0, -1.0), 1.0)
    b = min(max(2.0 * (y - gy[j]) / (gy[j + 1] - gy[j]) - 1.0, -1.0), 1.0)
    return j * (gx.shape[0] - 1) + i, a, b


@njit(cache=True, nogil=True, inline="always")
def _local(x, y, gx, gy):
    """Element index and normalised coordinates ``(e, a, b)``, ``a, b`` in [-1, 1], of deck point ``(x, y)``."""
    return _local_s(x, y, gx, gy, cell_scale(gx), cell_scale(gy))


@njit(cache=True, nogil=True)
def _terms(x, y, gx, gy, out):
    """ACM polynomial terms (12,) at deck point ``(x, y)`` into ``out``; returns the element index."""
    e, a, b = _local(x, y, gx, gy)
    a2 = a * a
    b2 = b * b
    out[0] = 1.0
    out[1] = a
    out[2] = b
    out[3] = a2
    out[4] = a * b
    out[5] = b2
    out[6] = a2 * a
    out[7] = a2 * b
    out[8] = a * b2
    out[9] = b2 * b
    out[10] = a2 * a * b
    out[11] = a * b2 * b
    return e


@njit(cache=True, nogil=True)
def contact_cells(s, y, gx, gy, x0, y_mid, ce, ca, cb):
    """The element and local coordinates of every contact, as :func:`_local` gives them, into ``ce`` (P,) int64
    and ``ca``, ``cb`` (P,) float64 (``s`` from the bridge start, ``y`` from the deck centreline [m]).

    The kernels of the skipping envelope share them: each flush looks its contacts up once, not once per
    kernel and run (a lookup is a guess and a short walk on each grid and two divisions).
    """
    fx, fy = cell_scale(gx), cell_scale(gy)
    for k in range(s.shape[0]):
        e, a_, b_ = _local_s(s[k] + x0, y[k] + y_mid, gx, gy, fx, fy)
        ce[k] = e
        ca[k] = a_
        cb[k] = b_


@njit(cache=True, nogil=True)
def selected_block(s, y, force, offsets, gx, gy, x0, y_mid, Hsel, out):
    """Exact residual of the selected outputs at every step of a block, into ``out`` (nb, ns).

    Parameters
    ----------
    s, y, force
        (P,) on-deck vertical contacts of the block: path position from the bridge start [m],
        lateral position from the deck centreline [m], tyre force [N, + down].
    offsets
        (nb + 1,) step ``b`` has the contacts ``offsets[b]:offsets[b + 1]``.
    gx, gy
        Deck grid lines [m]; ``x0 = gx[0]``, ``y_mid`` the deck centreline [m].
    Hsel
        (E, 12, ns) residual per unit force of every selected output, per element and ACM term.
    out
        (nb, ns) float64, overwritten.
    """
    nb = offsets.shape[0] - 1
    ns = Hsel.shape[2]
    P = np.empty(12)
    for b in range(nb):
        ob = out[b]
        for i in range(ns):
            ob[i] = 0.0
        for k in range(offsets[b], offsets[b + 1]):
            e = _terms(s[k] + x0, y[k] + y_mid, gx, gy, P)
            f = force[k]
            He = Hsel[e]
            # ob += c_j H_j for j = 0 .. 11 in turn, as two passes of six terms summed left to right
            # (the same roundings in the same order)
            c0, c1, c2, c3, c4, c5 = f * P[0], f * P[1], f * P[2], f * P[3], f * P[4], f * P[5]
            c6, c7, c8, c9, c10, c11 = f * P[6], f * P[7], f * P[8], f * P[9], f * P[10], f * P[11]
            H0, H1, H2, H3, H4, H5 = He[0], He[1], He[2], He[3], He[4], He[5]
            H6, H7, H8, H9, H10, H11 = He[6], He[7], He[8], He[9], He[10], He[11]
            for i in range(ns):
                ob[i] = ob[i] + c0 * H0[i] + c1 * H1[i] + c2 * H2[i] + c3 * H3[i] + c4 * H4[i] + c5 * H5[i]
            for i in range(ns):
                ob[i] = ob[i] + c6 * H6[i] + c7 * H7[i] + c8 * H8[i] + c9 * H9[i] + c10 * H10[i] + c11 * H11[i]


TINY: float = 1e-20
"""Relative size below which a coefficient of the float32 field sums is taken as zero (``|a|, |b| <= 1``;
smaller products would only make float32 subnormals, which are slow)."""


@njit(cache=True, nogil=True, inline="always")
def _f32(v, ref):
    """``float32(v)``, or 0 when ``|v| <= TINY ref``."""
    return np.float32(v) if abs(v) > TINY * ref else np.float32(0.0)


@njit(cache=True, nogil=True)
def _lines(H, n, b, Hd):
    """The influence of an element on the line ``b = const``, by power of ``a``: ``Hd[d n:(d + 1) n]`` (float32).

    On that line the ACM polynomial (:mod:`cosim.numerics.acm`, terms
    ``1, a, b, a^2, ab, b^2, a^3, a^2 b, a b^2, b^3, a^3 b, a b^3``) is a cubic in ``a``, so
    ``sum_j P_j H_j = sum_d a^d Hd_d`` with ``Hd_0 = H_0 + b H_2 + b^2 H_5 + b^3 H_9``,
    ``Hd_1 = H_1 + b H_4 + b^2 H_8 + b^3 H_11``, ``Hd_2 = H_3 + b H_7``, ``Hd_3 = H_6 + b H_10``
    (float32, summed left to right; ``H`` the element's 12 term-major runs of ``n`` entries).  A wheel keeps
    its lateral position over many steps, so the contacts of a block share these lines, and each contact
    then costs 4 multiply-adds per entry instead of 12 (:func:`_apply`).  ``H`` and ``Hd`` are views of exactly
    the element's block (each loop reads at most four views and writes one: vectorised, see
    :func:`_apply`).
    """
    b1 = _f32(b, 1.0)
    b2 = _f32(b * b, 1.0)
    b3 = _f32(b * b * b, 1.0)
    H0, H1, H2, H3 = H[0:n], H[n:2 * n], H[2 * n:3 * n], H[3 * n:4 * n]
    H4, H5, H6, H7 = H[4 * n:5 * n], H[5 * n:6 * n], H[6 * n:7 * n], H[7 * n:8 * n]
    H8, H9, H10, H11 = H[8 * n:9 * n], H[9 * n:10 * n], H[10 * n:11 * n], H[11 * n:12 * n]
    D0, D1, D2, D3 = Hd[0:n], Hd[n:2 * n], Hd[2 * n:3 * n], Hd[3 * n:4 * n]
    for r in range(n):
        D0[r] = H0[r] + b1 * H2[r] + b2 * H5[r] + b3 * H9[r]
    for r in range(n):
        D1[r] = H1[r] + b1 * H4[r] + b2 * H8[r] + b3 * H11[r]
    for r in range(n):
        D2[r] = H3[r] + b1 * H7[r]
    for r in range(n):
        D3[r] = H6[r] + b1 * H10[r]


@njit(cache=True, nogil=True)
def _apply(Hd, n, f, a, t):
    """``t[:n] = w_0 Hd_0 + w_1 Hd_1 + w_2 Hd_2 + w_3 Hd_3`` (float32, left to right) with ``w_d = f a^d``: the
    residual of a wheel of force ``f`` [N] at ``a`` on the lines of :func:`_lines`.

    ``Hd`` and ``t`` are views of exactly the block (LLVM vectorises a loop only when it can check at run time
    that the written array does not overlap the others, which it gives up on past eight such checks; with
    offsets into the whole arrays it did not vectorise at all: 5x slower).
    """
    ref = abs(f)
    w0 = _f32(f, ref)
    w1 = _f32(f * a, ref)
    w2 = _f32(f * (a * a), ref)
    w3 = _f32(f * (a * a * a), ref)
    D0, D1, D2, D3 = Hd[0:n], Hd[n:2 * n], Hd[2 * n:3 * n], Hd[3 * n:4 * n]
    for r in range(n):
        t[r] = w0 * D0[r] + w1 * D1[r] + w2 * D2[r] + w3 * D3[r]


@njit(cache=True, nogil=True)
def _groups(key, bv, n_keys, gid):
    """Group contacts by ``(key, b)``: ``gid[i]`` the group of contact ``i`` (first-seen order); returns
    ``(n_groups, group_key, group_b)``.  ``key`` is the element (or its slot), ``bv`` the lateral coordinate."""
    n = key.shape[0]
    head = np.full(n_keys, -1, np.int64)
    nxt = np.empty(max(n, 1), np.int64)
    gkey = np.empty(max(n, 1), np.int64)
    gb = np.empty(max(n, 1))
    ng = 0
    for i in range(n):
        e = key[i]
        g = head[e]
        while g >= 0 and gb[g] != bv[i]:
            g = nxt[g]
        if g < 0:
            g = ng
            gkey[g] = e
            gb[g] = bv[i]
            nxt[g] = head[e]
            head[e] = g
            ng += 1
        gid[i] = g
    return ng, gkey, gb


@njit(cache=True, nogil=True)
def _group_offsets(gkey, ng, kptr):
    """Where each of ``ng`` groups' lines go: ``goff`` (ng + 1,), four entries per entry of the group's key
    (key ``c`` owns ``kptr[c]:kptr[c + 1]``), and the largest entry count of a group."""
    goff = np.empty(ng + 1, np.int64)
    goff[0] = 0
    nmax = 0
    for g in range(ng):
        m = kptr[gkey[g] + 1] - kptr[gkey[g]]
        goff[g + 1] = goff[g] + 4 * m
        nmax = max(nmax, m)
    return goff, nmax


@njit(cache=True, nogil=True)
def _group_lines(s, y, k0, k1, gx, gy, x0, y_mid, keymap, kptr, H):
    """The contacts ``k0 .. k1 - 1`` grouped by (key, lateral coordinate), and every group's lines.

    ``keymap`` (E,) maps the contact's element to its key (the element itself, or its slot in a run), key
    ``c`` owning the entries ``kptr[c]:kptr[c + 1]`` of the term-major influence ``H`` (12 runs each).
    Returns ``(av, gid, gkey, goff, Hd, nmax)``: the contacts' ``a`` and group, each group's key and its
    lines ``Hd[goff[g]:goff[g + 1]]`` (:func:`_lines`), and the largest entry count of a group.
    """
    nk = k1 - k0
    key = np.empty(max(nk, 1), np.int64)
    av = np.empty(max(nk, 1))
    bv = np.empty(max(nk, 1))
    for k in range(k0, k1):
        e, a_, b_ = _local(s[k] + x0, y[k] + y_mid, gx, gy)
        key[k - k0] = keymap[e]
        av[k - k0] = a_
        bv[k - k0] = b_
    gid = np.empty(max(nk, 1), np.int64)
    ng, gkey, gb = _groups(key[:nk], bv[:nk], max(kptr.shape[0] - 1, 1), gid)
    goff, nmax = _group_offsets(gkey, ng, kptr)
    Hd = np.empty(max(goff[ng], 1), np.float32)
    for g in range(ng):
        o, o1 = kptr[gkey[g]], kptr[gkey[g] + 1]
        if o1 > o:
            _lines(H[12 * o:12 * o1], o1 - o, gb[g], Hd[goff[g]:goff[g + 1]])
    return av, gid, gkey, goff, Hd, nmax


@njit(cache=True, nogil=True)
def _add_runs(Yb, t, rstart, rlen):
    """Add ``t`` to the runs (``rstart``, ``rlen``) of consecutive rows of ``Yb``."""
    pos = 0
    for q in range(rstart.shape[0]):
        r0 = rstart[q]
        m = rlen[q]
        Yq = Yb[r0:r0 + m]
        tq = t[pos:pos + m]
        for r in range(m):
            Yq[r] += tq[r]
        pos += m


@njit(cache=True, nogil=True)
def field_block(s, y, force, offsets, gx, gy, x0, y_mid, ptr, Ht, rptr, rstart, rlen, Y):
    """Add the cut-off residual of every output row to the deck fields ``Y`` (nb, R) float32, in place.

    ``ptr, Ht, rptr, rstart, rlen`` are the influence of a
    :class:`~cosim.bridge.residual.ResidualInfluence` packed by :func:`pack_influence`: element ``e``
    has ``n_e = ptr[e + 1] - ptr[e]`` rows, for ACM term ``j`` the values
    ``Ht[12 ptr[e] + j n_e : 12 ptr[e] + (j + 1) n_e]`` (so the lines of :func:`_lines` are runs of
    vectorised sums), and its rows form the runs ``rptr[e]:rptr[e + 1]`` of consecutive output rows
    starting at ``rstart`` with ``rlen`` rows each (rows near an element are a few contiguous stretches of
    the node-major numbering, so the result is added with contiguous, vectorised loads and stores
    instead of a scatter).  The contacts of the block are grouped by element and lateral coordinate: each
    group's lines (:func:`_lines`) are formed once, and each contact adds :func:`_apply` of its group, in the
    order of the steps and contacts.  Other arguments as :func:`selected_block`.
    """
    nb = offsets.shape[0] - 1
    k0 = offsets[0]
    n = offsets[nb] - k0
    if n <= 0:
        return
    av, gid, gkey, goff, Hd, nmax = _group_lines(s, y, k0, k0 + n, gx, gy, x0, y_mid,
                                                 np.arange(ptr.shape[0] - 1), ptr, Ht)
    tmp = np.empty(max(nmax, 1), np.float32)
    for b in range(nb):
        Yb = Y[b]
        for k in range(offsets[b], offsets[b + 1]):
            g = gid[k - k0]
            e = gkey[g]
            m = ptr[e + 1] - ptr[e]
            _apply(Hd[goff[g]:goff[g + 1]], m, force[k], av[k - k0], tmp[:m])
            _add_runs(Yb, tmp[:m], rstart[rptr[e]:rptr[e + 1]], rlen[rptr[e]:rptr[e + 1]])


@njit(cache=True, nogil=True)
def residual_run(ce, force, offsets, b0, b1, ptr, Hm, rptr, rstart, rlen, eslot, els, Fe, acc, extra):
    """A bound of the field residual of every output row over the steps ``b0 .. b1 - 1`` (the skipping envelope).

    The residual that :func:`field_block` adds to row ``r`` at a step is a sum over the step's
    contacts of float32 values ``t_k = sum_d w_d Hd_d`` (:func:`_apply`, :func:`_lines`) with
    ``|w_d| <= |f_k| |a|^d (1 + u)`` and ``|Hd_d| <= (1 + gamma_4) (1 + u) sum |b|^e |H_j|`` over its terms
    (``|a|, |b| <= 1``), so ``|t_k| <= (1 + 2 gamma_13) |f_k| Hm[e_k, r]`` with ``Hm = sum_j |H_j|`` of the
    float32 influence.  With ``F_e`` the largest sum of ``|f_k|`` over the contacts in element ``e`` at one step
    of the run, ``extra[r] = sum_e F_e Hm[e, r]`` bounds the residual of row ``r`` at every step of the
    run (the caller adds the headroom of the float32 sums).

    Parameters
    ----------
    ce, force, offsets
        The buffered contacts: their elements (:func:`contact_cells`), forces and step offsets
        (:func:`field_block`).
    b0, b1
        The run of steps.
    ptr, rptr, rstart, rlen
        The packed influence (:func:`pack_influence`).
    Hm
        (nnz,) float64: ``sum_j |H_j|`` of every influence entry (float32 values, as :func:`field_block` uses them).
    eslot
        (E,) int64, -1 on entry for every element; set to the element's slot in ``els`` (the caller
        resets it afterwards).
    els, Fe, acc
        (E,) int64 / float64 / float64 work: the touched elements, their ``F_e``, per-step sums.
    extra
        (R,) float64 output, overwritten.

    Returns
    -------
    (n_touched, p_max): elements touched, and the largest number of contacts at one step.
    """
    for r in range(extra.shape[0]):
        extra[r] = 0.0
    ne = 0
    pmax = 0
    for b in range(b0, b1):
        k0, k1 = offsets[b], offsets[b + 1]
        pmax = max(pmax, k1 - k0)
        for k in range(k0, k1):
            e = ce[k]
            if eslot[e] < 0:
                eslot[e] = ne
                els[ne] = e
                Fe[ne] = 0.0
                acc[ne] = 0.0
                ne += 1
            acc[eslot[e]] += abs(force[k])
        for k in range(k0, k1):
            sl = eslot[ce[k]]
            Fe[sl] = max(Fe[sl], acc[sl])
        for k in range(k0, k1):
            acc[eslot[ce[k]]] = 0.0
    for i in range(ne):
        e = els[i]
        F = Fe[i]
        h = ptr[e]
        for q in range(rptr[e], rptr[e + 1]):
            r0 = rstart[q]
            for r in range(r0, r0 + rlen[q]):
                extra[r] += F * Hm[h]
                h += 1
    return ne, pmax


@njit(cache=True, nogil=True)
def select_positions(els, ne, ptr, rptr, rstart, rlen, idx, col):
    """The influence entries of the touched elements ``els[:ne]`` whose rows are among ``idx`` (the rows of the
    fields' columns: row ``idx[c]`` is column ``c``; a row given twice has the last of its columns), and the runs
    of consecutive columns they form.

    ``col`` (R,) int64 is work, -1 everywhere on entry and on return.

    Returns
    -------
    soff, pos, rptr_, run_q, run_c, run_n
        Element ``els[i]`` has the entries ``soff[i]:soff[i + 1]``, at the positions ``pos`` in its influence
        block; they form the runs ``rptr_[i]:rptr_[i + 1]``, run ``g`` the element's listed entries
        ``run_q[g] .. run_q[g] + run_n[g] - 1`` (counted within the element) at the columns ``run_c[g] ..``.
    """
    for c in range(idx.shape[0]):
        col[idx[c]] = c
    total = 0
    for i in range(ne):
        total += ptr[els[i] + 1] - ptr[els[i]]
    soff = np.empty(ne + 1, np.int64)
    pos = np.empty(total, np.int64)
    rptr_ = np.empty(ne + 1, np.int64)
    run_q = np.empty(max(total, 1), np.int64)
    run_c = np.empty(max(total, 1), np.int64)
    run_n = np.empty(max(total, 1), np.int64)
    n = 0
    g = 0
    for i in range(ne):
        e = els[i]
        soff[i] = n
        rptr_[i] = g
        p = 0
        last = -2  # column of the element's previous listed entry
        for q in range(rptr[e], rptr[e + 1]):
            r0 = rstart[q]
            for r in range(r0, r0 + rlen[q]):
                c = col[r]
                if c >= 0:
                    pos[n] = p
                    if c == last + 1 and g > rptr_[i]:
                        run_n[g - 1] += 1
                    else:
                        run_q[g] = n - soff[i]
                        run_c[g] = c
                        run_n[g] = 1
                        g += 1
                    last = c
                    n += 1
                p += 1
    soff[ne] = n
    rptr_[ne] = g
    for c in range(idx.shape[0]):
        col[idx[c]] = -1
    return soff, pos, rptr_, run_q, run_c, run_n


@njit(cache=True, nogil=True)
def _lines_at(Ht, o, n, pos, b, Hd):
    """:func:`_lines` of the entries ``pos`` (m,) of an element's block (``n`` entries from ``o`` of the
    term-major influence ``Ht``): ``Hd[d m:(d + 1) m]``, the same sums of the same float32 values, read in place."""
    m = pos.shape[0]
    b1 = _f32(b, 1.0)
    b2 = _f32(b * b, 1.0)
    b3 = _f32(b * b * b, 1.0)
    H = Ht[12 * o:12 * (o + n)]
    H0, H1, H2, H3 = H[0:n], H[n:2 * n], H[2 * n:3 * n], H[3 * n:4 * n]
    H4, H5, H6, H7 = H[4 * n:5 * n], H[5 * n:6 * n], H[6 * n:7 * n], H[7 * n:8 * n]
    H8, H9, H10, H11 = H[8 * n:9 * n], H[9 * n:10 * n], H[10 * n:11 * n], H[11 * n:12 * n]
    D0, D1, D2, D3 = Hd[0:m], Hd[m:2 * m], Hd[2 * m:3 * m], Hd[3 * m:4 * m]
    for q in range(m):
        p = pos[q]
        D0[q] = H0[p] + b1 * H2[p] + b2 * H5[p] + b3 * H9[p]
        D1[q] = H1[p] + b1 * H4[p] + b2 * H8[p] + b3 * H11[p]
        D2[q] = H3[p] + b1 * H7[p]
        D3[q] = H6[p] + b1 * H10[p]


@njit(cache=True, nogil=True)
def field_block_sel(ce, ca, cb, force, offsets, b0, b1, ptr, Ht, eslot, els, soff, pos, rptr_, run_q, run_c, run_n,
                    Y):
    """:func:`field_block` for the steps ``b0 .. b1 - 1``, into the fields ``Y`` (b1 - b0, nc) float32 of some rows.

    Only the influence entries listed by :func:`select_positions` (``eslot`` gives each contacted
    element's list) are evaluated, each as :func:`field_block` does (the lines of the group of the contact's
    element and lateral coordinate, then :func:`_apply`; both elementwise, so the same values whatever entries
    are listed) and added in the order of the contacts: every value has the bits of :func:`field_block`.
    ``ce, ca, cb``: the contacts' elements and local coordinates (:func:`contact_cells`); ``els``: the touched
    elements (slot ``i`` of ``soff`` is element ``els[i]``); ``soff, pos, rptr_, run_q, run_c, run_n``: their
    listed entries and the runs of consecutive columns these form (:func:`select_positions`).

    Each group's lines are formed from the listed entries of its element, read in place (:func:`_lines_at`;
    a few kilobytes that stay in cache over the run), so each contact's evaluation is a vectorised sweep
    over exactly the entries wanted; the result is added to ``Y`` by runs of consecutive columns
    (contiguous, vectorised) rather than entry by entry.
    """
    ne = soff.shape[0] - 1
    # the contacts of the run grouped by (slot, lateral coordinate), and the lines of every group
    kA, kB = offsets[b0], offsets[b1]
    nk = kB - kA
    key = np.empty(max(nk, 1), np.int64)
    for k in range(kA, kB):
        key[k - kA] = eslot[ce[k]]
    gid = np.empty(max(nk, 1), np.int64)
    ng, gkey, gb = _groups(key[:nk], cb[kA:kB], max(ne, 1), gid)
    goff, nmax = _group_offsets(gkey, ng, soff)
    Hd = np.empty(max(goff[ng], 1), np.float32)
    for g in range(ng):
        sl = gkey[g]
        q0, q1 = soff[sl], soff[sl + 1]
        if q1 > q0:
            e = els[sl]
            _lines_at(Ht, ptr[e], ptr[e + 1] - ptr[e], pos[q0:q1], gb[g], Hd[goff[g]:goff[g + 1]])
    tmp = np.empty(max(nmax, 1), np.float32)
    for b in range(b0, b1):
        Yb = Y[b - b0]
        for k in range(offsets[b], offsets[b + 1]):
            g = gid[k - kA]
            sl = gkey[g]
            nq = soff[sl + 1] - soff[sl]
            if nq == 0:
                continue
            t = tmp[:nq]
            _apply(Hd[goff[g]:goff[g + 1]], nq, force[k], ca[k], t)
            for gg in range(rptr_[sl], rptr_[sl + 1]):
                n_ = run_n[gg]
                Yr = Yb[run_c[gg]:run_c[gg] + n_]
                tr = t[run_q[gg]:run_q[gg] + n_]
                for r in range(n_):
                    Yr[r] += tr[r]


def influence_abs(pack) -> np.ndarray:
    """(nnz,) float64 ``sum_j |H_j|`` of every influence entry of a :func:`pack_influence` pack (its float32 values)."""
    ptr, Ht = pack[0], pack[1]
    out = np.empty(int(ptr[-1]))
    for e in range(ptr.size - 1):
        a, b = int(ptr[e]), int(ptr[e + 1])
        out[a:b] = np.abs(Ht[12 * a:12 * b].astype(np.float64)).reshape(12, b - a).sum(axis=0)
    return out


@njit(cache=True, nogil=True)
def envelope_update(Y, T, vmin, vmax, tmin, tmax):
    """Update the running minima and maxima (R,) and their times with the fields ``Y`` (k, R) at times ``T`` (k,).

    The first step of the block that attains a new extreme gives its time (as ``argmin``/``argmax``).
    """
    k, R = Y.shape
    bmin = np.empty(R, np.float32)
    bmax = np.empty(R, np.float32)
    imin = np.zeros(R, np.int64)
    imax = np.zeros(R, np.int64)
    for r in range(R):
        bmin[r] = Y[0, r]
        bmax[r] = Y[0, r]
    for b in range(1, k):
        Yb = Y[b]
        for r in range(R):
            v = Yb[r]
            if v < bmin[r]:
                bmin[r] = v
                imin[r] = b
            if v > bmax[r]:
                bmax[r] = v
                imax[r] = b
    for r in range(R):
        lo = np.float64(bmin[r])
        hi = np.float64(bmax[r])
        if lo < vmin[r]:
            vmin[r] = lo
            tmin[r] = T[imin[r]]
        if hi > vmax[r]:
            vmax[r] = hi
            tmax[r] = T[imax[r]]


def pack_influence(influence) -> tuple[np.ndarray, ...]:
    """``(ptr, Ht, rptr, rstart, rlen)`` of a :class:`~cosim.bridge.residual.ResidualInfluence` for
    :func:`field_block`: the 12 terms of each element stored term-major (float32) and its rows as runs
    of consecutive output rows."""
    ptr = np.ascontiguousarray(influence.ptr, np.int64)
    rows = np.asarray(influence.rows, np.int64)
    H = np.asarray(influence.H)  # float64 as built, or float32 from a tiled cache (the same float32 values)
    Ht = np.empty(12 * H.shape[0], np.float32)
    rptr = np.zeros(ptr.size, np.int64)
    starts, lens = [], []
    for e in range(ptr.size - 1):
        a, b = int(ptr[e]), int(ptr[e + 1])
        Ht[12 * a:12 * b] = H[a:b].T.ravel()
    # float32 subnormals (|H| < 1.2e-38: round-off zeros of the solves) make the arithmetic very slow: flush them
    Ht[np.abs(Ht) < 1e-30] = 0.0
    for e in range(ptr.size - 1):
        a, b = int(ptr[e]), int(ptr[e + 1])
        r = rows[a:b]
        if r.size:
            if np.any(np.diff(r) <= 0):
                raise ValueError(f"residual rows of element {e} are not increasing")
            cut = np.flatnonzero(np.diff(r) != 1) + 1
            first = np.concatenate([[0], cut])
            last = np.concatenate([cut, [r.size]])
            starts.append(r[first])
            lens.append(last - first)
        rptr[e + 1] = rptr[e] + (first.size if r.size else 0)
    rstart = np.concatenate(starts).astype(np.int64) if starts else np.zeros(0, np.int64)
    rlen = np.concatenate(lens).astype(np.int64) if lens else np.zeros(0, np.int64)
    return ptr, Ht, rptr, rstart, rlen


# ----------------------------------------------------------------------------------------------
# buffering of contacts
# ----------------------------------------------------------------------------------------------


class ContactBuffer:
    """On-deck contacts of buffered steps (the steps of the envelope's next block)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget all buffered steps."""
        self._s: list[np.ndarray] = []
        self._y: list[np.ndarray] = []
        self._f: list[np.ndarray] = []
        self._counts: list[np.ndarray] = []
        self._cells: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def get_state(self) -> dict:
        """Plain-data state: the buffered contacts, as the arrays of :meth:`arrays`."""
        s, y, f, offsets = self.arrays()
        return {"s": s, "y": y, "f": f, "offsets": offsets}

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state` (as one buffered block with the same steps)."""
        self.reset()
        offsets = np.asarray(state["offsets"], np.int64)
        if len(offsets) > 1:
            self.append(np.asarray(state["s"]), np.asarray(state["y"]), np.asarray(state["f"]), offsets)

    def append(self, s: np.ndarray, y: np.ndarray, force: np.ndarray, offsets: np.ndarray, b0: int = 0,
               b1: int | None = None) -> None:
        """Buffer the contacts of steps ``b0 .. b1 - 1`` of a block (``offsets`` (nb + 1,) as in BlockResult)."""
        offsets = np.asarray(offsets, np.int64)
        b1 = len(offsets) - 1 if b1 is None else b1
        i0, i1 = int(offsets[b0]), int(offsets[b1])
        self._s.append(np.array(s[i0:i1], np.float64))
        self._y.append(np.array(y[i0:i1], np.float64))
        self._f.append(np.array(force[i0:i1], np.float64))
        self._counts.append(offsets[b0 + 1:b1 + 1] - offsets[b0:b1])  # np.diff, without its overhead
        self._cells = None
        self._arrays = None

    def append_step(self, s: np.ndarray, y: np.ndarray, force: np.ndarray) -> None:
        """Buffer the contacts of one step."""
        n = len(s)
        self.append(s, y, force, np.array([0, n], np.int64))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(s, y, force, offsets)`` of all buffered steps (the same arrays until the buffer changes: read only)."""
        if not self._counts:
            z = np.zeros(0)
            return z, z, z, np.zeros(1, np.int64)
        if self._arrays is None:
            counts = np.concatenate(self._counts)
            offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            self._arrays = (np.concatenate(self._s), np.concatenate(self._y), np.concatenate(self._f), offsets)
        return self._arrays

    def cells(self, gx: np.ndarray, gy: np.ndarray, x0: float, y_mid: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(e, a, b)``: the element and local coordinates of every buffered contact (:func:`contact_cells`), in
        the order of :meth:`arrays`; computed once until the buffer changes.  ``gx``, ``gy``: the deck's grid
        lines [m], ``x0 = gx[0]``, ``y_mid`` its centreline [m]."""
        if self._cells is None:
            s, y, _, _ = self.arrays()
            ce = np.empty(len(s), np.int64)
            ca = np.empty(len(s))
            cb = np.empty(len(s))
            contact_cells(np.ascontiguousarray(s), np.ascontiguousarray(y), gx, gy, x0, y_mid, ce, ca, cb)
            self._cells = (ce, ca, cb)
        return self._cells


# ----------------------------------------------------------------------------------------------
# the correction of a run
# ----------------------------------------------------------------------------------------------


class StaticCorrection:
    """The static correction of a run: the cut-off field residual and the exact residual of selected outputs.

    Parameters
    ----------
    mesh
        The deck mesh (:class:`cosim.bridge.deck.DeckMesh`).
    influence
        :class:`~cosim.bridge.residual.ResidualInfluence` for the deck-wide fields (None: no field
        correction, e.g. ``output.deck = false``).
    selected
        (E, ns, 12) exact residual of the selected outputs (:func:`cosim.bridge.residual.selected_residual`),
        or None.
    term_major
        ``selected`` is already the (E, 12, ns) transpose, C-contiguous float64
        (:func:`cosim.pipeline.bridge.selected_residual_from_config` with ``term_major``): it is kept as
        it is instead of copied (every node and element of the prototype: 2.6 GB).
    n_nodes_selected
        How many of the ``ns`` selected rows are node rows (3 per node; the rest are element rows, 6 each).
    tiles
        :class:`~cosim.bridge.residual_tiles.TiledFarField` completing ``influence`` (its near field) for the
        deck-wide fields (``bridge.correction_tile``), or None.
    """

    def __init__(self, mesh, influence=None, selected: np.ndarray | None = None, n_nodes_selected: int = 0,
                 tiles=None, term_major: bool = False) -> None:
        self.gx = np.ascontiguousarray(mesh.grid_x, np.float64)
        self.gy = np.ascontiguousarray(mesh.grid_y, np.float64)
        self.x0 = float(self.gx[0])
        self.y_mid = 0.5 * float(self.gy[0] + self.gy[-1])
        self.influence = influence
        if influence is not None:
            self._pack = pack_influence(influence)
        # (E, 12, ns): the sum over the 12 terms runs over contiguous outputs
        if selected is not None and term_major:
            self.selected = np.ascontiguousarray(selected, np.float64)  # no copy when it is so already
        else:
            self.selected = None if selected is None else np.ascontiguousarray(np.transpose(selected, (0, 2, 1)),
                                                                                np.float64)
        self.n_sel = 0 if selected is None else int(self.selected.shape[2])
        self.n_node_rows = int(n_nodes_selected) * 3
        self.tiles = tiles if influence is not None else None
        if self.tiles is not None:  # the TilePack of response.tile_field
            self._tile_pack = tiles.kernel_pack(mesh)
        self.seconds = 0.0  # wall time spent in the residual kernels (for the per-step timers)
        self.timers = {"selected": 0.0, "field": 0.0}

    @property
    def radius(self) -> float:
        """Cut-off radius of the field correction [m] (NaN without one)."""
        return float(self.influence.radius) if self.influence is not None else float("nan")

    def selected_of(self, s: np.ndarray, y: np.ndarray, force: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(nb, ns) exact residual of the selected outputs at the steps of a block of contacts."""
        nb = len(offsets) - 1
        out = np.zeros((nb, self.n_sel))
        if self.selected is not None and nb:
            t0 = time.perf_counter()
            selected_block(np.ascontiguousarray(s, np.float64), np.ascontiguousarray(y, np.float64),
                           np.ascontiguousarray(force, np.float64), np.ascontiguousarray(offsets, np.int64),
                           self.gx, self.gy, self.x0, self.y_mid, self.selected, out)
            dt = time.perf_counter() - t0
            self.seconds += dt
            self.timers["selected"] += dt
        return out

    def selected_of_block(self, res, steps: np.ndarray | None = None) -> np.ndarray:
        """(nb, ns) exact residual of the selected outputs at the steps of a :class:`BlockResult`.

        ``steps``: the steps of the block wanted (sorted, distinct); the other rows are left zero (the
        residual of a step depends on that step's contacts only, so the rows computed are those of all
        steps, to the bit).  None: every step.
        """
        if steps is None:
            return self.selected_of(res.deck_s, res.deck_y, res.deck_force, res.offsets)
        offsets = np.asarray(res.offsets, np.int64)
        nb = len(offsets) - 1
        steps = np.asarray(steps, np.int64)
        out = np.zeros((nb, self.n_sel))
        if not len(steps) or self.selected is None:
            return out
        lo, hi = offsets[steps], offsets[steps + 1]
        counts = hi - lo
        sub = np.zeros(len(steps) + 1, np.int64)
        np.cumsum(counts, out=sub[1:])
        idx = np.repeat(lo - sub[:-1], counts) + np.arange(sub[-1])  # the contacts of the wanted steps, in order
        out[steps] = self.selected_of(res.deck_s[idx], res.deck_y[idx], res.deck_force[idx], sub)
        return out

    def add_field(self, Y: np.ndarray, s: np.ndarray, y: np.ndarray, force: np.ndarray, offsets: np.ndarray) -> None:
        """Add the cut-off residual to the float32 fields ``Y`` (nb, R) of the steps of a block of contacts."""
        if self.influence is None or len(offsets) < 2:
            return
        t0 = time.perf_counter()
        field_block(np.ascontiguousarray(s, np.float64), np.ascontiguousarray(y, np.float64),
                    np.ascontiguousarray(force, np.float64), np.ascontiguousarray(offsets, np.int64),
                    self.gx, self.gy, self.x0, self.y_mid, *self._pack, Y)
        dt = time.perf_counter() - t0
        self.seconds += dt
        self.timers["field"] += dt
