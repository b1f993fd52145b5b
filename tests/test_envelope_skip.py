"""The skipping deck envelope (:class:`cosim.response.envelope.DeckEnvelope` with ``skip``) is exact.

Rows whose rigorous bound over a run of steps stays inside their running ``[min, max]`` are not
evaluated (:mod:`cosim.response.envelope_kernel`).  Checked here:

* the assumption it rests on, on this machine's BLAS: a float32 matrix product on some rows gives
  the bits of the product on all rows (two or more rows and columns; both layouts);
* the bound holds: every float32 value of a run lies within ``A_r q_ref -+ B_r``, also for
  adversarial modal histories (large offsets, one mode alone, cancelling modes);
* the residual kernels sum their 12 terms in the stated order (the float32 field sum, the float64 sum
  of the selected outputs), to the bit;
* a candidate row whose values so far plus or minus the bound of what is still to be added stay inside its
  envelope needs no more (:func:`~cosim.response.envelope_kernel.residual_needed`, used for the tiled far
  field): checked against residuals added at the bound;
* envelopes with skipping equal those without to the bit (values and times), modal and with the
  static correction (a moving truck on a plate, the deck-wide cut-off influence), over blocks of
  random sizes across the buffer's flushes, including a flush of one step, while most row-steps are
  skipped.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from cosim.bridge import modal as mmod
from cosim.bridge import plate as plmod
from cosim.bridge import residual as rmod
from cosim.response import envelope_kernel as ek
from cosim.response.correction import StaticCorrection
from cosim.response.envelope import DeckEnvelope

PLATE = plmod.PlateData(span=12.0, width=6.0, thickness=0.3, element_size=0.75)


@pytest.fixture(scope="module")
def plate():
    st = plmod.build(PLATE)
    mm = mmod.modal_model_from_structure(st, n_modes=12)
    return st, mm


def test_blas_rows_subset_gives_the_same_bits() -> None:
    """float32 GEMM: the product on a subset of rows equals the rows of the product on all rows, bit for bit
    (the skipping envelope relies on it; a GEMV, one row or one column, rounds differently and is avoided)."""
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4000, 30)).astype(np.float32)
    Q = rng.standard_normal((512, 30)).astype(np.float32)
    Y = A @ Q.T
    YT = Q @ A.T
    for n in (2, 3, 7, 16, 17, 33, 257, 1999):
        for i0, i1 in ((0, 50), (50, 101), (3, 5), (500, 512), (0, 512)):
            rows = np.sort(rng.choice(len(A), n, replace=False))
            assert np.array_equal(A[rows] @ Q[i0:i1].T, Y[rows, i0:i1])
            assert np.array_equal(Q[i0:i1] @ A[rows].T, YT[i0:i1, rows])


def _bound(A: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The interval of block_candidates, written out in numpy (float64)."""
    Q64 = Q.astype(np.float64)
    mx, mn = Q64.max(axis=0), Q64.min(axis=0)
    qref, D, M = 0.5 * (mx + mn), 0.5 * (mx - mn), np.abs(Q64).max(axis=0)
    m = A.shape[1]
    u = 2.0**-24
    g = ek.GAMMA_MARGIN * m * u / (1 - m * u)
    w = (D * (1 + 1e-12) + 1e-15 * np.abs(qref) + g * M + 3 * g * np.abs(qref)) * (1 + 4 * u)
    return A.astype(np.float64) @ qref, (np.abs(A.astype(np.float64)) @ w) * (1 + 4 * g)


