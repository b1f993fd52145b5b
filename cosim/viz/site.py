"""Figures of the fit of site traffic (``/traffic/fit``, ``/traffic/detections``, ``/traffic/site_wim``).

* :func:`count_figure`: counted against simulated hourly-equivalent flows of every lane x class x
  interval with the GEH = 5 band, and the flow over the day, counted and simulated;
* :func:`speed_figure`: the simulated spot speeds per lane and class over the site's (the WIM records'
  histogram, or the spot speeds' normal distribution);
* :func:`weight_figure`: the heavy vehicles' gross weights and axle counts against the WIM records'.

Every function returns a :class:`matplotlib.figure.Figure` (pyplot and the user's backend are never
touched); :func:`site_figures` writes them as PNG.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cosim.core.units import KN
from cosim.io import layout as L
from cosim.io.reader import Results

log = logging.getLogger(__name__)

GEH_LIMIT = 5.0
"""The acceptance limit of the GEH statistic (as :data:`cosim.site.fit.GEH_LIMIT`)."""
CLASS_COLOR = {"car": "tab:green", "light_truck": "tab:blue", "heavy_truck": "tab:red"}

SITE_FIGURES = (
    ("site_counts.png", ("Site fit: counted against simulated hourly flows of every lane x class x interval with "
                         "the GEH = 5 band, and the flow over the recorded time.")),
    ("site_speeds.png", "Site fit: simulated spot speeds at the bridge entrance per lane and class against the site's."),
    ("site_weights.png", ("Site fit: gross weights and axle counts of the heavy vehicles that crossed against the "
                          "WIM records.")),
)
"""The figures of site traffic: file name and caption."""


def _rows(fit: np.ndarray, metric: str) -> np.ndarray:
    return fit[fit["metric"] == metric.encode()]


def _dec(a: np.ndarray) -> np.ndarray:
    return np.array([x.decode() if isinstance(x, bytes) else str(x) for x in a], dtype=object)


def geh_band(c: np.ndarray, limit: float = GEH_LIMIT) -> tuple[np.ndarray, np.ndarray]:
    """Simulated flows ``m`` [veh/h] with ``GEH(m, c) = limit`` below and above counted flows ``c``.

    From ``2 (m - c)^2 = limit^2 (m + c)``: ``m - c = (g ± sqrt(g^2 + 16 g c)) / 4`` with ``g = limit^2``
    (the lower branch clipped at 0).
    """
    g = limit**2
    c = np.asarray(c, float)
    root = np.sqrt(g * g + 16.0 * g * c)
    return np.maximum(c + (g - root) / 4.0, 0.0), c + (g + root) / 4.0


def count_figure(fit: np.ndarray) -> Figure:
    """Counted against simulated hourly flows with the GEH band, and the total flow per interval."""
    r = _rows(fit, "count_hourly")
    fig = Figure(figsize=(12, 5), layout="constrained")
    ax, ax2 = fig.subplots(1, 2, width_ratios=(1, 1.5))
    if len(r) == 0:
        ax.text(0.5, 0.5, "no count interval lies wholly inside the recorded time", ha="center", transform=ax.transAxes)
        return fig
    cls = _dec(r["cls"])
    top = max(float(np.max(r["site"])), float(np.max(r["sim"])), 1.0) * 1.08
    c = np.linspace(0.0, top, 200)
    lo, hi = geh_band(c)
    ax.fill_between(c, lo, hi, color="0.9", label=f"GEH < {GEH_LIMIT:g}")
    ax.plot([0, top], [0, top], color="0.4", lw=0.8)
    for name in dict.fromkeys(cls.tolist()):
        m = cls == name
        ax.scatter(r["site"][m], r["sim"][m], s=12, color=CLASS_COLOR.get(name, "k"), label=name.replace("_", " "))
    share = _rows(fit, "geh_share_below_5")
    total = _rows(fit, "total_flow")
    title = "lane x class x interval"
    if len(share):
        title += f": {100 * share['statistic'][0]:.1f} % with GEH < {GEH_LIMIT:g}"
    ax.set(xlabel="counted hourly flow [veh/h]", ylabel="simulated hourly flow [veh/h]", xlim=(0, top), ylim=(0, top),
           title=title)
    ax.legend(fontsize=8, loc="upper left")
    # flow over the recorded time: all lanes and classes per interval
    iv = np.unique(r["interval"])
    t0 = np.array([r["t_start"][r["interval"] == k][0] for k in iv]) / 3600.0
    t1 = np.array([r["t_end"][r["interval"] == k][0] for k in iv]) / 3600.0
    site = np.array([r["n_site"][r["interval"] == k].sum() for k in iv], float) / (t1 - t0)
    sim = np.array([r["n_sim"][r["interval"] == k].sum() for k in iv], float) / (t1 - t0)
    edges = np.append(t0, t1[-1])
    ax2.stairs(site, edges, color="k", lw=1.5, label="counted")
    ax2.stairs(sim, edges, color="tab:orange", lw=1.2, label="simulated")
    t2 = "all lanes and classes"
    if len(total):
        t2 += f": {int(total['n_sim'][0])} simulated / {int(total['n_site'][0])} counted ({100 * total['statistic'][0]:+.2f} %)"
    ax2.set(xlabel="time of day [h]", ylabel="flow [veh/h]", title=t2)
    ax2.set_ylim(bottom=0)
    ax2.legend(fontsize=8)
    return fig


def speed_figure(fit: np.ndarray, det: np.ndarray, site_wim: np.ndarray | None) -> Figure:
    """Histograms of the simulated spot speeds per lane (rows) and class (columns) over the site's."""
    D = L.DETECTIONS.column
    lanes = sorted(set(det[D("lane")].tolist())) if det is not None and len(det) else [0]
    classes = list(dict.fromkeys(_dec(det[D("class")]).tolist())) if det is not None and len(det) else []
    classes = [c for c in ("car", "light_truck", "heavy_truck") if c in classes] + \
        [c for c in classes if c not in ("car", "light_truck", "heavy_truck")]
    fig = Figure(figsize=(3.6 * max(1, len(classes)), 2.6 * len(lanes)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(lanes), max(1, len(classes)), squeeze=False))
    ks = {(int(x["lane"]), x["cls"].decode()): x for x in _rows(fit, "speed_ks")}
    means = {(int(x["lane"]), x["cls"].decode()): x for x in _rows(fit, "speed_mean")}
    sds = {(int(x["lane"]), x["cls"].decode()): x for x in _rows(fit, "speed_sd")}
    dcls = _dec(det[D("class")]) if det is not None and len(det) else np.zeros(0, object)
    for i, lane in enumerate(lanes):
        for j, c in enumerate(classes):
            ax = axes[i, j]
            v = det[D("speed")][(det[D("lane")] == lane) & (dcls == c)] if len(dcls) else np.zeros(0)
            if len(v) == 0:
                ax.set_axis_off()
                continue
            key = (lane, c)
            ref = None
            if site_wim is not None and len(site_wim) and c == "heavy_truck":
                ref = site_wim["speed"][site_wim["lane"] == lane]
            lo = min(v.min(), ref.min() if ref is not None and len(ref) else v.min()) - 1.0
            hi = max(v.max(), ref.max() if ref is not None and len(ref) else v.max()) + 1.0
            bins = np.linspace(lo, hi, 25)
            ax.hist(v, bins=bins, density=True, color=CLASS_COLOR.get(c, "0.5"), alpha=0.55, label=f"simulated ({len(v)})")
            if ref is not None and len(ref):
                ax.hist(ref, bins=bins, density=True, histtype="step", color="k", lw=1.2, label=f"WIM ({len(ref)})")
            elif key in means and key in sds:
                m, s = float(means[key]["site"]), float(sds[key]["site"])
                if s > 0:
                    x = np.linspace(lo, hi, 200)
                    ax.plot(x, np.exp(-0.5 * ((x - m) / s) ** 2) / (s * np.sqrt(2 * np.pi)), color="k", lw=1.2,
                            label="site normal")
            title = f"lane {lane}, {c.replace('_', ' ')}"
            if key in ks and key in means:
                title += f"\nmean {means[key]['sim']:.1f} / {means[key]['site']:.1f} m/s, KS D {ks[key]['statistic']:.2f}"
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("speed [m/s]", fontsize=8)
            ax.set_ylabel("density [s/m]", fontsize=8)
            ax.legend(fontsize=7)
    return fig


