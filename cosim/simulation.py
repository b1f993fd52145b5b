"""The lockstep loop of ``cosim run`` (DESIGN section 6).

::

    traffic.reset(); warm-up (traffic only)
    static equilibrium of bridge + vehicles present          (no start-up transient)
    for each block of structural steps k .. kb               (t = k dt, never accumulated)
        step the traffic when t passes its clock             (SUMO 0.1 s, CA 1 s)
        frame = traffic.frame_at(t)                          (interpolated inside the step)
        sync vehicles: new ids enter at static equilibrium on the road under them; gone ids leave
        kb = the last step inside this traffic step          (kb = k for a source without a fast path)
        positions of the same vehicles at k+1 .. kb          (the source's kinematics_fn, no frames)
        Newmark steps of [modes + all vehicle DOFs]          (cosim.integrator.step_block: one
                                                              compiled call; contacts, modal values
                                                              and roughness under every wheel inside)
        recorders: output samples, envelopes, EMTL, fatigue counters of the block

A block gives the results of single steps to the bit (tests/test_blocks.py); it only saves
the per-step cost of Python.

Traffic is one-way coupled (the bridge does not change how people drive).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from cosim import seeds
from cosim.config import Scenario
from cosim.errors import ConfigError, DivergenceError
from cosim.integrator import CoupledIntegrator
from cosim.recorders import DeckEnvelope, OutputSampler, ResponseRecorder
from cosim.interaction import DeckContact
from cosim.traffic import make_source, road_path
from cosim.traffic.base import TrafficFrame, TrafficSource
from cosim.traffic.interpolate import step_kinematics
from cosim.vehicles.models import VehicleModel, vehicle_model

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------
# vehicles present <-> traffic frame
# ---------------------------------------------------------------------------


class Fleet:
    """Keeps the integrator's vehicle slots in step with the traffic frames.

    Parameters
    ----------
    integrator
        The coupled integrator.
    key_of
        ``(vehicle id, class name) -> (type key, model factory)``.
    """

    def __init__(self, integrator: CoupledIntegrator, key_of: Any) -> None:
        self.integrator = integrator
        self.key_of = key_of
        self._ids: np.ndarray | None = None
        self._rows = np.zeros(0, np.intp)
        self._type_of: dict[int, int] = {}
        self.entered = 0
        self.left = 0

    def sync(self, frame: TrafficFrame) -> None:
        """Add the vehicles new in ``frame`` (at static equilibrium) and drop those gone."""
        if self._ids is not None and np.array_equal(frame.ids, self._ids):
            return
        integ = self.integrator
        ids = frame.ids
        where = {int(v): i for i, v in enumerate(ids.tolist())}
        if integ.count:
            keep = np.array([int(v) in where for v in integ.ids.tolist()], bool)
            if not keep.all():
                self.left += int((~keep).sum())
                integ.remove(keep)
        present = set(integ.ids.tolist())
        new = [i for i, v in enumerate(ids.tolist()) if v not in present]
        if new:
            types = []
            for i in new:
                vid = int(ids[i])
                if vid not in self._type_of:
                    key, factory = self.key_of(vid, frame.classes[frame.cls[i]])
                    self._type_of[vid] = integ.register(key, factory())
                types.append(self._type_of[vid])
            rows = np.array(new, np.intp)
            integ.add(ids[rows], np.array(types, np.intp), frame.s[rows], frame.y[rows])
            self.entered += len(new)
        self._rows = np.array([where[int(v)] for v in integ.ids.tolist()], np.intp)
        self._ids = ids.copy()

    def kinematics(self, frame: TrafficFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Front position [m], lateral position [m] and speed [m/s] of every slot."""
        r = self._rows
        return frame.s[r], frame.y[r], frame.speed[r]


def _model_factory(scenario: Scenario, source: TrafficSource):
    """``key_of(id, class name)`` for the fleet: library classes by class, listed vehicles one by one."""
    cache: dict[str, VehicleModel] = {}

    def library(name: str) -> VehicleModel:
        if name not in cache:
            cache[name] = vehicle_model(name)
        return cache[name]

    if scenario.traffic.source == "listed":
        def key_of(vid: int, cname: str):
            spec = source.spec(vid)  # type: ignore[attr-defined]
            return f"listed.{vid}", lambda: vehicle_model(spec)
    else:
        def key_of(vid: int, cname: str):
            return cname, lambda: library(cname)
    return key_of


