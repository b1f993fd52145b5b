"""The cosim HDF5 modal file: :func:`write_modal` and :func:`read_modal` (``cosim modes --export``,
``bridge.model = "modal-file"``, the mode cache).

This is the only module of :mod:`cosim.bridge` that imports h5py.

HDF5 modal format (``format = "cosim-modes"``, ``format_version = 1``)
-------------------------------------------------------------------------
::

    /                         attrs: format, format_version, kind ("plate" | "beam"), source,
                                     deck_E [Pa], deck_nu, deck_h [m] (plate stress recovery)
    /frequencies   (m,)       Hz, ascending
    /damping       (m,)       damping ratios (optional; the scenario's damping applies on load)
    /deck/grid_x   (nc,)      m, node column coordinates (increasing)
    /deck/grid_y   (nr,)      m, node row coordinates (increasing)
    /deck/node_ids (N,)       report numbering, N = nc * nr, id = row * nc + column + 1
    /deck/node_xyz (N, 3)     m
    /deck/element_ids (E,)    id = strip * (nc - 1) + bay + 1
    /deck/element_nodes (E,4) node ids, counter-clockwise from (-x, -y)
    /deck/support_x (s,)      optional: m, x of the support lines (drawn on plans; the spans of the summary)
    /deck/girder_y  (g,)      optional: m, y of the girder lines
    /shapes        (N, 6, m)  mass-normalised mode shapes at the deck nodes:
                              ux, uy, uz [m], rx = dw/dy, ry = -dw/dx, rz [rad] per unit modal coordinate
    /participation (m, 6)     optional: Gamma = phi^T M r for Ux Uy Uz Rx Ry Rz [kg^0.5, kg^0.5 m]
    /effective_mass (m, 6)    optional: Gamma^2 [kg, kg m^2]
    /total_mass    (6,)       optional: r^T M r [kg, kg m^2]
    /stress        (E,2,3,m)  optional: per-mode element-centre stress (top, bottom) x (sxx, syy, txy) [Pa];
                              recomputed from deck_E, deck_nu, deck_h when absent
    /mode_kind     (m,)       optional: kind of every mode (longitudinal, lateral, vertical, ...)

Every dataset carries a ``units`` attribute.  Rotational participation is about the global origin.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import h5py
import numpy as np

from cosim.bridge.deck import DeckMesh
from cosim.bridge.modal import ModalModel, make_modal_model

__all__ = ["FORMAT", "FORMAT_VERSION", "read_modal", "write_modal"]

FORMAT = "cosim-modes"
"""Value of the root attribute ``format`` of a modal file."""
FORMAT_VERSION = 1
"""Version of the modal file format written (files of a newer version are refused)."""


def write_modal(mm: ModalModel, path: str | Path) -> Path:
    """Write the modes of ``mm`` to ``path`` in the cosim HDF5 modal format (module docstring).

    The file is written under a temporary name and renamed, so a reader never sees half a file.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with h5py.File(tmp, "w") as f:
        f.attrs.update(format=FORMAT, format_version=FORMAT_VERSION, kind=mm.kind, source=mm.source,
                       deck_E=mm.deck_E, deck_nu=mm.deck_nu, deck_h=mm.deck_h)

        def put(name: str, data: np.ndarray, units: str) -> None:
            ds = f.create_dataset(name, data=data, compression="gzip" if np.size(data) > 1000 else None)
            ds.attrs["units"] = units

        put("frequencies", mm.frequencies, "Hz")
        put("damping", mm.damping, "1")
        put("deck/grid_x", mm.mesh.grid_x, "m")
        put("deck/grid_y", mm.mesh.grid_y, "m")
        put("deck/node_ids", mm.mesh.node_ids, "1")
        put("deck/node_xyz", mm.mesh.node_xyz, "m")
        put("deck/element_ids", mm.mesh.element_ids, "1")
        put("deck/element_nodes", mm.mesh.element_nodes, "1")
        if mm.support_x is not None:
            put("deck/support_x", np.asarray(mm.support_x, float), "m")
        if mm.girder_y is not None:
            put("deck/girder_y", np.asarray(mm.girder_y, float), "m")
        put("shapes", mm.shapes, "m, rad per unit modal coordinate (mass-normalised)")
        put("participation", mm.participation, "kg^0.5 (U), kg^0.5 m (R)")
        put("effective_mass", mm.effective_mass, "kg (U), kg m^2 (R)")
        put("total_mass", mm.total_mass, "kg (U), kg m^2 (R)")
        put("stress", mm.stress, "Pa per unit modal coordinate")
        ds = f.create_dataset("mode_kind", data=np.array(mm.mode_kind, dtype=h5py.string_dtype()))
        ds.attrs["units"] = "1"
    os.replace(tmp, path)
    return path


def read_modal(path: str | Path) -> ModalModel:
    """Read a cosim HDF5 modal file (module docstring) into a :class:`~cosim.bridge.modal.ModalModel`.

    The model's ``source`` is ``str(path)``.

    Raises
    ------
    ValueError
        For a file of another format, of a newer format version, or whose node ids do not follow the
        structured numbering.
    """
    path = Path(path)
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != FORMAT:
            raise ValueError(f"{path}: not a cosim modal file (attribute format = {f.attrs.get('format')!r})")
        if int(f.attrs.get("format_version", 0)) > FORMAT_VERSION:
            raise ValueError(f"{path}: modal format version {f.attrs['format_version']} is newer than {FORMAT_VERSION}")
        freq = f["frequencies"][()]
        gx, gy = f["deck/grid_x"][()], f["deck/grid_y"][()]
        mesh = DeckMesh.structured(gx, gy)
        xyz = f["deck/node_xyz"][()]
        mesh = dataclasses.replace(mesh, node_xyz=xyz)
        if "deck/node_ids" in f and not np.array_equal(f["deck/node_ids"][()], mesh.node_ids):
            raise ValueError(f"{path}: deck/node_ids must be row * nc + column + 1 on the structured grid")
        shapes = f["shapes"][()]
        opt = {k: f[k][()] for k in ("damping", "participation", "effective_mass", "total_mass", "stress",
                                     "deck/support_x", "deck/girder_y") if k in f}
        kinds = tuple(s.decode() if isinstance(s, bytes) else str(s) for s in f["mode_kind"][()]) if "mode_kind" in f else None
        attrs = dict(f.attrs)
    return make_modal_model(
        mesh, shapes, freq, damping=opt.get("damping"), kind=str(attrs.get("kind", "plate")),
        participation_=opt.get("participation"), effective_mass=opt.get("effective_mass"),
        total_mass=opt.get("total_mass"), stress=opt.get("stress"), mode_kind=kinds,
        deck_E=float(attrs.get("deck_E", 0.0)), deck_nu=float(attrs.get("deck_nu", 0.0)),
        deck_h=float(attrs.get("deck_h", 0.0)), source=str(path), support_x=opt.get("deck/support_x"),
        girder_y=opt.get("deck/girder_y"),
    )
