"""Loading scenario files: TOML text, --set overrides, validation across tables."""

from __future__ import annotations

import dataclasses
import logging
import tomllib
from pathlib import Path
from typing import Any

from cosim.core.errors import ConfigError
from cosim.core.schema import build
from cosim.core.units import PER_KM
from cosim.scenario.model import Scenario
from cosim.vehicles import library

log = logging.getLogger(__name__)

_SECTIONS = ("run", "bridge", "road", "traffic", "output", "fatigue", "format_version")


def parse_override(text: str, source: str | Path | None = "--set") -> tuple[list[str], Any]:
    """Parse one ``section.key=value`` override; the value is TOML (bare words are strings)."""
    if "=" not in text:
        raise ConfigError(source, text, None, "an override must look like section.key=value")
    key, _, raw = text.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError(source, key, raw, "an override must look like section.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return parts, value


def apply_overrides(data: dict[str, Any], overrides: list[str] | tuple[str, ...], source: str | Path | None) -> dict[str, Any]:
    """Apply ``--set`` overrides to a raw scenario dict (returns a new dict)."""
    import copy

    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text, f"{source} (--set)")
        node = out
        for i, p in enumerate(parts[:-1]):
            child = node.setdefault(p, {})
            if isinstance(child, list):  # [[traffic.vehicles]]: an element of an array has no key of its own
                key = ".".join(parts[: i + 1])
                raise ConfigError(f"{source} (--set)", key, child,
                                  f"is an array: --set cannot change one of its elements ({text!r}); set the whole "
                                  f"array, e.g. --set '{key}=[{{ ... }}, {{ ... }}]', or edit the scenario file")
            if not isinstance(child, dict):
                raise ConfigError(f"{source} (--set)", ".".join(parts[: i + 1]), child, "is not a table")
            node = child
        node[parts[-1]] = value
    return out


def scenario_from_dict(
    data: dict[str, Any], source: str | Path | None = None, text: str = "", overrides: tuple[str, ...] = ()
) -> Scenario:
    """Build and validate a :class:`Scenario` from parsed TOML data."""
    for key, value in data.items():
        if key not in _SECTIONS:
            raise ConfigError(source, key, value, f"unknown table; allowed: {', '.join(_SECTIONS)}")
    traffic = data.get("traffic")
    if isinstance(traffic, dict) and isinstance(traffic.get("site"), dict):
        from cosim.scenario.site import site_config

        site_config(traffic["site"], source)  # the error of the bad key, not "traffic.site: expected table or str"
    scenario: Scenario = build(Scenario, data, source)
    scenario = dataclasses.replace(scenario, source=str(source) if source else None, overrides=tuple(overrides))
    _cross_checks(scenario)
    fatigue = data.get("fatigue")
    if isinstance(fatigue, dict) and fatigue and not scenario.output.deck:
        log.warning("%s: output.deck = false: the fatigue analysis needs the deck-wide EMTL and is not done; the "
                    "[fatigue] keys (%s) have no effect", source or "<scenario>", ", ".join(sorted(fatigue)))
    _implausible_roughness(scenario, source)
    out = scenario.output
    if not out.deck and out.nodes is not None and not len(out.nodes) and out.elements is not None \
            and not len(out.elements) and not len(out.points):
        log.warning("%s: output.nodes = [], output.elements = [], no output.points and output.deck = false: the run "
                    "stores no deck response at all (only the modal coordinates and the vehicles); list the nodes "
                    "or elements you need, or set output.deck = true", source or "<scenario>")
    if scenario.run.duration * scenario.output.rate < 1.0:
        log.warning("%s: run.duration = %g s is shorter than one output interval (output.rate = %g Hz: %g s): the "
                    "stored histories hold the sample at t = 0 only", source or "<scenario>", scenario.run.duration,
                    scenario.output.rate, 1.0 / scenario.output.rate)
    if isinstance(traffic, dict) and scenario.traffic.source == "listed":
        unused = sorted(k for k in ("boundary", "density", "flow", "arrivals", "composition") if k in traffic)
        if unused:
            log.warning("%s: traffic.source = \"listed\" runs the [[traffic.vehicles]] on the open road; traffic.%s "
                        "%s no effect", source or "<scenario>", ", traffic.".join(unused),
                        "has" if len(unused) == 1 else "have")
    return dataclasses.replace(scenario, text=text or scenario.to_toml())


