"""The traffic-only run behind ``cosim traffic``: warm-up, record, figures.

The same stages as ``cosim run`` without the bridge (:mod:`cosim.pipeline.setup`): the results file,
the source's reset and warm-up, one :class:`~cosim.response.traffic.TrafficRecorder` record of
:attr:`TrafficSource.current` per traffic step, and the same traffic summary at the end.
"""

from __future__ import annotations

import logging
from pathlib import Path

from tqdm import tqdm

from cosim.pipeline.setup import (
    check_ring,
    companion_outputs,
    make_source,
    open_results,
    results_attrs,
    results_path,
    start_traffic,
    warmup_steps,
)
from cosim.pipeline.site import site_outputs
from cosim.response.traffic import TrafficRecorder
from cosim.scenario.model import Scenario

log = logging.getLogger(__name__)

"""Traffic steps between flushes of the results file."""


def run_traffic(scenario: Scenario, output: Path | None = None, overwrite: bool = False,
                progress: bool = True, figures: bool | None = None) -> Path:
    """Run the scenario's traffic alone for ``run.warmup + run.duration`` and write the results file.

    Parameters
    ----------
    scenario
        The validated scenario.
    output
        Results file (default ``run.output``).
    overwrite
        Replace an existing results file.
    progress
        Show a tqdm progress bar.
    figures
        Write the space-time and vehicles-on-bridge figures next to the file
        (default ``output.figures``).

    Returns
    -------
    Path
        The results file written.
    """
    want_figures = scenario.output.figures if figures is None else figures
    out = results_path(scenario, output, overwrite,
                       companion_outputs(Path(output or scenario.run.output), want_figures, False))
    n_warm = warmup_steps(scenario)
    n_rec = round(scenario.run.duration / scenario.traffic.step)
    check_ring(scenario)  # a lane that cannot hold its vehicles: refused before the results file is created
    writer = open_results(out, scenario, results_attrs(scenario, "traffic"), overwrite)
    source = make_source(scenario)
    try:
        bar = tqdm(total=n_warm + n_rec, desc="traffic", unit="step", disable=not progress, leave=False)
        start_traffic(source, n_warm, bar=bar)
        recorder = TrafficRecorder(writer, source, t0=source.time, trajectories=scenario.output.trajectories)
        site = site_outputs(writer, source)  # site traffic: the fit tables (created before streaming)
        recorder.record(source.current)
        writer.start_streaming(scenario.output.flush_interval)  # from here a kill loses one flush interval at most
        for _ in range(n_rec):
            source.step()
            recorder.record(source.current)
            bar.update()
            writer.tick()
        bar.close()
        recorder.finish(scenario.run.duration)
        if site is not None:
            site.finish()
    except BaseException as exc:
        writer.fail(exc)
        raise
    finally:
        source.close()
    path = writer.finish()
    if want_figures:
        from cosim.viz.traffic import traffic_figures

        traffic_figures(path, path.parent / f"{path.stem}_figures")
    return path
