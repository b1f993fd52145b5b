"""Modal analysis: eigen solve, participation, the ModalModel and the mode cache version.

The modal file (``cosim modes --export``, the mode cache) is read and written by
:mod:`cosim.bridge.modal_io`, so this module does not need h5py.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from cosim.bridge import deck as deckmod
from cosim.bridge import fe
from cosim.bridge.deck import DeckMesh, DeckShapes

log = logging.getLogger(__name__)

CACHE_VERSION = "modes-1"
DOF_NAMES = ("Ux", "Uy", "Uz", "Rx", "Ry", "Rz")
KINDS = ("longitudinal", "lateral", "vertical", "torsional", "transverse")


# ----------------------------------------------------------------------------------------------
# eigen solve and modal quantities
# ----------------------------------------------------------------------------------------------

def solve_modes(K, M, n_modes: int | None = None, max_frequency: float | None = None,
                sigma: float = -1.0) -> tuple[np.ndarray, np.ndarray]:
    """Lowest modes of K phi = omega^2 M phi (shift-invert Lanczos; dense for small systems).

    Parameters
    ----------
    K, M
        Sparse stiffness and mass on the free DOFs.
    n_modes
        Number of modes (used when ``max_frequency`` is None).
    max_frequency
        Return all modes below this frequency [Hz] instead.
    sigma
        Shift [rad^2/s^2] (below the lowest eigenvalue).

    Returns
    -------
    omega2 (m,) [rad^2/s^2] ascending, phi (n, m) mass-normalised (phi^T M phi = I).
    """
    n = K.shape[0]

    def _solve(k: int) -> tuple[np.ndarray, np.ndarray]:
        k = min(k, n)
        if n <= 600 or k >= n - 1:
            w, v = sla.eigh(K.toarray(), M.toarray(), subset_by_index=(0, k - 1))
        else:
            # a fixed start vector: ARPACK's own random start differs between processes, which made
            # fresh solves differ at 1e-13 from run to run (the same inputs must give the same modes)
            v0 = np.random.default_rng(20260101).standard_normal(n)
            w, v = spla.eigsh(K, k=k, M=M, sigma=sigma, which="LM", v0=v0)
        order = np.argsort(w)
        return w[order], v[:, order]

    if max_frequency is None:
        w, v = _solve(int(n_modes or 10))
    else:
        lim = (2 * np.pi * max_frequency) ** 2
        k = max(int(n_modes or 10), 10)
        while True:
            w, v = _solve(k)
            if w[-1] > lim or k >= n:
                break
            k *= 2
        keep = w <= lim
        w, v = w[keep], v[:, keep]
    norm = np.sqrt(np.einsum("im,im->m", v, M @ v))
    v = v / norm
    # deterministic sign: largest-magnitude component positive
    big = np.argmax(np.abs(v), axis=0)
    v = v * np.sign(v[big, np.arange(v.shape[1])])
    return np.clip(w, 0.0, None), v


def participation(phi_full: np.ndarray, M, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Participation factors, effective modal masses and total masses.

    Parameters
    ----------
    phi_full
        Mass-normalised shapes on all DOFs (6 N, m).
    M
        Full mass matrix.
    R
        Rigid-body influence vectors (6 N, 6) (Ux, Uy, Uz, Rx, Ry, Rz).

    Returns
    -------
    gamma (m, 6) [kg^0.5, kg^0.5 m], effective mass gamma^2 (m, 6) [kg, kg m^2], total r^T M r (6,).
    """
    MR = M @ R
    gamma = phi_full.T @ MR
    total = np.einsum("ij,ij->j", R, MR)
    return gamma, gamma**2, total


