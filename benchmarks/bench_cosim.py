"""Cost of the coupled simulation (issue 6): the prototype under busy three-lane traffic.

Runs ``scenarios/prototype.toml`` (30 modes, 1824-node deck, 33 veh/km/lane on the
223.7 m ring, dt = 0.002 s) for ``--seconds`` of coupled simulation, once with SUMO
traffic and once with the cellular automaton, through :func:`cosim.simulation.run_simulation`
(recorders included), and prints for each run:

* wall time and real-time factor (simulated seconds per wall second), end to end: from the
  call of ``run_simulation`` (modes loaded, SUMO started, 120 s traffic warm-up) to the closed
  results file;
* microseconds per structural step split into traffic / contact / solve / recorders
  (the ``us_per_step_*`` attributes ``run_simulation`` writes in the results file root):
  traffic = stepping the source, its frame at the first step of each block and the fleet sync;
  contact = the vehicle positions of the block's other steps (the source's fast path); solve =
  the block of Newmark steps, which includes contact geometry, roughness and shape functions;
  recorders = everything that stores results;
* the backend (``COSIM_BACKEND``, :mod:`cosim.numerics`), peak memory (``ru_maxrss``) and the resident memory at one third of
  the run and at its end (sampled by a background thread), to show that memory does not grow
  with the duration.

The run is on one core: the BLAS of the deck envelopes runs single-threaded (``OPENBLAS_NUM_THREADS=1``,
set here unless the caller sets it; a second BLAS thread only competes with the other processes of a
shared machine for the small products of a block, and their bits do not depend on it).

Usage: python benchmarks/bench_cosim.py [--seconds 300] [--only sumo|ca] [--deck on|off|both]
[--correction on|off] [--set section.key=value ...]

``--deck off`` stores the outputs of issue 6 (modal coordinates, selected nodes, points and
elements, contact forces, traffic); ``on`` adds the deck-wide envelopes, EMTL and fatigue of
issue 7; ``both`` (default) runs each.  Results go to a temporary folder.  ``COSIM_CACHE_DIR``
is left as it is (unset: the modal solve cached under ``~/.cache/cosim/modes`` is reused); the
first run after installing also compiles the numba kernels (about 20 s, once).  The last lines
are ``realtime_factor_all_outputs=`` (SUMO, deck on) and ``realtime_factor=<simulated seconds
per wall second>`` of the SUMO run with the issue-6 outputs (the target figure, >= 20).
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core (module docstring); before numpy loads OpenBLAS



def _cpu_name() -> str:
    """The processor's model name (``/proc/cpuinfo``; the platform's name elsewhere)."""
    import platform

    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()

def _rss_mb() -> float:
    """Resident set size of this process [MiB]."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class MemorySampler(threading.Thread):
    """Samples the resident memory every ``every`` seconds into ``samples`` ((wall time, MiB) pairs)."""

    def __init__(self, every: float = 0.25) -> None:
        super().__init__(daemon=True)
        self.every = every
        self.samples: list[tuple[float, float]] = []
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.is_set():
            self.samples.append((time.perf_counter(), _rss_mb()))
            self._stop_event.wait(self.every)

    def stop(self) -> None:
        self._stop_event.set()
        self.join()

    def at(self, t: float) -> float:
        """Memory at the sample nearest wall time ``t``."""
        return min(self.samples, key=lambda s: abs(s[0] - t))[1]


