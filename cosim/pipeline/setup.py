"""Setting up a run from a scenario: the bridge's modes, the road, the traffic source, the outputs.

The stages every command shares before its loop: :func:`results_path` (refuse an existing results
file before any work), :func:`prepare` (modes, road, output selection; bad input raises here),
:func:`make_source` (the traffic source on the road path of the bridge model), :func:`open_results`
(the results file with the run's root attributes) and :func:`start_traffic` (reset and warm-up).
"""

from __future__ import annotations

import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from cosim.core import seeds
from cosim.core.errors import ConfigError
from cosim.io import layout as L
from cosim.road.path import RoadPath
from cosim.road.roughness import RoadProfile
from cosim.scenario.model import RoadConfig, Scenario, resolve_phi0, road_path
from cosim.scenario.time_step import time_step_warning
from cosim.traffic.base import TrafficSource
from cosim.vehicles.models import VehicleModel, vehicle_model

log = logging.getLogger(__name__)


def _model_factory(source: TrafficSource):
    """``key_of(id, class name)`` for the fleet: one model per library class, an own model for every
    individually specified vehicle (:meth:`TrafficSource.vehicle_model_spec`): a listed vehicle's built
    from its specification, a site vehicle's WIM-record model as the source holds it (vehicles that are the
    same record share one integrator type)."""
    cache: dict[str, VehicleModel] = {}
    # the source's own models numbered in its order (a key that is the same in every process, which a
    # checkpoint's vehicle types must be: the models' ids are not)
    index = {id(m): k for k, m in enumerate(getattr(source, "record_models", lambda: [])())}

    def library(name: str) -> VehicleModel:
        if name not in cache:
            cache[name] = vehicle_model(name)
        return cache[name]

    def key_of(vid: int, cname: str):
        spec = source.vehicle_model_spec(vid)
        if spec is None:
            return cname, lambda: library(cname)
        if isinstance(spec, VehicleModel):  # built by the source, which keeps it for the run
            k = index.get(id(spec))
            if k is None:  # a model the source had not listed when the fleet was made
                index.update({id(m): j for j, m in enumerate(getattr(source, "record_models", lambda: [])())})
                k = index.get(id(spec))
            if k is None:  # a source that does not list its models: a key of this process only
                return f"model.{spec.name}.id{id(spec):x}", lambda: spec
            return f"model.{spec.name}.{k}", lambda: spec
        return f"listed.{vid}", lambda: vehicle_model(spec)

    return key_of


