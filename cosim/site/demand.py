"""The demand that reproduces a site: which vehicle enters when, in which lane, at what speed, as what.

The traffic source (:class:`cosim.traffic.site.SiteTraffic`) asks SUMO's ``routeSampler`` for the
arrival times at the bridge entrance of every lane x class x interval count (exactly the counted number,
uniformly random in each interval: Poisson arrivals conditioned on the count) and hands them to
:func:`plan`, which decides the rest without SUMO:

* **speeds**: the library classes get one SUMO vehicle type per lane and class whose ``speedFactor``
  distribution is the normal distribution of the site's spot speeds of that lane and class
  (:func:`speed_factor`), and every library vehicle its own speed from it, a *stratified* draw
  (:func:`stratified_speeds`: the n vehicles of a lane and class take one draw from each of n
  equal-probability slices of the distribution, in random order), so that the vehicles of a lane and
  class represent the site's distribution as a whole even where they are few (independent draws leave
  the mean of n vehicles off by ``sd / sqrt(n)``: 5 % for the three light trucks of lane 2 in the
  example's morning hour, 2.2 % stratified); a WIM vehicle drives at its record's measured speed;
* **heavy vehicles** (the class map's WIM classes): each one is a WIM record -- ``bootstrap``: drawn
  uniformly from the records of its lane (of all lanes when its lane has fewer than :data:`MIN_POOL`;
  the vehicle then drives at the speed of one of its lane's own records, drawn as well), a *balanced*
  bootstrap (:class:`BalancedDraws`: every record of the pool once, in random order, before any
  again), optionally perturbed by BTLS's garage kernels; ``replay``: the records themselves
  at their own times, lanes and speeds -- with its own dynamic model
  (:func:`cosim.site.trucks.record_model`) and its own length;
* **insertion**: every vehicle enters at the start of the road in its counted lane, ``distance /
  speed`` (its own speed) before its arrival time at the bridge, so the detector sees the counted
  profile.

Times of day are seconds from midnight of the counts' first day; simulation times are seconds from the
start of the simulation, ``t0`` in time of day.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr, ndtri

from cosim.core.errors import ConfigError
from cosim.site.counts import Counts
from cosim.site.data import SiteData
from cosim.site.sampling import GarageKernel, perturb
from cosim.site.trucks import model_class, record_model
from cosim.site.wim import WimRecord
from cosim.vehicles.models import VehicleModel

log = logging.getLogger(__name__)

MIN_POOL: int = 20
"""Fewest WIM records of a lane to bootstrap that lane's heavy vehicles from its own records."""
SPEED_BOUND: float = 4.0
"""The speed-factor distributions are normal truncated at this many standard deviations."""
MAX_REDRAWS: int = 50
"""Garage-kernel draws tried per vehicle before the unperturbed record is used."""


def speed_factor(mean: float, sd: float, limit: float) -> tuple[float, float, float, float]:
    """SUMO's ``normc(mean, dev, min, max)`` speed factor of a normal spot-speed distribution.

    Parameters
    ----------
    mean, sd
        Spot-speed mean and standard deviation [m/s].
    limit
        The road's speed limit [m/s] (the factor multiplies it).

    Returns
    -------
    ``(mean, dev, lo, hi)`` relative to ``limit``, truncated at :data:`SPEED_BOUND` standard deviations
    (lower bound at least 0.1): the truncation moves the mean by nothing and the sd by less than 0.1 %.
    """
    m, s = mean / limit, max(sd, 0.0) / limit
    return m, s, max(0.1, m - SPEED_BOUND * s), m + SPEED_BOUND * s


def normc(mean: float, sd: float, limit: float) -> str:
    """The ``speedFactor`` attribute text of :func:`speed_factor`."""
    return "normc({:.6g},{:.6g},{:.6g},{:.6g})".format(*speed_factor(mean, sd, limit))


def dawdle(sigma: float, accel: float, period: float) -> tuple[float, float]:
    """Mean and standard deviation [m/s] of the speed a Krauss driver loses to its imperfection.

    SUMO's Krauss model draws a random deceleration ``U(0, 1) sigma accel`` and keeps it for ``period``
    (``sigmaStep``, or the simulation step): in free flow the speed lies below the desired speed by
    ``U(0, 1) sigma accel period``, on average ``sigma accel period / 2`` with a standard deviation
    ``sigma accel period / sqrt(12)`` (measured in SUMO 1.28 on a free road: 0.653 m/s against 0.650 m/s
    for sigma 0.5, accel 2.6 m/s^2, period 1 s; 0.065 m/s against 0.065 m/s at a 0.1 s step).  The desired
    speeds of the site's vehicle types are the spot speeds plus the mean and less the variance of this
    loss (:func:`desired_speed`), so that the spot speeds come out as measured.
    """
    w = sigma * accel * period
    return 0.5 * w, w / math.sqrt(12.0)