def bench(source: str, seconds: float, out_dir: Path, deck: bool = True, correction: bool = True,
          overrides: tuple[str, ...] = ()) -> dict[str, float]:
    import h5py

    from cosim.scenario.loading import loads_scenario
    from cosim.pipeline.run import run_simulation

    path = ROOT / "scenarios" / "prototype.toml"
    text = path.read_text()
    text = text.replace("duration = 60.0", f"duration = {seconds}")
    if source == "ca":
        text = text.replace('source = "sumo"', 'source = "ca"').replace("step = 0.1 ", "step = 1.0 ")
    sc = loads_scenario(text, path, [f"output.deck={'true' if deck else 'false'}",
                                     f"bridge.static_correction={'true' if correction else 'false'}",
                                     *overrides])
    assert sc.run.duration == seconds and sc.traffic.source == source, "prototype.toml changed: update the benchmark"
    out = out_dir / f"bench-{source}-{'deck' if deck else 'selected'}-{'corr' if correction else 'modal'}.h5"
    mem = MemorySampler()
    mem.start()
    t0 = time.perf_counter()
    run_simulation(sc, out, overwrite=True, progress=False, figures=False, report=False)
    t1 = time.perf_counter()
    mem.stop()
    with h5py.File(out, "r") as f:
        a = dict(f.attrs)
    n_steps = int(round(seconds / sc.run.dt))
    us = {k: float(a[f"us_per_step_{k}"]) for k in ("traffic", "contact", "solve", "recorders")}
    us_corr = float(a.get("us_per_step_correction", 0.0))
    wall = t1 - t0
    loop_us = sum(us.values())
    label = "all outputs (deck envelopes, EMTL, fatigue)" if deck else "selected histories only (output.deck = false)"
    label += ", static correction " + ("on" if correction else "off")
    if overrides:
        label += ", " + " ".join(f"--set {o}" for o in overrides)
    rt = seconds / wall
    print(f"{source}, {label}: {seconds:g} s simulated ({n_steps} steps of {sc.run.dt:g} s, warm-up {sc.run.warmup:g} s), "
          f"wall {wall:.1f} s, real-time factor {rt:.2f} end to end "
          f"({float(a['realtime_factor']):.2f} as the run reports it, before the file is closed)")
    print(f"  per step [us]: traffic {us['traffic']:.1f}, contact {us['contact']:.1f}, solve {us['solve']:.1f}, "
          f"recorders {us['recorders']:.1f} (of which static correction kernels {us_corr:.1f}); loop total {loop_us:.1f} "
          f"(= real-time factor {sc.run.dt / (loop_us * 1e-6):.1f} for the loop alone)")
    print(f"  vehicles entered {int(a.get('vehicles_entered', 0))}, left {int(a.get('vehicles_left', 0))}; "
          f"results file {out.stat().st_size / 2**20:.1f} MiB")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    third = mem.at(t0 + (t1 - t0) / 3.0)
    end = mem.samples[-1][1]
    print(f"  memory [MiB]: at 1/3 of the run {third:.0f}, at the end {end:.0f} ({end - third:+.0f}), "
          f"peak of the process {peak:.0f}")
    return {"realtime_factor": rt, "wall": wall, **us}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=300.0, help="coupled simulated seconds per run")
    ap.add_argument("--only", choices=("sumo", "ca"), default=None, help="run one traffic source only")
    ap.add_argument("--deck", choices=("on", "off", "both"), default="both",
                    help="deck-wide outputs (envelopes, EMTL, fatigue): on, off or both (default)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the results files in this folder")
    ap.add_argument("--correction", choices=("on", "off"), default="on",
                    help="bridge.static_correction (default on, the scenario default)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="scenario override (repeatable), e.g. --set road.roughness=poor")
    args = ap.parse_args()
    from cosim import numerics

    print(f"backend: {numerics.check_backend()}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"machine: {_cpu_name()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} "
          "(figures compare only on the same machine)")
    with tempfile.TemporaryDirectory(prefix="cosim-bench-") as tmp:
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            tmp = str(args.keep)
        res = {}
        decks = {"on": (True,), "off": (False,), "both": (False, True)}[args.deck]
        for deck in decks:
            for source in ("sumo", "ca"):
                if args.only in (None, source):
                    try:
                        res[(source, deck)] = bench(source, args.seconds, Path(tmp), deck, args.correction == "on",
                                                         tuple(args.overrides))
                    except Exception as exc:  # report and go on with the other source
                        print(f"{source}: FAILED: {type(exc).__name__}: {exc}")
    if ("sumo", True) in res:
        print(f"realtime_factor_all_outputs={res[('sumo', True)]['realtime_factor']:.3f}")
    if ("sumo", False) in res:  # the issue-6 outputs: the target figure
        print(f"realtime_factor={res[('sumo', False)]['realtime_factor']:.3f}")
    elif ("sumo", True) in res:
        print(f"realtime_factor={res[('sumo', True)]['realtime_factor']:.3f}")


if __name__ == "__main__":
    main()