def _implausible_roughness(sc: Scenario, source) -> None:
    """Warn when a numeric ``road.roughness`` is rougher than any road: its IRI (the golden car on the PSD of
    Eq. 5 over the band, :func:`cosim.road.iri.iri_of_psd`) above :data:`cosim.road.iri.IRI_IMPLAUSIBLE`.
    A typo such as ``1e-2`` for ``1e-5`` then shows before the run, not as wheels flying off the road.

    Raises
    ------
    ConfigError
        ``road.iri`` (or ``road.age_years`` with ``iri0``: Eq. 6b) whose phi(n0) by Eq. 6a, an exponential fit,
        gives a profile rougher than any road: the IRI asked for contradicts the road generated (15 m/km gave
        1e7 m^3/cycle); the message gives the phi(n0) whose profile has that IRI.
    """
    phi0 = sc.road.roughness
    from cosim.road.iri import IRI_IMPLAUSIBLE, iri_of_psd
    from cosim.road.roughness import psd

    road = sc.road
    if phi0 is None and (road.iri is not None or (road.age_years is not None and road.iri0 is not None)):
        _implausible_eq_6a(sc, source)
        return
    if not isinstance(phi0, float) or not phi0 > 0.0:
        return
    iri = iri_of_psd(lambda n: psd(n, phi0), sc.road.n_min, sc.road.n_max)
    if iri > IRI_IMPLAUSIBLE:
        log.warning("%s: road.roughness = %g m^3/cycle is an IRI of %.0f m/km, rougher than any road (above %g m/km; "
                    "the report's \"poor\" class is 3.2e-4, IRI 15 m/km): check the value", source or "<scenario>",
                    phi0, iri, IRI_IMPLAUSIBLE)


def _implausible_eq_6a(sc: Scenario, source) -> None:
    """ConfigError when the IRI of ``road.iri`` (or of Eq. 6b's ``road.age_years`` with ``iri0``) becomes, by
    Eq. 6a, a phi(n0) whose generated profile is rougher than any road (see :func:`_implausible_roughness`)."""
    from cosim.road.deterioration import iri_after
    from cosim.road.iri import IRI_IMPLAUSIBLE, iri_of_psd
    from cosim.road.roughness import psd
    from cosim.scenario.model import resolve_phi0

    road = sc.road
    phi0, _ = resolve_phi0(road)
    profile_iri = iri_of_psd(lambda n: psd(n, phi0), road.n_min, road.n_max)
    if not profile_iri > IRI_IMPLAUSIBLE:
        return
    if road.iri is not None:
        key, value, asked = "road.iri", road.iri, road.iri
    else:
        t = road.age_years
        cesal = road.cesal if road.cesal is not None else (road.cesal_per_year or 0.0) * t
        key, value, asked = "road.age_years", t, iri_after(t, road.iri0, road.eta, road.snc, cesal)
    suggest = phi0 * (asked / profile_iri) ** 2  # a profile's IRI grows as sqrt(phi0)
    raise ConfigError(
        source, key, value,
        f"Eq. 6a turns an IRI of {asked:.3g} m/km into phi(n0) = {phi0:.3g} m^3/cycle, whose generated profile has an "
        f"IRI of {profile_iri:.3g} m/km, rougher than any road (above {IRI_IMPLAUSIBLE:g}): Eq. 6a is the report's "
        f"exponential fit (IRI 2.65-4.64 m/km for its classes; docs/contact.md); for a profile of IRI {asked:.3g} m/km "
        f"give road.roughness = {suggest:.2g} (a profile's IRI grows as the square root of phi(n0))")


