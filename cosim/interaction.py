"""Bridge-vehicle interaction: contact points, modal values under the wheels, roughness.

Every tyre is a *contact*: a spring ``k`` and damper ``c`` between one vehicle
DOF (a wheel mass, vertical or lateral) and the surface under the wheel.

* A **vertical** contact acts on ``u_d - (w + r)``, where ``w`` is the deck's
  vertical displacement at the contact point (zero on the approach and exit
  roads, which are rigid ground) and ``r`` the road roughness.  Its rate uses the
  total derivative along the moving contact point,
  ``d/dt (w + r) = phi q' + v (dphi/dx) q + v dr/dx`` (the convective terms).
* A **lateral** contact acts on ``u_d - v_deck`` (no roughness).

The tyre force on the road (the equivalent wheel load of Eq. 10-11, positive
downward) is ``P = G_j - k (u_d - w - r) - c (u_d' - d/dt(w + r))`` where
``G_j`` is the static wheel load and ``u`` is measured from static equilibrium
on a flat rigid road.  Its generalised force on mode p is ``-phi_p(x_j, y_j) P``
(Eq. 12: the plate shape functions at the wheel give the vertical and the
torsional part ``h + d alpha`` at once).

Deck coordinates: a wheel at path position ``s`` [m from the bridge start] and
lateral position ``y`` [m from the road centreline, + left] is at deck
``x = grid_x[0] + s`` and ``y = mid(grid_y) + y`` (lanes centred on the deck).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.vehicles.models import VehicleModel


@dataclass(frozen=True, eq=False)
class ContactTable:
    """The contacts of one vehicle model (constant over a run).

    Attributes
    ----------
    dof
        (nc,) vehicle DOF of each contact (-1: no DOF, moving force).
    k, c
        (nc,) contact stiffness [N/m] and damping [N s/m].
    vertical
        (nc,) True for vertical contacts, False for lateral ones.
    wheel
        (nc,) wheel index of each contact.
    static
        (nc,) static wheel load [N] (vertical contacts; 0 for lateral).
    x_off, y_off
        (nc,) wheel position behind the front bumper [m] and from the centreline [m, + left].
    track
        (nc,) roughness track: 0 (left, y_off >= 0) or 1 (right).
    n_wheels
        Number of wheels (vertical contacts).
    """

    dof: np.ndarray
    k: np.ndarray
    c: np.ndarray
    vertical: np.ndarray
    wheel: np.ndarray
    static: np.ndarray
    x_off: np.ndarray
    y_off: np.ndarray
    track: np.ndarray
    n_wheels: int

    @property
    def n(self) -> int:
        """Number of contacts."""
        return len(self.dof)


def contact_table(vm: VehicleModel) -> ContactTable:
    """The contacts of vehicle model ``vm``: its vertical tyres, then its lateral tyres."""
    nw = vm.n_wheels
    lat = np.flatnonzero(np.asarray(vm.wheel_dof_y) >= 0)
    wheel = np.concatenate([np.arange(nw), lat]).astype(np.intp)
    vertical = np.concatenate([np.ones(nw, bool), np.zeros(len(lat), bool)])
    dof = np.concatenate([np.asarray(vm.wheel_dof_z), np.asarray(vm.wheel_dof_y)[lat]]).astype(np.intp)
    k = np.concatenate([vm.k_tyre_z, np.asarray(vm.k_tyre_y)[lat]]).astype(float)
    c = np.concatenate([vm.c_tyre_z, np.asarray(vm.c_tyre_y)[lat]]).astype(float)
    static = np.concatenate([vm.static_wheel_load, np.zeros(len(lat))]).astype(float)
    x_off = np.asarray(vm.wheel_x, float)[wheel]
    y_off = np.asarray(vm.wheel_y, float)[wheel]
    track = np.where(y_off >= 0.0, 0, 1).astype(np.intp)
    no_dof = dof < 0
    k = np.where(no_dof, 0.0, k)
    c = np.where(no_dof, 0.0, c)
    return ContactTable(dof, k, c, vertical, wheel, static, x_off, y_off, track, nw)


@dataclass(frozen=True, eq=False)
class ContactState:
    """Modal values and roughness at the contacts of the vehicles of one type, at one instant.

    Attributes
    ----------
    phi
        (nv, nc, m) modal displacement at each contact: vertical w for vertical
        contacts, lateral v for lateral ones [m per unit modal coordinate].
    phi_v
        (nv, nc, m) convective term ``speed * dw/dx`` (vertical contacts; 0 lateral) [1/s].
    r
        (nv, nc) roughness elevation under vertical contacts [m] (0 lateral).
    r_rate
        (nv, nc) ``speed * dr/dx`` [m/s] (0 lateral).
    x, y
        (nv, nc) deck-plan coordinates of the contacts [m] (path s and lateral y).
    on_deck
        (nv, nc) bool.
    """

    phi: np.ndarray
    phi_v: np.ndarray
    r: np.ndarray
    r_rate: np.ndarray
    x: np.ndarray
    y: np.ndarray
    on_deck: np.ndarray


class DeckContact:
    """Evaluates modal shapes and roughness at wheel contact points.

    Parameters
    ----------
    modal
        The bridge's :class:`~cosim.bridge.modal.ModalModel`.
    path
        The road path (for the ring seam).
    road
        Roughness profile with ``evaluate(s, track) -> (r, dr/ds)``, or ``None`` for a smooth road.
    """

    def __init__(self, modal, path, road=None) -> None:
        self.modal = modal
        self.path = path
        self.road = road
        gx, gy = modal.mesh.grid_x, modal.mesh.grid_y
        self.x0 = float(gx[0])
        self.y_mid = 0.5 * float(gy[0] + gy[-1])
        self.length = float(gx[-1] - gx[0])
        self.y_lo, self.y_hi = float(gy[0]) - self.y_mid, float(gy[-1]) - self.y_mid
        self.m = modal.n_modes

    def evaluate(self, table: ContactTable, s_front: np.ndarray, y_veh: np.ndarray, speed: np.ndarray) -> ContactState:
        """Contact state of ``nv`` vehicles of one type.

        Parameters
        ----------
        table
            The type's contacts.
        s_front, y_veh, speed
            (nv,) front bumper path position [m], lateral position [m], speed [m/s].
        """
        nv, nc, m = len(s_front), table.n, self.m
        s = s_front[:, None] - table.x_off[None, :]
        if self.path.periodic:
            s = self.path.wrap(s)
        y = y_veh[:, None] + table.y_off[None, :]
        phi = np.zeros((nv, nc, m))
        phi_v = np.zeros((nv, nc, m))
        on = (s >= 0.0) & (s <= self.length) & (y >= self.y_lo) & (y <= self.y_hi)
        if on.any():
            iv, ic = np.nonzero(on)
            shapes = self.modal.shape_at(s[iv, ic] + self.x0, y[iv, ic] + self.y_mid)
            vert = table.vertical[ic]
            phi[iv, ic] = np.where(vert[:, None], shapes.w, shapes.v)
            phi_v[iv, ic] = np.where(vert[:, None], shapes.dwdx * speed[iv][:, None], 0.0)
        if self.road is not None:
            r, dr = self.road.evaluate(s, table.track[None, :])
            vmask = table.vertical[None, :]
            r = np.where(vmask, r, 0.0)
            r_rate = np.where(vmask, dr * speed[:, None], 0.0)
        else:
            r = np.zeros((nv, nc))
            r_rate = np.zeros((nv, nc))
        return ContactState(phi, phi_v, r, r_rate, s, y, on)
