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


def mode_cache_path(cfg) -> Path:
    """The mode cache file of a ``[bridge]`` table (:func:`modal_model_from_config`)."""
    return cache_dir() / f"{cfg.model}-{cache_key(cfg)[:20]}.h5"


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
        path = mode_cache_path(cfg)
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


HISTORY_MEMORY_WARN_FRACTION = 0.5
"""Fraction of :func:`available_memory` above which the estimated peak of a run with its selected histories
(:func:`history_memory_bytes`) is logged as a warning (other programs need memory too)."""

RUN_BASE_BYTES = 0.41 * 2**30
"""Memory [bytes] of a coupled run besides its selected histories: the interpreter and its compiled kernels,
the modes, the deck-wide residual and envelopes, SUMO in-process (measured: the prototype's main job with its
three nodes and three elements peaks at 0.41 GiB, ``/usr/bin/time -v``; a beam takes less)."""

DEFAULT_HISTORY_IDS = 3
"""Nodes (and elements) counted for an ``output.nodes`` / ``output.elements`` left to its default (the report's
three on the prototype, the mid-span nodes of another deck)."""


def available_memory() -> float:
    """Memory [bytes] this machine can give a run: its physical memory (``os.sysconf``), or the control group's
    limit when that is lower (a container, a batch job); ``inf`` when neither can be read.  What other programs
    use at the moment is not subtracted (:data:`HISTORY_MEMORY_WARN_FRACTION` leaves room for them)."""
    total = float("inf")
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        pass
    for limit in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(limit).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, float(text))
    return total


