"""The HTML report of a results file: one self-contained page (inline CSS, figures as base64 PNG).

Sections: status (complete or NOT COMPLETE with the error), provenance, the scenario (TOML), the
bridge and its modes (report Table 3.1), traffic (measured statistics, vehicles by class,
space-time diagram), the extremes at the representative nodes and elements (report Table 4.1),
deck displacement, deck stresses, EMTL, fatigue (Matsui, Miner) with every figure, and an index
of the figures.  Sections without data in the file say so instead of failing, so the report of a
traffic-only run or of a failed run can still be written.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import logging
import sys
import tempfile
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from cosim.core.errors import ConfigError
from cosim.core.units import KMH_PER_MS, KN
from cosim.io import layout as L
from cosim.io.reader import Results, finished_meanwhile
from cosim.io.summary import element_extremes, fatigue_summary, node_extremes
from cosim.viz.format import fmt_si

log = logging.getLogger(__name__)

CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1180px;padding:0 24px 48px;
color:#1b1f24;line-height:1.45}
h1{font-size:1.7em;margin:24px 0 4px}h2{font-size:1.3em;border-bottom:2px solid #c9d1d9;padding-bottom:3px;margin-top:34px}
h3{font-size:1.05em;margin-top:20px}
table{border-collapse:collapse;margin:8px 0 14px;font-size:.86em}
th,td{border:1px solid #c9d1d9;padding:3px 8px;text-align:right}th{background:#f0f3f6}
td.l,th.l{text-align:left}
pre{background:#f6f8fa;border:1px solid #d0d7de;padding:10px;overflow-x:auto;font-size:.82em}
figure{margin:14px 0 22px}figure img{max-width:100%;border:1px solid #e1e4e8}
figcaption{font-size:.86em;color:#444;margin-top:3px}
.status{padding:12px 16px;border-radius:6px;font-weight:bold;font-size:1.15em;margin:14px 0}
.ok{background:#dafbe1;border:2px solid #2da44e;color:#116329}
.bad{background:#ffebe9;border:2px solid #cf222e;color:#82071e}
.missing{color:#6e7781;font-style:italic}
.note{font-size:.86em;color:#444}
nav a{margin-right:12px;font-size:.9em}
"""

SECTIONS = (
    ("status", "Status"),
    ("provenance", "Provenance"),
    ("scenario", "Scenario"),
    ("modes", "Bridge and modal properties"),
    ("traffic", "Traffic"),
    ("wheels", "Road and dynamic wheel loads"),
    ("extremes", "Extremes at the representative nodes and elements"),
    ("displacement", "Deck displacement"),
    ("stress", "Deck stresses"),
    ("emtl", "Equivalent moving traffic load (EMTL)"),
    ("fatigue", "Fatigue"),
    ("figures", "Index of figures"),
)

TRAFFIC_FIGURES = (("space_time.png", "Space-time diagram of each lane with the vehicle classes (report Fig. 3.4)."),
                   ("vehicles_on_bridge.png", "Vehicles of each class on the bridge, and the mass on it."))


def _e(v: Any) -> str:
    return html.escape(str(v))


def _table(header: list[str], rows: Iterable[list[Any]], left: int = 1) -> str:
    """An HTML table; the first ``left`` columns are left-aligned."""
    th = "".join(f'<th class="l">{_e(h)}</th>' if i < left else f"<th>{_e(h)}</th>" for i, h in enumerate(header))
    body = []
    for r in rows:
        body.append("<tr>" + "".join(f'<td class="l">{_e(c)}</td>' if i < left else f"<td>{_e(c)}</td>"
                                      for i, c in enumerate(r)) + "</tr>")
    return f"<table><thead><tr>{th}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _kv(rows: list[tuple[str, Any]]) -> str:
    return _table(["quantity", "value"], [[k, v] for k, v in rows if v is not None], left=2)


def _not_computed() -> str:
    """The note of a run whose modes carry no deck stress (its stored stresses are 0 Pa, not a result)."""
    return ('<p class="missing">Deck stresses not computed: a beam bridge needs bridge.section_modulus '
            "(a modal file, a /stress dataset or the deck material); the stored stresses are 0 Pa.</p>")


def _missing(what: str) -> str:
    return f'<p class="missing">Not in this file: {_e(what)}.</p>'


def _img(path: Path, caption: str, anchor: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure id="{_e(anchor)}"><img alt="{_e(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(caption)} <code>{_e(path.name)}</code></figcaption></figure>")


# ----------------------------------------------------------------------------------------------
# sections
# ----------------------------------------------------------------------------------------------

