"""Streaming envelopes of every deck node and element."""

from __future__ import annotations

import itertools
import time

import numpy as np

from cosim.core import state as _state
from cosim.io import layout as L
from cosim.response.envelope_kernel import gather_rows


class DeckEnvelope:
    """Envelopes (minimum and maximum, with their times) of every deck node and element.

    Displacements (vertical, lateral, torsional at every node) and stresses (sigma_xx,
    sigma_yy, tau_xy at the top and bottom of every element) are linear in the modal
    coordinates, ``y = A q``.  The modal coordinates of every structural step are
    buffered and the fields of a whole block are evaluated with float32 matrix products
    (BLAS-3), so the envelopes are exact at the structural step (to the float32 rounding of
    the product, ~1e-7 relative); memory is one block.

    Rows that cannot set a new extreme are skipped (``skip``): the block is cut into runs of
    about ``run`` steps, a rigorous bound of every row's values over a run
    (:func:`cosim.response.envelope_kernel.block_candidates`) picks the rows whose interval
    leaves their running ``[min, max]`` (or that the static correction reaches in that run),
    and only those rows are evaluated, by the same BLAS product on fewer rows.  The result is
    that of evaluating every row at every step, to the bit (``tests/test_envelope_skip.py``); a
    long run spends a fraction of the work once its envelopes have grown.

    Parameters
    ----------
    modal
        The modal model (``shapes`` (N, 6, m) and ``stress`` (E, 2, 3, m)).
    block
        Steps buffered per evaluation.
    correction
        :class:`~cosim.response.correction.StaticCorrection` with a deck-wide influence: the residual
        of the truncated modes under the wheels of every step is added to the fields before the
        extremes are taken (pass the contacts to :meth:`add` / :meth:`add_block`).  None: modal only.
        With a low-rank far field (``correction.lowrank``,
        :class:`~cosim.bridge.residual_lowrank.ResidualLowRank` of rank ``r``) its ``r`` residual modes
        ``U`` are ``r`` more columns of ``A`` and their quasi-static coordinates ``c(t) = sum_k P_k
        W_e(k)^T P_acm(s_k, t_k)`` of every step (computed from the step's contacts at the flush,
        :func:`cosim.response.correction.selected_block`) ``r`` more columns of ``Q``: the skipping bound
        treats them as modes, so it stays rigorous.  With a tiled far field (``correction.tiles``,
        :class:`~cosim.bridge.residual_tiles.TiledFarField`) every tile's coordinates are computed for the
        buffered steps at the flush, their bound is added to the residual bound of every row, and the far
        field is added to the evaluated rows after the near field (:mod:`cosim.response.tile_field`).
    skip
        Evaluate only the rows that can set a new extreme (exact; False: every row at every step).
    run
        Steps per run of the skipping test (a block is cut into runs of at least 2 steps).
    """

    def __init__(self, modal, block: int = 512, correction=None, skip: bool = True, run: int = 50) -> None:
        shapes = np.asarray(modal.shapes)
        N, _, m = shapes.shape
        self.n_nodes = N
        node_part = shapes[:, [2, 1, 3], :].reshape(N * 3, m)
        stress = np.asarray(modal.stress)
        self.n_elements = stress.shape[0]
        # float32 halves the memory traffic of the block product (envelopes to ~1e-7 relative)
        A = np.vstack([node_part, stress.reshape(-1, m)])
        self.n_modal = m
        low = getattr(correction, "lowrank", None) if correction is not None else None
        self.lowrank = low if low is not None and low.rank > 0 and correction.influence is not None else None
        if self.lowrank is not None:
            A = np.hstack([A, self.lowrank.U])
            self._W = np.ascontiguousarray(self.lowrank.W, np.float64)  # (E, 12, r)
            self._C = np.zeros((block, self.lowrank.rank))
        self.A = np.ascontiguousarray(A, dtype=np.float32)
        R = self.A.shape[0]
        self.block = block
        self.Q = np.zeros((block, self.A.shape[1]), dtype=np.float32)
        self.T = np.zeros(block)
        self.k = 0
        self.vmin = np.full(R, np.inf)
        self.vmax = np.full(R, -np.inf)
        self.tmin = np.zeros(R)
        self.tmax = np.zeros(R)
        self.correction = correction if correction is not None and correction.influence is not None else None
        if self.correction is not None:
            from cosim.response.correction import ContactBuffer

            self._contacts = ContactBuffer()
        # tiled far field (bridge.correction_tile): the coordinates of every tile at the buffered steps
        self.tiles = getattr(self.correction, "tiles", None) if self.correction is not None else None
        if self.tiles is not None:
            self._Ct = np.zeros((block, self.tiles.n_tiles * self.tiles.rank), np.float32)
        self.skip = bool(skip)
        self.run = max(2, int(run))
        self._AT = np.ascontiguousarray(self.A.T)  # (m, R) for the bound (block_candidates)
        self._mark = np.zeros(R, np.uint8)
        self._idx = np.zeros(R, np.int64)  # the marked rows of a run (block_candidates; scratch, not state)
        self._col = np.full(R, -1, np.int64)
        self._extra = np.zeros(R)  # bound of the residual per row over a run (correction.residual_run)
        if self.correction is not None:
            from cosim.response.correction import influence_abs

            E = self.correction.influence.ptr.size - 1
            self._Hm = influence_abs(self.correction._pack)
            self._eslot = np.full(E, -1, np.int64)
            self._els = np.zeros(E, np.int64)
            self._Fe = np.zeros(E)
            self._acc = np.zeros(E)
        self.rows_evaluated = 0  # row-steps evaluated, for the work saved by skipping
        self.rows_total = 0
        self.rows_far = 0  # row-steps whose tiled far field was evaluated
        self._keep = np.zeros(R, np.uint8)  # scratch of the skipping flush: rows that still need their far field
        self._far = np.zeros(R)  # the far field's bound per row over a run (tiles)
        # work buffers of the skipping flush (:meth:`_product`; contents are scratch, not state)
        self._work_a = np.empty(0, np.float32)
        self._work_y = np.empty(0, np.float32)

    _STATE = ("Q", "T", "k", "vmin", "vmax", "tmin", "tmax", "_mark", "_col", "_extra", "_eslot", "_els", "_Fe",
              "_acc", "rows_evaluated", "rows_total", "rows_far")

    def get_state(self) -> dict:
        """Plain-data state (:mod:`cosim.core.state`): the buffered steps not yet evaluated, the running
        minimum and maximum of every row and their times, the skipping bookkeeping, the buffered contacts."""
        out = _state.collect(self, self._STATE)
        if self.correction is not None:
            out.update(_state.nest("contacts", self._contacts.get_state()))
        return out

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        _state.apply(self, state, [n for n in self._STATE if n in state])
        if self.correction is not None:
            self._contacts.set_state(_state.part("contacts", state))

    def add(self, t: float, q: np.ndarray, contacts: tuple | None = None) -> None:
        """Buffer the modal coordinates of one step at time ``t`` [s] (and its on-deck contacts
        ``(s, y, force)`` when corrected)."""
        if self.correction is not None:
            if contacts is None:
                contacts = (np.zeros(0), np.zeros(0), np.zeros(0))
            self._contacts.append_step(*contacts)
        self.Q[self.k, :self.n_modal] = q
        self.T[self.k] = t
        self.k += 1
        if self.k == self.block:
            self.flush()

    def add_block(self, t: np.ndarray, Q: np.ndarray, res=None) -> None:
        """Buffer the modal coordinates ``Q`` (nb, m) of several steps at times ``t`` (nb,) [s]
        (and, when corrected, the on-deck contacts of the :class:`BlockResult` ``res``)."""
        i = 0
        while i < len(t):
            n = min(len(t) - i, self.block - self.k)
            if self.correction is not None:
                self._contacts.append(res.deck_s, res.deck_y, res.deck_force, res.offsets, i, i + n)
            self.Q[self.k:self.k + n, :self.n_modal] = Q[i:i + n]
            self.T[self.k:self.k + n] = t[i:i + n]
            self.k += n
            i += n
            if self.k == self.block:
                self.flush()

    def runs(self, k: int) -> list[tuple[int, int]]:
        """The runs ``(i0, i1)`` of the skipping test over ``k`` buffered steps: about ``run`` steps each,
        none shorter than 2 (a BLAS product with one column takes another code path, other bits)."""
        n = max(1, min(k // 2, round(k / self.run)))  # k / n >= 2: every run has 2 steps or more
        edges = [round(i * k / n) for i in range(n + 1)]
        return list(itertools.pairwise(edges))

    def flush(self) -> None:
        """Evaluate the buffered steps and update the envelopes."""
        k = self.k
        if k == 0:
            return
        if self.lowrank is not None:
            self._far_coordinates(k)
        if self.tiles is not None:
            self._tile_coordinates(k)
        self.rows_total += k * self.A.shape[0]
        if not self.skip or k == 1:  # one step: the full product (as the buffer's last flush may have)
            self.rows_evaluated += k * self.A.shape[0]
            if self.correction is not None:
                self._flush_corrected()
            else:
                self._flush_full()
            return
        from cosim.response import envelope_kernel as ek

        corr = self.correction
        if corr is not None:
            from cosim.response.correction import (
                field_block_sel,
                residual_run,
                select_positions,
            )
            from cosim.response.tile_field import tile_add, tile_bound

            s, _, f, offsets = self._contacts.arrays()
            ce, ca, cb = self._contacts.cells(corr.gx, corr.gy, corr.x0, corr.y_mid)
            ptr, Ht, rptr, rstart, rlen = corr._pack
            tm = corr.timers
            t_corr = 0.0  # wall time in the residual kernels
        for i0, i1 in self.runs(k):
            ne = pmax = 0
            if corr is not None:
                t0 = time.perf_counter()
                ne, pmax = residual_run(ce, f, offsets, i0, i1, ptr, self._Hm, rptr, rstart, rlen, self._eslot,
                                        self._els, self._Fe, self._acc, self._extra)
                t1 = time.perf_counter()
                t_corr += t1 - t0
                tm["bound"] = tm.get("bound", 0.0) + t1 - t0
            if self.tiles is not None and ne:
                t0 = time.perf_counter()
                tp = corr._tile_pack
                self._far[:] = 0.0
                if tile_bound(tp.trows, tp.tptr, tp.UabsT, self._Ct, i0, i1, offsets, tp.rank, self._far):
                    pmax += 1  # one more float32 addition per row: the far field
                    self._extra += self._far  # (the bits of adding the far bound to the near one in place)
                t1 = time.perf_counter()
                t_corr += t1 - t0
                tm["tiles"] = tm.get("tiles", 0.0) + t1 - t0
            nc = ek.block_candidates(self._AT, self.Q, i0, i1, self.vmin, self.vmax, self._mark, self._extra,
                                     corr is not None, pmax, self._idx)
            if nc == 0:
                if ne:
                    self._eslot[self._els[:ne]] = -1
                continue
            idx = self._idx[:nc]  # np.flatnonzero(self._mark), listed by the kernel
            dup = len(idx) == 1
            if dup:  # a BLAS product with one row takes another code path (other bits)
                idx = np.concatenate([idx, idx])
            self.rows_evaluated += (i1 - i0) * len(idx)
            Y = self._product(i0, i1, idx)  # (n, nc) float32 BLAS-3: the bits of the product on all rows
            if corr is not None and ne:
                t0 = time.perf_counter()
                sel = select_positions(self._els, ne, ptr, rptr, rstart, rlen, idx, self._col)
                t1 = time.perf_counter()
                field_block_sel(ce, ca, cb, f, offsets, i0, i1, ptr, Ht, self._eslot, self._els, *sel, Y)
                t2 = time.perf_counter()
                t_corr += t2 - t0
                tm["select"] = tm.get("select", 0.0) + t1 - t0
                tm["field_sel"] = tm.get("field_sel", 0.0) + t2 - t1
                if self.tiles is not None:
                    tp = corr._tile_pack
                    # the far field only where it can still matter: the modal and near parts are in now, so a
                    # row whose values plus or minus the far field's bound stay inside its envelope needs none
                    keep_far = self._keep[:len(idx)]
                    ek.residual_needed(Y, idx, self.vmin, self.vmax, self._far, 0, keep_far)
                    if dup:
                        keep_far[:] = keep_far.max()
                    idx_far = np.where(keep_far != 0, idx, -1)
                    self.rows_far += (i1 - i0) * int(np.count_nonzero(keep_far))
                    tile_add(Y, idx_far, i0, i1, offsets, tp.U, tp.row_tile, self._Ct, tp.rank, tp.n_tiles)
                    t3 = time.perf_counter()
                    t_corr += t3 - t2
                    tm["tiles"] = tm.get("tiles", 0.0) + t3 - t2
            if ne:
                self._eslot[self._els[:ne]] = -1
            if dup:  # the residual went to the second copy only (the row's column is the last one given)
                Y[:, 0] = Y[:, 1]
            ek.update_cols(Y, idx, self.T, i0, self.vmin, self.vmax, self.tmin, self.tmax)
        if corr is not None:
            corr.seconds += t_corr
            corr.timers["field"] += t_corr
            corr.timers["n_contacts"] = corr.timers.get("n_contacts", 0) + len(s)
            corr.timers["n_steps"] = corr.timers.get("n_steps", 0) + k
            self._contacts.reset()
        self.k = 0

    def _far_coordinates(self, k: int) -> None:
        """The quasi-static coordinates of the far field of the ``k`` buffered steps into ``Q[:k, m:]``."""
        from cosim.response.correction import selected_block

        corr = self.correction
        t0 = time.perf_counter()
        s, y, f, offsets = self._contacts.arrays()
        nb = min(k, offsets.size - 1)
        C = self._C[:k]
        C[nb:] = 0.0
        selected_block(s, y, f, offsets[:nb + 1], corr.gx, corr.gy, corr.x0, corr.y_mid, self._W, C[:nb])
        self.Q[:k, self.n_modal:] = C
        dt = time.perf_counter() - t0
        corr.seconds += dt
        corr.timers["field"] += dt
        corr.timers["far"] = corr.timers.get("far", 0.0) + dt

    def _tile_coordinates(self, k: int) -> None:
        """The coordinates of every tile of the tiled far field at the ``k`` buffered steps into ``_Ct[:k]``."""
        from cosim.response.tile_field import tile_coefficients

        corr = self.correction
        t0 = time.perf_counter()
        s, y, f, offsets = self._contacts.arrays()
        tp = corr._tile_pack
        tile_coefficients(s, y, f, offsets, corr.gx, corr.gy, corr.x0, corr.y_mid, tp.Cinv, tp.group, tp.enodes, tp.W,
                          self._Ct[:offsets.size - 1])
        dt = time.perf_counter() - t0
        corr.seconds += dt
        corr.timers["field"] += dt
        corr.timers["tiles"] = corr.timers.get("tiles", 0.0) + dt

    def _product(self, i0: int, i1: int, idx: np.ndarray) -> np.ndarray:
        """``Q[i0:i1] @ A[idx].T`` (float32 BLAS-3), with the gathered rows and the result in reused buffers.

        The same product as the expression (the same operands, layouts and BLAS call), without two fresh
        arrays per run of a megabyte or so each (whose pages the kernel would map and zero every time).
        """
        m = self.A.shape[1]
        n, nc = i1 - i0, len(idx)
        if self._work_a.size < nc * m:
            self._work_a = np.empty(nc * m, np.float32)
        if self._work_y.size < n * nc:
            self._work_y = np.empty(max(n * nc, 2 * self.run * self.A.shape[0]), np.float32)
        Ai = self._work_a[:nc * m].reshape(nc, m)
        gather_rows(self.A, np.ascontiguousarray(idx, np.int64), Ai)
        Y = self._work_y[:n * nc].reshape(n, nc)
        np.matmul(self.Q[i0:i1], Ai.T, out=Y)
        return Y

    def _flush_full(self) -> None:
        """:meth:`flush` of every row (modal fields)."""
        k = self.k
        Y = self.A @ self.Q[:k].T  # (R, k), float32 BLAS-3
        i_min = Y.argmin(axis=1)
        i_max = Y.argmax(axis=1)
        rows = np.arange(Y.shape[0])
        y_min = Y[rows, i_min].astype(np.float64)
        y_max = Y[rows, i_max].astype(np.float64)
        lo = y_min < self.vmin
        hi = y_max > self.vmax
        self.vmin = np.where(lo, y_min, self.vmin)
        self.tmin = np.where(lo, self.T[i_min], self.tmin)
        self.vmax = np.where(hi, y_max, self.vmax)
        self.tmax = np.where(hi, self.T[i_max], self.tmax)
        self.k = 0

    def _flush_corrected(self) -> None:
        """:meth:`flush` of every row with the static correction: fields (k, R) = modal + residual, then the extremes."""
        from cosim.response.correction import envelope_update

        k = self.k
        t0 = time.perf_counter()
        Y = self.Q[:k] @ self.A.T  # (k, R), float32 BLAS-3; one row per step, for the residual scatter
        t1 = time.perf_counter()
        s, y, f, offsets = self._contacts.arrays()
        self.correction.add_field(Y, s, y, f, offsets)
        if self.tiles is not None:
            from cosim.response.tile_field import tile_add

            tp = self.correction._tile_pack
            tile_add(Y, np.arange(Y.shape[1], dtype=np.int64), 0, k, offsets, tp.U, tp.row_tile, self._Ct, tp.rank,
                     tp.n_tiles)
        t2 = time.perf_counter()
        envelope_update(Y, self.T, self.vmin, self.vmax, self.tmin, self.tmax)
        t3 = time.perf_counter()
        tm = self.correction.timers
        tm["blas"] = tm.get("blas", 0.0) + t1 - t0
        tm["update"] = tm.get("update", 0.0) + t3 - t2
        tm["contacts"] = tm.get("contacts", 0.0) + (t2 - t1)
        tm["n_contacts"] = tm.get("n_contacts", 0) + len(s)
        tm["n_steps"] = tm.get("n_steps", 0) + k
        self._contacts.reset()
        self.k = 0

    def write(self, writer) -> None:
        """Write ``/envelopes/displacement_*`` (N, 3) and ``/envelopes/stress_*`` (E, 2, 3) with their times."""
        self.flush()
        n3 = self.n_nodes * 3
        shape_e = (self.n_elements, 2, 3)
        values = {"min": self.vmin, "max": self.vmax, "min_time": self.tmin, "max_time": self.tmax}
        for which, disp_spec, stress_spec in L.ENVELOPE_PAIRS:
            arr = values[which]
            writer.array(disp_spec, arr[:n3].reshape(self.n_nodes, 3))
            writer.array(stress_spec, arr[n3:].reshape(shape_e))