@pytest.mark.parametrize("case", ["smooth", "offset", "one_mode", "cancel"])
def test_bound_contains_every_float32_value(case: str) -> None:
    """Every float32 product value of a run lies in the interval of the bound; a row whose running extremes
    enclose the interval is not marked, and one whose extremes the values exceed is."""
    rng = np.random.default_rng(hash(case) % 2**32)
    m, n = 30, 50
    A = rng.standard_normal((3000, m)).astype(np.float32)
    t = np.arange(n)[:, None]
    if case == "smooth":
        Q = np.sin(0.1 * t * (1 + np.arange(m)) + rng.uniform(0, 6, m)) * rng.uniform(0.1, 1, m)
    elif case == "offset":  # large static part, tiny motion: the float32 rounding term matters
        Q = 1e3 * rng.uniform(0.5, 1, m) + 1e-4 * rng.standard_normal((n, m))
    elif case == "one_mode":
        Q = np.zeros((n, m))
        Q[:, 4] = np.cos(0.3 * t[:, 0])
    else:  # rows whose modes cancel: A r q small against |A| |q|
        Q = np.ones((n, m)) + 1e-6 * rng.standard_normal((n, m))
        A[:, 1::2] = -A[:, 0::2]
    Q = np.ascontiguousarray(Q, np.float32)
    Y = (A @ Q.T).astype(np.float64)
    yref, B = _bound(A, Q)
    assert np.all(Y <= (yref + B)[:, None]) and np.all(Y >= (yref - B)[:, None])
    mark = np.zeros(len(A), np.uint8)
    AT = np.ascontiguousarray(A.T)
    # extremes outside the interval (twice its half-width: the kernel sums in float32, about its own centre):
    # nothing to evaluate; the run's own extremes: rows with B > 0 marked
    idx = np.full(len(A), -1, np.int64)
    assert ek.block_candidates(AT, Q, 0, n, yref - 2.01 * B - 1e-300, yref + 2.01 * B + 1e-300,
                              mark, np.zeros(len(A)), False, 0, idx) == 0
    cnt = ek.block_candidates(AT, Q, 0, n, Y.min(axis=1), Y.max(axis=1), mark, np.zeros(len(A)), False, 0, idx)
    assert cnt == np.count_nonzero(mark) and np.all(mark[B > 0] == 1)
    assert np.array_equal(idx[:cnt], np.flatnonzero(mark))  # the kernel's list of the marked rows
    # the bound is not loose beyond the triangle inequality over the modes (and the float32 term)
    assert np.all(B <= np.abs(A.astype(float)) @ (0.5 * np.ptp(Q.astype(float), axis=0) + 2e-5 * np.abs(Q).max(axis=0))
                  + 1e-300)


def _fill(env: DeckEnvelope, t: np.ndarray, Q: np.ndarray, contacts, seed: int) -> None:
    """Feed the envelope single steps and blocks of random sizes (a step of one contact set per step)."""
    rng = np.random.default_rng(seed)
    from types import SimpleNamespace

    k, n = 0, len(t)
    while k < n:
        nb = 1 if rng.random() < 0.1 else int(rng.integers(2, 140))
        nb = min(nb, n - k)
        if nb == 1:
            env.add(t[k], Q[k], None if contacts is None else contacts[k])
        else:
            res = None
            if contacts is not None:
                part = contacts[k:k + nb]
                res = SimpleNamespace(deck_s=np.concatenate([c[0] for c in part]),
                                      deck_y=np.concatenate([c[1] for c in part]),
                                      deck_force=np.concatenate([c[2] for c in part]),
                                      offsets=np.concatenate([[0], np.cumsum([len(c[0]) for c in part])]).astype(np.int64))
            env.add_block(t[k:k + nb], Q[k:k + nb], res)
        k += nb
    env.flush()


def _crossing(mesh, n: int):
    """Times (n,) and on-deck contacts of ``n`` steps of a four-wheel load crossing the plate at 8 m/s (16 m over
    the 12 m plate) with a varying force."""
    t = 0.002 * np.arange(n)
    length = float(mesh.grid_x[-1] - mesh.grid_x[0])
    base_x = np.array([0.0, -1.3, -5.0, -6.3])
    base_y = np.array([-0.9, 0.9, -0.9, 0.9])
    rng = np.random.default_rng(9)
    contacts = []
    for k in range(n):
        s = base_x + 8.0 * t[k] + 3.0
        on = (s >= 0.0) & (s <= length)
        f = 5e4 * (1 + 0.2 * np.sin(2 * math.pi * 3.0 * t[k] + np.arange(4))) * (1 + 0.01 * rng.standard_normal(4))
        contacts.append((s[on], base_y[on], f[on]))
    return t, contacts