def _status(res: Results) -> str:
    warnings = [w for w in str(res.attrs.get("warnings", "")).splitlines() if w]
    warn = "".join(f'<div class="status bad">WARNING: {_e(w)}</div>' for w in warnings)
    if res.complete:
        return '<div class="status ok">COMPLETE: the run finished cleanly.</div>' + warn
    if res.status == "killed":
        err = ("the process was killed (no error was recorded): the results below are the data up to the "
               "last flush of the results file")
    else:
        err = res.error or "no error text stored (the run may still be running, or was stopped)"
    return ('<div class="status bad">NOT COMPLETE: this run did not finish; the results below are partial.'
            f"<pre>{_e(err)}</pre></div>") + warn


def _provenance(res: Results) -> str:
    a = res.attrs
    rt = a.get("realtime_factor")
    rows: list[tuple[str, Any]] = [
        ("run name", res.name), ("results file", res.path.name),
        ("status", "complete" if res.complete else f"NOT COMPLETE ({res.status})"),
        ("error", res.error),
        ("run kind", a.get("kind")),
        ("cosim version", a.get("cosim_version")), ("results format version", a.get("format_version")),
        ("created (UTC)", a.get("created")),
        ("seed (run.seed)", a.get("seed")),
        ("traffic source", a.get("traffic_source")),
        ("SUMO version", a.get("sumo_version")), ("SUMO seed", a.get("sumo_seed")),
        ("structural time step dt [s]", fmt_si(a.get("dt")) if a.get("dt") is not None else None),
        ("traffic step [s]", a.get("traffic_step")),
        ("warm-up [s]", a.get("warmup")), ("recorded duration [s]", a.get("duration")),
        ("modes", a.get("n_modes")),
        ("road roughness", None if a.get("roughness_label") is None else
         f"{a.get('roughness_label')} (phi(n0) = {fmt_si(a.get('roughness_phi0'))} m^3/cycle)"),
        ("wall time [s]", fmt_si(a.get("wall_time_s")) if a.get("wall_time_s") is not None else None),
        ("real-time factor (simulated / wall time)", fmt_si(rt) if rt is not None else None),
    ]
    t = [a.get(f"us_per_step_{k}") for k in ("traffic", "contact", "solve", "recorders")]
    if any(v is not None for v in t):
        rows.append(("time per step: traffic / contact / solve / recorders [µs]",
                     " / ".join(fmt_si(v, 3) for v in t)))
    if a.get("vehicles_entered") is not None:
        rows.append(("vehicles entered / left the coupled system", f"{a.get('vehicles_entered')} / {a.get('vehicles_left')}"))
    return _kv(rows)


DECK_KIND = {"plate": "plate (shell) elements", "beam": "a beam (two node rows)"}
"""What the ``/bridge`` attribute ``kind`` means, for the report (``plate`` is also the prototype's deck, not only
``bridge.model = "plate"``)."""


def _bridge_model(res: Results) -> str | None:
    """``bridge.model`` of the run's scenario text (None when the file has none or it does not parse)."""
    try:
        model = tomllib.loads(res.scenario).get("bridge", {}).get("model")
    except (tomllib.TOMLDecodeError, AttributeError):
        return None
    return model if isinstance(model, str) else None


def _modes(res: Results, max_rows: int = 100) -> str:
    f = res.frequencies
    if f is None or f.size == 0:
        return _missing("bridge modes (/bridge/frequencies)")
    ba = res.bridge_attrs
    out = []
    ng, nx = res.grid_y, res.grid_x
    kind = ba.get("kind")
    info: list[tuple[str, Any]] = [("bridge model (bridge.model)", _bridge_model(res)),
                                   ("deck modelled as", DECK_KIND.get(kind, kind)), ("mode source", ba.get("source")),
                                   ("number of modes", f.size)]
    if nx is not None and ng is not None:
        info.append(("deck plan [m]", f"{np.ptp(nx):.2f} long x {np.ptp(ng):.2f} wide"))
        info.append(("deck grid (columns x rows)", f"{nx.size} x {ng.size}"))
    if res.node_ids is not None:
        info.append(("deck nodes / elements", f"{res.node_ids.size} / {0 if res.element_ids is None else res.element_ids.size}"))
    sx = res.support_x
    if sx is not None:
        info.append(("support lines x [m]", ", ".join(f"{v:.2f}" for v in sx)))
    out.append(_kv(info))
    damp = res.damping
    kind = res.mode_kind or [""] * f.size
    part = res.participation
    header = ["mode", "frequency [Hz]", "period [s]", "damping [%]", "kind",
              "Γ Ux [kg^0.5]", "Γ Uy [kg^0.5]", "Γ Uz [kg^0.5]", "Γ Rx [kg^0.5 m]", "Γ Ry [kg^0.5 m]", "Γ Rz [kg^0.5 m]"]
    rows = []
    for k in range(min(f.size, max_rows)):
        p = part[k] if part is not None and part.shape[0] > k else np.full(6, np.nan)
        rows.append([k + 1, f"{f[k]:.4g}", f"{1.0 / f[k]:.4g}" if f[k] > 0 else "–",
                     "–" if damp is None else f"{100 * damp[k]:.3g}", kind[k] if k < len(kind) else "",
                     *[fmt_si(v) for v in p]])
    out.append("<h3>Modal frequencies, periods and participation factors (report Table 3.1)</h3>")
    out.append(_table(header, rows, left=1))
    if f.size > max_rows:
        out.append(f'<p class="note">{f.size - max_rows} higher modes not listed.</p>')
    out.append('<p class="note">Participation factors Γ = φᵀ M r of the mass-normalised modes (rotations about '
               "the global origin); their squares are the effective modal masses.</p>")
    return "".join(out)


