"""Reading a results file back (results file format version 1, :mod:`cosim.io.layout`).

:class:`Results` opens a file written by ``cosim run`` or ``cosim traffic`` read-only and gives the
datasets of the layout as numpy arrays (``None`` when a dataset is absent, so traffic-only files,
beam models and the partial files of failed runs can all be read), lookup of deck nodes and elements
by their report ids and the structured deck grid.  Every dataset and attribute name it uses comes
from :mod:`cosim.io.layout`.  Condensed results (extremes, fatigue, a summary) are functions of a
:class:`Results` in :mod:`cosim.io.summary`.

Example
-------
>>> with Results("results/prototype.h5") as r:          # doctest: +SKIP
...     w = r.node_history(1102)[:, 0]                   # vertical displacement [m]
...     grid = r.deck_grid()
...     wmin = grid.nodes(r.envelope("displacement_min")[:, 0])   # (ny, nx) [m]
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cosim.io import layout as L
from cosim.io.layout import (
    DISPLACEMENT_COMPONENTS,
    DISPLACEMENT_UNITS,
    STRESS_COMPONENTS,
    SURFACES,
    Dataset,
    Group,
)

__all__ = ["DISPLACEMENT_COMPONENTS", "DISPLACEMENT_UNITS", "STRESS_COMPONENTS", "SURFACES", "DeckGrid", "Results"]

log = logging.getLogger(__name__)

_ROOT = L.ROOT.key  # root attribute names, checked against the layout


def _plain(v: Any) -> Any:
    """An HDF5 attribute value as a plain Python value (str, int, float, bool, list)."""
    if isinstance(v, bytes):
        return v.decode(errors="replace")
    if isinstance(v, np.ndarray):
        if v.dtype.kind in "SO":
            return [x.decode(errors="replace") if isinstance(x, bytes) else str(x) for x in v.ravel()]
        return v.tolist()
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _strings(a: np.ndarray | None) -> list[str]:
    if a is None:
        return []
    return [x.decode(errors="replace") if isinstance(x, bytes) else str(x) for x in np.asarray(a).ravel()]


@dataclass(frozen=True, eq=False)
class DeckGrid:
    """The structured deck grid: node columns at ``grid_x``, rows at ``grid_y``.

    Attributes
    ----------
    grid_x
        (nx,) node column coordinates [m], increasing.
    grid_y
        (ny,) node row coordinates [m], increasing.
    node_index
        (ny, nx) index into the deck node arrays (``/bridge/deck/node_ids`` order) of the node at each
        grid position.
    element_index
        (ny - 1, nx - 1) index into the deck element arrays of the element of each grid cell, or None
        when the elements do not fill the grid.
    """

    grid_x: np.ndarray
    grid_y: np.ndarray
    node_index: np.ndarray
    element_index: np.ndarray | None

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx)."""
        return (self.grid_y.size, self.grid_x.size)

    def nodes(self, values: np.ndarray) -> np.ndarray:
        """Node values (N, ...) arranged on the grid: (ny, nx, ...)."""
        return np.asarray(values)[self.node_index]

    def elements(self, values: np.ndarray) -> np.ndarray:
        """Element values (E, ...) arranged on the grid cells: (ny - 1, nx - 1, ...)."""
        if self.element_index is None:
            raise ValueError("the deck elements do not fill the structured grid")
        return np.asarray(values)[self.element_index]


