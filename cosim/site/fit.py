"""The fit of simulated traffic to the site data, as one table.

Pure functions on arrays: the caller feeds them the site data
(:class:`~cosim.site.counts.Counts`, spot speeds, WIM records) and the
simulated detector data, and gets rows of :data:`FIT_DTYPE` (a numpy
structured array, ready for an HDF5 compound dataset ``/traffic/fit`` and for
a report table).  Measures:

* **GEH** of hourly-equivalent counts per lane x class x interval,
  ``GEH = sqrt(2 (m - c)^2 / (m + c))`` with ``m`` the simulated and ``c`` the
  counted hourly flow [veh/h] (Geoffrey E. Havers' statistic, as used by the
  UK Design Manual for Roads and Bridges for model validation, the criterion
  GEH < 5), the share of cells with GEH < 5 and the total flow difference;
* **speeds** per lane and class: mean and sd against the site's and the
  Kolmogorov-Smirnov distance ``D`` -- two-sample when the site's individual
  speeds are known (WIM), else against the site's fitted normal distribution;
* **heavy vehicles**: KS ``D`` of the gross weights of the simulated heavy
  vehicles against the WIM records', and their axle-count shares;
* **lane shares** per class;
* the number of WIM records skipped (:attr:`cosim.site.trucks.WimFleet.skipped`).

Metric names (``metric`` field): ``count_hourly``, ``geh_share_below_5``,
``total_flow``, ``speed_mean``, ``speed_sd``, ``speed_ks``,
``gross_weight_ks``, ``axle_count_share``, ``axle_count_ks``, ``lane_share``,
``wim_skipped``.  Fields not used by a metric hold -1 (integers) or NaN.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.special import ndtr

FIT_DTYPE = np.dtype([
    ("metric", "S24"),     # measure name (see the module docstring)
    ("lane", "i2"),        # lane index, 0 = rightmost; -1 = all lanes
    ("cls", "S24"),        # class label or "" (all); axle count for axle_count_share
    ("interval", "i4"),    # interval index, -1 = all
    ("t_start", "f8"),     # interval start [s]
    ("t_end", "f8"),       # interval end [s]
    ("site", "f8"),        # site value (hourly flow [veh/h], speed [m/s], weight [N], share [-])
    ("sim", "f8"),         # simulated value, same unit
    ("statistic", "f8"),   # GEH, KS D, difference sim - site, share, relative difference
    ("n_site", "i8"),      # site sample size (vehicles)
    ("n_sim", "i8"),       # simulated sample size (vehicles)
])
"""One row of the fit table (HDF5 compound dataset ``/traffic/fit``)."""

GEH_LIMIT: float = 5.0
"""The usual acceptance limit of the GEH statistic."""


def _rows(n: int) -> np.ndarray:
    out = np.zeros(n, dtype=FIT_DTYPE)
    out["lane"] = -1
    out["interval"] = -1
    out["n_site"] = -1
    out["n_sim"] = -1
    for k in ("t_start", "t_end", "site", "sim", "statistic"):
        out[k] = np.nan
    return out


def geh(m: np.ndarray | float, c: np.ndarray | float) -> np.ndarray:
    """GEH statistic of hourly flows ``m`` (model) and ``c`` (count) [veh/h]; 0 where both are 0."""
    m = np.asarray(m, dtype=float)
    c = np.asarray(c, dtype=float)
    s = m + c
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.sqrt(2.0 * (m - c) ** 2 / s)
    return np.where(s > 0, g, 0.0)


def ks_two_sample(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sample Kolmogorov-Smirnov distance ``sup_x |F_a(x) - F_b(x)|`` of the empirical CDFs."""
    a = np.sort(np.asarray(a, dtype=float))
    b = np.sort(np.asarray(b, dtype=float))
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    x = np.concatenate([a, b])
    fa = np.searchsorted(a, x, side="right") / len(a)
    fb = np.searchsorted(b, x, side="right") / len(b)
    return float(np.max(np.abs(fa - fb)))


def ks_normal(a: Sequence[float], mean: float, sd: float) -> float:
    """One-sample KS distance of sample ``a`` from ``N(mean, sd^2)`` (``sd = 0``: a point mass)."""
    a = np.sort(np.asarray(a, dtype=float))
    n = len(a)
    if n == 0 or not np.isfinite(mean):
        return float("nan")
    F = ndtr((a - mean) / sd) if sd > 0 else (a >= mean).astype(float)
    i = np.arange(1, n + 1)
    return float(max(np.max(i / n - F), np.max(F - (i - 1) / n)))