def _traffic(res: Results, figs: dict[str, Path]) -> str:
    ta = res.traffic_attrs
    if not ta and not res.has("traffic"):
        return _missing("traffic (/traffic)")
    v = ta.get("measured_mean_speed")
    rows: list[tuple[str, Any]] = [
        ("lanes", ta.get("lanes")), ("periodic (ring) road", ta.get("periodic")),
        ("approach / bridge / exit [m]", None if ta.get("bridge") is None else
         f"{fmt_si(ta.get('approach'))} / {fmt_si(ta.get('bridge'))} / {fmt_si(ta.get('exit'))}"),
        ("lane width [m]", ta.get("lane_width")),
        ("measured space-mean speed", None if v is None else f"{v:.2f} m/s ({KMH_PER_MS * v:.1f} km/h)"
         if np.isfinite(v) else "none: no vehicle on the road in the recorded time"),
        ("measured density [veh/km/lane]", None if ta.get("measured_density") is None else f"{ta['measured_density']:.2f}"),
        ("measured flow [veh/h/lane]", None if ta.get("measured_flow") is None else f"{ta['measured_flow']:.0f}"),
        ("teleports (SUMO)", ta.get("teleports")), ("collisions (SUMO)", ta.get("collisions")),
    ]
    written = [r for r in rows if r[1] is not None]
    out = [_kv(rows) if written else _missing("the traffic statistics (/traffic attributes, written when the run "
                                              "ends)")]
    by = res.vehicles_by_class()
    if by:
        total = sum(by.values())
        out.append("<h3>Vehicles by class</h3>")
        out.append(_table(["class", "vehicles", "share [%]"],
                          [[c, n, f"{100 * n / total:.1f}"] for c, n in sorted(by.items())] + [["total", total, "100.0"]]))
    else:
        out.append(_missing("the vehicles table (/traffic/vehicles)"))
    for name, cap in TRAFFIC_FIGURES:
        if name in figs:
            out.append(_img(figs[name], cap, f"fig-{name[:-4]}"))
    fit = res.traffic_fit
    if fit is not None:
        out.append(_site_fit(fit, ta, figs))
    elif res.attrs.get("traffic_source") == "site":
        out.append(_missing("the fit to the site data (/traffic/fit, written when the run ends)"))
    veh = _figure_section("vehicles", figs, "")
    if "missing" not in veh:
        out.append("<h3>Vehicle contact forces</h3>" + veh)
    return "".join(out)


