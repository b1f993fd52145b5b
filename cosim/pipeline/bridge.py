"""The bridge of a scenario: the modal model of its [bridge] table, solved or loaded from the mode cache."""

from __future__ import annotations
from cosim.bridge.modal import CACHE_VERSION, ModalModel, damping_ratios, modal_model_from_structure
from cosim.bridge.modal_io import read_modal, write_modal
import dataclasses
import hashlib
import json
import logging
import os
import time
from pathlib import Path
import numpy as np
from cosim.bridge import fe

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    """Mode cache folder: env ``COSIM_CACHE_DIR`` or ``~/.cache/cosim/modes``."""
    env = os.environ.get("COSIM_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "cosim" / "modes"


def model_inputs(cfg) -> dict:
    """The inputs that determine the solved modes of a ``[bridge]`` table (the cache key material)."""
    from cosim.core.schema import to_plain

    base = {"cache_version": CACHE_VERSION, "model": cfg.model, "n_modes": cfg.n_modes,
            "max_frequency": cfg.max_frequency}
    if cfg.model == "prototype":
        base["prototype"] = to_plain(cfg.prototype)
    elif cfg.model == "plate":
        base["plate"] = to_plain(cfg.plate)
    elif cfg.model == "beam":
        base.update(spans=list(cfg.spans), EI=cfg.EI, mass_per_length=cfg.mass_per_length, width=cfg.width,
                    supports=list(cfg.supports), elements_per_span=cfg.elements_per_span,
                    section_modulus=cfg.section_modulus)
    return base


def cache_key(cfg) -> str:
    """SHA-256 of the model inputs (hex)."""
    text = json.dumps(model_inputs(cfg), sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()


def build_structure(cfg) -> fe.StructureModel:
    """Assemble the structure of a ``[bridge]`` table (prototype, plate or beam)."""
    if cfg.model == "prototype":
        from cosim.bridge import prototype

        return prototype.build(cfg.prototype)
    if cfg.model == "plate":
        from cosim.bridge import plate

        return plate.build(cfg.plate)
    if cfg.model == "beam":
        from cosim.bridge import beam

        return beam.build(cfg.spans, cfg.EI, cfg.mass_per_length, cfg.width, cfg.supports, cfg.elements_per_span,
                          cfg.section_modulus)
    raise ValueError(f"model {cfg.model!r} has no structure to assemble")


def structure_lines(cfg, mesh) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Support-line x [m] and girder-line y [m] in deck coordinates of a built ``[bridge]`` model.

    The prototype's support and girder lines (:func:`cosim.bridge.prototype.grid`), a beam's supports at the
    span ends and its centre line; ``(None, None)`` for the other models (a plate has no lines; a modal
    file carries its own).
    """
    gx, gy = np.asarray(mesh.grid_x), np.asarray(mesh.grid_y)
    if cfg.model == "prototype":
        from cosim.bridge.prototype import grid

        pgx, pgy, cols, rows = grid(cfg.prototype)
        if len(pgx) == len(gx) and len(pgy) == len(gy):
            return gx[cols], gy[rows]
    if cfg.model == "beam":
        return gx[0] + np.concatenate([[0.0], np.cumsum(cfg.spans)]), np.array([0.5 * (gy[0] + gy[-1])])
    return None, None


def read_modal_file(path: Path, key_value: str, source: str | Path | None = None) -> ModalModel:
    """The modal model of the file ``bridge.path`` (``key_value`` as the scenario gives it, ``path`` resolved).

    Raises
    ------
    ConfigError
        The file cannot be read as a cosim modal file (not HDF5, another kind of file, a newer format), naming
        ``bridge.path`` and the reason.
    """
    from cosim.core.errors import ConfigError

    try:
        return read_modal(path)
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(source, "bridge.path", key_value,
                          f"cannot be read as a cosim modal file ({path}): {exc}") from None


def modal_model_from_config(bridge_cfg, base_dir: str | Path | None = None) -> ModalModel:
    """The :class:`ModalModel` of a ``[bridge]`` table.

    Parameters
    ----------
    bridge_cfg
        :class:`cosim.config.BridgeConfig`.
    base_dir
        Folder for a relative ``path`` (modal-file), normally the scenario's folder.

    Notes
    -----
    ``max_frequency`` (when given) takes precedence over ``n_modes``.  Solved modes are cached in
    :func:`cache_dir` under a hash of the model inputs (``bridge.cache = false`` turns this off);
    damping is applied after loading, so changing it never re-solves.
    """
    cfg = bridge_cfg
    if cfg.model == "modal-file":
        p = Path(cfg.path)
        if not p.is_absolute():
            p = Path(base_dir or ".") / p
        if not p.exists():
            from cosim.core.errors import ConfigError

            raise ConfigError(None, "bridge.path", cfg.path, f"file not found ({p})")
        mm = read_modal_file(p, cfg.path)
        available = mm.n_modes
        if cfg.max_frequency is not None:
            _no_modes_below(mm, cfg.max_frequency)
            mm = mm.select(mm.frequencies <= cfg.max_frequency)
        elif cfg.n_modes is not None and cfg.n_modes < mm.n_modes:
            mm = mm.select(np.arange(cfg.n_modes))
        elif cfg.n_modes is not None and cfg.n_modes > available:
            log.warning("bridge.n_modes = %d: the modal file %s holds %d modes; all %d are used", cfg.n_modes,
                        cfg.path, available, available)
    else:
        path = cache_dir() / f"{cfg.model}-{cache_key(cfg)[:20]}.h5"
        mm = None
        if cfg.cache and path.exists():
            try:
                mm = read_modal(path)
                log.info("modes from cache %s", path)
            except (OSError, ValueError, KeyError) as exc:  # a broken cache file is re-solved
                log.warning("ignoring unreadable mode cache %s: %s", path, exc)
                mm = None
        if mm is None:
            t0 = time.perf_counter()
            structure = build_structure(cfg)
            log.info("assembly in %.2f s", time.perf_counter() - t0)
            mm = modal_model_from_structure(structure, n_modes=cfg.n_modes, max_frequency=cfg.max_frequency,
                                            source=f"{cfg.model} (cosim FE)")
            if cfg.cache:
                try:
                    write_modal(mm, path)
                except OSError as exc:
                    log.warning("could not write the mode cache %s: %s", path, exc)
    if cfg.max_frequency is not None:
        _no_modes_below(mm, cfg.max_frequency)
    elif cfg.n_modes is not None and mm.n_modes < cfg.n_modes and cfg.model != "modal-file":
        log.warning("bridge.n_modes = %d: the %s model has %d modes (its degrees of freedom); all are used",
                    cfg.n_modes, cfg.model, mm.n_modes)
    if cfg.model != "modal-file":
        sx, gyl = structure_lines(cfg, mm.mesh)
        mm = dataclasses.replace(mm, support_x=sx, girder_y=gyl)
    zeta = damping_ratios(mm.omega, cfg.damping, cfg.damping_ratio, cfg.rayleigh_frequencies)
    return mm.with_damping(zeta)


def _no_modes_below(mm: ModalModel, fmax: float) -> None:
    """ConfigError when no mode of ``mm`` lies at or below ``bridge.max_frequency = fmax`` [Hz]."""
    if not np.any(np.asarray(mm.frequencies) <= fmax):
        from cosim.core.errors import ConfigError

        lowest = f" (the lowest is {float(np.min(mm.frequencies)):.4g} Hz)" if mm.n_modes else ""
        raise ConfigError(None, "bridge.max_frequency", fmax, f"no mode at or below {fmax:g} Hz{lowest}")


# ----------------------------------------------------------------------------------------------
# residual influence (static correction), cached next to the modes
# ----------------------------------------------------------------------------------------------


def _cached(cfg, path: Path, what: str, read, fits, build, write):
    """``read(path)`` if ``bridge.cache`` is on, the file exists, reads and ``fits``; else ``build()``, written
    with ``write(value, path)`` when caching (a cache that cannot be read or written is logged, not fatal)."""
    if cfg.cache and path.exists():
        try:
            value = read(path)
            if fits(value):
                log.info("%s from cache %s", what, path)
                return value
            log.warning("ignoring %s cache %s: made for other modes", what, path)
        except (OSError, ValueError, KeyError) as exc:
            log.warning("ignoring unreadable %s cache %s: %s", what, path, exc)
    log.info("building the %s%s (once; about a minute on the prototype for the deck-wide ones)", what,
             f", to be cached as {path}" if cfg.cache else "")
    value = build()
    if cfg.cache:
        try:
            write(value, path)
        except OSError as exc:
            log.warning("could not write the %s cache %s: %s", what, path, exc)
    return value


def residual_key(cfg) -> str:
    """SHA-256 (hex) of what determines the residual influence: the model inputs, the radius, the version."""
    from cosim.bridge.residual import RESIDUAL_VERSION

    text = json.dumps({"modes": model_inputs(cfg), "radius": float(cfg.correction_radius),
                       "version": RESIDUAL_VERSION}, sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()


def residual_from_config(cfg, modal: ModalModel, structure: fe.StructureModel | None = None, solver=None):
    """The deck-wide :class:`~cosim.bridge.residual.ResidualInfluence` of a ``[bridge]`` table and its modes.

    Cached in :func:`cache_dir` as ``MODEL-KEY.residual-RKEY.h5`` next to the mode cache (same
    ``bridge.cache`` switch); built with one factorisation of K when missing (about 10 s on the
    prototype).  Returns None for ``modal-file`` bridges (no stiffness matrix).
    """
    if cfg.model == "modal-file":
        return None
    from cosim.bridge import residual as rmod
    from cosim.bridge import residual_io

    path = cache_dir() / f"{cfg.model}-{cache_key(cfg)[:20]}.residual-{residual_key(cfg)[:12]}.h5"

    def build():
        st = structure if structure is not None else build_structure(cfg)
        return rmod.build_residual(st, modal, radius=float(cfg.correction_radius), solver=solver,
                                   attrs={"modes_key": cache_key(cfg)[:20]})

    return _cached(cfg, path, "residual", residual_io.read_residual,
                   lambda r: r.n_modes == modal.n_modes and r.n_nodes == modal.mesh.node_ids.size,
                   build, residual_io.write_residual)


def lowrank_key(cfg) -> str:
    """SHA-256 (hex) of what determines the low-rank far field: the residual key, the rank, the version."""
    from cosim.bridge.residual_lowrank import DEFAULT_OVERSAMPLE, DEFAULT_POWER, LOWRANK_VERSION

    text = json.dumps({"residual": residual_key(cfg), "rank": int(cfg.correction_rank),
                       "radius": float(cfg.correction_radius), "oversample": DEFAULT_OVERSAMPLE,
                       "power": DEFAULT_POWER, "version": LOWRANK_VERSION}, sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()


def lowrank_from_config(cfg, modal: ModalModel, influence, structure_fn, solver_fn):
    """The rank-``bridge.correction_rank`` far field (:func:`cosim.bridge.residual_lowrank.build_lowrank`) of the
    residual beyond ``bridge.correction_radius``, cached next to the modes as ``MODEL-KEY.lowrank-LKEY.h5``.

    ``structure_fn``, ``solver_fn``: ``() -> StructureModel`` / ``() -> StaticSolver``, called only when the
    cache misses.  Returns None for ``correction_rank = 0``, an infinite radius or a modal-file bridge.
    """
    if cfg.model == "modal-file" or int(cfg.correction_rank) == 0 or not np.isfinite(cfg.correction_radius):
        return None
    from cosim.bridge import residual_lowrank as lrmod
    from cosim.bridge import residual_io

    path = cache_dir() / f"{cfg.model}-{cache_key(cfg)[:20]}.lowrank-{lowrank_key(cfg)[:12]}.h5"
    return _cached(cfg, path, "low-rank residual", residual_io.read_lowrank,
                   lambda low: low.n_modes == modal.n_modes and low.U.shape[0] == influence.n_rows,
                   lambda: lrmod.build_lowrank(structure_fn(), modal, influence, int(cfg.correction_rank),
                                               solver=solver_fn(), attrs={"modes_key": cache_key(cfg)[:20]}),
                   residual_io.write_lowrank)


TILES_MEMORY_LIMIT = 8 * 2**30
"""Largest estimated memory [bytes] of building a tiled residual before a run refuses it (a clear error
instead of an out-of-memory kill after the static solves)."""


def tiles_key(cfg) -> str:
    """SHA-256 (hex) of what determines the tiled residual: the model inputs, the tile side and rank, the version."""
    from cosim.bridge.residual_tiles import TILES_VERSION

    text = json.dumps({"modes": model_inputs(cfg), "tile": float(cfg.correction_tile),
                       "rank": int(cfg.correction_tile_rank), "version": TILES_VERSION}, sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()


def check_tiles_memory(cfg, mesh, source=None) -> None:
    """ConfigError when building the tiled residual of ``bridge.correction_tile`` on ``mesh`` would need more
    than :data:`TILES_MEMORY_LIMIT` (estimated by :func:`cosim.bridge.residual_tiles.build_bytes`)."""
    from cosim.bridge.residual_tiles import build_bytes
    from cosim.core.errors import ConfigError

    if not float(cfg.correction_tile) > 0:
        return
    need = build_bytes(mesh, float(cfg.correction_tile), int(cfg.correction_tile_rank))
    if need > TILES_MEMORY_LIMIT:
        raise ConfigError(source, "bridge.correction_tile", cfg.correction_tile,
                          f"{need / 2**30:.1f} GiB to build the tiled residual of this deck with rank "
                          f"{int(cfg.correction_tile_rank)} (limit {TILES_MEMORY_LIMIT / 2**30:.0f} GiB): take larger "
                          "tiles (4 m on the prototype needs about 1.1 GiB) or a smaller correction_tile_rank")


def tiles_from_config(cfg, modal: ModalModel, structure_fn, solver_fn):
    """The block low-rank residual (:func:`cosim.bridge.residual_tiles.build_tiles`) of ``bridge.correction_tile``
    and ``bridge.correction_tile_rank``: ``(near, far)``, cached next to the modes as ``MODEL-KEY.tiles-TKEY.h5``.

    ``structure_fn``, ``solver_fn``: ``() -> StructureModel`` / ``() -> StaticSolver``, called only when the
    cache misses.  Returns None for ``correction_tile = 0`` or a modal-file bridge.
    """
    if cfg.model == "modal-file" or not float(cfg.correction_tile) > 0:
        return None
    from cosim.bridge import residual_io
    from cosim.bridge import residual_tiles as rtmod

    check_tiles_memory(cfg, modal.mesh)
    path = cache_dir() / f"{cfg.model}-{cache_key(cfg)[:20]}.tiles-{tiles_key(cfg)[:12]}.h5"
    return _cached(cfg, path, "tiled residual", residual_io.read_tiles,
                   lambda nf: nf[1].n_modes == modal.n_modes and nf[0].n_nodes == modal.mesh.node_ids.size,
                   lambda: rtmod.build_tiles(structure_fn(), modal, float(cfg.correction_tile),
                                             int(cfg.correction_tile_rank), solver=solver_fn(),
                                             attrs={"modes_key": cache_key(cfg)[:20]}),
                   lambda nf, p: residual_io.write_tiles(nf[0], nf[1], p))


def selected_residual_from_config(cfg, modal: ModalModel, rows, structure_fn, solver_fn) -> np.ndarray:
    """The exact residual of the selected outputs ``rows`` (:func:`cosim.bridge.residual.selected_residual`),
    cached next to the modes as ``MODEL-KEY.selected-HASH.npy`` (same ``bridge.cache`` switch).

    The cache makes every later run use the same numbers to the bit: the factorised solve behind them
    rounds differently with another number of BLAS threads (measured: 6e-14 relative), so two runs of
    one scenario in different processes (a study worker, a fresh ``cosim run``) agree only when they
    read the same residual.

    Parameters
    ----------
    cfg
        The ``[bridge]`` table.
    modal
        Its modes.
    rows
        (k,) output rows (:func:`cosim.pipeline.correction.selected_rows`).
    structure_fn, solver_fn
        ``() -> StructureModel`` and ``() -> StaticSolver``, called only when the cache misses.
    """
    from cosim.bridge import residual as rmod

    rows = np.asarray(rows, np.int64)
    digest = hashlib.sha256(rows.tobytes() + str(modal.n_modes).encode()).hexdigest()[:16]
    path = cache_dir() / f"{cfg.model}-{cache_key(cfg)[:20]}.selected-{digest}.npy"
    if cfg.cache and path.exists():
        try:
            out = np.load(path, allow_pickle=False)
            if out.ndim == 3 and out.shape[1] == rows.size:
                return out
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable residual cache %s: %s", path, exc)
    out = rmod.selected_residual(structure_fn(), modal, rows, solver_fn())
    if cfg.cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + f".tmp{os.getpid()}.npy")
            np.save(tmp, out)
            os.replace(tmp, path)
        except OSError as exc:
            log.warning("could not write the residual cache %s: %s", path, exc)
    return out

