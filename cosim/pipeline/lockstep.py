"""The lockstep loop of ``cosim run``: the bridge's modes and every vehicle's DOFs advanced together.

Time is counted in integers.  Structural step ``k`` (0: the static equilibrium at the end of the
warm-up) is at ``t0 + k dt`` on the traffic clock and at ``k dt`` in the results; the traffic steps
every ``n_sub = traffic.step / dt`` structural steps (the scenario checks that the ratio is whole),
so step ``k`` lies in the traffic step that ends at structural step ``ceil(k / n_sub) n_sub``::

    for each block of structural steps k .. kb               (one traffic step, or one step)
        step the traffic when step k needs the next traffic step; record it
        frame = traffic.frame_at(t0 + k dt)                  (interpolated inside the step)
        sync vehicles: new ids enter at static equilibrium on the road under them; gone ids leave
        kb = the traffic step's last structural step         (kb = k when the source has no fast path now)
        positions of the same vehicles at k+1 .. kb          (TrafficSource.kinematics_fn, no frames)
        Newmark steps of [modes + all vehicle DOFs]          (CoupledIntegrator.step_block: one compiled
                                                              call; contacts, modal values and roughness
                                                              under every wheel inside; report Eq. 3)
        recorders: output samples, envelopes, EMTL, fatigue counters of the block

A block gives the results of single steps to the bit (tests/test_blocks.py); it only saves the
per-step cost of Python.  Traffic is one-way coupled (the bridge does not change how people drive).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from cosim.core.errors import DivergenceError
from cosim.coupling.contact import DeckContact
from cosim.coupling.fleet import Fleet
from cosim.coupling.integrator import CoupledIntegrator
from cosim.io import layout as L
from cosim.pipeline.correction import make_correction
from cosim.pipeline.deck import DeckOutputs
from cosim.pipeline.setup import (
    RunInputs,
    _bridge_datasets,
    _model_factory,
    _selected_vehicles,
    road_attrs,
    start_traffic,
    warmup_steps,
)
from cosim.pipeline.site import site_outputs
from cosim.pipeline.stop import Interrupted, StopOnSignal, signal_name
from cosim.response.recorders import ResponseRecorder
from cosim.response.sampling import OutputSampler
from cosim.response.traffic import TrafficRecorder
from cosim.response.wheel_loads import WheelLoadRecorder
from cosim.scenario.model import Scenario
from cosim.traffic.base import KinematicsFn, TrafficFrame, TrafficSource
from cosim.traffic.kinematics import warm_up_kinematics

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StepClock:
    """The integer clock of the loop.

    Attributes
    ----------
    t0
        Traffic time at structural step 0 (the end of the warm-up) [s].
    dt
        Structural step [s].
    n_sub
        Structural steps per traffic step.
    n_steps
        Structural steps of the run (``round(run.duration / dt)``).
    """

    t0: float
    dt: float
    n_sub: int
    n_steps: int

    @classmethod
    def of(cls, scenario: Scenario, t0: float) -> StepClock:
        """The clock of a scenario whose traffic is at ``t0`` [s] after the warm-up."""
        dt = scenario.run.dt
        return cls(t0=t0, dt=dt, n_sub=round(scenario.traffic.step / dt),
                   n_steps=round(scenario.run.duration / dt))

    def traffic_time(self, k: int) -> float:
        """Traffic time of structural step ``k`` [s]: ``t0 + k dt`` (never accumulated)."""
        return self.t0 + k * self.dt

    def traffic_steps(self, k: int) -> int:
        """Traffic steps after the warm-up that step ``k`` needs: ``ceil(k / n_sub)``."""
        return -(-k // self.n_sub)

    def block_end(self, k: int) -> int:
        """The last structural step of the traffic step of step ``k`` (at most ``n_steps``)."""
        return min(self.n_steps, self.traffic_steps(k) * self.n_sub)


@dataclass
class LoopStats:
    """What the loop counts as it goes.

    Attributes
    ----------
    steps_with_load
        Structural steps with at least one wheel on the deck.
    """

    steps_with_load: int = 0


@dataclass(frozen=True)
class CoupledRun:
    """Everything the loop advances and records (built by :func:`start_coupled`).

    Attributes
    ----------
    scenario
        The scenario.
    inputs
        Modes, road path and profile, output selection.
    source
        The traffic source, warmed up.
    writer
        The results writer.
    integ
        The coupled integrator (modes and all vehicle DOFs).
    fleet
        The vehicles present, in step with the traffic frames.
    traffic
        Records the traffic at every traffic step.
    response
        Modal coordinates, node, point and element histories, tyre forces at the output rate.
    deck
        Envelopes, EMTL and fatigue (``None`` without ``output.deck``).
    sampler
        Which output samples fall in which structural step.
    clock
        The integer clock.
    m0
        The source's step index at structural step 0.
    stats
        Counts the loop keeps (:class:`LoopStats`).
    correction
        The static correction of the truncated modes (None when off).
    wheel_loads
        The dynamic wheel loads of every vehicle (:class:`~cosim.response.wheel_loads.WheelLoadRecorder`).
    site
        The site outputs of site traffic (:mod:`cosim.pipeline.site`; None for other sources).
    checkpointer
        Writes the run's checkpoints (:class:`~cosim.pipeline.checkpoint.Checkpointer`; None: none).
    resumed
        ``(step, e0, w_max)`` of the checkpoint a resumed run starts from (the divergence bound's
        :class:`EnergyBound` values), None for a run from the start.
    """

    scenario: Scenario
    inputs: RunInputs
    source: TrafficSource
    writer: Any
    integ: CoupledIntegrator
    fleet: Fleet
    traffic: TrafficRecorder
    response: ResponseRecorder
    deck: DeckOutputs | None
    sampler: OutputSampler
    clock: StepClock
    m0: int
    stats: LoopStats
    correction: Any = None
    wheel_loads: Any = None
    site: Any = None
    checkpointer: Any = None
    resumed: tuple[int, float, float] | None = None


def start_coupled(scenario: Scenario, inputs: RunInputs, source: TrafficSource, writer: Any,
                  progress: bool = False, resume: Any = None) -> CoupledRun:
    """The setup stage: bridge datasets, integrator, traffic warm-up, static equilibrium, recorders.

    The bridge and the vehicles present at the end of the warm-up start at static equilibrium (no
    start-up transient); the output sample at t = 0 is that state.

    Parameters
    ----------
    scenario
        The scenario.
    inputs
        Its :func:`~cosim.pipeline.setup.prepare` result.
    source
        The traffic source (not started).
    writer
        The open results writer.
    progress
        Show a progress bar for the warm-up.
    resume
        A :class:`~cosim.pipeline.checkpoint.Resume`: after the same setup, the growing datasets take the
        interrupted run's rows and every part its checkpointed state (:mod:`cosim.pipeline.checkpoint`).
    """
    modal, dt = inputs.modal, scenario.run.dt
    _bridge_datasets(writer, modal, scenario)
    fp = scenario.road.footprint
    contact = DeckContact(modal, inputs.path, inputs.road, footprint=None if fp == 0 else fp)
    integ = CoupledIntegrator(modal.omega, modal.damping, dt, contact,
                              unilateral=scenario.road.tyre_contact == "unilateral")
    warm_up_kinematics()
    if inputs.road is not None:
        writer.set_attrs(L.ROAD, **road_attrs(scenario, inputs.road, inputs.path, sorted(contact.used)))
    fleet = Fleet(integ, _model_factory(source))
    start_traffic(source, warmup_steps(scenario), progress)
    t0 = source.time
    frame = source.frame_at(t0)
    fleet.sync(frame)
    integ.static_solve(*fleet.kinematics(frame)[:2])
    corr, corr_attrs = make_correction(scenario, modal, inputs.nodes, inputs.elements)
    writer.set_attrs(L.BRIDGE, **corr_attrs)
    # the contacts of the first sample (t = 0, the static start), their residual at the selected outputs
    st0 = integ.deck_contacts(*fleet.kinematics(frame)[:2])
    contacts0 = (st0.deck_s, st0.deck_y, st0.deck_force)
    corr0 = None
    if corr is not None and corr.n_sel:
        corr0 = corr.selected_of(*contacts0, np.array([0, len(st0.deck_s)], np.int64))[0]
    traffic = TrafficRecorder(writer, source, t0=t0, trajectories=scenario.output.trajectories)
    traffic.record(source.current)
    sel, sel_cls = _selected_vehicles(scenario, source)
    classes, all_wheels = wheel_load_classes(scenario, source)
    nw = max([1, _stored_wheels(scenario, source)] + [t.table.n_wheels for t in integ.types])
    points = np.asarray(scenario.output.points, float).reshape(-1, 2)
    response = ResponseRecorder(writer, modal, inputs.nodes, points, sel, nw, inputs.elements, correction=corr,
                                vehicle_classes=sel_cls)
    deck = (DeckOutputs(writer, modal, inputs.nodes, scenario.fatigue, dt, integ.q, corr, contacts0,
                        crossings=scenario.output.emtl_sampling == "crossings")
            if scenario.output.deck else None)
    sampler = OutputSampler.at_rate(scenario.output.rate, dt)
    forces0 = response.block_forces(integ, integ.rest_forces(*fleet.kinematics(frame)[:2])[None], np.zeros(1))[0]
    for _j, _alpha in sampler.due(0):
        response.sample(0.0, integ.q, forces0, 1.0, corr0)
        if deck is not None:
            deck.sample_start()
    response.remember(integ.q, forces0, corr0)
    response.step_extremes(np.zeros(1), integ.q[None, :], None if corr0 is None else np.asarray(corr0)[None, :])
    wheel_loads = WheelLoadRecorder(writer, integ, classes, max(nw, all_wheels))
    site = site_outputs(writer, source)
    run = CoupledRun(scenario, inputs, source, writer, integ, fleet, traffic, response, deck, sampler,
                     StepClock.of(scenario, t0), source.step_index, LoopStats(), corr, wheel_loads, site)
    if resume is not None:
        run = _resumed(run, resume)
    run = dataclasses.replace(run, checkpointer=_checkpointer(run))
    writer.start_streaming(scenario.output.flush_interval)  # from here a kill loses one flush interval at most
    return run


def _checkpointer(run: CoupledRun):
    """The run's :class:`~cosim.pipeline.checkpoint.Checkpointer` (None with ``run.checkpoint_every = 0``
    or a source that cannot save its state)."""
    from cosim.pipeline import checkpoint as ckp

    every = run.scenario.run.checkpoint_every
    if not every > 0:
        return None
    if not hasattr(run.source, "get_state"):
        log.warning("traffic source %r cannot be checkpointed: this run writes no checkpoints",
                    run.scenario.traffic.source)
        return None
    start = 0 if run.resumed is None else run.resumed[0]
    return ckp.Checkpointer(ckp.checkpoint_path(run.writer.path), every, run.clock.dt,
                            ckp.scenario_hash(run.scenario), start, ckp.scenario_identity(run.scenario))


def _resumed(run: CoupledRun, resume: Any) -> CoupledRun:
    """The run after its setup, put into the checkpoint's state: growing datasets truncated to its rows."""
    from cosim.pipeline import checkpoint as ckp

    cp = resume.checkpoint
    run.writer.load_rows(resume.source, cp.rows)
    e0, w_max = ckp.restore_run(run, cp.state)
    log.info("resuming %s from step %d (t = %.3f s of %.3f s) of %s", run.scenario.run.name, cp.step, cp.time,
             run.scenario.run.duration, resume.path)
    return dataclasses.replace(run, resumed=(cp.step, e0, w_max))


