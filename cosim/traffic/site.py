"""Site traffic: SUMO calibrated to a site's counts, spot speeds and weigh-in-motion records.

:class:`SiteTraffic` is a :class:`~cosim.traffic.sumo.SumoTraffic` on the open roadway-bridge-roadway
path whose demand reproduces the site (``traffic.source = "site"``, ``[traffic.site]``):

1. **arrivals**: for every lane x model class, SUMO's ``routeSampler`` tool turns the count intervals
   into exactly the counted number of arrivals at the bridge entrance, each uniformly random in its
   interval (:func:`sumo_net.demand.route_sampler`; Poisson arrivals conditioned on the count, so the
   counts are held interval by interval);
2. **the plan** (:func:`cosim.site.demand.plan`): library vehicles get a vehicle type per lane and
   class with ``speedFactor = normc(...)`` fitted to the spot speeds, and each one its own stratified
   draw of it as the vehicle's ``speedFactor``; every heavy vehicle is a WIM record (bootstrap per lane
   or replay) with its own vehicle type (the record's length), its measured speed (``speedFactor`` of
   the vehicle) and its own dynamic model (:meth:`vehicle_model_spec`); each vehicle is inserted in its
   counted lane (``departLane``) ``distance / speed`` (its own speed) before its arrival;
3. **lanes**: lane changes follow ``[traffic.sumo]`` except ``lcKeepRight = traffic.site.keep_right``
   (default 0: vehicles change lanes to overtake, not to return right, so the counted lane shares reach
   the bridge) and ``lcOvertakeRight = 1`` (:data:`OVERTAKE_RIGHT`); with ``exclude_lanes`` a class the
   counts never saw in a lane may not use it (SUMO lane permissions: trucks kept out of the fast lane
   when the site says so);
4. **the detector**: an induction loop per lane at the bridge entrance records every crossing
   (:meth:`site_detections`), and :meth:`fit_table` compares them with the site
   (:func:`cosim.site.compare.site_fit`).

Clocks: traffic time 0 is the time of day ``traffic.site.start - run.warmup``; the recorded run starts at
``traffic.site.start`` at the bridge.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from cosim.core import seeds
from cosim.core.errors import ConfigError
from cosim.scenario import site as scenario_site
from cosim.scenario.model import Scenario
from cosim.site.compare import Detections, site_fit
from cosim.site.demand import (
    SiteDemand,
    counted,
    dawdle,
    desired_speed,
    normc,
    plan,
    record_length,
)
from cosim.site.sampling import GarageKernel
from cosim.traffic.sumo import SumoTraffic
from cosim.vehicles import library
from cosim.vehicles.models import VehicleModel, vehicle_model
from sumo_net.demand import CountedVehicle, VType, counted_routes, route_sampler
from sumo_net.network import build_network, cache_root

log = logging.getLogger(__name__)

SPEED_MARGIN: float = 1.02
"""A WIM vehicle type's maximum speed is at least this times its record's speed (never capped)."""
OVERTAKE_RIGHT: float = 1.0
"""``lcOvertakeRight`` of the site's vehicle types: vehicles may pass slower vehicles of the lane to
their left.  SUMO's LC2013 forbids it by default above 60 km/h and slows a right-lane vehicle to the
speed of a slower vehicle beside it on the left, which pulls every lane but the leftmost below its
counted speeds, while the site's spot speeds are measured per lane, each lane's own (over the example
site's day, seed 1, the car speed means of the vehicles more than 10 s behind their leader, which no
leader slows: -0.65 %, -1.13 %, +0.03 % in lanes 1, 2, 3 with SUMO's rule, -0.24 %, -0.88 %, -0.03 %
with this; lane 3 has no lane to its left).  ``traffic.sumo.lane_change_params = { lcOvertakeRight =
0 }`` restores SUMO's rule."""


