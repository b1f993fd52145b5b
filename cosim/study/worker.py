"""What a Dask worker does for one run of a study, and the tabulated values of a results file.

:func:`run_task` is the task: it rebuilds the scenario from its TOML text, runs
:func:`cosim.pipeline.run.run_simulation` into the run's results file and returns a small summary
(a plain dict).  A run that fails for a reason of its own (a :class:`~cosim.core.errors.CosimError`:
divergence, SUMO refusing its options, a bad bridge or site file) returns ``status = "failed"`` with
the error instead of raising, so the study goes on; any other exception propagates and Dask's
``retries`` apply.  A worker that dies (killed, out of memory) is Dask's business: the scheduler
reruns the task on another worker, up to ``distributed.scheduler.allowed-failures`` times.

libsumo holds one simulation per process, and a process can start a new one after closing the last
(``tests/test_study.py::test_sumo_runs_one_after_another_in_one_process``: a run after another in
the same process gives the results of a fresh process, dataset by dataset).  So a worker runs its
tasks one after another; :data:`_RUN_LOCK` keeps it so even on a worker with several threads.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

#: One simulation per process at a time (libsumo is process-global).
_RUN_LOCK = threading.Lock()

_COMPONENTS = {"vertical": 0, "lateral": 1, "torsional": 2}
_SURFACES = {"top": 0, "bottom": 1}
_STRESSES = {"sigma_xx": 0, "sigma_yy": 1, "tau_xy": 2}
#: ``source`` of :func:`cosim.io.summary.node_extremes` rows that hold the exact extremes over every step.
_EXACT = "every step"


def _abs_max(lo: np.ndarray, hi: np.ndarray) -> float:
    return float(max(abs(float(lo)), abs(float(hi))))


def tabulate(path: str | Path, names: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """The tabulated results of a results file (NaN where the file does not have them).

    Parameters
    ----------
    path
        A results file (complete or partial).
    names
        Result names (:data:`cosim.study.spec.SCALAR_RESULTS`, ``node.ID.COMPONENT`` = max |value| at
        a deck node [m] or [rad], ``element.ID.SURFACE.COMPONENT`` = max |stress| [Pa]).  Node and
        element extremes are those of the run's report (report Table 4.1,
        :func:`cosim.io.summary.node_extremes`): at the nodes and elements with histories the exact
        extremes over every structural step (``/nodes/displacement_min`` ...: the modes plus the full
        residual), elsewhere the deck envelopes (every step, the residual cut off at
        ``bridge.correction_radius``), else the stored histories.

    Returns
    -------
    ``{name: float}`` plus ``realtime_factor``, ``wall_time_s`` and ``complete`` from the file.
    """
    from cosim.io import summary as S
    from cosim.io.reader import Results

    out: dict[str, Any] = {}
    with Results(path) as r:
        a = r.attrs
        fat = None
        node_rows = elem_rows = None
        for name in names:
            v = math.nan
            if name in ("extreme_emtl", "max_damage_per_hour", "vehicles_entered", "vehicles_left", "tyre_force_min",
                        "liftoffs", "air_fraction"):
                v = a.get(name, math.nan)
            elif name.startswith("road."):
                v = r.group_attrs("road").get(name.split(".", 1)[1], math.nan) if r.has("road") else math.nan
            elif name.startswith(("dlc.", "peak_factor.")):  # per vehicle class, /wheel_loads
                what, cls = name.split(".", 1)
                names, vals = r.get("wheel_loads/classes"), r.get(f"wheel_loads/class_{what}")
                found = [float(x) for c, x in zip(names if names is not None else [], vals if vals is not None else [])
                         if c.decode() == cls]
                v = found[0] if found else math.nan
            elif name.startswith("traffic."):
                v = r.traffic_attrs.get(name.split(".", 1)[1], math.nan)
            elif name in ("min_life_years", "max_damage_per_hour_rainflow", "max_damage_per_hour_passage"):
                fat = S.fatigue_summary(r) if fat is None else fat
                v = (fat or {}).get(name, math.nan)
            elif name.startswith("node."):
                _, nid, comp = name.split(".")
                node_rows = S.node_extremes(r) if node_rows is None else node_rows
                row = next((row for row in node_rows if row["id"] == int(nid)), None)
                v = row.get(comp, math.nan) if row is not None and row.get("source") == _EXACT else None
                if v is None:
                    v = _node_extreme(r, int(nid), _COMPONENTS[comp])
                if v is None:
                    v = row.get(comp, math.nan) if row is not None else math.nan
            elif name.startswith("element."):
                _, eid, surf, comp = name.split(".")
                elem_rows = S.element_extremes(r) if elem_rows is None else elem_rows
                row = next((row for row in elem_rows if row["id"] == int(eid) and row["surface"] == surf), None)
                v = row.get(comp, math.nan) if row is not None and row.get("source") == _EXACT else None
                if v is None:
                    v = _element_extreme(r, int(eid), _SURFACES[surf], _STRESSES[comp])
                if v is None:
                    v = row.get(comp, math.nan) if row is not None else math.nan
            out[name] = float(v) if v is not None else math.nan
        out["realtime_factor"] = float(a.get("realtime_factor", math.nan))
        out["wall_time_s"] = float(a.get("wall_time_s", math.nan))
        out["complete"] = bool(r.complete)
    return out


def _node_extreme(r, nid: int, c: int) -> float | None:
    lo, hi = r.envelope("displacement_min"), r.envelope("displacement_max")
    ids = r.node_ids
    if lo is None or hi is None or ids is None or nid not in set(np.asarray(ids).tolist()):
        return None
    i = int(r.node_index([nid])[0])
    return _abs_max(lo[i, c], hi[i, c])


def _element_extreme(r, eid: int, s: int, c: int) -> float | None:
    lo, hi = r.envelope("stress_min"), r.envelope("stress_max")
    ids = r.element_ids
    if lo is None or hi is None or ids is None or eid not in set(np.asarray(ids).tolist()):
        return None
    i = int(r.element_index([eid])[0])
    return _abs_max(lo[i, s, c], hi[i, s, c])


def _run_or_resume(sc, out: Path, overwrite: bool, run_simulation) -> Path:
    """Resume a run of this study that was killed after a checkpoint (a lost worker, a killed study),
    else run it from the start; a checkpoint that cannot be resumed is logged and the run starts over."""
    from cosim.core.errors import ResumeError
    from cosim.io.writer import partial_path
    from cosim.pipeline.checkpoint import checkpoint_path

    if not overwrite and checkpoint_path(out).exists():
        try:
            path = run_simulation(sc, output=out, progress=False, figures=False, report=False, resume=True)
            log.info("resumed %s from its checkpoint", out.name)
            return path
        except ResumeError as exc:
            log.warning("cannot resume %s (%s): running it from the start", out.name, exc)
    part = partial_path(out)
    if not overwrite and part.exists():  # this study's own interrupted run (no usable checkpoint): started again
        log.warning("replacing %s: an interrupted run of this study that cannot be resumed", part.name)
        part.unlink()
    # an incomplete results file of this run (unreadable, or not marked complete) is replaced; a complete one
    # only with overwrite
    return run_simulation(sc, output=out, overwrite=overwrite or _incomplete(out), progress=False, figures=False,
                          report=False)


def _incomplete(path: Path) -> bool:
    """``path`` exists and is not a complete results file (unreadable, or its ``complete`` attribute false)."""
    import h5py

    if not path.exists():
        return False
    try:
        with h5py.File(path, "r") as f:
            return not bool(f.attrs.get("complete", False))
    except OSError:
        return True


def run_task(key: str, text: str, source: str | None, output: str, overwrite: bool,
             names: tuple[str, ...]) -> dict[str, Any]:
    """Run one scenario of a study (the Dask task).

    Parameters
    ----------
    key
        The run key (hash of ``text``).
    text
        The effective scenario (TOML, ``Scenario.to_toml()``).
    source
        The base scenario file (relative paths inside the scenario resolve against it).
    output
        The run's results file.
    overwrite
        Replace a complete results file and start from scratch (``cosim study --overwrite``); without it
        the checkpoint of an earlier, killed attempt of the run is resumed and an incomplete file replaced.
    names
        Results to tabulate (:func:`tabulate`).

    Returns
    -------
    ``key``, ``status`` ("complete" | "failed"), ``error``, ``wall_time_s`` [s], ``realtime_factor``,
    ``host``, ``pid``, ``worker_s`` (wall time in this task [s]), ``cpu_s`` (CPU time of the worker
    process in it [s]), ``t_start`` and ``t_end`` (epoch seconds of the simulation) and the tabulated
    values.
    """
    from cosim.core.errors import CosimError
    from cosim.pipeline.run import run_simulation
    from cosim.scenario.loading import loads_scenario

    t0, c0 = time.perf_counter(), time.process_time()
    info: dict[str, Any] = {"key": key, "status": "failed", "error": None, "host": socket.gethostname(),
                            "pid": os.getpid()}
    sc = loads_scenario(text, source)
    out = Path(output)
    printed = io.StringIO()
    with _RUN_LOCK:
        info["t_start"] = time.time()
        try:
            with contextlib.redirect_stdout(printed):
                path = _run_or_resume(sc, out, overwrite, run_simulation)
        except CosimError as exc:
            info["error"] = f"{type(exc).__name__}: {exc}"
            info["worker_s"] = time.perf_counter() - t0
            info["cpu_s"] = time.process_time() - c0
            log.warning("run %s failed: %s", key, info["error"])
            return info
        finally:
            info["t_end"] = time.time()
    info.update(tabulate(path, names))
    info["status"] = "complete" if info.pop("complete") else "failed"
    info["worker_s"] = time.perf_counter() - t0
    info["cpu_s"] = time.process_time() - c0
    return info
