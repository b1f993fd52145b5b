"""Newmark (average acceleration) integration of the coupled bridge-traffic system (Eq. 3).

Unknowns: the bridge's modal coordinates ``q`` (m, mass-normalised modes, so
the bridge block is ``q'' + 2 zeta omega q' + omega^2 q = Q``) and every
vehicle's DOFs ``u`` (measured from static equilibrium on a flat rigid road).
The vehicles are coupled to the modes through their contacts
(:mod:`cosim.interaction`).  With beta = 1/4, gamma = 1/2 every step solves, at
t_{n+1},

    [ S_bb  S_bv ] [q]   [R_b]
    [ S_vb  S_vv ] [u] = [R_v],     S = K + (2/h) C + (4/h^2) M,

monolithically: each vehicle block ``S_vv = K_v + (2/h) C_v + (4/h^2) M_v`` is
constant (tyres included), so its inverse is computed once per vehicle type
and dt; the vehicles are condensed onto the modes (Schur complement), the
m x m system is solved for q and the vehicles are recovered.  All vehicles of a
type are handled together as arrays.  With the contact matrices written per
type (``Phi``: modal values at the contacts, ``Lambda = diag(k + 2c/h) Phi +
diag(c) Phi_v``, ``G = D^T S_vv^-1 D``):

    S_q   = diag(omega^2 + 4 zeta omega / h + 4/h^2) + sum Phi^T (I - diag(k + 2c/h) G) Lambda
    R_q   = R_b + sum Phi^T ((k + 2c/h) * z[:, D]),      z = S_vv^-1 R_v
    u_n+1 = z + (Lambda q_n+1) P^T,                       P = S_vv^-1 D

The scheme is unconditionally stable and second-order accurate; it conserves
the energy of an undamped linear system with constant matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cosim.errors import DivergenceError
from cosim.interaction import ContactState, ContactTable, contact_table
from cosim.vehicles.models import VehicleModel


@dataclass(eq=False)
class TypeBlock:
    """All vehicles of one model, with the model's constant Newmark matrices.

    Parameters
    ----------
    key
        Name of the block (vehicle class or listed-vehicle key).
    model
        The vehicle model.
    dt
        Structural step [s].
    """

    key: str
    model: VehicleModel
    dt: float
    table: ContactTable = field(init=False)
    ids: np.ndarray = field(init=False)
    u: np.ndarray = field(init=False)
    v: np.ndarray = field(init=False)
    a: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        vm, h = self.model, self.dt
        self.table = contact_table(vm)
        n, nc = vm.n_dof, self.table.n
        self.n, self.nc = n, nc
        self.ids = np.zeros(0, np.int64)
        self.u = np.zeros((0, n))
        self.v = np.zeros((0, n))
        self.a = np.zeros((0, n))
        t = self.table
        self.a_c = t.k + 2.0 * t.c / h  # (nc,)
        if n == 0:
            return
        M, C, K = (np.asarray(x, float) for x in (vm.M, vm.C, vm.K))
        S = K + (2.0 / h) * C + (4.0 / h**2) * M
        Sinv = np.linalg.inv(S)
        D = np.zeros((n, nc))
        D[t.dof, np.arange(nc)] = 1.0
        self.P = Sinv @ D  # (n, nc)
        self.G = D.T @ self.P  # (nc, nc)
        self.W = np.eye(nc) - self.a_c[:, None] * self.G  # I - diag(a) G
        self.HA1 = Sinv @ ((4.0 / h**2) * M + (2.0 / h) * C)
        self.HA2 = Sinv @ ((4.0 / h) * M + C)
        self.HM = Sinv @ M
        self.C_v = C
        self.K_v = K
        # static response to the roughness under the wheels: K u = D diag(k) r (vertical contacts)
        kv = np.where(t.vertical, t.k, 0.0)
        self.R0 = np.linalg.solve(K, D * kv[None, :])  # (n, nc)

    @property
    def count(self) -> int:
        """Number of vehicles in the block."""
        return len(self.ids)

    def add(self, ids: np.ndarray, r: np.ndarray) -> None:
        """Add vehicles at static equilibrium on the road under them (roughness ``r`` (k, nc) [m])."""
        k = len(ids)
        if k == 0:
            return
        self.ids = np.concatenate([self.ids, ids])
        if self.n:
            u0 = r @ self.R0.T
            self.u = np.concatenate([self.u, u0])
            self.v = np.concatenate([self.v, np.zeros((k, self.n))])
            self.a = np.concatenate([self.a, np.zeros((k, self.n))])

    def remove(self, keep: np.ndarray) -> None:
        """Keep only the vehicles where ``keep`` is True."""
        self.ids = self.ids[keep]
        if self.n:
            self.u, self.v, self.a = self.u[keep], self.v[keep], self.a[keep]

    def energy(self) -> np.ndarray:
        """Kinetic plus strain energy of every vehicle (tyres on rigid ground) [J]."""
        if self.n == 0 or self.count == 0:
            return np.zeros(self.count)
        M = np.asarray(self.model.M)
        return 0.5 * (np.einsum("vi,ij,vj->v", self.v, M, self.v) + np.einsum("vi,ij,vj->v", self.u, self.K_v, self.u))


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one step produced for the recorders (per block, in block order).

    Attributes
    ----------
    contact_force
        Per block (nv, nc) tyre forces on the road [N]: vertical contacts positive
        downward (equivalent wheel loads, Eq. 10-11), lateral contacts positive to the left.
    states
        Per block the :class:`~cosim.interaction.ContactState` used.
    """

    contact_force: list[np.ndarray]
    states: list[ContactState]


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
    """

    def __init__(self, omega: np.ndarray, zeta: np.ndarray, dt: float) -> None:
        self.omega = np.asarray(omega, float)
        self.zeta = np.asarray(zeta, float)
        self.dt = float(dt)
        m = len(self.omega)
        self.m = m
        h = self.dt
        self.c_b = 2.0 * self.zeta * self.omega
        self.S_diag = self.omega**2 + (2.0 / h) * self.c_b + 4.0 / h**2
        self.q = np.zeros(m)
        self.qd = np.zeros(m)
        self.qdd = np.zeros(m)
        self.blocks: dict[str, TypeBlock] = {}

    def block(self, key: str, model: VehicleModel) -> TypeBlock:
        """The block of ``key`` (created for ``model`` the first time)."""
        b = self.blocks.get(key)
        if b is None:
            b = TypeBlock(key, model, self.dt)
            self.blocks[key] = b
        return b

    # ------------------------------------------------------------------
    def static_solve(self, states: dict[str, ContactState]) -> None:
        """Set q and all vehicle DOFs to the static equilibrium of the current configuration.

        Solves the coupled static system (K_b + couplings) with zero velocities and
        accelerations, so a run starts without the transient of suddenly applied loads.
        """
        m = self.m
        A = np.diag(self.omega**2).astype(float)
        rhs = np.zeros(m)
        for key, b in self.blocks.items():
            st = states.get(key)
            if st is None or b.count == 0:
                continue
            t = b.table
            vert = t.vertical[None, :]
            F = np.where(vert, t.static[None, :] + t.k * st.r, 0.0)
            rhs -= np.einsum("vcm,vc->m", st.phi, F)
            if b.n == 0:
                continue
            # vehicle: K_v u - D diag(k) Phi q = D diag(k) r  ->  u = Kinv D k (r + Phi q)
            Kinv_D = np.linalg.solve(b.K_v, np.eye(b.n)[:, t.dof])  # (n, nc)
            Gk = Kinv_D[t.dof, :] * t.k[None, :]  # (nc, nc): (D^T K^-1 D) diag(k)
            # bridge: K_b q + Phi^T k (Phi q + r - u_d) = -Phi^T G_static
            Wk = t.k[:, None] * (np.eye(t.n) - Gk)  # diag(k) (I - G k)
            A += np.einsum("vcm,cd,vdn->mn", st.phi, Wk, st.phi)
            rhs -= np.einsum("vcm,cd,vd->m", st.phi, Wk, st.r)
            rhs += np.einsum("vcm,vc->m", st.phi, np.where(vert, t.k * st.r, 0.0))
        self.q = np.linalg.solve(A, rhs)
        self.qd[:] = 0.0
        self.qdd[:] = 0.0
        for key, b in self.blocks.items():
            st = states.get(key)
            if st is None or b.n == 0 or b.count == 0:
                continue
            t = b.table
            zc = np.einsum("vcm,m->vc", st.phi, self.q) + st.r
            Kinv_D = np.linalg.solve(b.K_v, np.eye(b.n)[:, t.dof])
            b.u = (zc * t.k[None, :]) @ Kinv_D.T
            b.v[:] = 0.0
            b.a[:] = 0.0

    # ------------------------------------------------------------------
    def step(self, states: dict[str, ContactState]) -> StepResult:
        """Advance one step to t_{n+1}, with the contact states evaluated at t_{n+1}.

        Parameters
        ----------
        states
            ``{block key: ContactState}`` for every block with vehicles.
        """
        h = self.dt
        q, qd, qdd = self.q, self.qd, self.qdd
        Rb = (4.0 / h**2) * q + (4.0 / h) * qd + qdd + self.c_b * ((2.0 / h) * q + qd)
        S = np.diag(self.S_diag)
        qpred = (2.0 / h) * q + qd
        keep: list[tuple[TypeBlock, ContactState, np.ndarray | None, np.ndarray | None]] = []
        for key, b in self.blocks.items():
            if b.count == 0:
                continue
            st = states[key]
            t = b.table
            phi = st.phi
            vert = t.vertical[None, :]
            # external load on the modes: static wheel loads and roughness (vertical contacts)
            F = np.where(vert, t.static[None, :] + t.k * st.r + t.c * st.r_rate, 0.0)
            phi_q = phi @ qpred  # (nv, nc) = Phi (2/h q + q')
            if b.n == 0:
                Rb -= np.einsum("vcm,vc->m", phi, F)
                keep.append((b, st, None, None))
                continue
            u_pred = (2.0 / h) * b.u + b.v
            ud = u_pred[:, t.dof]  # (nv, nc)
            # bridge: coupling damping on old states, moved to the right-hand side
            Rb += np.einsum("vcm,vc->m", phi, t.c * phi_q - t.c * ud - F)
            # vehicle right-hand side -> z = S_vv^-1 R_v
            f_c = t.k * st.r + t.c * st.r_rate - t.c * phi_q
            z = b.u @ b.HA1.T + b.v @ b.HA2.T + b.a @ b.HM.T + f_c @ b.P.T
            Lam = b.a_c[None, :, None] * phi + t.c[None, :, None] * st.phi_v  # (nv, nc, m)
            WL = np.einsum("cd,vdm->vcm", b.W, Lam)
            S += np.einsum("vcm,vcn->mn", phi, WL)
            Rb += np.einsum("vcm,vc->m", phi, b.a_c * z[:, t.dof])
            keep.append((b, st, z, Lam))
        q_new = np.linalg.solve(S, Rb)
        # update the bridge
        dq = q_new - q
        qd_new = (2.0 / h) * dq - qd
        qdd_new = (4.0 / h**2) * dq - (4.0 / h) * qd - qdd
        self.q, self.qd, self.qdd = q_new, qd_new, qdd_new
        forces: list[np.ndarray] = []
        states_out: list[ContactState] = []
        for b, st, z, Lam in keep:
            t = b.table
            phi = st.phi
            zc = phi @ q_new + st.r
            zc_rate = phi @ qd_new + st.phi_v @ q_new + st.r_rate
            if b.n == 0:
                P = np.where(t.vertical[None, :], np.broadcast_to(t.static, zc.shape), 0.0)
            else:
                u_new = z + (Lam @ q_new) @ b.P.T
                du = u_new - b.u
                v_new = (2.0 / h) * du - b.v
                a_new = (4.0 / h**2) * du - (4.0 / h) * b.v - b.a
                b.u, b.v, b.a = u_new, v_new, a_new
                rel = u_new[:, t.dof] - zc
                rel_rate = v_new[:, t.dof] - zc_rate
                P = np.where(t.vertical[None, :], t.static - t.k * rel - t.c * rel_rate, t.k * rel + t.c * rel_rate)
            forces.append(P)
            states_out.append(st)
        return StepResult(forces, states_out)

    # ------------------------------------------------------------------
    def bridge_energy(self) -> float:
        """Kinetic plus strain energy of the bridge modes [J] (mass-normalised modes)."""
        return 0.5 * float(self.qd @ self.qd + (self.omega**2) @ (self.q**2))

    def check_finite(self, step: int, time: float) -> None:
        """Raise :class:`~cosim.errors.DivergenceError` naming step, time and vehicle if anything is not finite."""
        if not (np.isfinite(self.q).all() and np.isfinite(self.qd).all()):
            worst = ""
            for key, b in self.blocks.items():
                if b.n and b.count:
                    bad = ~np.isfinite(b.u).all(axis=1) | (np.abs(b.u).max(axis=1) > 1e3)
                    if bad.any():
                        worst = f"; vehicle {int(b.ids[np.flatnonzero(bad)[0]])} ({key}) diverged"
                        break
            raise DivergenceError(f"non-finite bridge response at step {step}, t = {time:.6f} s{worst}")
        for key, b in self.blocks.items():
            if b.n and b.count and not np.isfinite(b.u).all():
                bad = np.flatnonzero(~np.isfinite(b.u).all(axis=1))[0]
                raise DivergenceError(
                    f"non-finite vehicle response at step {step}, t = {time:.6f} s: vehicle {int(b.ids[bad])} ({key})"
                )