def _site_fit(fit: np.ndarray, ta: dict[str, Any], figs: dict[str, Path]) -> str:
    """The fit of site traffic to its site data (``/traffic/fit``): headline numbers, speeds, heavy
    vehicles, lane shares and the site figures."""
    from cosim.viz.site import GEH_LIMIT, SITE_FIGURES

    def rows(metric: str) -> np.ndarray:
        return fit[fit["metric"] == metric.encode()]

    def f(x: Any, p: str = ".3g") -> str:
        return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, p)

    out = ["<h3>Fit to the site data</h3>",
           ('<p class="note">A virtual detector (one SUMO induction loop per lane at the bridge entrance) recorded '
            "every vehicle of the recorded time; the counts are compared per lane x class x count interval (the "
            "intervals wholly inside the recorded time) by the GEH statistic of the hourly-equivalent flows.</p>")]
    share, total = rows("geh_share_below_5"), rows("total_flow")
    head: list[tuple[str, Any]] = []
    if len(share):
        head.append((f"counts with GEH < {GEH_LIMIT:g}", f"{100 * share['statistic'][0]:.1f} % of {share['n_site'][0]}"))
    else:  # a window shorter than a count interval, or across parts of two
        head.append((f"counts with GEH < {GEH_LIMIT:g}",
                     "none compared: no count interval lies wholly inside the recorded time"))
    if len(total):
        head.append(("vehicles simulated / counted", (f"{total['n_sim'][0]} / {total['n_site'][0]} "
                                                      f"({100 * total['statistic'][0]:+.2f} %)")))
    g = rows("gross_weight_ks")
    no_heavy = len(g) and (g["n_sim"][0] <= 0 or not np.isfinite(g["statistic"][0]))
    if len(g):
        head.append(("heavy-vehicle gross weight, KS D",
                     f"none: no heavy vehicle crossed in the recorded time ({g['n_site'][0]} WIM records)" if no_heavy
                     else f"{g['statistic'][0]:.3f} ({g['n_sim'][0]} vehicles against {g['n_site'][0]} WIM records)"))
    a = rows("axle_count_ks")
    if len(a):
        head.append(("axle count, KS D", "none: no heavy vehicle crossed" if no_heavy else f(a["statistic"][0], ".3f")))
    sk = rows("wim_skipped")
    if len(sk):
        head.append(("WIM records skipped (unrepresentable)", f"{int(sk['statistic'][0])} of {sk['n_site'][0]}"))
    if "site_trucks" in ta:
        head.append(("heavy vehicles", str(ta["site_trucks"])))
    out.append(_kv(head))
    m, sd, ks = rows("speed_mean"), rows("speed_sd"), rows("speed_ks")
    if len(m):
        out.append("<h4>Speeds at the bridge entrance</h4>")
        out.append(_table(["lane", "class", "site mean [m/s]", "simulated", "rel. diff [%]", "site sd [m/s]",
                           "simulated", "KS D", "vehicles"],
                          [[int(r["lane"]), r["cls"].decode(), f(r["site"]), f(r["sim"]), f(100 * r["statistic"] / r["site"], "+.1f"),
                            f(s["site"]), f(s["sim"]), f(k["statistic"], ".3f"), int(r["n_sim"])]
                           for r, s, k in zip(m, sd, ks)], left=2))
    ls = rows("lane_share")
    if len(ls):
        out.append("<h4>Lane shares per class</h4>")
        out.append(_table(["class", "lane", "site share", "simulated", "difference", "site vehicles", "simulated"],
                          [[r["cls"].decode(), int(r["lane"]), f(r["site"], ".3f"), f(r["sim"], ".3f"),
                            f(r["statistic"], "+.3f"), int(r["n_site"]), int(r["n_sim"])] for r in ls], left=2))
    c = rows("count_hourly")
    if len(c):
        worst = c[np.argsort(-c["statistic"])[:5]]
        out.append("<h4>Largest GEH of the counts</h4>")
        out.append(_table(["lane", "class", "interval start [h]", "counted [veh/h]", "simulated [veh/h]", "GEH"],
                          [[int(r["lane"]), r["cls"].decode(), f(r["t_start"] / 3600.0, ".2f"), f(r["site"], ".0f"),
                            f(r["sim"], ".0f"), f(r["statistic"], ".2f")] for r in worst], left=2))
    for name, cap in SITE_FIGURES:
        if name in figs:
            out.append(_img(figs[name], cap, f"fig-{name[:-4]}"))
    return "".join(out)


def _source_note(src: str) -> str:
    where = {"every step": "exact extremes over every structural step (/nodes/displacement_min ...: the modes "
                           "plus, with the static correction, the full residual of the truncated modes)",
             "envelope": "envelopes (/envelopes)"}.get(src, "stored histories at the output rate (no envelopes)")
    return f'<p class="note">From the {where}.</p>'


def _deck_field_note(res: Results) -> str:
    """How the deck-wide envelopes took the residual of the truncated modes, and what that is known to cost."""
    if not res.has("envelopes"):
        return ""
    ba = res.bridge_attrs
    if not ba.get("static_correction", False):
        text = ("Deck-wide envelopes from the modes only (no static correction): the local slab bending under "
                "the wheels is not in them.")
    elif float(ba.get("correction_tile", 0.0) or 0.0) > 0:
        text = (f"Deck-wide envelopes with the block low-rank residual (tiles of {float(ba['correction_tile']):g} m, "
                f"{int(ba.get('correction_tile_rank', 0))} basis vectors per tile): on the prototype within 0.5 % of "
                "the exact envelopes at every element above 10 % of the peak (docs/local_stress.md).")
    elif not np.isfinite(float(ba.get("correction_radius", np.nan))):
        text = "Deck-wide envelopes with the full residual of the truncated modes (exact)."
    else:
        rank = int(ba.get("correction_rank", 0) or 0)
        far = f" and {rank} residual modes beyond it" if rank else ""
        text = (f"Deck-wide envelopes with the residual of the truncated modes within "
                f"{float(ba['correction_radius']):g} m of each wheel{far}: within a few per cent under the wheels, "
                "but on the prototype up to about half of a component's peak 2-11 m from them; the representative "
                "elements' extremes above are exact, and bridge.correction_tile = 4 gives the whole map within "
                "0.5 % (docs/local_stress.md).")
    return f'<p class="note">{_e(text)}</p>'


