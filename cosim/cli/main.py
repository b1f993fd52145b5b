"""The ``cosim`` command line.

Subcommands::

    cosim validate FILE [--set k=v ...]                  check a scenario without running it
    cosim traffic FILE [--set k=v ...] [-o FILE.h5]      traffic alone: results file + figures
    cosim modes FILE [--json] [-o FILE.h5] [-d DIR] [--overwrite]   the modal table, modes file, mode shapes
    cosim vehicles [--json]                              the vehicle library
    cosim run FILE [--set k=v ...] [-o FILE.h5]          the coupled bridge-traffic simulation
    cosim compare-traffic FILE [--densities 5:60:5] [--duration S] [-d DIR]   SUMO against the CA reference
    cosim report RESULT.h5 [-d DIR]                      the HTML report of a results file (or of a study folder)
    cosim study FILE [--workers N]                       a batch study on Dask (cosim/cli/study.py)

Every command spells its outputs the same way: ``-o/--output FILE`` is the one file it writes (a
results file, or the modes file of ``cosim modes``), ``-d/--out-dir DIR`` the folder it writes into.
The environment is checked first (``COSIM_BACKEND``: :func:`cosim.numerics.check_backend`).

Exit codes: 0 success, 1 a run failed, 2 bad input (scenario, options, environment, existing output).
"""

from __future__ import annotations

import argparse
import errno
import logging
import sys
from pathlib import Path

from cosim import __version__
from cosim.core.errors import ConfigError, CosimError, ResumeError
from cosim.pipeline.stop import Interrupted, TerminateAsInterrupt, interrupt_in

log = logging.getLogger("cosim")


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario file (TOML)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key (TOML value; several allowed)")