def count_fit(start: np.ndarray, end: np.ndarray, site: np.ndarray, sim: np.ndarray,
              classes: Sequence[str]) -> np.ndarray:
    """GEH rows per lane x class x interval, the share below :data:`GEH_LIMIT` and the total flow.

    Parameters
    ----------
    start, end
        (n_intervals,) interval bounds [s] (:attr:`Counts.start`, :attr:`Counts.end`).
    site, sim
        (n_lanes, n_classes, n_intervals) vehicles counted at the site and
        in the simulation in each interval.
    classes
        The class labels.

    Returns
    -------
    Rows ``count_hourly`` (``site``, ``sim`` hourly-equivalent flows [veh/h],
    ``statistic`` GEH, ``n_site``, ``n_sim`` the counts), one
    ``geh_share_below_5`` (``statistic`` the share [-]) and one
    ``total_flow`` (``site``, ``sim`` vehicles, ``statistic`` (sim - site) / site).
    """
    site = np.asarray(site)
    sim = np.asarray(sim)
    if site.shape != sim.shape or site.shape[2] != len(start) or site.shape[1] != len(classes):
        raise ValueError(f"shape mismatch: site {site.shape}, sim {sim.shape}, {len(classes)} classes, {len(start)} intervals")
    dur = np.asarray(end, dtype=float) - np.asarray(start, dtype=float)
    hs, hm = site * (3600.0 / dur), sim * (3600.0 / dur)
    g = geh(hm, hs)
    nl, nc, ni = site.shape
    rows = _rows(nl * nc * ni + 2)
    k = 0
    for lane in range(nl):
        for j in range(nc):
            sl = slice(k, k + ni)
            rows["metric"][sl] = b"count_hourly"
            rows["lane"][sl] = lane
            rows["cls"][sl] = classes[j].encode()
            rows["interval"][sl] = np.arange(ni)
            rows["t_start"][sl] = start
            rows["t_end"][sl] = end
            rows["site"][sl] = hs[lane, j]
            rows["sim"][sl] = hm[lane, j]
            rows["statistic"][sl] = g[lane, j]
            rows["n_site"][sl] = site[lane, j]
            rows["n_sim"][sl] = sim[lane, j]
            k += ni
    rows[k]["metric"] = b"geh_share_below_5"
    rows[k]["statistic"] = float(np.mean(g < GEH_LIMIT)) if g.size else np.nan
    rows[k]["n_site"] = g.size
    rows[k + 1]["metric"] = b"total_flow"
    ts, tm = float(site.sum()), float(sim.sum())
    rows[k + 1]["site"], rows[k + 1]["sim"] = ts, tm
    rows[k + 1]["statistic"] = (tm - ts) / ts if ts > 0 else np.nan
    rows[k + 1]["n_site"], rows[k + 1]["n_sim"] = int(ts), int(tm)
    return rows


def speed_fit(classes: Sequence[str], site_mean: np.ndarray, site_sd: np.ndarray,
              sim_speeds: Mapping[tuple[int, str], Sequence[float]],
              site_speeds: Mapping[tuple[int, str], Sequence[float]] | None = None) -> np.ndarray:
    """Speed rows per lane and class: ``speed_mean``, ``speed_sd`` and ``speed_ks``.

    Parameters
    ----------
    classes
        Class labels of the columns of ``site_mean`` / ``site_sd``.
    site_mean, site_sd
        (n_lanes, n_classes) site speed mean and sd [m/s] (NaN: no site data;
        :func:`cosim.site.speeds.speed_table`).
    sim_speeds
        Simulated spot speeds [m/s] per ``(lane, class)``.
    site_speeds
        The site's individual speeds per ``(lane, class)`` if known (WIM):
        the KS distance is then two-sample, else against ``N(mean, sd^2)``.

    Returns
    -------
    For every (lane, class) with site data and simulated speeds: ``speed_mean``
    and ``speed_sd`` (``statistic`` = sim - site [m/s]; the sample sd, NaN
    for a single vehicle) and ``speed_ks`` (``statistic`` = D).
    """
    out = []
    nl = site_mean.shape[0]
    for lane in range(nl):
        for j, c in enumerate(classes):
            v = np.asarray(sim_speeds.get((lane, c), ()), dtype=float)
            if not np.isfinite(site_mean[lane, j]) or len(v) == 0:
                continue
            r = _rows(3)
            r["lane"] = lane
            r["cls"] = c.encode()
            n_site = -1
            samples = None if site_speeds is None else site_speeds.get((lane, c))
            if samples is not None and len(samples):
                d = ks_two_sample(samples, v)
                n_site = len(samples)
            else:
                d = ks_normal(v, site_mean[lane, j], site_sd[lane, j])
            sim_sd = float(v.std(ddof=1)) if len(v) > 1 else np.nan  # no spread of one vehicle
            for i, (name, s, m) in enumerate((("speed_mean", site_mean[lane, j], float(v.mean())),
                                              ("speed_sd", site_sd[lane, j], sim_sd))):
                r[i]["metric"] = name.encode()
                r[i]["site"], r[i]["sim"], r[i]["statistic"] = s, m, m - s
            r[2]["metric"] = b"speed_ks"
            r[2]["site"], r[2]["sim"] = site_mean[lane, j], float(v.mean())
            r[2]["statistic"] = d
            r["n_site"] = n_site
            r["n_sim"] = len(v)
            out.append(r)
    return np.concatenate(out) if out else _rows(0)