def _stored_wheels(scenario: Scenario, source: Any) -> int:
    """The most wheels of a vehicle whose tyre forces can be stored (``/vehicles/contact_force``): of every listed
    vehicle, else of every class of the source and its record models, on the road at t = 0 or not."""
    from cosim.vehicles.models import vehicle_model

    if scenario.traffic.source == "listed":
        return max([1] + [vehicle_model(v).n_wheels for v in scenario.traffic.vehicles])
    models = [vehicle_model(c) for c in getattr(source, "classes", ())]
    models += list(getattr(source, "record_models", list)())
    return max([1] + [vm.n_wheels for vm in models])


def wheel_load_classes(scenario: Scenario, source: Any = None) -> tuple[list[str], int]:
    """Class names of the wheel-load summary (the library classes, then the models of listed vehicles,
    then the WIM-record models of site traffic) and the most wheels of any of them."""
    from cosim.vehicles import library
    from cosim.vehicles.models import vehicle_model

    names = list(library.available())
    wheels = [vehicle_model(c).n_wheels for c in names]
    for v in scenario.traffic.vehicles:
        vm = vehicle_model(v)
        wheels.append(vm.n_wheels)
        if vm.name not in names:
            names.append(vm.name)
    for vm in getattr(source, "record_models", list)():
        wheels.append(vm.n_wheels)
        if vm.name not in names:
            names.append(vm.name)
    return names, max(wheels)