def _extremes(res: Results) -> str:
    nodes, elems = node_extremes(res), element_extremes(res)
    no_stress = not res.stress_computed
    if no_stress:
        elems = []
    if not nodes and not elems:
        return _missing("histories at representative nodes or elements")
    out = []
    nd = [r for r in nodes if "vertical" in r]
    if nd:
        src = nd[0]["source"]
        out.append("<h3>Representative nodes: extreme absolute displacement</h3>")
        out.append(_table(
            ["node", "x [m]", "y [m]", "|vertical| max [m]", "time [s]", "|lateral| max [m]", "time [s]",
             "|torsional| max [rad]", "time [s]"],
            [[r["id"], f"{r['x']:.2f}", f"{r['y']:.2f}", fmt_si(r["vertical"]), fmt_si(r["vertical_time"]),
              fmt_si(r["lateral"]), fmt_si(r["lateral_time"]), fmt_si(r["torsional"]), fmt_si(r["torsional_time"])]
             for r in nd]))
        out.append(_source_note(src))
    if elems:
        src = elems[0]["source"]
        out.append("<h3>Representative elements: extreme absolute stress</h3>")
        out.append(_table(
            ["element", "surface", "x [m]", "y [m]", "|σxx| max [Pa]", "time [s]", "|σyy| max [Pa]", "time [s]",
             "|τxy| max [Pa]", "time [s]"],
            [[r["id"], r["surface"], f"{r['x']:.2f}", f"{r['y']:.2f}", fmt_si(r["sigma_xx"]), fmt_si(r["sigma_xx_time"]),
              fmt_si(r["sigma_yy"]), fmt_si(r["sigma_yy_time"]), fmt_si(r["tau_xy"]), fmt_si(r["tau_xy_time"])]
             for r in elems], left=2))
        out.append(_source_note(src))
    # the report's Table 4.1: the largest of each quantity over the representative nodes / elements
    rough = res.attrs.get("roughness_label")
    row: list[Any] = [res.name if rough is None else f"{res.name} (roughness {rough})"]
    hdr = ["run"]
    for key, label in (("vertical", "vertical [m]"), ("torsional", "torsional [rad]")):
        if nd:
            r = max(nd, key=lambda r: r[key])
            row += [fmt_si(r[key]), f"node {r['id']}, t = {fmt_si(r[key + '_time'])} s"]
            hdr += [label, "where, when"]
    if elems:
        normal = [(r[c], r[c + "_time"], r["id"], r["surface"], c) for r in elems for c in ("sigma_xx", "sigma_yy")]
        v, t, i, s, c = max(normal, key=lambda z: z[0])
        row += [fmt_si(v), f"element {i} {s} {c}, t = {fmt_si(t)} s"]
        r = max(elems, key=lambda r: r["tau_xy"])
        row += [fmt_si(r["tau_xy"]), f"element {r['id']} {r['surface']}, t = {fmt_si(r['tau_xy_time'])} s"]
        hdr += ["normal stress [Pa]", "where, when", "shear stress [Pa]", "where, when"]
    if no_stress:
        out.append(_not_computed())
    out.append("<h3>Extreme absolute values (as in the report's Table 4.1)</h3>")
    out.append(_table(hdr, [row], left=1))
    return "".join(out)


PUBLISHED_DLC = "0.05-0.3 for heavy vehicles on highways (Cebon 1999, Handbook of Vehicle-Road Interaction, ch. 8; OECD DIVINE 1998)"


def _wheels(res: Results) -> str:
    """The road (profile, IRI) and the dynamic wheel loads per class, beside published measured DLC."""
    out = []
    road = res.group_attrs(L.ROAD) if res.has(L.ROAD) else {}
    lengths = np.atleast_1d(road.get("footprint_lengths", []))
    if road:
        out.append(_kv([
            ("road profile", f"{road.get('profile')} ({road.get('label')})"),
            ("phi(n0) [m^3/cycle]", fmt_si(road.get("phi0"))),
            ("IRI left / right track [m/km] (Golden Car, ASTM E1926)",
             f"{float(road.get('iri_left', np.nan)):.2f} / {float(road.get('iri_right', np.nan)):.2f}"),
            ("IRI that Eq. 6a assigns to phi(n0) [m/km]", f"{float(road.get('iri_implied', np.nan)):.2f}"),
            ("tyre footprint (road.footprint)", (f"{road.get('footprint')}: contact lengths "
             f"{', '.join(f'{x:g}' for x in lengths)} m" if len(lengths) else
             f"{road.get('footprint')} (the contact lengths used are written when the run ends)")),
        ]))
    elif res.attrs.get("kind") == "traffic":  # the traffic alone: no road profile, no tyres
        return _missing("the road profile and the dynamic wheel loads (a traffic-only run)")
    elif res.attrs.get("roughness_label") == "none":
        out.append("<p>Smooth road (no roughness).</p>")
    else:
        out.append(_missing("the road profile (/road)"))
    cls = res.get(L.WL_CLASSES)
    if cls is None:
        return "".join(out) + _missing("dynamic wheel loads (/wheel_loads)")
    names = [c.decode() if isinstance(c, bytes) else str(c) for c in cls]
    cols = [res.get(x) for x in (L.WL_CLASS_VEHICLES, L.WL_CLASS_DLC, L.WL_CLASS_PEAK, L.WL_CLASS_AIR,
                                 L.WL_CLASS_LIFTOFFS)]
    rows = [[n, int(cols[0][i]), f"{cols[1][i]:.3f}", f"{cols[2][i]:.2f}", f"{100 * cols[3][i]:.2f}", int(cols[4][i])]
            for i, n in enumerate(names) if cols[0][i] > 0]
    if not rows:  # the table is filled when the run ends; a complete run with none had no vehicle
        if not res.complete:
            return "".join(out) + _missing("dynamic wheel loads (/wheel_loads, written when the run ends)")
        return "".join(out) + "<p>No vehicle was on the road in the recorded time: no dynamic wheel loads.</p>"
    a = res.attrs
    out.append(_table(["class", "vehicles", "DLC (std F / G)", "peak F / G", "time in the air [%]", "lift-offs"], rows))
    tmin = a.get("tyre_force_min")
    out.append(f"<p class='note'>Tyres transmit compression only: smallest tyre force "
               f"{'n/a' if tmin is None else fmt_si(tmin)} N; {a.get('liftoffs', 'n/a')} lift-offs. "
               f"Measured DLC: {_e(PUBLISHED_DLC)}.</p>")
    return "".join(out)