def skip_equals_full(mm, corr, n: int = 2000) -> DeckEnvelope:
    """Envelopes with and without skipping under :func:`_crossing` with the static correction ``corr``: asserts
    the same bits (values and times) and returns the skipping one."""
    t, contacts = _crossing(corr_mesh(corr), n)
    Q = _modal_history(mm, n, 5)
    full = DeckEnvelope(mm, block=512, correction=corr, skip=False)
    fast = DeckEnvelope(mm, block=512, correction=corr, skip=True, run=40)
    _fill(full, t, Q, contacts, 4)
    _fill(fast, t, Q, contacts, 4)
    for a in ("vmin", "vmax", "tmin", "tmax"):
        assert np.array_equal(getattr(full, a), getattr(fast, a)), a
    return fast


def corr_mesh(corr):
    """The deck grid of a StaticCorrection as the few attributes :func:`_crossing` reads."""
    from types import SimpleNamespace

    return SimpleNamespace(grid_x=corr.gx, grid_y=corr.gy)


def _modal_history(mm, n: int, seed: int) -> np.ndarray:
    """Modal coordinates of a passing load: a growing, then decaying vibration about a static part (the
    envelopes stop growing after the first second)."""
    rng = np.random.default_rng(seed)
    t = 0.002 * np.arange(n)[:, None]
    w = np.asarray(mm.omega)[None, :]
    amp = rng.uniform(0.2, 1.0, mm.n_modes) / np.asarray(mm.omega) ** 2
    env = np.minimum(1.0, t / 0.3) * np.exp(-np.maximum(0.0, t - 0.6) / 0.5)
    return 1e3 * amp * (env * np.sin(w * t + rng.uniform(0, 6, mm.n_modes)) + 0.3)


@pytest.mark.parametrize("run", [2, 17, 50])
def test_skipping_envelope_equals_every_row_every_step(plate, run: int) -> None:
    """Modal envelopes with and without skipping: the same bits (values and times), most row-steps skipped."""
    _, mm = plate
    n = 3000 + 1  # 3001 steps = 5 flushes of 512 + 441 ...
    t = 0.002 * np.arange(n)
    Q = _modal_history(mm, n, run)
    full = DeckEnvelope(mm, block=512, skip=False)
    fast = DeckEnvelope(mm, block=512, skip=True, run=run)
    _fill(full, t, Q, None, 1)
    _fill(fast, t, Q, None, 1)
    for a in ("vmin", "vmax", "tmin", "tmax"):
        assert np.array_equal(getattr(full, a), getattr(fast, a)), a
    assert fast.rows_evaluated < 0.5 * fast.rows_total
    # a buffer flushed after a single step (block of 1 + final flush of 1)
    one_f, one_s = DeckEnvelope(mm, block=7, skip=False), DeckEnvelope(mm, block=7, skip=True, run=run)
    for env in (one_f, one_s):
        _fill(env, t[:15], Q[:15], None, 2)  # 15 = 2 x 7 + 1
    for a in ("vmin", "vmax", "tmin", "tmax"):
        assert np.array_equal(getattr(one_f, a), getattr(one_s, a)), a


def test_skipping_envelope_with_the_static_correction(plate) -> None:
    """With the deck-wide residual of the truncated modes (cut-off influence) under a truck crossing the plate:
    the same bits with and without skipping; rows far from the wheels are skipped."""
    st, mm = plate
    mesh = st.mesh
    inf = rmod.build_residual(st, mm, radius=rmod.DEFAULT_RADIUS)
    corr = StaticCorrection(mesh, inf)
    fast = skip_equals_full(mm, corr)
    assert fast.rows_evaluated < 0.4 * fast.rows_total  # measured 0.23
    t = _crossing(mesh, 2000)[0]
    Q = _modal_history(mm, 2000, 5)
    # the residual changed the envelopes (the test exercises it)
    plain = DeckEnvelope(mm, block=512, skip=True)
    _fill(plain, t, Q, None, 4)
    assert not np.array_equal(plain.vmin, fast.vmin)