def fast_kinematics(source: TrafficSource, frame: TrafficFrame, rows: np.ndarray,
                    t_last: float) -> KinematicsFn | None:
    """The source's fast path over a block (:meth:`TrafficSource.kinematics_fn`).

    A module-level function so that a test can take it away (then every block is one step and a
    frame: the path the fast path must equal to the bit).
    """
    return source.kinematics_fn(frame, rows, t_last)


def run_lockstep(run: CoupledRun, progress: bool = False) -> np.ndarray:
    """The loop over the run's structural steps, block by block.

    Parameters
    ----------
    run
        The run from :func:`start_coupled`.
    progress
        Show a progress bar.

    Returns
    -------
    (4,) wall time [s] spent in traffic (stepping, recording, frames, fleet), contact (vehicle
    kinematics of the blocks), solve (the integrator) and recorders.

    Raises
    ------
    DivergenceError
        Non-finite bridge response, or a bridge energy far above the static energy of the vehicles
        present (:class:`EnergyBound`).
    Interrupted
        SIGINT or SIGTERM during the loop: raised at the end of the block it arrived in, after a
        checkpoint of that step (when checkpoints are on).
    """
    clock, integ = run.clock, run.integ
    timers = np.zeros(4)
    bound = EnergyBound(run.inputs.modal, integ.bridge_energy())
    k = 1
    if run.resumed is not None:
        k = run.resumed[0] + 1
        bound.e0, bound.w_max = run.resumed[1], run.resumed[2]
    bar = tqdm(total=clock.n_steps, initial=k - 1, desc="cosim", unit="step", disable=not progress, leave=False,
               mininterval=0.5)
    with StopOnSignal() as stop:  # Ctrl-C and SIGTERM end the block first (cosim.pipeline.stop)
        while k <= clock.n_steps:
            k_next = _block(run, k, bound, timers)
            bar.update(k_next - k)
            k = k_next
            if stop.requested and k <= clock.n_steps:  # (a request in the last block lets the run finish)
                bar.close()
                raise _stopped(run, stop, k - 1, bound)
        if stop.requested:
            log.warning("%s came in the run's last block: the run is finished instead", signal_name(stop.signum))
    bar.close()
    integ.check_finite(clock.n_steps, clock.n_steps * clock.dt)
    return timers