# ---------------------------------------------------------------------------
# recorders
# ---------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------


def structure_lines(scenario: Scenario, modal) -> tuple[np.ndarray, np.ndarray]:
    """Support-line x [m] and girder-line y [m] in deck coordinates (for plots and defaults)."""
    gx = np.asarray(modal.mesh.grid_x)
    gy = np.asarray(modal.mesh.grid_y)
    if scenario.bridge.model == "prototype":
        from cosim.bridge.prototype import grid

        pgx, pgy, cols, rows = grid(scenario.bridge.prototype)
        if len(pgx) == len(gx) and len(pgy) == len(gy):
            return gx[cols], gy[rows]
    if scenario.bridge.model == "beam":
        return gx[0] + np.concatenate([[0.0], np.cumsum(scenario.bridge.spans)]), np.array([0.5 * (gy[0] + gy[-1])])
    return np.array([gx[0], gx[-1]]), np.zeros(0)


def _bridge_datasets(writer, modal, scenario: Scenario) -> None:
    mesh = modal.mesh
    support_x, girder_y = structure_lines(scenario, modal)
    writer.set_attrs("bridge", support_x=support_x, girder_y=girder_y)
    writer.array("bridge/frequencies", modal.frequencies, "Hz")
    writer.array("bridge/damping", modal.damping, "-")
    writer.array("bridge/participation", modal.participation, "kg^0.5, kg^0.5 m (Ux Uy Uz Rx Ry Rz)")
    writer.array("bridge/mode_kind", np.array(modal.mode_kind, dtype="S16"), "-")
    writer.array("bridge/deck/node_ids", mesh.node_ids, "-")
    writer.array("bridge/deck/node_xyz", mesh.node_xyz, "m")
    writer.array("bridge/deck/element_ids", mesh.element_ids, "-")
    writer.array("bridge/deck/element_nodes", mesh.element_nodes, "-")
    writer.array("bridge/deck/grid_x", mesh.grid_x, "m")
    writer.array("bridge/deck/grid_y", mesh.grid_y, "m")
    writer.set_attrs("bridge", kind=modal.kind, source=modal.source, n_modes=modal.n_modes)


def _selected_vehicles(scenario: Scenario, source: TrafficSource) -> np.ndarray:
    """Vehicles whose contact forces are stored: every listed vehicle, else the first of each class."""
    if scenario.traffic.source == "listed":
        return np.arange(len(scenario.traffic.vehicles), dtype=np.int64)
    frame = source.frame_at(source.time)
    out = []
    for c in np.unique(frame.cls):
        out.append(int(frame.ids[frame.cls == c].min()))
    return np.array(sorted(out), np.int64)


def prepare(scenario: Scenario):
    """Everything a run needs before the first step: modes, road, traffic source.

    Bad input is found here (before any long work) and raised as ConfigError.
    """
    from cosim.bridge.modal import modal_model_from_config
    from cosim.road import RoadProfile

    modal = modal_model_from_config(scenario.bridge, scenario.base_dir)
    path = road_path(scenario)
    if abs(path.bridge - float(modal.mesh.grid_x[-1] - modal.mesh.grid_x[0])) > 1e-6:
        path = type(path)(approach=path.approach, bridge=float(modal.mesh.grid_x[-1] - modal.mesh.grid_x[0]),
                          exit=path.exit, lanes=path.lanes, lane_width=path.lane_width, periodic=path.periodic)
    width = float(modal.mesh.grid_y[-1] - modal.mesh.grid_y[0])
    if modal.kind == "plate" and path.lanes * path.lane_width > width + 1e-9:
        raise ConfigError(scenario.source, "traffic.lanes", scenario.traffic.lanes,
                          f"{path.lanes} lanes of {path.lane_width} m do not fit on the {width:.2f} m deck")
    road = RoadProfile.from_config(scenario.road, path, seeds.generator(scenario.run.seed, "road"))
    if road.phi0 == 0.0:
        road = None
    nodes = scenario.output.nodes
    elements = scenario.output.elements
    rep_nodes, rep_elems = representative_nodes(modal, structure_lines(scenario, modal)[0])
    nodes = rep_nodes if nodes is None else np.asarray(nodes)
    elements = rep_elems if elements is None else np.asarray(elements)
    known = set(np.asarray(modal.mesh.node_ids).tolist())
    for n in np.asarray(nodes).tolist():
        if n not in known:
            raise ConfigError(scenario.source, "output.nodes", n, f"no such deck node (1 .. {max(known)})")
    known_e = set(np.asarray(modal.mesh.element_ids).tolist())
    for e in np.asarray(elements).tolist():
        if e not in known_e:
            raise ConfigError(scenario.source, "output.elements", e, f"no such deck element (1 .. {max(known_e)})")
    for v in scenario.traffic.vehicles:  # build every listed vehicle now: bad values fail before the run
        vehicle_model(v)
    return modal, path, road, np.asarray(nodes), np.asarray(elements)


