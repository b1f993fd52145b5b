"""Streaming HDF5 results writer (results file format version 1, :mod:`cosim.io.layout`).

The file is written under a temporary name ``NAME.partial.h5`` next to the target and renamed to
the target only after a clean finish, with the root attribute ``complete=True``.  A run that fails
keeps the partial file with ``complete=False`` and the error text in the attribute ``error``, so
what was computed is never lost and never mistaken for a finished run.  An existing target is never
overwritten unless asked (``overwrite=True``).

Crash safety
------------
Whatever ends the process (Ctrl-C, a Python error, ``kill -9``, an out-of-memory kill, a lost node),
the partial file opens afterwards with everything up to its last flush.  The writer has three phases:

1. *setup*: every dataset is created here, including the end-of-run arrays, which are declared
   with their shapes (:meth:`ResultsWriter.declare`) and filled at the end;
2. *streaming* (:meth:`ResultsWriter.start_streaming`): the file is switched to HDF5's
   single-writer/multiple-reader mode (SWMR, file format v110), in which the library orders its
   metadata writes so that the file on disk is a valid HDF5 file at every instant; the writer only
   appends rows to existing datasets and writes into declared ones, and :meth:`ResultsWriter.tick`
   flushes everything at most every ``flush_interval`` seconds of wall time (and fsyncs it), so a
   kill loses at most that much.  Attributes set in this phase are kept and written at the end;
3. *closing*: the SWMR file is closed cleanly; the end-of-run attributes (``complete``, the summary,
   the error of a failed run) are then written into a *copy*, which replaces the target (or the
   partial file) by an atomic rename, so a kill while closing leaves the earlier, consistent file.

A file left by a killed process is still marked open for writing; :class:`cosim.io.reader.Results`
opens it in SWMR read mode and reports it as incomplete (``killed``).  A kill during setup (before
any result is computed) may leave an unreadable partial file: it holds nothing that a rerun does
not rebuild.

Every dataset carries a ``units`` attribute; compound tables carry one JSON object mapping column
to unit.  Datasets grow along their first axis in chunks and are compressed, so memory does not
grow with the duration.

The dataset methods take a :class:`cosim.io.layout.Dataset` spec (path, units, dtype and fixed
attributes come from the layout) or, for files outside the results layout (``cosim
compare-traffic``), a path with its units.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cosim import __version__
from cosim.io import layout
from cosim.io.layout import Dataset, Group

log = logging.getLogger(__name__)

FORMAT_VERSION = layout.FORMAT_VERSION
_ROOT = layout.ROOT.key  # root attribute names, checked against the layout


SERIES_BUFFER_BYTES: int = 16 * 2**20
"""Most bytes a growing dataset (:class:`Series`) buffers before it writes them (fewer rows than ``block`` when
its rows are wide: every node and element of the prototype buffered 1024 rows of 83 kB, twice over while
writing them)."""

FLUSH_INTERVAL: float = 10.0
"""Default wall time between flushes of a streaming results file [s] (what a kill may lose)."""


class OutputExistsError(FileExistsError):
    """The results file exists and ``--overwrite`` was not given."""


def partial_path(path: Path) -> Path:
    """Temporary name of a results file while it is being written."""
    name = path.name[:-3] if path.name.endswith(".h5") else path.name
    return path.with_name(f"{name}.partial.h5")


def _resolve(name: Dataset | str, units: str | None, dtype: Any,
             attrs: dict[str, Any] | None) -> tuple[str, str, Any, dict[str, Any]]:
    """(path, units, dtype, attributes) of a dataset given by its layout spec or by a path and units."""
    if isinstance(name, Dataset):
        if units is not None or dtype is not None:
            raise ValueError(f"/{name.path}: units and dtype come from the layout")
        extra = dict(attrs or {})
        for k in extra:
            name.attr(k)  # KeyError for an attribute the layout does not declare
        dtype = np.dtype(name.column_dtype()) if name.columns else np.dtype(name.dtype)
        return name.path, name.units, dtype, {**name.fixed_attrs, **extra}
    if units is None:
        raise ValueError(f"{name}: a dataset outside the layout needs its units")
    return name, units, dtype, dict(attrs or {})


class Series:
    """A dataset that grows along axis 0, written in blocks.

    Parameters
    ----------
    ds
        The resizable h5py dataset.
    block
        Rows buffered in memory before a write.
    """

    def __init__(self, ds: h5py.Dataset, block: int = 1024) -> None:
        self.ds = ds
        self.block = block
        self._buf: list[np.ndarray] = []
        self._n_buf = 0
        self._dtype = ds.dtype  # h5py property look-ups are slow: cache them
        self._ndim = ds.ndim
        self._n_ds = ds.shape[0]

    @property
    def dtype(self) -> np.dtype:
        """Element type of the dataset."""
        return self._dtype

    def append(self, rows: np.ndarray) -> None:
        """Append rows (shape ``(k, *row_shape)`` or a single row)."""
        rows = np.array(rows, dtype=self._dtype)  # a copy: callers may reuse their buffers
        if rows.ndim == self._ndim - 1 or (self._dtype.names and rows.ndim == 0):
            rows = rows[None]
        if len(rows) == 0:
            return
        self._buf.append(rows)
        self._n_buf += len(rows)
        if self._n_buf >= self.block:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows."""
        if not self._buf:
            return
        data = np.concatenate(self._buf, axis=0)
        n0 = self._n_ds
        self.ds.resize(n0 + len(data), axis=0)
        self.ds[n0:] = data
        self._n_ds = n0 + len(data)
        self._buf.clear()
        self._n_buf = 0

    def __len__(self) -> int:
        return self._n_ds + self._n_buf


