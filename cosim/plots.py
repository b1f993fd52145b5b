"""Figures (matplotlib, Agg backend): what a bridge engineer would put in a report.

Every figure has labelled axes with units; figures are written as PNG at 150 dpi.
"""

from __future__ import annotations

import logging
from pathlib import Path

import h5py
import numpy as np

log = logging.getLogger(__name__)

CLASS_STYLE = {
    "heavy_truck": dict(marker=".", color="tab:red", label="heavy truck", s=9),
    "light_truck": dict(marker="o", facecolors="none", edgecolors="tab:blue", label="light truck", s=12),
    "car": dict(marker="+", color="tab:green", label="light car", s=12),
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def lane_name(lane: int, lanes: int) -> str:
    """Human name of a lane (0 = rightmost = slow lane)."""
    if lanes == 3:
        return ("slow lane (0)", "middle lane (1)", "fast lane (2)")[lane]
    return f"lane {lane}"


def space_time_figure(h5: h5py.File, out: Path, every: float = 1.0) -> Path:
    """Space-time diagram of each lane with the vehicle classes marked (report Fig. 3.4).

    Parameters
    ----------
    h5
        An open results file with ``/traffic/trajectories``.
    out
        PNG file to write.
    every
        Plot one point per vehicle every ``every`` seconds.
    """
    plt = _plt()
    g = h5["traffic"]
    traj = g["trajectories"][...]
    veh = g["vehicles"][...]
    classes = [c.decode() if isinstance(c, bytes) else c for c in g.attrs["classes"]]
    lanes = int(g.attrs["lanes"])
    bridge = float(g.attrs["bridge"])
    cls_of = dict(zip(veh["id"].tolist(), [c.decode() for c in veh["class"]]))
    step = np.median(np.diff(np.unique(traj["time"][:2000]))) if len(traj) > 1 else every
    k = max(1, int(round(every / step))) if step > 0 else 1
    tick = np.round(traj["time"] / step).astype(np.int64) % k == 0
    traj = traj[tick]
    vclass = np.array([cls_of.get(v, "car") for v in traj["vehicle"].tolist()], dtype=object)
    fig, axes = plt.subplots(lanes, 1, figsize=(10, 2.6 * lanes), sharex=True, squeeze=False)
    for lane in range(lanes):
        ax = axes[lanes - 1 - lane, 0]  # fast lane on top, as in the report
        sel = traj["lane"] == lane
        for c in classes:
            m = sel & (vclass == c)
            if m.any():
                ax.scatter(traj["time"][m], traj["x"][m], **CLASS_STYLE.get(c, dict(marker="x", label=c)))
        ax.axhspan(0.0, bridge, color="0.85", zorder=-1, lw=0)
        ax.set_ylabel("position s [m]")
        ax.set_title(lane_name(lane, lanes), fontsize=10)
        ax.set_ylim(-float(g.attrs["approach"]), bridge + float(g.attrs["exit"]))
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=3, framealpha=0.9)
    axes[-1, 0].set_xlabel("time t [s] (after warm-up)")
    fig.suptitle("Space-time diagram (grey band: bridge)", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=150)
    plt.close(fig)
    return out


def on_bridge_figure(h5: h5py.File, out: Path) -> Path:
    """Number of vehicles of each class on the bridge, and the mass on it, against time."""
    plt = _plt()
    g = h5["traffic"]
    t = g["time"][...]
    counts = g["on_bridge"][...]
    classes = [c.decode() if isinstance(c, bytes) else c for c in g["on_bridge"].attrs["classes"]]
    mass = g["bridge_mass"][...]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    colours = {"heavy_truck": "tab:red", "light_truck": "tab:blue", "car": "tab:green"}
    ax1.stackplot(t, counts.T, labels=[CLASS_STYLE.get(c, {}).get("label", c) for c in classes],
                  colors=[colours.get(c, "0.5") for c in classes], step="post", alpha=0.8)
    ax1.set_ylabel("vehicles on the bridge [-]")
    ax1.legend(loc="upper right", fontsize=8, ncol=3)
    ax2.plot(t, mass / 1000.0, color="k", lw=0.8, drawstyle="steps-post")
    ax2.set_ylabel("mass on the bridge [t]")
    ax2.set_xlabel("time t [s] (after warm-up)")
    fig.tight_layout()
    fig.savefig(out, dpi=150)
    plt.close(fig)
    return out


def traffic_figures(results: Path, out_dir: Path) -> list[Path]:
    """Write the traffic figures of a results file into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with h5py.File(results, "r") as h5:
        files = []
        if "traffic/trajectories" in h5:
            files.append(space_time_figure(h5, out_dir / "space_time.png"))
        files.append(on_bridge_figure(h5, out_dir / "vehicles_on_bridge.png"))
    log.info("figures: %s", ", ".join(str(f) for f in files))
    return files
