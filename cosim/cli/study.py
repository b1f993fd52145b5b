"""``cosim study FILE``: a batch study on Dask (parser and command; registered by :func:`register`).

::

    cosim study FILE [--set k=v ...] [-d DIR] [--workers N | --scheduler ADDRESS | --scheduler-file F]
                     [--overwrite] [--retries N] [--no-figures] [--dry-run]

Exit codes: 0 every run complete, 1 some run failed (the others are kept and tabulated), 2 bad input.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``study`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser("study", help="run a batch study (axes over a base scenario) on Dask, resumable")
    p.add_argument("study", type=Path, help="study file (TOML)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a key of the base scenario for every run (TOML value; several allowed)")
    p.add_argument("-d", "--out-dir", dest="out_dir", type=Path, default=None, metavar="DIR",
                   help="study folder (default: study.output)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local Dask cluster (default: one per core)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of an existing Dask scheduler, e.g. tcp://head:8786")
    g.add_argument("--scheduler-file", type=Path, default=None, metavar="FILE",
                   help="scheduler file of an existing Dask cluster (dask-scheduler --scheduler-file)")
    p.add_argument("--overwrite", action="store_true", help="rerun complete runs too and replace their files")
    p.add_argument("--retries", type=int, default=1, metavar="N",
                   help="Dask retries of a task that raised an unexpected exception (default 1)")
    p.add_argument("--no-figures", action="store_true", help="do not write the study figures")
    p.add_argument("--dry-run", action="store_true", help="validate every run and list them; run nothing")
    return p


def cmd_study(args: argparse.Namespace) -> int:
    """Run ``cosim study``; returns the exit code."""
    from cosim.core.errors import ConfigError
    from cosim.study.execute import run_state, run_study
    from cosim.study.spec import load_study, value_label

    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", "workers", args.workers, "must be >= 1")
    if args.retries < 0:
        raise ConfigError("--retries", "retries", args.retries, "must be >= 0")
    study = load_study(args.study, args.overrides, args.out_dir)
    if args.dry_run:
        for r in study.runs:
            state = run_state(study.run_path(r), r.text)
            print(f"{r.index:4d}  {r.key}  {state:<10}  {r.label}")
        print(f"{args.study}: valid study, {len(study.runs)} runs into {study.output}")
        return 0
    if args.verbose < 2:  # Dask's own INFO lines (workers starting, closing) drown the progress bar
        import distributed  # noqa: F401 - it sets its loggers up on import: quieten them after that

        for name in ("distributed", "tornado", "bokeh"):
            logging.getLogger(name).setLevel(logging.WARNING)
        logging.getLogger("distributed.nanny").setLevel(logging.ERROR)  # "still alive after 4 s, killing"
    progress = not args.quiet and sys.stderr.isatty()
    out = run_study(study, workers=args.workers, scheduler=args.scheduler, scheduler_file=args.scheduler_file,
                    overwrite=args.overwrite, progress=progress, retries=args.retries, figures=not args.no_figures)
    print(f"study {study.name}: {len(out.rows)} runs: {out.skipped} complete already, {out.ran} run now and "
          f"complete, {out.failed} failed; wall {out.wall_s:.1f} s; wrote {out.csv}")
    from cosim.study.table import empty_columns

    for note in empty_columns(study.tabulate, out.rows):
        print(f"  {note}")
    for r in out.rows:
        if r["status"] != "complete":
            label = ", ".join(f"{k}={value_label(v)}" for k, v in r["values"].items())
            print(f"  failed: run {r['index']} ({label}, seed {r['seed']}): {r.get('error')}")
    return 0 if out.failed == 0 else 1


def register(sub, commands: dict) -> None:
    """Add the subcommand to the parser's subparsers and its function to the command table."""
    add_parser(sub)
    commands["study"] = cmd_study