def _last_step_before(t_traffic: float, t0: float, dt: float, k: int, n_steps: int) -> int:
    """The last structural step ``kb >= k`` (at most ``n_steps``) with ``t0 + kb dt`` not past the traffic
    clock ``t_traffic`` (the test the loop uses to step the traffic: ``t > t_traffic + 1e-9 max(1, t)``)."""
    def inside(j: int) -> bool:
        t = t0 + j * dt
        return not t > t_traffic + 1e-9 * max(1.0, t)

    kb = min(n_steps, max(k, int(math.floor((t_traffic - t0) / dt))))
    while kb > k and not inside(kb):
        kb -= 1
    while kb < n_steps and inside(kb + 1):
        kb += 1
    return kb


def _write_deck_outputs(writer, scenario: Scenario, envelope: DeckEnvelope, emtl, summary: dict) -> None:
    """Envelopes of every node and element, the EMTL envelope and the fatigue results."""
    envelope.write(writer)
    emtl_min = np.where(np.isfinite(emtl.emtl_min), emtl.emtl_min, 0.0)
    emtl_min = np.minimum(emtl_min, 0.0)
    writer.array("envelopes/emtl_min", emtl_min, "N", attrs={"description": "most negative (downward) EMTL"})
    writer.array("envelopes/emtl_min_time", emtl.emtl_min_time, "s")
    fat = emtl.fatigue(t0=scenario.run.duration)
    main_fat = fat[scenario.fatigue.counting]
    writer.array("fatigue/damage_per_hour", main_fat.damage_per_hour, "1/h",
                 attrs={"description": "hourly fatigue damage factor gamma_0 (Eq. 18), per deck node"})
    writer.array("fatigue/life_years", main_fat.life_years, "years")
    for name, res in fat.items():
        writer.array(f"fatigue/damage_per_hour_{name}", res.damage_per_hour, "1/h")
    writer.set_attrs("fatigue", **main_fat.attrs())
    summary["max_damage_per_hour"] = float(np.max(main_fat.damage_per_hour))
    summary["extreme_emtl"] = float(emtl_min.min())