class _Renamed(argparse.Action):
    """An option's old spelling: still accepted (hidden from ``--help``), with a warning naming the new one."""

    def __init__(self, option_strings: list[str], dest: str, new: str = "", **kwargs) -> None:
        self.new = new
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(f"cosim: warning: {option_string} is renamed {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def _file_arg(p: argparse.ArgumentParser, help: str, metavar: str = "FILE.h5", old: str | None = None) -> None:
    """``-o/--output FILE``: the one file a command writes."""
    p.add_argument("-o", "--output", type=Path, default=None, metavar=metavar, help=help)
    if old:
        p.add_argument(old, dest="output", type=Path, action=_Renamed, new="-o/--output")


def _dir_arg(p: argparse.ArgumentParser, help: str, old: str | None = None) -> None:
    """``-d/--out-dir DIR``: the folder a command writes into."""
    p.add_argument("-d", "--out-dir", dest="out_dir", type=Path, default=None, metavar="DIR", help=help)
    if old:
        p.add_argument(old, dest="out_dir", type=Path, action=_Renamed, new="-d/--out-dir")


def _output_args(p: argparse.ArgumentParser) -> None:
    _file_arg(p, "results file (default: run.output); figures go to FILE_figures/ next to it")
    p.add_argument("--overwrite", action="store_true", help="replace an existing results file")
    p.add_argument("--no-figures", action="store_true", help="do not write figures")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``cosim``."""
    parser = argparse.ArgumentParser(prog="cosim", description="SUMO-coupled bridge-traffic co-simulation")
    parser.add_argument("--version", action="version", version=f"cosim {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors, no progress bars")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("validate", help="check a scenario file without running it")
    _scenario_args(p)
    p.add_argument("--print", dest="print_toml", action="store_true", help="print the effective scenario")

    p = sub.add_parser("traffic", help="run the traffic alone and write its results file and figures")
    _scenario_args(p)
    _output_args(p)

    p = sub.add_parser("modes", help="solve (or load) the bridge modes and print the modal table")
    _scenario_args(p)
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    _file_arg(p, "write the modes to FILE.h5 (cosim modal format, for bridge.model = \"modal-file\")",
              old="--export")
    _dir_arg(p, "plot the mode shapes into DIR", old="--plot")
    p.add_argument("--overwrite", action="store_true", help="replace an existing modes file and mode-shape plots")

    p = sub.add_parser("vehicles", help="list the vehicle library with DOFs, weights and frequencies")
    p.add_argument("--json", action="store_true", help="print as JSON")

    p = sub.add_parser("compare-traffic", help="compare SUMO traffic with the cellular-automaton reference")
    _scenario_args(p)
    p.add_argument("--densities", default=None, metavar="START:STOP:STEP",
                   help="density sweep for the fundamental diagrams [veh/km/lane], e.g. 5:60:5 or 10,20,33")
    p.add_argument("--duration", type=float, default=None, help="recorded seconds per run (default run.duration)")
    _dir_arg(p, "output folder: compare.h5, summary.csv, figures (default: results/<name>-compare)", old="--out")
    p.add_argument("--overwrite", action="store_true", help="replace an existing comparison")

    p = sub.add_parser("report", help="write the HTML report of a results file")
    p.add_argument("results", type=Path, help="results file (HDF5) or study folder")
    _dir_arg(p, "output folder (default: next to the results file)", old="--out")

    p = sub.add_parser("run", help="run the coupled bridge-traffic simulation")
    _scenario_args(p)
    _output_args(p)
    p.add_argument("--no-report", action="store_true", help="do not write the HTML report")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted run of this scenario from its last checkpoint "
                        "(NAME.checkpoint.npz next to NAME.partial.h5; the same scenario and --set overrides)")
    from cosim.cli.study import register as register_study  # cosim study FILE (cosim/cli/study.py)
    register_study(sub, COMMANDS)
    return parser


def _setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if verbose < 2:
        logging.getLogger("matplotlib").setLevel(logging.WARNING)


def _progress(args: argparse.Namespace) -> bool:
    return not args.quiet and sys.stderr.isatty()


def _cmd_validate(args: argparse.Namespace) -> int:
    from cosim.scenario.loading import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    from cosim.pipeline.setup import validate_outputs

    validate_outputs(sc)  # node and element ids against the bridge's mesh, listed vehicles
    if args.print_toml:
        print(sc.to_toml(), end="")
    else:
        print(f"{args.scenario}: valid scenario (format {sc.format_version}), "
              f"{sc.traffic.source} traffic, {sc.bridge.model} bridge, {sc.run.duration:g} s")
    return 0


def _cmd_traffic(args: argparse.Namespace) -> int:
    from cosim.pipeline.traffic_only import run_traffic
    from cosim.scenario.loading import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    path = run_traffic(sc, output=args.output, overwrite=args.overwrite, progress=_progress(args),
                       figures=False if args.no_figures else None)
    print(f"wrote {path}")
    return 0


def _cmd_modes(args: argparse.Namespace) -> int:
    from cosim.cli.modes import run_modes
    from cosim.scenario.loading import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    return run_modes(sc, json_out=args.json, plot_dir=args.out_dir, export=args.output, overwrite=args.overwrite)


def _cmd_vehicles(args: argparse.Namespace) -> int:
    from cosim.cli.vehicles import run_vehicles

    return run_vehicles(json_out=args.json)


def _cmd_run(args: argparse.Namespace) -> int:
    from cosim.pipeline.run import run_simulation, summary_line
    from cosim.scenario.loading import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    if args.resume and args.overwrite:
        raise ConfigError("--resume", "overwrite", True, "--resume continues a run; it cannot be combined with "
                          "--overwrite")
    path = run_simulation(sc, output=args.output, overwrite=args.overwrite, progress=_progress(args),
                          figures=False if args.no_figures else None, report=not args.no_report, resume=args.resume)
    print(summary_line(path))
    print(f"wrote {path}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from cosim.pipeline.compare import compare_traffic, parse_range
    from cosim.scenario.loading import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    try:
        dens = parse_range(args.densities) if args.densities else None
    except ValueError as exc:
        raise ConfigError("--densities", "densities", args.densities, str(exc)) from None
    if args.duration is not None and args.duration <= 0:
        raise ConfigError("--duration", "duration", args.duration, "must be > 0 s")
    out = args.out_dir or Path("results") / f"{sc.run.name}-compare"
    path = compare_traffic(sc, out, dens, args.duration, progress=_progress(args), overwrite=args.overwrite)
    print(f"wrote {path} and {out / 'summary.csv'}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from cosim.viz.report import run_report

    if args.results.is_dir():  # a study folder (cosim study): one page for the whole study
        from cosim.study.report import run_study_report

        return run_study_report(args.results, args.out_dir)
    return run_report(args.results, args.out_dir)  # 2 with "results file not found: PATH" for a missing file


COMMANDS = {
    "compare-traffic": _cmd_compare,
    "report": _cmd_report,
    "validate": _cmd_validate,
    "traffic": _cmd_traffic,
    "modes": _cmd_modes,
    "vehicles": _cmd_vehicles,
    "run": _cmd_run,
}


def _check_environment() -> None:
    """Refuse a bad environment before any work: :func:`cosim.numerics.check_backend` (``COSIM_BACKEND``).

    Raises
    ------
    ConfigError
        The environment variable, its value and what is allowed.
    """
    from cosim import numerics

    numerics.check_backend()


#: errno of an output that cannot be written: permission denied, operation not permitted, read-only file system.
_UNWRITABLE = (errno.EACCES, errno.EPERM, errno.EROFS)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cosim`` console script."""
    from cosim.io.writer import OutputExistsError

    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.verbose, args.quiet)
    try:
        with TerminateAsInterrupt():  # SIGTERM cleans up as Ctrl-C does (cosim.pipeline.stop)
            _check_environment()
            return COMMANDS[args.command](args)
    except ConfigError as exc:
        scenario = getattr(args, "scenario", None)
        print(f"cosim: error: {exc.in_file(scenario) if scenario is not None else exc}", file=sys.stderr)
        return 2
    except (OutputExistsError, ResumeError) as exc:  # an output in the way, nothing to resume: bad input
        print(f"cosim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except CosimError as exc:
        print(f"cosim: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        if exc.errno not in _UNWRITABLE:
            raise
        # an output that cannot be written (permissions, a read-only file system): the path and why, no traceback
        where = f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc)
        print(f"cosim: error: cannot write: {where}", file=sys.stderr)
        return 2
    except SystemError as exc:  # an interrupt inside a compiled kernel's call back into Python
        interrupt = interrupt_in(exc)
        if interrupt is None:
            raise
        return _interrupted(interrupt)


def _interrupted(exc: KeyboardInterrupt) -> int:
    """Report an interrupt; the exit code of the signal (130 for Ctrl-C, 143 for SIGTERM)."""
    print(f"cosim: interrupted ({str(exc) or 'SIGINT'}); partial results (if any) were kept, marked incomplete",
          file=sys.stderr)
    return exc.exit_code if isinstance(exc, Interrupted) else 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