def desired_speed(mean: float, sd: float, loss: tuple[float, float]) -> tuple[float, float]:
    """(mean, sd) [m/s] of the desired speeds whose spot speeds, after the driver's loss
    (:func:`dawdle`), have ``mean`` and ``sd`` (the variances subtract; sd at least 0)."""
    lm, ls = loss
    return mean + lm, math.sqrt(max(sd * sd - ls * ls, 0.0))


@dataclass(frozen=True)
class PlannedVehicle:
    """One vehicle of the site demand.

    Attributes
    ----------
    id
        SUMO vehicle id.
    cls
        Model class.
    lane
        Lane, 0 = rightmost.
    t_bridge
        Planned arrival at the bridge entrance, time of day [s].
    depart
        Insertion time, simulation time [s].
    speed
        Planned speed at the bridge [m/s]: a WIM vehicle's record's, a library vehicle's stratified draw
        of its lane and class's spot speeds (:func:`stratified_speeds`); the desired speed is this plus
        the driver's mean loss (:func:`dawdle`).  ``None``: no site speed for its class, its type's
        distribution.
    record
        Index into :attr:`SiteDemand.records` (-1: a library vehicle).
    """

    id: str
    cls: str
    lane: int
    t_bridge: float
    depart: float
    speed: float | None
    record: int


@dataclass(frozen=True)
class SiteDemand:
    """The planned demand of a site (:func:`plan`).

    Attributes
    ----------
    t0
        Time of day of simulation time 0 [s].
    classes
        Model classes of the counts.
    wim_classes
        Those drawn from WIM records.
    speed_mean, speed_sd
        (n_lanes, n_classes) spot-speed mean and sd [m/s] the library types are fitted to (NaN: no site
        speed, the class's mean over the lanes that have one is used).
    vehicles
        The vehicles, by insertion time.
    records
        The WIM records the WIM vehicles are (drawn, perturbed or replayed).
    models
        The dynamic model of each record.
    redrawn
        Garage-kernel draws refused by the assembler and drawn again.
    """

    t0: float
    classes: tuple[str, ...]
    wim_classes: tuple[str, ...]
    speed_mean: np.ndarray
    speed_sd: np.ndarray
    vehicles: tuple[PlannedVehicle, ...]
    records: tuple[WimRecord, ...]
    models: tuple[VehicleModel, ...]
    redrawn: int = 0

    def lane_speed(self, lane: int, cls: str) -> tuple[float, float]:
        """(mean, sd) [m/s] of the spot speeds of a lane and class."""
        j = self.classes.index(cls)
        return float(self.speed_mean[lane, j]), float(self.speed_sd[lane, j])


def counted(counts: Counts, t_begin: float, t_end: float) -> dict[tuple[int, str], list[tuple[float, float, int]]]:
    """The count intervals overlapping ``[t_begin, t_end)`` (time of day [s]) per (lane, model class).

    Returns
    -------
    ``{(lane, class): [(begin, end, count), ...]}`` for the model classes of the counts, whole intervals
    (the arrivals outside the window are dropped after sampling, which keeps the rate unbiased).
    """
    c = counts.by_model_class()
    keep = (c.end > t_begin) & (c.start < t_end)
    out = {}
    for lane in range(c.n_lanes):
        for j, cls in enumerate(c.classes):
            out[(lane, cls)] = [(float(a), float(b), int(n)) for a, b, n, k in
                                zip(c.start, c.end, c.count[lane, j], keep) if k]
    return out