def test_residual_needed_keeps_every_column_that_can_set_an_extreme() -> None:
    """:func:`~cosim.response.envelope_kernel.residual_needed`: a column it passes over never sets a new extreme,
    whatever residual within the bound is added by float32 additions (terms of random sizes and signs, added one
    by one as the kernels do, adversarially at the bound); columns with NaN are kept; a column whose values plus
    the bound plainly cross the envelope is kept."""
    rng = np.random.default_rng(5)
    n, nc, R = 40, 300, 1000
    passed = 0
    for trial in range(20):
        idx = np.sort(rng.choice(R, nc, replace=False)).astype(np.int64)
        scale = 10.0 ** rng.integers(-6, 6)
        Y = (scale * (rng.standard_normal((n, nc)) + rng.uniform(-3, 3, nc))).astype(np.float32)
        vmin = np.full(R, -np.inf)
        vmax = np.full(R, np.inf)
        y64 = Y.astype(np.float64)
        vmax[idx] = y64.max(axis=0) + scale * rng.uniform(0.0, 0.5, nc)
        vmin[idx] = y64.min(axis=0) - scale * rng.uniform(0.0, 0.5, nc)
        extra = np.zeros(R)
        extra[idx] = scale * rng.uniform(0.0, 0.4, nc) * (rng.uniform(size=nc) < 0.9)
        pmax = int(rng.integers(0, 9))
        if trial == 3:
            Y[5, 7] = np.nan
        keep = np.zeros(nc, np.uint8)
        count = ek.residual_needed(Y, idx, vmin, vmax, extra, pmax, keep)
        assert count == int(keep.sum())
        if trial == 3:
            assert keep[7] == 1
        # a residual within the bound: pmax + 1 float32 terms whose magnitudes sum to extra, all of one sign
        # (the largest push) or of random signs, added one by one
        for sign in (1.0, -1.0, 0.0):
            Z = Y.copy()
            w = rng.uniform(size=(pmax + 1, nc))
            w /= w.sum(axis=0)
            sg = np.full((pmax + 1, n, nc), sign) if sign else rng.choice([-1.0, 1.0], (pmax + 1, n, nc))
            for j in range(pmax + 1):
                Z = Z + (sg[j] * (w[j] * extra[idx])).astype(np.float32)
            z64 = Z.astype(np.float64)
            gone = keep == 0
            assert np.all(z64.max(axis=0)[gone] <= vmax[idx][gone])
            assert np.all(z64.min(axis=0)[gone] >= vmin[idx][gone])
        passed += int((keep == 0).sum())
        # crossing columns are kept
        cross = (y64.max(axis=0) + extra[idx] > vmax[idx]) | (y64.min(axis=0) - extra[idx] < vmin[idx])
        assert np.all(keep[cross] == 1)
    assert passed > 500  # the test exercised columns passed over


def test_residual_kernels_sum_the_terms_in_order() -> None:
    """The written-out sums of the residual kernels round as the docstrings state, to the bit (numpy, element by
    element): the float32 lines of an element on ``b = const`` and a wheel's field on them
    (:func:`~cosim.response.correction._lines`, :func:`~cosim.response.correction._apply`, used by the skipping
    and the full envelope alike), and the float64 sum of the selected outputs
    (:func:`~cosim.response.correction.selected_block`).  The lines reproduce the 12-term ACM sum to float32
    rounding."""
    from cosim.numerics import acm
    from cosim.response import correction as cm

    rng = np.random.default_rng(11)
    f32 = np.float32
    for n in (1, 5, 8, 33, 313):
        H = (rng.standard_normal(12 * n) * 10.0 ** rng.integers(-12, -6, 12 * n)).astype(np.float32)
        Hj = [H[j * n:(j + 1) * n] for j in range(12)]
        for a, b in ((0.3, -0.7), (-1.0, 1.0), (0.0, 0.0), (0.93, 1e-9)):
            Hd = np.empty(4 * n, np.float32)
            cm._lines(H, n, b, Hd)
            cb = [f32(v) if abs(v) > 1e-20 else f32(0.0) for v in (b, b * b, b * b * b)]
            ref = [Hj[0] + cb[0] * Hj[2] + cb[1] * Hj[5] + cb[2] * Hj[9],
                   Hj[1] + cb[0] * Hj[4] + cb[1] * Hj[8] + cb[2] * Hj[11],
                   Hj[3] + cb[0] * Hj[7], Hj[6] + cb[0] * Hj[10]]
            assert np.array_equal(Hd.view(np.int32), np.concatenate(ref).view(np.int32))
            f = 4.2e4
            t = np.empty(n, np.float32)
            cm._apply(Hd, n, f, a, t)
            w = [f32(v) if abs(v) > 1e-20 * f else f32(0.0) for v in (f, f * a, f * (a * a), f * (a * a * a))]
            ref_t = w[0] * ref[0] + w[1] * ref[1] + w[2] * ref[2] + w[3] * ref[3]
            assert ref_t.dtype == np.float32 and np.array_equal(t.view(np.int32), ref_t.view(np.int32))
            exact = f * sum(p * h.astype(np.float64) for p, h in zip(acm.terms(a, b), Hj))
            scale = f * sum(np.abs(h.astype(np.float64)) for h in Hj)
            assert np.all(np.abs(t - exact) <= 1e-6 * scale)
    gx, gy = np.linspace(0.0, 12.0, 17), np.linspace(-3.0, 3.0, 9)
    E, ns, P, nb = 16 * 8, 37, 90, 6
    Hsel = rng.standard_normal((E, 12, ns)) * 1e-9
    s, y = rng.uniform(-0.2, 12.2, P), rng.uniform(-3.2, 3.2, P)
    f = rng.uniform(1e3, 6e4, P)
    offsets = np.array([0, 10, 10, 31, 55, 80, P], np.int64)
    out = np.empty((nb, ns))
    cm.selected_block(s, y, f, offsets, gx, gy, 0.0, 0.0, Hsel, out)
    Pt = np.empty(12)
    for b in range(nb):
        ref = np.zeros(ns)
        for k in range(offsets[b], offsets[b + 1]):
            e = cm._terms(s[k], y[k], gx, gy, Pt)
            for j in range(12):
                ref = ref + (f[k] * Pt[j]) * Hsel[e, j]
        assert np.array_equal(out[b].view(np.int64), ref.view(np.int64))


