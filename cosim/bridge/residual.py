"""Static correction of the truncated modes: the residual flexibility of the deck under wheel loads.

A modal model with ``m`` modes represents the quasi-static response to a load ``f`` as
``Phi Omega^-2 Phi^T f``; the exact static response is ``K^-1 f``.  The difference

    r = S (K^-1 - Phi Omega^-2 Phi^T) f                                         (mode acceleration)

is the quasi-static response of the modes left out (the residual flexibility; Craig & Kurdila,
*Fundamentals of Structural Dynamics*, 2nd ed., 2006, section 11.4 "mode-acceleration method";
Dickens, Nakagawa & Wittbrodt, "A critique of mode acceleration and modal truncation augmentation
methods", J. Sound Vib. 1997).  Under a wheel it is the local bending of the slab between girders,
which 30 global modes do not contain.  Every deck output ``y = S u`` (node displacements, element
stresses) becomes ``y = S Phi q + r``; the modes still carry all of the dynamics, the truncated
modes respond statically (their periods are short against the passage of a wheel).

Wheel loads
-----------
The coupled solve (report section 2.3.2, Eq. 3 and 12) loads mode ``p`` by ``-phi_p(x, y) P`` with
``phi_p`` the ACM plate interpolation of the element under the wheel.  The same load in the FE
model is the consistent nodal load ``-N(s, t)^T P`` on the element's 12 plate DOFs
``(w, rx, ry)`` x 4 corners, with ``N = P_acm(s, t) C^-1`` (``cosim.bridge.fe.acm_basis`` and
``acm_cinv``).  So the residual output of a tyre force ``P`` (+ down) at ``(s, t)`` in element ``e``
is

    r = P * H_e @ P_acm(s, t),      H_e = -G_e C_e^-T,

where ``G_e`` are the residual outputs of unit (+ up) loads at the element's 12 DOFs.  ``H_e`` is
precomputed per element, once per bridge and set of modes, with one sparse factorisation of the
reduced ``K`` (:func:`build_residual`).

Outputs
-------
The rows are those of the deck-wide envelope (:class:`cosim.response.envelope.DeckEnvelope`):
rows ``3 n + c`` are the vertical, lateral and torsional (rx) displacement of deck node ``n``
[m, m, rad]; rows ``3 N + 6 e + 3 s + c`` the stress of element ``e`` at surface ``s`` (top,
bottom) and component ``c`` (sigma_xx, sigma_yy, tau_xy) [Pa] as the modal stress recovery defines
it (:func:`cosim.bridge.deck.plate_stress_matrix`, report section 2.4, Eq. 8-9; beams:
:func:`cosim.bridge.deck.beam_stress_matrix`).

Cut-off
-------
The residual is local: it decays within a few slab spans of the load.  ``H_e`` keeps only the rows
whose location (node, or element centre) lies within ``radius`` [m] of element ``e``'s rectangle;
``radius = inf`` keeps every row (exact, for verification on small meshes).  The largest dropped
value of every unit load, relative to that load's largest residual, is measured during the build
(:attr:`ResidualInfluence.cutoff_error`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from cosim.bridge import deck as deckmod
from cosim.bridge import fe

log = logging.getLogger(__name__)

RESIDUAL_VERSION = "residual-1"
"""Version of the residual computation (part of its cache key)."""
DEFAULT_RADIUS = 2.5
"""Default cut-off radius [m] (``bridge.correction_radius``; see docs/local_stress.md for the error)."""
PLATE_DOFS = (2, 3, 4)
"""Node DOFs a wheel loads: w, rx, ry."""
ROUNDOFF = 1e-9
"""A unit load's residual no larger than this fraction of its static response is round-off (all modes kept):
the cut-off error statistics skip it."""


@dataclass(frozen=True, eq=False)
class ResidualInfluence:
    """Sparse residual influence of a wheel load in every deck element on the deck outputs.

    Attributes
    ----------
    ptr
        (E + 1,) int64: the rows of element ``e`` are ``ptr[e]:ptr[e + 1]`` of ``rows`` and ``H``.
    rows
        (nnz,) int64 output row indices (module docstring), increasing within each element.
    H
        (nnz, 12) [m, rad or Pa per N]: residual of the output row per unit tyre force (+ down), per
        ACM polynomial term ``1, s, t, s^2, st, t^2, s^3, s^2 t, s t^2, t^3, s^3 t, s t^3``.
    n_nodes, n_elements
        Deck node and element counts (rows: ``3 n_nodes + 6 n_elements``).
    radius
        Cut-off radius [m] (``inf``: none).
    n_modes
        Number of modes taken out of the static flexibility.
    cutoff_error
        ``{"displacement": ..., "stress": ...}``: for unit vertical loads at the deck nodes, the
        largest residual farther than ``radius`` + the element diagonal from the load (dropped by
        every element at the node), relative to that load's largest residual (vertical displacement;
        any stress), over the loads whose residual is at least 10 % of the largest (empty without a
        cut-off).
    attrs
        Provenance (key of the modes, build time, ...).
    """

    ptr: np.ndarray
    rows: np.ndarray
    H: np.ndarray
    n_nodes: int
    n_elements: int
    radius: float
    n_modes: int
    cutoff_error: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

    @property
    def n_rows(self) -> int:
        """Number of output rows (3 N + 6 E)."""
        return 3 * self.n_nodes + 6 * self.n_elements

    @property
    def nnz(self) -> int:
        """Stored rows over all elements."""
        return int(self.rows.size)

    def element_block(self, e: int) -> tuple[np.ndarray, np.ndarray]:
        """(rows, H) of element ``e`` (views)."""
        a, b = int(self.ptr[e]), int(self.ptr[e + 1])
        return self.rows[a:b], self.H[a:b]

    def evaluate(self, mesh: deckmod.DeckMesh, x: np.ndarray, y: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Residual of all output rows (R,) under tyre forces ``force`` [N, + down] at deck points ``(x, y)`` [m].

        The reference (numpy) evaluation; the run uses the compiled kernels of
        :mod:`cosim.response.correction`.  Points off the deck are ignored.
        """
        out = np.zeros(self.n_rows)
        e, s, t, on = mesh.locate(np.asarray(x, float), np.asarray(y, float))
        basis = fe.acm_basis(s, t)[0]  # (p, 12)
        for k in np.flatnonzero(on):
            rows, H = self.element_block(int(e[k]))
            out[rows] += float(force[k]) * (H @ basis[k])
        return out