def check_warmup(scenario: Scenario, site=None, classes=None) -> None:
    """ConfigError when ``run.warmup`` is shorter than the slowest site class needs from the start of the road
    (``traffic.sumo.lead_in + road.approach_length``) to the bridge (its mean counted speed; the speed limit
    without speeds).  ``site``, ``classes``: the checked site and its classes (read from the scenario when
    None: ``cosim validate``)."""
    from cosim.site.demand import speed_tables

    site = scenario_site.check(scenario) if site is None else site
    classes = site.counts.by_model_class().classes if classes is None else classes
    mean, _ = speed_tables(site, classes)
    v = float(np.nanmin(mean)) if np.isfinite(mean).any() else scenario.traffic.speed_limit
    distance = scenario.traffic.sumo.lead_in + scenario.road.approach_length
    need = distance / v
    if scenario.run.warmup < need:
        raise ConfigError(scenario.source, "run.warmup", scenario.run.warmup,
                          f"site traffic needs a warm-up of at least {need:.0f} s: the slowest vehicles take "
                          f"that long from the start of the road ({distance:g} m) to the bridge")


def check_replay(scenario: Scenario) -> None:
    """For ``cosim validate``: with ``traffic.site.trucks = "replay"``, warn as the run does when the WIM records of
    the run's window are clearly fewer than the heavy vehicles counted in it
    (:func:`cosim.site.demand.replay_shortfall`;
    a WIM file of other hours ran the run without them)."""
    from cosim.site.demand import replay_shortfall

    if scenario_site.site_of(scenario).config.trucks != "replay":
        return
    site = scenario_site.check(scenario)
    start = scenario_site.start_of(scenario, site)
    replay_shortfall(site, start - scenario.run.warmup, start + scenario.run.duration + 1.0,
                     scenario.traffic.sumo.lead_in + scenario.road.approach_length)