def damping_ratios(omega: np.ndarray, kind: str = "constant", ratio: float = 0.02,
                   frequencies: tuple[float, float] = (1.7, 10.0)) -> np.ndarray:
    """Modal damping ratios: constant, or Rayleigh (a0 M + a1 K) with ``ratio`` at two frequencies [Hz]."""
    omega = np.asarray(omega, dtype=float)
    if kind == "constant":
        return np.full(omega.shape, float(ratio))
    w1, w2 = 2 * np.pi * np.asarray(frequencies, dtype=float)
    a0 = 2 * ratio * w1 * w2 / (w1 + w2)
    a1 = 2 * ratio / (w1 + w2)
    with np.errstate(divide="ignore"):
        return np.where(omega > 0, a0 / (2 * np.maximum(omega, 1e-300)) + a1 * omega / 2, ratio)


def classify_modes(mesh: DeckMesh, shapes: np.ndarray) -> tuple[str, ...]:
    """Mode kind from the deck motion: longitudinal, lateral, vertical, torsional or transverse.

    The area-weighted squared deck translations are split into ux, uy and uz; the uz part is split
    further, column by column, into the rigid cross-section parts w = a + b y (vertical: a, torsional:
    b y) and the residual (transverse deck bending).  The largest share names the mode.
    """
    gx, gy = mesh.grid_x, mesh.grid_y
    tx = np.zeros(gx.size)
    tx[:-1] += np.diff(gx) / 2
    tx[1:] += np.diff(gx) / 2
    ty = np.zeros(gy.size)
    ty[:-1] += np.diff(gy) / 2
    ty[1:] += np.diff(gy) / 2
    area = np.outer(ty, tx).ravel()  # node order row-major
    m = shapes.shape[2]
    share = np.zeros((m, 5))
    share[:, 0] = np.einsum("n,nm->m", area, shapes[:, 0, :] ** 2)
    share[:, 1] = np.einsum("n,nm->m", area, shapes[:, 1, :] ** 2)
    w = shapes[:, 2, :].reshape(gy.size, gx.size, m)  # (row, col, m)
    yc = gy - np.sum(ty * gy) / np.sum(ty)
    mean = np.einsum("r,rcm->cm", ty, w) / ty.sum()
    slope = np.einsum("r,rcm->cm", ty * yc, w) / np.sum(ty * yc**2)
    bend = mean[None] * np.ones((gy.size, 1, 1))
    tors = slope[None] * yc[:, None, None]
    resid = w - bend - tors
    A = np.outer(ty, tx)[:, :, None]
    share[:, 2] = np.sum(A * bend**2, axis=(0, 1))
    share[:, 3] = np.sum(A * tors**2, axis=(0, 1))
    share[:, 4] = np.sum(A * resid**2, axis=(0, 1))
    return tuple(KINDS[i] for i in np.argmax(share, axis=1))