def speed_tables(site: SiteData, classes: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(mean, sd) [m/s] per lane x class; a lane without a site speed takes the class's mean over the
    lanes that have one (NaN when no lane has)."""
    n = site.n_lanes
    if site.speeds is None:
        return np.full((n, len(classes)), np.nan), np.full((n, len(classes)), np.nan)
    mean, sd = site.speed_table(tuple(classes))
    mean, sd = np.array(mean, float), np.array(sd, float)
    for j in range(len(classes)):
        ok = np.isfinite(mean[:, j])
        if ok.any() and not ok.all():
            mean[~ok, j] = mean[ok, j].mean()
            sd[~ok, j] = sd[ok, j].mean()
    return mean, sd


def lane_pools(records: Sequence[WimRecord], n_lanes: int, classes: Sequence[str], class_map,
               min_pool: int = MIN_POOL) -> dict[tuple[int, str], np.ndarray]:
    """Indices of the records each lane and WIM class bootstraps from: its own lane's, or every lane's
    when its lane has fewer than ``min_pool``."""
    cls = np.array([model_class(r, class_map) for r in records], dtype=object)
    lane = np.array([r.lane for r in records], int)
    out = {}
    for c in classes:
        all_c = np.flatnonzero(cls == c)
        for ln in range(n_lanes):
            own = all_c[lane[all_c] == ln]
            out[(ln, c)] = own if len(own) >= min_pool else all_c
    return out


def plan(site: SiteData, arrivals: Mapping[tuple[int, str], Sequence[float]], t0: float, t_end: float,
         distance: float, rng: np.random.Generator, trucks: str = "bootstrap",
         kernel: GarageKernel | None = None,
         loss: Mapping[str, tuple[float, float]] | None = None) -> SiteDemand:
    """Plan the site's demand from the arrival times at the bridge.

    Parameters
    ----------
    site
        The site's data (:func:`cosim.site.data.load_site`).
    arrivals
        Arrival times at the bridge entrance, time of day [s], per (lane, model class) (e.g. SUMO's
        ``routeSampler`` on :func:`counted`); for ``trucks = "replay"`` those of the WIM classes are
        replaced by the records' own times.
    t0
        Time of day of simulation time 0 [s].
    t_end
        Last time of day planned [s] (the end of the run).
    distance
        From the insertion point to the bridge entrance [m].
    rng
        The seeded generator of the bootstrap and the kernels.
    trucks
        ``"bootstrap"`` or ``"replay"``.
    kernel
        Garage kernel of the bootstrap (``None``: plain resampling).
    loss
        Mean and sd [m/s] of the speed the drivers of each class lose to the car-following model's
        imperfection (:func:`dawdle`; a class not in it: none): a library vehicle's planned speed is
        drawn with the sd :func:`desired_speed` leaves, so that its spot speeds have the site's sd.

    Raises
    ------
    ConfigError
        An unknown ``trucks``; heavy vehicles counted but no WIM record to draw them from.
    """
    if trucks not in ("bootstrap", "replay"):
        raise ConfigError(None, "traffic.site.trucks", trucks, 'expected "bootstrap" or "replay"')
    classes = site.counts.by_model_class().classes
    fleet = site.fleet
    wim_classes = tuple(c for c in classes if fleet is not None and c in site.class_map.wim_classes)
    mean, sd = speed_tables(site, classes)
    vehicles: list[PlannedVehicle] = []
    records: list[WimRecord] = []
    models: list[VehicleModel] = []
    index: dict[int, int] = {}  # fleet record -> index in records (plain bootstrap and replay share)
    redrawn = 0

    def own(k: int) -> int:
        if k not in index:
            index[k] = len(records)
            records.append(fleet.records[k])
            models.append(fleet.models[k])
        return index[k]

    for (lane, cls), times in sorted(arrivals.items()):
        if cls in wim_classes:
            continue
        j = classes.index(cls)
        m = mean[lane, j]
        times = [float(t) for t in times if t0 <= t < t_end]
        if np.isfinite(m) and m > 0:
            s_plan = desired_speed(m, sd[lane, j], (0.0, (loss or {}).get(cls, (0.0, 0.0))[1]))[1]
            speeds: list[float | None] = stratified_speeds(m, s_plan, len(times), rng).tolist()
        else:
            speeds = [None] * len(times)
        n = 0
        for t, speed in zip(times, speeds):
            travel = distance / speed if speed is not None else 0.0
            if t - t0 - travel >= 0.0:
                vehicles.append(PlannedVehicle(f"{cls}.{lane}.{n}", cls, lane, t, float(t - t0 - travel), speed, -1))
                n += 1
    if wim_classes:
        assert fleet is not None
        if trucks == "replay":
            replayed = 0
            for k in sorted(range(len(fleet.records)), key=lambda i: (fleet.records[i].time, i)):
                r = fleet.records[k]
                if model_class(r, site.class_map) not in wim_classes or not (t0 <= r.time < t_end):
                    continue
                dep = r.time - t0 - distance / r.speed
                if dep >= 0.0:
                    vehicles.append(PlannedVehicle(f"wim.{k}", model_class(r, site.class_map), r.lane,
                                                   float(r.time), float(dep), float(r.speed), own(k)))
                    replayed += 1
            _replay_shortfall(site, arrivals, wim_classes, t0, t_end, replayed)
        else:
            pools = lane_pools(fleet.records, site.n_lanes, wim_classes, site.class_map)
            own_lane = lane_pools(fleet.records, site.n_lanes, wim_classes, site.class_map, min_pool=1)
            for (lane, cls), times in sorted(arrivals.items()):
                if cls not in wim_classes:
                    continue
                pool = pools[(lane, cls)]
                if len(times) and len(pool) == 0:
                    raise ConfigError(fleet.source, "records", 0,
                                      f"{len(times)} {cls} vehicles counted in lane {lane + 1} but no WIM record "
                                      "of that class to draw them from")
                n = 0
                deck = BalancedDraws(pool, rng)
                for t in times:
                    if not t0 <= t < t_end:
                        continue
                    k = deck.draw()
                    if kernel is None:
                        ri = own(k)
                    else:
                        rec, model, tries = _perturbed(fleet.records[k], kernel, rng, site.class_map)
                        redrawn += tries
                        ri = len(records)
                        records.append(rec)
                        models.append(model)
                    speed = records[ri].speed
                    if fleet.records[k].lane != lane:  # drawn from another lane: a speed of this lane
                        speed = _lane_speed(fleet, own_lane[(lane, cls)], lane, mean[lane, classes.index(cls)],
                                            sd[lane, classes.index(cls)], speed, rng)
                    dep = t - t0 - distance / speed
                    if dep >= 0.0:
                        vehicles.append(PlannedVehicle(f"wim.{cls}.{lane}.{n}", cls, lane, float(t), float(dep), float(speed), ri))
                        n += 1
    vehicles.sort(key=lambda p: (p.depart, p.id))
    if redrawn:
        log.info("garage kernel: %d perturbed draws the assembler refused were drawn again", redrawn)
    return SiteDemand(float(t0), tuple(classes), wim_classes, mean, sd, tuple(vehicles), tuple(records),
                      tuple(models), redrawn)


class BalancedDraws:
    """Balanced bootstrap draws from a pool of record indices (Davison, Hinkley and Schechtman 1986,
    "Efficient bootstrap simulation", *Biometrika* 73(3)): the pool in a random order, reshuffled when it
    is used up, so every record is drawn once before any is drawn again.

    Each draw is uniform over the pool, as with plain resampling, but the records' frequencies among
    the draws are balanced: drawn as many times as the pool has records (the example's day: 397 heavy
    vehicles of lane 1 from its 397 records), the drawn gross weights are the records' own, where plain
    resampling leaves a KS distance of about ``0.87 / sqrt(n)`` on average and above 0.05 for one seed
    in ten at n = 589.
    """

    def __init__(self, pool: np.ndarray, rng: np.random.Generator) -> None:
        self.pool = np.asarray(pool)
        self.rng = rng
        self._order = np.zeros(0, self.pool.dtype)
        self._next = 0

    def draw(self) -> int:
        """The next record index."""
        if self._next >= len(self._order):
            self._order = self.rng.permutation(self.pool)
            self._next = 0
        k = int(self._order[self._next])
        self._next += 1
        return k


def _clock(t: float) -> str:
    """``hh:mm`` of a time of day [s] (days past the first wrap)."""
    m = int(t // 60.0) % (24 * 60)
    return f"{m // 60:02d}:{m % 60:02d}"


def replay_shortfall(site: SiteData, t0: float, t_end: float, distance: float) -> None:
    """The warning of :func:`plan` for ``trucks = "replay"`` (:func:`_replay_shortfall`) without planning the
    demand, for ``cosim validate``: the counted heavy vehicles of ``[t0, t_end)`` (time of day [s]) spread evenly
    over their intervals against the WIM records a replay would run in it (inserted ``distance`` [m] before the
    bridge, as :func:`plan` inserts them)."""
    fleet = site.fleet
    classes = site.counts.by_model_class().classes
    wim_classes = tuple(c for c in classes if fleet is not None and c in site.class_map.wim_classes)
    if not wim_classes:
        return
    arrivals = {key: [a + (i + 0.5) * (b - a) / n for a, b, n in ivs for i in range(n)]
                for key, ivs in counted(site.counts, t0, t_end).items() if key[1] in wim_classes}
    replayed = sum(1 for r in fleet.records if model_class(r, site.class_map) in wim_classes
                   and t0 <= r.time < t_end and r.time - t0 - distance / r.speed >= 0.0)
    _replay_shortfall(site, arrivals, wim_classes, t0, t_end, replayed)


def _replay_shortfall(site: SiteData, arrivals: Mapping[tuple[int, str], Sequence[float]], wim_classes: Sequence[str],
                      t0: float, t_end: float, replayed: int) -> None:
    """Warn when ``trucks = "replay"`` runs clearly fewer heavy vehicles than the counts have in the run's window:
    the replay takes the WIM records of the window, and a WIM file of other hours (or days) leaves the run without
    the counted heavy traffic (a record at 00:23 and a run at 07:00 ran no heavy vehicle, silently)."""
    counted = sum(sum(1 for t in times if t0 <= t < t_end) for (_, cls), times in arrivals.items() if cls in wim_classes)
    if counted == 0 or replayed >= 0.5 * counted:
        return
    src = getattr(site.fleet, "source", None) or "the WIM records"
    log.warning("traffic.site.trucks = \"replay\": %d WIM records of %s fall in the run's window %s-%s against %d "
                "heavy vehicles (%s) counted there: the run has the records' heavy traffic, not the counts'; "
                "trucks = \"bootstrap\" draws the counted vehicles from the records", replayed, src, _clock(t0),
                _clock(t_end), counted, ", ".join(wim_classes))


def stratified_speeds(mean: float, sd: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` speeds [m/s] of ``N(mean, sd^2)`` truncated at :data:`SPEED_BOUND` standard deviations, stratified.

    The truncated distribution's probability range is cut into ``n`` equal slices; vehicle ``i`` takes
    a uniform draw inside slice ``pi(i)`` of a random permutation ``pi`` (Latin hypercube sampling,
    McKay, Beckman and Conover 1979, *Technometrics* 21(2)), mapped through the inverse CDF.  Each speed
    is distributed as the truncated normal and every slice is used once, so the mean of the ``n`` scatters
    far less than the ``sd / sqrt(n)`` of independent draws: measured 0.46 times that for n = 3 (the
    tail slices are wide), 0.15 times for n = 16, 0.03 times for n = 200.
    """
    if n == 0:
        return np.zeros(0)
    if not sd > 0:
        return np.full(n, float(mean))
    lo, hi = ndtr(-SPEED_BOUND), ndtr(SPEED_BOUND)
    u = (rng.permutation(n) + rng.uniform(0.0, 1.0, n)) / n
    return mean + sd * ndtri(lo + (hi - lo) * u)


def _lane_speed(fleet, own: np.ndarray, lane: int, mean: float, sd: float, fallback: float,
                rng: np.random.Generator) -> float:
    """The speed [m/s] of a heavy vehicle of ``lane`` whose record was drawn from another lane: a speed of
    one of the lane's own records, else a draw from the lane's spot-speed normal, else ``fallback``."""
    own = [i for i in own if fleet.records[int(i)].lane == lane]
    if own:
        return float(fleet.records[int(own[rng.integers(0, len(own))])].speed)
    if np.isfinite(mean) and mean > 0:
        return float(max(rng.normal(mean, sd if np.isfinite(sd) else 0.0), 0.5 * mean))
    return float(fallback)


def _perturbed(rec: WimRecord, kernel: GarageKernel, rng: np.random.Generator, class_map) -> tuple[WimRecord, VehicleModel, int]:
    """A garage-kernel perturbation of ``rec`` the assembler accepts (the record itself after
    :data:`MAX_REDRAWS` refusals), its model and the number of refused draws."""
    for tries in range(MAX_REDRAWS):
        p = perturb(rec, kernel, rng)
        try:
            return p, record_model(p, class_map), tries
        except ConfigError:
            continue
    log.warning("%s: %d garage-kernel draws refused by the assembler; the record is used as it is", rec.where,
                MAX_REDRAWS)
    return rec, record_model(rec, class_map), MAX_REDRAWS


def record_length(rec: WimRecord, model: VehicleModel) -> float:
    """The vehicle length [m] of a WIM vehicle (its model's: the record's, or wheelbase + overhangs)."""
    length = float(model.length)
    return length if math.isfinite(length) and length > 0 else float(rec.wheelbase) + 2.7