# ----------------------------------------------------------------------------------------------
# outputs
# ----------------------------------------------------------------------------------------------

def output_locations(mesh: deckmod.DeckMesh) -> np.ndarray:
    """(R, 2) plan location [m] of every output row: the node, or the element centre."""
    nxy = mesh.node_xyz[:, :2]
    cxy = nxy[mesh.element_index_nodes].mean(axis=1)
    return np.vstack([np.repeat(nxy, 3, axis=0), np.repeat(cxy, 6, axis=0)])


def deck_outputs(structure: fe.StructureModel, fields: np.ndarray) -> np.ndarray:
    """The output rows (R, c) of deck displacement fields ``fields`` (N, 6, c).

    The same operators the modal model applies to its mode shapes: node rows (uz, uy, rx) and the
    element-centre stress recovery of :func:`cosim.bridge.deck.plate_stress_matrix` (plate decks) or
    :func:`cosim.bridge.deck.beam_stress_matrix` (beams).
    """
    mesh = structure.mesh
    N, _, c = fields.shape
    nodes = fields[:, [2, 1, 3], :].reshape(N * 3, c)
    if structure.kind == "beam":
        S = deckmod.beam_stress_matrix(mesh, fields, structure.EI, structure.section_modulus)
    elif structure.deck_E > 0 and structure.deck_h > 0:
        S = deckmod.plate_stress_matrix(mesh, fields, structure.deck_E, structure.deck_nu, structure.deck_h)
    else:
        S = np.zeros((mesh.element_ids.size, 2, 3, c))
    return np.vstack([nodes, S.reshape(-1, c)])