def _figure_section(section: str | tuple[str, ...], figs: dict[str, Path], what: str) -> str:
    from cosim.viz.deck import FIGURES

    sections = (section,) if isinstance(section, str) else section
    parts = [_img(figs[s.name], s.caption, f"fig-{s.name[:-4]}") for s in FIGURES
             if s.section in sections and s.name in figs]
    return "".join(parts) if parts else _missing(what)


def _emtl(res: Results, figs: dict[str, Path]) -> str:
    """The extreme EMTL over the deck as a number (report 2.5, Table 4.2), where and when, then the figures."""
    env, when = res.envelope("emtl_min"), res.envelope("emtl_min_time")
    ids, xyz = res.node_ids, res.node_xyz
    if env is None or ids is None or xyz is None or env.size != ids.size or not np.any(np.isfinite(env)):
        return _missing("the EMTL envelope (/envelopes/emtl_min)") + _figure_section("emtl", figs, "EMTL")
    i = int(np.nanargmin(env))
    t = None if when is None or not np.isfinite(when[i]) else f"{fmt_si(float(when[i]))}"
    rows: list[tuple[str, Any]] = [
        ("extreme (most negative) EMTL over the deck [N]", f"{fmt_si(float(env[i]))} ({float(env[i]) / KN:.1f} kN)"),
        ("at node", int(ids[i])),
        ("at (x, y) [m]", f"({xyz[i, 0]:.2f}, {xyz[i, 1]:.2f})"),
        ("time [s]", t),
        ("nodes ever loaded downward", f"{int(np.sum(env < 0))} of {env.size}"),
    ]
    note = ("<p class='note'>EMTL: every wheel's tyre force (static share included) spread to the four nodes of the "
            "deck element under it by bilinear weights and summed per node, negative downward (report 2.5, Eq. 10-11; "
            "compare Table 4.2).</p>")
    return _kv(rows) + note + _figure_section("emtl", figs, "EMTL")


def _fatigue(res: Results, figs: dict[str, Path]) -> str:
    fs = fatigue_summary(res)
    if fs is None:
        return _missing("fatigue results (/fatigue/damage_per_hour)")
    pf0 = fs.get("P_f0")
    rows: list[tuple[str, Any]] = [
        ("fatigue punching-shear strength P_f0 [N]", None if pf0 is None else f"{fmt_si(pf0)} ({float(pf0) / KN:.1f} kN)"),
        ("static punching-shear strength V_ps [N]", None if fs.get("V_ps") is None else fmt_si(fs["V_ps"])),
        ("reference load P0 [N]", None if fs.get("P0") is None else fmt_si(fs["P0"])),
        ("S-N constants C1, C2", None if fs.get("C1") is None else f"{fmt_si(fs['C1'])}, {fmt_si(fs.get('C2'))}"),
        ("t0 [s]", None if fs.get("t0") is None else fmt_si(fs["t0"])),
        ("strength preset", fs.get("strength")), ("cycle counting", fs.get("counting")),
        ("maximum hourly damage factor γ0 [1/h]", fmt_si(fs["max_damage_per_hour"])),
        ("at node", fs.get("max_damage_node")),
        ("at (x, y) [m]", None if "max_damage_x" not in fs else f"({fs['max_damage_x']:.2f}, {fs['max_damage_y']:.2f})"),
        ("shortest fatigue life [years]", None if "min_life_years" not in fs else fmt_si(fs["min_life_years"])),
        ("shortest life at node", fs.get("min_life_node")),
        ("maximum γ0 with passage counting [1/h]", None if "max_damage_per_hour_passage" not in fs
         else fmt_si(fs["max_damage_per_hour_passage"])),
        ("maximum γ0 with rainflow counting [1/h]", None if "max_damage_per_hour_rainflow" not in fs
         else fmt_si(fs["max_damage_per_hour_rainflow"])),
    ]
    return _kv(rows) + _figure_section("fatigue", figs, "fatigue figures")


