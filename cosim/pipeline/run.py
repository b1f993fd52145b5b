"""``cosim run``: the coupled bridge-traffic simulation of a scenario (report 2.3, Eq. 3), in three stages.

1. setup (:mod:`cosim.pipeline.setup`, :func:`~cosim.pipeline.lockstep.start_coupled`): refuse an
   existing results file, the bridge's modes, the road path and roughness, the traffic source, the
   results file; then the traffic's warm-up, the static equilibrium of the bridge and the vehicles
   present, the recorders;
2. the lockstep loop over the structural steps, one block per traffic step
   (:func:`~cosim.pipeline.lockstep.run_lockstep`);
3. finish: the traffic summary, the deck outputs and fatigue (:mod:`cosim.pipeline.deck`), the run's
   summary attributes, then figures and the HTML report (:func:`finish_run`,
   :func:`write_figures_and_report`); :func:`summary_line` is the line ``cosim run`` prints.

A run that fails or is interrupted keeps what it computed in ``NAME.partial.h5`` (marked incomplete).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np

from cosim.core.errors import ConfigError
from cosim.coupling.kernel import MAX_SET_ITER
from cosim.io import layout as L
from cosim.pipeline.checkpoint import checkpoint_path, open_resume, remove_checkpoint
from cosim.pipeline.lockstep import CoupledRun, run_lockstep, start_coupled
from cosim.pipeline.setup import (
    companion_outputs,
    NO_STRESS_WARNING,
    listed_entry_warning,
    listed_overlap_warning,
    make_source,
    open_results,
    prepare,
    results_attrs,
    results_path,
    stress_computed,
)
from cosim.pipeline.stop import interrupt_in
from cosim.response.recorders import ResponseRecorder
from cosim.scenario.model import Scenario
from cosim.scenario.time_step import time_step_warning

log = logging.getLogger(__name__)


def run_simulation(scenario: Scenario, output: Path | None = None, overwrite: bool = False, progress: bool = True,
                   figures: bool | None = None, report: bool = True, resume: bool = False) -> Path:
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
    resume
        Continue the interrupted run of this scenario from its checkpoint (:mod:`cosim.pipeline.checkpoint`).

    Returns
    -------
    Path
        The results file.

    Raises
    ------
    ResumeError
        ``resume`` and there is nothing to resume (no checkpoint or partial file, a changed scenario,
        a complete run); checked before any long work.
    """
    t_wall = time.perf_counter()
    resumed = None
    if resume:
        if overwrite:
            raise ConfigError("--resume", "overwrite", True, "--resume continues a run; it cannot be combined "
                              "with --overwrite")
        out = Path(output or scenario.run.output)
        resumed = open_resume(scenario, out)
    else:
        out = results_path(scenario, output, overwrite,
                           companion_outputs(Path(output or scenario.run.output),
                                             scenario.output.figures if figures is None else figures, report))
        stale = checkpoint_path(out)
        if stale.exists():  # a checkpoint of an earlier, interrupted run of this file: it is replaced
            stale.unlink()
    inputs = prepare(scenario)
    source = make_source(scenario, inputs.path)  # on the path of the modal model (its bridge length)
    road = inputs.road
    attrs = results_attrs(scenario, "cosim")
    attrs.update(n_modes=inputs.modal.n_modes, roughness_phi0=road.phi0 if road is not None else 0.0,
                 roughness_label=road.label if road is not None else "none")
    writer = open_results(out, scenario, attrs, overwrite)
    run: CoupledRun | None = None
    try:
        run = start_coupled(scenario, inputs, source, writer, progress, resume=resumed)
        if resumed is not None:
            resumed.source.unlink()  # its rows are in the new partial file now (flushed at start_streaming)
        timers = run_lockstep(run, progress)
        summary = finish_run(run, timers, t_wall)
    except BaseException as exc:
        try:  # keep what was computed
            if run is not None:
                run.response.flush()
        finally:
            writer.fail(interrupt_in(exc) or exc)  # an interrupt wrapped by a compiled kernel: the interrupt
            source.close()
        raise
    source.close()
    path_out = writer.finish()
    remove_checkpoint(out)
    _log_summary(scenario, inputs.nodes, run.response, summary)
    write_figures_and_report(scenario, path_out, figures, report)
    return path_out


