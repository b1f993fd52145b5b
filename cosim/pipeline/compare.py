"""``cosim compare-traffic``: SUMO traffic against the cellular-automaton reference.

Both sources run on the same roadway-bridge-roadway ring at the same density and
composition.  The comparison is on what loads the bridge: speeds by class, space
gaps, time headways at the bridge start, lane use, lane changes, vehicles and
heavy trucks on the bridge and the weight on it, plus the fundamental diagram
(flow and mean speed against density) over a density sweep.  Where the two
differ the table quantifies it: the relative difference of the means,
``(SUMO - CA) / CA``, and the two-sample Kolmogorov-Smirnov statistic (the
largest distance between the two empirical distribution functions, 0 = the
same, 1 = disjoint) with its p-value.

Statistics are taken from frames at a common 1 s sampling (every CA step, every
tenth SUMO step); headways use crossing times interpolated between traffic steps.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats as sps
from tqdm import tqdm

from cosim.core.errors import ConfigError
from cosim.core.units import HOUR, KMH_PER_MS, PER_KM, G
from cosim.pipeline.setup import check_ring, make_source, start_traffic, warmup_steps
from cosim.response.traffic import class_length, class_mass
from cosim.scenario.loading import check_density
from cosim.scenario.model import Scenario, road_path
from cosim.traffic.base import TrafficFrame, measured_speeds, ring_advance
from cosim.vehicles.library import CLASS_ORDER

log = logging.getLogger(__name__)

SOURCES = ("sumo", "ca")


def _number(part: str, what: str) -> float:
    """``part`` of a density sweep as a finite number (``what`` names it in the error)."""
    try:
        v = float(part)
    except ValueError:
        raise ValueError(f"{what} {part.strip()!r} is not a number (a density sweep is START:STOP:STEP, "
                         f"e.g. 5:60:5, or a list, e.g. 10,20,33)") from None
    if not np.isfinite(v):
        raise ValueError(f"{what} {part.strip()!r} is not a finite number")
    return v


def parse_range(text: str) -> np.ndarray:
    """Densities of a sweep [veh/km/lane]: ``"5:60:5"`` -> 5, 10, ..., 60 (inclusive); ``"10,20,33"`` -> those.

    Parameters
    ----------
    text
        ``START:STOP:STEP`` with ``0 < START <= STOP`` and ``STEP > 0``, or comma-separated densities.

    Returns
    -------
    numpy.ndarray
        The densities, all > 0.

    Raises
    ------
    ValueError
        What is wrong with the text: not three numbers, STOP below START, STEP not positive, or a
        density <= 0 (a ring needs at least one vehicle).
    """
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError("a density range is START:STOP:STEP (three numbers, e.g. 5:60:5)")
        a, b, st = (_number(p, w) for p, w in zip(parts, ("START", "STOP", "STEP")))
        if b < a:
            example = f" (e.g. {b:g}:{a:g}:{st:g})" if st > 0 else ""
            raise ValueError(f"STOP {b:g} is below START {a:g}: a density range is START:STOP:STEP with "
                             f"START <= STOP{example}")
        if st <= 0:
            raise ValueError(f"STEP {st:g} must be > 0 (a density range is START:STOP:STEP, e.g. 5:60:5)")
        if a <= 0:
            raise ValueError(f"START {a:g} must be > 0 veh/km/lane: a ring needs at least one vehicle")
        return np.round(np.arange(a, b + 0.5 * st, st), 9)
    values = [_number(p, "density") for p in text.split(",") if p.strip()]
    if not values:
        raise ValueError("no density given (a density sweep is START:STOP:STEP, e.g. 5:60:5, or a list, "
                         "e.g. 10,20,33)")
    low = [v for v in values if v <= 0]
    if low:
        raise ValueError(f"density {low[0]:g} must be > 0 veh/km/lane: a ring needs at least one vehicle")
    return np.array(values)


@dataclass
class TrafficSample:
    """Statistics collected from one source at one density.

    All arrays are pooled samples; units SI (m, s, m/s, kg).
    """

    source: str
    density: float
    duration: float
    n_vehicles: int
    speed: dict[str, np.ndarray] = field(default_factory=dict)
    gap: np.ndarray = field(default_factory=lambda: np.zeros(0))
    headway: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lane_share: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lane_changes_per_veh_h: float = 0.0
    lane_speed_sd: np.ndarray = field(default_factory=lambda: np.zeros(0))
    on_bridge: np.ndarray = field(default_factory=lambda: np.zeros(0))
    heavy_on_bridge: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bridge_weight: np.ndarray = field(default_factory=lambda: np.zeros(0))
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mean_speed: float = 0.0
    flow: float = 0.0  # veh/h/lane, k * v on the ring
    lanes: int = 0
    ring_km: float = 0.0  # ring length [km]

    @property
    def placed_density(self) -> float:
        """Density the ring held: its whole number of vehicles over lanes and ring length [veh/km/lane]
        (the requested ``density`` rounds to whole vehicles)."""
        return self.n_vehicles / self.lanes / self.ring_km if self.lanes and self.ring_km > 0.0 else float("nan")

    def all_speeds(self) -> np.ndarray:
        """Speed samples of every class together [m/s]."""
        return np.concatenate([v for v in self.speed.values()]) if self.speed else np.zeros(0)


def _scenario_for(sc: Scenario, source: str, density: float, duration: float) -> Scenario:
    t = sc.traffic
    step = 1.0 if source == "ca" else (t.step if t.source != "ca" else 0.1)
    dt = sc.run.dt if abs(step / sc.run.dt - round(step / sc.run.dt)) < 1e-9 else step
    warm = max(60.0, float(np.ceil(sc.run.warmup)))
    traffic = dataclasses.replace(t, source=source, boundary="periodic", density=float(density), step=step)
    run = dataclasses.replace(sc.run, duration=float(duration), warmup=warm, dt=dt)
    return dataclasses.replace(sc, traffic=traffic, run=run)


def collect(sc: Scenario, source: str, density: float, duration: float, progress: bool = False) -> TrafficSample:
    """Run ``source`` on the scenario's ring at ``density`` [veh/km/lane] and collect statistics."""
    s2 = _scenario_for(sc, source, density, duration)
    path = road_path(s2)
    src = make_source(s2)
    classes = src.classes
    lengths = np.array([class_length(c) for c in classes])
    masses = np.array([class_mass(c) for c in classes])
    heavy = classes.index("heavy_truck") if "heavy_truck" in classes else -1
    step = s2.traffic.step
    every = max(1, round(1.0 / step))
    n_warm = warmup_steps(s2)
    n_rec = round(duration / step)
    speeds: dict[str, list[np.ndarray]] = {c: [] for c in classes}
    gaps, heads, times, onb, hvb, wgt, lane_sd = [], [], [], [], [], [], []
    lane_count = np.zeros(path.lanes)
    changes = 0
    last_cross: dict[int, float] = {}
    prev: TrafficFrame | None = None
    try:
        start_traffic(src, n_warm)
        t0 = src.time
        for k in tqdm(range(n_rec + 1), desc=f"{source} {density:g}", disable=not progress, leave=False):
            if k:
                src.step()
            f = src.current
            before = prev
            if prev is not None:
                changes += _lane_changes(prev, f)
                _crossings(prev, f, path, last_cross, heads)
            prev = f
            if k % every:
                continue
            t = f.time - t0
            times.append(t)
            v = measured_speeds(src, before, f, path)  # the CA's: distance over time since the last update
            known = np.isfinite(v)
            for ci, c in enumerate(classes):
                m = (f.cls == ci) & known
                if m.any():
                    speeds[c].append(v[m])
            gaps.append(_space_gaps(f, path, lengths))
            lane_count += np.bincount(f.lane, minlength=path.lanes)[: path.lanes]
            lane_sd.extend(_lane_speed_sd(f.lane[known], v[known], path.lanes))
            on = (f.s > 0.0) & (f.s - lengths[f.cls] < path.bridge)
            onb.append(on.sum())
            hvb.append((on & (f.cls == heavy)).sum())
            wgt.append(np.nansum(masses[f.cls[on]]) * G)
        n_veh = len(prev.ids) if prev is not None else 0
    finally:
        src.close()
    sample = TrafficSample(source=source, density=float(density), duration=float(duration), n_vehicles=n_veh,
                           lanes=path.lanes, ring_km=path.length * PER_KM)
    sample.speed = {c: np.concatenate(v) for c, v in speeds.items() if v}
    sample.gap = np.concatenate(gaps) if gaps else np.zeros(0)
    sample.headway = np.array(heads)
    sample.lane_share = lane_count / max(1.0, lane_count.sum())
    sample.lane_changes_per_veh_h = changes / max(1, n_veh) / (duration / HOUR)
    sample.lane_speed_sd = np.array(lane_sd, float)
    sample.on_bridge = np.array(onb, float)
    sample.heavy_on_bridge = np.array(hvb, float)
    sample.bridge_weight = np.array(wgt, float)
    sample.time = np.array(times)
    v_all = sample.all_speeds()
    sample.mean_speed = float(v_all.mean()) if len(v_all) else 0.0
    sample.flow = sample.placed_density * sample.mean_speed * KMH_PER_MS
    return sample