def _index(figs: dict[str, Path]) -> str:
    from cosim.viz.deck import FIGURES
    from cosim.viz.site import SITE_FIGURES

    caps = dict(TRAFFIC_FIGURES)
    caps.update(SITE_FIGURES)
    caps.update({s.name: s.caption for s in FIGURES})
    items = [f'<li><a href="#fig-{_e(n[:-4])}">{_e(n)}</a>: {_e(caps.get(n, ""))}</li>' for n in figs]
    return f"<ul>{''.join(items)}</ul>" if items else _missing("figures")


# ----------------------------------------------------------------------------------------------
# the report
# ----------------------------------------------------------------------------------------------

def report_html(res: Results, figures: dict[str, Path]) -> str:
    """The report page of an open results file with the given figures (file name -> PNG path)."""
    body = {
        "status": _status(res),
        "provenance": _provenance(res),
        "scenario": f"<pre>{_e(res.scenario)}</pre>" if res.scenario else _missing("the scenario text"),
        "modes": _modes(res),
        "traffic": _traffic(res, figures),
        "wheels": _wheels(res),
        "extremes": _extremes(res),
        "displacement": _deck_field_note(res) + _figure_section(("deck", "displacement"), figures,
                                                                  "deck displacements"),
        "stress": _not_computed() if not res.stress_computed else
        _deck_field_note(res) + _figure_section("stress", figures, "deck stresses"),
        "emtl": _emtl(res, figures),
        "fatigue": _fatigue(res, figures),
        "figures": _index(figures),
    }
    nav = "".join(f'<a href="#{k}">{_e(t)}</a>' for k, t in SECTIONS)
    secs = "".join(f'<section id="{k}"><h2>{_e(t)}</h2>{body[k]}</section>' for k, t in SECTIONS)
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    title = f"cosim report: {res.name}"
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title>'
            f"<style>{CSS}</style></head><body><h1>{_e(title)}</h1>"
            f'<p class="note">Bridge-traffic co-simulation results <code>{_e(res.path.name)}</code>; '
            f"report written {now}.</p><nav>{nav}</nav>{secs}</body></html>")


def write_report(results_path: str | Path, out_dir: str | Path | None = None,
                 figures: Iterable[str | Path] | None = None) -> Path:
    """Write the self-contained HTML report of a results file.

    Parameters
    ----------
    results_path
        The results file (complete or partial).
    out_dir
        Folder of the report (default: the results file's folder).  The page is
        ``<out_dir>/<stem>_report.html``.
    figures
        PNG files already written by :func:`cosim.viz.traffic.run_figures` to embed; when None the
        figures are drawn afresh in a temporary folder (only the HTML page is kept).

    A partial file whose run finishes while the report is written (the run renames it to ``NAME.h5``) is
    reported from the finished file instead, with a warning: the page is ``NAME_report.html``.

    Returns
    -------
    Path
        The HTML file.

    Raises
    ------
    FileNotFoundError
        "results file not found: PATH" (before anything is written).
    ConfigError
        The file is not a cosim results file (:func:`check_results_file`; before anything is written).
    """
    results_path = Path(results_path)
    check_results_file(results_path)  # a missing file or another kind of file fails here, before any output
    Results(results_path).close()  # an unreadable one too, before the folder is made
    out = Path(out_dir) if out_dir is not None else results_path.parent
    out.mkdir(parents=True, exist_ok=True)
    page = out / f"{results_path.stem}_report.html"
    # one open file for the figures and the page (a second open by name would miss a renamed file)
    try:
        with Results(results_path) as res, tempfile.TemporaryDirectory(prefix="cosim-report-") as tmp:
            if figures is None:
                from cosim.viz.traffic import run_figures

                files = run_figures(res, Path(tmp))
            else:
                files = [Path(f) for f in figures]
            figs = {f.name: f for f in files if f.exists()}
            text = report_html(res, figs)
    except Exception:
        if finished_meanwhile(results_path) is None:
            raise
    final = finished_meanwhile(results_path)
    if final is not None:
        # the run closed its partial file while it was read: the closing rewrites metadata the reader held
        # (h5py then fails, "invalid dataset size"), and the finished file has the whole run anyway
        log.warning("the run finished while the report of %s was written: reporting the finished file %s",
                    results_path.name, final)
        return write_report(final, out_dir)
    page.write_text(text, encoding="utf-8")
    log.info("report: %s", page)
    return page