def test_a_single_candidate_row_gets_its_residual(plate) -> None:
    """A run in which exactly one row may set an extreme: the skipping envelope evaluates that row as two
    copies (a BLAS product with one row rounds differently), and the residual goes to the copy its column
    map names; both copies must carry it, or the modal-only copy sets the extreme (found in review: the
    skipping envelope differed from the full one in this case)."""
    st, mm = plate
    mesh = st.mesh
    corr = StaticCorrection(mesh, rmod.build_residual(st, mm, radius=rmod.DEFAULT_RADIUS))
    n = 40
    t = 0.002 * np.arange(n)
    Q = _modal_history(mm, n, 3)
    contacts = [(np.array([6.0]), np.array([0.2]), np.array([8e4 * (1 + 0.1 * k / n)])) for k in range(n)]
    envs = [DeckEnvelope(mm, block=64, correction=corr, skip=s, run=50) for s in (False, True)]
    row = 3 * mesh.node_ids.size + 6 * int(mesh.locate(np.array([6.0 + mesh.grid_x[0]]), np.array([0.2]))[0][0]) + 3
    for env in envs:
        env.vmin[:] = -1e30  # every row but one cannot set an extreme
        env.vmax[:] = 1e30
        env.vmin[row], env.vmax[row] = np.inf, -np.inf
        _fill(env, t, Q, contacts, 7)
    assert envs[1].rows_evaluated == 2 * n  # one row, evaluated as two copies
    assert envs[0].vmax[row] == envs[1].vmax[row] and envs[0].vmin[row] == envs[1].vmin[row]
    plain = DeckEnvelope(mm, block=64, skip=False)
    _fill(plain, t, Q, None, 7)
    assert plain.vmax[row] != envs[1].vmax[row]  # the residual is in it


