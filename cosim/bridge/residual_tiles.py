"""Block low-rank residual of the deck-wide static correction (``bridge.correction_tile``).

The residual of the truncated modes, ``R = S (K^-1 - Phi Omega^-2 Phi^T) B`` (deck output rows x
unit loads on the plate DOFs w, rx, ry of every deck node; :mod:`cosim.bridge.residual`), is not
local on a girder deck: beyond one girder spacing it is the truncation error of the global modes,
2-4 % of a wheel's peak out to 12 m, and neither a cut-off radius nor a global low-rank far field
(:mod:`cosim.bridge.residual_lowrank`, singular values decaying like ``1/r``) brings a parked truck
within 2 % of the direct static solve (docs/local_stress.md).  Between two well-separated parts of
the deck, though, the residual is smooth in both the load and the output position, so each such
block is of low rank: the representation of hierarchical matrices (Hackbusch, *Hierarchical
Matrices*, Springer 2015, ch. 1-3; Bebendorf, *Hierarchical Matrices*, Springer 2008, ch. 1).

Here, with one level: the deck is cut into square tiles of side ``a`` (``bridge.correction_tile``).
For the output rows of a tile ``T`` (node rows at the node, element rows at the element centre),

* the loads on the nodes of the 3 x 3 tiles around ``T`` (its *neighbourhood*) act exactly: they are
  the near field, stored per deck element as the cut-off influence is
  (:class:`~cosim.bridge.residual.ResidualInfluence`; an element's row gets a corner node's part
  when the node's tile neighbours the row's tile) and evaluated by the same kernels;
* the loads on every other node act through ``k`` basis vectors of the tile
  (``bridge.correction_tile_rank``): ``R[T, far] ~ U_T W_T`` with ``U_T`` the ``k`` leading left
  singular vectors of the weighted block ``D_r R[T, far] D_c`` (``D_r`` every output kind by the
  inverse of its largest residual, ``D_c`` every load DOF kind by its largest consistent load per unit
  wheel force, as the global far field weighs them) and ``W_T = U_T^T D_r R[T, far]`` (the best
  projection of the block on that basis, in the weighted norm).

A wheel force ``P`` at ``(s, t)`` of element ``e`` has the consistent nodal loads ``g = -N(s, t)^T P``
(``N = P_acm(s, t) C_e^-1``); the far field of the rows of tile ``T`` at a step is ``U_T c_T`` with the
tile's coordinates ``c_T = sum_wheels W_T g``.  With ``k`` the full rank of every block the sum of
the two parts is the full residual (tests/test_residual_tiles.py).

Building needs the full residual once: one static solve per plate DOF of the deck (5472 on the
prototype, about 25 s with one factorisation) and a dense SVD per tile.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from cosim.bridge import deck as deckmod
from cosim.bridge import fe
from cosim.bridge import residual as rmod

log = logging.getLogger(__name__)

TILES_VERSION = "tiles-1"
"""Version of the computation (part of the cache key)."""
DEFAULT_TILE_RANK = 40
"""Default basis vectors per tile (``bridge.correction_tile_rank``; docs/local_stress.md for the error)."""


class TilePack(NamedTuple):
    """The arrays of the run's kernels (:mod:`cosim.response.tile_field`), from :meth:`TiledFarField.kernel_pack`."""

    Cinv: np.ndarray  # (G, 12, 12) ACM C^-1 of every element size group
    group: np.ndarray  # (E,) int64 the element's size group
    enodes: np.ndarray  # (E, 4) int64 corner nodes
    W: np.ndarray  # (3 N, n_tiles k) float32 coordinates per unit load on every plate DOF
    U: np.ndarray  # (R, k) float32 basis row of every output row
    row_tile: np.ndarray  # (R,) int64
    rank: int
    n_tiles: int
    trows: np.ndarray  # (R,) int64 the rows tile by tile
    tptr: np.ndarray  # (n_tiles + 1,) int64 tile T has trows[tptr[T]:tptr[T + 1]]
    UabsT: np.ndarray  # (k, R) float32 |U| of the rows in trows order (exact: U is float32)


