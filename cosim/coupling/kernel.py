"""Compiled (numba) kernels of the structural step: one call per step, or per block of steps.

:func:`coupled_step` does, in one call, the whole Newmark step of the modes and all vehicle slots
(the mathematics of the :mod:`cosim.coupling.integrator` docstring):

1. contact geometry of every vehicle slot (ring seam included);
2. road roughness and its slope under every vertical contact
   (:func:`cosim.numerics.hermite.periodic_hermite`, the evaluation of
   :meth:`cosim.road.roughness.RoadProfile.evaluate`);
3. the ACM plate shape functions, their x-derivative and the bilinear lateral shape at every
   contact on the deck (:func:`_shape_rows`: :mod:`cosim.numerics.acm` and :mod:`cosim.numerics.grid`,
   the functions :func:`cosim.bridge.deck.shape_at` evaluates);
4. the free vehicle solution, the condensation of the vehicles on the modes,
   the m x m solve, the recovery of the vehicles and the Newmark updates;
5. the tyre forces of every vertical contact (on the deck and off it).

The m x m matrix ``S = diag(S0) + Phi^T W Lambda`` is dominated by its bridge diagonal
``S0 >= 4/h^2`` (the coupling is ~1e-4 of it on the prototype), so it is not
formed: the stationary iteration ``q += S0^-1 (R - S q)`` (2 p m flops a sweep,
p = contacts on the deck) runs to a correction below ``SOLVE_TOL |q|`` (4 sweeps
on the prototype), and a matrix that does not contract fast is formed and
solved directly (:func:`lu_solve`, partial pivoting).  The loops run over the
true DOF and contact counts of each vehicle type, not the padded ones, and only
over the contacts on the deck for the coupling terms.  The batched numpy step of
``tests/reference/integrator_numpy.py`` (the test oracle, verified itself against Fryba, solve_ivp
and energy conservation) agrees to round-off (``tests/test_kernels.py``).

Calls are in place and allocate little (a numba call costs ~0.1 us per argument
and ~2 us per returned array on the development machine, so constants travel in
two packed arrays, :func:`pack_deck` and :func:`pack_types`).

Compiled code is cached on disk (``cache=True``), so only the first run on a
machine pays the compile time (tens of seconds).  ``COSIM_BACKEND=python`` runs the same code
interpreted (:mod:`cosim.numerics`).
"""

from __future__ import annotations

import numpy as np

from cosim.numerics import FASTMATH, njit
from cosim.numerics.acm import terms, terms_s
from cosim.numerics.grid import bilinear, cell, cell_scale, local
from cosim.numerics.hermite import periodic_hermite
from cosim.numerics.linalg import lu_solve, matvec_t, matvec_t_into

# float parameter vector at the head of the deck pack (see DeckContact.kernel_data)
P_PERIODIC, P_SMIN, P_PLEN = 0, 1, 2
P_X0, P_YMID, P_LEN, P_YLO, P_YHI = 3, 4, 5, 6, 7
P_ROAD, P_ORIGIN, P_DX = 8, 9, 10
N_PAR = 12
# integer header of the deck pack: m, E, N, len(gx), len(gy), road grid points, padded m, road grid rows
# (2 per footprint length: left, right); then enodes (E, 4)
N_DECK_HEAD = 8
M_ALIGN = 16
"""The modal dimension is padded to a multiple of this inside the kernels (zero modes), so the loops
over modes run as whole vector iterations (LLVM vectorises 16 doubles a pass; a remainder of 14 of
30 modes would run scalar)."""
# rows of the per-type float table T_f (K, 6, nc) and integer table T_i (K, 3, nc)
F_K, F_C, F_A, F_STATIC, F_XOFF, F_YOFF = 0, 1, 2, 3, 4, 5
I_VERT, I_DOF, I_TRACK = 0, 1, 2
# integer header of the type pack: K types, n, nc, E contact states, unilateral contact (1) or linear (0)
N_TYPE_HEAD = 5
SOLVE_TOL = 1e-14
"""Stopping test of the iterative modal solve: largest correction <= SOLVE_TOL x largest |q|."""
MAX_SWEEPS = 12
"""Sweep limit of the iterative modal solve before the direct LU solve takes over."""
MAX_SET_ITER = 16
"""Active-set iterations of one step before its last solution is accepted (counted in ``cset[1]``)."""
D_SUM, D_SUMSQ, D_MAX, D_AIR, D_LIFTS, D_N, D_MIN = 0, 1, 2, 3, 4, 5, 6
"""Columns of the dynamic wheel-load accumulators ``dyn`` (nv, nc, 7) of :func:`coupled_step`."""
N_DYN = 7
MAX_CONTACTS = 62
"""Largest number of contacts of one vehicle (the lifted contacts of a state are the bits of an int64)."""