def check_sweep(sc: Scenario, densities: np.ndarray, duration: float) -> None:
    """Refuse, before any run, a density whose vehicles do not fit on the ring of SUMO or of the CA (on average,
    and as the seed deals them to the lanes): the scenario's own ``traffic.density`` (which the scenario's loading
    checked for its own source only) and every density of the sweep.

    Raises
    ------
    ConfigError
        ``traffic.density`` of the scenario file or ``--densities``: the density and why (the loader's check
        of ``traffic.density`` on that source's ring).
    """
    asked = [(sc.source, "traffic.density", float(sc.traffic.density or 33.0))]
    asked += [("--densities", "densities", float(d)) for d in densities]
    for where, key, d in asked:
        for s in SOURCES:
            try:
                s2 = _scenario_for(sc, s, d, duration)
                check_density(s2, warn=False)
                check_ring(s2)  # the seed's own deal of the vehicles to the lanes
            except ConfigError as exc:
                raise ConfigError(where, key, d, f"{exc.message} (on the {s} ring of {sc.path_length:.1f} m, "
                                  f"which compare-traffic runs)") from None


def _lane_speed_sd(lane_of: np.ndarray, speed: np.ndarray, lanes: int) -> list[float]:
    """Standard deviation of the speeds [m/s] of the vehicles (their lanes ``lane_of``) in each lane (lanes
    with two or more): zero when a lane moves as one rigid platoon."""
    out = []
    for lane in range(lanes):
        v = speed[lane_of == lane]
        if len(v) >= 2:
            out.append(float(np.std(v)))
    return out