def weight_figure(fit: np.ndarray, det: np.ndarray, site_wim: np.ndarray) -> Figure:
    """Gross weights (histograms and distribution functions) and axle counts of the heavy vehicles that
    crossed against the WIM records."""
    D = L.DETECTIONS.column
    hv = det[det[D("wim")] == 1] if det is not None and len(det) else np.zeros(0, dtype=L.DETECTIONS.column_dtype())
    sim, ref = hv[D("gross_weight")] / KN, site_wim["gross_weight"] / KN
    fig = Figure(figsize=(14, 4.2), layout="constrained")
    a1, a2, a3 = fig.subplots(1, 3)
    if len(ref) == 0:
        a1.text(0.5, 0.5, "no WIM records", ha="center", transform=a1.transAxes)
        return fig
    bins = np.linspace(0.0, max(ref.max(), sim.max() if len(sim) else 0.0) * 1.05, 40)
    a1.hist(ref, bins=bins, density=True, histtype="step", color="k", lw=1.3, label=f"WIM records ({len(ref)})")
    if len(sim):
        a1.hist(sim, bins=bins, density=True, color="tab:red", alpha=0.5, label=f"simulated ({len(sim)})")
    a1.set(xlabel="gross weight [kN]", ylabel="density [1/kN]", title="gross weight")
    a1.legend(fontsize=8)
    for x, lab, col in ((np.sort(ref), "WIM records", "k"), (np.sort(sim), "simulated", "tab:red")):
        if len(x):
            a2.step(x, np.arange(1, len(x) + 1) / len(x), where="post", color=col, label=lab)
    if len(sim) == 0:
        a1.text(0.5, 0.5, "no heavy vehicle crossed\nin the recorded time", ha="center", va="center",
                transform=a1.transAxes, bbox={"facecolor": "white", "edgecolor": "0.5"})
    r = _rows(fit, "gross_weight_ks")
    title = "distribution function"
    if len(r) and np.isfinite(r["statistic"][0]):
        title += f": KS D = {r['statistic'][0]:.3f}"
    elif len(sim) == 0:
        title += ": no heavy vehicle to compare"
    a2.set(xlabel="gross weight [kN]", ylabel="cumulative share [-]", title=title, ylim=(0, 1))
    a2.legend(fontsize=8)
    rows = _rows(fit, "axle_count_share")
    if len(rows):
        k = np.array([int(x) for x in _dec(rows["cls"])])
        w = 0.4
        a3.bar(k - w / 2, rows["site"], width=w, color="0.6", label="WIM records")
        a3.bar(k + w / 2, rows["sim"], width=w, color="tab:red", alpha=0.7, label="simulated")
        a3.set_xticks(k)
        ks = _rows(fit, "axle_count_ks")
        a3.set(xlabel="axles [-]", ylabel="share [-]",
               title="axle count" + (f": KS D = {ks['statistic'][0]:.3f}" if len(ks) and np.isfinite(ks["statistic"][0])
                                     else ": no heavy vehicle to compare" if len(sim) == 0 else ""))
        a3.legend(fontsize=8)
    return fig


def site_figures(res: Results, out_dir: Path) -> list[Path]:
    """Write the site figures of an open results file with ``/traffic/fit`` into ``out_dir``."""
    fit = res.traffic_fit
    if fit is None:
        return []
    det, wim = res.detections, res.site_wim
    files = []
    for name, make in (("site_counts.png", lambda: count_figure(fit)),
                       ("site_speeds.png", lambda: speed_figure(fit, det, wim)),
                       ("site_weights.png", lambda: weight_figure(fit, det, wim))):
        if name != "site_counts.png" and det is None:
            continue
        if name == "site_weights.png" and (wim is None or len(wim) == 0):
            continue
        fig = make()
        path = Path(out_dir) / name
        fig.savefig(path, dpi=150)
        files.append(path)
    return files
