"""Command line: ``python -m ca_reference fd ...`` prints a fundamental diagram.

Example::

    python -m ca_reference fd --lanes 1 --vmax 5 --p 0.5 --cells 10000 \\
        --densities 0.04,0.08,0.12 --warmup 1000 --steps 2000 --seed 1

Mixed fleets: ``--types`` takes a JSON string or a TOML file mapping a type name
to ``cells``, ``vmax``, ``p`` and ``share``, e.g.
``--types '{"car": {"cells": 1, "vmax": 4, "p": 0.25, "share": 0.5}, ...}'``;
it replaces ``--vmax``, ``--p`` and ``--length-cells``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ca_reference.model import CAError, CAParams, VehicleType
from ca_reference.stats import fundamental_diagram

_TYPE_KEYS = ("cells", "vmax", "p", "share")


def _share_sum(text: str) -> float:
    """The sum of the shares as a valid type table gives them (before :func:`parse_types` normalises them)."""
    stripped = text.strip()
    data = json.loads(stripped) if stripped.startswith("{") else tomllib.loads(Path(text).read_text(encoding="utf-8"))
    return float(sum(float(row["share"]) for row in data.values()))


def parse_types(text: str) -> tuple[tuple[VehicleType, ...], np.ndarray]:
    """Parse a type table from a JSON string or a TOML file.

    Parameters
    ----------
    text
        JSON object text, or the path of a TOML file, mapping a type name to a
        table with ``cells`` [cells], ``vmax`` [cells/step], ``p`` [-] and
        ``share`` [-] (shares are normalised).

    Returns
    -------
    types, shares

    Raises
    ------
    CAError
        Naming the source, the key and the value of the first problem.
    """
    stripped = text.strip()
    if stripped.startswith("{"):
        source = "--types (JSON)"
        try:
            data: Any = json.loads(stripped)
        except json.JSONDecodeError as exc:
            raise CAError(source, "(text)", text, f"not valid JSON: {exc}") from None
    else:
        source = text
        path = Path(text)
        if not path.is_file():
            raise CAError(source, "(file)", text, "type table file not found (give a TOML file or a JSON object)")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise CAError(source, "(file)", text, f"not valid TOML: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise CAError(source, "(table)", data, "expected a non-empty table of types")
    types, shares = [], []
    for name, row in data.items():
        if not isinstance(row, dict):
            raise CAError(source, name, row, "each type must be a table with cells, vmax, p, share")
        for k in row:
            if k not in _TYPE_KEYS:
                raise CAError(source, f"{name}.{k}", row[k], f"unknown key; allowed: {', '.join(_TYPE_KEYS)}")
        vals = {}
        for k, kind, default in (("cells", int, 1), ("vmax", int, None), ("p", float, None), ("share", float, None)):
            val = row.get(k, default)
            if val is None:
                raise CAError(source, f"{name}.{k}", None, "missing key")
            ok = isinstance(val, (int, float)) and not isinstance(val, bool)
            if kind is int:
                ok = ok and float(val).is_integer()
            if not ok:
                raise CAError(source, f"{name}.{k}", val, f"must be {'an integer' if kind is int else 'a number'}")
            vals[k] = kind(val)
        if vals["share"] < 0:
            raise CAError(source, f"{name}.share", vals["share"], "must be >= 0")
        try:
            types.append(VehicleType(str(name), vals["cells"], vals["vmax"], vals["p"]))
        except CAError as exc:
            raise CAError(source, exc.key, exc.value, exc.message) from None
        shares.append(vals["share"])
    sh = np.array(shares)
    if sh.sum() <= 0:
        raise CAError(source, "share", shares, "the shares must have a positive sum")
    return tuple(types), sh / sh.sum()


def _densities(text: str) -> list[float]:
    try:
        vals = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--densities {text!r}: expected comma-separated numbers") from None
    if not vals or any(not 0.0 < v <= 1.0 for v in vals):
        raise argparse.ArgumentTypeError(f"--densities {text!r}: densities must be in (0, 1] veh/cell")
    return vals


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m ca_reference``."""
    ap = argparse.ArgumentParser(prog="python -m ca_reference", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    fd = sub.add_parser("fd", help="fundamental diagram: flow, mean speed and lane-change rate per density")
    fd.add_argument("--lanes", type=int, default=1, help="lanes (default 1)")
    fd.add_argument("--vmax", type=int, default=5, help="maximum speed [cells/step] (default 5)")
    fd.add_argument("--p", type=float, default=0.25, help="randomisation probability (default 0.25)")
    fd.add_argument("--length-cells", type=int, default=1, help="vehicle length [cells] (default 1)")
    fd.add_argument("--cells", type=int, default=1000, help="ring length per lane [cells] (default 1000)")
    fd.add_argument("--densities", type=_densities, default=_densities("0.05,0.1,0.15,0.2,0.3,0.5,0.7"),
                    help="comma-separated densities [veh/cell/lane]")
    fd.add_argument("--warmup", type=int, default=1000, help="discarded steps (default 1000)")
    fd.add_argument("--steps", type=int, default=1000, help="measured steps (default 1000)")
    fd.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    fd.add_argument("--p-change", type=float, default=0.8, help="lane-change probability (default 0.8)")
    fd.add_argument("--types", default=None, help="type table: JSON object or TOML file (name -> cells, vmax, p, share)")
    fd.add_argument("--check", action="store_true", help="check the invariants after every step")
    fd.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    try:
        if args.types is not None:
            types, shares = parse_types(args.types)
            total = _share_sum(args.types)
            if abs(total - 1.0) > 1e-6:
                print(f"note: the --types shares sum to {total:g}; normalised to "
                      + ", ".join(f"{t.name} {s:.4g}" for t, s in zip(types, shares)), file=sys.stderr)
        else:
            types, shares = (VehicleType("vehicle", args.length_cells, args.vmax, args.p),), None
        params = CAParams(cells=args.cells, lanes=args.lanes, types=types, p_change=args.p_change)
        if args.warmup < 0:
            raise CAError("command line", "--warmup", args.warmup, "need --warmup >= 0")
        if args.steps < 1:
            raise CAError("command line", "--steps", args.steps, "need --steps >= 1")
        if args.seed < 0:
            raise CAError("command line", "--seed", args.seed, "need a seed >= 0")
        res = fundamental_diagram(params, args.densities, args.warmup, args.steps, args.seed, shares, args.check)
    except CAError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({k: res[k] for k in ("density", "flow", "speed", "lane_changes")}))
        return 0
    print(f"# lanes={args.lanes} cells={args.cells} warmup={args.warmup} steps={args.steps} seed={args.seed}")
    shown = np.ones(1) if shares is None else shares
    print("# types: " + ", ".join(f"{t.name}(cells={t.cells}, vmax={t.vmax}, p={t.p}, share={s:.4g})"
                                  for t, s in zip(types, shown)))
    print(f"{'density':>8} {'flow J':>9} {'+-':>8} {'speed':>7} {'changes':>9}")
    print(f"{'veh/cell':>8} {'veh/step':>9} {'':>8} {'cell/st':>7} {'/veh/step':>9}")
    for i, rho in enumerate(res["density"]):
        print(f"{rho:8.4f} {res['flow'][i]:9.5f} {res['flow_se'][i]:8.5f} {res['speed'][i]:7.4f} {res['lane_changes'][i]:9.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
