"""Scenario files: frozen dataclasses, TOML loading, validation and ``--set`` overrides.

A scenario (format version 1) has the tables ``[run]``, ``[bridge]``, ``[road]``,
``[traffic]``, ``[output]`` and ``[fatigue]``.  Every key, its unit, default and
range is declared here with :func:`cosim.schema.opt`; :func:`load_scenario`
checks all of them and the cross-table rules before any long work starts and
raises :class:`cosim.errors.ConfigError` naming the file, key and value.

Relative paths inside a scenario (``bridge.path``) are relative to the scenario
file; ``run.output`` is relative to the current working directory.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.bridge.plate import PlateData
from cosim.bridge.prototype import PrototypeData
from cosim.bridge.residual import DEFAULT_RADIUS
from cosim.core.schema import describe, dumps_toml, opt, to_plain
from cosim.fatigue.matsui import DEFAULTS as _MATSUI
from cosim.road.deterioration import ROUGHNESS_CLASSES, class_from_age, iri_after, phi0_from_iri
from cosim.road.path import RoadPath
from cosim.vehicles import library
from cosim.vehicles.models import VERIFICATION_MODELS

FORMAT_VERSION = 1


@dataclass(frozen=True)
class RunConfig:
    """``[run]``: what to simulate for how long."""

    name: str = opt("cosim-run", "name of the run (used in titles and the report)")
    duration: float = opt(60.0, "recorded, coupled simulation time", unit="s", min=0.0, min_open=True)
    warmup: float = opt(120.0, "traffic-only warm-up before coupling starts", unit="s", min=0.0)
    dt: float = opt(0.002, "structural time step (warned about below 5 steps over the shortest roughness "
                    "wavelength at the highest speed; 1 ms for fatigue on poor roads: docs/time_step.md)", unit="s",
                    min=0.0, min_open=True, max=0.1)
    seed: int = opt(1, "master random seed (every component derives its own generator)", min=0, max=2**63 - 1)
    output: str = opt("results/cosim-run.h5", "results file (relative to the working directory)")
    checkpoint_every: float = opt(60.0, "simulated time between checkpoints of the run's state next to the results "
                                  "file (NAME.checkpoint.npz, for cosim run --resume); 0: no checkpoints", unit="s",
                                  min=0.0)


@dataclass(frozen=True)
class BridgeConfig:
    """``[bridge]``: the structure and its modes."""

    model: str = opt("prototype", "bridge model", choices=("prototype", "beam", "plate", "modal-file"))
    n_modes: int | None = opt(30, "number of modes kept (or give max_frequency)", min=1, max=2000)
    max_frequency: float | None = opt(None, "keep all modes below this frequency", unit="Hz", min=0.0, min_open=True)
    damping_ratio: float = opt(0.02, "modal damping ratio (constant for all modes)", min=0.0, max=0.5)
    spans: tuple[float, ...] = opt(factory=lambda: (25.0,), doc="beam: span lengths", unit="m", min=0.0, min_open=True)
    EI: float = opt(4.865e10, "beam: bending stiffness", unit="N m^2", min=0.0, min_open=True)
    mass_per_length: float = opt(18358.0, "beam: mass per unit length", unit="kg/m", min=0.0, min_open=True)
    width: float = opt(10.0, "beam: deck width carried by the beam", unit="m", min=0.0, min_open=True)
    path: str | None = opt(None, "modal-file: HDF5 modal file (relative to the scenario file)")
    damping: str = opt("constant", "modal damping: constant ratio or Rayleigh through two frequencies",
                       choices=("constant", "rayleigh"))
    rayleigh_frequencies: tuple[float, float] = opt(factory=lambda: (1.7, 10.0),
                                                    doc="rayleigh: frequencies with damping_ratio", unit="Hz",
                                                    min=0.0, min_open=True)
    supports: tuple[str, ...] = opt(factory=tuple, doc='beam: "pinned" or "fixed" at each support line (default all pinned)',
                                    choices=("pinned", "fixed"))
    elements_per_span: int = opt(20, "beam: frame elements per span (2 or more: with one, every node is a support)",
                                 min=2, max=2000)
    section_modulus: float | None = opt(None, "beam: section modulus for deck stress (none: stresses not computed, "
                                              "stored as 0 Pa)", unit="m^3", min=0.0, min_open=True)
    cache: bool = opt(True, "cache solved modes (env COSIM_CACHE_DIR or ~/.cache/cosim/modes)")
    prototype: PrototypeData = opt(factory=PrototypeData, doc="prototype bridge inputs")
    plate: PlateData = opt(factory=PlateData, doc="plate: simply supported rectangular plate inputs")
    static_correction: bool = opt(True, "add the quasi-static response of the truncated modes to the wheel loads "
                                  "(residual flexibility) to every deck output; needs an FE model (not modal-file)")
    correction_radius: float = opt(DEFAULT_RADIUS, "static correction of the deck-wide envelopes: residual kept within "
                                   "this distance of the loaded element (inf: no cut-off); stored histories are exact",
                                   unit="m", min=0.0, min_open=True, finite=False)
    correction_rank: int = opt(0, "static correction of the deck-wide envelopes: residual modes (rank of the far "
                               "field beyond correction_radius, randomized SVD; 0: none, the residual is cut off)",
                               unit="1", min=0, max=1000)
    correction_tile: float = opt(0.0, "static correction of the deck-wide envelopes: tile side of the block low-rank "
                                 "residual (exact from the loads of the 3 x 3 tiles around each output, "
                                 "correction_tile_rank basis vectors per tile beyond; replaces correction_radius; "
                                 "0: off)", unit="m", min=0.0)
    correction_tile_rank: int = opt(40, "correction_tile > 0: basis vectors of the far field per tile", unit="1",
                                    min=1, max=1000)

    def _check(self) -> list[tuple[str, Any, str]]:
        out: list[tuple[str, Any, str]] = []
        if self.correction_tile > 0 and self.correction_rank > 0:
            out.append(("correction_rank", self.correction_rank,
                        "the global far field (correction_rank) and the tiled one (correction_tile) exclude each "
                        "other; set one of them to 0"))
        if not math.isfinite(self.correction_tile):
            out.append(("correction_tile", self.correction_tile, "needs a finite tile side (0: off)"))
        if self.model == "beam" and self.supports and len(self.supports) != len(self.spans) + 1:
            out.append(("supports", self.supports, f"needs one entry per support line ({len(self.spans) + 1})"))
        if self.damping == "rayleigh" and not self.rayleigh_frequencies[0] < self.rayleigh_frequencies[1]:
            out.append(("rayleigh_frequencies", self.rayleigh_frequencies, "needs f1 < f2"))
        if self.model == "modal-file" and not self.path:
            out.append(("path", self.path, 'model = "modal-file" needs path = "FILE.h5"'))
        if self.model == "beam" and len(self.spans) == 0:
            out.append(("spans", self.spans, "a beam needs at least one span"))
        if self.model == "plate" and min(self.plate.divisions) < 2:
            p = self.plate
            nx, ny = p.divisions
            out.append(("plate.element_size", p.element_size,
                        f"gives {nx} x {ny} elements on the {p.span:g} x {p.width:g} m plate: with one element along a "
                        f"side every node lies on a supported edge and the plate has no free deflection; use at most "
                        f"half the shorter side ({min(p.span, p.width) / 2:g} m)"))
        return out

    @property
    def length(self) -> float:
        """Length of the bridge along x [m] (prototype: 73.7 m)."""
        if self.model == "beam":
            return float(sum(self.spans))
        if self.model == "plate":
            return float(self.plate.span)
        return float(sum(self.prototype.spans))


@dataclass(frozen=True)
class RoadConfig:
    """``[road]``: the road surface and the approach and exit roads.

    The roughness coefficient phi(n0) comes from exactly one of: ``roughness``
    (class or number), ``iri`` (Eq. 6a), ``age_years`` alone (class by Eq. 7) or
    ``age_years`` with ``iri0`` (IRI after t years by Eq. 6b, then Eq. 6a).  With
    none of them the road is "good" (20e-6 m^3/cycle).  Instead of a random class, ``profile`` lays a
    measured profile (CSV: distance, left, right; :mod:`cosim.road.measured`) along the path.

    ``footprint`` is the tyre contact patch through which every tyre sees the road
    (:mod:`cosim.road.footprint`, a moving average over the contact length): ``"auto"`` (default)
    takes each axle's ``contact_length`` from the vehicle data file, else the class default
    (:data:`cosim.road.footprint.DEFAULT_CONTACT_LENGTH`: car 0.15 m, light truck 0.20 m, heavy truck
    0.25 m); a number [m] applies to every tyre; 0 is point contact (the report's model).

    ``tyre_contact`` is ``"unilateral"`` (default: a tyre transmits compression only; a wheel lifts off,
    flies and lands, ``docs/contact.md``) or ``"linear"`` (the report's spring-damper that also pulls,
    report Eq. 1-3; to reproduce its numbers).  Both give the same bits while no wheel leaves the road.
    """

    roughness: float | str | None = opt(
        None,
        'roughness class ("none", "very_good", "good", "average", "poor") or phi(n0); default "good"',
        unit="m^3/cycle",
    )
    iri: float | None = opt(None, "international roughness index; gives phi(n0) by Eq. 6a", unit="m/km", min=0.0, max=20.0)
    age_years: float | None = opt(None, "road age; gives the class by Eq. 7, or the IRI by Eq. 6b with iri0", unit="years", min=0.0)
    iri0: float | None = opt(None, "Eq. 6b: initial IRI (use with age_years)", unit="m/km", min=0.0, max=20.0)
    eta: float = opt(0.023, "Eq. 6b: environmental coefficient", unit="1/year", min=0.0, max=1.0)
    snc: float = opt(4.0, "Eq. 6b: structural number SNC", min=0.0, max=20.0)
    cesal: float | None = opt(None, "Eq. 6b: cumulative equivalent standard axle loads at age_years", unit="millions", min=0.0)
    cesal_per_year: float | None = opt(None, "Eq. 6b: ESAL per year (cesal = rate * age_years)", unit="millions/year", min=0.0)
    n_min: float = opt(0.011, "lowest spatial frequency of the roughness band (ISO 8608)", unit="cycle/m", min=0.0, min_open=True)
    n_max: float = opt(2.83, "highest spatial frequency of the roughness band (ISO 8608)", unit="cycle/m", min=0.0, min_open=True, max=50.0)
    grid_spacing: float = opt(0.02, "roughness FFT grid spacing (cubic interpolation between)", unit="m", min=0.001, max=0.5)
    tracks: str = opt("identical", "left and right wheel tracks", choices=("identical", "independent"))
    profile: str | None = opt(None, "measured road profile CSV (distance, left, right; relative to the scenario "
                              "file) instead of a random class")
    profile_offset: float = opt(0.0, "profile distance laid at the start of the road (profile)", unit="m")
    profile_join: float = opt(2.0, "cross-fade length where the profile repeats (profile)", unit="m", min=0.0,
                              min_open=True)
    footprint: float | str = opt("auto", 'tyre contact length: "auto" (per axle or class), a length for all '
                                 'tyres, or 0 (point contact)', unit="m")
    tyre_contact: str = opt("unilateral", 'vertical tyre contact: "unilateral" (compression only; lift-off, '
                            'flight and landing) or "linear" (the report\'s model: the road may pull a wheel)',
                            choices=("unilateral", "linear"))
    approach_length: float = opt(75.0, "road before the bridge", unit="m", min=0.0, min_open=True)
    exit_length: float | None = opt(None, "road after the bridge (default: approach_length)", unit="m", min=0.0, min_open=True)

    def _check(self) -> list[tuple[str, Any, str]]:
        out: list[tuple[str, Any, str]] = []
        if isinstance(self.roughness, str) and self.roughness not in ROUGHNESS_CLASSES:
            out.append(("roughness", self.roughness, f"must be one of {', '.join(ROUGHNESS_CLASSES)} or a number"))
        if isinstance(self.roughness, float) and (self.roughness < 0 or not math.isfinite(self.roughness)):
            out.append(("roughness", self.roughness, "phi(n0) must be a finite number >= 0"))
        if isinstance(self.footprint, str) and self.footprint != "auto":
            out.append(("footprint", self.footprint, 'must be "auto" or a contact length [m] (0: point contact)'))
        if isinstance(self.footprint, float) and not (0.0 <= self.footprint <= 1.0):
            out.append(("footprint", self.footprint, "a tyre contact length must be within 0-1 m"))
        if self.profile is not None:
            for k in ("roughness", "iri", "age_years", "iri0"):
                if getattr(self, k) is not None:
                    msg = f"give either a measured profile (profile = {self.profile!r}) or a roughness ({k}), not both"
                    out.append((k, getattr(self, k), msg))
                    break
        given = [k for k in ("roughness", "iri", "age_years") if getattr(self, k) is not None]
        if len(given) > 1:
            bad = "iri" if "iri" in given else "age_years"
            other = [k for k in given if k != bad][0]
            out.append((bad, getattr(self, bad), f"give only one of roughness, iri and age_years ({other} is given too)"))
        if self.iri0 is not None and self.age_years is None:
            out.append(("iri0", self.iri0, "iri0 is the initial IRI of Eq. 6b: give age_years with it"))
        if self.cesal is not None and self.cesal_per_year is not None:
            out.append(("cesal_per_year", self.cesal_per_year, "give only one of cesal and cesal_per_year"))
        for k in ("cesal", "cesal_per_year"):
            if getattr(self, k) is not None and self.iri0 is None:
                out.append((k, getattr(self, k), "only used by Eq. 6b: give iri0 and age_years with it"))
        if self.age_years is not None and self.iri0 is None and self.age_years > 15.0:
            out.append(("age_years", self.age_years, "Eq. 7 covers 0-15 years; give iri0 (Eq. 6b) for older roads"))
        if self.n_min >= self.n_max:
            out.append(("n_min", self.n_min, f"must be below n_max = {self.n_max} cycle/m"))
        if self.n_max * self.grid_spacing >= 0.25:
            out.append(("grid_spacing", self.grid_spacing,
                        f"too coarse for n_max = {self.n_max} cycle/m: need grid_spacing < 1 / (4 n_max)"))
        return out

    @property
    def exit(self) -> float:
        """Length of the exit road [m]."""
        return self.approach_length if self.exit_length is None else self.exit_length

    @property
    def phi0(self) -> float:
        """Roughness coefficient phi(n0) [m^3/cycle] from whichever key gives it (Eq. 6-7)."""
        return resolve_phi0(self)[0]


@dataclass(frozen=True)
class ListedVehicle:
    """``[[traffic.vehicles]]``: one explicit vehicle (``source = "listed"``)."""

    model: str = opt("moving_force", 'vehicle model: "moving_force", "sprung_mass" or a library class')
    weight: float | None = opt(None, "weight (moving_force, sprung_mass)", unit="N", min=0.0, min_open=True)
    speed: float = opt(25.0, "constant speed", unit="m/s", min=0.0, max=80.0)
    lane: int = opt(0, "lane index, 0 = rightmost", min=0)
    enter: float = opt(0.0, "time at which the vehicle is at `position`", unit="s", min=0.0)
    position: float = opt(0.0, "front axle position at t = enter, measured from the bridge start", unit="m")
    stiffness: float | None = opt(None, "sprung_mass: spring stiffness", unit="N/m", min=0.0, min_open=True)
    damping: float | None = opt(None, "sprung_mass: damper", unit="N s/m", min=0.0)
    offset: float = opt(0.0, "lateral offset from the lane centre (positive to the left)", unit="m")

    def _check(self) -> list[tuple[str, Any, str]]:
        known = VERIFICATION_MODELS + library.available()
        if self.model not in known:
            return [("model", self.model, f"unknown vehicle model; known: {', '.join(known)}")]
        if self.model in VERIFICATION_MODELS and self.weight is None:
            return [("weight", None, f'model "{self.model}" needs a weight [N]')]
        return []


@dataclass(frozen=True)
class CATypeConfig:
    """``[traffic.ca.types.NAME]``: one row of the cellular-automaton type table."""

    cells: int = opt(1, "cells occupied", min=1, max=20)
    vmax: int = opt(4, "maximum speed", unit="cells/step", min=1, max=20)
    p: float = opt(0.25, "randomisation (slow-down) probability", min=0.0, max=1.0)


def _default_ca_types() -> dict[str, CATypeConfig]:
    return {
        "car": CATypeConfig(cells=1, vmax=4, p=0.25),
        "light_truck": CATypeConfig(cells=2, vmax=4, p=0.25),
        "heavy_truck": CATypeConfig(cells=3, vmax=3, p=0.25),
    }


@dataclass(frozen=True)
class CAConfig:
    """``[traffic.ca]``: the cellular automaton (defaults and rules: ``docs/traffic_ca.md``)."""

    cell_length: float = opt(7.5, "cell length", unit="m", min=0.0, min_open=True)
    p_change: float = opt(0.8, "lane-change probability when incentive and safety hold", min=0.0, max=1.0)
    lane_change_duration: float = opt(3.0, "lateral motion time of a lane change", unit="s", min=0.0, min_open=True)
    types: dict[str, CATypeConfig] = opt(factory=_default_ca_types, doc="type table: cells, vmax, p per class")


@dataclass(frozen=True)
class SumoConfig:
    """``[traffic.sumo]``: SUMO-specific options."""

    lane_change: str = opt(
        "duration",
        'continuous lateral motion: "duration" (--lanechange.duration) or "sublane" (--lateral-resolution)',
        choices=("duration", "sublane"),
    )
    lane_change_duration: float = opt(3.0, "duration of a lane change", unit="s", min=0.0, min_open=True, max=20.0)
    lateral_resolution: float = opt(0.8, "sublane model: lateral resolution", unit="m", min=0.05, max=3.66)
    car_follow_model: str = opt("Krauss", "SUMO car-following model", choices=("Krauss", "IDM", "EIDM", "ACC"))
    sigma_step: float = opt(1.0, "Krauss: period over which the driver imperfection sigma acts (vType sigmaStep; "
                            "0 = every traffic step, SUMO's default, which at a 0.1 s step leaves every lane a "
                            "rigid platoon)", unit="s", min=0.0, max=10.0)
    lc_assertive: float = opt(3.0, "lane changes: gaps accepted on the target lane are the safe gaps divided by this "
                              "(vType lcAssertive; SUMO's default 1 accepts no gap in dense traffic)",
                              min=0.0, min_open=True, max=20.0)
    lc_speed_gain: float = opt(2.0, "lane changes: eagerness to change lanes for speed (vType lcSpeedGain, SUMO "
                               "default 1)", min=0.0, max=100.0)
    lc_keep_right: float = opt(1.0, "lane changes: eagerness to return to the right (vType lcKeepRight, SUMO "
                               "default 1; site traffic: see traffic.site.keep_right)", min=0.0, max=100.0)
    lane_change_params: dict[str, float] = opt(
        factory=dict, doc="further lane-change model attributes of every vType, e.g. { lcCooperative = 0.5 }")
    lead_in: float = opt(300.0, "open road: edge before the approach so traffic develops", unit="m", min=10.0)
    run_out: float = opt(100.0, "open road: edge after the exit so vehicles leave cleanly", unit="m", min=30.0)
    extra_args: tuple[str, ...] = opt(factory=tuple, doc="further sumo command-line options")

    def _check(self) -> list[tuple[str, Any, str]]:
        why = ("a lane-change model attribute starts with lc (lcCooperative, lcSpeedGainLookahead, ...); the named "
               "keys sigma_step, lc_assertive, lc_speed_gain and lc_keep_right set the others")
        return [(f"lane_change_params.{k}", v, why) for k, v in self.lane_change_params.items()
                if not k.startswith("lc") or k in ("lcAssertive", "lcSpeedGain", "lcKeepRight")]

    def lane_change_attrs(self) -> tuple[tuple[str, float], ...]:
        """The lane-change model attributes of every SUMO vType (SUMO's LC2013 / SL2015 names)."""
        return (("lcAssertive", self.lc_assertive), ("lcSpeedGain", self.lc_speed_gain),
                ("lcKeepRight", self.lc_keep_right), *sorted(self.lane_change_params.items()))


@dataclass(frozen=True)
class SiteConfig:
    """``[traffic.site]`` (or the file ``traffic.site = "site.toml"``): calibrated site traffic.

    The site's files (``docs/site_data.md``) are read and checked when the scenario is loaded; relative
    paths are relative to the file that names them (the scenario file, or the site file).  SUMO
    reproduces the counts per lane, class and interval on the open road, with speeds fitted to the
    spot speeds and every heavy vehicle a WIM record with its own dynamic model.
    """

    counts: str | None = opt(None, "counts CSV per lane, class and interval (required)")
    speeds: str | None = opt(None, "spot-speed CSV per lane and class (none: from the WIM records)")
    wim: str | None = opt(None, "WIM records: CSV, FHWA TMG, BTLS CASTOR or MON (none: library heavy trucks)")
    wim_format: str | None = opt(None, "WIM format when the suffix does not tell", choices=("csv", "tmg", "castor", "mon"))
    wim_direction: str | None = opt(None, "TMG / BTLS files: keep this direction of travel only (BTLS default 1)")
    class_map: str | None = opt(None, "TOML class map overriding the default FHWA -> model class map")
    classes: dict[str, str] = opt(factory=dict, doc='FHWA class -> model class overrides, e.g. { 4 = "light_truck" }')
    by_axles: dict[str, int] = opt(factory=dict, doc="axle count -> FHWA class for records without a class")
    lenient: bool = opt(False, "skip (and count) WIM records the generic assembler cannot represent")
    gross_tolerance: float = opt(0.01, "axle weights must sum to the gross weight within this share", min=0.0, max=0.2)
    trucks: str = opt("bootstrap", "heavy vehicles: WIM records drawn with replacement per lane (bootstrap) or the "
                      "records themselves at their times, lanes and speeds (replay)", choices=("bootstrap", "replay"))
    garage_kernel: bool = opt(False, "bootstrap: perturb each draw as BTLS's garage model (gross, axle weights, "
                              "spacings times normal factors)")
    kernel_cv: tuple[float, float, float] = opt(factory=lambda: (0.08, 0.05, 0.02),
                                                doc="garage kernel: coefficients of variation of the gross weight, "
                                                    "each axle weight and each spacing", min=0.0, max=0.3)
    start: float | str | None = opt(None, 'time of day the recorded run starts at the bridge ("07:00", "07:30:00" '
                                          "or seconds; default: the first count interval)", unit="s")
    keep_right: float = opt(0.0, "lcKeepRight of the site's vehicles: 0 keeps the lane shares the counts measured "
                                 "(vehicles change lanes to overtake, not to return right)", min=0.0, max=100.0)
    exclude_lanes: bool = opt(True, "a vehicle class the counts never saw in a lane may not use that lane "
                                    "(SUMO lane permissions)")

    def _check(self) -> list[tuple[str, Any, str]]:
        if self.start is not None and isinstance(self.start, str):
            try:
                time_of_day(self.start)
            except ValueError as exc:
                return [("start", self.start, str(exc))]
        if isinstance(self.start, float) and not (0.0 <= self.start < 10 * 86400.0):
            return [("start", self.start, "a time of day in seconds >= 0")]
        return []


def time_of_day(value: float | str) -> float:
    """Seconds from midnight of ``"hh:mm[:ss[.ss]]"`` or a number of seconds.

    Raises
    ------
    ValueError
        Text that is not such a time.
    """
    if not isinstance(value, str):
        return float(value)
    parts = value.strip().split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        h, m = int(parts[0]), int(parts[1])
        sec = float(parts[2]) if len(parts) == 3 else 0.0
    except ValueError:
        raise ValueError('expected a time of day "hh:mm" or "hh:mm:ss" (or seconds)') from None
    if h < 0 or not 0 <= m < 60 or not 0.0 <= sec < 60.0:
        raise ValueError('expected a time of day "hh:mm" or "hh:mm:ss" with minutes and seconds below 60')
    return 3600.0 * h + 60.0 * m + sec


@dataclass(frozen=True)
class TrafficConfig:
    """``[traffic]``: where the traffic comes from and how dense it is."""

    source: str = opt("sumo", "traffic source (site: SUMO calibrated to site counts, speeds and WIM records)",
                      choices=("sumo", "ca", "listed", "site"))
    lanes: int = opt(3, "number of lanes, all in +x", min=1, max=6)
    lane_width: float = opt(3.66, "lane width (lanes centred on the deck)", unit="m", min=2.0, max=6.0)
    boundary: str = opt("periodic", "periodic ring at fixed density, or open road with inflow (site and listed "
                        "traffic: always the open road)", choices=("periodic", "open"))
    density: float | None = opt(33.0, "periodic: vehicles per km per lane", unit="veh/km/lane", min=0.0, min_open=True)
    flow: float | None = opt(None, "open: inflow per lane", unit="veh/h/lane", min=0.0, min_open=True, max=3000.0)
    arrivals: str = opt("uniform", "open: inflow headways", choices=("uniform", "poisson"))
    composition: dict[str, float] = opt(
        factory=lambda: {"heavy_truck": 0.2, "light_truck": 0.3, "car": 0.5},
        doc="share of each vehicle class (sums to 1)",
    )
    speed_limit: float = opt(30.0, "speed limit on all edges", unit="m/s", min=1.0, max=80.0)
    step: float = opt(0.1, "traffic step (SUMO 0.1 s, CA 1.0 s)", unit="s", min=0.0, min_open=True, max=5.0)
    vehicles: tuple[ListedVehicle, ...] = opt(factory=tuple, doc="listed: explicit vehicles ([[traffic.vehicles]])")
    sumo: SumoConfig = opt(factory=SumoConfig, doc="SUMO options")
    ca: CAConfig = opt(factory=CAConfig, doc="cellular-automaton options")
    site: SiteConfig | str | None = opt(None, 'site traffic: a [traffic.site] table or a site file "site.toml" '
                                              "holding its keys (relative to the scenario file)")

    def _check(self) -> list[tuple[str, Any, str]]:
        out: list[tuple[str, Any, str]] = []
        known = library.available()
        for name, share in self.composition.items():
            if name not in known:
                out.append((f"composition.{name}", share, f"unknown vehicle class; known: {', '.join(known)}"))
            elif not (0.0 <= share <= 1.0):
                out.append((f"composition.{name}", share, "a share must be between 0 and 1"))
        total = sum(self.composition.values())
        if self.source != "listed" and abs(total - 1.0) > 1e-6:
            out.append(("composition", self.composition, f"shares must sum to 1 (they sum to {total:.6g})"))
        if self.source not in ("listed", "site"):
            if self.boundary == "periodic" and self.density is None:
                out.append(("density", None, 'boundary = "periodic" needs a density [veh/km/lane]'))
            if self.boundary == "open" and self.flow is None:
                out.append(("flow", None, 'boundary = "open" needs a flow [veh/h/lane]'))
            if self.source == "ca" and self.boundary != "periodic":
                out.append(("boundary", self.boundary, 'the CA runs on a periodic ring: use boundary = "periodic"'))
            for name in self.composition:
                if self.source == "ca" and name not in self.ca.types and self.composition[name] > 0:
                    out.append((f"ca.types.{name}", None, "the CA type table has no row for this class"))
        if self.source == "site" and self.site is None:
            out.append(("site", None, 'source = "site" needs site = "site.toml" or a [traffic.site] table'))
        if self.source != "site" and self.site is not None:
            out.append(("site", self.site, 'only used with source = "site"'))
        if self.source == "listed" and not self.vehicles:
            out.append(("vehicles", [], 'source = "listed" needs at least one [[traffic.vehicles]]'))
        for i, v in enumerate(self.vehicles):
            if v.lane >= self.lanes:
                out.append((f"vehicles[{i}].lane", v.lane, f"lane must be < lanes = {self.lanes}"))
        return out


@dataclass(frozen=True)
class OutputConfig:
    """``[output]``: what the results file keeps."""

    rate: float = opt(200.0, "sampling rate of stored time histories", unit="Hz", min=0.0, min_open=True)
    nodes: tuple[int, ...] | None = opt(
        None, "deck nodes with full histories (default: the report's 1077, 1102, 1127 on the prototype, "
        "mid-span centreline nodes otherwise)")
    elements: tuple[int, ...] | None = opt(
        None, "deck elements with full stress histories (default: the report's 1062, 1087, 1112 on the prototype)")
    points: tuple[tuple[float, float], ...] = opt(factory=tuple, doc="[x, y] deck points with histories (modes only, "
                                                  "no static correction: list nodes for exact ones)", unit="m")
    deck: bool = opt(True, "deck-wide outputs: envelopes of every node and element, EMTL at every node, fatigue "
                     "(false: only the selected histories; faster)")
    emtl_sampling: str = opt(
        "crossings", "when the EMTL of a node is sampled for its envelope and the fatigue counting: 'crossings' "
        "also where a wheel crosses the node's grid column inside a step, the peak of its share (extremes and "
        "damage that do not depend on run.dt); 'steps' at the structural steps only (the report's sampling: "
        "misses each peak by up to v dt / 2 dx of the wheel load)", choices=("crossings", "steps"))
    trajectories: bool = opt(True, "store vehicle trajectories at the traffic step")
    figures: bool = opt(True, "write figures next to the results file")
    flush_interval: float = opt(10.0, "wall time between flushes of the results file: what a killed run loses at most",
                                unit="s", min=0.0, min_open=True)


@dataclass(frozen=True)
class FatigueConfig:
    """``[fatigue]``: Matsui punching-shear fatigue of the RC deck (report 2.6, 3.1.2)."""

    strength: str = opt(
        "consistent",
        '"consistent" (units-correct Matsui) or "report" (the report\'s printed numbers)',
        choices=("consistent", "report"),
    )
    fc: float = opt(_MATSUI.fc, "concrete compressive strength f'c", unit="Pa", min=1.0e6, max=200.0e6)
    counting: str = opt("rainflow", "cycle counting of the EMTL history", choices=("rainflow", "passage"))
    a: float = opt(_MATSUI.a, "loaded length across the bridge (main-bar direction), 20 in", unit="m", min=0.0, min_open=True)
    b: float = opt(_MATSUI.b, "loaded length along traffic (distribution direction), 10 in", unit="m", min=0.0, min_open=True)
    x_m: float = opt(_MATSUI.x_m, "neutral-axis depth, main (transverse) direction", unit="m", min=0.0, min_open=True)
    x_d: float = opt(_MATSUI.x_d, "neutral-axis depth, distribution (longitudinal) direction", unit="m", min=0.0, min_open=True)
    C_m: float = opt(_MATSUI.C_m, "concrete cover of the transverse (main) bars", unit="m", min=0.0)
    C_d: float = opt(_MATSUI.C_d, "concrete cover of the longitudinal (distribution) bars", unit="m", min=0.0)
    d_m: float = opt(_MATSUI.d_m, "effective depth, main (transverse) bars", unit="m", min=0.0, min_open=True)
    d_d: float = opt(_MATSUI.d_d, "effective depth, distribution (longitudinal) bars", unit="m", min=0.0, min_open=True)
    C1: float = opt(_MATSUI.C1, "S-N slope of the dry RC slab (Eq. 14: log S + C1 log N = log C2)", min=0.0, min_open=True, max=1.0)
    C2: float = opt(_MATSUI.C2, "S-N constant of the dry RC slab (Eq. 14)", min=0.0, min_open=True)
    P0: float = opt(_MATSUI.P0, "reference load of the equivalent cycles N_eq (Eq. 17; damage and life do not depend on it)",
                    unit="N", min=0.0, min_open=True)
    gate: float = opt(1.0, "rainflow hysteresis gate: reversals smaller than this are not counted", unit="N", min=0.0)
    passage_threshold: float = opt(1.0, "passage counting: a node is loaded while |EMTL| exceeds this", unit="N", min=0.0)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario file.

    Attributes
    ----------
    source
        Path of the scenario file (``None`` when built in memory).
    text
        The effective scenario as TOML text (the file with the overrides applied).
    overrides
        The ``--set`` overrides applied, as given.
    """

    run: RunConfig = opt(factory=RunConfig)
    bridge: BridgeConfig = opt(factory=BridgeConfig)
    road: RoadConfig = opt(factory=RoadConfig)
    traffic: TrafficConfig = opt(factory=TrafficConfig)
    output: OutputConfig = opt(factory=OutputConfig)
    fatigue: FatigueConfig = opt(factory=FatigueConfig)
    format_version: int = opt(FORMAT_VERSION, "scenario format version", min=1, max=FORMAT_VERSION)
    source: str | None = dataclasses.field(default=None, compare=False)
    text: str = dataclasses.field(default="", compare=False, repr=False)
    overrides: tuple[str, ...] = dataclasses.field(default=(), compare=False)

    @property
    def base_dir(self) -> Path:
        """Folder of the scenario file (for relative paths inside it)."""
        return Path(self.source).resolve().parent if self.source else Path.cwd()

    @property
    def path_length(self) -> float:
        """Roadway-bridge-roadway path length [m]."""
        return self.road.approach_length + self.bridge.length + self.road.exit

    def to_toml(self) -> str:
        """The effective scenario as TOML text (loadable by :func:`loads_scenario`)."""
        data = {k: v for k, v in to_plain(self).items() if k not in ("source", "text", "overrides")}
        return dumps_toml(data)


def resolve_phi0(cfg: RoadConfig) -> tuple[float, str]:
    """Roughness coefficient phi(n0) [m^3/cycle] of a ``[road]`` table and how it was obtained.

    Returns
    -------
    ``(phi0, label)``, e.g. ``(2e-05, "good")``, ``(7.3e-05, "IRI 4 m/km (Eq. 6a)")``.
    """
    if cfg.roughness is not None:
        if isinstance(cfg.roughness, str):
            return ROUGHNESS_CLASSES[cfg.roughness], cfg.roughness
        return float(cfg.roughness), f"phi(n0) = {cfg.roughness:g} m^3/cycle"
    if cfg.iri is not None:
        return phi0_from_iri(cfg.iri), f"IRI {cfg.iri:g} m/km (Eq. 6a)"
    if cfg.age_years is not None:
        t = cfg.age_years
        if cfg.iri0 is not None:
            cesal = cfg.cesal if cfg.cesal is not None else (cfg.cesal_per_year or 0.0) * t
            iri = iri_after(t, cfg.iri0, cfg.eta, cfg.snc, cesal)
            return phi0_from_iri(iri), f"IRI {iri:.3g} m/km after {t:g} years (Eq. 6b, 6a)"
        name = class_from_age(t)
        return ROUGHNESS_CLASSES[name], f"{name} ({t:g} years, Eq. 7)"
    return ROUGHNESS_CLASSES["good"], "good"


def road_path(scenario: Scenario) -> RoadPath:
    """The roadway-bridge-roadway path of a scenario (the bridge length of its ``[bridge]`` table).

    The path is periodic (a ring) for periodic SUMO traffic and for the CA; open otherwise.
    """
    t = scenario.traffic
    return RoadPath(
        approach=scenario.road.approach_length, bridge=scenario.bridge.length, exit=scenario.road.exit,
        lanes=t.lanes, lane_width=t.lane_width,
        periodic=(t.boundary == "periodic" and t.source not in ("listed", "site")) or t.source == "ca",
    )



def key_rows() -> list[tuple[str, str, str, str]]:
    """Every key of the scenario file as ``(key, type, default, meaning [unit])``, the keys of
    ``[traffic.site]`` included (the README's key table is this, ``python -m cosim.scenario``)."""
    rows = describe(Scenario)
    k = next(i for i, r in enumerate(rows) if r[0] == "traffic.site")
    return rows[:k + 1] + describe(SiteConfig, "traffic.site") + rows[k + 1:]