def weight_fit(site_gross: Sequence[float], site_axles: Sequence[int],
               sim_gross: Sequence[float], sim_axles: Sequence[int]) -> np.ndarray:
    """Heavy-vehicle rows: gross-weight KS distance and axle-count shares.

    Parameters
    ----------
    site_gross, site_axles
        Gross weights [N] and axle counts of the WIM records.
    sim_gross, sim_axles
        The same for the heavy vehicles that crossed in the simulation.

    Returns
    -------
    ``gross_weight_ks`` (``site``, ``sim`` mean gross weights [N],
    ``statistic`` D), one ``axle_count_share`` per axle count seen (``cls`` the
    count, ``site``, ``sim`` the shares, ``statistic`` sim - site) and
    ``axle_count_ks`` (the largest CDF difference of the axle counts).
    """
    sg, sa = np.asarray(site_gross, float), np.asarray(site_axles, int)
    mg, ma = np.asarray(sim_gross, float), np.asarray(sim_axles, int)
    counts = sorted(set(sa.tolist()) | set(ma.tolist()))
    r = _rows(2 + len(counts))
    r[0]["metric"] = b"gross_weight_ks"
    r[0]["site"] = float(sg.mean()) if len(sg) else np.nan
    r[0]["sim"] = float(mg.mean()) if len(mg) else np.nan
    r[0]["statistic"] = ks_two_sample(sg, mg)
    for i, k in enumerate(counts, start=1):
        r[i]["metric"] = b"axle_count_share"
        r[i]["cls"] = str(k).encode()
        ps = float(np.mean(sa == k)) if len(sa) else np.nan
        pm = float(np.mean(ma == k)) if len(ma) else np.nan
        r[i]["site"], r[i]["sim"], r[i]["statistic"] = ps, pm, pm - ps
        r[i]["n_site"], r[i]["n_sim"] = int(np.sum(sa == k)), int(np.sum(ma == k))
    r[-1]["metric"] = b"axle_count_ks"
    r[-1]["statistic"] = ks_two_sample(sa, ma)
    r["n_site"][[0, -1]] = len(sg)
    r["n_sim"][[0, -1]] = len(mg)
    return r


def lane_share_fit(classes: Sequence[str], site: np.ndarray, sim: np.ndarray) -> np.ndarray:
    """Lane shares per class: ``lane_share`` rows (``site``, ``sim`` shares [-], ``statistic`` sim - site).

    Parameters
    ----------
    classes
        Class labels.
    site, sim
        (n_lanes, n_classes) vehicles per lane and class (e.g. counts summed
        over the intervals).
    """
    site = np.asarray(site, float)
    sim = np.asarray(sim, float)
    nl, nc = site.shape
    r = _rows(nl * nc)
    with np.errstate(invalid="ignore", divide="ignore"):
        ps = site / site.sum(axis=0, keepdims=True)
        pm = sim / sim.sum(axis=0, keepdims=True)
    k = 0
    for j, c in enumerate(classes):
        for lane in range(nl):
            r[k]["metric"] = b"lane_share"
            r[k]["lane"], r[k]["cls"] = lane, c.encode()
            r[k]["site"], r[k]["sim"], r[k]["statistic"] = ps[lane, j], pm[lane, j], pm[lane, j] - ps[lane, j]
            r[k]["n_site"], r[k]["n_sim"] = int(site[lane, j]), int(sim[lane, j])
            k += 1
    return r


def skipped_row(n_skipped: int, n_records: int) -> np.ndarray:
    """The ``wim_skipped`` row: ``statistic`` = records skipped, ``n_site`` = records read."""
    r = _rows(1)
    r[0]["metric"] = b"wim_skipped"
    r[0]["statistic"] = n_skipped
    r[0]["n_site"] = n_records
    return r


def fit_table(*parts: np.ndarray) -> np.ndarray:
    """The parts concatenated into one :data:`FIT_DTYPE` table."""
    return np.concatenate([np.asarray(p, dtype=FIT_DTYPE) for p in parts]) if parts else _rows(0)


def table_rows(table: np.ndarray) -> list[dict[str, object]]:
    """The table as a list of dicts (strings decoded), for a report table."""
    out = []
    for r in table:
        d = {}
        for name in FIT_DTYPE.names:
            v = r[name]
            d[name] = v.decode() if isinstance(v, bytes) else v.item()
        out.append(d)
    return out