def representative_nodes(modal, support_x: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Default nodes and elements with full histories: the report's for the prototype,
    otherwise the centreline nodes and elements nearest to each span's middle."""
    mesh = modal.mesh
    ids = np.asarray(mesh.node_ids)
    if 1102 in ids and mesh.n_columns == 76 and mesh.n_rows == 24:
        return np.array([1077, 1102, 1127]), np.array([1062, 1087, 1112])
    xyz = np.asarray(mesh.node_xyz)
    gx = np.asarray(mesh.grid_x)
    ymid = 0.5 * (mesh.grid_y[0] + mesh.grid_y[-1])
    spans = np.asarray(support_x) if support_x is not None and len(support_x) > 1 else np.array([gx[0], gx[-1]])
    mids = 0.5 * (spans[1:] + spans[:-1])
    nodes = [int(ids[np.argmin((xyz[:, 0] - x) ** 2 + (xyz[:, 1] - ymid) ** 2)]) for x in mids]
    enodes = np.asarray(mesh.element_nodes)
    idx = {int(n): i for i, n in enumerate(ids.tolist())}
    centres = np.array([[xyz[idx[int(n)]] for n in row] for row in enodes]).mean(axis=1)
    elems = [int(np.asarray(mesh.element_ids)[np.argmin((centres[:, 0] - x) ** 2 + (centres[:, 1] - ymid) ** 2)])
             for x in mids]
    return np.array(sorted(set(nodes))), np.array(sorted(set(elems)))


def structure_lines(scenario: Scenario, modal) -> tuple[np.ndarray, np.ndarray]:
    """Support-line x [m] and girder-line y [m] in deck coordinates (for plots and defaults).

    The model's own lines (:func:`cosim.pipeline.bridge.structure_lines`, kept in a modal file), else the
    deck ends and no girder.
    """
    if modal.support_x is not None:
        return np.asarray(modal.support_x), np.zeros(0) if modal.girder_y is None else np.asarray(modal.girder_y)
    gx = np.asarray(modal.mesh.grid_x)
    return np.array([gx[0], gx[-1]]), np.zeros(0)


NO_STRESS_WARNING = ("the deck stresses are not computed: a beam bridge needs bridge.section_modulus [m^3] (a modal "
                     "file, a /stress dataset or deck_E, deck_nu, deck_h); every stored stress is 0 Pa")


def stress_computed(modal) -> bool:
    """Whether the modes carry deck stresses: not for a beam without ``bridge.section_modulus``, nor for a modal
    file without ``/stress`` and deck material (their stresses are zero, not a result)."""
    return bool(np.any(np.asarray(modal.stress)))


def _bridge_datasets(writer, modal, scenario: Scenario) -> None:
    """``/bridge``: the modal table and the deck mesh (:mod:`cosim.io.layout`)."""
    mesh = modal.mesh
    support_x, girder_y = structure_lines(scenario, modal)
    writer.set_attrs(L.BRIDGE, support_x=support_x, girder_y=girder_y)
    writer.array(L.FREQUENCIES, modal.frequencies)
    writer.array(L.DAMPING, modal.damping)
    writer.array(L.PARTICIPATION, modal.participation)
    writer.array(L.MODE_KIND, np.array(modal.mode_kind, dtype="S16"))
    writer.array(L.NODE_IDS, mesh.node_ids)
    writer.array(L.NODE_XYZ, mesh.node_xyz)
    writer.array(L.ELEMENT_IDS, mesh.element_ids)
    writer.array(L.ELEMENT_NODES, mesh.element_nodes)
    writer.array(L.GRID_X, mesh.grid_x)
    writer.array(L.GRID_Y, mesh.grid_y)
    writer.set_attrs(L.BRIDGE, kind=modal.kind, source=modal.source, n_modes=modal.n_modes,
                     stress_computed=stress_computed(modal))


def _selected_vehicles(scenario: Scenario, source: TrafficSource) -> tuple[np.ndarray, np.ndarray]:
    """Vehicles whose contact forces are stored, ``(ids, class codes)``: every listed vehicle, else one of each
    class, the first on the road at t = 0.

    On an open road (``traffic.boundary = "open"``, site traffic) a class that can come (a share above 0, a class
    of the site's counts) but has no vehicle on the road at t = 0 gets id -1: the recorder takes the first of its
    vehicles to enter (:meth:`~cosim.response.recorders.ResponseRecorder.adopt`).  Before, a night-time road
    that was empty at t = 0 stored no tyre forces at all.  A ring's vehicles are all there at t = 0.
    """
    if scenario.traffic.source == "listed":
        ids = np.arange(len(scenario.traffic.vehicles), dtype=np.int64)
        return ids, np.full(len(ids), -1, np.int64)
    frame = source.frame_at(source.time)
    first = {int(c): int(frame.ids[frame.cls == c].min()) for c in np.unique(frame.cls)}
    t = scenario.traffic
    if t.source == "site":
        names = list(getattr(source, "site_classes", ()))
    elif t.boundary == "open":
        names = [n for n, share in t.composition.items() if share > 0.0]
    else:
        names = []
    for n in names:
        if n in frame.classes:
            first.setdefault(frame.classes.index(n), -1)
    pairs = sorted(first.items(), key=lambda cv: (cv[1] < 0, cv[1], cv[0]))  # present ones by id, then pending
    return (np.array([v for _, v in pairs], np.int64).reshape(-1),
            np.array([c for c, _ in pairs], np.int64).reshape(-1))


def road_profile(road: RoadConfig, path: RoadPath, rng: np.random.Generator,
                 base_dir: Path | None = None) -> RoadProfile:
    """The roughness profile of a ``[road]`` table along ``path``: a measured profile (``road.profile``,
    relative to ``base_dir``, :func:`cosim.road.measured.measured_profile`) or a random one (phi(n0) by
    Eq. 6-7, profile by Eq. 4-5)."""
    if road.profile is not None:
        from cosim.road.measured import measured_profile

        f = Path(road.profile)
        f = f if f.is_absolute() or base_dir is None else Path(base_dir) / f
        return measured_profile(f, path, dx=road.grid_spacing, offset=road.profile_offset, join=road.profile_join)
    phi0, label = resolve_phi0(road)
    return RoadProfile.along(path, phi0, rng, n_min=road.n_min, n_max=road.n_max, dx=road.grid_spacing,
                             tracks=road.tracks, label=label)


def road_iri(road: RoadProfile, path: RoadPath, dx: float = 0.05) -> tuple[float, float]:
    """IRI [m/km] of the left and right wheel tracks of ``road`` over the path (Golden Car, ASTM E1926,
    :func:`cosim.road.iri.iri`), sampled every ``dx`` [m] from the start of the approach road to the end of
    the exit road (a ring: once round)."""
    from cosim.road.iri import iri

    n = max(8, int(np.floor(path.length / dx)) + 1)
    s = path.s_min + dx * np.arange(n)
    return tuple(float(iri(road.evaluate(s, tr)[0], dx)) for tr in (0, 1))  # type: ignore[return-value]


def road_attrs(scenario: Scenario, road: RoadProfile | None, path: RoadPath, lengths: list[float]) -> dict[str, Any]:
    """The ``/road`` attributes (:data:`cosim.io.layout.ROAD`): profile, phi0, IRI of both tracks and the IRI
    Eq. 6a implies, the footprint."""
    from cosim.road.iri import IRI_IMPLAUSIBLE, implied_iri_of_phi0

    if road is None:
        return {}
    left, right = road_iri(road, path)
    if scenario.road.profile and max(left, right) > IRI_IMPLAUSIBLE:
        log.warning("road.profile %s: IRI %.3g / %.3g m/km (left / right) is beyond any road in service (a very poor "
                    "road is 8-12 m/km): are its elevations in metres?", scenario.road.profile, left, right)
    phi0 = float(road.phi0)
    fp = scenario.road.footprint
    return {"profile": Path(scenario.road.profile).name if scenario.road.profile else "generated", "phi0": phi0,
            "label": road.label, "iri_left": left, "iri_right": right,
            "iri_implied": implied_iri_of_phi0(phi0) if np.isfinite(phi0) else float("nan"),
            "footprint": fp if isinstance(fp, str) else f"{float(fp):g}",
            "footprint_lengths": np.array(sorted(set(lengths)), float)}


@dataclass(frozen=True)
class RunInputs:
    """What a coupled run needs from the scenario before its first step (:func:`prepare`).

    Attributes
    ----------
    modal
        The bridge's modal model.
    path
        The road path, its bridge length that of the modal model's deck [m].
    road
        The roughness profile along the path (``None``: a smooth road).
    nodes, elements
        Deck node and element ids with full histories.
    """

    modal: Any
    path: RoadPath
    road: RoadProfile | None
    nodes: np.ndarray
    elements: np.ndarray


def prepare(scenario: Scenario) -> RunInputs:
    """Everything a run needs before the first step: modes, road path and profile, output selection.

    Bad input is found here (before any long work) and raised as ConfigError.
    """
    from cosim.pipeline.bridge import modal_model_from_config

    check_ring(scenario)  # (before the modes, which may take minutes to solve)
    modal = modal_model_from_config(scenario.bridge, scenario.base_dir)
    path = path_on(scenario, modal.mesh)
    check_deck(scenario, modal.mesh, modal.kind)
    road = road_profile(scenario.road, path, seeds.generator(scenario.run.seed, "road"), scenario.base_dir)
    if road.phi0 == 0.0:
        road = None
    nodes = scenario.output.nodes
    elements = scenario.output.elements
    rep_nodes, rep_elems = representative_nodes(modal, structure_lines(scenario, modal)[0])
    nodes = rep_nodes if nodes is None else np.asarray(nodes)
    elements = rep_elems if elements is None else np.asarray(elements)
    check_output_ids(scenario, modal.mesh, nodes, elements)
    for v in scenario.traffic.vehicles:  # build every listed vehicle now: bad values fail before the run
        vehicle_model(v)
    return RunInputs(modal, path, road, np.asarray(nodes), np.asarray(elements))


def path_on(scenario: Scenario, mesh) -> RoadPath:
    """The scenario's road path with the bridge length of its deck mesh."""
    path = road_path(scenario)
    length = float(mesh.grid_x[-1] - mesh.grid_x[0])
    if abs(path.bridge - length) > 1e-6:
        path = type(path)(approach=path.approach, bridge=length, exit=path.exit, lanes=path.lanes,
                          lane_width=path.lane_width, periodic=path.periodic)
    return path


def _check_wheels_on_deck(scenario: Scenario, width: float, kind: str) -> None:
    """ConfigError when wheels would run beside the deck, where they load nothing (a truck then loads the bridge
    with half its weight): the outer wheels of the outer lanes on a beam's deck width, and every listed vehicle's
    wheels (lane, ``offset``) on any deck."""
    from cosim.vehicles.models import vehicle_model

    t = scenario.traffic
    half = 0.5 * width + 1e-9
    def centre(lane: int) -> float:  # RoadPath.lane_center
        return (lane - (t.lanes - 1) / 2.0) * t.lane_width

    if t.source == "listed":
        for i, v in enumerate(t.vehicles):
            y = centre(v.lane) + v.offset
            reach = abs(y) + float(np.max(np.abs(vehicle_model(v).wheel_y), initial=0.0))
            if reach > half:
                key, val = (("offset", v.offset) if v.offset else ("lane", v.lane))
                raise ConfigError(scenario.source, f"traffic.vehicles[{i}].{key}", val,
                                  f"its wheels reach {reach:.2f} m from the deck's centre line (lane {v.lane} centre "
                                  f"{centre(v.lane):.2f} m), beyond the {width:.2f} m deck's edge at {0.5 * width:.2f} m: "
                                  "a wheel off the deck loads nothing")
    elif kind == "beam":
        names = list(t.composition) or ["heavy_truck"]
        track = max(float(np.max(np.abs(vehicle_model(c).wheel_y), initial=0.0)) for c in names)
        reach = centre(t.lanes - 1) + track
        if reach > half:
            raise ConfigError(scenario.source, "traffic.lanes", t.lanes,
                              f"the outer wheels of the outer lanes run {reach:.2f} m from the deck's centre line, "
                              f"beyond the {width:.2f} m deck's edge (bridge.width): a wheel off the deck loads nothing")


def listed_overlap_warning(scenario: Scenario, path: RoadPath) -> str | None:
    """The warning for two listed vehicles in one lane whose bodies overlap during the run (stacked, or one driving
    through the other: listed vehicles keep their speeds; :func:`cosim.traffic.listed.first_overlap`), or None.

    A warning, not an error: the model stays linear superposition of independent vehicles, which verification
    cases use on purpose; a study of real traffic should not have them."""
    if scenario.traffic.source != "listed":
        return None
    from cosim.traffic.listed import first_overlap

    hit = first_overlap(scenario.traffic.vehicles, path, scenario.run.duration)
    if hit is None:
        return None
    i, j, t, s = hit
    vi, vj = scenario.traffic.vehicles[i], scenario.traffic.vehicles[j]
    return (f"traffic.vehicles[{j}] ({vj.model} in lane {vj.lane} at {vj.speed:g} m/s) overlaps traffic.vehicles[{i}] "
            f"({vi.model} in lane {vi.lane} at {vi.speed:g} m/s) from t = {t:.2f} s, {s:.1f} m from the bridge start: "
            "listed vehicles keep their speeds and drive through each other (the loads superpose)")


def listed_entry_warning(scenario: Scenario, path: RoadPath) -> str | None:
    """The warning for a listed vehicle that appears after the start with an axle on the deck: its weight is
    applied within one step (:func:`cosim.traffic.listed.first_entry_on_deck`), or None.

    A warning, not an error: a step load is a legitimate verification case; a vehicle meant to cross the bridge
    should enter on the approach road (or at ``enter = 0``, where the bridge starts at static equilibrium
    under it)."""
    if scenario.traffic.source != "listed":
        return None
    from cosim.traffic.listed import first_entry_on_deck

    hit = first_entry_on_deck(scenario.traffic.vehicles, path, scenario.run.duration)
    if hit is None:
        return None
    i, t, xs = hit
    v = scenario.traffic.vehicles[i]
    at = ", ".join(f"{x:.2f}" for x in xs)
    return (f"traffic.vehicles[{i}] ({v.model}, position = {v.position:g} m, enter = {v.enter:g} s) appears on the "
            f"deck at t = {t:.2f} s with {'an axle' if len(xs) == 1 else f'{len(xs)} axles'} at {at} m from the "
            "bridge start: its weight is applied at once, a step load that swings the bridge up to twice its "
            "static response; to cross the bridge, let it enter on the approach road (position < 0 by its length) "
            "or at enter = 0 (the bridge starts at static equilibrium under the vehicles present)")


def check_deck(scenario: Scenario, mesh, kind: str) -> None:
    """What the deck mesh decides, checked before any long work (:func:`prepare`, ``cosim validate``): the lanes
    fit on a plate or beam deck (a wheel off the deck loads nothing), ``output.points`` lie on the deck, the histories of ``output.nodes`` and
    ``output.elements`` fit in memory (:func:`cosim.pipeline.bridge.check_history_memory`), and the tiled
    residual (``bridge.correction_tile``) fits in memory.  Logs the warnings a user should see before the run:
    listed vehicles that overlap or appear on the deck, a ``run.dt`` too coarse for the road's roughness
    (:func:`cosim.scenario.time_step.time_step_warning`).

    Raises
    ------
    ConfigError
        Naming the scenario file, the key and the value.
    """
    width = float(mesh.grid_y[-1] - mesh.grid_y[0])
    lanes, lane_width = scenario.traffic.lanes, scenario.traffic.lane_width
    if kind == "plate" and lanes * lane_width > width + 1e-9:
        raise ConfigError(scenario.source, "traffic.lanes", lanes,
                          f"{lanes} lanes of {lane_width} m do not fit on the {width:.2f} m deck")
    _check_wheels_on_deck(scenario, width, kind)
    path = path_on(scenario, mesh)
    for text in (listed_overlap_warning(scenario, path), listed_entry_warning(scenario, path),
                 time_step_warning(scenario)):
        if text:
            log.warning("%s: %s", scenario.source or "<scenario>", text)
    cfg = scenario.bridge
    if kind == "beam" and cfg.model == "beam" and cfg.section_modulus is None and scenario.output.elements:
        log.warning("%s: bridge.section_modulus: %s", scenario.source or "<scenario>", NO_STRESS_WARNING)
    gx, gy = mesh.grid_x, mesh.grid_y
    for i, (x, y) in enumerate(np.asarray(scenario.output.points, float).reshape(-1, 2).tolist()):
        if not (gx[0] <= x <= gx[-1] and gy[0] <= y <= gy[-1]):
            raise ConfigError(scenario.source, f"output.points[{i}]", [x, y],
                              f"not on the deck: x in [{gx[0]:g}, {gx[-1]:g}] m, y in [{gy[0]:g}, {gy[-1]:g}] m")
    from cosim.pipeline.bridge import check_history_memory

    check_history_memory(scenario, mesh, scenario.source)
    if scenario.output.deck and cfg.static_correction and cfg.model != "modal-file":
        from cosim.pipeline.bridge import check_tiles_memory

        check_tiles_memory(cfg, mesh, scenario.source)


def check_output_ids(scenario: Scenario, mesh, nodes=None, elements=None) -> None:
    """Raise :class:`ConfigError` for an ``output.nodes`` / ``output.elements`` id that the deck mesh
    does not have (default: the scenario's own lists)."""
    nodes = scenario.output.nodes if nodes is None else nodes
    elements = scenario.output.elements if elements is None else elements
    known = set(np.asarray(mesh.node_ids).tolist())
    for n in np.asarray(nodes if nodes is not None else [], dtype=int).tolist():
        if n not in known:
            raise ConfigError(scenario.source, "output.nodes", n, f"no such deck node (1 .. {max(known)})")
    known_e = set(np.asarray(mesh.element_ids).tolist())
    for e in np.asarray(elements if elements is not None else [], dtype=int).tolist():
        if e not in known_e:
            raise ConfigError(scenario.source, "output.elements", e, f"no such deck element (1 .. {max(known_e)})")


def deck_mesh(scenario: Scenario):
    """The deck mesh of a scenario's bridge without solving its modes (cheap: for ``cosim validate``).

    The structure is assembled (a fraction of a second for the prototype) or, for a modal file, the
    file is read.
    """
    return _deck(scenario)[0]


def _deck(scenario: Scenario):
    """``(mesh, kind)`` of the scenario's bridge without its modes (:func:`deck_mesh`)."""
    from cosim.pipeline.bridge import build_structure

    b = scenario.bridge
    if b.model == "modal-file":
        from cosim.pipeline.bridge import read_modal_file

        p = Path(b.path)
        mm = read_modal_file(p if p.is_absolute() else scenario.base_dir / p, b.path, scenario.source)
        return mm.mesh, mm.kind
    st = build_structure(b)
    return st.mesh, st.kind


def validate_outputs(scenario: Scenario) -> None:
    """The checks of :func:`prepare` (and of the traffic source) that need no modes, for ``cosim validate``:
    output ids and points on the deck, the lanes fit (:func:`check_deck`), the tiled residual fits in memory,
    listed vehicles can be built, a measured road profile reads, site traffic has the warm-up it needs (and a
    replay the WIM records of its window: a warning), every lane of a SUMO ring holds the vehicles dealt to it."""
    mesh, kind = _deck(scenario)
    check_output_ids(scenario, mesh)
    check_deck(scenario, mesh, kind)
    for v in scenario.traffic.vehicles:
        vehicle_model(v)
    if scenario.road.profile is not None:  # its contents (rows, columns, spacing) as the run reads them
        road_profile(scenario.road, path_on(scenario, mesh), seeds.generator(scenario.run.seed, "road"),
                     scenario.base_dir)
    if scenario.traffic.source == "site":
        from cosim.traffic.site import check_replay, check_warmup

        check_warmup(scenario)
        check_replay(scenario)
    check_ring(scenario)
    check_max_frequency(scenario)


def check_ring(scenario: Scenario) -> None:
    """ConfigError (``traffic.density``) when a lane of a ring cannot hold the vehicles the run's seed deals to
    it: the placements of :class:`~cosim.traffic.sumo.SumoTraffic` (made without starting SUMO) or of the CA
    (:class:`~cosim.traffic.ca.CATraffic`, its random placement, no warm-up)."""
    t = scenario.traffic
    if t.source == "sumo" and t.boundary == "periodic":
        from cosim.traffic.sumo import SumoTraffic

        SumoTraffic(scenario)
    elif t.source == "ca":
        from cosim.traffic.ca import CATraffic

        CATraffic.from_scenario(scenario, seeds.generator(scenario.run.seed, "ca"))


def check_max_frequency(scenario: Scenario) -> None:
    """ConfigError when ``bridge.max_frequency`` lies below every mode of the bridge, where the modes are cheap
    to have: a beam or a plate (solved in about a second), a modal file, or modes already in the cache.  The
    prototype's modes, not yet solved, are not solved for this (minutes); ``cosim run`` checks them."""
    from cosim.pipeline import bridge as br

    b = scenario.bridge
    if b.max_frequency is None:
        return
    cached = b.cache and br.mode_cache_path(b).exists()
    if b.model in ("beam", "plate", "modal-file") or cached:
        br.modal_model_from_config(b, scenario.base_dir)  # raises the ConfigError of run (_no_modes_below)
    else:
        log.info("bridge.max_frequency = %g Hz: checked against the modes when the run solves them", b.max_frequency)


def make_source(scenario: Scenario, path: RoadPath | None = None) -> TrafficSource:
    """The traffic source named by ``traffic.source`` (not yet started: call :func:`start_traffic`).

    Parameters
    ----------
    scenario
        The scenario.
    path
        The road path to run on instead of the scenario's (a coupled run gives the path of its
        bridge model, whose bridge length is that of the deck).
    """
    src = scenario.traffic.source
    source: TrafficSource
    if src == "sumo":
        from cosim.traffic.sumo import SumoTraffic

        source = SumoTraffic(scenario)
    elif src == "ca":
        from cosim.traffic.ca import CATraffic

        source = CATraffic.from_scenario(scenario, seeds.generator(scenario.run.seed, "ca"))
    elif src == "listed":
        from cosim.traffic.listed import ListedTraffic

        source = ListedTraffic.from_scenario(scenario)
    elif src == "site":
        from cosim.traffic.site import SiteTraffic

        source = SiteTraffic(scenario)
    else:
        raise ValueError(f"unknown traffic source {src!r}")  # config validation prevents this
    if path is not None:
        source.path = path
    return source


def warmup_steps(scenario: Scenario) -> int:
    """Traffic steps of the warm-up, ``run.warmup / traffic.step`` (the scenario checks it is whole)."""
    return round(scenario.run.warmup / scenario.traffic.step)


WARMUP_CHUNK = 100
"""Traffic steps per :meth:`TrafficSource.warm_up` call of :func:`start_traffic`."""


def start_traffic(source: TrafficSource, n_warm: int, progress: bool = False, bar: Any = None) -> None:
    """Reset the source and run its warm-up of ``n_warm`` traffic steps.

    The warm-up goes in chunks of :data:`WARMUP_CHUNK` steps (:meth:`TrafficSource.warm_up`: the same
    traffic as single steps) to move a progress bar: ``bar`` when given (it counts traffic steps),
    else a bar of its own when ``progress``.
    """
    source.reset()
    own = bar is None and progress and n_warm > 0
    if own:
        bar = tqdm(total=n_warm, desc="warm-up", unit="step", leave=False)
    done = 0
    while done < n_warm:
        n = min(WARMUP_CHUNK, n_warm - done)
        source.warm_up(n)
        done += n
        if bar is not None:
            bar.update(n)
    if own:
        bar.close()


def results_path(scenario: Scenario, output: Path | str | None, overwrite: bool,
                 companions: tuple[Path, ...] = ()) -> Path:
    """The results file of a run (``output``, default ``run.output``), checked before any work is done.

    Refused when it exists, when the partial file of an interrupted run of it exists (it may be resumed), or
    when one of the files the run writes next to it exists (``companions``: the report and the figures
    folder of :func:`companion_outputs`), unless ``overwrite``; and when it cannot be written at all (a
    folder of that name, a parent that cannot be created, a folder that cannot be written).

    Raises
    ------
    OutputExistsError
        Something that would be replaced exists and ``overwrite`` is false.
    ConfigError
        The path is a folder, or its folder cannot be created or written.
    """
    from cosim.io.writer import OutputExistsError, partial_path
    from cosim.pipeline.checkpoint import checkpoint_path

    source, key = (scenario.source, "run.output") if output is None else ("--output", "output")
    out = Path(output or scenario.run.output)
    if out.is_dir():
        raise ConfigError(source, key, str(out), "is a folder; give the path of a results file (NAME.h5)")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(source, key, str(out), f"its folder cannot be created ({exc.strerror or exc})") from None
    try:  # a folder that exists but cannot be written (permissions, a read-only file system): say so now
        fd, probe = tempfile.mkstemp(prefix=".cosim-write-check-", dir=out.parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(source, key, str(out), f"its folder {out.parent} cannot be written "
                                                 f"({exc.strerror or exc})") from None
    if overwrite:
        return out
    if out.exists():
        raise OutputExistsError(f"{out} exists; pass --overwrite to replace it")
    part = partial_path(out)
    if part.exists():
        ck = checkpoint_path(out)
        how = (f"--resume continues it from its checkpoint {ck.name}; " if ck.exists() else "")
        raise OutputExistsError(f"{part} holds the results of an earlier run of {out.name} that did not finish: "
                                f"{how}pass --overwrite to start again and replace it")
    for c in companions:
        if c.is_file() or (c.is_dir() and any(c.iterdir())):
            raise OutputExistsError(f"{c} exists (an earlier run's {'figures' if c.is_dir() else 'report'}); "
                                    f"pass --overwrite to replace it, or --no-figures / --no-report")
    return out


def companion_outputs(out: Path, figures: bool, report: bool) -> tuple[Path, ...]:
    """The files a run writes next to its results file ``out``: the figures folder ``NAME_figures/`` (when
    ``figures``) and the report ``NAME_report.html`` (when ``report``; :func:`cosim.viz.report.write_report`)."""
    out = Path(out)
    paths = []
    if figures:
        paths.append(out.parent / f"{out.stem}_figures")
    if report:
        paths.append(out.parent / f"{out.stem}_report.html")
    return tuple(paths)


def results_attrs(scenario: Scenario, kind: str) -> dict[str, Any]:
    """Root attributes every results file of a run carries: seed, steps [s], warm-up and duration [s],
    kind, traffic source, name, and for SUMO its version and seed."""
    attrs: dict[str, Any] = {
        "seed": scenario.run.seed, "dt": scenario.run.dt, "traffic_step": scenario.traffic.step,
        "warmup": scenario.run.warmup, "duration": scenario.run.duration, "kind": kind,
        "traffic_source": scenario.traffic.source, "name": scenario.run.name,
    }
    if scenario.traffic.source in ("sumo", "site"):
        from sumo_net.network import sumo_version

        attrs["sumo_version"] = sumo_version()
        attrs["sumo_seed"] = seeds.sumo_seed(scenario.run.seed)
    return attrs


def open_results(out: Path, scenario: Scenario, attrs: dict[str, Any], overwrite: bool):
    """The :class:`~cosim.io.writer.ResultsWriter` of a run (writes ``NAME.partial.h5`` until it finishes)."""
    from cosim.io.writer import ResultsWriter

    return ResultsWriter(out, scenario.text, attrs, overwrite=overwrite)