@dataclass(frozen=True, eq=False)
class TiledFarField:
    """The far field of the block low-rank residual (module docstring).

    Attributes
    ----------
    tile
        Tile side [m].
    rank
        Basis vectors per tile ``k``.
    origin
        (2,) plan position [m] of the corner of tile (0, 0) (the smallest node x and y).
    shape
        (nx, ny) tiles along x and y.
    row_tile
        (R,) int64 tile ``i + nx j`` of every output row.
    U
        (R, k) the basis row of every output row (that of its tile) [m, rad or Pa per unit coordinate].
    W
        (3 N, n_tiles, k) coordinates of every tile per unit load on every plate DOF (node-major, w, rx, ry)
        [1/N or 1/(N m)]; zero where the load's node is in the tile's neighbourhood (the near field).
    n_modes
        Modes taken out of the static flexibility.
    sigma_ratio
        (n_tiles,) ``sigma_{k+1} / sigma_1`` of every tile's weighted far block (0: the basis is complete).
    attrs
        Provenance.
    """

    tile: float
    rank: int
    origin: np.ndarray
    shape: tuple[int, int]
    row_tile: np.ndarray
    U: np.ndarray
    W: np.ndarray
    n_modes: int
    sigma_ratio: np.ndarray
    attrs: dict = field(default_factory=dict)

    @property
    def n_tiles(self) -> int:
        """Number of tiles (nx ny)."""
        return int(self.shape[0] * self.shape[1])

    def kernel_pack(self, mesh: deckmod.DeckMesh) -> TilePack:
        """The arrays of the run's kernels (:class:`TilePack`): ``W`` and ``U`` in float32 (subnormals flushed:
        they make the arithmetic slow); for the bound, the rows tile by tile and their ``|U|`` (float32, exact: half
        the memory a run of the bound streams, 5 MB in float64 on the prototype)."""
        uniq, inv = deckmod.size_groups(mesh)
        W = np.array(self.W, np.float32).reshape(self.W.shape[0], -1)
        W[np.abs(W) < 1e-30] = 0.0
        U = np.array(self.U, np.float32)
        U[np.abs(U) < 1e-30] = 0.0
        trows = np.argsort(self.row_tile, kind="stable").astype(np.int64)  # rows tile by tile
        tptr = np.zeros(self.n_tiles + 1, np.int64)
        np.cumsum(np.bincount(self.row_tile, minlength=self.n_tiles), out=tptr[1:])
        UabsT = np.ascontiguousarray(np.abs(U[trows]).T)  # (k, R) float32, columns in trows order
        return TilePack(np.ascontiguousarray(fe.acm_cinv(uniq[:, 0], uniq[:, 1]), np.float64),
                        np.ascontiguousarray(inv, np.int64), np.ascontiguousarray(mesh.element_index_nodes, np.int64),
                        np.ascontiguousarray(W), np.ascontiguousarray(U), np.ascontiguousarray(self.row_tile, np.int64),
                        int(self.rank), int(self.n_tiles), trows, tptr, UabsT)

    def truncated(self, rank: int) -> TiledFarField:
        """The far field with the first ``rank`` basis vectors of every tile (that of a build with ``rank``)."""
        k = min(int(rank), self.rank)
        return dataclasses.replace(self, rank=k, U=self.U[:, :k], W=self.W[:, :, :k])

    def coordinates(self, mesh: deckmod.DeckMesh, x: np.ndarray, y: np.ndarray, force: np.ndarray) -> np.ndarray:
        """(n_tiles, k) coordinates of every tile under tyre forces ``force`` [N, + down] at ``(x, y)`` [m]."""
        g = consistent_loads(mesh, x, y, force)
        return np.einsum("j,jtk->tk", g, self.W)

    def evaluate(self, mesh: deckmod.DeckMesh, x: np.ndarray, y: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Far field (R,) of every output row under tyre forces ``force`` [N, + down] at ``(x, y)`` [m]
        (the numpy reference of the run's compiled kernels)."""
        c = self.coordinates(mesh, x, y, force)
        return np.einsum("rk,rk->r", self.U, c[self.row_tile])


def consistent_loads(mesh: deckmod.DeckMesh, x: np.ndarray, y: np.ndarray, force: np.ndarray) -> np.ndarray:
    """(3 N,) consistent nodal loads on the plate DOFs (w, rx, ry) of tyre forces ``force`` [N, + down] at
    deck points ``(x, y)`` [m]: ``-N(s, t)^T P`` per wheel (the distribution of the coupled solve); points
    off the deck are ignored."""
    e, s, t, on = mesh.locate(np.asarray(x, float), np.asarray(y, float))
    uniq, inv = deckmod.size_groups(mesh)
    Cinv = fe.acm_cinv(uniq[:, 0], uniq[:, 1])
    basis = fe.acm_basis(s, t)[0]  # (p, 12)
    g = np.zeros((mesh.node_ids.size, 3))
    en = mesh.element_index_nodes
    for k in np.flatnonzero(on):
        Nk = basis[k] @ Cinv[inv[e[k]]]  # (12,) over (w, rx, ry) x 4 corners
        np.add.at(g, en[e[k]], -float(force[k]) * Nk.reshape(4, 3))
    return g.ravel()


def full_residual(structure: fe.StructureModel, modal, solver: rmod.StaticSolver, chunk: int = 96) -> np.ndarray:
    """(R, 3 N) the residual of every deck output row per unit load on every plate DOF (w, rx, ry per node).

    ``chunk`` nodes (3 load cases each) per block of static solves.
    """
    mesh = structure.mesh
    N = mesh.node_ids.size
    out = None
    for n0 in range(0, N, chunk):
        nodes = np.arange(n0, min(N, n0 + chunk))
        f = np.zeros((N, 6, 3 * nodes.size))
        for j, d in enumerate(rmod.PLATE_DOFS):
            f[nodes, d, 3 * np.arange(nodes.size) + j] = 1.0
        u = solver.solve(f, refine=False) - rmod.modal_static(modal, f)
        Y = rmod.deck_outputs(structure, u)  # (R, 3 c)
        if out is None:
            out = np.empty((Y.shape[0], 3 * N))
        out[:, 3 * n0:3 * n0 + Y.shape[1]] = Y
    return out


def tile_grid(mesh: deckmod.DeckMesh, tile: float) -> tuple[np.ndarray, tuple[int, int]]:
    """Origin (2,) [m] and shape (nx, ny) of the tiles of side ``tile`` [m] covering the deck nodes."""
    nxy = mesh.node_xyz[:, :2]
    lo = nxy.min(axis=0)
    span = nxy.max(axis=0) - lo
    shape = tuple(int(max(1, np.ceil(v / tile - 1e-9))) for v in span)
    return lo, shape


def tile_of(xy: np.ndarray, origin: np.ndarray, shape: tuple[int, int], tile: float) -> np.ndarray:
    """(n, 2) int64 tile (i, j) of plan points ``xy`` (n, 2) [m] (points on the far edges go to the last tile)."""
    ij = np.floor((np.asarray(xy, float) - origin) / tile + 1e-9).astype(np.int64)
    return np.clip(ij, 0, np.array(shape) - 1)


def svd_weights(mesh: deckmod.DeckMesh, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row weights (R,) (each output kind by the inverse of its largest residual) and column weights (3 N,)
    (each load DOF kind by its largest consistent load per unit wheel force) of the per-tile SVD."""
    from cosim.bridge.residual_lowrank import output_kinds

    N, E = mesh.node_ids.size, mesh.element_ids.size
    kinds = output_kinds(N, E)
    peak = np.zeros(9)
    np.maximum.at(peak, kinds, np.max(np.abs(R), axis=1))
    row_w = np.where(peak[kinds] > 0, 1.0 / np.where(peak[kinds] > 0, peak[kinds], 1.0), 0.0)
    uniq, _ = deckmod.size_groups(mesh)
    g = np.linspace(-1.0, 1.0, 9)
    s, t = np.meshgrid(g, g)
    basis = fe.acm_basis(s.ravel(), t.ravel())[0]  # (81, 12)
    Nsh = np.einsum("pj,gjd->gpd", basis, fe.acm_cinv(uniq[:, 0], uniq[:, 1]))  # (g, 81, 12)
    big = np.max(np.abs(Nsh.reshape(-1, 4, 3)), axis=(0, 1))  # per (w, rx, ry)
    return row_w, np.tile(big / big[0], N)


def build_bytes(mesh: deckmod.DeckMesh, tile: float, rank: int) -> float:
    """Estimate of the memory [bytes] :func:`build_tiles` needs for ``mesh`` (float64 while building): the full
    residual, the far field's coordinates of every tile and the near field (rows of the 3 x 3 tiles around
    an element, bounded by every row)."""
    N, E = mesh.node_ids.size, mesh.element_ids.size
    R = 3 * N + 6 * E
    _, shape = tile_grid(mesh, tile)
    span = np.ptp(mesh.node_xyz[:, :2], axis=0)
    area = max(float(span[0] * span[1]), 1e-9)
    reach = min(3.0 * tile + float(np.max(np.hypot(*mesh.element_size.T))), float(np.hypot(*span)) + 3.0 * tile)
    near_rows = min(float(R), R * min(1.0, min(reach, span[0] + tile) * min(reach, span[1] + tile) / area))
    return 8.0 * (R * 3 * N + 3 * N * shape[0] * shape[1] * rank + E * 12 * near_rows)


def _check(tile: float, rank: int) -> None:
    if not (np.isfinite(tile) and tile > 0) or rank < 1:
        raise ValueError(f"tiles need a finite side > 0 and a rank >= 1 (got {tile}, {rank})")


def build_tiles(structure: fe.StructureModel, modal, tile: float, rank: int = DEFAULT_TILE_RANK,
                solver: rmod.StaticSolver | None = None,
                attrs: dict | None = None) -> tuple[rmod.ResidualInfluence, TiledFarField]:
    """The near field (per element, exact) and the far field (per tile, rank ``rank``) of the residual.

    Parameters
    ----------
    structure, modal
        The assembled structure and its modes (same deck mesh).
    tile
        Tile side [m] (> 0).
    rank
        Basis vectors per tile (>= 1).
    solver
        A factorisation of ``structure`` to reuse.
    attrs
        Provenance stored with both parts.

    Returns
    -------
    (near, far)
        ``near``: :class:`~cosim.bridge.residual.ResidualInfluence` with ``radius = nan`` (the reach is the
        tile neighbourhood); ``far``: :class:`TiledFarField`.
    """
    _check(tile, rank)
    t0 = time.perf_counter()
    mesh = structure.mesh
    if modal.mesh.node_ids.size != mesh.node_ids.size or not np.allclose(modal.mesh.node_xyz, mesh.node_xyz):
        raise ValueError("the modal model and the structure have different deck meshes")
    R = full_residual(structure, modal, solver or rmod.StaticSolver(structure))
    info = dict(attrs or {})
    info["solve_seconds"] = time.perf_counter() - t0
    return tiles_from_residual(mesh, R, tile, rank, int(modal.n_modes), info)


def tiles_from_residual(mesh: deckmod.DeckMesh, R: np.ndarray, tile: float, rank: int, n_modes: int,
                        attrs: dict | None = None) -> tuple[rmod.ResidualInfluence, TiledFarField]:
    """:func:`build_tiles` from the full residual ``R`` (R, 3 N) of :func:`full_residual`."""
    _check(tile, rank)
    t0 = time.perf_counter()
    N, E = mesh.node_ids.size, mesh.element_ids.size
    n_rows = R.shape[0]
    origin, shape = tile_grid(mesh, tile)
    nx = shape[0]
    n_tiles = shape[0] * shape[1]
    rij = tile_of(rmod.output_locations(mesh), origin, shape, tile)
    nij = tile_of(mesh.node_xyz[:, :2], origin, shape, tile)
    row_tile = rij[:, 0] + nx * rij[:, 1]
    node_tile = nij[:, 0] + nx * nij[:, 1]
    ti = np.arange(n_tiles) % nx
    tj = np.arange(n_tiles) // nx
    adjacent = (np.abs(ti[:, None] - ti[None]) <= 1) & (np.abs(tj[:, None] - tj[None]) <= 1)  # (T, T)
    row_w, col_w = svd_weights(mesh, R)
    col_tile = np.repeat(node_tile, 3)
    U = np.zeros((n_rows, rank))
    W = np.zeros((3 * N, n_tiles, rank))
    ratio = np.zeros(n_tiles)
    for T in range(n_tiles):
        rows = np.flatnonzero(row_tile == T)
        far = np.flatnonzero(~adjacent[T, col_tile])
        if rows.size == 0 or far.size == 0:
            continue
        Bw = row_w[rows, None] * R[np.ix_(rows, far)]  # D_r R[T, far]
        Uw, sv, _ = np.linalg.svd(Bw * col_w[None, far], full_matrices=False)
        k = min(rank, Uw.shape[1])
        Uk = Uw[:, :k]
        ratio[T] = sv[k] / sv[0] if sv.size > k and sv[0] > 0 else 0.0
        U[rows, :k] = Uk / np.where(row_w[rows] > 0, row_w[rows], 1.0)[:, None]
        W[far, T, :k] = (Uk.T @ Bw).T
    # near field per element: the rows of the tiles around each corner node's tile, with that node's part
    uniq, inv = deckmod.size_groups(mesh)
    Cinv = fe.acm_cinv(uniq[:, 0], uniq[:, 1])
    en = mesh.element_index_nodes
    node_near_rows = {}
    ptr = np.zeros(E + 1, np.int64)
    rows_l, H_l = [], []
    for e in range(E):
        parts = []
        for n in en[e].tolist():
            T = int(node_tile[n])
            if T not in node_near_rows:
                node_near_rows[T] = np.flatnonzero(adjacent[T, row_tile])
            parts.append(node_near_rows[T])
        rows = np.unique(np.concatenate(parts))
        G = np.zeros((rows.size, 12))
        for a, n in enumerate(en[e].tolist()):
            near = adjacent[node_tile[n], row_tile[rows]]
            G[near, 3 * a:3 * a + 3] = R[rows[near], 3 * n:3 * n + 3]
        rows_l.append(rows.astype(np.int64))
        H_l.append(-G @ Cinv[inv[e]].T)
        ptr[e + 1] = ptr[e] + rows.size
    info = dict(attrs or {})
    info.update(version=TILES_VERSION, tile=float(tile), rank=int(rank),
                build_seconds=info.get("solve_seconds", 0.0) + time.perf_counter() - t0)
    near = rmod.ResidualInfluence(ptr, np.concatenate(rows_l), np.ascontiguousarray(np.concatenate(H_l)), N, E,
                                  float("nan"), int(n_modes), {}, dict(info))
    farf = TiledFarField(float(tile), int(rank), np.asarray(origin, float), (int(shape[0]), int(shape[1])),
                         row_tile.astype(np.int64), U, W, int(n_modes), ratio, dict(info))
    log.info("tiled residual: %d tiles of %g m, rank %d (sigma_k+1/sigma_1 up to %.2g), near field %d rows per "
             "element on average, in %.1f s", n_tiles, tile, rank, float(ratio.max(initial=0.0)), near.nnz // max(E, 1),
             info["build_seconds"])
    return near, farf