def _cross_checks(sc: Scenario) -> None:
    src = sc.source
    ratio = sc.traffic.step / sc.run.dt
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ConfigError(
            src, "traffic.step", sc.traffic.step,
            f"must be an integer multiple of run.dt = {sc.run.dt} s (ratio {ratio:.6g})",
        )
    if sc.output.rate * sc.run.dt > 1.0 + 1e-9:
        raise ConfigError(
            src, "output.rate", sc.output.rate,
            f"cannot sample faster than the structural step (1/dt = {1.0 / sc.run.dt:g} Hz)",
        )
    if 0.0 < sc.run.checkpoint_every < sc.traffic.step - 1e-12:
        raise ConfigError(src, "run.checkpoint_every", sc.run.checkpoint_every,
                          f"checkpoints are taken between traffic steps: use 0 (none) or at least traffic.step = "
                          f"{sc.traffic.step:g} s (a checkpoint saves the whole traffic state; every few tens of "
                          f"seconds is usual)")
    steps = sc.run.duration / sc.run.dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ConfigError(src, "run.duration", sc.run.duration,
                          f"must be a multiple of run.dt = {sc.run.dt} s (it is {steps:.6g} steps; "
                          f"{round(steps) * sc.run.dt:g} s would be run)")
    warm = sc.run.warmup / sc.traffic.step
    if abs(warm - round(warm)) > 1e-6 * max(1.0, warm):
        raise ConfigError(src, "run.warmup", sc.run.warmup, f"must be a multiple of traffic.step = {sc.traffic.step} s")
    if sc.traffic.source == "ca" and abs(sc.traffic.step - 1.0) > 1e-12:
        raise ConfigError(src, "traffic.step", sc.traffic.step, 'the CA runs at a 1 s step: set traffic.step = 1.0')
    if sc.bridge.model == "modal-file" and sc.bridge.path:
        p = Path(sc.bridge.path)
        p = p if p.is_absolute() else sc.base_dir / p
        if not p.exists():
            raise ConfigError(src, "bridge.path", sc.bridge.path, f"file not found ({p})")
    if sc.road.profile is not None:
        p = Path(sc.road.profile)
        p = p if p.is_absolute() else sc.base_dir / p
        if not p.exists():
            raise ConfigError(src, "road.profile", sc.road.profile, f"measured profile file not found ({p})")
    if sc.traffic.source not in ("listed", "site") and sc.traffic.boundary == "periodic":
        check_density(sc)
    if sc.traffic.source == "site":  # every site file read and checked now (file, line, column)
        from cosim.scenario.site import check, warn_no_effect

        check(sc)
        warn_no_effect(sc)
    for i, v in enumerate(sc.traffic.vehicles):
        if v.position < -sc.road.approach_length:
            raise ConfigError(src, f"traffic.vehicles[{i}].position", v.position,
                              f"the front axle must start on the road: position >= -road.approach_length "
                              f"= {-sc.road.approach_length:g} m")
        end = sc.bridge.length + sc.road.exit
        if v.position > end:
            raise ConfigError(src, f"traffic.vehicles[{i}].position", v.position,
                              f"beyond the end of the road: position <= bridge length + road.exit = {end:g} m")


RING_SLACK: float = 0.05
"""Least free space [m] beyond every vehicle's length and min_gap on a SUMO ring (``ring_placements``)."""