def _stopped(run: CoupledRun, stop: StopOnSignal, kb: int, bound: EnergyBound) -> Interrupted:
    """After a signal: a checkpoint of step ``kb`` (when checkpoints are on), and the exception to raise."""
    ck = run.checkpointer
    where = f"after step {kb} (t = {kb * run.clock.dt:.6f} s)"
    if ck is not None:
        if ck.last != kb:
            ck.write(run, kb, bound)
        where += "; checkpoint written, --resume continues from there"
    return stop.interrupted(where)


def _block(run: CoupledRun, k: int, bound: EnergyBound, timers: np.ndarray) -> int:
    """One block of the loop, from step ``k`` (:func:`run_lockstep`); returns the next block's first step."""
    clock, source, fleet, integ = run.clock, run.source, run.fleet, run.integ
    dt, rate = clock.dt, run.scenario.output.rate
    ck = run.checkpointer
    c0 = time.perf_counter()
    while source.step_index - run.m0 < clock.traffic_steps(k):
        source.step()
        run.traffic.record(source.current)
    frame = source.frame_at(clock.traffic_time(k))  # vehicles enter and leave here, at the block's first step
    fleet.sync(frame)
    run.response.adopt(frame)
    kb = clock.block_end(k)
    fast = fast_kinematics(source, frame, fleet.rows, clock.traffic_time(kb)) if kb > k else None
    if fast is None:
        kb = k
    c1 = time.perf_counter()
    kin = np.empty((kb - k + 1, 3, integ.count))
    kin[0, 0], kin[0, 1], kin[0, 2] = fleet.kinematics(frame)
    many = getattr(fast, "many", None)  # the whole block in one call, when the source offers it
    if many is not None and kb > k:
        # the times of clock.traffic_time(k + b), b = 1 .. kb - k (the same float arithmetic)
        many(clock.t0 + (k + np.arange(1, kb - k + 1)) * clock.dt, kin[1:])
    else:
        for b in range(1, kb - k + 1):  # inside the traffic step: the same vehicles, positions only
            kin[b] = fast(clock.traffic_time(k + b))
    c2 = time.perf_counter()
    res = integ.step_block(kin)
    c3 = time.perf_counter()
    times = (k + np.arange(kb - k + 1)) * dt
    due = run.sampler.due_block(k, kb)
    if run.deck is not None:
        run.deck.add_block(k, times, res, due, kin[:, 2])
    run.response.record_block(integ, k, res, due, rate, times)
    run.wheel_loads.update()
    run.stats.steps_with_load += int(np.count_nonzero(np.diff(res.offsets[: kb - k + 2])))
    _check_divergence(integ, res, k, kb, dt, bound)
    run.writer.tick()
    if ck is not None and kb < clock.n_steps and ck.due(kb):  # after a flush: its rows are on disk
        ck.write(run, kb, bound)
    c4 = time.perf_counter()
    timers += (c1 - c0, c2 - c1, c3 - c2, c4 - c3)
    return kb + 1