def finish_run(run: CoupledRun, timers: np.ndarray, t_wall: float) -> dict[str, float]:
    """The finish stage inside the results file: histories flushed, the traffic summary, the run's
    timing and fleet counts, the deck outputs and fatigue.

    Parameters
    ----------
    run
        The run after its loop.
    timers
        (4,) wall time [s] of the loop's parts (:func:`~cosim.pipeline.lockstep.run_lockstep`).
    t_wall
        ``time.perf_counter()`` at the start of the run.

    Returns
    -------
    The summary written as root attributes (plus ``wall`` [s], the wall time up to the loop's end).
    """
    scenario = run.scenario
    run.response.flush()
    run.response.write_extremes(run.writer)
    run.traffic.finish(scenario.run.duration)
    if run.site is not None:
        run.site.finish()
    wall = time.perf_counter() - t_wall
    k0 = 0 if run.resumed is None else run.resumed[0]  # a resumed run: the steps after its checkpoint
    us = timers / max(1, run.clock.n_steps - k0) * 1e6
    summary = {
        "realtime_factor": (run.clock.n_steps - k0) * run.clock.dt / max(wall, 1e-12),
        "us_per_step_traffic": us[0], "us_per_step_contact": us[1], "us_per_step_solve": us[2],
        "us_per_step_recorders": us[3], "vehicles_entered": run.fleet.entered, "vehicles_left": run.fleet.left,
        "steps_with_load": run.stats.steps_with_load,
    }
    summary.update(run.wheel_loads.finish())
    integ = run.integ
    summary.update(contact_states=len(integ.states) - len(integ.types), contact_iterations=int(integ.contact_stats[0]),
                   contact_unsettled=int(integ.contact_stats[1]))
    if summary["contact_unsettled"]:
        log.warning("%d structural steps kept an active set of contacts that had not settled in %d iterations",
                    summary["contact_unsettled"], MAX_SET_ITER)
    if run.inputs.road is not None:  # the footprint lengths of every vehicle type that ran
        run.writer.set_attrs(L.ROAD, footprint_lengths=np.array(sorted(run.integ.contact.used), float))
    if run.correction is not None:  # the residual kernels' share of the recorders
        summary["us_per_step_correction"] = run.correction.seconds / max(1, run.clock.n_steps) * 1e6
    warnings = run_warnings(run)
    for w in warnings:
        log.warning("%s", w)
    if warnings:
        run.writer.set_attrs(L.ROOT, warnings="\n".join(warnings))
    run.writer.set_attrs(L.ROOT, **summary)
    summary["max_damage_per_hour"] = float("nan")
    summary["extreme_emtl"] = float("nan")
    if run.deck is not None:
        run.deck.write(run.writer, scenario.run.duration, summary)
    run.writer.set_attrs(L.ROOT, **summary)
    summary["wall"] = wall
    return summary


def run_warnings(run: CoupledRun) -> list[str]:
    """What a user must know about a finished run: a bridge that carried no vehicle during the recorded
    time (every deck output is then the static state, and the fatigue is zero); an open road that delivered
    clearly less than the inflow asked for; modes of which none is a vertical bending mode; listed vehicles that
    drive through each other or appear on the deck after the start (a step load); a ``run.dt`` too coarse for the
    road's roughness; a static correction asked for on a modal-file bridge, which cannot have one (its outputs are
    modal only)."""
    out = []
    if run.stats.steps_with_load == 0:
        out.append(f"no vehicle was on the bridge during the recorded {run.scenario.run.duration:g} s: the deck "
                   "outputs are the unloaded bridge (check run.warmup, traffic.vehicles enter/position, the flow)")
    t = run.scenario.traffic
    if t.source in ("sumo", "ca") and t.boundary == "open" and t.flow:
        # the inflow asked for against the vehicles counted at the bridge start (Poisson: 3 sigma, and 10 %)
        counted = float(np.sum(run.traffic.stats.crossings))
        expected = t.flow * t.lanes * run.scenario.run.duration / 3600.0
        if expected > 0 and counted < 0.9 * expected and counted < expected - 3.0 * np.sqrt(expected):
            measured = counted / t.lanes / run.scenario.run.duration * 3600.0
            out.append(f"traffic.flow = {t.flow:g} veh/h/lane asked for, {measured:.0f} veh/h/lane reached the bridge "
                       f"({counted:.0f} vehicles against {expected:.0f}): the open road's insertion saturates near "
                       "1800 veh/h/lane; for busy traffic use the ring (traffic.boundary = \"periodic\", a density)")
    kinds = tuple(run.inputs.modal.mode_kind)
    if kinds and "vertical" not in kinds:
        out.append(f"none of the {len(kinds)} modes kept ({', '.join(sorted(set(kinds)))}) is a vertical bending "
                   "mode: the modal deck response to the wheel loads is close to zero (raise bridge.n_modes or "
                   "bridge.max_frequency; `cosim modes` lists the modes)")
    for text in (listed_overlap_warning(run.scenario, run.inputs.path),
                 listed_entry_warning(run.scenario, run.inputs.path), time_step_warning(run.scenario)):
        if text:
            out.append(text)
    b = run.scenario.bridge
    if run.scenario.output.elements and not stress_computed(run.inputs.modal):
        out.append(NO_STRESS_WARNING)
    if b.model == "modal-file" and b.static_correction:
        out.append("bridge.static_correction: a modal-file bridge has no stiffness matrix, so the deck stresses and "
                   "displacements are modal only: the local slab bending under the wheels is missing (on the "
                   "prototype about 13 times less bottom stress; docs/local_stress.md)")
    return out


