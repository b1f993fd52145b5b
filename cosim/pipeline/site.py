"""The site outputs of a run with site traffic (``cosim traffic`` and ``cosim run``): the fit, measured.

:func:`site_outputs` creates the results file's ``/traffic/fit``, ``/traffic/detections`` and
``/traffic/site_wim`` tables during setup (the file is crash-safe: every dataset exists before
:meth:`~cosim.io.writer.ResultsWriter.start_streaming`) and :meth:`SiteOutputs.finish` fills them at the end
from the source's virtual detector (:meth:`cosim.traffic.site.SiteTraffic.fit_table`), with the headline
numbers as ``/traffic`` attributes (``fit_*``), also logged.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from cosim.io import layout as L
from cosim.site.compare import MIN_SPEED_SAMPLE, summary
from cosim.site.trucks import fhwa_class

log = logging.getLogger(__name__)


class SiteOutputs:
    """The site tables of one results file.

    Parameters
    ----------
    writer
        The results writer (in its setup phase).
    source
        The :class:`~cosim.traffic.site.SiteTraffic` of the run.
    """

    def __init__(self, writer: Any, source: Any) -> None:
        self.writer = writer
        self.source = source
        self.fit = writer.table(L.TRAFFIC_FIT)
        self.detections = writer.table(L.DETECTIONS)
        self.site_wim = writer.table(L.SITE_WIM)
        self.table: np.ndarray | None = None

    def finish(self) -> dict[str, float]:
        """Compute the fit of the recorded time and write the three tables and the ``fit_*`` attributes.

        Returns
        -------
        The headline numbers (:func:`cosim.site.compare.summary`).
        """
        src = self.source
        table = src.fit_table()
        self.table = table
        self.fit.append(np.asarray(table, dtype=L.TRAFFIC_FIT.column_dtype()))
        det = src.site_detections().window(src.start, src.start + src.scenario.run.duration)
        rows = np.empty(len(det), dtype=L.DETECTIONS.column_dtype())
        if len(det):
            rows["time"] = det.time - src.start
            rows["lane"] = det.lane
            rows["vehicle"] = det.vehicle
            rows["class"] = np.array([c.encode() for c in det.cls], dtype="S16")
            rows["speed"] = det.speed
            rows["gross_weight"] = det.gross
            rows["axles"] = det.axles
            rows["wim"] = det.wim.astype(np.int8)
        self.detections.append(rows)
        ref = src.wim_reference()
        wim = np.empty(len(ref), dtype=L.SITE_WIM.column_dtype())
        for i, r in enumerate(ref):
            wim[i] = (r.time, r.lane, r.speed, r.gross_weight, r.n_axles, fhwa_class(r, src.site.class_map))
        self.site_wim.append(wim)
        s = summary(table)
        self.writer.set_attrs(L.TRAFFIC, site_start=src.start, site_trucks=src.site_config.trucks,
                              fit_geh_share_below_5=s["geh_share_below_5"], fit_total_flow=s["total_flow"],
                              fit_speed_mean_rel_max=s["speed_mean_rel_max"],
                              fit_speed_mean_rel_max_30=s["speed_mean_rel_max_30"],
                              fit_gross_weight_ks=s["gross_weight_ks"],
                              fit_n_heavy=int(s["n_heavy_sim"]) if np.isfinite(s["n_heavy_sim"]) else 0)
        log.info("site fit: %s", fit_message(s))
        return s


def fit_message(s: dict[str, float]) -> str:
    """The headline numbers of a fit (:func:`cosim.site.compare.summary`) as one line for the log.

    A measure the recorded time cannot give (no count interval wholly inside it, no lane and class with
    :data:`~cosim.site.compare.MIN_SPEED_SAMPLE` vehicles, no heavy vehicle at the bridge: a short or
    night-time window) is said in words, never printed as ``nan``.
    """
    parts = []
    n_cells = int(s["n_cells"]) if np.isfinite(s["n_cells"]) else 0
    if n_cells and np.isfinite(s["geh_share_below_5"]):
        parts.append(f"GEH < 5 for {100 * s['geh_share_below_5']:.1f} % of {n_cells} lane x class x interval counts")
    else:
        parts.append("no count interval lies wholly inside the recorded time (no GEH)")
    if np.isfinite(s["total_flow"]):
        parts.append(f"total flow {100 * s['total_flow']:+.2f} %")
    if np.isfinite(s["speed_mean_rel_max"]):
        big = (f"{100 * s['speed_mean_rel_max_30']:.1f} % where {MIN_SPEED_SAMPLE} or more vehicles"
               if np.isfinite(s["speed_mean_rel_max_30"]) else f"no lane and class with {MIN_SPEED_SAMPLE} vehicles")
        parts.append(f"speed means within {100 * s['speed_mean_rel_max']:.1f} % ({big})")
    else:
        parts.append("no speeds to compare")
    n_heavy = int(s["n_heavy_sim"]) if np.isfinite(s["n_heavy_sim"]) else 0
    if not np.isfinite(s["n_heavy_site"]):  # no WIM records: library heavy trucks, nothing to weigh them against
        parts.append("no WIM records to compare the heavy vehicles' weights with")
    elif n_heavy and np.isfinite(s["gross_weight_ks"]):
        parts.append(f"gross weight KS D {s['gross_weight_ks']:.3f} ({n_heavy} heavy vehicles)")
    else:
        parts.append("no heavy vehicle crossed (no gross-weight KS D)")
    return ", ".join(parts)


def site_outputs(writer: Any, source: Any) -> SiteOutputs | None:
    """The site tables of a run whose source is site traffic (``None`` for any other source)."""
    if not hasattr(source, "fit_table"):
        return None
    return SiteOutputs(writer, source)