def run_simulation(scenario: Scenario, output: Path | None = None, overwrite: bool = False, progress: bool = True,
                   figures: bool | None = None, report: bool = True) -> Path:
    """Run the coupled bridge-traffic simulation of a scenario and write its results file.

    Parameters
    ----------
    scenario
        The validated scenario.
    output
        Results file (default ``run.output``).
    overwrite
        Replace an existing results file.
    progress
        Show a progress bar.
    figures
        Write figures (default ``output.figures``).
    report
        Write the HTML report (when available).

    Returns
    -------
    Path
        The results file.
    """
    from cosim.h5writer import ResultsWriter
    from cosim.traffic.record import TrafficRecorder

    t_wall = time.perf_counter()
    out = Path(output or scenario.run.output)
    if out.exists() and not overwrite:
        from cosim.h5writer import OutputExistsError

        raise OutputExistsError(f"{out} exists; pass --overwrite to replace it")
    modal, path, road, nodes, elements = prepare(scenario)
    dt = scenario.run.dt
    n_steps = int(round(scenario.run.duration / dt))
    source = make_source(scenario)
    source.path = path  # the bridge length of the modal model
    attrs = {
        "seed": scenario.run.seed, "dt": dt, "traffic_step": scenario.traffic.step, "warmup": scenario.run.warmup,
        "duration": scenario.run.duration, "kind": "cosim", "traffic_source": scenario.traffic.source,
        "name": scenario.run.name, "n_modes": modal.n_modes,
        "roughness_phi0": road.phi0 if road is not None else 0.0,
        "roughness_label": road.label if road is not None else "none",
    }
    if scenario.traffic.source == "sumo":
        from sumo_net.network import sumo_version

        attrs["sumo_version"] = sumo_version()
        attrs["sumo_seed"] = seeds.sumo_seed(scenario.run.seed)
    writer = ResultsWriter(out, scenario.text, attrs, overwrite=overwrite)
    try:
        _bridge_datasets(writer, modal, scenario)
        contact = DeckContact(modal, path, road)
        integ = CoupledIntegrator(modal.omega, modal.damping, dt, contact)
        fleet = Fleet(integ, _model_factory(scenario, source))
        source.reset()
        n_warm = int(round(scenario.run.warmup / scenario.traffic.step))
        if hasattr(source, "warm_up"):
            source.warm_up(n_warm)
        else:
            for _ in tqdm(range(n_warm), desc="warm-up", unit="step", disable=not progress, leave=False):
                source.step()
        t0 = source.time
        frame = source.frame_at(t0)
        fleet.sync(frame)
        integ.static_solve(*fleet.kinematics(frame)[:2])
        traffic_rec = TrafficRecorder(writer, source, t0=t0, trajectories=scenario.output.trajectories)
        traffic_rec.record(source.current if hasattr(source, "current") else frame)
        sel = _selected_vehicles(scenario, source)
        nw = max([1] + [t.table.n_wheels for t in integ.types])
        points = np.asarray(scenario.output.points, float).reshape(-1, 2)
        rec = ResponseRecorder(writer, modal, nodes, points, sel, nw, elements)
        deck = scenario.output.deck
        envelope = emtl = emtl_series = None
        emtl_prev = np.zeros(len(nodes))
        if deck:
            envelope = DeckEnvelope(modal)
            envelope.add(0.0, integ.q)
            from cosim.loads import EMTLAccumulator

            emtl = EMTLAccumulator(modal.mesh, selected=modal.mesh.node_index(nodes), fatigue=scenario.fatigue,
                                   dt=dt)
            emtl_series = writer.series("emtl/nodes", (len(nodes),), "N",
                                        attrs={"description": "equivalent moving traffic load at /nodes/ids, "
                                                              "negative downward"})
        sampler = OutputSampler(every=1.0 / (scenario.output.rate * dt))
        zero_forces = np.full((len(sel), nw), np.nan)
        for j, alpha in sampler.due(0):
            rec.sample(0.0, integ.q, zero_forces, 1.0)
            if deck:
                emtl_series.append(np.zeros((1, len(nodes))))
        rec.remember(integ.q, zero_forces)
        timers = np.zeros(4)  # traffic, contact (vehicle kinematics of the block), solve, recorders
        e_ref = max(integ.bridge_energy(), 1e-12)
        rate = scenario.output.rate
        bar = tqdm(total=n_steps, desc="cosim", unit="step", disable=not progress, leave=False, mininterval=0.5)
        k = 1
        while k <= n_steps:  # one block of structural steps per traffic step (or per step without a fast path)
            c0 = time.perf_counter()
            t = t0 + k * dt
            if t > source.time + 1e-9 * max(1.0, t):
                source.step()
                traffic_rec.record(source.current if hasattr(source, "current") else source.frame_at(source.time))
            frame = source.frame_at(t)  # vehicles enter and leave here, at the block's first step
            fleet.sync(frame)
            fast_kin = step_kinematics(source, fleet._rows)
            kb = k if fast_kin is None else _last_step_before(source.time, t0, dt, k, n_steps)
            c1 = time.perf_counter()
            kin = np.empty((kb - k + 1, 3, integ.count))
            kin[0, 0], kin[0, 1], kin[0, 2] = fleet.kinematics(frame)
            for b in range(1, kb - k + 1):  # inside the traffic step: the same vehicles, positions only
                kin[b] = fast_kin(t0 + (k + b) * dt)
            c2 = time.perf_counter()
            res = integ.step_block(kin)
            c3 = time.perf_counter()
            times = (k + np.arange(kb - k + 1)) * dt
            due = sampler.due_block(k, kb)
            if deck:
                envelope.add_block(times, res.q)
                loads = np.empty((kb - k + 2, len(nodes)))  # EMTL of the selected nodes; row 0: the step before
                loads[0] = emtl_prev
                loads[1:] = emtl.add_block(res, times)
                js, ks, al = due
                if len(js):
                    r = ks - k
                    emtl_series.append((1.0 - al)[:, None] * loads[r] + al[:, None] * loads[r + 1])
                emtl_prev = loads[-1]
            rec.record_block(integ, k, res, due, rate)
            if not np.isfinite(res.q).all() or not np.isfinite(integ.u).all():
                bad = np.flatnonzero(~np.isfinite(res.q).all(axis=1))
                kk = k + int(bad[0]) if len(bad) else kb
                integ.check_finite(kk, kk * dt)
                raise DivergenceError(f"non-finite bridge response at step {kk}, t = {kk * dt:.6f} s")
            e = integ.bridge_energy()
            if kb * dt <= 1.0:
                e_ref = max(e_ref, e)
            elif e > 1e8 * e_ref:
                raise DivergenceError(f"bridge energy grew {e / e_ref:.3g}-fold by step {kb}, t = {kb * dt:.4f} s")
            c4 = time.perf_counter()
            timers[0] += c1 - c0
            timers[1] += c2 - c1
            timers[2] += c3 - c2
            timers[3] += c4 - c3
            bar.update(kb - k + 1)
            k = kb + 1
        bar.close()
        integ.check_finite(n_steps, n_steps * dt)
        rec.flush()
        traffic_rec.finish(scenario.run.duration)
        wall = time.perf_counter() - t_wall
        us = timers / max(1, n_steps) * 1e6
        summary = {
            "realtime_factor": scenario.run.duration / max(wall, 1e-12),
            "us_per_step_traffic": us[0], "us_per_step_contact": us[1], "us_per_step_solve": us[2],
            "us_per_step_recorders": us[3], "vehicles_entered": fleet.entered, "vehicles_left": fleet.left,
        }
        writer.set_attrs("/", **summary)
        summary["max_damage_per_hour"] = float("nan")
        summary["extreme_emtl"] = float("nan")
        if deck:
            _write_deck_outputs(writer, scenario, envelope, emtl, summary)
        writer.set_attrs("/", **summary)
    except BaseException as exc:
        try:  # keep what was computed
            if "rec" in locals():
                rec.flush()
        finally:
            writer.fail(exc)
            source.close()
        raise
    source.close()
    path_out = writer.finish()
    _print_summary(scenario, path_out, nodes, rec, wall, summary)
    files = None
    if scenario.output.figures if figures is None else figures:
        from cosim.plots import run_figures

        files = run_figures(path_out, path_out.parent / f"{path_out.stem}_figures")
    if report:
        from cosim.report import write_report

        html = write_report(path_out, path_out.parent, figures=files)
        log.info("report: %s", html)
    return path_out