class SiteTraffic(SumoTraffic):
    """SUMO traffic that reproduces a site (module docstring).

    Parameters
    ----------
    scenario
        A scenario with ``traffic.source = "site"`` (its site files are read and checked here if the
        scenario loading has not done it).
    cache_dir
        Cache root of the generated files (default ``$COSIM_CACHE_DIR`` or ``~/.cache/cosim``).

    Raises
    ------
    ConfigError
        A bad site file or key, a run window outside the counts, a warm-up too short for the vehicles of
        the first recorded seconds to reach the bridge.
    """

    def __init__(self, scenario: Scenario, cache_dir: Path | None = None) -> None:
        self.site = scenario_site.check(scenario)
        self.site_config = scenario_site.site_of(scenario).config
        self.start = scenario_site.start_of(scenario, self.site)
        self.day0 = self.start - scenario.run.warmup  # time of day of traffic time 0
        self.distance = scenario.traffic.sumo.lead_in + scenario.road.approach_length
        counts = self.site.counts.by_model_class()
        self.site_classes = counts.classes
        for c in self.site_classes:
            if c not in library.CLASS_ORDER:  # pragma: no cover - the class map only yields library classes
                raise ConfigError(counts.source, "class", c, "not a vehicle class of the library")
        super().__init__(scenario, cache_dir, detectors=True)
        self._types: dict[str, str] = {}
        self._record_of: dict[str, int] = {}  # SUMO id -> record index of the demand
        self.demand: SiteDemand | None = None
        self._check_warmup(scenario)

    # -- network and demand --------------------------------------------------
    def _disallow(self) -> tuple[tuple[int, str], ...]:
        """Lanes the counts never saw a class in, closed to its SUMO vehicle class (``exclude_lanes``)."""
        if not self.site_config.exclude_lanes:
            return ()
        c = self.site.counts.by_model_class()
        total = c.count.sum(axis=2)
        out = []
        for lane in range(c.n_lanes):
            closed = sorted({library.traffic_type(cls).vclass for j, cls in enumerate(c.classes)
                             if total[lane, j] == 0 and total[:, j].sum() > 0})
            if closed:
                out.append((lane, " ".join(closed)))
        return tuple(out)

    def _lead_in_keeps_lanes(self) -> bool:
        """Vehicles keep their counted lane on the lead-in (where they are put on the road); lane changes
        are free from the approach road on."""
        return True

    def _class_of_type(self, type_id: str) -> str:
        return self._types[type_id]

    def _check_warmup(self, scenario: Scenario) -> None:
        check_warmup(scenario, self.site, self.site_classes)

    def _speeds(self) -> tuple[np.ndarray, np.ndarray]:
        from cosim.site.demand import speed_tables

        return speed_tables(self.site, self.site_classes)

    def plan(self) -> SiteDemand:
        """The planned demand (arrivals by routeSampler, then :func:`cosim.site.demand.plan`)."""
        sc = self.scenario
        cfg = self.site_config
        rng = seeds.generator(sc.run.seed, "site")
        t_end = self.start + sc.run.duration + 1.0
        folder = (self.cache_dir or cache_root()) / "sumo" / "site"
        arrivals = {}
        for (lane, cls), ivs in sorted(counted(self.site.counts, self.day0, t_end).items()):
            seed = int(rng.integers(0, 2**31 - 1))
            # routeSampler works on the traffic clock of its own file: intervals as times of day
            arrivals[(lane, cls)] = route_sampler(ivs, seed, f"{cls}_l{lane}", folder)
        kernel = GarageKernel(*cfg.kernel_cv) if cfg.garage_kernel else None
        # planned on SUMO's clock: its time 0 is one traffic step before traffic time 0
        loss = {c: self._loss(c) for c in self.site_classes}
        return plan(self.site, arrivals, self.day0 - self.traffic_step, t_end, self.distance, rng, cfg.trucks, kernel,
                    loss)

    def _vtypes(self, demand: SiteDemand) -> list[VType]:
        sc = self.scenario
        sumo = sc.traffic.sumo
        limit = sc.traffic.speed_limit
        lc = self._lane_change_attrs()
        out = []
        for j, cls in enumerate(demand.classes):
            if cls in demand.wim_classes:
                continue
            t = library.traffic_type(cls)
            loss = self._loss(cls)
            for lane in range(self.spec.lanes):
                m, s = desired_speed(*demand.lane_speed(lane, cls), loss)
                if np.isfinite(m):
                    sf, vmax = normc(m, s, limit), max(t.max_speed, m + 4.0 * s)
                else:  # no site speed for this class: the library's
                    sf, vmax = None, t.max_speed
                tid = f"{cls}@{lane}"
                self._types[tid] = cls
                out.append(VType(tid, t.length, t.min_gap, t.accel, t.decel, vmax, t.sigma, t.tau, t.speed_dev,
                                 t.vclass, sumo.car_follow_model, speed_factor=sf, sigma_step=sumo.sigma_step,
                                 lane_change=lc))
        speeds: dict[int, float] = {}
        cls_of: dict[int, str] = {}
        for v in demand.vehicles:
            if v.record >= 0:
                speeds[v.record] = max(speeds.get(v.record, 0.0), v.speed or 0.0)
                cls_of[v.record] = v.cls
        for k, (rec, model) in enumerate(zip(demand.records, demand.models)):
            if k not in speeds:
                continue
            cls = cls_of[k]
            t = library.traffic_type(cls)
            tid = f"wim{k}"
            self._types[tid] = cls
            out.append(VType(tid, record_length(rec, model), t.min_gap, t.accel, t.decel,
                             max(t.max_speed, SPEED_MARGIN * (speeds[k] + self._loss(cls)[0])), t.sigma, t.tau, 0.0, t.vclass,
                             sumo.car_follow_model, sigma_step=sumo.sigma_step, lane_change=lc))
        return out

    def _lane_change_attrs(self) -> tuple[tuple[str, float], ...]:
        """The lane-change attributes of the site's vehicle types: ``[traffic.sumo]``'s with
        ``lcKeepRight = traffic.site.keep_right`` and, unless ``traffic.sumo.lane_change_params`` sets it,
        ``lcOvertakeRight = 1`` (:data:`OVERTAKE_RIGHT`)."""
        sumo = self.scenario.traffic.sumo
        lc = [(k, self.site_config.keep_right if k == "lcKeepRight" else v) for k, v in sumo.lane_change_attrs()]
        if "lcOvertakeRight" not in sumo.lane_change_params:
            lc.append(("lcOvertakeRight", OVERTAKE_RIGHT))
        return tuple(lc)

    def _loss(self, cls: str) -> tuple[float, float]:
        """Mean and sd [m/s] of the speed a driver of class ``cls`` loses to the Krauss imperfection
        (:func:`cosim.site.demand.dawdle`; none for the other car-following models)."""
        sumo = self.scenario.traffic.sumo
        if not sumo.car_follow_model.startswith("Krauss"):
            return 0.0, 0.0
        t = library.traffic_type(cls)
        return dawdle(t.sigma, t.accel, max(sumo.sigma_step, self.traffic_step))

    def _files(self) -> tuple[Path, Path]:
        net = build_network(self.spec, self.cache_dir)
        if self.demand is None:
            self.demand = self.plan()
        d = self.demand
        types = self._vtypes(d)
        limit = self.scenario.traffic.speed_limit
        vehicles = []
        self._record_of = {}
        for v in d.vehicles:
            if v.record >= 0:
                self._record_of[v.id] = v.record
                vehicles.append(CountedVehicle(v.id, f"wim{v.record}", v.depart, v.lane,
                                               (v.speed + self._loss(v.cls)[0]) / limit))
            else:  # its own planned speed (the type's distribution when the site has none for its class)
                sf = None if v.speed is None else (v.speed + self._loss(v.cls)[0]) / limit
                vehicles.append(CountedVehicle(v.id, f"{v.cls}@{v.lane}", v.depart, v.lane, sf))
        rou = counted_routes(self.spec, types, vehicles, self.cache_dir)
        log.info("site demand: %d vehicles (%d WIM records, %d distinct), %s", len(vehicles), len(self._record_of),
                 len(d.records), self.site_config.trucks)
        return net, rou

    # -- vehicles ---------------------------------------------------------
    def vehicle_model_spec(self, vehicle_id: int) -> VehicleModel | None:
        """The WIM record's own dynamic model of a heavy vehicle (:func:`cosim.site.trucks.record_model`);
        ``None`` (the library model of its class) for the others."""
        info = self._info.get(vehicle_id)
        if info is None or self.demand is None:
            return None
        k = self._record_of.get(info[1])
        return None if k is None else self.demand.models[k]

    def record_models(self) -> list[VehicleModel]:
        """The dynamic models of the WIM records this run may put on the road (empty before :meth:`plan`)."""
        return [] if self.demand is None else list(self.demand.models)

    # -- the detector and the fit -------------------------------------------
    def site_detections(self) -> Detections:
        """Every crossing of the bridge entrance since :meth:`reset`, on the time of day of the site."""
        t, lane, num, speed = self.detections()
        n = len(t)
        cls = np.empty(n, dtype=object)
        gross = np.empty(n)
        axles = np.empty(n, np.int64)
        wim = np.zeros(n, bool)
        lib: dict[str, tuple[float, int]] = {}
        for i, vid in enumerate(num.tolist()):
            cname, sid = self._info[vid]
            cls[i] = cname
            k = self._record_of.get(sid)
            if k is not None and self.demand is not None:
                rec = self.demand.records[k]
                gross[i], axles[i], wim[i] = rec.gross_weight, rec.n_axles, True
            else:
                if cname not in lib:
                    lib[cname] = (float(vehicle_model(cname).weight), len(library.vehicle_spec(cname).axles))
                gross[i], axles[i] = lib[cname]
        return Detections(self.day0 + t, lane.astype(np.int64), cls.astype(str), speed, gross, axles, wim, num)

    def fit_table(self) -> np.ndarray:
        """The fit (:data:`cosim.site.fit.FIT_DTYPE` rows) of the recorded window ``[start, start + run.duration)``."""
        assert self.demand is not None, "reset() first"
        return site_fit(self.site, self.site_detections(), self.start, self.start + self.scenario.run.duration,
                        self.demand.wim_classes, self.site_config.trucks)

    def wim_reference(self):
        """The WIM records the heavy vehicles are compared with (:func:`cosim.site.compare.wim_reference`)."""
        from cosim.site.compare import wim_reference

        wc = self.demand.wim_classes if self.demand is not None else ()
        return wim_reference(self.site, wc, self.site_config.trucks, self.start, self.start + self.scenario.run.duration)