def check_density(sc: Scenario, warn: bool = True) -> None:
    """A periodic ring must have room for the requested vehicles (lengths and gaps; CA: cells).

    Parameters
    ----------
    sc
        The scenario (``traffic.density`` [veh/km/lane], its composition and ring).
    warn
        Log a warning when the whole number of vehicles placed gives a density more than 10 % off the request.

    Raises
    ------
    ConfigError
        ``traffic.density``: no vehicle would be placed, or the vehicles do not fit on the ring.
    """
    t = sc.traffic
    ring = sc.path_length
    assert t.density is not None
    n_lane = t.density * PER_KM * ring
    total = round(n_lane * t.lanes)  # the vehicles placed (SUMO and the CA alike)
    if total == 0:
        lanes = f"{t.lanes} lane{'s' if t.lanes > 1 else ''}"
        raise ConfigError(sc.source, "traffic.density", t.density,
                          f"{n_lane * t.lanes:.2f} vehicles on the {ring:.1f} m ring of {lanes} round to none: "
                          f"one vehicle needs at least {0.5 / (PER_KM * ring * t.lanes):.2f} veh/km/lane")
    got = total / (PER_KM * ring * t.lanes)
    if warn and abs(got - t.density) > 0.1 * t.density:
        log.warning("traffic.density = %g veh/km/lane places %d vehicle%s on the %.1f m ring of %d lanes: %.3g "
                    "veh/km/lane", t.density, total, "" if total == 1 else "s", ring, t.lanes, got)
    if sc.traffic.source == "ca":
        cells = round(ring / t.ca.cell_length)
        mean_cells = sum(share * t.ca.types[c].cells for c, share in t.composition.items() if share > 0)
        need = n_lane * mean_cells
        if need > cells:
            raise ConfigError(
                sc.source, "traffic.density", t.density,
                f"{n_lane:.1f} vehicles per lane of {mean_cells:.2f} cells on average need {need:.1f} cells; "
                f"the ring has {cells} cells of {t.ca.cell_length} m",
            )
        return
    mean_len = 0.0
    for c, share in t.composition.items():
        tt = library.traffic_type(c)
        mean_len += share * (tt.length + tt.min_gap)
    # SUMO deals the vehicles to the lanes in turn: the fullest lane holds ceil(total / lanes) of them, each at
    # least RING_SLACK beyond its min_gap (cosim.traffic.sumo.ring_placements, which checks the seed's own deal)
    fullest = -(-total // t.lanes)
    need = fullest * mean_len
    if need > ring - RING_SLACK * fullest:
        raise ConfigError(
            sc.source, "traffic.density", t.density,
            f"{total} vehicles dealt to {t.lanes} lane{'s' if t.lanes > 1 else ''} are {fullest} vehicles in the "
            f"fullest lane; of {mean_len:.1f} m (length + min_gap) on average they need {need:.1f} m; the ring is "
            f"{ring:.1f} m long",
        )


def loads_scenario(text: str, source: str | Path | None = None, overrides: tuple[str, ...] | list[str] = ()) -> Scenario:
    """Parse scenario TOML text (see :func:`load_scenario`)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "(file)", None, f"not valid TOML: {exc}") from None
    data = apply_overrides(data, list(overrides), source)
    effective = text if not overrides else None
    try:
        return scenario_from_dict(data, source, text=effective or "", overrides=tuple(overrides))
    except ConfigError as exc:
        keys = {o.partition("=")[0].strip() for o in overrides}
        hit = next((k for k in keys if exc.key == k or exc.key.startswith(k + ".")), None)
        if hit is None:
            raise
        raise ConfigError(f"{source} (--set {hit})", exc.key, exc.value, exc.message) from None


def load_scenario(path: str | Path, overrides: tuple[str, ...] | list[str] = ()) -> Scenario:
    """Load and validate a scenario file.

    Parameters
    ----------
    path
        The TOML scenario file.
    overrides
        ``section.key=value`` strings applied on top of the file (``--set``).

    Returns
    -------
    Scenario
        The validated scenario; ``text`` holds the file text, or the effective
        TOML when overrides were applied.

    Raises
    ------
    ConfigError
        Naming the file, the key and the value of the first problem found.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(path, "(file)", str(path), "scenario file not found")
    if path.is_dir():
        raise ConfigError(path, "(file)", str(path), "is a folder; give a scenario file (NAME.toml)")
    text = path.read_text(encoding="utf-8")
    return loads_scenario(text, path, overrides)
