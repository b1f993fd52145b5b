"""The simulated detector against the site: the whole fit table of a run.

A virtual detector at the bridge entrance (one SUMO induction loop per lane) records every vehicle
that crosses it: :class:`Detections`.  :func:`site_fit` compares them over the recorded window with
the site's data, with the measures of :mod:`cosim.site.fit`:

* counts: GEH of the hourly-equivalent flows per lane x model class x count interval, for the count
  intervals that lie wholly inside the window; the share with GEH < 5; the total flow difference;
* speeds per lane and class: mean, sd and KS distance (two-sample against the WIM records' speeds for
  the WIM classes, else against the normal of the spot speeds);
* heavy vehicles: KS distance of the gross weights and the axle-count shares against the WIM records
  the vehicles were drawn from (``bootstrap``: every record of the WIM classes; ``replay``: those of the
  window);
* lane shares per class; the WIM records skipped as unrepresentable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.site import fit as F
from cosim.site.data import SiteData
from cosim.site.trucks import model_class
from cosim.site.wim import WimRecord

EPS = 1e-6


@dataclass(frozen=True)
class Detections:
    """Vehicles that crossed the bridge entrance (one entry per crossing).

    Attributes
    ----------
    time
        Crossing time, time of day [s].
    lane
        Lane, 0 = rightmost.
    cls
        Model class of each vehicle (str).
    speed
        Speed at the crossing [m/s].
    gross
        Gross weight [N] (the WIM record's for a WIM vehicle, the library model's weight otherwise).
    axles
        Number of axles.
    wim
        True for a vehicle that is a WIM record.
    vehicle
        The vehicle's id (the traffic frames').
    """

    time: np.ndarray
    lane: np.ndarray
    cls: np.ndarray
    speed: np.ndarray
    gross: np.ndarray
    axles: np.ndarray
    wim: np.ndarray
    vehicle: np.ndarray

    def __len__(self) -> int:
        return len(self.time)

    def window(self, t_start: float, t_end: float) -> Detections:
        """The crossings in ``[t_start, t_end)``."""
        m = (self.time >= t_start - EPS) & (self.time < t_end - EPS)
        return Detections(*(getattr(self, k)[m] for k in ("time", "lane", "cls", "speed", "gross", "axles", "wim", "vehicle")))


def fitted_intervals(site: SiteData, t_start: float, t_end: float) -> np.ndarray:
    """Indices of the count intervals lying wholly inside ``[t_start, t_end]`` (time of day [s])."""
    c = site.counts
    return np.flatnonzero((c.start >= t_start - EPS) & (c.end <= t_end + EPS))


def wim_reference(site: SiteData, wim_classes: tuple[str, ...], trucks: str, t_start: float,
                  t_end: float) -> tuple[WimRecord, ...]:
    """The WIM records the heavy vehicles are compared with (module docstring)."""
    if site.fleet is None:
        return ()
    recs = [r for r in site.fleet.records if model_class(r, site.class_map) in wim_classes]
    if trucks == "replay":
        recs = [r for r in recs if t_start - EPS <= r.time < t_end - EPS]
    return tuple(recs)


def site_fit(site: SiteData, det: Detections, t_start: float, t_end: float, wim_classes: tuple[str, ...],
             trucks: str = "bootstrap") -> np.ndarray:
    """The fit table (:data:`cosim.site.fit.FIT_DTYPE`) of a run's detections over ``[t_start, t_end)``.

    Parameters
    ----------
    site
        The site's data.
    det
        Every crossing of the bridge entrance the detector saw (the window is taken here).
    t_start, t_end
        The recorded window, time of day [s].
    wim_classes
        The model classes whose vehicles are WIM records.
    trucks
        ``"bootstrap"`` or ``"replay"`` (which records the heavy vehicles are compared with).
    """
    c = site.counts.by_model_class()
    classes = c.classes
    d = det.window(t_start, t_end)
    iv = fitted_intervals(site, t_start, t_end)
    nl = c.n_lanes
    code = {k: j for j, k in enumerate(classes)}
    parts = []
    # counts per lane x class x interval
    sim = np.zeros((nl, len(classes), len(iv)), np.int64)
    in_iv = np.zeros(len(d), bool)
    if len(iv):
        edges_lo, edges_hi = c.start[iv], c.end[iv]
        k = np.searchsorted(edges_lo, d.time, side="right") - 1
        ok = (k >= 0) & (d.time < edges_hi[np.clip(k, 0, len(iv) - 1)] - EPS)
        for i in np.flatnonzero(ok):
            cc = code.get(str(d.cls[i]))
            if cc is not None:
                sim[int(d.lane[i]), cc, k[i]] += 1
        in_iv = ok
        parts.append(F.count_fit(edges_lo, edges_hi, c.count[:, :, iv], sim, classes))
    # speeds per lane and class
    mean, sd = _speed_table(site, classes)
    ref = wim_reference(site, wim_classes, trucks, t_start, t_end)
    sim_speeds = {}
    for lane in range(nl):
        for cls in classes:
            m = (d.lane == lane) & (d.cls == cls)
            if m.any():
                sim_speeds[(lane, cls)] = d.speed[m]
    site_speeds = {}
    for lane in range(nl):
        for cls in wim_classes:
            v = [r.speed for r in ref if r.lane == lane and model_class(r, site.class_map) == cls]
            if v:
                site_speeds[(lane, cls)] = v
    # a WIM class's site mean and sd are those of its records when the spot speeds have none
    for (lane, cls), v in site_speeds.items():
        j = code[cls]
        if not np.isfinite(mean[lane, j]):
            mean[lane, j], sd[lane, j] = float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else np.nan
    parts.append(F.speed_fit(classes, mean, sd, sim_speeds, site_speeds))
    # heavy vehicles
    if ref:
        hv = d.wim.astype(bool)
        parts.append(F.weight_fit([r.gross_weight for r in ref], [r.n_axles for r in ref], d.gross[hv], d.axles[hv]))
    # lane shares per class (over the fitted intervals, else the whole window)
    site_lc = c.count[:, :, iv].sum(axis=2) if len(iv) else c.count.sum(axis=2)
    sel = in_iv if len(iv) else np.ones(len(d), bool)
    sim_lc = np.zeros((nl, len(classes)))
    for i in np.flatnonzero(sel):
        cc = code.get(str(d.cls[i]))
        if cc is not None:
            sim_lc[int(d.lane[i]), cc] += 1
    parts.append(F.lane_share_fit(classes, site_lc, sim_lc))
    if site.fleet is not None and site.wim is not None:
        parts.append(F.skipped_row(len(site.fleet.skipped), len(site.wim.records)))
    return F.fit_table(*parts)


def _speed_table(site: SiteData, classes: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    if site.speeds is None:
        n = (site.n_lanes, len(classes))
        return np.full(n, np.nan), np.full(n, np.nan)
    m, s = site.speed_table(classes)
    return np.array(m, float), np.array(s, float)


MIN_SPEED_SAMPLE: int = 30
"""Fewest simulated vehicles of a lane and class for its speed mean in ``speed_mean_rel_max_30``."""


def summary(table: np.ndarray) -> dict[str, float]:
    """The headline numbers of a fit table: GEH share, total flow difference, worst relative speed-mean
    difference (of every lane and class, and of those with at least :data:`MIN_SPEED_SAMPLE` simulated
    vehicles: a mean of three vehicles is 5 % off by chance), gross-weight KS D and its sample sizes, largest
    lane-share difference (NaN when absent; ``lane_share_max`` is also NaN when no class has both counted and
    simulated vehicles, e.g. a short night-time run with no vehicle at the bridge: no share to compare)."""
    def rows(name: str) -> np.ndarray:
        return table[table["metric"] == name.encode()]

    out = {k: float("nan") for k in ("geh_share_below_5", "total_flow", "speed_mean_rel_max", "speed_mean_rel_max_30",
                                     "gross_weight_ks", "lane_share_max", "n_heavy_sim", "n_heavy_site", "n_cells")}
    r = rows("geh_share_below_5")
    if len(r):
        out["geh_share_below_5"], out["n_cells"] = float(r["statistic"][0]), float(r["n_site"][0])
    r = rows("total_flow")
    if len(r):
        out["total_flow"] = float(r["statistic"][0])
    r = rows("speed_mean")
    if len(r):
        out["speed_mean_rel_max"] = float(np.max(np.abs(r["statistic"] / r["site"])))
        big = r[r["n_sim"] >= MIN_SPEED_SAMPLE]
        if len(big):
            out["speed_mean_rel_max_30"] = float(np.max(np.abs(big["statistic"] / big["site"])))
    r = rows("gross_weight_ks")
    if len(r):
        out["gross_weight_ks"] = float(r["statistic"][0])
        out["n_heavy_sim"], out["n_heavy_site"] = float(r["n_sim"][0]), float(r["n_site"][0])
    r = rows("lane_share")
    diff = np.abs(r["statistic"][np.isfinite(r["statistic"])]) if len(r) else np.zeros(0)
    if diff.size:  # none finite when no class was both counted and simulated (a night-time run): stays NaN
        out["lane_share_max"] = float(diff.max())
    return out