# ----------------------------------------------------------------------------------------------
# the modal model
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ModalModel:
    """Modes of a bridge with its deck mesh and precomputed deck fields.

    Attributes
    ----------
    frequencies
        (m,) [Hz], ascending.
    omega
        (m,) circular frequencies [rad/s].
    damping
        (m,) modal damping ratios [-].
    mesh
        Deck mesh (report numbering).
    shapes
        (N, 6, m) mass-normalised shapes at the deck nodes (ux, uy, uz [m]; rx, ry, rz [rad]).
    kind
        ``"plate"`` or ``"beam"``.
    participation, effective_mass
        (m, 6) Ux Uy Uz Rx Ry Rz (NaN when unknown, e.g. imported without masses).
    total_mass
        (6,) [kg, kg m^2] (NaN when unknown).
    mode_kind
        Kind of every mode (see :func:`classify_modes`).
    coef
        (E, 12, m) ACM polynomial coefficients of w per element (for :meth:`shape_at`).
    stress
        (E, 2, 3, m) [Pa] per-mode stress at the element centres, top and bottom; stress(t) = stress @ q(t).
    deck_E, deck_nu, deck_h
        Deck material [Pa, -] and thickness [m].
    source
        Where the modes came from.
    support_x, girder_y
        x of the support lines and y of the girder lines [m, deck coordinates], when known (the models
        cosim builds; a modal file written by ``cosim modes --export`` keeps them); None otherwise.
    """

    frequencies: np.ndarray
    omega: np.ndarray
    damping: np.ndarray
    mesh: DeckMesh
    shapes: np.ndarray
    kind: str
    participation: np.ndarray
    effective_mass: np.ndarray
    total_mass: np.ndarray
    mode_kind: tuple[str, ...]
    coef: np.ndarray
    stress: np.ndarray
    deck_E: float = 0.0
    deck_nu: float = 0.0
    deck_h: float = 0.0
    source: str = ""
    support_x: np.ndarray | None = None
    girder_y: np.ndarray | None = None

    # -- mesh pass-throughs ---------------------------------------------------------------------
    @property
    def n_modes(self) -> int:
        """Number of modes."""
        return int(self.frequencies.size)

    @property
    def periods(self) -> np.ndarray:
        """Periods (m,) [s]."""
        return 1.0 / self.frequencies

    @property
    def node_ids(self) -> np.ndarray:
        """Deck node ids (N,)."""
        return self.mesh.node_ids

    @property
    def node_xyz(self) -> np.ndarray:
        """Deck node coordinates (N, 3) [m]."""
        return self.mesh.node_xyz

    @property
    def element_ids(self) -> np.ndarray:
        """Deck element ids (E,)."""
        return self.mesh.element_ids

    @property
    def element_nodes(self) -> np.ndarray:
        """Deck element node ids (E, 4)."""
        return self.mesh.element_nodes

    @property
    def grid_x(self) -> np.ndarray:
        """Node column x coordinates (nc,) [m]."""
        return self.mesh.grid_x

    @property
    def grid_y(self) -> np.ndarray:
        """Node row y coordinates (nr,) [m]."""
        return self.mesh.grid_y

    @property
    def vertical(self) -> np.ndarray:
        """Nodal vertical displacement per mode (N, m) [m]."""
        return self.shapes[:, 2, :]

    @property
    def lateral(self) -> np.ndarray:
        """Nodal lateral displacement per mode (N, m) [m]."""
        return self.shapes[:, 1, :]

    @property
    def torsional(self) -> np.ndarray:
        """Nodal rotation about x per mode (N, m) [rad]."""
        return self.shapes[:, 3, :]

    @property
    def nodal_response(self) -> np.ndarray:
        """(N, 3, m): vertical [m], lateral [m], torsional (rotation about x) [rad] per mode."""
        return self.shapes[:, [2, 1, 3], :]

    # -- deck services ---------------------------------------------------------------------------
    def locate(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(element_index, xi, eta, on_deck) of points [m] (see :meth:`DeckMesh.locate`)."""
        return self.mesh.locate(x, y)

    def shape_at(self, x: np.ndarray, y: np.ndarray) -> DeckShapes:
        """Per-mode w, dw/dx, v and rx at deck points [m] (zero and flagged off the deck)."""
        return deckmod.shape_at(self.mesh, self.coef, self.shapes[:, 1, :], x, y)

    def bilinear_weights(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(node_index (p, 4), weights (p, 4)) for distributing wheel loads to deck nodes."""
        return self.mesh.bilinear_weights(x, y)

    def with_damping(self, damping: np.ndarray) -> "ModalModel":
        """A copy with other damping ratios (m,)."""
        return dataclasses.replace(self, damping=np.broadcast_to(np.asarray(damping, float), self.frequencies.shape).copy())

    def select(self, index: np.ndarray) -> "ModalModel":
        """A copy keeping the modes ``index`` (array of ints or bool mask)."""
        idx = np.arange(self.n_modes)[index]
        return dataclasses.replace(
            self, frequencies=self.frequencies[idx], omega=self.omega[idx], damping=self.damping[idx],
            shapes=self.shapes[:, :, idx], participation=self.participation[idx],
            effective_mass=self.effective_mass[idx], mode_kind=tuple(self.mode_kind[i] for i in idx),
            coef=self.coef[:, :, idx], stress=self.stress[..., idx],
        )


def make_modal_model(
    mesh: DeckMesh, shapes: np.ndarray, frequencies: np.ndarray, damping: np.ndarray | None = None,
    kind: str = "plate", participation_: np.ndarray | None = None, effective_mass: np.ndarray | None = None,
    total_mass: np.ndarray | None = None, stress: np.ndarray | None = None, mode_kind: tuple[str, ...] | None = None,
    deck_E: float = 0.0, deck_nu: float = 0.0, deck_h: float = 0.0, EI: float = 0.0,
    section_modulus: float | None = None, source: str = "", support_x: np.ndarray | None = None,
    girder_y: np.ndarray | None = None,
) -> ModalModel:
    """Build a :class:`ModalModel` and its precomputed deck fields from deck-node shapes (N, 6, m)."""
    frequencies = np.asarray(frequencies, dtype=float)
    m = frequencies.size
    shapes = np.asarray(shapes, dtype=float)
    if shapes.shape != (mesh.node_ids.size, 6, m):
        raise ValueError(f"shapes must be (N, 6, m) = ({mesh.node_ids.size}, 6, {m}), got {shapes.shape}")
    nan6 = np.full((m, 6), np.nan)
    if stress is None:
        if kind == "beam":
            stress = deckmod.beam_stress_matrix(mesh, shapes, EI, section_modulus)
        elif deck_E > 0 and deck_h > 0:
            stress = deckmod.plate_stress_matrix(mesh, shapes, deck_E, deck_nu, deck_h)
        else:
            log.warning("no deck material given: deck stresses are zero")
            stress = np.zeros((mesh.element_ids.size, 2, 3, m))
    return ModalModel(
        frequencies=frequencies, omega=2 * np.pi * frequencies,
        damping=np.full(m, 0.02) if damping is None else np.asarray(damping, float),
        mesh=mesh, shapes=shapes, kind=kind,
        participation=nan6 if participation_ is None else np.asarray(participation_, float),
        effective_mass=nan6.copy() if effective_mass is None else np.asarray(effective_mass, float),
        total_mass=np.full(6, np.nan) if total_mass is None else np.asarray(total_mass, float),
        mode_kind=tuple(mode_kind) if mode_kind is not None else classify_modes(mesh, shapes),
        coef=deckmod.plate_coefficients(mesh, shapes), stress=np.asarray(stress, float),
        deck_E=deck_E, deck_nu=deck_nu, deck_h=deck_h, source=source,
        support_x=None if support_x is None else np.asarray(support_x, float),
        girder_y=None if girder_y is None else np.asarray(girder_y, float),
    )


def modal_model_from_structure(model: fe.StructureModel, n_modes: int | None = 30,
                               max_frequency: float | None = None, source: str = "") -> ModalModel:
    """Solve the modes of an assembled structure and build its :class:`ModalModel`."""
    t0 = time.perf_counter()
    K, M = model.fe.reduced()
    w2, phi = solve_modes(K, M, n_modes=n_modes, max_frequency=max_frequency)
    log.info("eigen solve: %d modes of %d DOFs in %.2f s", w2.size, K.shape[0], time.perf_counter() - t0)
    full = model.fe.expand(phi)
    gamma, meff, total = participation(full, model.fe.M, model.fe.rigid_body())
    nodal = full.reshape(model.fe.n_nodes, 6, -1)[model.deck_nodes]
    return make_modal_model(
        model.mesh, nodal, np.sqrt(w2) / (2 * np.pi), kind=model.kind, participation_=gamma,
        effective_mass=meff, total_mass=total, deck_E=model.deck_E, deck_nu=model.deck_nu, deck_h=model.deck_h,
        EI=model.EI, section_modulus=model.section_modulus, source=source,
    )


# ----------------------------------------------------------------------------------------------
# configuration and cache
# ----------------------------------------------------------------------------------------------