def test_near_field_groups_wandering_and_shared_contacts() -> None:
    """The near field of the cut-off residual, grouped by element and lateral coordinate (``field_block``), equals
    the 12-term sum of every contact (numpy, float64) to float32 accuracy, and the skipping envelope's evaluation
    of some rows over runs of steps (``field_block_sel``, grouped per run) has the same bits as ``field_block`` on
    those rows: with wheels that drift sideways at every step, two wheels on one element at one step at different
    lateral positions, a wheel back at an earlier lateral position, wheels on grid lines and steps without
    contacts."""
    from cosim.numerics import acm
    from cosim.response import correction as cm

    rng = np.random.default_rng(5)
    gx, gy = np.linspace(0.0, 8.0, 9), np.linspace(-2.0, 2.0, 5)
    nxc = gx.size - 1
    E, R = nxc * (gy.size - 1), 70
    ptr = np.zeros(E + 1, np.int64)
    rows, Hs = [], []
    for e in range(E):
        r = np.sort(rng.choice(R, int(rng.integers(5, 40)), replace=False))
        rows.append(r)
        Hs.append(rng.standard_normal((r.size, 12)) * 10.0 ** rng.integers(-9, -5, (r.size, 1)))
        ptr[e + 1] = ptr[e] + r.size
    inf = rmod.ResidualInfluence(ptr=ptr, rows=np.concatenate(rows), H=np.concatenate(Hs), n_nodes=0,
                                 n_elements=E, radius=2.0, n_modes=0)
    pack = cm.pack_influence(inf)
    Hf = [h.astype(np.float32).astype(np.float64) for h in Hs]
    steps = []
    for b in range(24):
        s = [1.3 + 0.05 * b, 1.31 + 0.05 * b, 6.0 - 0.1 * b, 3.0, gx[2]]
        y = [0.7 * np.sin(0.4 * b), -0.4, 0.3 if b % 4 else -0.6, 0.2 * (b % 3), gy[1]]
        f = rng.uniform(1e3, 6e4, 5)
        if b % 9 == 4:
            s, y, f = [], [], []
        steps.append((np.array(s, float), np.array(y, float), np.asarray(f, float)))
    s = np.concatenate([c[0] for c in steps])
    y = np.concatenate([c[1] for c in steps])
    f = np.concatenate([c[2] for c in steps])
    offsets = np.concatenate([[0], np.cumsum([len(c[0]) for c in steps])]).astype(np.int64)
    nb = len(steps)
    Y = np.zeros((nb, R), np.float32)
    cm.field_block(s, y, f, offsets, gx, gy, 0.0, 0.0, *pack, Y)
    for b in range(nb):
        ref = np.zeros(R)
        scale = np.zeros(R)
        for k in range(offsets[b], offsets[b + 1]):
            e, a, bb = cm._local(s[k], y[k], gx, gy)
            ref[rows[e]] += f[k] * (Hf[e] @ np.array(acm.terms(a, bb)))
            scale[rows[e]] += f[k] * np.abs(Hf[e]).sum(axis=1)
        assert np.all(np.abs(Y[b] - ref) <= 1e-6 * scale)
    # the skipping envelope's path: some rows, runs of steps, the same bits
    ptr_, Ht, rptr, rstart, rlen = pack
    Hm = cm.influence_abs(pack)
    scattered = np.sort(rng.choice(R, 40, replace=False))  # R = 70 rows
    col = np.full(R, -1, np.int64)
    eslot, els = np.full(E, -1, np.int64), np.zeros(E, np.int64)
    Fe, acc, extra = np.zeros(E), np.zeros(E), np.zeros(R)
    ce, ca, cb = np.empty(len(s), np.int64), np.empty(len(s)), np.empty(len(s))
    cm.contact_cells(s, y, gx, gy, 0.0, 0.0, ce, ca, cb)
    for k in range(len(s)):  # the cells are _local's
        assert (ce[k], ca[k], cb[k]) == cm._local(s[k], y[k], gx, gy)
    for wanted, (b0, b1) in itertools.product((scattered, np.union1d(scattered[::4], np.arange(R // 4, 3 * R // 4))),
                                               ((0, 7), (7, 8), (8, 24))):  # single columns, and long runs
        ne, _ = cm.residual_run(ce, f, offsets, b0, b1, ptr_, Hm, rptr, rstart, rlen, eslot, els, Fe, acc, extra)
        sel = cm.select_positions(els, ne, ptr_, rptr, rstart, rlen, wanted, col)
        assert np.all(col == -1)
        Ysel = np.zeros((b1 - b0, wanted.size), np.float32)
        if ne:
            cm.field_block_sel(ce, ca, cb, f, offsets, b0, b1, ptr_, Ht, eslot, els, *sel, Ysel)
        eslot[els[:ne]] = -1
        assert np.array_equal(Ysel.view(np.int32), Y[b0:b1][:, wanted].view(np.int32))
        assert np.all(np.abs(Ysel) <= extra[wanted] * (1 + 1e-5) + 1e-30)