def run_report(path: str | Path, out_dir: str | Path | None = None) -> int:
    """CLI entry (``cosim report RESULT.h5 [-d DIR]``): write the report; returns the exit code.

    0 when the report was written (also for a run that is NOT COMPLETE, which the page and the
    printed line say); 2 if the file does not exist ("results file not found: PATH" on stderr) or
    is not a cosim results file (:func:`check_results_file`: another HDF5 file, such as a modal
    file, or no HDF5 file at all; the path, the attribute and why on stderr), 1 if it cannot be read.
    """
    p = Path(path)
    try:
        page = write_report(p, out_dir)
        with Results(finished_meanwhile(p) or p) as res:
            complete = res.complete
    except FileNotFoundError as exc:
        print(f"cosim: error: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"cosim: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.filename is not None and Path(exc.filename) != p:  # the page or a figure, not the results file
            print(f"cosim: error: cannot write the report: {exc.filename}: {exc.strerror}", file=sys.stderr)
            return 2
        print(f"cosim: error: cannot read {p}: {exc}", file=sys.stderr)
        return 1
    print(f"report: {page}" + ("" if complete else "  (run NOT COMPLETE)"))
    return 0


_OTHER_FORMATS = {"cosim-modes": "a cosim modal file (cosim modes -o)",
                  "cosim-residual": "a cosim static-correction file",
                  "cosim-residual-lowrank": "a cosim static-correction file",
                  "cosim-residual-tiles": "a cosim static-correction file"}
_WHAT = "cosim report reads the results file of cosim run or cosim traffic"
_RESULTS_KINDS = ("cosim", "traffic")
_ROOT_FORMAT_VERSION, _ROOT_COMPLETE, _ROOT_KIND = (L.ROOT.key(k) for k in ("format_version", "complete", "kind"))


def _plain(v: Any) -> Any:
    return v.decode(errors="replace") if isinstance(v, bytes) else v


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    """Whether ``path`` holds the HDF5 signature where the format puts its superblock: at byte 0, 512,
    1024, 2048, ... (what ``H5Fis_accessible`` looks for)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        offset = 0
        while offset + len(_HDF5_SIGNATURE) <= size:
            fh.seek(offset)
            if fh.read(len(_HDF5_SIGNATURE)) == _HDF5_SIGNATURE:
                return True
            offset = 512 if offset == 0 else 2 * offset
    return False


def check_results_file(path: str | Path) -> None:
    """Refuse a file that is not a cosim results file (:mod:`cosim.io.layout`), before any output.

    A results file is an HDF5 file whose root carries ``format_version`` and ``complete`` (written when
    the file is opened, so a partial or killed run has them too; :data:`cosim.io.layout.ROOT`), no
    ``format`` attribute (which the other cosim files carry: modal, static correction) and, when present,
    ``kind`` ``"cosim"`` or ``"traffic"``.

    Parameters
    ----------
    path
        The file.

    Raises
    ------
    FileNotFoundError
        "results file not found: PATH".
    ConfigError
        Source the path, key the root attribute that tells (``(file)`` for a file that is not HDF5),
        message "not a cosim results file" and what it is.
    """
    from cosim.io.reader import open_results_file

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"results file not found: {p}")
    if not _is_hdf5(p):
        raise ConfigError(p, "(file)", p.name, f"not a cosim results file: not an HDF5 file; {_WHAT}")
    try:
        h5, _killed = open_results_file(p)
    except OSError:
        return  # an HDF5 file that cannot be opened: the reader's error (exit 1) says why
    try:
        names = set(h5.attrs)  # the root attribute names (a results file's values are read below)
        missing = [key for key in (_ROOT_FORMAT_VERSION, _ROOT_COMPLETE) if key not in names]
        if "format" in names:  # another cosim file (modal, static correction) names its format
            fmt = _plain(h5.attrs["format"])
            what = _OTHER_FORMATS.get(str(fmt), "another kind of HDF5 file")
            raise ConfigError(p, "format", str(fmt), f"not a cosim results file: {what}; {_WHAT}")
        if missing:
            raise ConfigError(p, missing[0], None, f"not a cosim results file: the root attribute {missing[0]} every "
                              f"results file carries is missing; {_WHAT}")
        kind = str(_plain(h5.attrs[_ROOT_KIND])) if _ROOT_KIND in names else "cosim"
        if kind not in _RESULTS_KINDS:
            what = ("the comparison of cosim compare-traffic (its figures and summary.csv are in its folder)"
                    if kind == "compare-traffic" else "the results file of a run has kind "
                    + " or ".join(repr(k) for k in _RESULTS_KINDS))
            raise ConfigError(p, "kind", kind, f"not a cosim results file: {what}; {_WHAT}")
    finally:
        h5.close()