DIVERGENCE_FACTOR: float = 1.0e6
"""A bridge energy this many times the static bound (:class:`EnergyBound`) is a divergence."""


class EnergyBound:
    """A physical bound on the bridge's energy: the static strain energy of the vehicles present.

    Wheel loads F on the deck store at most ``1/2 F^T C F <= 1/2 (sum |F|)^2 c_max`` of static strain
    energy, with ``C = Phi Omega^-2 Phi^T`` the modal flexibility between load points and ``c_max`` its
    largest diagonal entry over the deck nodes (C is positive semi-definite, so ``|C_ij| <= c_max``);
    ``c_max`` is doubled for loads between nodes (the cubic plate interpolation overshoots its nodal
    values a little).  The largest total static weight on the system so far bounds ``sum |F|``.  A
    dynamic response stays within a moderate factor of this (impact and resonance amplify it by tens,
    not millions), so a bridge energy :data:`DIVERGENCE_FACTOR` times above ``E0 + 1/2 W_max^2
    c_max`` is a numerical divergence.  Unlike a reference taken from the first second, the bound is
    not zero while the bridge is empty, and it grows as vehicles arrive.

    Parameters
    ----------
    modal
        The modal model (vertical shapes at the deck nodes, circular frequencies).
    e0
        Bridge energy at the start [J].
    """

    def __init__(self, modal, e0: float) -> None:
        w = np.asarray(modal.omega, float)
        phi = np.asarray(modal.shapes)[:, 2, :]  # vertical at every deck node, (N, m)
        live = w > 0.0
        self.c_max = 2.0 * float(np.max((phi[:, live] ** 2 / w[live] ** 2).sum(axis=1))) if live.any() else 0.0
        self.e0 = float(e0)
        self.w_max = 1.0e3  # at least 1 kN: an empty bridge still has a non-zero bound
        self._ids = None

    def update(self, integ: CoupledIntegrator) -> None:
        """Take the vehicles now on the system into the largest total static weight."""
        if integ.ids is self._ids:
            return
        self._ids = integ.ids
        w = sum(float(np.sum(integ.types[int(v)].table.static)) for v in integ.vtype.tolist())
        self.w_max = max(self.w_max, w)

    @property
    def bound(self) -> float:
        """The static energy bound [J]: ``E0 + 1/2 W_max^2 c_max``."""
        return self.e0 + 0.5 * self.w_max**2 * self.c_max


def _check_divergence(integ: CoupledIntegrator, res, k: int, kb: int, dt: float, bound: EnergyBound) -> None:
    """Raise :class:`DivergenceError` on a non-finite response or an energy far above the physical bound
    (:class:`EnergyBound`) in the block ``k .. kb``."""
    if not np.isfinite(res.q).all() or not np.isfinite(integ.u).all():
        bad = np.flatnonzero(~np.isfinite(res.q).all(axis=1))
        kk = k + int(bad[0]) if len(bad) else kb
        integ.check_finite(kk, kk * dt)
        raise DivergenceError(f"non-finite bridge response at step {kk}, t = {kk * dt:.6f} s")
    bound.update(integ)
    e = integ.bridge_energy()
    if bound.bound > 0.0 and e > DIVERGENCE_FACTOR * bound.bound:  # (0: modes with no vertical motion bound nothing)
        raise DivergenceError(
            f"bridge energy {e:.4g} J at step {kb}, t = {kb * dt:.4f} s is {e / bound.bound:.3g} times the static "
            f"strain energy bound of the vehicles present ({bound.bound:.4g} J for {bound.w_max / 1e3:.1f} kN)")