class ResultsWriter:
    """Writes one results file.

    Parameters
    ----------
    path
        Target file name.
    scenario_text
        Full TOML text of the (effective) scenario, stored as the root attribute ``scenario``.
    attrs
        Further root attributes (``seed``, ``dt``, ...).
    overwrite
        Replace an existing target.

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``overwrite`` is false (raised before anything is written).
    """

    def __init__(self, path: str | Path, scenario_text: str, attrs: dict[str, Any] | None = None,
                 overwrite: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise OutputExistsError(f"{self.path} exists; pass --overwrite to replace it")
        self.tmp = partial_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.tmp.exists():
            log.warning("replacing the partial file of an earlier run: %s", self.tmp)
        self.h5 = h5py.File(self.tmp, "w", libver="latest")  # format v110: needed for SWMR streaming
        self._t0 = time.perf_counter()
        self._series: list[Series] = []
        self._declared: dict[str, h5py.Dataset] = {}
        self._deferred: list[tuple[str, dict[str, Any]]] = []  # attributes set while streaming
        self.streaming = False
        self.flush_interval = FLUSH_INTERVAL
        self.n_flushes = 0
        self._last_flush = time.perf_counter()
        root = self.h5.attrs
        root[_ROOT("format_version")] = FORMAT_VERSION
        root[_ROOT("cosim_version")] = __version__
        root[_ROOT("scenario")] = scenario_text
        root[_ROOT("created")] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        root[_ROOT("complete")] = False
        for k, v in (attrs or {}).items():
            root[k] = v
        self._closed = False

    # -- datasets ----------------------------------------------------------
    def series(self, name: Dataset | str, row_shape: tuple[int, ...], units: str | None = None,
               dtype: Any = None, block: int = 1024, attrs: dict[str, Any] | None = None) -> Series:
        """Create a dataset growing along axis 0 with rows of ``row_shape``.

        Parameters
        ----------
        name
            The layout spec (units, dtype and fixed attributes from it), or a path.
        row_shape
            Shape of one row.
        units, dtype
            Only with a path: the ``units`` attribute and the element type (default float64).
        block
            Rows buffered in memory before a write (fewer when they take more than :data:`SERIES_BUFFER_BYTES`,
            but at least one chunk's).
        attrs
            Further attributes (with a spec: only attributes it declares).
        """
        name, units, dtype, attrs = _resolve(name, units, dtype, attrs)
        self._not_streaming(name)
        dtype = np.float64 if dtype is None else dtype
        row_bytes = max(1, int(np.prod(row_shape)) * np.dtype(dtype).itemsize)
        chunk_rows = max(1, min(block, int(2**20 / row_bytes)))
        block = max(chunk_rows, min(block, SERIES_BUFFER_BYTES // row_bytes))  # wide rows: fewer rows buffered
        # an empty row dimension (no points selected, say) needs an unlimited maxshape to be chunked
        maxshape = (None, *(d if d > 0 else None for d in row_shape))
        chunks = (chunk_rows, *(max(1, d) for d in row_shape))
        ds = self.h5.create_dataset(
            name, shape=(0, *row_shape), maxshape=maxshape, dtype=dtype, chunks=chunks, compression="gzip",
            compression_opts=4, shuffle=True,
        )
        ds.attrs[layout.UNITS] = units
        for k, v in (attrs or {}).items():
            ds.attrs[k] = v
        s = Series(ds, block)
        self._series.append(s)
        return s

    def table(self, name: Dataset | str, columns: list[tuple[str, Any, str]] | None = None,
              block: int = 4096) -> Series:
        """Create a growing compound table: a layout spec with columns, or a path and ``columns``
        ``(name, dtype, unit)``."""
        if isinstance(name, Dataset):
            if columns is not None or not name.columns:
                raise ValueError(f"/{name.path}: a table spec brings its own columns")
            columns = [(c.name, c.dtype, c.units) for c in name.columns]
            name = name.path
        if not columns:
            raise ValueError(f"{name}: a table needs columns")
        self._not_streaming(name)
        dtype = np.dtype([(c, t) for c, t, _ in columns])
        ds = self.h5.create_dataset(
            name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(block,), compression="gzip",
            compression_opts=4, shuffle=True,
        )
        ds.attrs[layout.UNITS] = json.dumps({c: u for c, _, u in columns})
        s = Series(ds, block)
        self._series.append(s)
        return s

    def declare(self, name: Dataset, shape: tuple[int, ...], attrs: dict[str, Any] | None = None) -> None:
        """Create a fixed-shape dataset now (setup) that :meth:`array` fills later, also while streaming.

        Parameters
        ----------
        name
            Its layout spec.
        shape
            Its shape.
        attrs
            Further attributes (only attributes the spec declares).
        """
        path, units, dtype, attrs = _resolve(name, None, None, attrs)
        self._not_streaming(path)
        dtype = np.float64 if dtype is None else dtype
        n = int(np.prod(shape))
        kw = {"compression": "gzip", "compression_opts": 4, "chunks": True} if n > 64 else {}
        if np.issubdtype(np.dtype(dtype), np.floating):  # not yet written (a killed run): NaN, not a plausible 0
            kw["fillvalue"] = np.nan
        ds = self.h5.create_dataset(path, shape=shape, dtype=dtype, **kw)
        ds.attrs[layout.UNITS] = units
        for k, v in attrs.items():
            ds.attrs[k] = v
        self._declared[path] = ds

    def array(self, name: Dataset | str, data: Any, units: str | None = None,
              attrs: dict[str, Any] | None = None) -> h5py.Dataset:
        """Write a whole dataset at once: a layout spec (data converted to its dtype) or a path and its
        ``units``; ``attrs`` as in :meth:`series`.  A dataset :meth:`declare`-d earlier is filled."""
        name, units, dtype, attrs = _resolve(name, units, None, attrs)
        data = np.asarray(data) if dtype is None else np.asarray(data, dtype=dtype)
        if name in self._declared:
            ds = self._declared[name]
            if ds.shape != data.shape:
                raise ValueError(f"/{name}: declared with shape {ds.shape}, written with {data.shape}")
            ds[...] = data
            return ds
        self._not_streaming(name)
        kw = {"compression": "gzip", "compression_opts": 4} if data.size > 64 and data.dtype.kind != "O" else {}
        ds = self.h5.create_dataset(name, data=data, **kw)
        ds.attrs[layout.UNITS] = units
        for k, v in (attrs or {}).items():
            ds.attrs[k] = v
        return ds

    def set_attrs(self, group: Group | str = "/", **attrs: Any) -> None:
        """Set attributes on a group (a layout spec or a path; created if missing).

        While streaming, the attributes are kept and written when the file is closed.
        """
        if isinstance(group, Group):
            group = group.path
        if self.streaming:
            self._deferred.append((group, dict(attrs)))
            return
        self._write_attrs(self.h5, group, attrs)

    @staticmethod
    def _write_attrs(h5: h5py.File, group: str, attrs: dict[str, Any]) -> None:
        g = h5.require_group(group) if group != "/" else h5
        for k, v in attrs.items():
            g.attrs[k] = v

    def _not_streaming(self, name: str) -> None:
        if self.streaming:
            raise RuntimeError(f"/{name}: datasets are created during setup (declare it before "
                               "start_streaming); a streaming results file only grows its datasets")

    def start_streaming(self, flush_interval: float | None = None) -> None:
        """Switch to SWMR streaming (module docstring): from now on a kill loses at most one flush interval.

        Parameters
        ----------
        flush_interval
            Wall time between flushes [s] (default :data:`FLUSH_INTERVAL`).
        """
        if flush_interval is not None:
            if not flush_interval > 0:
                raise ValueError(f"flush interval must be > 0 s, got {flush_interval}")
            self.flush_interval = float(flush_interval)
        self.flush()
        self.h5.swmr_mode = True
        self.streaming = True
        self._last_flush = time.perf_counter()

    def tick(self) -> bool:
        """Flush when the flush interval has passed since the last flush; True when it flushed."""
        if time.perf_counter() - self._last_flush < self.flush_interval:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Write all buffered rows, flush the file and fsync it (a crash keeps what was flushed)."""
        for s in self._series:
            s.flush()
        self.h5.flush()
        try:
            os.fsync(self.h5.id.get_vfd_handle())
        except (OSError, ValueError, TypeError):  # a driver without a descriptor: the OS flushes it
            pass
        self.n_flushes += 1
        self._last_flush = time.perf_counter()

    def rows(self) -> dict[str, int]:
        """Rows written so far of every growing dataset, by path (after :meth:`flush`: all rows)."""
        return {s.ds.name.lstrip("/"): len(s) for s in self._series}

    def load_rows(self, source: Path, rows: dict[str, int], chunk: int = 65536) -> None:
        """Resume (setup phase): make every growing dataset hold the first ``rows[path]`` rows of the same
        dataset of the results file ``source`` of the interrupted run (a killed, still SWMR-flagged file
        is opened in SWMR read mode), dropping what setup appended.

        Raises
        ------
        ValueError
            The growing datasets are not those of ``rows``, or ``src`` holds fewer rows than asked.
        """
        from cosim.io.reader import open_results_file

        self._not_streaming("(resume)")
        src, _killed = open_results_file(Path(source))
        with src:
            self._load_rows(src, rows, chunk)

    def _load_rows(self, src: h5py.File, rows: dict[str, int], chunk: int) -> None:
        have = {s.ds.name.lstrip("/"): s for s in self._series}
        if set(have) != set(rows):
            raise ValueError(f"growing datasets differ from the checkpoint's: {sorted(set(have) ^ set(rows))}")
        for path, s in have.items():
            n = int(rows[path])
            d = src[path]
            if d.shape[0] < n:
                raise ValueError(f"/{path} has {d.shape[0]} rows on disk, the checkpoint needs {n}")
            s._buf.clear()
            s._n_buf = 0
            s.ds.resize(n, axis=0)
            for i in range(0, n, chunk):
                s.ds[i:min(n, i + chunk)] = d[i:min(n, i + chunk)]
            s._n_ds = n

    # -- ending ---------------------------------------------------------------
    def _close_into(self, target: Path, attrs: dict[str, Any]) -> None:
        """Close the streaming file, then write the deferred and final attributes into a copy that
        replaces ``target`` atomically (the file being closed is left intact until the rename)."""
        self.flush()
        self.h5.close()
        self._closed = True
        work = self.tmp.with_name(self.tmp.name + ".closing")
        if self.streaming:
            shutil.copyfile(self.tmp, work)
        else:
            os.replace(self.tmp, work)
        with h5py.File(work, "r+", libver="latest") as h5:
            for group, a in self._deferred:
                self._write_attrs(h5, group, a)
            self._write_attrs(h5, "/", attrs)
        with open(work, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(work, target)
        if target != self.tmp and self.tmp.exists():
            self.tmp.unlink()

    def finish(self, **attrs: Any) -> Path:
        """Close cleanly: ``complete=True``, wall time, rename to the target."""
        final = {**attrs, _ROOT("wall_time_s"): time.perf_counter() - self._t0, _ROOT("complete"): True}
        self._close_into(self.path, final)
        log.info("wrote %s", self.path)
        return self.path

    def fail(self, error: BaseException | str) -> Path:
        """Close after a failure: keep the partial file with ``complete=False`` and the error."""
        if self._closed:
            return self.tmp
        text = f"{type(error).__name__}: {error}" if isinstance(error, BaseException) else str(error)
        final = {_ROOT("complete"): False, _ROOT("error"): text, _ROOT("wall_time_s"): time.perf_counter() - self._t0}
        try:
            self._close_into(self.tmp, final)
        except Exception:  # keep going: the partial file as it is is still readable
            log.exception("could not close the partial results cleanly")
        log.error("run did not finish; partial results kept in %s", self.tmp)
        return self.tmp

    def __enter__(self) -> "ResultsWriter":
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if self._closed:
            return
        if exc is not None:
            self.fail(exc)
        else:
            self.finish()
