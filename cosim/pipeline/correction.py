"""The static correction of a run (``bridge.static_correction``): what it needs before the first step.

* the exact residual of the selected nodes and elements (their stored histories), from one
  factorisation of K and one static solve per selected output (a fraction of a second);
* the deck-wide residual influence with the cut-off ``bridge.correction_radius`` for the envelopes
  (``output.deck = true``), from the cache next to the modes or built once.

See :mod:`cosim.bridge.residual` for the method and :mod:`cosim.response.correction` for the
per-step evaluation.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from cosim.scenario.model import Scenario

log = logging.getLogger(__name__)


def selected_rows(mesh, nodes: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """Output rows of the selected nodes (vertical, lateral, torsional each) then elements (top, bottom x 3)."""
    N = mesh.node_ids.size
    n_idx = mesh.node_index(np.asarray(nodes, np.int64)) if len(nodes) else np.zeros(0, np.int64)
    e_idx = mesh.element_index(np.asarray(elements, np.int64)) if len(elements) else np.zeros(0, np.int64)
    node_rows = (3 * n_idx[:, None] + np.arange(3)[None]).ravel()
    elem_rows = (3 * N + 6 * e_idx[:, None] + np.arange(6)[None]).ravel()
    return np.concatenate([node_rows, elem_rows]).astype(np.int64)


def make_correction(scenario: Scenario, modal, nodes: np.ndarray, elements: np.ndarray):
    """The :class:`~cosim.response.correction.StaticCorrection` of a run, and the attributes that describe it.

    Returns
    -------
    (correction or None, attrs)
        ``None`` when ``bridge.static_correction`` is false or the bridge has no FE model
        (``modal-file``); ``attrs`` always has ``static_correction`` (bool), and, when on,
        ``correction_radius`` [m] and the measured cut-off error of the envelopes.
    """
    cfg = scenario.bridge
    if not cfg.static_correction:
        return None, {"static_correction": False}
    if cfg.model == "modal-file":
        log.warning("bridge.static_correction: a modal-file bridge has no stiffness matrix; outputs are modal only")
        return None, {"static_correction": False, "static_correction_note": "modal-file bridge: no stiffness matrix"}
    from cosim.bridge import residual as rmod
    from cosim.pipeline.bridge import build_structure, residual_from_config, selected_residual_from_config
    from cosim.response.correction import StaticCorrection

    t0 = time.perf_counter()
    cache: dict = {}

    def structure():  # assembled and factorised only when a cache misses
        if "structure" not in cache:
            cache["structure"] = build_structure(cfg)
        return cache["structure"]

    def solver():
        if "solver" not in cache:
            cache["solver"] = rmod.StaticSolver(structure())
        return cache["solver"]

    rows = selected_rows(modal.mesh, nodes, elements)
    selected = (selected_residual_from_config(cfg, modal, rows, structure, solver, term_major=True)
                if rows.size else None)  # (E, 12, ns): what StaticCorrection keeps, without a copy
    influence = tiles = None
    if scenario.output.deck and float(cfg.correction_tile) > 0:
        from cosim.pipeline.bridge import tiles_from_config

        influence, tiles = tiles_from_config(cfg, modal, structure, solver)
    elif scenario.output.deck:
        influence = residual_from_config(cfg, modal, cache.get("structure"), cache.get("solver"))
    lowrank = None
    if influence is not None and int(cfg.correction_rank) > 0:
        from cosim.bridge.residual_lowrank import near_minus_lowrank
        from cosim.pipeline.bridge import lowrank_from_config

        lowrank = lowrank_from_config(cfg, modal, influence, structure, solver)
        if lowrank is not None:
            influence = near_minus_lowrank(influence, lowrank)
    corr = StaticCorrection(modal.mesh, influence, selected, n_nodes_selected=len(nodes), tiles=tiles, term_major=True)
    corr.lowrank = lowrank  # the far field: extra columns of the deck-wide field (cosim.response.envelope)
    attrs = {"static_correction": True, "correction_radius": float(cfg.correction_radius),
             "correction_histories": "exact (no cut-off)"}
    if lowrank is not None:
        attrs["correction_rank"] = int(lowrank.rank)
    if tiles is not None:
        attrs["correction_radius"] = float("nan")  # not used: the near field is the tile neighbourhood
        attrs["correction_tile"] = float(tiles.tile)
        attrs["correction_tile_rank"] = int(tiles.rank)
    if influence is not None and math.isfinite(influence.radius):
        attrs["correction_cutoff_error_displacement"] = float(influence.cutoff_error.get("displacement", 0.0))
        attrs["correction_cutoff_error_stress"] = float(influence.cutoff_error.get("stress", 0.0))
    log.info("static correction ready in %.2f s (%d selected outputs, deck-wide: %s)", time.perf_counter() - t0,
             rows.size, "off" if influence is None else (f"tiles of {tiles.tile:g} m, rank {tiles.rank}"
                                                          if tiles is not None else f"radius {influence.radius:g} m"))
    return corr, attrs
