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

and of a block low-rank (tiled) residual (:func:`cosim.bridge.residual_tiles.build_tiles`;
``format = "cosim-residual-tiles"``, ``format_version = 1``)::

    /            attrs: format, format_version, version, tile [m], rank, n_modes, n_nodes, n_elements,
                        origin_x, origin_y [m], nx, ny (tiles), and the provenance attributes
    /ptr, /rows, /H     the near field, as a residual file (per element, exact within the tile neighbourhood;
                        H float32)
    /row_tile   (R,)             int64 tile of every output row
    /U          (R, k)           float32 basis row of every output row [m, rad or Pa per unit coordinate]
    /W          (3 N, tiles, k)  float32 coordinates per unit load on every plate DOF [1/N or 1/(N m)]
    /sigma_ratio (tiles,)        sigma_k+1 / sigma_1 of every tile's weighted far block
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import h5py
import numpy as np

from cosim.bridge.residual import RESIDUAL_VERSION, ResidualInfluence
from cosim.bridge.residual_lowrank import LOWRANK_VERSION, ResidualLowRank
from cosim.bridge.residual_tiles import TILES_VERSION, TiledFarField

FORMAT = "cosim-residual"
FORMAT_VERSION = 1
LOWRANK_FORMAT = "cosim-residual-lowrank"
LOWRANK_FORMAT_VERSION = 1
TILES_FORMAT = "cosim-residual-tiles"
TILES_FORMAT_VERSION = 1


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


def write_tiles(near: ResidualInfluence, far: TiledFarField, path: str | Path) -> Path:
    """Write a tiled residual (its near field and far field) to ``path`` (atomically).

    ``H``, ``U`` and ``W`` in float32, the precision the run evaluates them in (half the 0.45 GB of the
    prototype's file in float64, which took 2-5 s to read here): a run from the cache has the bits of a run
    that built them (float64 -> float32 -> float64 -> float32 rounds once)."""
    return _write_atomic(path, dict(format=TILES_FORMAT, format_version=TILES_FORMAT_VERSION, tile=float(far.tile),
                                    rank=int(far.rank), n_modes=far.n_modes, n_nodes=near.n_nodes,
                                    n_elements=near.n_elements, origin_x=float(far.origin[0]),
                                    origin_y=float(far.origin[1]), nx=int(far.shape[0]), ny=int(far.shape[1])),
                         far.attrs,
                         {"ptr": (near.ptr, "1"), "rows": (near.rows, "1"),
                          "H": (near.H.astype(np.float32), "m, rad or Pa per N of tyre force"),
                          "row_tile": (far.row_tile, "1"),
                          "U": (far.U.astype(np.float32), "m, rad or Pa per unit coordinate"),
                          "W": (far.W.astype(np.float32), "1/N or 1/(N m)"),
                          "sigma_ratio": (far.sigma_ratio, "1")})


def read_tiles(path: str | Path) -> tuple[ResidualInfluence, TiledFarField]:
    """Read a tiled residual file: ``(near, far)``; raises ValueError for another format or an older computation."""
    attrs, (ptr, rows, H, row_tile, U, W, ratio) = _read_checked(
        Path(path), TILES_FORMAT, TILES_VERSION, "tiled residual", ("ptr", "rows", "H", "row_tile", "U", "W", "sigma_ratio"))
    tile, rank, n_modes = float(attrs.pop("tile")), int(attrs.pop("rank")), int(attrs.pop("n_modes"))
    origin = np.array([float(attrs.pop("origin_x")), float(attrs.pop("origin_y"))])
    shape = (int(attrs.pop("nx")), int(attrs.pop("ny")))
    near = ResidualInfluence(ptr=ptr, rows=rows, H=H, n_nodes=int(attrs.pop("n_nodes")),
                             n_elements=int(attrs.pop("n_elements")), radius=float("nan"), n_modes=n_modes,
                             cutoff_error={}, attrs=dict(attrs))
    far = TiledFarField(tile=tile, rank=rank, origin=origin, shape=shape, row_tile=row_tile, U=U, W=W,
                        n_modes=n_modes, sigma_ratio=ratio, attrs=attrs)
    return near, far
