"""HDF5 file of a residual influence (:class:`cosim.bridge.residual.ResidualInfluence`), kept next to the mode cache.

Format (``format = "cosim-residual"``, ``format_version = 1``)::

    /          attrs: format, format_version, version (of the computation), radius [m] (inf: none),
                      n_modes, n_nodes, n_elements, cutoff_error_displacement, cutoff_error_stress,
                      and the provenance attributes (modes_key, build_seconds, ...)
    /ptr   (E + 1,)   int64, rows of element e: ptr[e]:ptr[e + 1]
    /rows  (nnz,)     int64 output rows (node rows 3 n + c, then element rows 3 N + 6 e + 3 s + c)
    /H     (nnz, 12)  residual per unit tyre force (+ down) per ACM term [m, rad or Pa per N]

and of a low-rank far field (:class:`cosim.bridge.residual_lowrank.ResidualLowRank`;
``format = "cosim-residual-lowrank"``, ``format_version = 1``)::

    /        attrs: format, format_version, version (of the computation), radius [m], n_modes,
                    and the provenance attributes (modes_key, oversample, power, seed, build_seconds, ...)
    /U      (R, r)      float64 output rows per unit quasi-static coordinate [m, rad or Pa]
    /W      (E, 12, r)  float64 quasi-static coordinates per unit tyre force (+ down) per ACM term [1/N]
    /sigma  (r,)        singular values of the scaled far operator [-]
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import h5py

from cosim.bridge.residual import RESIDUAL_VERSION, ResidualInfluence
from cosim.bridge.residual_lowrank import LOWRANK_VERSION, ResidualLowRank

FORMAT = "cosim-residual"
FORMAT_VERSION = 1
LOWRANK_FORMAT = "cosim-residual-lowrank"
LOWRANK_FORMAT_VERSION = 1


def _write_atomic(path: str | Path, attrs: dict, extra_attrs: dict, datasets: dict) -> Path:
    """Write an HDF5 file of root attributes and ``{name: (array, units)}`` datasets (contiguous, uncompressed)
    atomically: a temporary file renamed when complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with h5py.File(tmp, "w") as f:
        f.attrs.update(attrs)
        for k, v in extra_attrs.items():
            f.attrs[k] = v
        for name, (data, units) in datasets.items():
            f.create_dataset(name, data=data).attrs["units"] = units
    os.replace(tmp, path)
    return path


def _read_checked(path: Path, fmt: str, version: str, what: str, names: tuple[str, ...]) -> tuple[dict, list]:
    """Root attributes (plain values, without the format keys) and the datasets ``names`` of a file of format
    ``fmt`` and computation ``version``; ValueError for another format or an older computation."""
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != fmt:
            raise ValueError(f"{path}: not a cosim {what} file (format = {f.attrs.get('format')!r})")
        if f.attrs.get("version") != version:
            raise ValueError(f"{path}: {what} version {f.attrs.get('version')!r}, expected {version!r}")
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()}
        data = [f[n][()] for n in names]
    for k in ("format", "format_version"):
        attrs.pop(k, None)
    return attrs, data


def write_residual(res: ResidualInfluence, path: str | Path) -> Path:
    """Write ``res`` to ``path`` (atomically: a temporary file renamed when complete).

    Contiguous and uncompressed: gzip saved 12 % of the prototype's 56 MB and made every run read it in 0.43 s
    instead of 0.02 s (2.6 GB with ``correction_radius = inf``: 35 s); any layout reads alike."""
    return _write_atomic(path, dict(format=FORMAT, format_version=FORMAT_VERSION, radius=float(res.radius),
                                    n_modes=res.n_modes, n_nodes=res.n_nodes, n_elements=res.n_elements,
                                    cutoff_error_displacement=float(res.cutoff_error.get("displacement", 0.0)),
                                    cutoff_error_stress=float(res.cutoff_error.get("stress", 0.0))),
                         res.attrs, {"ptr": (res.ptr, "1"), "rows": (res.rows, "1"),
                                     "H": (res.H, "m, rad or Pa per N of tyre force")})


def read_residual(path: str | Path) -> ResidualInfluence:
    """Read a residual file; raises ValueError for another format or an older computation."""
    attrs, (ptr, rows, H) = _read_checked(Path(path), FORMAT, RESIDUAL_VERSION, "residual", ("ptr", "rows", "H"))
    radius = float(attrs.pop("radius"))
    err = {"displacement": float(attrs.pop("cutoff_error_displacement")),
           "stress": float(attrs.pop("cutoff_error_stress"))}
    return ResidualInfluence(ptr=ptr, rows=rows, H=H, n_nodes=int(attrs.pop("n_nodes")),
                             n_elements=int(attrs.pop("n_elements")), radius=radius, n_modes=int(attrs.pop("n_modes")),
                             cutoff_error={} if not math.isfinite(radius) else err, attrs=attrs)


def write_lowrank(low: ResidualLowRank, path: str | Path) -> Path:
    """Write ``low`` to ``path`` (atomically: a temporary file renamed when complete)."""
    return _write_atomic(path, dict(format=LOWRANK_FORMAT, format_version=LOWRANK_FORMAT_VERSION,
                                    radius=float(low.radius), n_modes=low.n_modes), low.attrs,
                         {"U": (low.U, "m, rad or Pa per unit coordinate"), "W": (low.W, "1/N"),
                          "sigma": (low.sigma, "1")})


def read_lowrank(path: str | Path) -> ResidualLowRank:
    """Read a low-rank file; raises ValueError for another format or an older computation."""
    attrs, (U, W, sigma) = _read_checked(Path(path), LOWRANK_FORMAT, LOWRANK_VERSION, "low-rank residual",
                                         ("U", "W", "sigma"))
    return ResidualLowRank(U=U, W=W, sigma=sigma, radius=float(attrs.pop("radius")), n_modes=int(attrs.pop("n_modes")),
                           attrs=attrs)