def padded(m: int) -> int:
    """The padded modal dimension of ``m`` modes (a multiple of :data:`M_ALIGN`)."""
    return -(-int(m) // M_ALIGN) * M_ALIGN


def pack_deck(par: np.ndarray, gx: np.ndarray, gy: np.ndarray, coef: np.ndarray, enodes: np.ndarray,
              lateral: np.ndarray, rr: np.ndarray, rd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The deck and road constants as one float and one int array (few arguments = cheap kernel calls).

    ``rr, rd`` (2 g, npts): the roughness grids of the g footprint lengths, left and right tracks.

    ``coef`` (E, 12, m) and ``lateral`` (N, m) are stored padded with zero modes to ``padded(m)``.
    """
    E, _, m = coef.shape
    mp = padded(m)
    coef_p = np.zeros((E, 12, mp))
    coef_p[:, :, :m] = coef
    lat_p = np.zeros((lateral.shape[0], mp))
    lat_p[:, :m] = lateral
    Xd = np.concatenate([np.asarray(par, np.float64), gx, gy, coef_p.ravel(), lat_p.ravel(), rr.ravel(), rd.ravel()])
    head = np.array([m, E, lateral.shape[0], len(gx), len(gy), rr.shape[1], mp, rr.shape[0]], np.int64)
    Xdi = np.concatenate([head, np.asarray(enodes, np.int64).ravel()])
    return np.ascontiguousarray(Xd, np.float64), np.ascontiguousarray(Xdi, np.int64)


def pack_types(h: float, S0d: np.ndarray, c_b: np.ndarray, T_HA: np.ndarray, T_P: np.ndarray, T_W: np.ndarray,
               T_f: np.ndarray, T_i: np.ndarray, T_dims: np.ndarray, T_bits: np.ndarray, E_base: np.ndarray,
               E_mask: np.ndarray, unilateral: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The bridge, vehicle-type and contact-state constants as one float and one int array.

    ``S0d``, ``c_b`` (m,) are padded to ``padded(m)`` (diagonal 1, damping 0: inert zero modes).
    ``T_HA`` (E, n, 3n), ``T_P`` (E, n, nc) and ``T_W`` (E, nc, nc) are the condensed Newmark
    matrices of the E contact states (state ``e`` is type ``E_base[e]`` with the contacts of the bit
    mask ``E_mask[e]`` lifted; the first K states are the types with every tyre on the road);
    ``T_HA`` and ``T_P`` are stored transposed (column-major per state), so the kernel accumulates
    the free solution column by column (vectorisable).  ``T_f`` (K, 6, nc), ``T_i`` (K, 3, nc),
    ``T_dims`` (K, 2) are per type; ``T_bits`` (K, nc) the contacts that lift with each vertical contact
    (itself and its wheel's lateral contacts).  ``unilateral`` False keeps every tyre linear (it may
    pull: the model of the report, for comparisons).
    """
    E, n, nc = T_P.shape
    K = T_f.shape[0]
    m = len(S0d)
    mp = padded(m)
    S0p = np.ones(mp)
    S0p[:m] = S0d
    cbp = np.zeros(mp)
    cbp[:m] = c_b
    Xt = np.concatenate([[float(h)], S0p, cbp, np.transpose(T_HA, (0, 2, 1)).ravel(),
                         np.transpose(T_P, (0, 2, 1)).ravel(), T_W.ravel(), T_f.ravel()])
    Xti = np.concatenate([np.array([K, n, nc, E, 1 if unilateral else 0], np.int64), np.asarray(T_i, np.int64).ravel(),
                          np.asarray(T_dims, np.int64).ravel(), np.asarray(T_bits, np.int64).ravel(),
                          np.asarray(E_base, np.int64).ravel(), np.asarray(E_mask, np.int64).ravel()])
    return np.ascontiguousarray(Xt, np.float64), np.ascontiguousarray(Xti, np.int64)


@njit(cache=True, nogil=True)
def _deck_views(Xd, Xdi):
    E, N, nx, ny, npts, m, ntr = Xdi[1], Xdi[2], Xdi[3], Xdi[4], Xdi[5], Xdi[6], Xdi[7]  # m: the padded count
    o = N_PAR
    gx = Xd[o:o + nx]
    o += nx
    gy = Xd[o:o + ny]
    o += ny
    coef = Xd[o:o + E * 12 * m].reshape((E, 12, m))
    o += E * 12 * m
    lateral = Xd[o:o + N * m].reshape((N, m))
    o += N * m
    rr = Xd[o:o + ntr * npts].reshape((ntr, npts))
    o += ntr * npts
    rd = Xd[o:o + ntr * npts].reshape((ntr, npts))
    enodes = Xdi[N_DECK_HEAD:N_DECK_HEAD + 4 * E].reshape((E, 4))
    return gx, gy, coef, lateral, rr, rd, enodes


@njit(cache=True, nogil=True)
def _type_views(Xt, Xti, m):
    K, n, nc, E = Xti[0], Xti[1], Xti[2], Xti[3]
    o = 1 + 2 * m
    HAT = Xt[o:o + E * 3 * n * n].reshape((E, 3 * n, n))
    o += E * 3 * n * n
    PT = Xt[o:o + E * nc * n].reshape((E, nc, n))
    o += E * nc * n
    W = Xt[o:o + E * nc * nc].reshape((E, nc, nc))
    o += E * nc * nc
    Tf = Xt[o:o + K * 6 * nc].reshape((K, 6, nc))
    oi = N_TYPE_HEAD
    Ti = Xti[oi:oi + K * 3 * nc].reshape((K, 3, nc))
    oi += K * 3 * nc
    dims = Xti[oi:oi + 2 * K].reshape((K, 2))
    oi += 2 * K
    bits = Xti[oi:oi + K * nc].reshape((K, nc))
    oi += K * nc
    E_base = Xti[oi:oi + E]
    oi += E
    E_mask = Xti[oi:oi + E]
    return HAT, PT, W, Tf, Ti, dims, bits, E_base, E_mask


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _shape_rows(s, y, vertical, speed, gx, gy, coef, enodes, lateral, x0, y_mid, out, out_v):
    """Modal rows of ``p`` on-deck contacts: ``w`` (vertical) or the lateral shape, and ``speed dw/dx`` (vertical).

    ``s, y, vertical, speed`` (p,); rows written to ``out, out_v`` (>= p, m).  The points must be
    finite (the caller tests that they are on the deck).  One call for all contacts (a numba call
    per contact with array arguments costs more in reference counting than the arithmetic), with
    the cell lookup and local coordinates of :mod:`cosim.numerics.grid`, the ACM terms of
    :mod:`cosim.numerics.acm` and the bilinear lateral shape inlined.
    """
    m = coef.shape[2]
    nxe = gx.shape[0] - 1
    fx = cell_scale(gx)
    fy = cell_scale(gy)
    for k in range(s.shape[0]):
        x = s[k] + x0
        yv = y[k] + y_mid
        i = cell(gx, x, fx)
        j = cell(gy, yv, fy)
        a = local(gx, i, x)
        b = local(gy, j, yv)
        e = j * nxe + i
        if vertical[k]:
            # w = sum_k P_k c_k and speed dw/dx = sum_k (speed 2 / hx) dP_k/ds c_k (terms of acm.terms)
            _, t1, t2, t3, t4, t5, t6, t7, t8, t9, t10, t11 = terms(a, b)
            _, g1, _, g3, g4, _, g6, g7, g8, _, g10, g11 = terms_s(a, b)
            sx = speed[k] * 2.0 / (gx[i + 1] - gx[i])
            d1, d3, d4, d6, d7, d8 = g1 * sx, g3 * sx, g4 * sx, g6 * sx, g7 * sx, g8 * sx
            d10, d11 = g10 * sx, g11 * sx
            for p in range(m):
                out[k, p] = (coef[e, 0, p] + t1 * coef[e, 1, p] + t2 * coef[e, 2, p] + t3 * coef[e, 3, p]
                             + t4 * coef[e, 4, p] + t5 * coef[e, 5, p] + t6 * coef[e, 6, p] + t7 * coef[e, 7, p]
                             + t8 * coef[e, 8, p] + t9 * coef[e, 9, p] + t10 * coef[e, 10, p] + t11 * coef[e, 11, p])
                out_v[k, p] = (d1 * coef[e, 1, p] + d3 * coef[e, 3, p] + d4 * coef[e, 4, p] + d6 * coef[e, 6, p]
                               + d7 * coef[e, 7, p] + d8 * coef[e, 8, p] + d10 * coef[e, 10, p] + d11 * coef[e, 11, p])
        else:
            w0, w1, w2, w3 = bilinear(a, b)
            n0, n1, n2, n3 = enodes[e, 0], enodes[e, 1], enodes[e, 2], enodes[e, 3]
            for p in range(m):
                out[k, p] = w0 * lateral[n0, p] + w1 * lateral[n1, p] + w2 * lateral[n2, p] + w3 * lateral[n3, p]
                out_v[k, p] = 0.0


@njit(cache=True, nogil=True)
def deck_shapes(s, y, vertical, speed, Xd, Xdi):
    """(p, m) modal rows and convective rows ``speed dphi/dx`` of ``p`` on-deck contacts.

    The rows :func:`coupled_step` uses (vertical contacts: plate shape ``w``; lateral: the
    bilinear lateral shape, convective row 0).  ``Xd, Xdi`` from :func:`pack_deck`.
    """
    gx, gy, coef, lateral, _, _, enodes = _deck_views(Xd, Xdi)
    p = s.shape[0]
    m = coef.shape[2]
    phi = np.zeros((p, m))
    phiv = np.zeros((p, m))
    _shape_rows(s, y, vertical, speed, gx, gy, coef, enodes, lateral, Xd[P_X0], Xd[P_YMID], phi, phiv)
    return phi[:, :Xdi[0]].copy(), phiv[:, :Xdi[0]].copy()


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _free_solution(i, t, e, u, v, acc, fc, T_HAT, T_PT, T_f, T_dims, E_mask, zi):
    """Free solution ``z_i = HA [u, u', u''] + P f_c`` of slot ``i`` (type ``t``, contact state ``e``) into ``zi``.

    A lifted contact (bit set in ``E_mask[e]``) loads its wheel DOF with the static wheel load it no
    longer carries (``-G_j``: gravity is no longer balanced there) instead of the road input.
    """
    n = T_PT.shape[2]
    nd = T_dims[t, 0]
    mask = E_mask[e]
    for r_ in range(zi.shape[0]):
        zi[r_] = 0.0
    for l_ in range(nd):
        xu, xv, xa = u[i, l_], v[i, l_], acc[i, l_]
        for r_ in range(nd):
            zi[r_] += T_HAT[e, l_, r_] * xu + T_HAT[e, n + l_, r_] * xv + T_HAT[e, 2 * n + l_, r_] * xa
    for j in range(T_dims[t, 1]):
        f = fc[i, j]
        if (mask >> j) & 1:
            f = -T_f[t, F_STATIC, j]
        if f != 0.0:
            for r_ in range(nd):
                zi[r_] += T_PT[e, j, r_] * f


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _contact_load(i, j, t, h, u, v, z, phiq_k, rc, rrate, T_f, T_i):
    """The load-side term ``g`` of on-deck contact ``j`` of slot ``i`` in the condensation (``Rb += g Phi``)."""
    kk, cc, aa = T_f[t, F_K, j], T_f[t, F_C, j], T_f[t, F_A, j]
    d = T_i[t, I_DOF, j]
    ud = (2.0 / h) * u[i, d] + v[i, d]
    F = 0.0
    if T_i[t, I_VERT, j] != 0:
        F = T_f[t, F_STATIC, j] + kk * rc[i, j] + cc * rrate[i, j]
    return cc * phiq_k - cc * ud - F + aa * z[i, d]


@njit(cache=True, nogil=True)
def find_state(E_base, E_mask, t, mask):
    """Index of the contact state ``(type t, lifted contacts mask)`` in the state table, -1 if absent."""
    for e in range(E_base.shape[0]):
        if E_base[e] == t and E_mask[e] == mask:
            return e
    return -1


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _solve_modes(Rb2, S0d, PHI, LAMT, T_W, st, pv, pc, blk0, blk1, nc, ctrl, q0, warm):
    """Solve ``S q = Rb2``, ``S = diag(S0d) + Phi^T W Lambda``, for the modal coordinates.

    The iteration starts from ``Rb2 / S0d``, or from ``q0`` when ``warm`` (a solve again after a change
    of contacts).
    """
    n_on, m = PHI.shape
    # --- solve S q = Rb, S = diag(S0d) + Phi^T W Lambda ---------------------------------
    # S0d >= 4/h^2 dominates the coupling (ratio ~1e-4 on the prototype), so the stationary
    # iteration q += S0d^-1 (Rb - S q) converges by about that factor per sweep and costs
    # 2 p m per sweep instead of p m^2 (forming S) + m^3/3 (LU).  It stops when the
    # correction is below SOLVE_TOL |q| (4 sweeps on the prototype); when it does not contract
    # fast (or ctrl[0] = 0) S is formed and solved directly (LU with partial pivoting).
    q_new = np.empty(m)
    max_iter = ctrl[0]
    converged = False
    if max_iter > 0:
        yk = np.empty(n_on)
        wk = np.empty(n_on)
        res = np.empty(m)
        Wc = np.empty((n_on, nc))  # the W entries of each contact's vehicle block, compact
        for k in range(n_on):
            e = st[pv[k]]
            j = pc[k]
            b0 = blk0[k]
            for k2 in range(b0, blk1[k]):
                Wc[k, k2 - b0] = T_W[e, j, pc[k2]]
        for p in range(m):
            q_new[p] = q0[p] if warm else Rb2[p] / S0d[p]
        prev = np.inf
        for it_ in range(max_iter):
            matvec_t_into(LAMT, q_new, yk)
            for k in range(n_on):
                b0 = blk0[k]
                acc_ = 0.0
                for l_ in range(blk1[k] - b0):
                    acc_ += Wc[k, l_] * yk[b0 + l_]
                wk[k] = acc_
            for p in range(m):
                res[p] = Rb2[p] - S0d[p] * q_new[p]
            for k in range(n_on):
                f = wk[k]
                for p in range(m):
                    res[p] -= f * PHI[k, p]
            dmax = 0.0
            qmax = 0.0
            for p in range(m):
                dqp = res[p] / S0d[p]
                q_new[p] += dqp
                dmax = max(dmax, abs(dqp))
                qmax = max(qmax, abs(q_new[p]))
            ctrl[1] += 1
            if dmax <= SOLVE_TOL * qmax:
                converged = True
                break
            if not dmax < 0.5 * prev:  # not contracting (or NaN): solve directly
                break
            prev = dmax
    if not converged:
        ctrl[2] += 1
        WL = np.zeros((n_on, m))
        for k in range(n_on):
            e = st[pv[k]]
            j = pc[k]
            for k2 in range(blk0[k], blk1[k]):
                w = T_W[e, j, pc[k2]]
                if w != 0.0:
                    for p in range(m):
                        WL[k, p] += w * LAMT[p, k2]
        S = np.zeros((m, m))
        for k in range(n_on):
            for p in range(m):
                f = PHI[k, p]
                for p2 in range(m):
                    S[p, p2] += f * WL[k, p2]
        for p in range(m):
            S[p, p] += S0d[p]
        q_new = lu_solve(S, Rb2.copy())
    return q_new


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def coupled_step(s_front, y, speed, vtype, vstate, q_io, qd_io, qdd_io, u, v, acc, Xd, Xdi, Xt, Xti, out_f, out_i,
                 force_all, dyn, ctrl, cset):
    """One Newmark step (beta = 1/4, gamma = 1/2) of the modes and all vehicle slots, in place.

    Tyres transmit compression only (unilateral contact).  The step is solved for an active set of
    vertical contacts (the contact state of each slot, ``vstate``), checked at the end of the step
    and iterated until it is consistent: a contact in contact must have a tyre force >= 0, a lifted
    one a Kelvin-Voigt force ``G - k (u_d - w - r) - c (u_d' - d/dt(w + r))`` <= 0 (it would
    otherwise press into the road: it lands).  A lifted wheel's lateral contacts are lifted with it.
    The condensed Newmark matrices of each state are precomputed (``pack_types``); a state not yet
    in the table stops the step before anything is changed and is requested through ``cset``.  A
    step whose contacts all stay in contact does the arithmetic of the linear model, in its order.

    Parameters
    ----------
    s_front, y, speed
        (nv,) front position [m], lateral position [m], speed [m/s] at t_{n+1}.
    vtype
        (nv,) type index of every slot.
    vstate
        (nv,) contact-state index of every slot (``vtype`` when all its tyres touch), updated.
    q_io, qd_io, qdd_io
        (m,) modal state, t_n on entry, t_{n+1} on return (overwritten).
    u, v, acc
        (nv, n) vehicle DOFs, velocities, accelerations (padded), overwritten likewise.
    Xd, Xdi
        Deck and road constants (:func:`pack_deck`).
    Xt, Xti
        Bridge, vehicle-type and contact-state constants (:func:`pack_types`).
    out_f, out_i
        (3, >= p) and (>= p,) outputs: position [m], lateral position [m] and tyre force
        [N, + down] of the vertical contacts on the deck (slot-major order), and their slots.
    force_all
        (nv, nc) output: tyre force of every vertical contact [N, + down] (0 when lifted, NaN for
        the other contacts).
    dyn
        (nv, nc, 7) dynamic wheel-load accumulators of every vertical contact, updated: sum of
        ``F - G`` [N], of ``(F - G)^2`` [N^2], the largest F [N], steps in the air, lift-offs, steps,
        the smallest F [N].
    ctrl
        (4,) int64: ``ctrl[0]`` the sweep limit of the iterative solve (0: always direct);
        counters incremented: ``ctrl[1]`` sweeps, ``ctrl[2]`` direct solves, ``ctrl[3]`` steps.
    cset
        (4,) int64: counters incremented: ``cset[0]`` extra active-set iterations, ``cset[1]`` steps
        whose active set did not settle in :data:`MAX_SET_ITER` iterations; on a missing contact
        state ``cset[2], cset[3]`` receive its type and mask and the step returns -1 untouched.

    Returns
    -------
    int
        ``p``, the number of vertical contacts on the deck, or -1 (a contact state is missing).
    """
    gx, gy, coef, lateral, rr, rd, enodes = _deck_views(Xd, Xdi)
    m_true = q_io.shape[0]
    m = Xdi[6]  # padded: modes m_true .. m - 1 are inert zeros (shape 0, diagonal 1, load 0)
    # The step's work arrays come from a few pooled allocations (FM modal vectors, IV/IK per-vehicle and
    # per-contact integers, FC per-contact values, PP/PT shape rows and their transposes, FK per on-deck
    # contact, VV vehicle DOFs) as views: one allocation each instead of about 45 per step (measured: 4 %
    # of the solve; the same arithmetic, the same bits).
    FM = np.zeros((10, m))
    q = FM[0]
    qd = FM[1]
    qdd = FM[2]
    for p in range(m_true):
        q[p] = q_io[p]
        qd[p] = qd_io[p]
        qdd[p] = qdd_io[p]
    T_HAT, T_PT, T_W, T_f, T_i, T_dims, T_bits, E_base, E_mask = _type_views(Xt, Xti, m)
    unilateral = Xti[4] != 0
    nv = s_front.shape[0]
    n = u.shape[1]
    nc = T_f.shape[2]
    h = Xt[0]
    S0d = Xt[1:1 + m]
    c_b = Xt[1 + m:1 + 2 * m]
    periodic = Xd[P_PERIODIC] != 0.0
    s_min, plen = Xd[P_SMIN], Xd[P_PLEN]
    x0, y_mid, dlen, y_lo, y_hi = Xd[P_X0], Xd[P_YMID], Xd[P_LEN], Xd[P_YLO], Xd[P_YHI]
    has_road = Xd[P_ROAD] != 0.0
    origin, rdx = Xd[P_ORIGIN], Xd[P_DX]
    IV = np.zeros((3, nv), np.int64)
    st = IV[0]  # contact states during the step (committed at its end)
    any_lift = False
    for i in range(nv):
        st[i] = vstate[i]
        if E_mask[st[i]] != 0:
            any_lift = True

    qpred = FM[3]
    Rb = FM[4]
    for p in range(m):
        qpred[p] = (2.0 / h) * q[p] + qd[p]
        Rb[p] = (4.0 / h**2) * q[p] + (4.0 / h) * qd[p] + qdd[p] + c_b[p] * qpred[p]

    # --- 1-2: geometry and roughness of every contact; contact loads f_c = k r + c r' -----
    FC = np.zeros((6, nv, nc))
    sc = FC[0]
    yc = FC[1]
    rc = FC[2]
    rrate = FC[3]
    fc = FC[4]
    onidx = np.full((nv, nc), -1, np.int64)
    n_on = 0
    for i in range(nv):
        t = vtype[i]
        for j in range(T_dims[t, 1]):
            s = s_front[i] - T_f[t, F_XOFF, j]
            if periodic:  # s_front on [s_min, s_min + plen) and 0 <= x_off < plen: one add, else a full mod
                if s < s_min:
                    s += plen
                if s < s_min or s >= s_min + plen:
                    s = s_min + np.mod(s - s_min, plen)
            yy = y[i] + T_f[t, F_YOFF, j]
            sc[i, j] = s
            yc[i, j] = yy
            if has_road and T_i[t, I_VERT, j] != 0:
                r, dr = periodic_hermite(s, T_i[t, I_TRACK, j], rr, rd, origin, rdx)
                rc[i, j] = r
                rrate[i, j] = dr * speed[i]
                fc[i, j] = T_f[t, F_K, j] * r + T_f[t, F_C, j] * rrate[i, j]
            if s >= 0.0 and s <= dlen and yy >= y_lo and yy <= y_hi:
                onidx[i, j] = n_on
                n_on += 1
    IK = np.empty((4, n_on), np.int64)
    pv = IK[0]  # on-deck contacts in slot-major order
    pc = IK[1]
    for i in range(nv):
        for j in range(nc):
            k = onidx[i, j]
            if k >= 0:
                pv[k] = i
                pc[k] = j

    # --- 3: shape functions at the on-deck contacts; Lambda = a Phi + c Phi_v -------------
    # Rows (k, m) for the accumulations over contacts, and their transposes (m, k): the products
    # with modal vectors run over k for each mode in turn, so they vectorise over the contacts with
    # each sum still taken over the modes in order (the rounding of a plain dot product).
    PP = np.empty((2, n_on, m))
    PHI = PP[0]
    PHIV = PP[1]
    FK = np.zeros((9, n_on))
    s_on = FK[0]
    y_on = FK[1]
    v_on = np.empty(n_on, np.bool_)
    sp_on = FK[2]
    for k in range(n_on):
        i, j = pv[k], pc[k]
        s_on[k] = sc[i, j]
        y_on[k] = yc[i, j]
        v_on[k] = T_i[vtype[i], I_VERT, j] != 0
        sp_on[k] = speed[i]
    _shape_rows(s_on, y_on, v_on, sp_on, gx, gy, coef, enodes, lateral, x0, y_mid, PHI, PHIV)
    a_k = FK[3]
    c_k = FK[4]
    for k in range(n_on):
        a_k[k] = T_f[vtype[pv[k]], F_A, pc[k]]
        c_k[k] = T_f[vtype[pv[k]], F_C, pc[k]]
    PT = np.empty((3, m, n_on))
    PHIT = PT[0]
    PHIVT = PT[1]
    LAMT = PT[2]
    for p in range(m):
        for k in range(n_on):
            f = PHI[k, p]
            fv = PHIV[k, p]
            PHIT[p, k] = f
            PHIVT[p, k] = fv
            LAMT[p, k] = a_k[k] * f + c_k[k] * fv
    if any_lift:  # a lifted contact couples nothing: its column of Lambda is zero
        for k in range(n_on):
            if (E_mask[st[pv[k]]] >> pc[k]) & 1:
                for p in range(m):
                    LAMT[p, k] = 0.0
    phiq = matvec_t(PHIT, qpred)
    for k in range(n_on):
        fc[pv[k], pc[k]] -= c_k[k] * phiq[k]
    blk0 = IK[2]  # the contiguous block of on-deck contacts of each vehicle
    blk1 = IK[3]
    vk0 = IV[1]
    vk1 = IV[2]
    k0 = 0
    while k0 < n_on:
        i = pv[k0]
        k1 = k0
        while k1 < n_on and pv[k1] == i:
            k1 += 1
        for k in range(k0, k1):
            blk0[k] = k0
            blk1[k] = k1
        vk0[i] = k0
        vk1[i] = k1
        k0 = k1

    # --- 4: free vehicle solution z = HA [u, v, a] + P f_c (column by column) -----------
    # (written out here: a call per vehicle with array arguments costs more in reference counting than
    # the arithmetic; _free_solution, the same, serves the rare recomputation after a contact change)
    VV = np.zeros((4, nv, n))
    z = VV[0]
    for i in range(nv):
        t = vtype[i]
        e = st[i]
        mask = E_mask[e]
        nd = T_dims[t, 0]
        for l_ in range(nd):
            xu, xv, xa = u[i, l_], v[i, l_], acc[i, l_]
            for r_ in range(nd):
                z[i, r_] += T_HAT[e, l_, r_] * xu + T_HAT[e, n + l_, r_] * xv + T_HAT[e, 2 * n + l_, r_] * xa
        for j in range(T_dims[t, 1]):
            f = fc[i, j]
            if mask != 0 and (mask >> j) & 1:
                f = -T_f[t, F_STATIC, j]
            if f != 0.0:
                for r_ in range(nd):
                    z[i, r_] += T_PT[e, j, r_] * f

    # --- 4-5 within the active-set loop: condensation, modal solve, recovery, tyre forces -----
    unew = VV[1]
    vnew = VV[2]
    anew = VV[3]
    F_all = FC[5]
    redo = np.ones(nv, np.bool_)
    q_n = FM[5]
    qd_n = FM[6]
    qdd_n = FM[7]
    lam_q = FK[5]
    w_on = FK[6]
    wd_on = FK[7]
    solve = True
    iters = 0
    # --- condensation: Rb += sum Phi^T g (the load side); g of every on-deck contact kept -------
    Rb2 = FM[8]
    for p in range(m):
        Rb2[p] = Rb[p]
    gk = FK[8]
    for k in range(n_on):
        i = pv[k]
        j = pc[k]
        if (E_mask[st[i]] >> j) & 1:
            continue  # lifted: no force on the deck, no coupling
        t = vtype[i]  # (the arithmetic of _contact_load, written out: no call per contact)
        kk, cc, aa = T_f[t, F_K, j], T_f[t, F_C, j], T_f[t, F_A, j]
        d = T_i[t, I_DOF, j]
        ud = (2.0 / h) * u[i, d] + v[i, d]
        F = 0.0
        if T_i[t, I_VERT, j] != 0:
            F = T_f[t, F_STATIC, j] + kk * rc[i, j] + cc * rrate[i, j]
        g = cc * phiq[k] - cc * ud - F + aa * z[i, d]
        gk[k] = g
        for p in range(m):
            Rb2[p] += g * PHI[k, p]
    changed_v = np.zeros(nv, np.bool_)
    q_prev = FM[9]
    first = True
    while True:
        if solve:
            if not first:
                # a contact state changed on the deck: update the load side by the changed vehicles' g
                # and solve again from the last solution
                for i in range(nv):
                    if not changed_v[i]:
                        continue
                    for k in range(vk0[i], vk1[i]):
                        j = pc[k]
                        g = 0.0
                        if not (E_mask[st[i]] >> j) & 1:
                            g = _contact_load(i, j, vtype[i], h, u, v, z, phiq[k], rc, rrate, T_f, T_i)
                        dg = g - gk[k]
                        if dg != 0.0:
                            gk[k] = g
                            for p in range(m):
                                Rb2[p] += dg * PHI[k, p]
                    changed_v[i] = False
            q_new = _solve_modes(Rb2, S0d, PHI, LAMT, T_W, st, pv, pc, blk0, blk1, nc, ctrl, q_prev, not first)
            first = False
            for p in range(m):
                q_prev[p] = q_new[p]
            for p in range(m):
                dq = q_new[p] - q[p]
                qd_n[p] = (2.0 / h) * dq - qd[p]
                qdd_n[p] = (4.0 / h**2) * dq - (4.0 / h) * qd[p] - qdd[p]
                q_n[p] = q_new[p]
            matvec_t_into(LAMT, q_n, lam_q)
            # deck displacement and its total rate under the on-deck contacts
            matvec_t_into(PHIT, q_n, w_on)
            for k in range(n_on):
                wd_on[k] = 0.0
            for p in range(m):
                qdp = qd_n[p]
                qp = q_n[p]
                for k in range(n_on):
                    wd_on[k] += PHIT[p, k] * qdp + PHIVT[p, k] * qp
            for k in range(n_on):
                redo[pv[k]] = True

        # --- vehicle recovery u = z + P (Lambda q), Newmark updates, tyre forces ---------------
        for i in range(nv):
            if not redo[i]:
                continue
            t = vtype[i]
            e = st[i]
            for r_ in range(n):
                unew[i, r_] = z[i, r_]
            for k in range(vk0[i], vk1[i]):
                j = pc[k]
                lq = lam_q[k]
                for r_ in range(T_dims[t, 0]):
                    unew[i, r_] += T_PT[e, j, r_] * lq
            for r_ in range(n):
                du = unew[i, r_] - u[i, r_]
                vnew[i, r_] = (2.0 / h) * du - v[i, r_]
                anew[i, r_] = (4.0 / h**2) * du - (4.0 / h) * v[i, r_] - acc[i, r_]
            for j in range(T_dims[t, 1]):
                if T_i[t, I_VERT, j] == 0:
                    continue
                zc = rc[i, j]
                zr = rrate[i, j]
                k = onidx[i, j]
                if k >= 0:
                    zc += w_on[k]
                    zr += wd_on[k]
                d = T_i[t, I_DOF, j]
                F_all[i, j] = (T_f[t, F_STATIC, j] - T_f[t, F_K, j] * (unew[i, d] - zc)
                               - T_f[t, F_C, j] * (vnew[i, d] - zr))

        # --- the active set: tension lifts a wheel, a lifted wheel that would press lands --------
        changed = False
        solve = False
        for i in range(nv):
            if not redo[i]:
                continue
            redo[i] = False
            if not unilateral:
                continue
            t = vtype[i]
            if T_dims[t, 0] == 0:
                continue  # a moving force has no tyre
            mask = E_mask[st[i]]
            new = mask
            for j in range(T_dims[t, 1]):
                if T_i[t, I_VERT, j] == 0:
                    continue
                if (mask >> j) & 1:
                    if F_all[i, j] > 0.0:
                        new &= ~T_bits[t, j]
                elif F_all[i, j] < 0.0:
                    new |= T_bits[t, j]
            if new == mask:
                continue
            if iters >= MAX_SET_ITER:
                cset[1] += 1  # accept the last solution (counted)
                continue
            e = find_state(E_base, E_mask, t, new)
            if e < 0:
                cset[2] = t
                cset[3] = new
                return -1
            st[i] = e
            changed = True
            redo[i] = True
            changed_v[i] = True
            _free_solution(i, t, e, u, v, acc, fc, T_HAT, T_PT, T_f, T_dims, E_mask, z[i])
            if vk1[i] > vk0[i]:
                solve = True
                for k in range(vk0[i], vk1[i]):
                    lifted = (new >> pc[k]) & 1
                    for p in range(m):
                        LAMT[p, k] = 0.0 if lifted else a_k[k] * PHIT[p, k] + c_k[k] * PHIVT[p, k]
        if not changed:
            break
        iters += 1
        cset[0] += 1

    # --- commit the step ---------------------------------------------------------------------
    ctrl[3] += 1
    for p in range(m_true):
        q_io[p] = q_n[p]
        qd_io[p] = qd_n[p]
        qdd_io[p] = qdd_n[p]
    for i in range(nv):
        for r_ in range(n):
            u[i, r_] = unew[i, r_]
            v[i, r_] = vnew[i, r_]
            acc[i, r_] = anew[i, r_]
    n_deck = 0
    for i in range(nv):
        t = vtype[i]
        mask = E_mask[st[i]]
        mask0 = E_mask[vstate[i]]
        vstate[i] = st[i]
        for j in range(nc):
            force_all[i, j] = np.nan
        for j in range(T_dims[t, 1]):
            if T_i[t, I_VERT, j] == 0:
                continue
            f = F_all[i, j]
            if (mask >> j) & 1:
                f = 0.0
                dyn[i, j, D_AIR] += 1.0
                if not (mask0 >> j) & 1:
                    dyn[i, j, D_LIFTS] += 1.0
            force_all[i, j] = f
            df = f - T_f[t, F_STATIC, j]
            dyn[i, j, D_SUM] += df
            dyn[i, j, D_SUMSQ] += df * df
            dyn[i, j, D_MAX] = max(dyn[i, j, D_MAX], f)
            dyn[i, j, D_MIN] = min(dyn[i, j, D_MIN], f)
            dyn[i, j, D_N] += 1.0
            if onidx[i, j] >= 0:
                out_f[0, n_deck] = sc[i, j]
                out_f[1, n_deck] = yc[i, j]
                out_f[2, n_deck] = f
                out_i[n_deck] = i
                n_deck += 1
    return n_deck


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def coupled_steps(KIN, vtype, vstate, q_io, qd_io, qdd_io, u, v, acc, Xd, Xdi, Xt, Xti, QH, FH, out_f, out_i, offsets,
                  dyn, ctrl, cset):
    """``nb`` consecutive :func:`coupled_step` calls in one compiled call (a block of structural steps).

    The vehicles do not change inside the block (the lockstep loop makes one block per traffic
    step), only their positions: ``KIN[b]`` holds them at the end of step ``b``.  The state is
    updated in place as by ``nb`` calls of :func:`coupled_step`, with the same arithmetic.

    Parameters
    ----------
    KIN
        (nb, 3, nv) front position [m], lateral position [m], speed [m/s] of every slot at the
        end of each step.
    vtype, vstate, q_io, qd_io, qdd_io, u, v, acc, Xd, Xdi, Xt, Xti, dyn, ctrl, cset
        As :func:`coupled_step`.
    QH
        (nb, m) output: modal coordinates after each step.
    FH
        (nb, nv, nc) output: tyre force of every vertical contact after each step [N, + down]
        (NaN elsewhere), the ``force_all`` of :func:`coupled_step`.
    out_f, out_i
        (3, >= P) and (>= P,) outputs: the on-deck vertical contacts of all steps, concatenated
        (``out_f``/``out_i`` of :func:`coupled_step`), step ``b`` at ``offsets[b]:offsets[b + 1]``.
    offsets
        (nb + 1,) int64: ``offsets[0]`` given (where step 0 writes), the others output.

    Returns
    -------
    int
        The number of steps done: ``nb``, or fewer when a step needs a contact state that the
        table does not hold yet (:func:`coupled_step` returned -1; ``cset`` names it): the state
        is then that after the steps done, and the block is resumed from there.
    """
    nb = KIN.shape[0]
    m = q_io.shape[0]
    for b in range(nb):
        o = offsets[b]
        p = coupled_step(KIN[b, 0], KIN[b, 1], KIN[b, 2], vtype, vstate, q_io, qd_io, qdd_io, u, v, acc, Xd, Xdi, Xt,
                         Xti, out_f[:, o:], out_i[o:], FH[b], dyn, ctrl, cset)
        if p < 0:
            return b
        offsets[b + 1] = o + p
        for i in range(m):
            QH[b, i] = q_io[i]
    return nb