def history_memory_bytes(mesh, n_nodes: int, n_elements: int, n_modes: int = 30, correction: bool = True,
                         steps_per_block: int = 50, emtl: bool = True) -> dict[str, float]:
    """Estimated peak memory [bytes] of a coupled run that stores the histories of ``n_nodes`` nodes and
    ``n_elements`` elements of ``mesh`` (``output.nodes``, ``output.elements``).

    It counts, for the ``k = 3 n_nodes + 6 n_elements`` selected outputs:

    * ``residual``: their exact residual, ``E x 12 x k`` float64 (``correction``: ``bridge.static_correction``
      on a deck with a stiffness matrix), held from the set-up to the end of the run
      (:func:`selected_residual_from_config`);
    * ``build``: the working memory of building it, one chunk of outputs (:data:`SELECTED_CHUNK_BYTES`,
      :func:`selected_build_bytes`; a cache hit needs less), before the loop;
    * ``loop``: the loop's buffers per output: the recorder's 256 samples of the residual and of the
      histories, a block's residual rows (``steps_per_block`` structural steps per traffic step), the
      results file's write buffers of the node, element (and ``emtl``: EMTL) histories
      (:data:`cosim.io.writer.SERIES_BUFFER_BYTES`, twice while writing), the modal shapes of the outputs;
    * ``base``: :data:`RUN_BASE_BYTES`, the rest of the run.

    ``total = base + residual + max(build, loop)``.  Measured on the prototype (``docs/performance.md``):
    every node and element (k = 15 822) peaks at 3.06 GiB with a cache miss and 3.01 GiB with a hit (8 s
    recorded), estimated 3.10 GiB (+1 %, +3 %); the main job's three nodes and elements at 0.41 GiB, estimated
    0.43 GiB (+5 %).  Before the chunked build the miss peaked at 10.31 GiB and the hit at 5.27 GiB.
    It does not count the figures and the report written after the run (:mod:`cosim.viz`).
    """
    from cosim.io.writer import SERIES_BUFFER_BYTES

    E = mesh.element_ids.size
    h = 3 * int(n_nodes) + 6 * int(n_elements)  # history values per sample
    k = h if correction else 0  # residual rows
    residual = 8.0 * E * 12 * k
    build = 0.0
    if k:
        per = max(4, int(SELECTED_CHUNK_BYTES // max(1.0, selected_build_bytes(mesh))))
        build = min(k, per) * selected_build_bytes(mesh)
    series = 0.0
    for row in (8 * 3 * n_nodes, 8 * 6 * n_elements) + ((8 * n_nodes,) if emtl else ()):
        if row:
            rows = min(1024, max(max(1, 2**20 // row), SERIES_BUFFER_BYTES // row))
            series += 2.0 * rows * row
    loop = 8.0 * (256 * (k + 2 * h) + steps_per_block * (3 * k + 2 * h) + n_modes * h) + series
    total = RUN_BASE_BYTES + residual + max(build, loop)
    return {"total": total, "base": RUN_BASE_BYTES, "residual": residual, "build": build, "loop": loop}


def check_history_memory(scenario, mesh, source=None) -> None:
    """ConfigError when the run's estimated peak with the histories of ``output.nodes`` and
    ``output.elements`` (:func:`history_memory_bytes`) exceeds :func:`available_memory`; a warning above
    :data:`HISTORY_MEMORY_WARN_FRACTION` of it.  The error names the list that takes more (the key), both
    counts and the estimate."""
    from cosim.core.errors import ConfigError

    out, cfg = scenario.output, scenario.bridge
    nodes = DEFAULT_HISTORY_IDS if out.nodes is None else len(out.nodes)
    elements = DEFAULT_HISTORY_IDS if out.elements is None else len(out.elements)
    need = history_memory_bytes(mesh, nodes, elements, n_modes=int(cfg.n_modes or 30),
                                correction=bool(cfg.static_correction) and cfg.model != "modal-file",
                                steps_per_block=max(1, round(scenario.traffic.step / scenario.run.dt)),
                                emtl=bool(out.deck))
    avail = available_memory()
    total = need["total"]
    if total <= HISTORY_MEMORY_WARN_FRACTION * avail:
        return
    if out.elements is not None and (out.nodes is None or 6 * elements >= 3 * nodes):
        key = "output.elements"
    else:
        key = "output.nodes" if out.nodes is not None else "output.elements"
    what = (f"{nodes} nodes and {elements} elements with full histories: an estimated {total / 2**30:.1f} GiB at "
            f"the run's peak ({need['residual'] / 2**30:.1f} GiB of it the exact residual of their "
            f"{3 * nodes + 6 * elements} outputs")
    if total > avail:
        raise ConfigError(source, key, None,
                          f"{what}), more than the {avail / 2**30:.1f} GiB of this machine: list fewer (the deck-wide "
                          "envelopes already give every node's and element's extremes), or set "
                          "bridge.static_correction = false (modal histories: no residual to hold)")
    log.warning("%s: %s: %s), more than %.0f %% of the %.1f GiB of this machine", source or "<scenario>", key, what,
                100 * HISTORY_MEMORY_WARN_FRACTION, avail / 2**30)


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


SELECTED_CHUNK_BYTES = 256 * 2**20
"""Working memory [bytes] of one chunk of the selected outputs' residual (:func:`selected_residual_from_config`):
its static solves go in chunks of outputs, so building it needs the result plus this much, not the result plus
about four times the result (one call for all of them: 10.3 GiB for every node and element of the prototype)."""


def selected_build_bytes(mesh) -> float:
    """Working memory [bytes] per selected output of one call of :func:`cosim.bridge.residual.selected_residual`
    (float64): about four deck-DOF columns (``6 N``: the output functional, the loads, the solve and its
    refinement) and two element-gathered ones (``12 E``) besides the result's own column (measured with
    tracemalloc on the prototype: 0.67 MB per output, this gives 0.68 MB)."""
    N, E = mesh.node_ids.size, mesh.element_ids.size
    return 8.0 * (4 * 6 * N + 2 * 12 * E)


def _selected_chunks(mesh, ns: int) -> list[np.ndarray]:
    """Column ranges of the chunked build of ``ns`` selected outputs: one range when they fit in
    :data:`SELECTED_CHUNK_BYTES`, else balanced ranges of at least 4 outputs (a single output's solve
    rounds its modal part differently from the same output among others: one output is never a chunk
    of a larger selection, so the chunks give the bits of one call for all outputs)."""
    per = max(4, int(SELECTED_CHUNK_BYTES // max(1.0, selected_build_bytes(mesh))))
    if ns <= per:
        return [np.arange(ns)]
    return np.array_split(np.arange(ns), -(-ns // per))


def _selected_build(structure, modal, rows: np.ndarray, solver) -> np.ndarray:
    """(E, 12, ns) exact residual of the outputs ``rows`` (:func:`cosim.bridge.residual.selected_residual`,
    transposed), built chunk by chunk (:func:`_selected_chunks`) into the result."""
    from cosim.bridge import residual as rmod

    E = modal.mesh.element_ids.size
    out = np.empty((E, 12, rows.size))
    for cols in _selected_chunks(modal.mesh, rows.size):
        out[:, :, cols[0]:cols[-1] + 1] = rmod.selected_residual(structure, modal, rows[cols], solver).transpose(0, 2, 1)
    return out


def _selected_elements_per_read(ns: int) -> int:
    """Elements per read or write of the selected residual's cache (about :data:`SELECTED_CHUNK_BYTES` / 8)."""
    return max(1, int(SELECTED_CHUNK_BYTES // 8 // max(1, 12 * 8 * ns)))


def _selected_save(path: Path, out: np.ndarray) -> None:
    """Write the (E, 12, ns) residual ``out`` as the .npy file of its (E, ns, 12) transpose (what ``np.save``
    of the transpose writes, to the byte), a few elements at a time."""
    E, _, ns = out.shape
    with open(path, "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": np.lib.format.dtype_to_descr(out.dtype),
                                                  "fortran_order": False, "shape": (E, ns, 12)})
        step = _selected_elements_per_read(ns)
        f.writelines(np.ascontiguousarray(out[e0:e0 + step].transpose(0, 2, 1)).data for e0 in range(0, E, step))


def _selected_load(path: Path, ns: int) -> np.ndarray | None:
    """The (E, 12, ns) residual from the cache file ``path`` (an (E, ns, 12) float64 .npy), read a few
    elements at a time into its transpose (no second copy); None when the file holds another shape.

    Raises
    ------
    OSError, ValueError
        An unreadable or truncated file.
    """
    fmt = np.lib.format
    with open(path, "rb") as f:
        version = fmt.read_magic(f)
        shape, fortran, dtype = (fmt.read_array_header_1_0(f) if version == (1, 0) else fmt.read_array_header_2_0(f))
        if len(shape) != 3 or shape[1] != ns or shape[2] != 12:
            return None
        if fortran or dtype != np.dtype(np.float64):  # not what this function writes: the whole array, as np.load
            arr = np.load(path, allow_pickle=False)
            return np.ascontiguousarray(np.transpose(arr, (0, 2, 1)), np.float64)
        E = shape[0]
        out = np.empty((E, 12, ns))
        step = _selected_elements_per_read(ns)
        buf = np.empty((min(step, E), ns, 12))
        for e0 in range(0, E, step):
            view = buf[:min(step, E - e0)]
            if f.readinto(view.data) != view.nbytes:
                raise ValueError(f"{path.name} is truncated")
            out[e0:e0 + len(view)] = view.transpose(0, 2, 1)
    return out


def selected_residual_from_config(cfg, modal: ModalModel, rows, structure_fn, solver_fn,
                                  term_major: bool = False) -> np.ndarray:
    """The exact residual of the selected outputs ``rows`` (:func:`cosim.bridge.residual.selected_residual`),
    cached next to the modes as ``MODEL-KEY.selected-HASH.npy`` (same ``bridge.cache`` switch).

    The cache makes every later run use the same numbers to the bit: the factorised solve behind them
    rounds differently with another number of BLAS threads (measured: 6e-14 relative), so two runs of
    one scenario in different processes (a study worker, a fresh ``cosim run``) agree only when they
    read the same residual.

    It is built in chunks of outputs (:data:`SELECTED_CHUNK_BYTES`; the same bits as one call) and read from
    and written to the cache a few elements at a time, so the memory it takes is the result's own
    (``E x 12 x k`` float64: 2.6 GB for every node and element of the prototype) plus a chunk.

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
    term_major
        Return the (E, 12, k) transpose (C-contiguous: what
        :class:`~cosim.response.correction.StaticCorrection` evaluates, without a copy) instead of (E, k, 12).
    """
    rows = np.asarray(rows, np.int64)
    digest = hashlib.sha256(rows.tobytes() + str(modal.n_modes).encode()).hexdigest()[:16]
    path = cache_dir() / f"{cfg.model}-{cache_key(cfg)[:20]}.selected-{digest}.npy"
    out = None
    if cfg.cache and path.exists():
        try:
            out = _selected_load(path, rows.size)
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable residual cache %s: %s", path, exc)
    if out is None:
        out = _selected_build(structure_fn(), modal, rows, solver_fn())
        if cfg.cache:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(path.name + f".tmp{os.getpid()}.npy")
                _selected_save(tmp, out)
                os.replace(tmp, path)
            except OSError as exc:
                log.warning("could not write the residual cache %s: %s", path, exc)
    return out if term_major else out.transpose(0, 2, 1)

