"""Deck response figures of a results file (report Figs. 3.9-3.31), PNG at 150 dpi.

Two families:

* time histories at the representative nodes and elements (one figure per quantity, one line per
  node or element): vertical, lateral and torsional displacement (Figs. 3.10-3.12), top-surface
  sigma_xx, sigma_yy, tau_xy (3.16-3.18), bottom-surface ones (3.22-3.24), EMTL (3.28);
* maps over the deck plan drawn to scale (x along the bridge, y across, equal aspect) with the
  support lines, girder lines and representative nodes/elements marked: extreme vertical and
  torsional displacement (3.13-3.14), extreme negative top-surface stresses (3.19-3.21), extreme
  positive bottom-surface stresses (3.25-3.27), extreme EMTL (3.29), hourly damage factor and its
  common logarithm (3.30-3.31), and a plan of the deck with the lanes and the selected
  nodes/elements (3.9, 3.15); and the total tyre force of the selected vehicles.

Every function takes an open :class:`cosim.io.reader.Results` and the PNG path, and returns the path,
or None (with a log message) when the file lacks the datasets it needs; so traffic-only files and
beam models (two node rows) work.  Values are shown in engineering units (mm, mrad, kN, kPa/MPa)
chosen from their magnitude (:func:`cosim.viz.format.engineering_scale`); the axis and colour-bar
labels state them.  Figures are :class:`matplotlib.figure.Figure` objects saved directly: pyplot and
the user's backend are never touched.
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.figure import Figure

from cosim.io import layout as L
from cosim.io.layout import DISPLACEMENT_COMPONENTS, STRESS_COMPONENTS, SURFACES
from cosim.io.reader import Results, finished_meanwhile, opened
from cosim.io.summary import fatigue_summary
from cosim.viz.format import engineering_scale

log = logging.getLogger(__name__)

DPI = 150
TIME_LABEL = "time t [s] (after warm-up)"

_DISP_LABEL = {"vertical": ("vertical displacement w", "m"), "lateral": ("lateral displacement v", "m"),
               "torsional": ("torsional rotation θx", "rad")}
_STRESS_LABEL = {"sigma_xx": "normal stress σxx", "sigma_yy": "normal stress σyy", "tau_xy": "shear stress τxy"}
_STRESS_SHORT = {"sigma_xx": "sxx", "sigma_yy": "syy", "tau_xy": "txy"}


# ----------------------------------------------------------------------------------------------
# structure lines
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StructureLines:
    """Support lines x [m] and girder lines y [m] to draw on deck plans, and where they came from."""

    support_x: np.ndarray
    girder_y: np.ndarray
    source: str


def structure_lines(res: Results) -> StructureLines:
    """Support and girder lines: ``/bridge`` attrs, else the scenario's bridge, else the deck ends.

    The scenario fallback rebuilds the prototype grid (``cosim.bridge.prototype.grid``) or the beam
    spans from the stored scenario text; lines not on the stored grid are dropped.
    """
    gx, gy = res.grid_x, res.grid_y
    sx, gyl = res.support_x, res.girder_y
    if sx is not None or gyl is not None:
        return StructureLines(np.zeros(0) if sx is None else sx, np.zeros(0) if gyl is None else gyl, "attrs")
    if gx is None or gy is None:
        return StructureLines(np.zeros(0), np.zeros(0), "none")
    sx2, gy2 = _lines_from_scenario(res.scenario)
    tol = 1e-6 * max(1.0, float(np.ptp(gx)))
    if sx2 is not None and sx2.size and np.all(np.min(np.abs(sx2[:, None] - gx[None]), axis=1) < tol):
        gy2 = gy2 if gy2 is not None and gy2.size and np.all(
            np.min(np.abs(gy2[:, None] - gy[None]), axis=1) < tol) else np.zeros(0)
        return StructureLines(sx2, gy2, "scenario")
    return StructureLines(np.array([gx[0], gx[-1]]), np.zeros(0), "grid")


def _lines_from_scenario(text: str) -> tuple[np.ndarray | None, np.ndarray | None]:
    try:
        table = tomllib.loads(text).get("bridge", {}) if text else {}
        model = table.get("model", "prototype")
        if model == "beam":
            spans = np.atleast_1d(np.asarray(table.get("spans", [25.0]), float))
            return np.concatenate([[0.0], np.cumsum(spans)]), np.zeros(0)
        if model == "prototype":
            from cosim.bridge.prototype import grid
            from cosim.scenario.model import BridgeConfig
            from cosim.core.schema import build

            cfg = build(BridgeConfig, table, "<scenario in results file>", "bridge")
            gx, gy, cols, rows = grid(cfg.prototype)
            return gx[cols], gy[rows]
    except Exception as exc:  # a fallback only: never fail a figure on it
        log.debug("no structure lines from the scenario: %s", exc)
    return None, None


# ----------------------------------------------------------------------------------------------
# drawing helpers
# ----------------------------------------------------------------------------------------------

def _plan_figure(res: Results, title: str, colorbar: bool = True):
    """Figure, plan axis and colour-bar axis (or None) with the deck plan to scale.

    The colour-bar axis is attached to the plan axis (``make_axes_locatable``), so it is exactly as
    tall as the deck drawn at equal aspect.
    """
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    gx, gy = res.grid_x, res.grid_y
    lx, ly = float(np.ptp(gx)), float(np.ptp(gy))
    aspect = min(max(1.16 * ly / max(lx, 1e-9), 0.08), 1.5)
    fig = Figure(figsize=(11.0, max(2.6, 9.4 * aspect + 1.6)))
    ax = fig.add_subplot(1, 1, 1)
    ax.set_title(title, fontsize=10)
    cax = make_axes_locatable(ax).append_axes("right", size="1.6%", pad=0.12) if colorbar else None
    return fig, ax, cax


def _save(fig: Figure, out: Path) -> Path:
    fig.savefig(out, dpi=DPI, bbox_inches="tight", pad_inches=0.08)
    return out


def decorate_plan(ax, res: Results, lines: StructureLines | None = None, legend: bool = True) -> None:
    """Deck outline, support lines, girder lines, axis labels and equal aspect on a plan axis."""
    gx, gy = res.grid_x, res.grid_y
    lines = lines or structure_lines(res)
    x0, x1, y0, y1 = float(gx[0]), float(gx[-1]), float(gy[0]), float(gy[-1])
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="k", lw=1.0, zorder=4)
    for i, y in enumerate(lines.girder_y):
        ax.axhline(y, color="0.25", lw=0.7, ls="--", zorder=4, label="girder line" if i == 0 else None)
    for i, x in enumerate(lines.support_x):
        ax.axvline(x, color="k", lw=1.6, ls="-.", zorder=4, label="support line" if i == 0 else None)
    if lines.support_x.size >= 2:
        xs = np.sort(lines.support_x)
        for k, (a, b) in enumerate(zip(xs[:-1], xs[1:])):
            ax.annotate(f"span {k + 1}: {b - a:.2f} m", xy=(0.5 * (a + b), y1), xytext=(0, 3),
                        textcoords="offset points", ha="center", va="bottom", fontsize=7, color="0.2")
    ax.set_aspect("equal")
    pad = 0.01 * (x1 - x0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - 0.04 * (y1 - y0) - pad, y1 + 0.12 * (y1 - y0) + pad)
    ax.set_xlabel("x along the bridge [m]")
    ax.set_ylabel("y across [m]")
    if legend:
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            from matplotlib.transforms import offset_copy

            # below the x label: a fixed offset in points, whatever the figure size
            below = offset_copy(ax.transAxes, fig=ax.figure, y=-30, units="points")
            ax.legend(loc="upper left", bbox_to_anchor=(0.0, 0.0), bbox_transform=below, fontsize=7, ncol=6,
                      frameon=False, borderaxespad=0.0)


def mark_nodes(ax, res: Results, ids: np.ndarray, label: bool = True, **style) -> None:
    """Mark deck nodes by id with a marker and its id."""
    ids = np.asarray(ids).astype(int).ravel()
    if ids.size == 0 or res.node_ids is None:
        return
    try:
        xy = res.node_xy(ids)
    except KeyError:
        return
    kw = dict(marker="o", s=28, facecolors="white", edgecolors="k", linewidths=1.0, zorder=6,
              label="representative node")
    kw.update(style)
    ax.scatter(xy[:, 0], xy[:, 1], **kw)
    if label:
        for i, (x, y) in zip(ids, xy):
            ax.annotate(str(i), (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7, zorder=7,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def mark_elements(ax, res: Results, ids: np.ndarray, label: bool = True) -> None:
    """Outline deck elements by id and write their id."""
    ids = np.asarray(ids).astype(int).ravel()
    if ids.size == 0 or res.element_ids is None:
        return
    try:
        en = res.element_nodes[res.element_index(ids)]
        cen = res.element_xy(ids)
    except KeyError:
        return
    xyz = res.node_xyz
    for k, (i, c) in enumerate(zip(ids, cen)):
        corners = xyz[res.node_index(en[k]), :2]
        poly = np.vstack([corners, corners[:1]])
        ax.plot(poly[:, 0], poly[:, 1], color="m", lw=1.3, zorder=6,
                label="representative element" if k == 0 else None)
        if label:
            ax.annotate(str(i), (c[0], c[1]), xytext=(4, -10), textcoords="offset points", fontsize=7,
                        color="m", zorder=7, bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def _cmap_norm(z: np.ndarray):
    """Colour map and limits for a field: one-signed fields sequential (most severe bright), else diverging."""
    from matplotlib.colors import TwoSlopeNorm

    finite = z[np.isfinite(z)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if hi <= lo:  # a uniform field (e.g. torsion of a beam model): one colour, sensible limits
        d = 0.01 * abs(lo) if lo != 0 else 1.0
        return "viridis", lo - d, hi + d, None
    if lo >= 0:
        return "viridis", lo, hi, None
    if hi <= 0:
        return "viridis_r", lo, hi, None
    return "RdBu_r", lo, hi, TwoSlopeNorm(0.0, lo, hi)


def _field_plot(ax, res: Results, values: np.ndarray, where: str, cmap: str | None = None):
    """Filled contours of node values or cells of element values; returns the mappable."""
    from matplotlib.ticker import MaxNLocator

    grid = res.deck_grid()
    auto, lo, hi, norm = _cmap_norm(np.asarray(values, float))
    cmap = cmap or auto
    levels = MaxNLocator(nbins=16).tick_values(lo, hi)
    if where == "nodes":
        if grid is not None:
            z = grid.nodes(values)
            return ax.contourf(grid.grid_x, grid.grid_y, z, levels=levels, cmap=cmap, norm=norm, extend="neither")
        xyz = res.node_xyz
        return ax.tricontourf(xyz[:, 0], xyz[:, 1], values, levels=levels, cmap=cmap, norm=norm)
    if grid is not None and grid.element_index is not None:
        z = grid.elements(values)
        kw = dict(norm=norm) if norm is not None else dict(vmin=lo, vmax=hi)
        return ax.pcolormesh(grid.grid_x, grid.grid_y, z, cmap=cmap, shading="flat", **kw)
    cen = res.element_centres
    return ax.tricontourf(cen[:, 0], cen[:, 1], values, levels=levels, cmap=cmap, norm=norm)


def deck_map(res: Results, values: np.ndarray, where: str, out: Path, title: str, cbar_label: str,
             unit: str = "", mark: str = "nodes", star: tuple[float, float] | None = None,
             scale: bool = True, cmap: str | None = None) -> Path:
    """A filled map of node or element values over the deck plan, to scale, and save it.

    Parameters
    ----------
    res
        The results file.
    values
        (N,) node values or (E,) element values in SI units.
    where
        ``"nodes"`` or ``"elements"``.
    out
        PNG path.
    title, cbar_label
        Figure title and colour-bar quantity (the unit is appended).
    unit
        SI unit of ``values`` (for the engineering scale).
    mark
        Mark the representative ``"nodes"``, ``"elements"`` or ``"both"``.
    star
        (x, y) [m] of a point to mark with a star (e.g. the maximum).
    scale
        Apply :func:`engineering_scale`.
    cmap
        Colour map (default: sequential with the largest magnitude bright for one-signed fields,
        diverging about zero otherwise).
    """
    values = np.asarray(values, float)
    f, u = engineering_scale(values, unit) if scale and unit else (1.0, unit)
    fig, ax, cax = _plan_figure(res, title)
    pm = _field_plot(ax, res, values * f, where, cmap)
    cb = fig.colorbar(pm, cax=cax)
    cb.set_label(f"{cbar_label} [{u}]" if u else cbar_label, fontsize=8)
    cb.ax.tick_params(labelsize=7)
    if mark in ("nodes", "both"):
        mark_nodes(ax, res, _ids(res.history_node_ids))
    if mark in ("elements", "both"):
        mark_elements(ax, res, _ids(res.history_element_ids))
    finite = values[np.isfinite(values)]
    if finite.size and np.ptp(finite) == 0:
        ax.text(0.5, 0.5, f"uniform: {finite[0] * f:.4g} {u} over the whole deck", transform=ax.transAxes,
                ha="center", va="center", fontsize=9, zorder=9, bbox=dict(fc="white", ec="0.5", alpha=0.9))
    if star is not None:
        ax.scatter([star[0]], [star[1]], marker="*", s=140, c="red", edgecolors="k", zorder=8, label="maximum")
    decorate_plan(ax, res)
    return _save(fig, out)


def _ids(a) -> np.ndarray:
    return np.zeros(0, int) if a is None else np.asarray(a).astype(int).ravel()


MAX_HISTORY_LINES = 12
"""Most lines of a history figure (:func:`history_figure`)."""


def _history_figure(t: np.ndarray, y: np.ndarray, labels: list[str], out: Path, title: str, ylabel: str,
                    unit: str) -> Path:
    """:func:`history_figure`, saved to ``out``."""
    history_figure(t, y, labels, title, ylabel, unit).savefig(out, dpi=DPI)
    return out


def history_figure(t: np.ndarray, y: np.ndarray, labels: list[str], title: str, ylabel: str, unit: str) -> Figure:
    """One line per column of ``y`` (nt, k) against ``t`` [s], ``y`` in the SI ``unit``.  Of more than
    :data:`MAX_HISTORY_LINES` columns the figure shows those with the largest peak magnitude, and its title says so
    (1824 node lines and their legend took minutes to draw, and could not be read).  Fewer than two samples (a run
    shorter than one output interval) are drawn as markers, with a note."""
    k_all = y.shape[1]
    if k_all > MAX_HISTORY_LINES:
        with np.errstate(all="ignore"):
            peak = np.nan_to_num(np.nanmax(np.abs(y), axis=0, initial=0.0), nan=0.0)
        keep = np.sort(np.argsort(-peak, kind="stable")[:MAX_HISTORY_LINES])
        y, labels = y[:, keep], [labels[i] for i in keep.tolist()]
        title = f"{title}: the {MAX_HISTORY_LINES} of {k_all} with the largest peaks"
    f, u = engineering_scale(y, unit)
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax = fig.subplots()
    few = t.size < 2  # a run shorter than one output interval: a line of one sample draws nothing
    for k in range(y.shape[1]):
        ax.plot(t, y[:, k] * f, lw=0.8, label=labels[k], marker="o" if few else None)
    if few:
        ax.text(0.5, 0.5, f"{t.size} output sample{'' if t.size == 1 else 's'}: the run is shorter than one "
                "output interval (1 / output.rate); its extremes over every step are in the report",
                ha="center", va="center", transform=ax.transAxes, fontsize=9,
                bbox={"facecolor": "white", "edgecolor": "0.5"})
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(f"{ylabel} [{u}]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.6)
    if t.size:
        ax.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    return fig


def _node_labels(res: Results, ids: np.ndarray) -> list[str]:
    try:
        xy = res.node_xy(ids)
        return [f"node {i} (x = {x:.2f} m, y = {y:.2f} m)" for i, (x, y) in zip(ids, xy)]
    except (KeyError, TypeError, AttributeError):
        return [f"node {i}" for i in ids]


def _element_labels(res: Results, ids: np.ndarray) -> list[str]:
    try:
        xy = res.element_xy(ids)
        return [f"element {i} (x = {x:.2f} m, y = {y:.2f} m)" for i, (x, y) in zip(ids, xy)]
    except (KeyError, TypeError, AttributeError):
        return [f"element {i}" for i in ids]


def _skip(name: str, why: str) -> None:
    log.info("figure %s skipped: %s", name, why)
    return None


# ----------------------------------------------------------------------------------------------
# time histories (Figs. 3.10-3.12, 3.16-3.18, 3.22-3.24, 3.28)
# ----------------------------------------------------------------------------------------------

def displacement_history(res: Results, out: Path, component: str) -> Path | None:
    """Displacement history at the representative nodes: ``component`` vertical | lateral | torsional."""
    d = res.node_displacement
    if d is None or d.shape[0] == 0 or d.shape[1] == 0:
        return _skip(out.name, f"no /{L.NODE_DISPLACEMENT.path}")
    c = DISPLACEMENT_COMPONENTS.index(component)
    ids = _ids(res.history_node_ids)
    label, unit = _DISP_LABEL[component]
    return _history_figure(res.history_time(), d[:, :, c], _node_labels(res, ids), out,
                           f"{label[0].upper() + label[1:]} at the representative deck nodes", label, unit)


NO_STRESS = "deck stresses not computed (a beam without bridge.section_modulus, or a modal file without stresses)"


def stress_history(res: Results, out: Path, surface: str, component: str) -> Path | None:
    """Stress history at the representative elements on the ``surface`` (top | bottom)."""
    if not res.stress_computed:
        return _skip(out.name, NO_STRESS)
    s = res.element_stress
    if s is None or s.shape[0] == 0 or s.shape[1] == 0:
        return _skip(out.name, f"no /{L.ELEMENT_STRESS.path}")
    j, c = SURFACES.index(surface), STRESS_COMPONENTS.index(component)
    ids = _ids(res.history_element_ids)
    q = _STRESS_LABEL[component]
    return _history_figure(res.history_time(), s[:, :, j, c], _element_labels(res, ids), out,
                           f"{q[0].upper() + q[1:]} on the {surface} surface of the representative deck elements",
                           f"{q} ({surface})", "Pa")


def emtl_history(res: Results, out: Path) -> Path | None:
    """Vertical EMTL at the representative nodes (negative downward)."""
    e = res.emtl_nodes
    if e is None or e.shape[0] == 0 or e.shape[1] == 0:
        return _skip(out.name, f"no /{L.EMTL_NODES.path}")
    ids = _ids(res.history_node_ids)
    return _history_figure(res.history_time(), e, _node_labels(res, ids), out,
                           "Vertical equivalent moving traffic load (EMTL) at the representative nodes "
                           "(negative downward)", "vertical EMTL", "N")


def contact_force_history(res: Results, out: Path) -> Path | None:
    """Total vertical tyre force of each selected vehicle (sum over its wheels, + down)."""
    f = res.contact_force
    if f is None or f.ndim != 3 or f.shape[0] == 0 or f.shape[1] == 0:
        return _skip(out.name, f"no /{L.CONTACT_FORCE.path}")
    ids = _ids(res.vehicle_ids)
    absent = np.all(np.isnan(f), axis=2)
    total = np.where(absent, np.nan, np.nansum(f, axis=2))
    cls = {}
    v = res.vehicles
    cid, ccls = L.VEHICLE_TABLE.column("id"), L.VEHICLE_TABLE.column("class")
    if v is not None and ccls in (v.dtype.names or ()):
        cls = {int(i): (c.decode() if isinstance(c, bytes) else str(c)) for i, c in zip(v[cid], v[ccls])}
    labels = [f"vehicle {i}" + (f" ({cls[i]})" if i in cls else "") if i >= 0 else "(none of its class came)"
              for i in ids.tolist()]
    labels += [f"vehicle #{k}" for k in range(len(labels), total.shape[1])]
    return _history_figure(res.history_time(), total, labels, out,
                           "Total vertical tyre force of the selected vehicles (sum over the wheels, + down)",
                           "tyre force", "N")


# ----------------------------------------------------------------------------------------------
# deck maps (Figs. 3.9, 3.13-3.14, 3.19-3.21, 3.25-3.27, 3.29-3.31)
# ----------------------------------------------------------------------------------------------

def _has_deck(res: Results) -> bool:
    return res.grid_x is not None and res.grid_y is not None and res.node_xyz is not None


def deck_plan(res: Results, out: Path) -> Path | None:
    """Plan of the deck: supports, girders, lane centre lines, representative nodes and elements."""
    if not _has_deck(res):
        return _skip(out.name, "no deck in the file")
    fig, ax, _ = _plan_figure(res, "Deck plan: support lines, girder lines, lanes, representative nodes and elements",
                              colorbar=False)
    xyz = res.node_xyz
    ax.scatter(xyz[:, 0], xyz[:, 1], s=1.5, c="0.6", zorder=2, label="deck node")
    traj = res.trajectories_head()
    ta = res.traffic_attrs
    clane, cy = L.TRAJECTORIES.column("lane"), L.TRAJECTORIES.column("y")
    if traj is not None and len(traj) and clane in (traj.dtype.names or ()):
        for lane in np.unique(traj[clane]).tolist():
            y = float(np.median(traj[cy][traj[clane] == lane]))
            ax.axhline(y, color="tab:orange", lw=1.0, ls=":", zorder=3,
                       label="lane centre line (traffic)" if lane == 0 else None)
            ax.annotate(f"lane {lane}", (res.grid_x[-1], y), xytext=(-3, 2), textcoords="offset points",
                        ha="right", fontsize=7, color="tab:orange")
    elif ta.get(L.TRAFFIC.key("lanes")):
        log.info("deck plan: no trajectories, lanes not drawn")
    mark_nodes(ax, res, _ids(res.history_node_ids))
    mark_elements(ax, res, _ids(res.history_element_ids))
    pts = res.point_xy
    if pts is not None and pts.size:
        ax.scatter(pts[:, 0], pts[:, 1], marker="x", c="tab:blue", s=30, zorder=6, label="output point")
    decorate_plan(ax, res)
    return _save(fig, out)


def extreme_displacement_map(res: Results, out: Path, component: str) -> Path | None:
    """Extreme displacement over the deck: vertical = most negative (deflection), torsional = max |θx|."""
    lo, hi = res.envelope(L.DISPLACEMENT_MIN.name), res.envelope(L.DISPLACEMENT_MAX.name)
    if lo is None or hi is None or not _has_deck(res):
        return _skip(out.name, "no displacement envelopes")
    c = DISPLACEMENT_COMPONENTS.index(component)
    label, unit = _DISP_LABEL[component]
    if component == "vertical":
        v = lo[:, c]
        title, cb = "Extreme (minimum) vertical displacement over the deck", "minimum w"
    else:
        v = np.maximum(np.abs(lo[:, c]), np.abs(hi[:, c]))
        title, cb = f"Extreme absolute {label} over the deck", f"max |{label.split()[-1]}|"
    return deck_map(res, v, "nodes", out, title, cb, unit)


def extreme_stress_map(res: Results, out: Path, surface: str, component: str) -> Path | None:
    """Extreme negative stress on the top surface, extreme positive on the bottom (element values)."""
    if not res.stress_computed:
        return _skip(out.name, NO_STRESS)
    lo, hi = res.envelope(L.STRESS_MIN.name), res.envelope(L.STRESS_MAX.name)
    if lo is None or hi is None or not _has_deck(res) or res.element_nodes is None:
        return _skip(out.name, "no stress envelopes")
    j, c = SURFACES.index(surface), STRESS_COMPONENTS.index(component)
    q = _STRESS_LABEL[component]
    if surface == "top":
        v, which = lo[:, j, c], "negative (minimum)"
    else:
        v, which = hi[:, j, c], "positive (maximum)"
    return deck_map(res, v, "elements", out, f"Extreme {which} {q} on the {surface} surface of the deck",
                    f"{'min' if surface == 'top' else 'max'} {q.split()[-1]} ({surface})", "Pa", mark="elements")


def extreme_emtl_map(res: Results, out: Path) -> Path | None:
    """Extreme (most negative, downward) vertical EMTL over the deck."""
    e = res.envelope(L.EMTL_MIN.name)
    if e is None or not _has_deck(res):
        return _skip(out.name, f"no /{L.EMTL_MIN.path}")
    return deck_map(res, e, "nodes", out, "Extreme vertical EMTL over the deck (minimum; negative downward)",
                    "minimum EMTL", "N")


def damage_map(res: Results, out: Path, log10: bool = False, decades: float = 8.0) -> Path | None:
    """Hourly fatigue damage factor gamma_0 over the deck, or its common logarithm.

    The logarithmic map shows ``decades`` decades below the maximum; nodes with zero damage are
    drawn at the lower limit.
    """
    d = res.damage_per_hour
    if d is None or not _has_deck(res) or d.size != res.node_xyz.shape[0]:
        return _skip(out.name, f"no /{L.DAMAGE_PER_HOUR.path} on the deck nodes")
    d = np.asarray(d, float)
    fs = fatigue_summary(res) or {}
    star = (fs["max_damage_x"], fs["max_damage_y"]) if "max_damage_x" in fs else None
    counting = res.fatigue_attrs.get(L.FATIGUE.key("counting"), "")
    suffix = f" ({counting} counting)" if counting else ""
    if not log10:
        return deck_map(res, d, "nodes", out, f"Hourly fatigue damage factor γ0 over the deck{suffix}",
                        "damage per hour γ0", "1/h", scale=False, star=star)
    pos = d[np.isfinite(d) & (d > 0)]
    if pos.size == 0:
        return _skip(out.name, "no positive damage")
    floor = np.log10(pos.max()) - decades
    v = np.log10(np.where(d > 0, d, 10.0 ** floor))
    v = np.maximum(v, floor)
    return deck_map(res, v, "nodes", out, f"Common logarithm of the hourly fatigue damage factor{suffix}",
                    "log10(γ0 per hour)", "", scale=False, star=star, cmap="viridis")


# ----------------------------------------------------------------------------------------------
# all deck figures
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FigureSpec:
    """One deck figure: file name, report section, caption and how to draw it."""

    name: str
    section: str
    caption: str
    draw: Callable[[Results, Path], Path | None]


def _specs() -> list[FigureSpec]:
    s: list[FigureSpec] = [FigureSpec("deck_plan.png", "deck", "Deck plan with supports, girders, lanes and the "
                                      "representative nodes and elements (report Figs. 3.9, 3.15).", deck_plan)]
    for k, c in enumerate(DISPLACEMENT_COMPONENTS):
        s.append(FigureSpec(f"disp_{c}_history.png", "displacement",
                            f"{_DISP_LABEL[c][0][0].upper() + _DISP_LABEL[c][0][1:]} at the representative nodes "
                            f"(report Fig. 3.{10 + k}).", lambda r, o, c=c: displacement_history(r, o, c)))
    s.append(FigureSpec("deck_extreme_vertical.png", "displacement",
                        "Extreme (minimum) vertical displacement over the deck (report Fig. 3.13).",
                        lambda r, o: extreme_displacement_map(r, o, "vertical")))
    s.append(FigureSpec("deck_extreme_torsional.png", "displacement",
                        "Extreme absolute torsional rotation over the deck (report Fig. 3.14).",
                        lambda r, o: extreme_displacement_map(r, o, "torsional")))
    for surf, fig_h, fig_m, which in (("top", 16, 19, "negative"), ("bottom", 22, 25, "positive")):
        for k, c in enumerate(STRESS_COMPONENTS):
            s.append(FigureSpec(f"stress_{surf}_{_STRESS_SHORT[c]}_history.png", "stress",
                                f"{_STRESS_LABEL[c][0].upper() + _STRESS_LABEL[c][1:]} on the {surf} surface of the "
                                f"representative elements (report Fig. 3.{fig_h + k}).",
                                lambda r, o, surf=surf, c=c: stress_history(r, o, surf, c)))
        for k, c in enumerate(STRESS_COMPONENTS):
            s.append(FigureSpec(f"deck_{surf}_{'min' if surf == 'top' else 'max'}_{_STRESS_SHORT[c]}.png", "stress",
                                f"Extreme {which} {_STRESS_LABEL[c]} on the {surf} surface (report Fig. "
                                f"3.{fig_m + k}).", lambda r, o, surf=surf, c=c: extreme_stress_map(r, o, surf, c)))
    s.append(FigureSpec("emtl_history.png", "emtl", "Vertical EMTL at the representative nodes (report Fig. 3.28).",
                        emtl_history))
    s.append(FigureSpec("deck_emtl_min.png", "emtl", "Extreme vertical EMTL over the deck (report Fig. 3.29).",
                        extreme_emtl_map))
    s.append(FigureSpec("vehicle_contact_force.png", "vehicles", "Total vertical tyre force of the selected vehicles; "
                        "its ratio to the static weight is the dynamic amplification.", contact_force_history))
    s.append(FigureSpec("deck_damage.png", "fatigue", "Hourly fatigue damage factor over the deck "
                        "(report Fig. 3.30).", lambda r, o: damage_map(r, o, log10=False)))
    s.append(FigureSpec("deck_damage_log10.png", "fatigue", "Common logarithm of the hourly fatigue damage factor "
                        "(report Fig. 3.31).", lambda r, o: damage_map(r, o, log10=True)))
    return s


FIGURES: list[FigureSpec] = _specs()
"""Every deck figure in report order."""


def deck_figures(results: str | Path | Results, out_dir: str | Path) -> list[Path]:
    """Write every deck figure the file (a path or an open :class:`Results`) has data for into ``out_dir``;
    returns the files written.

    A figure that fails is logged with its traceback and skipped, so one bad dataset never costs
    the other figures.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    with opened(results) as res:
        for spec in FIGURES:
            try:
                p = spec.draw(res, out_dir / spec.name)
            except Exception:
                if finished_meanwhile(res.path):
                    raise  # not this figure's fault: the run closed the partial file (cosim.viz.report retries)
                log.exception("figure %s failed", spec.name)
                p = None
            if p is not None:
                files.append(p)
    log.info("deck figures: %d written to %s", len(files), out_dir)
    return files