# ----------------------------------------------------------------------------------------------
# static solves
# ----------------------------------------------------------------------------------------------

class StaticSolver:
    """One factorisation of the reduced stiffness of a structure, for static solves at the deck.

    ``K`` is symmetric positive definite on the free DOFs: it is reordered by reverse Cuthill-McKee
    and factorised as a banded Cholesky (LAPACK ``pbtrf``; about 0.7 s on the prototype, bandwidth
    287), whose solves stream the band once per load case (an order of magnitude faster than
    SuperLU's for the thousands of load cases of :func:`build_residual`).
    """

    def __init__(self, structure: fe.StructureModel) -> None:
        import scipy.linalg as sla
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        self.structure = structure
        model = structure.fe
        K, _ = model.reduced()
        t0 = time.perf_counter()
        K = K.tocsr()
        self.K = K
        self.perm = reverse_cuthill_mckee(K, symmetric_mode=True)
        Kp = K[self.perm][:, self.perm].tocoo()
        low = Kp.row >= Kp.col
        self.bandwidth = int(np.max(Kp.row[low] - Kp.col[low])) if low.any() else 0
        ab = np.zeros((self.bandwidth + 1, K.shape[0]))
        ab[Kp.row[low] - Kp.col[low], Kp.col[low]] = Kp.data[low]
        self._chol = sla.cholesky_banded(ab, lower=True)
        self._sla = sla
        log.info("static solver: %d DOFs, bandwidth %d, factorised in %.2f s", K.shape[0], self.bandwidth,
                 time.perf_counter() - t0)
        self.free_index = np.full(model.free.size, -1, np.int64)
        self.free_index[np.flatnonzero(model.free)] = np.arange(int(model.free.sum()))
        dn = np.asarray(structure.deck_nodes, np.int64)
        self.deck_dofs = (dn[:, None] * fe.NDOF + np.arange(fe.NDOF)[None]).ravel()  # (6 N,) FE DOF of each deck DOF

    def _solve_free(self, B: np.ndarray) -> np.ndarray:
        X = np.empty_like(B)
        X[self.perm] = self._sla.cho_solve_banded((self._chol, True), B[self.perm], check_finite=False)
        return X

    def solve(self, f_deck: np.ndarray, refine: bool = True) -> np.ndarray:
        """Static displacement at the deck DOFs (N, 6, c) of loads at the deck DOFs ``f_deck`` (N, 6, c) [N, N m].

        Loads on restrained DOFs are taken by the supports (no displacement).  ``refine``: one step
        of iterative refinement (twice the work; brings the solution to the round-off of K).
        """
        N = f_deck.shape[0]
        c = f_deck.shape[2]
        nf = self.K.shape[0]
        fi = self.free_index[self.deck_dofs]
        ok = fi >= 0
        B = np.zeros((nf, c))
        np.add.at(B, fi[ok], f_deck.reshape(N * 6, c)[ok])
        X = self._solve_free(B)
        if refine:
            X += self._solve_free(B - self.K @ X)
        out = np.zeros((N * 6, c))
        out[ok] = X[fi[ok]]
        return out.reshape(N, 6, c)