class Results:
    """A results file opened read-only.

    Parameters
    ----------
    path
        The HDF5 results file (complete or partial).

    Raises
    ------
    FileNotFoundError
        "results file not found: PATH" when there is no such file.

    Notes
    -----
    The file stays open until :meth:`close` (or the end of a ``with`` block).  Dataset properties
    return numpy arrays read on access, or None when the dataset is not in the file.  In a partial
    file the time histories may have been flushed to different lengths; :meth:`history_length`
    gives the common length and the history accessors trim to it.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"results file not found: {self.path}")
        self.h5, self.killed = open_results_file(self.path)
        self._grid: DeckGrid | None | bool = False  # False: not computed yet
        self._node_pos: dict[int, int] | None = None
        self._elem_pos: dict[int, int] | None = None

    # -- file handling -------------------------------------------------------------------------
    @property
    def status(self) -> str:
        """"complete", "interrupted" (stopped by Ctrl-C or SIGTERM, recorded in :attr:`error`; with a
        checkpoint ``cosim run --resume`` continues it), "failed" (the run stopped with an error, recorded in
        :attr:`error`), "killed" (the process was killed: the data up to its last flush) or "incomplete" (still
        being written, or stopped before its end without a record of why)."""
        if self.complete:
            return "complete"
        if self.error:
            return "interrupted" if self.error.startswith(("Interrupted", "KeyboardInterrupt")) else "failed"
        return "killed" if self.killed else "incomplete"

    def close(self) -> None:
        """Close the file."""
        self.h5.close()

    def __enter__(self) -> "Results":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Results({str(self.path)!r}, complete={self.complete})"

    def has(self, name: Dataset | Group | str) -> bool:
        """Whether a dataset or group (a layout spec or a path such as ``"envelopes/emtl_min"``) is in
        the file.  In an incomplete file an end-of-run dataset that was created but never written
        (:meth:`cosim.io.writer.ResultsWriter.declare`) does not count."""
        name = _path(name)
        if name not in self.h5:
            return False
        obj = self.h5[name]
        return not (isinstance(obj, h5py.Dataset) and self._unwritten(obj))

    def get(self, name: Dataset | str) -> np.ndarray | None:
        """The whole dataset (a layout spec or a path) as an array, or None if absent (or, in an
        incomplete file, created but never written)."""
        name = _path(name)
        if name not in self.h5 or not isinstance(self.h5[name], h5py.Dataset):
            return None
        ds = self.h5[name]
        if self._unwritten(ds):
            return None
        return ds[()]

    def _unwritten(self, ds: h5py.Dataset) -> bool:
        """A dataset of an incomplete file that holds nothing yet: declared and never filled (no
        storage allocated), or a growing table with no rows."""
        if self.complete:
            return False
        if ds.maxshape and ds.maxshape[0] is None:
            return ds.shape[0] == 0 and ds.dtype.names is not None
        return ds.chunks is not None and ds.id.get_storage_size() == 0

    def units(self, name: Dataset | str) -> str | dict[str, str] | None:
        """The ``units`` attribute of a dataset (a dict for tables), or None."""
        name = _path(name)
        if name not in self.h5:
            return None
        u = _plain(self.h5[name].attrs.get(L.UNITS))
        if isinstance(u, str) and u.startswith("{"):
            try:
                return json.loads(u)
            except ValueError:
                return u
        return u

    def group_attrs(self, group: Group | str) -> dict[str, Any]:
        """Attributes of a group (a layout spec or a path) as plain values ({} if the group is absent)."""
        group = _path(group)
        if group not in self.h5:
            return {}
        return {k: _plain(v) for k, v in self.h5[group].attrs.items()}

    # -- root attributes -----------------------------------------------------------------------
    @property
    def attrs(self) -> dict[str, Any]:
        """Root attributes as plain Python values."""
        return {k: _plain(v) for k, v in self.h5.attrs.items()}

    @property
    def scenario(self) -> str:
        """The full TOML text of the effective scenario ("" if absent)."""
        return str(self.attrs.get(_ROOT("scenario"), ""))

    @property
    def complete(self) -> bool:
        """True only for a run that finished cleanly."""
        return bool(self.h5.attrs.get(_ROOT("complete"), False))

    @property
    def error(self) -> str | None:
        """Error text of a failed run, or None."""
        e = self.h5.attrs.get(_ROOT("error"))
        return None if e is None else str(_plain(e))

    @property
    def name(self) -> str:
        """Run name (the file stem when absent)."""
        return str(self.attrs.get(_ROOT("name"), self.path.stem))

    @property
    def kind(self) -> str:
        """``"cosim"`` (coupled run) or ``"traffic"`` (traffic only)."""
        return str(self.attrs.get(_ROOT("kind"), "cosim"))

    # -- bridge ----------------------------------------------------------------------------------
    @property
    def bridge_attrs(self) -> dict[str, Any]:
        """Attributes of ``/bridge`` (kind, source, n_modes, optional support_x, girder_y)."""
        return self.group_attrs(L.BRIDGE)

    @property
    def bridge_kind(self) -> str | None:
        """``"plate"`` or ``"beam"`` (None without a bridge)."""
        k = self.bridge_attrs.get(L.BRIDGE.key("kind"))
        return None if k is None else str(k)

    @property
    def stress_computed(self) -> bool:
        """Whether the deck stresses are results (False: a beam without ``bridge.section_modulus`` or a modal file
        without stresses, whose stored stresses are 0 Pa).  Files written before the attribute: True."""
        return bool(self.bridge_attrs.get(L.BRIDGE.key("stress_computed"), True))

    @property
    def frequencies(self) -> np.ndarray | None:
        """Modal frequencies (m,) [Hz]."""
        return self.get(L.FREQUENCIES)

    @property
    def damping(self) -> np.ndarray | None:
        """Modal damping ratios (m,) [-]."""
        return self.get(L.DAMPING)

    @property
    def participation(self) -> np.ndarray | None:
        """Participation factors (m, 6) Ux Uy Uz [kg^0.5] Rx Ry Rz [kg^0.5 m]."""
        return self.get(L.PARTICIPATION)

    @property
    def mode_kind(self) -> list[str] | None:
        """Kind of every mode (longitudinal, lateral, vertical, torsional, transverse)."""
        a = self.get(L.MODE_KIND)
        return None if a is None else _strings(a)

    @property
    def node_ids(self) -> np.ndarray | None:
        """All deck node ids (N,)."""
        return self.get(L.NODE_IDS)

    @property
    def node_xyz(self) -> np.ndarray | None:
        """Deck node coordinates (N, 3) [m]."""
        return self.get(L.NODE_XYZ)

    @property
    def element_ids(self) -> np.ndarray | None:
        """All deck element ids (E,)."""
        return self.get(L.ELEMENT_IDS)

    @property
    def element_nodes(self) -> np.ndarray | None:
        """Deck element node ids (E, 4)."""
        return self.get(L.ELEMENT_NODES)

    @property
    def grid_x(self) -> np.ndarray | None:
        """Node column coordinates (nx,) [m]."""
        return self.get(L.GRID_X)

    @property
    def grid_y(self) -> np.ndarray | None:
        """Node row coordinates (ny,) [m]."""
        return self.get(L.GRID_Y)

    @property
    def support_x(self) -> np.ndarray | None:
        """x of the support lines [m] (``/bridge`` attribute), or None."""
        v = self.bridge_attrs.get(L.BRIDGE.key("support_x"))
        return None if v is None else np.atleast_1d(np.asarray(v, float))

    @property
    def girder_y(self) -> np.ndarray | None:
        """y of the girder lines [m] (``/bridge`` attribute), or None."""
        v = self.bridge_attrs.get(L.BRIDGE.key("girder_y"))
        return None if v is None else np.atleast_1d(np.asarray(v, float))

    @property
    def element_centres(self) -> np.ndarray | None:
        """Element centre coordinates (E, 2) [m] (mean of the corner nodes)."""
        en, xyz = self.element_nodes, self.node_xyz
        if en is None or xyz is None:
            return None
        return xyz[self.node_index(en.ravel()), :2].reshape(en.shape[0], en.shape[1], 2).mean(axis=1)

    # -- lookup by id ------------------------------------------------------------------------------
    def node_index(self, ids: Any) -> np.ndarray:
        """0-based indices into the deck node arrays of node ids; KeyError for unknown ids."""
        if self._node_pos is None:
            nid = self.node_ids
            self._node_pos = {} if nid is None else {int(v): i for i, v in enumerate(nid.tolist())}
        return _lookup(self._node_pos, ids, "deck node")

    def element_index(self, ids: Any) -> np.ndarray:
        """0-based indices into the deck element arrays of element ids; KeyError for unknown ids."""
        if self._elem_pos is None:
            eid = self.element_ids
            self._elem_pos = {} if eid is None else {int(v): i for i, v in enumerate(eid.tolist())}
        return _lookup(self._elem_pos, ids, "deck element")

    def node_xy(self, ids: Any) -> np.ndarray:
        """(k, 2) plan coordinates [m] of deck nodes."""
        return self.node_xyz[self.node_index(ids), :2]

    def element_xy(self, ids: Any) -> np.ndarray:
        """(k, 2) centre coordinates [m] of deck elements."""
        return self.element_centres[self.element_index(ids)]

    # -- the deck grid -------------------------------------------------------------------------
    def deck_grid(self) -> DeckGrid | None:
        """The structured (ny, nx) arrangement of the deck nodes and elements, or None.

        Nodes are placed by their coordinates (``node_xyz``) on ``grid_x`` x ``grid_y``; None when the
        file has no deck or N != nx ny or a node is off the grid.
        """
        if self._grid is not False:
            return self._grid  # type: ignore[return-value]
        self._grid = _make_grid(self.grid_x, self.grid_y, self.node_xyz, self.element_nodes, self)
        return self._grid

    # -- time histories ------------------------------------------------------------------------------
    @property
    def time(self) -> np.ndarray | None:
        """Output times (nt,) [s] (0 at the end of the warm-up)."""
        return self.get(L.TIME)

    @property
    def modal_q(self) -> np.ndarray | None:
        """Modal coordinates (nt, m)."""
        return self.get(L.MODAL_Q)

    @property
    def history_node_ids(self) -> np.ndarray | None:
        """Ids of the nodes with full histories (``/nodes/ids``)."""
        return self.get(L.HISTORY_NODE_IDS)

    @property
    def node_displacement(self) -> np.ndarray | None:
        """(nt, n, 3) vertical [m], lateral [m], torsional [rad] at ``history_node_ids``."""
        return self._trimmed(L.NODE_DISPLACEMENT)

    @property
    def point_xy(self) -> np.ndarray | None:
        """(p, 2) [m] of the interpolated deck points."""
        return self.get(L.POINT_XY)

    @property
    def point_displacement(self) -> np.ndarray | None:
        """(nt, p, 3) at ``point_xy``."""
        return self._trimmed(L.POINT_DISPLACEMENT)

    @property
    def history_element_ids(self) -> np.ndarray | None:
        """Ids of the elements with full stress histories (``/elements/ids``)."""
        return self.get(L.HISTORY_ELEMENT_IDS)

    @property
    def element_stress(self) -> np.ndarray | None:
        """(nt, e, 2, 3) [Pa]: surface (top, bottom) x (sigma_xx, sigma_yy, tau_xy)."""
        return self._trimmed(L.ELEMENT_STRESS)

    @property
    def emtl_nodes(self) -> np.ndarray | None:
        """(nt, n) EMTL at ``history_node_ids`` [N], negative downward."""
        return self._trimmed(L.EMTL_NODES)

    @property
    def contact_force(self) -> np.ndarray | None:
        """(nt, nv_sel, n_wheels) vertical tyre forces [N] (+ down, NaN absent)."""
        return self._trimmed(L.CONTACT_FORCE)

    @property
    def vehicle_ids(self) -> np.ndarray | None:
        """Ids of the vehicles with stored contact forces."""
        return self.get(L.VEHICLE_IDS)

    def history_length(self) -> int:
        """Number of output samples common to ``/time`` and every stored history."""
        names = [d.path for d in L.HISTORIES]
        lens = [self.h5[n].shape[0] for n in names if n in self.h5 and self.h5[n].ndim >= 1]
        return min(lens) if lens else 0

    def history_time(self) -> np.ndarray | None:
        """``/time`` trimmed to :meth:`history_length` [s]."""
        t = self.time
        return None if t is None else t[: self.history_length()]

    def _trimmed(self, spec: Dataset) -> np.ndarray | None:
        if spec.path not in self.h5:
            return None
        ds = self.h5[spec.path]
        return ds[: self.history_length()] if L.TIME.path in self.h5 else ds[()]

    def node_history(self, node_id: int) -> np.ndarray:
        """(nt, 3) displacement history of one node with a stored history; KeyError otherwise."""
        i = _lookup({int(v): k for k, v in enumerate(_ids(self.history_node_ids))}, [node_id], "history node")[0]
        return self.h5[L.NODE_DISPLACEMENT.path][: self.history_length(), i, :]

    def element_history(self, element_id: int) -> np.ndarray:
        """(nt, 2, 3) stress history [Pa] of one element with a stored history; KeyError otherwise."""
        i = _lookup({int(v): k for k, v in enumerate(_ids(self.history_element_ids))}, [element_id],
                    "history element")[0]
        return self.h5[L.ELEMENT_STRESS.path][: self.history_length(), i]

    # -- envelopes, EMTL, fatigue ------------------------------------------------------------------
    def envelope(self, name: str) -> np.ndarray | None:
        """``/envelopes/<name>`` (displacement_min, stress_max_time, emtl_min, ...), or None (also for a
        name the layout does not declare)."""
        spec = L.ENVELOPES_BY_NAME.get(name)
        return None if spec is None else self.get(spec)

    @property
    def damage_per_hour(self) -> np.ndarray | None:
        """Hourly fatigue damage factor gamma_0 at every deck node (N,) [1/h] (report Eq. 18)."""
        return self.get(L.DAMAGE_PER_HOUR)

    @property
    def life_years(self) -> np.ndarray | None:
        """Fatigue life at every deck node (N,) [years] (report Eq. 20)."""
        return self.get(L.LIFE_YEARS)

    def damage_per_hour_counting(self, counting: str) -> np.ndarray | None:
        """Hourly damage factor (N,) [1/h] with the cycle counting ``"passage"`` or ``"rainflow"``, or None."""
        return self.get(L.damage_per_hour_of(counting)) if counting in L.COUNTINGS else None

    @property
    def fatigue_attrs(self) -> dict[str, Any]:
        """Attributes of ``/fatigue`` (P_f0, V_ps [N], C1, C2, t0 [s], strength, counting, P0 [N])."""
        return self.group_attrs(L.FATIGUE)

    # -- traffic ---------------------------------------------------------------------------------
    @property
    def traffic_attrs(self) -> dict[str, Any]:
        """Attributes of ``/traffic`` (lanes, bridge, measured_mean_speed, ...)."""
        return self.group_attrs(L.TRAFFIC)

    @property
    def traffic_time(self) -> np.ndarray | None:
        """Traffic recording times (nt_traffic,) [s]."""
        return self.get(L.TRAFFIC_TIME)

    @property
    def on_bridge(self) -> np.ndarray | None:
        """(nt_traffic, n_classes) vehicles of each class on the bridge."""
        return self.get(L.ON_BRIDGE)

    @property
    def traffic_classes(self) -> list[str]:
        """Vehicle class names (order of ``on_bridge`` columns)."""
        key = L.ON_BRIDGE.key("classes")
        if L.ON_BRIDGE.path in self.h5 and key in self.h5[L.ON_BRIDGE.path].attrs:
            return _strings(np.asarray(self.h5[L.ON_BRIDGE.path].attrs[key]))
        c = self.traffic_attrs.get(L.TRAFFIC.key("classes"))
        return [str(x) for x in c] if isinstance(c, list) else []

    @property
    def bridge_mass(self) -> np.ndarray | None:
        """Mass on the bridge (nt_traffic,) [kg]."""
        return self.get(L.BRIDGE_MASS)

    @property
    def trajectories(self) -> np.ndarray | None:
        """Trajectories table (time, vehicle, x, y, lane, speed) at the traffic step."""
        return self.get(L.TRAJECTORIES)

    def trajectories_head(self, rows: int = 200_000) -> np.ndarray | None:
        """The first ``rows`` rows of the trajectories table (cheap for long runs), or None."""
        if L.TRAJECTORIES.path not in self.h5:
            return None
        return self.h5[L.TRAJECTORIES.path][:rows]

    @property
    def vehicles(self) -> np.ndarray | None:
        """Vehicles table (id, class, source_id, mass, t_enter, t_exit)."""
        return self.get(L.VEHICLE_TABLE)

    @property
    def traffic_fit(self) -> np.ndarray | None:
        """The fit of site traffic to its site data (``/traffic/fit``, :data:`cosim.site.fit.FIT_DTYPE` rows), or None."""
        return self.get(L.TRAFFIC_FIT)

    @property
    def detections(self) -> np.ndarray | None:
        """Crossings of the bridge entrance seen by the virtual detector (``/traffic/detections``), or None."""
        return self.get(L.DETECTIONS)

    @property
    def site_wim(self) -> np.ndarray | None:
        """The WIM records the heavy vehicles of site traffic are compared with (``/traffic/site_wim``), or None."""
        return self.get(L.SITE_WIM)

    def vehicles_by_class(self) -> dict[str, int]:
        """Number of vehicles of each class in the vehicles table ({} if absent)."""
        v = self.vehicles
        col = L.VEHICLE_TABLE.column("class")
        if v is None or col not in (v.dtype.names or ()):
            return {}
        names, counts = np.unique(np.asarray(_strings(v[col]), dtype=object), return_counts=True)
        return {str(n): int(c) for n, c in zip(names, counts)}


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def finished_meanwhile(path: str | Path) -> Path | None:
    """The finished results file of a partial file (``NAME.partial.h5``) that its run closed and renamed to
    ``NAME.h5`` since it was opened, or None.  A reader of the partial file then fails: the run's closing
    rewrites metadata that the reader holds."""
    path = Path(path)
    if not path.name.endswith(".partial.h5") or path.exists():
        return None
    final = path.with_name(path.name[:-len(".partial.h5")] + ".h5")
    return final if final.exists() else None


@contextlib.contextmanager
def opened(results: "str | Path | Results") -> Iterator["Results"]:
    """``results`` as an open :class:`Results`: a path is opened and closed at the end; an open
    :class:`Results` is used as it is and left open (a report and its figures read one open file, which a
    run that finishes meanwhile renames without disturbing the reader)."""
    if isinstance(results, Results):
        yield results
        return
    with Results(results) as res:
        yield res


def open_results_file(path: Path) -> tuple[h5py.File, bool]:
    """Open a results file for reading: ``(file, killed)``.

    A file whose writer was killed while streaming (:mod:`cosim.io.writer`) is still marked open for
    writing and opens only in SWMR read mode; ``killed`` is then True (unless a writer is still
    running: a live run reads the same way).
    """
    try:
        return h5py.File(path, "r"), False
    except OSError as exc:
        if "open for write" not in str(exc) and "already open" not in str(exc):
            raise
    return h5py.File(path, "r", swmr=True), True


def _path(name: Dataset | Group | str) -> str:
    """The HDF5 path of a layout spec (or of a path given as text)."""
    return name.path if isinstance(name, (Dataset, Group)) else name


def _ids(a: np.ndarray | None) -> np.ndarray:
    return np.zeros(0, int) if a is None else np.asarray(a).astype(np.int64).ravel()


def _lookup(pos: dict[int, int], ids: Any, what: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(ids)).astype(np.int64)
    bad = [int(i) for i in arr.ravel() if int(i) not in pos]
    if bad:
        known = sorted(pos)
        listed = ", ".join(str(k) for k in known[:20]) + (", ..." if len(known) > 20 else "")
        raise KeyError(f"unknown {what} ids: {bad[:10]} (this file has {len(known)}: {listed or 'none'})")
    return np.array([pos[int(i)] for i in arr.ravel()], dtype=np.int64).reshape(arr.shape)


def _make_grid(gx: np.ndarray | None, gy: np.ndarray | None, xyz: np.ndarray | None,
               enodes: np.ndarray | None, res: Results) -> DeckGrid | None:
    if gx is None or gy is None or xyz is None or gx.size < 2 or gy.size < 2:
        return None
    nx, ny = gx.size, gy.size
    if xyz.shape[0] != nx * ny:
        log.info("deck nodes (%d) do not fill the %d x %d grid", xyz.shape[0], ny, nx)
        return None
    tol = 1e-6 * max(1.0, float(np.ptp(gx)), float(np.ptp(gy)))
    ci = _nearest(gx, xyz[:, 0])
    ri = _nearest(gy, xyz[:, 1])
    if np.any(np.abs(gx[ci] - xyz[:, 0]) > tol) or np.any(np.abs(gy[ri] - xyz[:, 1]) > tol):
        log.info("deck nodes are not on the grid lines")
        return None
    node_index = np.full((ny, nx), -1, np.int64)
    node_index[ri, ci] = np.arange(xyz.shape[0])
    if np.any(node_index < 0):
        return None
    elem_index = None
    if enodes is not None and enodes.shape[0] == (nx - 1) * (ny - 1):
        try:
            cen = res.element_centres
            mx, my = 0.5 * (gx[1:] + gx[:-1]), 0.5 * (gy[1:] + gy[:-1])
            ei, ej = _nearest(mx, cen[:, 0]), _nearest(my, cen[:, 1])
            if np.all(np.abs(mx[ei] - cen[:, 0]) <= tol) and np.all(np.abs(my[ej] - cen[:, 1]) <= tol):
                e = np.full((ny - 1, nx - 1), -1, np.int64)
                e[ej, ei] = np.arange(cen.shape[0])
                elem_index = e if np.all(e >= 0) else None
        except KeyError:
            elem_index = None
    return DeckGrid(np.asarray(gx, float), np.asarray(gy, float), node_index, elem_index)


def _nearest(grid: np.ndarray, v: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(grid, v), 1, grid.size - 1)
    return np.where(np.abs(grid[i - 1] - v) <= np.abs(grid[i] - v), i - 1, i)


def file_datasets(f: h5py.File) -> dict[str, h5py.Dataset]:
    """Every dataset of an open HDF5 file, by its path inside the file."""
    out: dict[str, h5py.Dataset] = {}
    f.visititems(lambda name, obj: out.__setitem__(name, obj) if isinstance(obj, h5py.Dataset) else None)
    return out


def same_values(a: Any, b: Any) -> bool:
    """Two arrays (or compound tables) of the same shape, dtype and values, NaN equal to NaN: the bit-for-bit
    comparison of results files (resume tests, reference results)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.names:
        return all(same_values(a[n], b[n]) for n in a.dtype.names)
    if a.dtype.kind == "f":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))
