"""The HTML report of a study folder (``cosim report STUDY_FOLDER``): one self-contained page.

Sections: status (runs complete / failed, with every failure's error), the study (file text, axes,
replicates and seeds), the report's Tables 4.2 and 4.3 as pivot tables (extreme EMTL and largest
hourly damage factor, road class by heavy-truck share) when the study has those axes, the figures
(:mod:`cosim.study.figures`, embedded as base64 PNG) and the table of every run.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import logging
import math
import tempfile
from pathlib import Path
from typing import Any

from cosim.viz.format import fmt_si
from cosim.study.figures import ROAD_AXIS, study_figures
from cosim.study.table import JSON_NAME, read_tables, series_label
from cosim.viz.report import CSS

log = logging.getLogger(__name__)

FIGURE_CAPTIONS = {
    "emtl_by_road.png": "Extreme (downward) EMTL over the deck by road class and heavy-truck share (report Fig. 4.11, "
                        "Table 4.2).",
    "damage_by_road.png": "Largest hourly fatigue damage factor over the deck by road class and heavy-truck share, "
                          "log scale (report Fig. 4.12, Table 4.3).",
    "extremes_by_road.png": "Extreme absolute displacement and stress at the representative node and element by road "
                            "class (report Table 4.1).",
    "density.png": "Tabulated results against traffic density (report section 4.2).",
}


def _e(v: Any) -> str:
    return html.escape(str(v))


def _table(header: list[str], rows: list[list[Any]], left: int = 1) -> str:
    th = "".join(f'<th class="l">{_e(h)}</th>' if i < left else f"<th>{_e(h)}</th>" for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="l">{_e(c)}</td>' if i < left else f"<td>{_e(c)}</td>"
                                    for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _img(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{_e(path.name)}">'
            f"<figcaption>{_e(path.name)}: {_e(caption)}</figcaption></figure>")


def _mean(vals: list[float]) -> float:
    vals = [v for v in vals if isinstance(v, (int, float)) and math.isfinite(v)]
    return sum(vals) / len(vals) if vals else math.nan


def _pivot(manifest: dict[str, Any], rows: list[dict[str, Any]], value: str, title: str) -> str:
    """Rows: composition (or the other axis), columns: road class; cells: mean over replicates."""
    keys = [a["key"] for a in manifest["axes"]]
    if ROAD_AXIS not in keys or value not in manifest["tabulate"]:
        return ""
    road = next(a for a in manifest["axes"] if a["key"] == ROAD_AXIS)
    others = [] if manifest.get("combine") == "zip" else [k for k in keys if k not in (ROAD_AXIS, "run.seed")]
    series: dict[str, dict[str, list[float]]] = {}
    for r in rows:
        if r["status"] != "complete":
            continue
        label = ", ".join(series_label(k, r["values"][k]) for k in others) or "all runs"
        series.setdefault(label, {}).setdefault(str(r["values"][ROAD_AXIS]), []).append(r.get(value, math.nan))
    if not series:
        return ""
    cols = [str(v) for v in road["values"]]
    body = [[label] + [fmt_si(_mean(cells.get(c, []))) for c in cols] for label, cells in series.items()]
    unit = manifest.get("units", {}).get(value, "")
    return f"<h3>{_e(title)} [{_e(unit)}]</h3>" + _table(["", *cols], body)


def study_html(folder: Path, manifest: dict[str, Any], rows: list[dict[str, Any]], figures: list[Path]) -> str:
    """The report page of a study from its manifest, rows and figure files."""
    n = len(rows)
    done = sum(r["status"] == "complete" for r in rows)
    failed = [r for r in rows if r["status"] != "complete"]
    ok = not failed
    status = (f'<div class="status {"ok" if ok else "bad"}">{done} of {n} runs complete'
              + ("" if ok else f"; {len(failed)} FAILED") + "</div>")
    if failed:
        status += _table(["run", "axis values", "seed", "error"],
                         [[r["index"], _labels(manifest, r), r["seed"], r.get("error") or ""] for r in failed],
                         left=4)
    wall = sum(r.get("wall_time_s", 0.0) for r in rows if isinstance(r.get("wall_time_s"), float)
               and math.isfinite(r["wall_time_s"]))
    rtf = _mean([r.get("realtime_factor", math.nan) for r in rows if r["status"] == "complete"])
    status += (f'<p class="note">Sum of the runs\' wall times {wall:.1f} s; mean real-time factor '
               f"{fmt_si(rtf)}.</p>")
    axes = _table(["axis", "values"], [[a["key"], " | ".join(a["labels"])] for a in manifest["axes"]], left=2)
    study_text = ""
    p = folder / "study.toml"
    if p.exists():
        study_text = f"<h3>Study file</h3><pre>{_e(p.read_text(encoding='utf-8'))}</pre>"
    info = _table(["quantity", "value"], [
        ["name", manifest["name"]], ["base scenario", manifest["base_scenario"]], ["combine", manifest["combine"]],
        ["replicates", manifest["replicates"]], ["study seed", manifest["seed"]],
        ["--set", " ".join(manifest.get("overrides", [])) or "–"], ["runs", n],
        ["recorded duration per run [s]", ", ".join(f"{d:g}" for d in manifest.get("durations", [])) or "–"]],
        left=2)
    pivots = (_pivot(manifest, rows, "extreme_emtl", "Extreme EMTL over the deck (report Table 4.2)")
              + _pivot(manifest, rows, "max_damage_per_hour",
                       "Largest hourly fatigue damage factor over the deck (report Table 4.3)"))
    figs = "".join(_img(f, FIGURE_CAPTIONS.get(f.name, f.stem.replace("_", " "))) for f in figures) or (
        '<p class="missing">no figures (no complete run)</p>' if not done else
        '<p class="missing">no figures: a study\'s figures show its tabulated results against road.roughness, '
        "traffic.density or its first axis other than run.seed; this study has no such axis or nothing tabulated "
        "to draw</p>")
    tab = list(manifest["tabulate"])
    header = ["run", *[a["key"] for a in manifest["axes"]], "seed", "status", "wall [s]", "RTF",
              *[f"{t} [{manifest.get('units', {}).get(t, '')}]" for t in tab], "file"]
    from cosim.study.spec import value_label

    body = [[r["index"], *[value_label(r["values"][a["key"]]) for a in manifest["axes"]], r["seed"], r["status"],
             fmt_si(r.get("wall_time_s")), fmt_si(r.get("realtime_factor")), *[fmt_si(r.get(t)) for t in tab],
             r.get("file", "")] for r in rows]
    runs = _table(header, body, left=1 + len(manifest["axes"]))
    from cosim.study.table import empty_columns

    runs += "".join(f'<p class="missing">{_e(note)}</p>' for note in empty_columns(tab, rows))
    sections = [("status", "Status", status), ("study", "The study", info + axes + study_text),
                ("tables", "Tables", pivots or '<p class="missing">no road-class axis</p>'),
                ("figures", "Figures", figs), ("runs", "Every run", runs)]
    nav = "".join(f'<a href="#{k}">{_e(t)}</a>' for k, t, _ in sections)
    secs = "".join(f'<section id="{k}"><h2>{_e(t)}</h2>{b}</section>' for k, t, b in sections)
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    title = f"cosim study: {manifest['name']}"
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title>'
            f"<style>{CSS}</style></head><body><h1>{_e(title)}</h1>"
            f'<p class="note">Study folder <code>{_e(folder.name)}</code>; report written {now}.</p>'
            f"<nav>{nav}</nav>{secs}</body></html>")


def _labels(manifest: dict[str, Any], r: dict[str, Any]) -> str:
    from cosim.study.spec import value_label

    return ", ".join(f"{a['key']}={value_label(r['values'][a['key']])}" for a in manifest["axes"])


def write_study_report(folder: str | Path, out_dir: str | Path | None = None) -> Path:
    """Write ``<out_dir>/<study name>_study.html`` (default: in the study folder); returns its path.

    The figures are drawn afresh from ``study.json`` (into a temporary folder), so the page matches
    the tables even when ``figures/`` is missing or stale.
    """
    folder = Path(folder)
    manifest, rows = read_tables(folder)
    out = Path(out_dir) if out_dir is not None else folder
    out.mkdir(parents=True, exist_ok=True)
    page = out / f"{manifest['name']}_study.html"
    with tempfile.TemporaryDirectory(prefix="cosim-study-report-") as tmp:
        files = study_figures(manifest, rows, Path(tmp))
        text = study_html(folder, manifest, rows, files)
    page.write_text(text, encoding="utf-8")
    log.info("study report: %s", page)
    return page


def run_study_report(folder: str | Path, out_dir: str | Path | None = None) -> int:
    """CLI entry (``cosim report STUDY_FOLDER``): 0 when written, 2 when the folder is not a study's."""
    from cosim.core.errors import ConfigError

    folder = Path(folder)
    if not (folder / JSON_NAME).exists():
        raise ConfigError(folder, "(folder)", str(folder), f"not a study folder (no {JSON_NAME}; run cosim study first)")
    page = write_study_report(folder, out_dir)
    _, rows = read_tables(folder)
    failed = sum(r["status"] != "complete" for r in rows)
    print(f"report: {page}" + (f"  ({failed} of {len(rows)} runs FAILED)" if failed else ""))
    return 0
