"""``study.csv`` and ``study.json`` of a study folder, and grouping of their rows for figures.

``study.csv`` has one row per run: ``index``, ``key`` (the results file is ``runs/<key>.h5``), one
column per axis (the value's label), ``replicate``, ``seed``, ``status`` (complete | failed |
skipped-complete runs are "complete"), ``error``, ``wall_time_s`` [s], ``realtime_factor`` and the
tabulated results (units in ``study.json``).  ``study.json`` holds the study's manifest
(:func:`cosim.study.spec.manifest`) and the same rows with the raw axis values.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any

CSV_NAME = "study.csv"
JSON_NAME = "study.json"
FIXED_COLUMNS = ("index", "key", "replicate", "seed", "status", "error", "wall_time_s", "realtime_factor")


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_tables(folder: Path, manifest: dict[str, Any], rows: list[dict[str, Any]]) -> tuple[Path, Path]:
    """Write ``study.csv`` and ``study.json`` into ``folder`` (atomically); returns both paths."""
    from cosim.study.spec import value_label

    folder.mkdir(parents=True, exist_ok=True)
    axes = [a["key"] for a in manifest["axes"]]
    header = ["index", "key", *axes, "replicate", "seed", "status", "error", "wall_time_s", "realtime_factor",
              *manifest["tabulate"]]
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        line = [r["index"], r["key"], *(value_label(r["values"][a]) for a in axes), r["replicate"], r["seed"],
                r["status"], r.get("error") or ""]
        for c in ("wall_time_s", "realtime_factor", *manifest["tabulate"]):
            v = r.get(c)
            line.append("" if v is None or (isinstance(v, float) and math.isnan(v)) else repr(float(v)))
        w.writerow(line)
    p_csv, p_json = folder / CSV_NAME, folder / JSON_NAME
    _atomic_write(p_csv, buf.getvalue())
    _atomic_write(p_json, json.dumps(_json_safe({"study": manifest, "runs": rows}), indent=1) + "\n")
    return p_csv, p_json


def read_tables(folder: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The manifest and the rows of a study folder (from ``study.json``); NaN for missing values."""
    p = Path(folder) / JSON_NAME
    data = json.loads(p.read_text(encoding="utf-8"))
    manifest, rows = data["study"], data["runs"]
    for r in rows:
        for c in ("wall_time_s", "realtime_factor", *manifest["tabulate"]):
            if r.get(c) is None:
                r[c] = math.nan
    return manifest, rows


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def empty_columns(names: list[str] | tuple[str, ...], rows: list[dict[str, Any]]) -> list[str]:
    """Notes on the tabulated results that no complete run has a value of, one per name, with the likely
    reason: a vehicle class none of whose vehicles crossed the bridge (``dlc.CLASS``, ``peak_factor.CLASS``),
    otherwise that the runs' files do not hold it.  Empty when no run is complete."""
    done = [r for r in rows if r.get("status") == "complete"]
    if not done:
        return []
    out = []
    for name in names:
        if any(_finite(r.get(name)) for r in done):
            continue
        what, _, rest = name.partition(".")
        if what in ("dlc", "peak_factor"):
            why = f"no vehicle of class {rest!r} was on the bridge in any of the {len(done)} complete runs"
        else:
            why = f"none of the {len(done)} complete runs' results files holds it"
        out.append(f"{name}: no value ({why})")
    return out


def heavy_share(value: Any) -> float | None:
    """The heavy-truck share of a ``traffic.composition`` value (None if it is not a composition)."""
    if isinstance(value, dict):
        return float(value.get("heavy_truck", 0.0))
    return None


def series_label(key: str, value: Any) -> str:
    """Legend text of an axis value (``20 % heavy trucks`` for a composition)."""
    from cosim.study.spec import value_label

    h = heavy_share(value) if key.endswith("composition") else None
    if h is not None:
        return "no heavy trucks" if h == 0 else f"{100 * h:g} % heavy trucks"
    return f"{key.split('.')[-1]} = {value_label(value)}"


def group(rows: list[dict[str, Any]], x_key: str, value: str, other_keys: list[str]
          ) -> dict[str, dict[str, Any]]:
    """Rows grouped for a figure: one series per combination of ``other_keys``, one point per x value.

    Only complete runs count.  Returns ``{series label: {"x": [...], "mean": [...], "min": [...],
    "max": [...], "n": [...]}}`` with x in first-appearance order; replicates (and a ``run.seed`` axis)
    give the mean and the min-max spread.
    """
    out: dict[str, dict[str, Any]] = {}
    cells: dict[str, dict[str, list[float]]] = {}
    xs_order: dict[str, list[Any]] = {}
    for r in rows:
        if r["status"] != "complete":
            continue
        v = r.get(value)
        if v is None or (isinstance(v, float) and math.isnan(v)):
            continue
        label = ", ".join(series_label(k, r["values"][k]) for k in other_keys) or "all runs"
        x = json.dumps(r["values"][x_key], sort_keys=True)
        cells.setdefault(label, {}).setdefault(x, []).append(float(v))
        xs_order.setdefault(label, [])
        if x not in xs_order[label]:
            xs_order[label].append(x)
    for label, per_x in cells.items():
        xs = xs_order[label]
        vals = [per_x[x] for x in xs]
        out[label] = {"x": [json.loads(x) for x in xs], "mean": [sum(v) / len(v) for v in vals],
                      "min": [min(v) for v in vals], "max": [max(v) for v in vals], "n": [len(v) for v in vals]}
    return out
