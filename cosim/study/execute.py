"""A study on Dask distributed: one task per run, local or on an existing cluster, resumable.

::

    load + validate every run (cosim.study.spec)           before anything starts
    state of each run: runs/<key>.h5 complete?             yes: skipped (unless overwrite)
    cluster: LocalCluster(n_workers, 1 thread each)        or Client(address | scheduler_file)
    submit run_task per remaining run                      Dask retries / worker-loss handling
    as_completed -> progress bar, summaries                a failed run is a row with its error
    study.csv, study.json, figures                         (cosim.study.table, cosim.study.figures)

Nothing here schedules: Dask places the tasks, reruns the task of a worker that died (up to
``distributed.scheduler.allowed-failures`` times, then the run is recorded as failed with
``KilledWorker``) and retries a task whose exception was not the run's own (``retries``).

A study folder holds ``study.toml`` (a copy of the study file), ``runs/<key>.h5`` (one results file
per run, named by the hash of its effective scenario), ``study.csv``, ``study.json`` and
``figures/``.  ``study.lock`` keeps two ``cosim study`` processes out of one folder.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import os
import socket
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

from cosim.core.errors import ConfigError
from cosim.study.spec import Study, StudyRun, manifest
from cosim.study.table import write_tables

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StudyOutcome:
    """What :func:`run_study` did.

    Attributes
    ----------
    folder
        The study folder.
    rows
        One dict per run (the rows of ``study.csv``, raw axis values under ``values``).
    ran, skipped, failed
        Runs run now and complete, runs already complete (not run), runs failed.
    wall_s
        Wall time of the whole study [s].
    csv
        ``study.csv``.
    figures
        Figure files written.
    dashboard
        The Dask dashboard address (None without one).
    """

    folder: Path
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    failed: int
    wall_s: float
    csv: Path
    figures: list[Path] = field(default_factory=list)
    dashboard: str | None = None


def run_state(path: Path, text: str) -> str:
    """``"complete"`` (the file is complete and holds this scenario), ``"other"`` (complete, another
    scenario), ``"incomplete"`` (exists, not complete or unreadable) or ``"missing"``."""
    import h5py

    if not path.exists():
        return "missing"
    try:
        with h5py.File(path, "r") as f:
            complete = bool(f.attrs.get("complete", False))
            stored = f.attrs.get("scenario", "")
            stored = stored.decode() if isinstance(stored, bytes) else str(stored)
    except OSError:
        return "incomplete"
    if not complete:
        return "incomplete"
    return "complete" if stored == text else "other"


class _Lock:
    """``study.lock`` in the study folder: host and pid of the running ``cosim study``."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / "study.lock"
        self.held = False

    def __enter__(self) -> Self:
        me = f"{socket.gethostname()} {os.getpid()}"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                host, _, pid = self.path.read_text().partition(" ")
                if host == socket.gethostname() and pid.strip().isdigit() and not _alive(int(pid)):
                    log.warning("removing the stale lock of process %s: %s", pid.strip(), self.path)
                    self.path.unlink(missing_ok=True)
                    continue
                raise ConfigError(self.path.parent, "study.lock", f"{host} {pid}".strip(),
                                  "another cosim study is running on this folder (remove the lock if not)") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(me)
            self.held = True
            return self
        raise ConfigError(self.path.parent, "study.lock", None, "could not take the study lock")

    def __exit__(self, *exc: object) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _row(study: Study, run: StudyRun, res: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"index": run.index, "key": run.key, "values": run.values, "replicate": run.replicate,
                           "seed": run.seed, "file": f"runs/{run.filename}"}
    row["status"] = res.get("status", "failed")
    row["error"] = res.get("error")
    for c in ("wall_time_s", "realtime_factor", *study.tabulate):
        v = res.get(c, math.nan)
        row[c] = math.nan if v is None else float(v)
    for c in ("host", "pid", "worker_s", "cpu_s", "t_start", "t_end", "skipped"):
        if c in res:
            row[c] = res[c]
    return row


def _client(workers: int | None, scheduler: str | None, scheduler_file: str | Path | None, n_tasks: int):
    """A Dask client: on an existing scheduler, or on a LocalCluster of single-threaded worker processes."""
    from distributed import Client, LocalCluster

    if scheduler and scheduler_file:
        raise ConfigError("--scheduler", "scheduler", scheduler, "give --scheduler or --scheduler-file, not both")
    if scheduler or scheduler_file:
        try:
            client = Client(scheduler, timeout="30s") if scheduler else Client(scheduler_file=str(scheduler_file),
                                                                             timeout="30s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError("--scheduler", "scheduler", scheduler or str(scheduler_file),
                              f"cannot reach the Dask scheduler: {exc}") from None
        return client, None
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = max(1, min(int(workers), n_tasks))
    dash = ":0" if importlib.util.find_spec("bokeh") is not None else None
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=dash,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _dashboard(client, local: bool) -> str | None:
    try:
        services = client.scheduler_info().get("services", {})
    except Exception:  # noqa: BLE001 - the dashboard is optional
        return None
    if "dashboard" not in services:
        return None
    if local and importlib.util.find_spec("bokeh") is None:
        log.info("no Dask dashboard: it needs bokeh (pip install 'bokeh>=3.1')")
        return None
    return client.dashboard_link


