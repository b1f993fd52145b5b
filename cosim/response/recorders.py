"""Recorders: what the lockstep loop stores, at the output rate or streamed every step.

* :class:`OutputSampler` decides which output samples fall in a structural step
  (linear interpolation between steps when the output interval is not a multiple of dt);
* :class:`ResponseRecorder` stores modal coordinates, the displacement of selected
  nodes and points and the contact forces of selected vehicles.
"""

from __future__ import annotations


import numpy as np

from cosim.core import state as _state
from cosim.coupling.integrator import CoupledIntegrator
from cosim.io import layout as L
from cosim.response.envelope_kernel import column_extremes, interpolate_rows


class ResponseRecorder:
    """Modal coordinates, selected node and point displacements, vehicle contact forces.

    Parameters
    ----------
    writer
        The results writer.
    modal
        The modal model.
    nodes
        Node ids with histories.
    elements
        Element ids with stress histories.
    points
        (p, 2) deck points [m] with histories (deck coordinates).
    vehicles
        Vehicle ids whose contact forces are stored; -1: the first vehicle of the class ``vehicle_classes``
        names that enters later (:meth:`adopt`).
    n_wheels
        Largest number of wheels of a stored vehicle.
    correction
        :class:`~cosim.response.correction.StaticCorrection` whose selected outputs are ``nodes`` then
        ``elements`` (:func:`cosim.pipeline.correction.selected_rows`): their histories get the exact
        residual of the truncated modes under the wheels of each step.  None: modal only.  Point
        histories (``points``) stay modal.
    vehicle_classes
        Class code of each entry of ``vehicles`` (:attr:`~cosim.traffic.base.TrafficFrame.cls`; needed for
        the entries -1).
    """

    def __init__(self, writer, modal, nodes: np.ndarray, points: np.ndarray, vehicles: np.ndarray,
                 n_wheels: int, elements: np.ndarray = np.zeros(0, np.int64), correction=None,
                 vehicle_classes: np.ndarray | None = None) -> None:
        self.modal = modal
        m = modal.n_modes
        self.time = writer.series(L.TIME, ())
        self.q = writer.series(L.MODAL_Q, (m,))
        mesh = modal.mesh
        self.node_idx = mesh.node_index(np.asarray(nodes)) if len(nodes) else np.zeros(0, np.intp)
        writer.array(L.HISTORY_NODE_IDS, np.asarray(nodes, np.int64))
        # vertical (uz), lateral (uy), torsional (rx) per unit modal coordinate: (n, 3, m)
        shapes = np.asarray(modal.shapes)
        self.node_phi = shapes[self.node_idx][:, [2, 1, 3], :] if len(nodes) else np.zeros((0, 3, m))
        self.disp = writer.series(L.NODE_DISPLACEMENT, (len(nodes), 3))
        self.points = np.asarray(points, float).reshape(-1, 2)
        writer.array(L.POINT_XY, self.points)
        if len(self.points):
            sh = modal.shape_at(self.points[:, 0], self.points[:, 1])
            self.point_phi = np.stack([sh.w, sh.v, sh.rx], axis=1)  # (p, 3, m)
        else:
            self.point_phi = np.zeros((0, 3, m))
        self.pdisp = writer.series(L.POINT_DISPLACEMENT, (len(self.points), 3))
        self.elem_idx = mesh.element_index(np.asarray(elements)) if len(elements) else np.zeros(0, np.intp)
        writer.array(L.HISTORY_ELEMENT_IDS, np.asarray(elements, np.int64))
        self.elem_S = np.asarray(modal.stress)[self.elem_idx]  # (e, 2, 3, m)
        self.stress = writer.series(L.ELEMENT_STRESS, (len(elements), 2, 3))
        self.veh_ids = np.array(vehicles, np.int64).reshape(-1)
        self.veh_cls = (np.full(len(self.veh_ids), -1, np.int64) if vehicle_classes is None
                        else np.array(vehicle_classes, np.int64).reshape(-1))
        self._writer = writer
        writer.declare(L.VEHICLE_IDS, (len(self.veh_ids),))  # rewritten when a vehicle is adopted (streaming)
        writer.array(L.VEHICLE_IDS, self.veh_ids)
        self.n_wheels = n_wheels
        self.force = writer.series(L.CONTACT_FORCE, (len(self.veh_ids), n_wheels))
        self._q_prev: np.ndarray | None = None
        self._f_prev: np.ndarray | None = None
        self._block = 256
        self._nbuf = 0
        self._buf_q: np.ndarray | None = None
        self.correction = correction if correction is not None and correction.selected is not None else None
        self._c_prev: np.ndarray | None = None
        self._buf_c: np.ndarray | None = None
        # exact extremes over every structural step (:meth:`step_extremes`): (min, max) and their times
        ne = len(elements)
        self.node_lo, self.node_hi = np.full((len(nodes), 3), np.inf), np.full((len(nodes), 3), -np.inf)
        self.node_lo_t, self.node_hi_t = np.zeros((len(nodes), 3)), np.zeros((len(nodes), 3))
        self.elem_lo, self.elem_hi = np.full((ne, 2, 3), np.inf), np.full((ne, 2, 3), -np.inf)
        self.elem_lo_t, self.elem_hi_t = np.zeros((ne, 2, 3)), np.zeros((ne, 2, 3))
        for spec in L.HISTORY_EXTREMES:  # filled at the end (:meth:`write_extremes`)
            writer.declare(spec, (len(nodes), 3) if spec.shape == ("n", "3") else (ne, 2, 3))

    _STATE = ("veh_ids", "_q_prev", "_f_prev", "_c_prev", "_nbuf", "_buf_q", "_buf_t", "_buf_f", "_buf_c", "node_lo", "node_hi",
              "node_lo_t", "node_hi_t", "elem_lo", "elem_hi", "elem_lo_t", "elem_hi_t")

    def get_state(self) -> dict:
        """Plain-data state (:mod:`cosim.core.state`): the previous step (for interpolating samples), the
        buffered samples not yet written, the exact per-step extremes of the selected nodes and elements and
        their times."""
        return _state.collect(self, self._STATE)

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state` (the slots of the stored vehicles are looked up again)."""
        _state.apply(self, state, self._STATE)
        self._slots_of = None
        self._writer.array(L.VEHICLE_IDS, self.veh_ids)  # the vehicles adopted before the checkpoint

    def adopt(self, frame) -> None:
        """Take, for each stored-vehicle entry still -1, the first vehicle of its class in ``frame`` (the
        traffic frame the fleet was just synced to): its tyre forces are stored from now on, and
        ``/vehicles/ids`` names it."""
        pending = np.flatnonzero(self.veh_ids < 0)
        if not len(pending) or not len(frame):
            return
        changed = False
        for i in pending.tolist():
            c = self.veh_cls[i]
            of_c = frame.ids[frame.cls == c] if c >= 0 else frame.ids[:0]
            if len(of_c):
                self.veh_ids[i] = int(of_c.min())
                changed = True
        if changed:
            self._slots_of = None
            self._writer.array(L.VEHICLE_IDS, self.veh_ids)

    def _map_slots(self, integ: CoupledIntegrator) -> None:
        """Rows of the stored vehicles among the integrator's slots (refreshed when the fleet changes)."""
        if getattr(self, "_slots_of", None) is not integ.ids:  # the fleet changed (integ.ids is replaced then)
            slot_of = {int(v): i for i, v in enumerate(integ.ids.tolist())}
            pairs = [(i, slot_of[int(v)]) for i, v in enumerate(self.veh_ids.tolist()) if int(v) in slot_of]
            self._rows_out = np.array([p[0] for p in pairs], np.intp)
            self._rows_slot = np.array([p[1] for p in pairs], np.intp)
            self._all_present = len(pairs) == len(self.veh_ids)  # then rows_out is 0, 1, 2, ...
            self._slots_of = integ.ids

    def _place(self, f: np.ndarray) -> np.ndarray:
        """(r, k, nc) forces of the slots ``_rows_slot`` -> (r, vehicles, n_wheels), NaN for absent vehicles."""
        if self._all_present and f.shape[2] >= self.n_wheels:
            return f[:, :, : self.n_wheels]
        out = np.full((f.shape[0], len(self.veh_ids), self.n_wheels), np.nan)
        n = min(self.n_wheels, f.shape[2])
        out[:, self._rows_out, :n] = f[:, :, :n]
        return out

    def block_forces(self, integ: CoupledIntegrator, forces: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(len(rows), vehicles, n_wheels) wheel forces of the stored vehicles at some steps of a block.

        Parameters
        ----------
        integ
            The integrator (for the slots of the stored vehicles).
        forces
            (nb, nv, nc) tyre forces of every slot of the block (:attr:`BlockResult.forces`).
        rows
            Steps of the block wanted.
        """
        rows = np.asarray(rows, np.intp)
        if not len(self.veh_ids) or not integ.count:
            return np.full((len(rows), len(self.veh_ids), self.n_wheels), np.nan)
        self._map_slots(integ)
        if not len(self._rows_slot):
            return np.full((len(rows), len(self.veh_ids), self.n_wheels), np.nan)
        return self._place(forces[rows[:, None], self._rows_slot[None, :]])

    def step_extremes(self, t: np.ndarray, q: np.ndarray, corr: np.ndarray | None) -> None:
        """Take the values of the selected nodes and elements at the structural steps at times ``t`` (k,) [s]
        into their running extremes: modal coordinates ``q`` (k, m) and, with the static correction, the exact
        residual ``corr`` (k, ns) of those steps (the full residual, no cut-off).  The first step that
        attains an extreme gives its time (as ``argmin`` / ``argmax``), compared strictly with the running
        values, as the deck envelopes are."""
        k = len(t)
        if k == 0:
            return
        nn = self.node_phi.shape[0]
        d = np.einsum("ncm,km->knc", self.node_phi, q)
        st = np.einsum("escm,km->kesc", self.elem_S, q)
        if corr is not None:
            d = d + corr[:, :3 * nn].reshape(k, nn, 3)
            st = st + corr[:, 3 * nn:].reshape(st.shape)
        t = np.ascontiguousarray(t, np.float64)
        for a, names in ((d, ("node_lo", "node_hi", "node_lo_t", "node_hi_t")),
                         (st, ("elem_lo", "elem_hi", "elem_lo_t", "elem_hi_t"))):
            if a.shape[1] == 0:
                continue
            out = []
            for name in names:  # flat views of the running arrays (made contiguous once if a restore was not)
                arr = getattr(self, name)
                if not arr.flags.c_contiguous or arr.dtype != np.float64:
                    arr = np.ascontiguousarray(arr, np.float64)
                    setattr(self, name, arr)
                out.append(arr.reshape(-1))
            column_extremes(np.ascontiguousarray(a, np.float64).reshape(k, -1), t, *out)

    @property
    def extreme(self) -> np.ndarray:
        """(n, 3) the signed value of largest magnitude of every selected node's displacement components over
        every step so far (vertical [m], lateral [m], torsional [rad])."""
        return np.where(np.abs(self.node_lo) > np.abs(self.node_hi), self.node_lo, self.node_hi)

    def write_extremes(self, writer) -> None:
        """Write the exact per-step extremes (:data:`cosim.io.layout.HISTORY_EXTREMES`)."""
        for spec, arr in zip(L.HISTORY_EXTREMES, (self.node_lo, self.node_hi, self.node_lo_t, self.node_hi_t,
                                                  self.elem_lo, self.elem_hi, self.elem_lo_t, self.elem_hi_t)):
            writer.array(spec, arr)

    def record_block(self, integ: CoupledIntegrator, k0: int, res, due: tuple[np.ndarray, np.ndarray, np.ndarray],
                     rate: float, times: np.ndarray | None = None) -> None:
        """Record the output samples that fall in a block of steps ``k0 .. k0 + nb - 1``.

        Equal to :meth:`sample` at every due step (and :meth:`remember` at the steps before), for
        the samples of :meth:`OutputSampler.due_block`; ends by remembering the block's last step.

        Parameters
        ----------
        integ
            The integrator.
        k0
            Number of the block's first step.
        res
            The :class:`~cosim.integrator.BlockResult` of the block.
        due
            ``(j, k, alpha)`` of :meth:`OutputSampler.due_block` for the block.
        rate
            Output rate [Hz] (sample ``j`` is at ``j / rate`` s).
        times
            Times of the block's steps [s]: their values go into the exact per-step extremes
            (:meth:`step_extremes`; the residual of every step is then computed, which gives the samples' rows
            the same bits).  None: samples only.
        """
        js, ks, al = due
        nb = len(res)
        cres = None
        if times is not None:
            if self.correction is not None and nb:
                cres = self.correction.selected_of_block(res)
            self.step_extremes(np.asarray(times)[:nb], res.q[:nb], cres)
        elif self.correction is not None:  # (nb, ns): the rows of the steps used below (samples, the steps before, the last)
            r_ = ks - k0
            need = np.concatenate([r_, r_[al < 1.0] - 1, [nb - 1]]) if nb else np.zeros(0, np.int64)
            need = np.unique(need[need >= 0]).astype(np.int64)
            cres = self.correction.selected_of_block(res, need)
        if not nb:
            return
        F = self.block_forces(integ, res.forces, np.arange(nb))  # (nb, vehicles, wheels), every step at once
        if len(js):
            r = np.ascontiguousarray(ks - k0, np.int64)  # row of each sample's step in the block
            al = np.ascontiguousarray(al, np.float64)
            prev = self._q_prev is not None  # interpolate against the step before (None: the first step)
            q_now = self._rows(res.q[:nb], r, al, self._q_prev, prev)
            f_now = self._rows(F.reshape(nb, -1), r, al, self._f_prev, prev).reshape(len(r), *F.shape[1:])
            c_now = self._rows(cres, r, al, self._c_prev, prev) if cres is not None else None
            self._push(js / rate, q_now, f_now, c_now)
        self.remember(res.q[nb - 1], F[nb - 1], None if cres is None else cres[nb - 1])

    @staticmethod
    def _rows(A: np.ndarray, r: np.ndarray, al: np.ndarray, prev: np.ndarray | None, has_prev: bool) -> np.ndarray:
        """(n, w) samples of the rows ``r`` of ``A`` (nb, w), interpolated with weights ``al`` against the step
        before (:func:`~cosim.response.envelope_kernel.interpolate_rows`)."""
        A = np.ascontiguousarray(A, np.float64)
        out = np.empty((len(r), A.shape[1]))
        p = np.ascontiguousarray(prev, np.float64).reshape(-1) if has_prev else np.zeros(A.shape[1])
        interpolate_rows(A, r, al, p, has_prev, out)
        return out

    def _push(self, t: np.ndarray, q: np.ndarray, forces: np.ndarray, corr: np.ndarray | None = None) -> None:
        """Buffer several samples (already interpolated) at times ``t`` [s] (``corr``: their residuals)."""
        if self._buf_q is None:
            self._buf_q = np.zeros((self._block, q.shape[1]))
            self._buf_t = np.zeros(self._block)
            self._buf_f = np.zeros((self._block, *forces.shape[1:]))
        if corr is not None and self._buf_c is None:
            self._buf_c = np.zeros((self._block, corr.shape[1]))
        i = 0
        while i < len(t):
            n = min(len(t) - i, self._block - self._nbuf)
            k = self._nbuf
            self._buf_q[k:k + n] = q[i:i + n]
            self._buf_t[k:k + n] = t[i:i + n]
            self._buf_f[k:k + n] = forces[i:i + n]
            if corr is not None:
                self._buf_c[k:k + n] = corr[i:i + n]
            self._nbuf = k + n
            i += n
            if self._nbuf == self._block:
                self.flush()

    def sample(self, t: float, q: np.ndarray, forces: np.ndarray, alpha: float, corr: np.ndarray | None = None) -> None:
        """Record one output sample: ``alpha`` weights the current step against the previous one.

        Samples are buffered; the node, point and element histories of a block of samples are
        evaluated together (one matrix product each) by :meth:`flush`.  ``corr``: the residual of
        the selected outputs at the step (with a correction).
        """
        if self.correction is not None and corr is None:
            corr = np.zeros(self.correction.n_sel)
        if self._q_prev is not None and alpha < 1.0:
            q = (1.0 - alpha) * self._q_prev + alpha * q
            forces = (1.0 - alpha) * self._f_prev + alpha * forces
            if corr is not None:
                corr = (1.0 - alpha) * self._c_prev + alpha * corr
        if self._buf_q is None:
            self._buf_q = np.zeros((self._block, len(q)))
            self._buf_t = np.zeros(self._block)
            self._buf_f = np.zeros((self._block, *forces.shape))
        if corr is not None and self._buf_c is None:
            self._buf_c = np.zeros((self._block, len(corr)))
        k = self._nbuf
        if corr is not None:
            self._buf_c[k] = corr
        self._buf_q[k] = q
        self._buf_t[k] = t
        self._buf_f[k] = forces
        self._nbuf = k + 1
        if self._nbuf == self._block:
            self.flush()

    def flush(self) -> None:
        """Write the buffered samples (called automatically; call it before closing the file)."""
        k = self._nbuf
        if k == 0:
            return
        Q, T = self._buf_q[:k], self._buf_t[:k]
        self.time.append(T)
        self.q.append(Q)
        d = np.einsum("ncm,km->knc", self.node_phi, Q)
        C = self._buf_c[:k] if self.correction is not None else None
        if C is not None:
            nn = self.node_phi.shape[0]
            d = d + C[:, :3 * nn].reshape(k, nn, 3)
        self.disp.append(d)
        self.pdisp.append(np.einsum("pcm,km->kpc", self.point_phi, Q))
        stress = np.einsum("escm,km->kesc", self.elem_S, Q)
        if C is not None:
            stress = stress + C[:, 3 * self.node_phi.shape[0]:].reshape(stress.shape)
        self.stress.append(stress)
        self.force.append(self._buf_f[:k].copy())
        self._nbuf = 0

    def remember(self, q: np.ndarray, forces: np.ndarray, corr: np.ndarray | None = None) -> None:
        """Keep the state of the step just finished (for interpolating the next samples)."""
        if self.correction is not None and corr is None:
            corr = np.zeros(self.correction.n_sel)
        self._q_prev = q.copy()
        self._f_prev = forces.copy()
        if corr is not None:
            self._c_prev = np.array(corr, float)