def _print_summary(scenario: Scenario, path: Path, nodes: np.ndarray, rec: ResponseRecorder, wall: float,
                   summary: dict[str, float]) -> None:
    log.info("run %s: %.1f s simulated in %.1f s wall (real-time factor %.2f)", scenario.run.name,
             scenario.run.duration, wall, summary["realtime_factor"])
    for i, n in enumerate(np.asarray(nodes).tolist()):
        v, lat, tor = rec.extreme[i]
        log.info("node %d: extreme vertical %.3e m, lateral %.3e m, torsional %.3e rad", n, v, lat, tor)
    log.info("per step: traffic %.1f us, contact %.1f us, solve %.1f us, recorders %.1f us",
             summary["us_per_step_traffic"], summary["us_per_step_contact"], summary["us_per_step_solve"],
             summary["us_per_step_recorders"])
    deck = ""
    if math.isfinite(summary["extreme_emtl"]):
        log.info("extreme EMTL %.4g N, largest hourly damage factor %.4g", summary["extreme_emtl"],
                 summary["max_damage_per_hour"])
        deck = (f"; extreme EMTL {summary['extreme_emtl'] / 1e3:.1f} kN, "
                f"largest hourly damage factor {summary['max_damage_per_hour']:.3g}")
    print(f"{scenario.run.name}: {scenario.run.duration:g} s simulated, wall {wall:.1f} s, "
          f"real-time factor {summary['realtime_factor']:.2f}{deck}")