def _prewarm_modes(runs: list[StudyRun]) -> None:
    """Solve each distinct bridge's modes once here (into the shared mode cache) rather than in
    several workers at once."""
    from cosim.pipeline.bridge import cache_key, modal_model_from_config

    seen = set()
    for r in runs:
        b = r.scenario.bridge
        if b.model == "modal-file" or not b.cache:
            continue
        k = cache_key(b)
        if k in seen:
            continue
        seen.add(k)
        try:
            modal_model_from_config(b, r.scenario.base_dir)
        except Exception as exc:  # noqa: BLE001 - the worker will meet (and record) the same problem
            log.warning("could not solve the modes of run %s here: %s", r.key, exc)


def run_study(study: Study, workers: int | None = None, scheduler: str | None = None,
              scheduler_file: str | Path | None = None, overwrite: bool = False, progress: bool = True,
              retries: int = 1, figures: bool = True) -> StudyOutcome:
    """Run every run of a study that is not complete yet, on Dask, and write the study's tables.

    Parameters
    ----------
    study
        The loaded study (:func:`cosim.study.spec.load_study`).
    workers
        Worker processes of the local cluster (default: the cores this process may use).
    scheduler, scheduler_file
        Address or scheduler file of an existing Dask cluster (instead of a local one).  The study
        folder must then be on a file system the workers share.
    overwrite
        Rerun complete runs too (their files are replaced).
    progress
        Show a progress bar (runs done / total, time left).
    retries
        Dask retries of a task that raised an exception other than the run's own
        (:class:`~cosim.core.errors.CosimError`).
    figures
        Write the study figures and the study's HTML report (``NAME_study.html``).

    Returns
    -------
    StudyOutcome
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    folder = study.output
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "runs").mkdir(exist_ok=True)
    man = manifest(study)
    with _Lock(folder):
        (folder / "study.toml").write_text(study.text, encoding="utf-8")
        rows: dict[int, dict[str, Any]] = {}
        todo: list[StudyRun] = []
        from cosim.study.worker import tabulate

        for run in study.runs:
            p = study.run_path(run)
            state = run_state(p, run.text)
            if state == "other" and not overwrite:
                raise ConfigError(p, "(file)", run.key, "a complete results file of another scenario has this run's "
                                  "name; pass --overwrite to replace it")
            if state == "complete" and not overwrite:
                res = tabulate(p, study.tabulate)
                res["status"] = "complete" if res.pop("complete") else "failed"
                res["skipped"] = True
                rows[run.index] = _row(study, run, res)
            else:
                todo.append(run)
        skipped = len(rows)
        dashboard = None
        failed_now = 0
        if todo:
            local = not (scheduler or scheduler_file)
            if local:
                _prewarm_modes(todo)
            client, cluster = _client(workers, scheduler, scheduler_file, len(todo))
            try:
                dashboard = _dashboard(client, local)
                n_workers = len(client.scheduler_info().get("workers", {}))
                print(f"study {study.name}: {len(study.runs)} runs, {skipped} complete already, "
                      f"{len(todo)} to run on {n_workers} Dask workers"
                      + (f"; dashboard {dashboard}" if dashboard else ""), flush=True)
                rows_now, failed_now = _submit_all(client, study, todo, retries, progress, skipped, tqdm,
                                                   overwrite)
                rows.update(rows_now)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
        ordered = [rows[r.index] for r in study.runs if r.index in rows]
        p_csv, _ = write_tables(folder, man, ordered)
        files: list[Path] = []
        if figures:
            from cosim.study.figures import study_figures
            from cosim.study.report import write_study_report

            files = study_figures(man, ordered, folder / "figures")
            write_study_report(folder)  # NAME_study.html beside the tables (cosim report STUDY_DIR rewrites it)
    failed = sum(1 for r in ordered if r["status"] != "complete")
    return StudyOutcome(folder, ordered, len(todo) - failed_now, skipped, failed, time.perf_counter() - t0, p_csv,
                        files, dashboard)


def _submit_all(client, study: Study, todo: list[StudyRun], retries: int, progress: bool, skipped: int, tqdm,
                overwrite: bool = False) -> tuple[dict[int, dict[str, Any]], int]:
    from distributed import as_completed

    from cosim.study.worker import run_task

    token = uuid.uuid4().hex[:8]
    source = str(Path(study.base_source).resolve())
    futures = {}
    for run in todo:
        path = study.run_path(run).resolve()
        # run_study decided what runs: a complete file only when asked (overwrite), an incomplete one always,
        # from the checkpoint of an earlier, killed attempt unless overwrite
        fut = client.submit(run_task, run.key, run.text, source, str(path), overwrite, tuple(study.tabulate),
                            key=f"cosim-run-{run.index}-{run.key}-{token}", pure=False, retries=retries)
        futures[fut] = run
    rows: dict[int, dict[str, Any]] = {}
    failed = 0
    bar = tqdm(total=len(study.runs), initial=skipped, desc=f"study {study.name}", unit="run", disable=not progress,
               dynamic_ncols=True)
    try:
        for fut in as_completed(list(futures)):
            run = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker, retries exhausted: record, go on
                res = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
                log.warning("run %d (%s) failed: %s", run.index, run.label, res["error"])
            rows[run.index] = _row(study, run, res)
            if rows[run.index]["status"] != "complete":
                failed += 1
            bar.update(1)
            bar.set_postfix(failed=failed, refresh=False)
    except KeyboardInterrupt:
        for fut in futures:
            fut.cancel()
        raise
    finally:
        bar.close()
    return rows, failed
