"""Newmark (average acceleration) integration of the coupled bridge-traffic system (Eq. 3).

Unknowns: the bridge's modal coordinates ``q`` (m, mass-normalised modes, so
the bridge block is ``q'' + 2 zeta omega q' + omega^2 q = Q``) and every
vehicle's DOFs ``u`` (measured from static equilibrium on a flat rigid road).
The vehicles are coupled to the modes through their contacts
(:mod:`cosim.coupling.contact`).  With beta = 1/4, gamma = 1/2 every step solves, at
t_{n+1},

    [ S_bb  S_bv ] [q]   [R_b]
    [ S_vb  S_vv ] [u] = [R_v],     S = K + (2/h) C + (4/h^2) M,

monolithically: each vehicle block ``S_vv = K_v + (2/h) C_v + (4/h^2) M_v`` is
constant (tyres included), so its inverse is computed once per vehicle type
and dt; the vehicles are condensed onto the modes (Schur complement), the
m x m system is solved for q and the vehicles are recovered.  With the contact
matrices of a vehicle (``Phi``: modal values at its contacts, ``Phi_v``: the
convective term ``speed * dPhi/dx``, ``a = k + 2c/h``, ``Lambda = diag(a) Phi +
diag(c) Phi_v``, ``D`` the contact-to-DOF incidence, ``G = D^T S_vv^-1 D``,
``P = S_vv^-1 D``):

    S_q   = diag(omega^2 + 4 zeta omega / h + 4/h^2) + sum_v Phi^T (I - diag(a) G) Lambda
    R_q   = R_b + sum_v Phi^T (a * z[D]),      z = S_vv^-1 R_v
    u_n+1 = z + P (Lambda q_n+1)

All vehicles are held in one padded array set (every type padded to the
largest DOF and contact count, padding inert), so a step costs the same few
batched numpy operations whatever the mix of types; only vehicles with a wheel
on the deck enter the condensation.  The scheme is unconditionally stable,
second-order accurate and conserves the energy of an undamped linear system
with constant matrices.

Each step is one compiled call, :func:`cosim.coupling.kernel.coupled_step` (a block of steps with
the same vehicles: :func:`cosim.coupling.kernel.coupled_steps`), which fuses contact geometry,
roughness, shape functions, condensation, solve, recovery and tyre forces.  The state arrays
``q, qd, qdd, u, v, a`` are updated in place and the arrays of the returned :class:`StepResult`
are views of buffers that the next step overwrites: copy what you keep.  The batched numpy form of
the same step (the equations above, one numpy operation each) is the test oracle of
``tests/reference/integrator_numpy.py``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass

import numpy as np

from cosim import numerics
from cosim.core import state as _state
from cosim.core.errors import DivergenceError
from cosim.coupling import kernel as kernels
from cosim.coupling.contact import ContactTable, DeckContact, contact_table
from cosim.vehicles.models import VehicleModel

log = logging.getLogger(__name__)

@dataclass(eq=False)
class VehicleType:
    """Constant Newmark matrices of one vehicle model, padded to ``(n, nc)``.

    Attributes
    ----------
    key, model, table
        Name, vehicle model and its contacts.
    HA
        (n, 3n) ``S_vv^-1 [4/h^2 M + 2/h C, 4/h M + C, M]``: the free solution is
        ``z = HA @ [u, u', u'']`` plus the contact loads through ``P``.
    P
        (n, nc) ``S_vv^-1 D``.
    W
        (nc, nc) ``I - diag(a) D^T S_vv^-1 D``.
    R0
        (n, nc) static response to roughness under the vertical contacts, ``K^-1 D diag(k)``.
    """

    key: str
    model: VehicleModel
    table: ContactTable
    HA: np.ndarray
    P: np.ndarray
    W: np.ndarray
    R0: np.ndarray
    K: np.ndarray
    M: np.ndarray
    bits: np.ndarray = None  # type: ignore[assignment]
    """(nc,) int64: the contacts that lift with each vertical contact (its bit and its wheel's lateral contacts)."""
    C: np.ndarray = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class ContactState:
    """The condensed Newmark matrices of a vehicle type with some of its contacts lifted.

    Attributes
    ----------
    type_index
        The :class:`VehicleType`'s index.
    mask
        Bit ``j`` set: contact ``j`` is lifted (no stiffness, damping or force; its wheel DOF carries
        the static wheel load it no longer transmits).
    HA, P, W
        As :class:`VehicleType`, of the vehicle without the lifted tyres.
    """

    type_index: int
    mask: int
    HA: np.ndarray
    P: np.ndarray
    W: np.ndarray


def condensed(M: np.ndarray, C: np.ndarray, K: np.ndarray, table: ContactTable, h: float,
              lifted: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(HA, P, W)`` of a vehicle for step ``h`` [s], the contacts ``lifted`` (bool (nc,)) removed.

    A lifted contact's spring and damper leave ``K`` and ``C`` (the tyres are the diagonal terms
    ``k, c`` of its wheel DOF) and its ``a = k + 2c/h`` is zero in ``W``.
    """
    n, nc = M.shape[0], table.n
    k_c, c_c = np.asarray(table.k, float), np.asarray(table.c, float)
    if lifted is not None and np.any(lifted):
        K, C = K.copy(), C.copy()
        for j in np.flatnonzero(lifted):
            d = table.dof[j]
            K[d, d] -= k_c[j]
            C[d, d] -= c_c[j]
        k_c = np.where(lifted, 0.0, k_c)
        c_c = np.where(lifted, 0.0, c_c)
    S = K + (2.0 / h) * C + (4.0 / h**2) * M
    Sinv = np.linalg.inv(S)
    D = np.zeros((n, nc))
    D[table.dof, np.arange(nc)] = 1.0
    P = Sinv @ D
    a_c = k_c + 2.0 * c_c / h
    W = np.eye(nc) - a_c[:, None] * (D.T @ P)
    HA = np.hstack([Sinv @ ((4.0 / h**2) * M + (2.0 / h) * C), Sinv @ ((4.0 / h) * M + C), Sinv @ M])
    return HA, P, W


def lift_bits(table: ContactTable) -> np.ndarray:
    """(nc,) int64: for each vertical contact the bit mask of the contacts that lift with it (itself and
    the lateral contacts of the same wheel); 0 for lateral contacts."""
    bits = np.zeros(table.n, np.int64)
    for j in range(table.n):
        if table.vertical[j]:
            b = 1 << j
            for jj in range(table.n):
                if not table.vertical[jj] and table.wheel[jj] == table.wheel[j]:
                    b |= 1 << jj
            bits[j] = b
    return bits


def _new_dyn(nv: int, nc: int) -> np.ndarray:
    """Empty wheel-load accumulators (nv, nc, 6) of the compiled step (largest force -inf)."""
    d = np.zeros((nv, nc, kernels.N_DYN))
    d[:, :, kernels.D_MAX] = -np.inf
    d[:, :, kernels.D_MIN] = np.inf
    return d


def _pad_dyn(d: np.ndarray, nc: int) -> np.ndarray:
    out = _new_dyn(d.shape[0], nc)
    out[:, : d.shape[1]] = d
    return out


def _pad(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    out = np.zeros(shape)
    out[tuple(slice(0, s) for s in a.shape)] = a
    return out


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one step produced for the recorders.

    Attributes
    ----------
    deck_s, deck_y
        (p,) path position [m from the bridge start] and lateral position [m] of every
        vertical contact on the deck.
    deck_force
        (p,) its tyre force on the deck [N], positive downward (equivalent wheel load, Eq. 10-11).
    deck_vehicle
        (p,) slot of the vehicle of each of these contacts.

    The arrays are views of buffers reused by the next step (consume them at once, or copy).
    """

    deck_s: np.ndarray
    deck_y: np.ndarray
    deck_force: np.ndarray
    deck_vehicle: np.ndarray


@dataclass(frozen=True, eq=False)
class BlockResult:
    """What a block of steps (:meth:`CoupledIntegrator.step_block`) produced for the recorders.

    Attributes
    ----------
    q
        (nb, m) modal coordinates after each step.
    forces
        (nb, nv, nc) vertical tyre force of every contact of every vehicle slot after each step
        [N, + down] (NaN for the other contacts), as :meth:`CoupledIntegrator.contact_forces`.
    deck_s, deck_y, deck_force, deck_vehicle
        The :class:`StepResult` arrays of all steps, concatenated; step ``b`` is
        ``offsets[b]:offsets[b + 1]``.
    offsets
        (nb + 1,) int.

    The arrays are views of buffers reused by the next block.
    """

    q: np.ndarray
    forces: np.ndarray
    deck_s: np.ndarray
    deck_y: np.ndarray
    deck_force: np.ndarray
    deck_vehicle: np.ndarray
    offsets: np.ndarray

    def __len__(self) -> int:
        return self.q.shape[0]

    def step(self, b: int) -> StepResult:
        """The :class:`StepResult` of step ``b`` of the block (views)."""
        i0, i1 = int(self.offsets[b]), int(self.offsets[b + 1])
        return StepResult(self.deck_s[i0:i1], self.deck_y[i0:i1], self.deck_force[i0:i1], self.deck_vehicle[i0:i1])


class CoupledIntegrator:
    """Advances bridge modes and vehicles together (Newmark, beta = 1/4, gamma = 1/2).

    Parameters
    ----------
    omega
        (m,) circular frequencies [rad/s].
    zeta
        (m,) modal damping ratios [-].
    dt
        Time step [s].
    contact
        The deck, path and road constants of the compiled step.
    unilateral
        Tyres transmit compression only (default): a wheel whose tyre force would become tensile
        lifts off, flies and lands again (:func:`cosim.coupling.kernel.coupled_step`).  False: every
        tyre is a linear spring-damper that may pull (the model of the report; the numpy oracle).

    Raises
    ------
    ConfigError
        On a bad ``COSIM_BACKEND`` (:func:`cosim.numerics.check_backend`).
    """

    def __init__(self, omega: np.ndarray, zeta: np.ndarray, dt: float, contact: DeckContact,
                 unilateral: bool = True) -> None:
        numerics.check_backend()
        self.unilateral = bool(unilateral)
        self.omega = np.asarray(omega, float)
        self.zeta = np.asarray(zeta, float)
        self.dt = float(dt)
        self.contact = contact
        self.m = len(self.omega)
        h = self.dt
        self.c_b = 2.0 * self.zeta * self.omega
        self.S0 = np.diag(self.omega**2 + (2.0 / h) * self.c_b + 4.0 / h**2)
        self.q = np.zeros(self.m)
        self.qd = np.zeros(self.m)
        self.qdd = np.zeros(self.m)
        self.types: list[VehicleType] = []
        self._type_index: dict[str, int] = {}
        self.tracks: list[np.ndarray] = []  # roughness track of every contact of each type (footprint grids)
        # contact states: every type with all tyres down, and the (type, lifted mask) variants built on demand
        self.states: list[ContactState] = []
        self._state_index: dict[tuple[int, int], int] = {}
        # [extra active-set iterations, steps not settled, requested type, requested mask] (kernel.coupled_step)
        self.contact_stats = np.array([0, 0, -1, -1], np.int64)
        self._finished: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.n = 1  # padded DOF count (at least 1 so indexing works with force-only models)
        self.nc = 1  # padded contact count
        self._force_all: np.ndarray | None = None
        # [sweep limit, sweeps, direct solves, steps] of the compiled modal solve (kernel.coupled_step)
        self.solver_stats = np.array([kernels.MAX_SWEEPS, 0, 0, 0], np.int64)
        self._Xd, self._Xdi = contact.kernel_data()
        self._empty_fleet()
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the compiled kernels now (from numba's cache, or compile them: seconds, once per machine),
        so the first structural step is not the one that pays."""
        e = np.zeros(0)
        kernels.coupled_step(e, e, e, self.vtype, self.vstate.copy(), self.q.copy(), self.qd.copy(), self.qdd.copy(),
                             self.u.copy(), self.v.copy(), self.a.copy(), self._Xd, self._Xdi, self._Xt, self._Xti,
                             self._out_f, self._out_i, self._force_all, self.dyn.copy(), self.solver_stats.copy(),
                             self.contact_stats.copy())
        kernels.coupled_steps(np.zeros((1, 3, 0)), self.vtype, self.vstate.copy(), self.q.copy(), self.qd.copy(),
                              self.qdd.copy(), self.u.copy(), self.v.copy(), self.a.copy(), self._Xd, self._Xdi,
                              self._Xt, self._Xti, np.zeros((1, self.m)), np.zeros((1, 0, self.nc)), np.zeros((3, 1)),
                              np.zeros(1, np.int64), np.zeros(2, np.int64), self.dyn.copy(), self.solver_stats.copy(),
                              self.contact_stats.copy())

    # -- vehicle types and slots ---------------------------------------------
    def _empty_fleet(self) -> None:
        n = self.n
        self.ids = np.zeros(0, np.int64)
        self.vtype = np.zeros(0, np.intp)
        self.vstate = np.zeros(0, np.int64)
        self.dyn = _new_dyn(0, self.nc)
        self.u = np.zeros((0, n))
        self.v = np.zeros((0, n))
        self.a = np.zeros((0, n))
        self._build_type_arrays()

    def register(self, key: str, model: VehicleModel) -> int:
        """Index of the type ``key`` (built from ``model`` the first time)."""
        if key in self._type_index:
            return self._type_index[key]
        h = self.dt
        table = contact_table(model)
        n, nc = model.n_dof, table.n
        if nc > kernels.MAX_CONTACTS:
            raise ValueError(f"vehicle {key!r} has {nc} contacts; at most {kernels.MAX_CONTACTS} are supported")
        if n:
            M, C, K = (np.asarray(x, float) for x in (model.M, model.C, model.K))
            HA, P, W = condensed(M, C, K, table, h)
            D = np.zeros((n, nc))
            D[table.dof, np.arange(nc)] = 1.0
            kv = np.where(table.vertical, table.k, 0.0)
            R0 = np.linalg.solve(K, D * kv[None, :])
        else:
            M = K = C = np.zeros((0, 0))
            P = np.zeros((0, nc))
            W = np.eye(nc)
            HA = np.zeros((0, 0))
            R0 = np.zeros((0, nc))
        self.tracks.append(self.contact.tracks_for(model, table))
        vt = VehicleType(key, model, table, HA, P, W, R0, K, M, lift_bits(table), C)
        self.types.append(vt)
        self._type_index[key] = len(self.types) - 1
        self.states.append(ContactState(len(self.types) - 1, 0, HA, P, W))
        self._state_index[(len(self.types) - 1, 0)] = len(self.states) - 1
        self._Xd, self._Xdi = self.contact.kernel_data()  # a new footprint grid may have been added
        if n > self.n or nc > self.nc:
            self._repad(max(self.n, n), max(self.nc, nc))
        else:
            self._build_type_arrays()
        return self._type_index[key]

    def state(self, t: int, mask: int) -> int:
        """Index of the contact state (type ``t``, lifted contacts ``mask``), built the first time."""
        key = (int(t), int(mask))
        if key not in self._state_index:
            vt = self.types[key[0]]
            lifted = np.array([(key[1] >> j) & 1 for j in range(vt.table.n)], bool)
            HA, P, W = condensed(vt.M, vt.C, vt.K, vt.table, self.dt, lifted)
            self.states.append(ContactState(key[0], key[1], HA, P, W))
            self._state_index[key] = len(self.states) - 1
            log.debug("contact state %s with contacts %s lifted: %d states", vt.key, np.flatnonzero(lifted).tolist(),
                      len(self.states))
            self._build_type_arrays(gather=False)  # the slots and their buffers stay
        return self._state_index[key]

    def _repad(self, n: int, nc: int) -> None:
        self.u, self.v, self.a = (_pad(x, (len(x), n)) for x in (self.u, self.v, self.a))
        self.dyn = _pad_dyn(self.dyn, nc)
        self.n, self.nc = n, nc
        self._build_type_arrays()

    def _build_type_arrays(self, gather: bool = True) -> None:
        n, nc, K, E = self.n, self.nc, len(self.types), len(self.states)
        self.T_HA = np.zeros((E, n, 3 * n))
        self.T_P = np.zeros((E, n, nc))
        self.T_W = np.zeros((E, nc, nc))
        self.T_bits = np.zeros((K, nc), np.int64)
        for e, cs in enumerate(self.states):
            t = self.types[cs.type_index]
            tn, tc = t.model.n_dof, t.table.n
            if tn:
                for blk in range(3):
                    self.T_HA[e, :tn, blk * n: blk * n + tn] = cs.HA[:, blk * tn:(blk + 1) * tn]
                self.T_P[e, :tn, :tc] = cs.P
            self.T_W[e] = np.eye(nc)
            self.T_W[e, :tc, :tc] = cs.W
        self.T_R0 = np.zeros((K, n, nc))
        self.T_k, self.T_c, self.T_static = (np.zeros((K, nc)) for _ in range(3))
        self.T_xoff, self.T_yoff = np.zeros((K, nc)), np.zeros((K, nc))
        self.T_vert = np.zeros((K, nc), bool)
        self.T_active = np.zeros((K, nc), bool)
        self.T_dof = np.zeros((K, nc), np.intp)
        self.T_track = np.zeros((K, nc), np.intp)
        for i, t in enumerate(self.types):
            tn, tc = t.model.n_dof, t.table.n
            if tn:
                self.T_R0[i, :tn, :tc] = t.R0
            self.T_bits[i, :tc] = t.bits
            tb = t.table
            self.T_k[i, :tc], self.T_c[i, :tc], self.T_static[i, :tc] = tb.k, tb.c, tb.static
            self.T_xoff[i, :tc], self.T_yoff[i, :tc] = tb.x_off, tb.y_off
            self.T_vert[i, :tc] = tb.vertical
            self.T_active[i, :tc] = True
            self.T_dof[i, :tc] = np.where(tb.dof >= 0, tb.dof, 0)
            self.T_track[i, :tc] = self.tracks[i]
        self.T_a = self.T_k + 2.0 * self.T_c / self.dt
        # packed tables of the compiled step (kernel.coupled_step)
        self.T_f = np.ascontiguousarray(np.stack([self.T_k, self.T_c, self.T_a, self.T_static, self.T_xoff,
                                                  self.T_yoff], axis=1).reshape(K, 6, nc))
        self.T_i = np.ascontiguousarray(np.stack([self.T_vert & self.T_active, self.T_dof, self.T_track],
                                                 axis=1).reshape(K, 3, nc).astype(np.int64))
        self.T_dims = np.array([[t.model.n_dof, t.table.n] for t in self.types], np.int64).reshape(K, 2)
        E_base = np.array([cs.type_index for cs in self.states], np.int64)
        E_mask = np.array([cs.mask for cs in self.states], np.int64)
        self._Xt, self._Xti = kernels.pack_types(self.dt, np.diag(self.S0), self.c_b, self.T_HA, self.T_P,
                                                 self.T_W, self.T_f, self.T_i, self.T_dims, self.T_bits, E_base, E_mask,
                                                 self.unilateral)
        if gather:
            self._gather()

    def _gather(self) -> None:
        """Output buffers of the compiled step, sized for the fleet (refreshed when vehicles enter or leave)."""
        nv = len(self.vtype)
        self.vtype = np.ascontiguousarray(self.vtype, np.int64)
        self.vstate = np.ascontiguousarray(self.vstate, np.int64)
        self._out_f = np.zeros((3, nv * self.nc))
        self._out_i = np.zeros(nv * self.nc, np.int64)
        self._force_all = np.full((nv, self.nc), np.nan)
        self._stepped = False
        self._blk = None  # buffers of step_block, sized for this fleet

    def add(self, ids: np.ndarray, types: np.ndarray, s_front: np.ndarray, y: np.ndarray) -> None:
        """Add vehicles at static equilibrium on the (rigid, rough) road under them.

        Parameters
        ----------
        ids, types
            (k,) vehicle ids and type indices (from :meth:`register`).
        s_front, y
            (k,) front bumper path position [m] and lateral position [m].
        """
        if len(ids) == 0:
            return
        types = np.asarray(types, np.intp)
        u0 = np.zeros((len(ids), self.n))
        if self.contact.road is not None:
            s = self.contact.path.wrap(s_front[:, None] - self.T_xoff[types]) if self.contact.path.periodic \
                else s_front[:, None] - self.T_xoff[types]
            r, _ = self.contact.road_at(s, self.T_track[types])
            r = np.where(self.T_vert[types] & self.T_active[types], r, 0.0)
            u0 = np.matmul(self.T_R0[types], r[:, :, None])[:, :, 0]
        self.ids = np.concatenate([self.ids, np.asarray(ids, np.int64)])
        self.vtype = np.concatenate([self.vtype, types])
        self.vstate = np.concatenate([self.vstate, np.array([self._state_index[(int(t), 0)] for t in types.tolist()],
                                                            np.int64)])
        self.dyn = np.concatenate([self.dyn, _new_dyn(len(ids), self.nc)])
        self.u = np.concatenate([self.u, u0])
        self.v = np.concatenate([self.v, np.zeros_like(u0)])
        self.a = np.concatenate([self.a, np.zeros_like(u0)])
        self._gather()

    def remove(self, keep: np.ndarray) -> None:
        """Keep only the vehicle slots where ``keep`` is True (the others' wheel-load statistics are kept
        for :meth:`take_finished`)."""
        gone = ~np.asarray(keep, bool)
        if gone.any():
            self._finished.append((self.ids[gone].copy(), self.vtype[gone].copy(), self.dyn[gone].copy()))
        self.ids, self.vtype, self.vstate, self.dyn = self.ids[keep], self.vtype[keep], self.vstate[keep], self.dyn[keep]
        self.u, self.v, self.a = self.u[keep], self.v[keep], self.a[keep]
        self._gather()

    @property
    def count(self) -> int:
        """Number of vehicles on the system."""
        return len(self.ids)

    # -- static start ----------------------------------------------------------
    def _static_contacts(self, s_front: np.ndarray, y: np.ndarray):
        """Contact geometry, roughness and modal values of the vehicles on the deck (static start).

        Roughness by :meth:`cosim.road.roughness.RoadProfile.evaluate` and modal values by
        :meth:`cosim.bridge.modal.ModalModel.shape_at`: the compiled functions of the step.
        """
        c = self.contact
        t = self.vtype
        s = s_front[:, None] - self.T_xoff[t]
        if c.path.periodic:
            s = c.path.wrap(s)
        yc = y[:, None] + self.T_yoff[t]
        if c.road is not None:
            r, _ = c.road_at(s, self.T_track[t])
            r = np.where(self.T_vert[t] & self.T_active[t], r, 0.0)
        else:
            r = np.zeros_like(s)
        on = self.T_active[t] & c.on_deck(s, yc)
        veh_on = np.flatnonzero(on.any(axis=1))
        phi = np.zeros((len(veh_on), self.nc, self.m))
        if len(veh_on):
            pi, pc = np.nonzero(on[veh_on])
            vi = veh_on[pi]
            # deck coordinates, on the deck's edges where the path test and round-off disagree
            x = np.clip(s[vi, pc] + c.x0, c.gx[0], c.gx[-1])
            yy = np.clip(yc[vi, pc] + c.y_mid, c.gy[0], c.gy[-1])
            sh = c.modal.shape_at(x, yy)
            phi[pi, pc] = np.where(self.T_vert[t][vi, pc][:, None], sh.w, sh.v)
        return r, veh_on, phi

    def static_solve(self, s_front: np.ndarray, y: np.ndarray) -> None:
        """Set q and all vehicle DOFs to the static equilibrium of the current configuration.

        Solves the coupled static system (bridge stiffness + tyre springs + vehicle
        stiffness) with zero velocities and accelerations, so a run starts without the
        transient of suddenly applied loads.
        """
        m = self.m
        r, veh_on, phi = self._static_contacts(s_front, y)
        A = np.diag(self.omega**2)
        rhs = np.zeros(m)
        Kinv_D: dict[int, np.ndarray] = {}
        for row, slot in enumerate(veh_on.tolist()):
            t = self.types[self.vtype[slot]]
            tb, tc = t.table, t.table.n
            ph = phi[row, :tc]
            rr = r[slot, :tc]
            F = np.where(tb.vertical, tb.static + tb.k * rr, 0.0)
            rhs -= ph.T @ F
            if t.model.n_dof == 0:
                continue
            if self.vtype[slot] not in Kinv_D:
                Kinv_D[self.vtype[slot]] = np.linalg.solve(t.K, np.eye(t.model.n_dof)[:, tb.dof])
            G = Kinv_D[self.vtype[slot]][tb.dof, :] * tb.k[None, :]
            Wk = tb.k[:, None] * (np.eye(tc) - G)
            A += ph.T @ Wk @ ph
            rhs -= ph.T @ (Wk @ rr) - ph.T @ np.where(tb.vertical, tb.k * rr, 0.0)
        self.q = np.linalg.solve(A, rhs)
        self.qd = np.zeros(m)
        self.qdd = np.zeros(m)
        zc = r.copy()
        if len(veh_on):
            zc[veh_on] += phi @ self.q
        for slot in range(self.count):
            t = self.types[self.vtype[slot]]
            if t.model.n_dof == 0:
                continue
            tb, tn = t.table, t.model.n_dof
            kid = self.vtype[slot]
            if kid not in Kinv_D:
                Kinv_D[kid] = np.linalg.solve(t.K, np.eye(tn)[:, tb.dof])
            self.u[slot, :tn] = Kinv_D[kid] @ (tb.k * zc[slot, : tb.n])
        self.v[:] = 0.0
        self.a[:] = 0.0

    def deck_contacts(self, s_front: np.ndarray, y: np.ndarray) -> StepResult:
        """The vertical contacts on the deck and their tyre forces in the current state, vehicles at rest.

        For the state :meth:`static_solve` leaves (the contacts of the run's first sample; the steps
        report theirs in :class:`StepResult`): ``P = G - k (u_d - w - r) - c (u_d' - w')`` with the
        current ``q, qd, u, v`` (zero speed: no convective terms), the contacts in slot-major order.
        """
        s_front, y = np.asarray(s_front, float), np.asarray(y, float)
        r, veh_on, phi = self._static_contacts(s_front, y)
        e = np.zeros(0)
        if not len(veh_on):
            return StepResult(e, e, e, np.zeros(0, np.intp))
        c = self.contact
        t = self.vtype
        s = s_front[:, None] - self.T_xoff[t]
        if c.path.periodic:
            s = c.path.wrap(s)
        yc = y[:, None] + self.T_yoff[t]
        on = self.T_active[t] & c.on_deck(s, yc)
        pi, pc = np.nonzero(on[veh_on])
        slot = veh_on[pi]
        vert = self.T_vert[t][slot, pc]
        zc = np.einsum("km,m->k", phi[pi, pc], self.q) + r[slot, pc]
        zr = np.einsum("km,m->k", phi[pi, pc], self.qd)
        dofs = self.T_dof[t][slot, pc]
        force = (self.T_static[t][slot, pc] - self.T_k[t][slot, pc] * (self.u[slot, dofs] - zc)
                 - self.T_c[t][slot, pc] * (self.v[slot, dofs] - zr))
        return StepResult(s[slot, pc][vert], yc[slot, pc][vert], force[vert], slot[vert])

    def rest_forces(self, s_front: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Vertical tyre forces [N, + down] of every vehicle slot in the current state, vehicles at rest,
        (nv, nc), NaN where a contact is not vertical or not active.

        The forces of every vertical contact, on the deck and off it, as :meth:`deck_contacts` gives them for
        those on the deck: ``P = G - k (u_d - w - r) - c (u_d' - w')``.  After :meth:`static_solve` they are the
        static wheel loads of the coupled equilibrium (each vehicle's sum is its weight); they are the tyre
        forces of the run's first sample (t = 0), which the steps (:attr:`BlockResult.forces`) do not give.
        """
        s_front, y = np.asarray(s_front, float), np.asarray(y, float)
        nv = len(self.vtype)
        out = np.full((nv, self.nc), np.nan)
        if not nv:
            return out
        r, veh_on, phi = self._static_contacts(s_front, y)
        t = self.vtype
        zc, zr = r.copy(), np.zeros_like(r)
        if len(veh_on):
            zc[veh_on] += phi @ self.q
            zr[veh_on] += phi @ self.qd
        if self.u.shape[1]:  # the tyre's vehicle DOF (moving-force types have none and no tyre spring)
            rows, dofs = np.arange(nv)[:, None], self.T_dof[t]
            u_d, v_d = self.u[rows, dofs], self.v[rows, dofs]
        else:
            u_d = v_d = np.zeros_like(r)
        f = self.T_static[t] - self.T_k[t] * (u_d - zc) - self.T_c[t] * (v_d - zr)
        return np.where(self.T_vert[t] & self.T_active[t], f, np.nan)

    # -- one step -----------------------------------------------------------------
    def step(self, s_front: np.ndarray, y: np.ndarray, speed: np.ndarray) -> StepResult:
        """Advance one step to t_{n+1} with the vehicles at their t_{n+1} positions.

        Parameters
        ----------
        s_front, y, speed
            (nv,) per vehicle slot: front bumper path position [m], lateral position [m],
            speed [m/s] at t_{n+1}.

        Returns
        -------
        The vertical contacts on the deck and their tyre forces (:class:`StepResult`).
        """
        of = self._out_f
        while True:
            p = kernels.coupled_step(s_front, y, speed, self.vtype, self.vstate, self.q, self.qd, self.qdd, self.u,
                                     self.v, self.a, self._Xd, self._Xdi, self._Xt, self._Xti, of, self._out_i,
                                     self._force_all, self.dyn, self.solver_stats, self.contact_stats)
            if p >= 0:
                break
            self._build_requested_state()
        self._stepped = True
        return StepResult(of[0, :p], of[1, :p], of[2, :p], self._out_i[:p])

    def step_block(self, kin: np.ndarray) -> BlockResult:
        """Advance ``nb`` steps with the same vehicles: ``kin[b]`` is their state at the end of step ``b``.

        The same steps as ``nb`` calls of :meth:`step`, in one compiled call (the lockstep loop makes
        one block per traffic step, inside which no vehicle enters or leaves).

        Parameters
        ----------
        kin
            (nb, 3, nv) per step and vehicle slot: front bumper path position [m], lateral
            position [m] and speed [m/s] at the end of the step.

        Returns
        -------
        The modal coordinates, tyre forces and on-deck contacts of every step (:class:`BlockResult`:
        views of buffers that the next block overwrites).
        """
        kin = np.ascontiguousarray(kin, np.float64)
        nb, nv = kin.shape[0], self.count
        if kin.shape[1:] != (3, nv):
            raise ValueError(f"step_block: kin has shape {kin.shape}, expected (nb, 3, {nv})")
        cap = nb * max(nv, 1) * self.nc
        if self._blk is None or self._blk[0].shape[0] < nb or self._blk[2].shape[1] < cap:
            nbc = max(nb, 64 if self._blk is None else self._blk[0].shape[0])
            capc = nbc * max(nv, 1) * self.nc
            self._blk = (np.zeros((nbc, self.m)), np.full((nbc, nv, self.nc), np.nan), np.zeros((3, capc)),
                         np.zeros(capc, np.int64), np.zeros(nbc + 1, np.int64))
        QH, FH, of, oi, offs = self._blk
        QH, FH, offs = QH[:nb], FH[:nb], offs[: nb + 1]
        offs[0] = 0
        done = 0
        while done < nb:  # a block stops at a step that needs a contact state not built yet, and resumes
            done += kernels.coupled_steps(kin[done:], self.vtype, self.vstate, self.q, self.qd, self.qdd, self.u,
                                          self.v, self.a, self._Xd, self._Xdi, self._Xt, self._Xti, QH[done:],
                                          FH[done:], of, oi, offs[done:], self.dyn, self.solver_stats,
                                          self.contact_stats)
            if done < nb:
                self._build_requested_state()
        P = int(offs[nb])
        if nb:
            self._force_all[...] = FH[nb - 1]
            self._stepped = True
        return BlockResult(QH, FH, of[0, :P], of[1, :P], of[2, :P], oi[:P], offs)

    def _build_requested_state(self) -> None:
        """Build the contact state a compiled step asked for (``contact_stats[2:4]``: type, lifted mask)."""
        t, mask = int(self.contact_stats[2]), int(self.contact_stats[3])
        if t < 0:
            raise RuntimeError("coupled step stopped without naming a contact state")
        self.contact_stats[2:] = -1
        self.state(t, mask)

    # -- dynamic wheel loads --------------------------------------------------------------
    def take_finished(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The wheel-load accumulators of the vehicles that left since the last call:
        ``(ids, type indices, dyn (k, nc, 7))`` per removal (:data:`cosim.coupling.kernel.D_SUM` ...)."""
        out, self._finished = self._finished, []
        return out

    def lifted(self) -> np.ndarray:
        """(nv, nc) bool: the contacts lifted off the road now."""
        masks = np.array([self.states[int(e)].mask for e in self.vstate.tolist()], np.int64)
        return ((masks[:, None] >> np.arange(self.nc)[None, :]) & 1).astype(bool)

    def contact_forces(self, slots: np.ndarray) -> np.ndarray:
        """Vertical tyre forces [N, + down] of the vehicles in ``slots`` after the last step, (k, nc) (NaN padding)."""
        if not self._stepped:
            raise RuntimeError("contact_forces() before the first step")
        return self._force_all[np.asarray(slots, np.intp)]

    # -- checkpoint ----------------------------------------------------------------------
    _STATE = ("q", "qd", "qdd", "ids", "vtype", "vstate", "dyn", "u", "v", "a", "contact_stats", "solver_stats",
              "_force_all", "_stepped")

    def get_state(self) -> dict:
        """The dynamic state as plain arrays (:mod:`cosim.core.state`): modal ``q, qd, qdd``; every slot's
        id, type, contact state (lifted mask), DOFs ``u, v, a`` and wheel-load accumulators ``dyn``; the
        contact and solver counters; the type keys and contact states (type, mask) built so far, in
        order; the accumulators of vehicles that left and were not yet taken."""
        out = _state.collect(self, self._STATE)
        out["type_keys"] = json.dumps([t.key for t in self.types])
        out["states"] = np.array([[cs.type_index, cs.mask] for cs in self.states], np.int64).reshape(-1, 2)
        out["n"], out["nc"] = self.n, self.nc
        out["finished"] = len(self._finished)
        for i, (ids, vt, dyn) in enumerate(self._finished):
            out[f"finished{i}_ids"], out[f"finished{i}_vtype"], out[f"finished{i}_dyn"] = ids, vt, dyn
        return out

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`.  The vehicle types must have been registered again first, in the
        same order (:meth:`cosim.coupling.fleet.Fleet.set_state`); the lifted-contact states are rebuilt here.

        Raises
        ------
        ValueError
            The registered types are not those of the state.
        """
        keys = json.loads(state["type_keys"])
        if [t.key for t in self.types] != keys:
            raise ValueError(f"vehicle types {[t.key for t in self.types]} are not those of the checkpoint {keys}")
        for t, mask in np.asarray(state["states"]).tolist()[len(self.states):]:
            self.state(int(t), int(mask))
        if [(cs.type_index, cs.mask) for cs in self.states] != [tuple(r) for r in np.asarray(state["states"]).tolist()]:
            raise ValueError("contact states are not those of the checkpoint")
        if (self.n, self.nc) != (int(state["n"]), int(state["nc"])):
            raise ValueError(f"padded sizes {(self.n, self.nc)} are not those of the checkpoint")
        _state.apply(self, state, self._STATE[:-2])
        self._gather()
        _state.apply(self, state, self._STATE[-2:])
        self._finished = [(state[f"finished{i}_ids"], state[f"finished{i}_vtype"], state[f"finished{i}_dyn"])
                          for i in range(int(state["finished"]))]

    # -- checks ------------------------------------------------------------------------
    def bridge_energy(self) -> float:
        """Kinetic plus strain energy of the bridge modes [J] (mass-normalised modes)."""
        return 0.5 * float(self.qd @ self.qd + (self.omega**2) @ (self.q**2))

    def check_finite(self, step: int, time: float) -> None:
        """Raise :class:`~cosim.errors.DivergenceError` naming step, time and vehicle if anything is not finite."""
        bad_veh = ~np.isfinite(self.u).all(axis=1) if self.count else np.zeros(0, bool)
        if bad_veh.any():
            slot = int(np.flatnonzero(bad_veh)[0])
            raise DivergenceError(
                f"non-finite vehicle response at step {step}, t = {time:.6f} s: vehicle {int(self.ids[slot])} "
                f"({self.types[self.vtype[slot]].key})"
            )
        if not (np.isfinite(self.q).all() and np.isfinite(self.qd).all()):
            raise DivergenceError(f"non-finite bridge response at step {step}, t = {time:.6f} s")