def _lane_changes(f0: TrafficFrame, f1: TrafficFrame) -> int:
    _, i0, i1 = np.intersect1d(f0.ids, f1.ids, assume_unique=True, return_indices=True)
    return int((f0.lane[i0] != f1.lane[i1]).sum())


def _crossings(f0: TrafficFrame, f1: TrafficFrame, path, last: dict[int, float], heads: list[float]) -> None:
    """Time headways at the bridge start (s = 0), per lane, crossing times interpolated linearly."""
    _, i0, i1 = np.intersect1d(f0.ids, f1.ids, assume_unique=True, return_indices=True)
    s0, s1 = f0.s[i0], f1.s[i1]
    if path.periodic:
        s1 = s0 + ring_advance(s0, s1, path.length)
    hit = (s0 < 0.0) & (s1 >= 0.0)
    if not hit.any():
        return
    frac = -s0[hit] / np.maximum(s1[hit] - s0[hit], 1e-12)
    tc = f0.time + frac * (f1.time - f0.time)
    lanes = f1.lane[i1][hit]
    for lane, t in sorted(zip(lanes.tolist(), tc.tolist()), key=lambda p: p[1]):
        if lane in last:
            heads.append(t - last[lane])
        last[lane] = t


def _space_gaps(f: TrafficFrame, path, lengths: np.ndarray) -> np.ndarray:
    """Bumper-to-bumper gaps to the leader in the same lane [m] (ring)."""
    out = []
    for lane in np.unique(f.lane):
        m = f.lane == lane
        order = np.argsort(f.s[m])
        front = f.s[m][order]
        length = lengths[f.cls[m]][order]
        if len(front) < 2:
            continue
        lead_front = np.roll(front, -1)
        lead_len = np.roll(length, -1)
        gap = lead_front - lead_len - front
        if path.periodic:
            gap[-1] += path.length
        out.append(gap)
    return np.concatenate(out) if out else np.zeros(0)


