"""Traffic figures of a results file and of a ``cosim compare-traffic`` file; every figure of a run.

Every figure has labelled axes with units; figures are written as PNG at 150 dpi.  They are
:class:`matplotlib.figure.Figure` objects saved directly: pyplot and the user's backend are never
touched.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cosim.core.units import KMH_PER_MS, KN, TONNE
from cosim.io import layout as L
from cosim.io.comparison import load_comparison, members
from cosim.io.reader import Results, finished_meanwhile, opened

log = logging.getLogger(__name__)

CLASS_STYLE = {
    "heavy_truck": dict(marker=".", color="tab:red", label="heavy truck", s=9),
    "light_truck": dict(marker="o", facecolors="none", edgecolors="tab:blue", label="light truck", s=12),
    "car": dict(marker="+", color="tab:green", label="light car", s=12),
}


def lane_name(lane: int, lanes: int) -> str:
    """Human name of a lane (0 = rightmost = slow lane)."""
    if lanes == 3:
        return ("slow lane (0)", "middle lane (1)", "fast lane (2)")[lane]
    return f"lane {lane}"


def space_time_figure(res: Results, out: Path, every: float = 1.0) -> Path:
    """Space-time diagram of each lane with the vehicle classes marked (report Fig. 3.4).

    Parameters
    ----------
    res
        An open results file with ``/traffic/trajectories`` and ``/traffic/vehicles``.
    out
        PNG file to write.
    every
        Plot one point per vehicle every ``every`` seconds.
    """
    T, V, A = L.TRAJECTORIES.column, L.VEHICLE_TABLE.column, L.TRAFFIC.key
    traj = res.trajectories
    veh = res.vehicles
    ta = res.traffic_attrs
    classes = [str(c) for c in ta[A("classes")]]
    lanes = int(ta[A("lanes")])
    bridge = float(ta[A("bridge")])
    cls_of = dict(zip(veh[V("id")].tolist(), [c.decode() for c in veh[V("class")]]))
    time, lane_of = traj[T("time")], traj[T("lane")]
    step = np.median(np.diff(np.unique(time[:2000]))) if len(traj) > 1 else every
    k = max(1, int(round(every / step))) if step > 0 else 1
    tick = np.round(time / step).astype(np.int64) % k == 0
    traj = traj[tick]
    time, lane_of, x = traj[T("time")], traj[T("lane")], traj[T("x")]
    vclass = np.array([cls_of.get(v, "car") for v in traj[T("vehicle")].tolist()], dtype=object)
    fig = Figure(figsize=(10, 2.6 * lanes))
    axes = fig.subplots(lanes, 1, sharex=True, squeeze=False)
    for lane in range(lanes):
        ax = axes[lanes - 1 - lane, 0]  # fast lane on top, as in the report
        sel = lane_of == lane
        for c in classes:
            m = sel & (vclass == c)
            if m.any():
                ax.scatter(time[m], x[m], **CLASS_STYLE.get(c, dict(marker="x", label=c)))
        ax.axhspan(0.0, bridge, color="0.85", zorder=-1, lw=0)
        ax.set_ylabel("position s [m]")
        ax.set_title(lane_name(lane, lanes), fontsize=10)
        ax.set_ylim(-float(ta[A("approach")]), bridge + float(ta[A("exit")]))
    # one legend for the classes of every lane (the top lane may have none of them); an empty run says so
    handles: dict = {}
    for ax in axes[:, 0]:
        for hnd, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, hnd)
    if handles:
        axes[0, 0].legend(list(handles.values()), list(handles), loc="upper right", fontsize=8, ncol=3,
                          framealpha=0.9)
    else:
        axes[0, 0].text(0.5, 0.5, "no vehicle in the recorded time", transform=axes[0, 0].transAxes,
                        ha="center", va="center", fontsize=9)
    axes[-1, 0].set_xlabel("time t [s] (after warm-up)")
    fig.suptitle("Space-time diagram (grey band: bridge)", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=150)
    return out


def on_bridge_figure(res: Results, out: Path) -> Path:
    """Number of vehicles of each class on the bridge, and the mass on it [t], against time."""
    t = res.traffic_time
    counts = res.on_bridge
    classes = res.traffic_classes
    mass = res.bridge_mass
    fig = Figure(figsize=(10, 5.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    colours = {"heavy_truck": "tab:red", "light_truck": "tab:blue", "car": "tab:green"}
    ax1.stackplot(t, counts.T, labels=[CLASS_STYLE.get(c, {}).get("label", c) for c in classes],
                  colors=[colours.get(c, "0.5") for c in classes], step="post", alpha=0.8)
    ax1.set_ylabel("vehicles on the bridge [-]")
    ax1.legend(loc="upper right", fontsize=8, ncol=3)
    ax2.plot(t, mass / TONNE, color="k", lw=0.8, drawstyle="steps-post")
    ax2.set_ylabel("mass on the bridge [t]")
    ax2.set_xlabel("time t [s] (after warm-up)")
    fig.tight_layout()
    fig.savefig(out, dpi=150)
    return out


def compare_figures(results: Path, out_dir: Path) -> list[Path]:
    """Figures of ``cosim compare-traffic``: fundamental diagrams and distributions, SUMO against the CA.

    ``results`` is the comparison file of :func:`cosim.pipeline.compare.compare_traffic` (its own layout,
    not a run's results file).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    colours = {"sumo": "tab:blue", "ca": "tab:orange"}
    labels = {"sumo": "SUMO", "ca": "CA (reference)"}
    h5 = load_comparison(results)
    if "fd/density" in h5:
        d = h5["fd/density"]
        fig = Figure(figsize=(10, 4))
        a1, a2 = fig.subplots(1, 2)
        for s in ("sumo", "ca"):
            a1.plot(d, h5[f"fd/{s}_flow"], "o-", color=colours[s], label=labels[s])
            a2.plot(d, h5[f"fd/{s}_speed"] * KMH_PER_MS, "o-", color=colours[s], label=labels[s])
        a1.set_xlabel("density k [veh/km/lane]")
        a1.set_ylabel("flow q [veh/h/lane]")
        a2.set_xlabel("density k [veh/km/lane]")
        a2.set_ylabel("mean speed [km/h]")
        for a in (a1, a2):
            a.grid(alpha=0.3)
            a.legend()
        fig.suptitle("Fundamental diagrams on the roadway-bridge-roadway ring")
        fig.tight_layout()
        files.append(out_dir / "fundamental_diagram.png")
        fig.savefig(files[-1], dpi=150)
    panels = [  # the distributions at the scenario density (with or without a density sweep)
        ("speed", "speed [m/s]", lambda s: np.concatenate([h5[f"{s}/speed/{c}"] for c in members(h5, f"{s}/speed")])),
        ("gap", "space gap [m]", lambda s: h5[f"{s}/gap"]),
        ("headway", "time headway at the bridge start [s]", lambda s: h5[f"{s}/headway"]),
        ("on_bridge", "vehicles on the bridge [-]", lambda s: h5[f"{s}/on_bridge"]),
        ("heavy_on_bridge", "heavy trucks on the bridge [-]", lambda s: h5[f"{s}/heavy_on_bridge"]),
        ("bridge_weight", "weight on the bridge [kN]", lambda s: h5[f"{s}/bridge_weight"] / KN),
    ]
    fig = Figure(figsize=(13, 7))
    axes = fig.subplots(2, 3)
    for ax, (name, label, get) in zip(axes.ravel(), panels):
        data = {s: get(s) for s in ("sumo", "ca")}
        allv = np.concatenate([v for v in data.values() if len(v)]) if any(len(v) for v in data.values()) else []
        if len(allv) == 0:
            continue
        integer = name in ("on_bridge", "heavy_on_bridge")
        bins = np.arange(-0.5, allv.max() + 1.5) if integer else np.linspace(np.min(allv), np.percentile(allv, 99.5), 40)
        for s, v in data.items():
            inside = np.count_nonzero((v >= bins[0]) & (v <= bins[-1])) if len(v) else 0
            if inside == 0:  # none in the bins (no value, or one beyond the others' 99.5th percentile): no density
                ax.plot([], [], lw=1.5, color=colours[s], label=f"{labels[s]} ({len(v)}): none on this axis")
                continue
            ax.hist(v, bins=bins, density=True, histtype="step", lw=1.5, color=colours[s],
                    label=f"{labels[s]} ({len(v)})")
        ax.set_xlabel(label)
        ax.set_ylabel("probability density")
        ax.legend(fontsize=8)
    fig.suptitle("Distributions at the scenario density: SUMO against the CA reference")
    fig.tight_layout()
    files.append(out_dir / "distributions.png")
    fig.savefig(files[-1], dpi=150)
    fig = Figure(figsize=(10, 5.5))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for s in ("sumo", "ca"):
        t = h5[f"{s}/time"]
        a1.step(t, h5[f"{s}/on_bridge"], where="post", color=colours[s], label=labels[s])
        a2.step(t, h5[f"{s}/bridge_weight"] / KN, where="post", color=colours[s], label=labels[s])
    a1.set_ylabel("vehicles on the bridge [-]")
    a2.set_ylabel("weight on the bridge [kN]")
    a2.set_xlabel("time t [s] (after warm-up)")
    a1.legend(fontsize=8)
    fig.tight_layout()
    files.append(out_dir / "bridge_load_time.png")
    fig.savefig(files[-1], dpi=150)
    shares = {s: h5[f"{s}/lane_share"] for s in ("sumo", "ca")}
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    lanes = np.arange(len(shares["sumo"]))
    for i, s in enumerate(("sumo", "ca")):
        ax.bar(lanes + (i - 0.5) * 0.38, shares[s], width=0.38, color=colours[s], label=labels[s])
    ax.set_xticks(lanes, [lane_name(int(l), len(lanes)) for l in lanes])
    ax.set_ylabel("share of vehicles [-]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    files.append(out_dir / "lane_use.png")
    fig.savefig(files[-1], dpi=150)
    log.info("figures: %s", ", ".join(str(f) for f in files))
    return files


def traffic_figures(results: str | Path | Results, out_dir: str | Path) -> list[Path]:
    """Write the traffic figures of a results file (a path or an open :class:`Results`) into ``out_dir``;
    returns the files."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with opened(results) as res:
        files = []
        if res.has(L.TRAJECTORIES) and res.has(L.VEHICLE_TABLE):
            files.append(space_time_figure(res, out_dir / "space_time.png"))
        files.append(on_bridge_figure(res, out_dir / "vehicles_on_bridge.png"))
        if res.has(L.TRAFFIC_FIT):  # site traffic: the fit, measured
            from cosim.viz.site import site_figures

            files += site_figures(res, out_dir)
    log.info("figures: %s", ", ".join(str(f) for f in files))
    return files


def run_figures(results_path: str | Path | Results, out_dir: str | Path) -> list[Path]:
    """Write every figure of a results file (a path or an open :class:`Results`; traffic and deck) into
    ``out_dir``; returns the files.

    Traffic figures need ``/traffic``; deck figures (:mod:`cosim.viz.deck`) are written for the
    datasets present, so traffic-only files, beam models and partial files all work.

    Raises
    ------
    FileNotFoundError
        "results file not found: PATH".
    """
    from cosim.viz.deck import deck_figures

    out_dir = Path(out_dir)
    with opened(results_path) as res:
        has_traffic = res.has(L.TRAFFIC_TIME) and res.has(L.ON_BRIDGE)
    out_dir.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    if has_traffic:
        try:
            files += traffic_figures(results_path, out_dir)
        except Exception:  # one failing figure family must not cost the others
            if finished_meanwhile(res.path):
                raise  # the run closed the partial file (cosim.viz.report retries on the finished one)
            log.exception("traffic figures failed")
    files += deck_figures(results_path, out_dir)
    return files