def modal_static(modal, f_deck: np.ndarray) -> np.ndarray:
    """The modal part of the static response at the deck DOFs, ``Phi Omega^-2 Phi^T f`` (N, 6, c).

    ``modal.shapes`` are mass-normalised shapes at the deck nodes, which is all ``Phi^T f`` needs for
    loads at deck DOFs.
    """
    shapes = np.asarray(modal.shapes)  # (N, 6, m)
    omega2 = np.asarray(modal.omega, float) ** 2
    if np.any(omega2 <= 0):
        raise ValueError("static correction needs modes with positive frequencies (no rigid-body modes)")
    g = np.einsum("nkm,nkc->mc", shapes, f_deck) / omega2[:, None]
    return np.einsum("nkm,mc->nkc", shapes, g)


# ----------------------------------------------------------------------------------------------
# the residual influence
# ----------------------------------------------------------------------------------------------

def _rect_distance(xy: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    dx = np.maximum(np.maximum(x0 - xy[:, 0], 0.0), xy[:, 0] - x1)
    dy = np.maximum(np.maximum(y0 - xy[:, 1], 0.0), xy[:, 1] - y1)
    return np.hypot(dx, dy)


def build_residual(structure: fe.StructureModel, modal, radius: float = DEFAULT_RADIUS, chunk: int = 96,
                   solver: StaticSolver | None = None, attrs: dict | None = None) -> ResidualInfluence:
    """The residual influence :class:`ResidualInfluence` of a structure and its modes.

    Parameters
    ----------
    structure
        The assembled structure the modes were solved from (same deck mesh).
    modal
        Its :class:`~cosim.bridge.modal.ModalModel` (the modes the run uses).
    radius
        Cut-off radius [m] (``math.inf``: keep every row; memory 12 x 8 x R bytes per element).
    chunk
        Deck nodes per block of static solves (3 load cases each).
    solver
        A factorisation of ``structure`` to reuse.
    attrs
        Provenance stored with the result.

    Returns
    -------
    ResidualInfluence
    """
    t0 = time.perf_counter()
    mesh = structure.mesh
    if modal.mesh.node_ids.size != mesh.node_ids.size or not np.allclose(modal.mesh.node_xyz, mesh.node_xyz):
        raise ValueError("the modal model and the structure have different deck meshes")
    solver = solver or StaticSolver(structure)
    N = mesh.node_ids.size
    E = mesh.element_ids.size
    R = 3 * N + 6 * E
    loc = output_locations(mesh)
    is_stress = np.arange(R) >= 3 * N
    size = mesh.element_size
    diag = float(np.max(np.hypot(size[:, 0], size[:, 1])))
    full = not math.isfinite(radius)
    node_reach = math.inf if full else radius + diag
    # per node: the rows within reach and the residual of its three unit loads on them
    node_rows: list[np.ndarray] = [np.zeros(0, np.int64)] * N
    node_G: list[np.ndarray] = [np.zeros((0, 3))] * N
    stats: dict[str, list] = {"displacement": [], "stress": []}
    w_rows = np.zeros(R, bool)
    w_rows[0:3 * N:3] = True  # vertical displacement rows
    nxy = mesh.node_xyz[:, :2]
    for n0 in range(0, N, chunk):
        nodes = np.arange(n0, min(N, n0 + chunk))
        c = 3 * nodes.size
        f = np.zeros((N, 6, c))
        for i, n in enumerate(nodes.tolist()):
            for j, d in enumerate(PLATE_DOFS):
                f[n, d, 3 * i + j] = 1.0
        static = solver.solve(f, refine=False)
        u = static - modal_static(modal, f)
        # a residual at round-off of the static response (every mode of the model kept) is zero: its cut-off
        # loses nothing, and the ratios of round-off values would measure nothing
        flat = (-1, u.shape[-1])
        exact = np.max(np.abs(u.reshape(flat)), axis=0) <= ROUNDOFF * np.max(np.abs(static.reshape(flat)), axis=0)
        Y = deck_outputs(structure, u)  # (R, c)
        for i, n in enumerate(nodes.tolist()):
            cols = Y[:, 3 * i:3 * i + 3]
            if full:
                keep = np.arange(R)
            else:
                dist = np.hypot(loc[:, 0] - nxy[n, 0], loc[:, 1] - nxy[n, 1])
                keep = np.flatnonzero(dist <= node_reach)
                far = dist > radius + diag  # dropped by every element at this node
                w = cols[:, 0]  # the unit vertical load (a wheel's main part)
                for kind, mask in (("displacement", w_rows), ("stress", is_stress)):
                    if exact[3 * i]:
                        continue
                    peak = float(np.max(np.abs(w[mask])))
                    sel = mask & far
                    drop = float(np.max(np.abs(w[sel]))) if sel.any() else 0.0
                    stats[kind].append((peak, drop))
            node_rows[n] = keep.astype(np.int64)
            node_G[n] = cols[keep]
    # per element: rows within radius of the rectangle, H_e = -G_e C_e^-T
    uniq, inv = deckmod.size_groups(mesh)
    Cinv = fe.acm_cinv(uniq[:, 0], uniq[:, 1])
    gx, gy = mesh.grid_x, mesh.grid_y
    nxe = gx.size - 1
    en = mesh.element_index_nodes
    ptr = np.zeros(E + 1, np.int64)
    rows_l: list[np.ndarray] = []
    H_l: list[np.ndarray] = []
    for e in range(E):
        i, j = e % nxe, e // nxe
        if full:
            rows = np.arange(R, dtype=np.int64)
        else:
            rows = np.flatnonzero(_rect_distance(loc, gx[i], gx[i + 1], gy[j], gy[j + 1]) <= radius).astype(np.int64)
        G = np.empty((rows.size, 12))
        for a, n in enumerate(en[e].tolist()):
            pos = np.searchsorted(node_rows[n], rows)
            G[:, 3 * a:3 * a + 3] = node_G[n][pos]
        rows_l.append(rows)
        H_l.append(-G @ Cinv[inv[e]].T)
        ptr[e + 1] = ptr[e] + rows.size
    worst = {}
    for kind, st in stats.items():  # loads whose residual peak is at least 10 % of the largest one
        a = np.array(st).reshape(-1, 2)
        big = (a[:, 0] >= 0.1 * a[:, 0].max()) & (a[:, 0] > 0.0) if a.size else np.zeros(0, bool)
        worst[kind] = float(np.max(a[big, 1] / a[big, 0])) if big.any() else 0.0
    rows_all = np.concatenate(rows_l) if rows_l else np.zeros(0, np.int64)
    H_all = np.ascontiguousarray(np.concatenate(H_l) if H_l else np.zeros((0, 12)))
    info = dict(attrs or {})
    info.update(version=RESIDUAL_VERSION, build_seconds=time.perf_counter() - t0)
    res = ResidualInfluence(ptr, rows_all, H_all, N, E, float(radius), int(modal.n_modes),
                            {} if full else worst, info)
    log.info("residual influence: %d modes, radius %s m, %d rows per element on average (%.1f MiB), "
             "largest dropped value %.2g (displacement) / %.2g (stress) of the peak, in %.1f s",
             res.n_modes, radius, res.nnz // max(E, 1), H_all.nbytes / 2**20, worst["displacement"],
             worst["stress"], info["build_seconds"])
    return res


def static_deck_response(structure: fe.StructureModel, x: np.ndarray, y: np.ndarray, force: np.ndarray,
                         solver: StaticSolver | None = None) -> np.ndarray:
    """The direct static FE response (R,) of tyre forces ``force`` [N, + down] at deck points ``(x, y)`` [m].

    The wheel loads are the consistent nodal loads ``-N(s, t)^T P`` of the element under each wheel
    (the distribution the coupled solve uses); returns the output rows of :func:`deck_outputs`.  An
    independent reference for the static correction (no modes involved).
    """
    mesh = structure.mesh
    solver = solver or StaticSolver(structure)
    e, s, t, on = mesh.locate(np.asarray(x, float), np.asarray(y, float))
    uniq, inv = deckmod.size_groups(mesh)
    Cinv = fe.acm_cinv(uniq[:, 0], uniq[:, 1])
    basis = fe.acm_basis(s, t)[0]  # (p, 12)
    f = np.zeros((mesh.node_ids.size, 6, 1))
    en = mesh.element_index_nodes
    for k in np.flatnonzero(on):
        Nk = basis[k] @ Cinv[inv[e[k]]]  # (12,) shape functions over (w, rx, ry) x 4 corners
        for a, n in enumerate(en[e[k]].tolist()):
            f[n, list(PLATE_DOFS), 0] -= float(force[k]) * Nk[3 * a:3 * a + 3]
    return deck_outputs(structure, solver.solve(f))[:, 0]


# ----------------------------------------------------------------------------------------------
# exact residual of a few outputs (by the symmetry of the residual flexibility)
# ----------------------------------------------------------------------------------------------

def output_functionals(structure: fe.StructureModel, rows: np.ndarray) -> np.ndarray:
    """The output rows ``rows`` as linear functionals of the deck displacements, (N, 6, len(rows)).

    Node rows pick one DOF.  Element rows: the stress recovery of an element reads only its four
    nodes, and the nodes coloured by (column parity, row parity) put exactly one node of each colour at
    the corners of every element, so 24 fields (4 colours x 6 DOFs) give the operators of all elements.
    """
    mesh = structure.mesh
    N = mesh.node_ids.size
    rows = np.asarray(rows, np.int64)
    out = np.zeros((N, 6, rows.size))
    node_rows = rows < 3 * N
    comp = (2, 1, 3)  # vertical uz, lateral uy, torsional rx
    for i in np.flatnonzero(node_rows):
        out[rows[i] // 3, comp[rows[i] % 3], i] = 1.0
    if np.any(~node_rows):
        nc = mesh.n_columns
        colour = (np.arange(N) % nc) % 2 + 2 * ((np.arange(N) // nc) % 2)
        fields = np.zeros((N, 6, 24))
        for c in range(4):
            for d in range(6):
                fields[colour == c, d, 6 * c + d] = 1.0
        Y = deck_outputs(structure, fields)  # (R, 24)
        en = mesh.element_index_nodes
        for i in np.flatnonzero(~node_rows):
            r = rows[i]
            e = (r - 3 * N) // 6
            for n in en[e].tolist():
                c = colour[n]
                out[n, :, i] = Y[r, 6 * c:6 * c + 6]
    return out


def selected_residual(structure: fe.StructureModel, modal, rows: np.ndarray,
                      solver: StaticSolver | None = None) -> np.ndarray:
    """Exact residual (no cut-off) of the output rows ``rows`` per unit tyre force, per element: (E, ns, 12).

    The residual flexibility ``F = K^-1 - Phi Omega^-2 Phi^T`` (deck DOFs) is symmetric, so the
    residual of output ``y_i = s_i . u`` under a unit load at DOF ``d`` is ``(F s_i)_d``: one static
    solve per selected output gives its influence surface over the whole deck.
    """
    mesh = structure.mesh
    solver = solver or StaticSolver(structure)
    rows = np.asarray(rows, np.int64)
    g = output_functionals(structure, rows)
    G = solver.solve(g) - modal_static(modal, g)  # (N, 6, ns): residual of output i per unit load at (n, d)
    uniq, inv = deckmod.size_groups(mesh)
    Cinv = fe.acm_cinv(uniq[:, 0], uniq[:, 1])
    en = mesh.element_index_nodes
    Ge = G[en][:, :, list(PLATE_DOFS), :].reshape(en.shape[0], 12, rows.size)  # (E, 12 DOFs, ns)
    return -np.einsum("eds,ejd->esj", Ge, Cinv[inv])  # H = -G C^-T: H[e, i, j] = -sum_d G[e, d, i] Cinv[e, j, d]
