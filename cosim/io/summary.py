"""Condensed results of a results file: extremes, the fatigue summary and a JSON-ready summary.

Functions of an open :class:`cosim.io.reader.Results` (which keeps the raw access); the HTML
report (:mod:`cosim.viz.report`) and the deck figures use them.

Example
-------
>>> from cosim.io.reader import Results                  # doctest: +SKIP
>>> from cosim.io.summary import node_extremes, summary
>>> with Results("results/prototype.h5") as r:
...     rows = node_extremes(r)                           # report Table 4.1
...     facts = summary(r)                                # plain dict, json.dumps-able
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cosim.io import layout as L
from cosim.io.layout import DISPLACEMENT_COMPONENTS, STRESS_COMPONENTS, SURFACES
from cosim.io.reader import Results

__all__ = ["element_extremes", "fatigue_summary", "node_extremes", "summary"]

#: Root attributes copied into :func:`summary`.
SUMMARY_ROOT_ATTRS = ("cosim_version", "created", "seed", "dt", "duration", "warmup", "wall_time_s",
                      "realtime_factor", "sumo_version", "sumo_seed", "traffic_source", "roughness_label",
                      "roughness_phi0", "format_version")
#: ``/traffic`` attributes copied into :func:`summary` (besides the vehicles by class).
SUMMARY_TRAFFIC_ATTRS = ("measured_mean_speed", "measured_density", "measured_flow", "lanes", "teleports")


def node_extremes(res: Results) -> list[dict[str, Any]]:
    """Extreme absolute displacements at the nodes with histories (report Table 4.1).

    Uses the exact extremes over every structural step (``/nodes/displacement_min`` ..., modes plus the
    full residual of the truncated modes) when present, else the deck envelopes (every step; with the
    static correction cut off at ``bridge.correction_radius``), else the stored histories (output samples).

    Returns
    -------
    One dict per node: ``id``, ``x``, ``y`` [m], ``source`` ("every step" | "envelope" | "history") and for
    each component c of vertical [m], lateral [m], torsional [rad]: ``c`` = max |value| and ``c_time`` [s].
    """
    ids = _ids(res.history_node_ids)
    if ids.size == 0:
        return []
    rows = [{"id": int(i)} for i in ids]
    _place(res, rows, ids, nodes=True)
    lo, hi = res.get(L.HIST_DISP_MIN), res.get(L.HIST_DISP_MAX)
    if lo is not None and hi is not None and lo.shape == (ids.size, 3):
        val, tim = _abs_extreme_env(lo, hi, res.get(L.HIST_DISP_MIN_TIME), res.get(L.HIST_DISP_MAX_TIME))
        src = "every step"
    else:
        lo, hi = res.envelope(L.DISPLACEMENT_MIN.name), res.envelope(L.DISPLACEMENT_MAX.name)
        lot, hit = res.envelope(L.DISPLACEMENT_MIN_TIME.name), res.envelope(L.DISPLACEMENT_MAX_TIME.name)
        have_env = lo is not None and hi is not None and res.node_ids is not None
        if have_env:
            idx = res.node_index(ids)
            lo, hi = lo[idx], hi[idx]
            lot = lot[idx] if lot is not None else np.full(lo.shape, np.nan)
            hit = hit[idx] if hit is not None else np.full(hi.shape, np.nan)
            val, tim = _abs_extreme_env(lo, hi, lot, hit)
            src = "envelope"
        else:
            d = res.node_displacement
            if d is None or d.shape[0] == 0:
                return rows
            val, tim = _abs_extreme_hist(d, res.history_time())
            src = "history"
    for r, v, t in zip(rows, val, tim):
        r["source"] = src
        for c, name in enumerate(DISPLACEMENT_COMPONENTS):
            r[name], r[f"{name}_time"] = float(v[c]), float(t[c])
    return rows


def element_extremes(res: Results) -> list[dict[str, Any]]:
    """Extreme absolute stresses at the elements with histories, per surface (report Table 4.1).

    Uses the exact extremes over every structural step when present, else the envelopes, else the stored
    histories (as :func:`node_extremes`).

    Returns
    -------
    One dict per element and surface: ``id``, ``surface`` ("top" | "bottom"), ``x``, ``y`` [m],
    ``source`` and for each of sigma_xx, sigma_yy, tau_xy: max |value| [Pa] and ``*_time`` [s].
    """
    ids = _ids(res.history_element_ids)
    if ids.size == 0:
        return []
    lo, hi = res.get(L.HIST_STRESS_MIN), res.get(L.HIST_STRESS_MAX)
    lot, hit = res.envelope(L.STRESS_MIN_TIME.name), res.envelope(L.STRESS_MAX_TIME.name)
    if lo is not None and hi is not None and lo.shape == (ids.size, 2, 3):
        val, tim = _abs_extreme_env(lo, hi, res.get(L.HIST_STRESS_MIN_TIME), res.get(L.HIST_STRESS_MAX_TIME))
        src = "every step"
    elif (lo := res.envelope(L.STRESS_MIN.name)) is not None and (hi := res.envelope(L.STRESS_MAX.name)) is not None \
            and res.element_ids is not None:
        idx = res.element_index(ids)
        lo, hi = lo[idx], hi[idx]
        lot = lot[idx] if lot is not None else np.full(lo.shape, np.nan)
        hit = hit[idx] if hit is not None else np.full(hi.shape, np.nan)
        val, tim = _abs_extreme_env(lo, hi, lot, hit)  # (e, 2, 3)
        src = "envelope"
    else:
        s = res.element_stress
        if s is None or s.shape[0] == 0:
            return []
        val, tim = _abs_extreme_hist(s, res.history_time())
        src = "history"
    rows = []
    for k, i in enumerate(ids.tolist()):
        for j, surf in enumerate(SURFACES):
            r = {"id": int(i), "surface": surf, "source": src}
            for c, name in enumerate(STRESS_COMPONENTS):
                r[name], r[f"{name}_time"] = float(val[k, j, c]), float(tim[k, j, c])
            rows.append(r)
    _place(res, rows, np.array([r["id"] for r in rows]), nodes=False)
    return rows


def fatigue_summary(res: Results) -> dict[str, Any] | None:
    """Maximum hourly damage factor, where it occurs, and the shortest life; None without fatigue.

    Returns
    -------
    The ``/fatigue`` attributes (P_f0, V_ps, P0 [N], C1, C2, t0 [s], strength, counting) and
    ``max_damage_per_hour`` [1/h], ``max_damage_node``, ``max_damage_x``, ``max_damage_y`` [m],
    ``min_life_years``, ``min_life_node`` and ``max_damage_per_hour_<counting>`` for each counting stored.
    """
    d = res.damage_per_hour
    if d is None or d.size == 0:
        return None
    fa = res.fatigue_attrs
    out: dict[str, Any] = {k: fa.get(k) for k in L.FATIGUE.names}
    nid = res.node_ids
    # a killed run's damage and life are NaN (written at the end): no value, and no node to name
    out["max_damage_per_hour"] = math.nan
    if np.isfinite(d).any():
        i = int(np.argmax(np.where(np.isfinite(d), d, -np.inf)))
        out["max_damage_per_hour"] = float(d[i])
        out["max_damage_node"] = int(nid[i]) if nid is not None and nid.size == d.size else i + 1
        xyz = res.node_xyz
        if xyz is not None and xyz.shape[0] == d.size:
            out["max_damage_x"], out["max_damage_y"] = float(xyz[i, 0]), float(xyz[i, 1])
    life = res.life_years
    if life is not None and life.size:
        out["min_life_years"] = math.nan
        if np.isfinite(life).any():
            j = int(np.argmin(np.where(np.isfinite(life), life, np.inf)))
            out["min_life_years"] = float(life[j])
            out["min_life_node"] = int(nid[j]) if nid is not None and nid.size == life.size else j + 1
        elif not np.isnan(life).all():  # no damage anywhere: every life is infinite, none is the shortest
            out["min_life_years"] = math.inf
    for counting in L.COUNTINGS:
        a = res.damage_per_hour_counting(counting)
        if a is not None and a.size:
            ok = ~np.isnan(a)
            out[f"max_damage_per_hour_{counting}"] = float(np.max(a[ok])) if ok.any() else math.nan
    return out


def summary(res: Results) -> dict[str, Any]:
    """The key facts of the run as a plain dict (JSON-serialisable).

    Keys: name, path, kind, complete, error, the root attributes of :data:`SUMMARY_ROOT_ATTRS`
    (None when absent); bridge (kind, n_modes, frequencies [Hz], n_nodes, n_elements); n_time; traffic
    (measured speed [m/s], density [veh/km/lane], flow [veh/h/lane], lanes, teleports, vehicles by
    class); node_extremes, element_extremes (lists of dicts); fatigue (dict or None).
    """
    a = res.attrs
    f = res.frequencies
    ta = res.traffic_attrs
    out: dict[str, Any] = {
        "name": res.name, "path": str(res.path), "kind": res.kind, "complete": res.complete, "error": res.error,
    }
    for k in SUMMARY_ROOT_ATTRS:
        out[k] = a.get(L.ROOT.key(k))
    out["bridge"] = None if f is None else {
        "kind": res.bridge_kind, "n_modes": int(f.size), "frequencies": [float(x) for x in f],
        "n_nodes": None if res.node_ids is None else int(res.node_ids.size),
        "n_elements": None if res.element_ids is None else int(res.element_ids.size),
    }
    out["n_time"] = res.history_length()
    out["traffic"] = None if not ta and not res.has(L.TRAFFIC) else {
        **{k: ta.get(L.TRAFFIC.key(k)) for k in SUMMARY_TRAFFIC_ATTRS}, "vehicles_by_class": res.vehicles_by_class(),
    }
    out["node_extremes"] = node_extremes(res)
    out["element_extremes"] = element_extremes(res)
    out["fatigue"] = fatigue_summary(res)
    return out


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def _ids(a: np.ndarray | None) -> np.ndarray:
    return np.zeros(0, int) if a is None else np.asarray(a).astype(np.int64).ravel()


def _place(res: Results, rows: list[dict[str, Any]], ids: np.ndarray, nodes: bool) -> None:
    """Add the plan coordinates ``x``, ``y`` [m] of the nodes or elements ``ids`` to ``rows`` (NaN if unknown)."""
    try:
        xy = res.node_xy(ids) if nodes else res.element_xy(ids)
    except (KeyError, TypeError, AttributeError):
        xy = np.full((len(rows), 2), np.nan)
    for r, (x, y) in zip(rows, xy):
        r["x"], r["y"] = float(x), float(y)


def _abs_extreme_env(lo: np.ndarray, hi: np.ndarray, lot: np.ndarray, hit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """max(|lo|, |hi|) and the time of the larger one."""
    take_lo = np.abs(lo) > np.abs(hi)
    return np.where(take_lo, np.abs(lo), np.abs(hi)), np.where(take_lo, lot, hit)


def _abs_extreme_hist(h: np.ndarray, t: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """max over time (axis 0) of |h| and its time."""
    a = np.abs(h)
    k = np.argmax(np.where(np.isfinite(a), a, -np.inf), axis=0)
    val = np.take_along_axis(a, k[None], axis=0)[0]
    tim = np.asarray(t)[k] if t is not None and len(t) >= h.shape[0] else np.full(val.shape, np.nan)
    return val, tim