def write_figures_and_report(scenario: Scenario, path: Path, figures: bool | None, report: bool) -> None:
    """Figures (default ``output.figures``) into ``NAME_figures/`` and the HTML report next to the file."""
    files = None
    if scenario.output.figures if figures is None else figures:
        from cosim.viz.traffic import run_figures

        files = run_figures(path, path.parent / f"{path.stem}_figures")
    if report:
        from cosim.viz.report import write_report

        html = write_report(path, path.parent, figures=files)
        log.info("report: %s", html)


def _log_summary(scenario: Scenario, nodes: np.ndarray, rec: ResponseRecorder, summary: dict[str, float]) -> None:
    """Wall time, node extremes, timings and deck results (log)."""
    log.info("run %s: %.1f s simulated in %.1f s wall (real-time factor %.2f)", scenario.run.name,
             scenario.run.duration, summary["wall"], summary["realtime_factor"])
    for i, n in enumerate(np.asarray(nodes).tolist()):
        v, lat, tor = rec.extreme[i]
        log.info("node %d: extreme vertical %.3e m, lateral %.3e m, torsional %.3e rad", n, v, lat, tor)
    log.info("per step: traffic %.1f us, contact %.1f us, solve %.1f us, recorders %.1f us",
             summary["us_per_step_traffic"], summary["us_per_step_contact"], summary["us_per_step_solve"],
             summary["us_per_step_recorders"])
    if math.isfinite(summary["extreme_emtl"]):
        log.info("extreme EMTL %.4g N, largest hourly damage factor %.4g", summary["extreme_emtl"],
                 summary["max_damage_per_hour"])


def summary_line(path: Path) -> str:
    """The one-line summary of a finished run, from its results file's root attributes.

    ``NAME: D s simulated, wall W s, real-time factor R[; extreme EMTL E kN, largest hourly damage
    factor G][; DLC class d, ...; N lift-offs (A % of wheel time in the air)][; WARNING: ...]`` (wall: up to the end of the loop, ``duration / realtime_factor``).
    """
    from cosim.io.reader import Results

    with Results(path) as res:
        a = res.attrs
        cls, dlc = res.get(L.WL_CLASSES), res.get(L.WL_CLASS_DLC)
    duration, rtf = float(a["duration"]), float(a["realtime_factor"])
    emtl, damage = float(a.get("extreme_emtl", math.nan)), float(a.get("max_damage_per_hour", math.nan))
    deck = ""
    if math.isfinite(emtl):
        deck = f"; extreme EMTL {emtl / 1e3:.1f} kN, largest hourly damage factor {damage:.3g}"
    wheels = ""
    if cls is not None and dlc is not None:
        parts = [f"{c.decode()} {d:.3f}" for c, d in zip(cls, dlc) if math.isfinite(d)]
        if parts:
            wheels = (f"; DLC {', '.join(parts)}; {int(a.get('liftoffs', 0))} lift-offs "
                      f"({100 * float(a.get('air_fraction', 0.0)):.2f} % of wheel time in the air)")
    warn = "".join(f"; WARNING: {w}" for w in str(a.get("warnings", "")).splitlines() if w)
    return (f"{a['name']}: {duration:g} s simulated, wall {duration / max(rtf, 1e-300):.1f} s, "
            f"real-time factor {rtf:.2f}{deck}{wheels}{warn}")