# ---------------------------------------------------------------------------
# comparison table
# ---------------------------------------------------------------------------


def _ks(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    if len(a) < 2 or len(b) < 2:
        return float("nan"), float("nan")
    r = sps.ks_2samp(a, b)
    return float(r.statistic), float(r.pvalue)


def _rel(a: float, b: float) -> float:
    return (a - b) / b if b not in (0.0,) and np.isfinite(b) else float("nan")


def comparison_table(sumo: TrafficSample, ca: TrafficSample) -> list[dict[str, object]]:
    """One row per compared statistic: both sources' values, relative difference of means, KS."""
    rows: list[dict[str, object]] = []

    def dist(name: str, unit: str, a: np.ndarray, b: np.ndarray) -> None:
        ma = float(np.mean(a)) if len(a) else float("nan")
        mb = float(np.mean(b)) if len(b) else float("nan")
        ks, p = _ks(a, b)
        rows.append({"statistic": f"{name} (mean)", "unit": unit, "sumo": ma, "ca": mb, "rel_diff": _rel(ma, mb),
                     "ks": ks, "ks_p": p, "n_sumo": len(a), "n_ca": len(b)})

    def scalar(name: str, unit: str, a: float, b: float) -> None:
        rows.append({"statistic": name, "unit": unit, "sumo": a, "ca": b, "rel_diff": _rel(a, b), "ks": float("nan"),
                     "ks_p": float("nan"), "n_sumo": 1, "n_ca": 1})

    dist("speed, all vehicles", "m/s", sumo.all_speeds(), ca.all_speeds())
    for c in CLASS_ORDER:
        if c in sumo.speed or c in ca.speed:
            dist(f"speed, {c}", "m/s", sumo.speed.get(c, np.zeros(0)), ca.speed.get(c, np.zeros(0)))
    dist("space gap", "m", sumo.gap, ca.gap)
    dist("time headway at bridge start", "s", sumo.headway, ca.headway)
    for lane in range(max(len(sumo.lane_share), len(ca.lane_share))):
        a = float(sumo.lane_share[lane]) if lane < len(sumo.lane_share) else float("nan")
        b = float(ca.lane_share[lane]) if lane < len(ca.lane_share) else float("nan")
        scalar(f"lane use share, lane {lane}", "-", a, b)
    scalar("lane changes per vehicle-hour", "1/h", sumo.lane_changes_per_veh_h, ca.lane_changes_per_veh_h)
    dist("speed sd within a lane", "m/s", sumo.lane_speed_sd, ca.lane_speed_sd)
    dist("vehicles on the bridge", "-", sumo.on_bridge, ca.on_bridge)
    dist("heavy trucks on the bridge", "-", sumo.heavy_on_bridge, ca.heavy_on_bridge)
    dist("weight on the bridge", "N", sumo.bridge_weight, ca.bridge_weight)
    scalar("flow (k v)", "veh/h/lane", sumo.flow, ca.flow)
    return rows


def format_table(rows: list[dict[str, object]]) -> str:
    """The table as fixed-width text."""
    head = f"{'statistic':<36} {'unit':<11} {'SUMO':>12} {'CA':>12} {'rel.diff':>9} {'KS':>6} {'KS p':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        def f(x: object, w: int, p: str) -> str:
            return f"{format(x, p):>{w}}" if isinstance(x, float) and np.isfinite(x) else f"{'-':>{w}}"

        lines.append(f"{r['statistic']:<36} {r['unit']:<11} {f(r['sumo'], 12, '.4g')} {f(r['ca'], 12, '.4g')} "
                     f"{f(r['rel_diff'], 9, '+.3f')} {f(r['ks'], 6, '.3f')} {f(r['ks_p'], 8, '.2g')}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------


def compare_traffic(scenario: Scenario, out_dir: Path, densities: np.ndarray | None = None,
                    duration: float | None = None, progress: bool = True, overwrite: bool = False) -> Path:
    """Run SUMO and the CA on the scenario's ring and write ``compare.h5``, figures and ``summary.csv``.

    Parameters
    ----------
    scenario
        The scenario (composition, density, road lengths, seed).
    out_dir
        Output folder.
    densities
        Density sweep for the fundamental diagrams [veh/km/lane] (None: only the scenario's density).
    duration
        Recorded seconds per run (default ``run.duration``).

    Returns
    -------
    Path
        The HDF5 file.
    """
    from cosim.io.writer import ResultsWriter

    out_dir = Path(out_dir)
    h5path = out_dir / "compare.h5"
    duration = float(duration or scenario.run.duration)
    density = float(scenario.traffic.density or 33.0)
    if scenario.traffic.source in ("site", "listed"):  # their traffic is not a ring's: the two rings are compared
        what = ("the site's counts, speeds and WIM records" if scenario.traffic.source == "site"
                else "the [[traffic.vehicles]]")
        log.warning("%s: traffic.source = %r: compare-traffic compares SUMO and the CA on the ring at traffic.density "
                    "= %g veh/km/lane and traffic.composition = %s; %s are not used", scenario.source or "<scenario>",
                    scenario.traffic.source, density, dict(scenario.traffic.composition), what)
    dens = np.asarray(densities, float) if densities is not None else np.zeros(0)
    check_sweep(scenario, dens, duration)
    writer = ResultsWriter(h5path, scenario.text, {"kind": "compare-traffic", "seed": scenario.run.seed,
                                                    "density": density, "duration": duration}, overwrite=overwrite)
    try:
        main = {s: collect(scenario, s, density, duration, progress) for s in SOURCES}
        rows = comparison_table(main["sumo"], main["ca"])
        fd = {s: [] for s in SOURCES}
        placed = []
        for d in dens:
            for s in SOURCES:
                smp = collect(scenario, s, float(d), duration, progress)
                fd[s].append((smp.mean_speed, smp.flow))
                if s == SOURCES[0]:
                    placed.append(smp.placed_density)
                elif smp.placed_density != placed[-1]:
                    log.warning("density %g veh/km/lane: %s held %.4g veh/km/lane, %s %.4g", d, SOURCES[0],
                                placed[-1], s, smp.placed_density)
        for s, smp in main.items():
            g = f"{s}"
            for c, v in smp.speed.items():
                writer.array(f"{g}/speed/{c}", v, "m/s")
            writer.array(f"{g}/gap", smp.gap, "m")
            writer.array(f"{g}/headway", smp.headway, "s")
            writer.array(f"{g}/lane_share", smp.lane_share, "-")
            writer.array(f"{g}/lane_speed_sd", smp.lane_speed_sd, "m/s")
            writer.array(f"{g}/time", smp.time, "s")
            writer.array(f"{g}/on_bridge", smp.on_bridge, "-")
            writer.array(f"{g}/heavy_on_bridge", smp.heavy_on_bridge, "-")
            writer.array(f"{g}/bridge_weight", smp.bridge_weight, "N")
            writer.set_attrs(g, mean_speed=smp.mean_speed, flow=smp.flow, n_vehicles=smp.n_vehicles,
                             lane_changes_per_veh_h=smp.lane_changes_per_veh_h)
        if len(dens):
            writer.array("fd/density", np.array(placed), "veh/km/lane")  # the rings' whole vehicles: q = k v
            writer.array("fd/density_requested", dens, "veh/km/lane")
            for s in SOURCES:
                arr = np.array(fd[s])
                writer.array(f"fd/{s}_speed", arr[:, 0], "m/s")
                writer.array(f"fd/{s}_flow", arr[:, 1], "veh/h/lane")
        table = np.array([(str(r["statistic"]).encode(), str(r["unit"]).encode(), r["sumo"], r["ca"], r["rel_diff"],
                           r["ks"], r["ks_p"]) for r in rows],
                         dtype=[("statistic", "S48"), ("unit", "S12"), ("sumo", "f8"), ("ca", "f8"),
                                ("rel_diff", "f8"), ("ks", "f8"), ("ks_p", "f8")])
        writer.array("summary", table, json_units())
    except BaseException as exc:
        writer.fail(exc)
        raise
    path = writer.finish()
    with (out_dir / "summary.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(format_table(rows))
    from cosim.viz.traffic import compare_figures

    compare_figures(path, out_dir)
    return path


def json_units() -> str:
    """Units of the summary table columns (JSON)."""
    import json

    return json.dumps({"statistic": "-", "unit": "-", "sumo": "see unit", "ca": "see unit", "rel_diff": "-",
                       "ks": "-", "ks_p": "-"})
