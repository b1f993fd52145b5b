"""Checkpoints of a coupled run and ``cosim run --resume`` (issue 16).

A checkpoint ``NAME.checkpoint.npz`` next to the results file ``NAME.h5`` holds, as plain numpy
arrays and scalars (loaded with ``allow_pickle=False``: data only, no code):

* the structural step ``k`` of the end of the block it was taken after, and its time ``k dt`` [s];
* the row count of every growing dataset of the results file at that step (the file was flushed
  and fsynced just before, so these rows are on disk);
* a hash of the effective scenario and of its input files' contents (:func:`scenario_hash`; a resume of
  another scenario, or after an edit of a data file it reads, is refused);
* the state of every stateful part of the loop (:func:`run_state`): the traffic source (the CA's
  lattice and random generator; the listed vehicles' clock; SUMO: see below), the fleet and the
  coupled integrator (modal ``q, qd, qdd``, every vehicle's DOFs, velocities, accelerations, contact
  state and wheel-load accumulators, the vehicle types and lifted-contact states in the order they
  were built), the traffic recorder (entry and exit times, statistics, the last frame), the response
  recorder (previous step, buffered samples, extremes), the output sampler's phase, the deck
  envelope (buffered steps, running extremes and their times, buffered contacts), the EMTL
  accumulator and its counters (envelope, rainflow stacks, Miner sums, histograms), the wheel-load
  sums, the loaded-step count and the divergence bound (:class:`~cosim.pipeline.lockstep.EnergyBound`).
  Timers restart.  The road profile is built once from the seed before the run and no random stream
  is drawn from during the loop except the CA's, which is saved.

The format is ``.npz`` rather than HDF5: it is numpy's own container of plain arrays (no pickling with
``allow_pickle=False``), it is written in one call into a temporary file that replaces the old
checkpoint atomically (``os.replace``), and it needs no second HDF5 file open next to the streaming
(SWMR) results file.

Checkpoints are written every ``run.checkpoint_every`` simulated seconds, at the end of the first
block (traffic step) that reaches the next multiple, right after a flush of the results file; the
checkpoint is removed when the run completes.  Writing one changes no bit of the results.

Resume (:func:`open_resume`, :func:`cosim.pipeline.run.run_simulation` with ``resume=True``): the
interrupted run's ``NAME.partial.h5`` is renamed ``NAME.resume-source.h5``; the setup runs again
(the same datasets, attributes, warm-up and first sample, into a new partial file); every growing
dataset is then replaced by the first checkpointed rows of the source file, every state is restored,
and the loop continues from step ``k + 1``.  The finished file equals the uninterrupted run's, dataset
by dataset and attribute by attribute, except the timing attributes (tests/test_resume.py).

SUMO: SUMO's own saved state (``simulation.saveState``) does not restore every driver variable to the
bit: SUMO 1.28 writes the acceleration a Krauss driver holds over ``sigmaStep`` (``traffic.sumo.sigma_step``,
default 1 s) with six significant digits whatever ``--save-state.precision`` says
(``MSCFModel_Krauss::VehicleVariables::saveState`` formats it with a default ``std::ostringstream``), so a
run resumed from it drove on with speeds off by about 1e-7 m/s from the first step after the checkpoint
(measured; it was exact only where the checkpoint fell on a whole second).  The SUMO source therefore
saves only its bookkeeping and last frames, and on resume replays SUMO from its start (the same network,
demand and seed; the loop only reads from SUMO) to the checkpoint's traffic step, then checks that the
replayed frame equals the saved one to the bit (:meth:`cosim.traffic.sumo.SumoTraffic.set_state`; a
mismatch, e.g. another SUMO version, refuses the resume).  The replay costs SUMO's own time, about 3 s
per simulated hour (measured: the prototype ring 3.2 s, the example site's morning hour 1.1 s).  Site
traffic (a SUMO source) is resumed the same way.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.core import state as _state
from cosim.core.errors import ResumeError
from cosim.scenario.model import Scenario

log = logging.getLogger(__name__)

VERSION = 2
"""Version of the checkpoint's content (a checkpoint of another version is refused).  2: the SUMO source
replayed instead of restored from SUMO's state file, and the exact per-step extremes of the selected outputs."""

after_write: Callable[[Path, int], None] | None = None
"""Test hook: called with (checkpoint path, step) after every checkpoint written (a test stops a run here)."""


def checkpoint_path(results: Path) -> Path:
    """``NAME.checkpoint.npz`` next to the results file ``NAME.h5``."""
    results = Path(results)
    return results.with_name(f"{results.name.removesuffix('.h5')}.checkpoint.npz")


def remove_checkpoint(results: Path) -> None:
    """Remove the checkpoint of a results file (and the SUMO state file next to it), if any."""
    ck = checkpoint_path(results)
    for f in [ck, *sumo_state_files(ck)]:  # SUMO state files: left by checkpoints of earlier versions
        if f.exists():
            f.unlink()


def sumo_state_files(checkpoint: Path) -> list[Path]:
    """``NAME.checkpoint.sumo.K.xml``: SUMO's saved states next to the checkpoint ``NAME.checkpoint.npz``."""
    checkpoint = Path(checkpoint)
    return sorted(checkpoint.parent.glob(f"{checkpoint.name.removesuffix('.npz')}.sumo.*.xml"))


def source_path(results: Path) -> Path:
    """``NAME.resume-source.h5``: the interrupted run's partial file while a resume copies from it."""
    results = Path(results)
    return results.with_name(f"{results.name.removesuffix('.h5')}.resume-source.h5")


def _hashed(scenario: Scenario) -> Scenario:
    """The scenario without the keys that change no result (``run.checkpoint_every``, ``output.flush_interval``)."""
    return dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, checkpoint_every=0.0),
                               output=dataclasses.replace(scenario.output, flush_interval=1.0))


def scenario_hash(scenario: Scenario) -> str:
    """SHA-256 of the effective scenario (its TOML form) without the keys that change no result
    (``run.checkpoint_every``, ``output.flush_interval``), with the contents of its input files (site data, a
    road profile, a modal file: :func:`cosim.scenario.inputs.content_digest`)."""
    from cosim.scenario.inputs import content_digest

    return content_digest(_hashed(scenario))


def scenario_identity(scenario: Scenario) -> dict[str, Any]:
    """What :func:`scenario_hash` digests, kept in a checkpoint so that a refused resume can name what changed:
    ``{"toml": the effective scenario, "files": {key: SHA-256 of the input file}}``."""
    from cosim.scenario.inputs import file_digest, input_files

    sc = _hashed(scenario)
    return {"toml": sc.to_toml(), "files": {key: file_digest(path) for key, path in input_files(sc)}}


def _flat(table: dict, prefix: str = "") -> dict[str, Any]:
    """``{"section.key": value}`` of a TOML table; arrays of tables as ``key[i].sub``."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                out.update(_flat(x, f"{prefix}{k}[{i}]."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def what_changed(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The scenario keys and input files that differ between two :func:`scenario_identity` values (as
    ``"run.duration = 60.0, now 30.0"``, ``"road.profile: the file's contents"``); empty when unknown."""
    import tomllib

    if not old or "toml" not in old:
        return []
    try:
        a, b = _flat(tomllib.loads(old["toml"])), _flat(tomllib.loads(new["toml"]))
    except tomllib.TOMLDecodeError:
        return []
    out = []
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            was = repr(a[key]) if key in a else "(not set)"
            now = repr(b[key]) if key in b else "(not set)"
            out.append(f"{key} = {was}, now {now}")
    fa, fb = old.get("files", {}), new.get("files", {})
    for key in sorted(set(fa) | set(fb)):
        if fa.get(key) != fb.get(key):
            out.append(f"{key}: the file's contents" if key in fa and key in fb else f"{key}: the file")
    return out


# -- the state of a run -----------------------------------------------------------------------------

def run_state(run: Any, bound: Any) -> _state.State:
    """The state of every stateful part of a :class:`~cosim.pipeline.lockstep.CoupledRun` (module docstring)."""
    st: _state.State = {}
    st.update(_state.nest("source", run.source.get_state()))
    st.update(_state.nest("fleet", run.fleet.get_state()))
    st.update(_state.nest("traffic", run.traffic.get_state()))
    st.update(_state.nest("response", run.response.get_state()))
    st.update(_state.nest("sampler", run.sampler.get_state()))
    st.update(_state.nest("wheel_loads", run.wheel_loads.get_state()))
    if run.deck is not None:
        st.update(_state.nest("deck", run.deck.get_state()))
    st["stats/steps_with_load"] = run.stats.steps_with_load
    st["bound/e0"], st["bound/w_max"] = bound.e0, bound.w_max
    return st


def restore_run(run: Any, st: _state.State) -> tuple[float, float]:
    """Put a run (after its setup) into the state :func:`run_state` saved; returns the divergence bound's
    ``(e0, w_max)``."""
    run.source.set_state(_state.part("source", st))
    run.fleet.set_state(_state.part("fleet", st))
    run.traffic.set_state(_state.part("traffic", st))
    run.response.set_state(_state.part("response", st))
    run.sampler.set_state(_state.part("sampler", st))
    run.wheel_loads.set_state(_state.part("wheel_loads", st))
    if run.deck is not None:
        run.deck.set_state(_state.part("deck", st))
    run.stats.steps_with_load = int(st["stats/steps_with_load"])
    return float(st["bound/e0"]), float(st["bound/w_max"])


# -- the file ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint as read back (:func:`read_checkpoint`).

    Attributes
    ----------
    step
        Structural step the state is at (the end of a block).
    time
        ``step * dt`` [s] (from the start of recording).
    scenario_hash
        :func:`scenario_hash` of the run's scenario.
    rows
        Rows of every growing dataset of the results file, by path.
    state
        The run's state (:func:`run_state`).
    identity
        :func:`scenario_identity` of the run's scenario (empty in a checkpoint that does not hold it).
    """

    step: int
    time: float
    scenario_hash: str
    rows: dict[str, int]
    state: _state.State
    identity: dict[str, Any] = dataclasses.field(default_factory=dict)


def write_checkpoint(path: Path, step: int, time: float, digest: str, rows: dict[str, int],
                     state: _state.State, identity: dict[str, Any] | None = None) -> None:
    """Write a checkpoint atomically: into ``path.tmp``, fsynced, then renamed over ``path``
    (``identity``: :func:`scenario_identity`, to name what changed when a resume is refused)."""
    arrays: dict[str, np.ndarray] = {}
    none = []
    for k, v in state.items():
        if v is None:
            none.append(k)
        else:
            arrays[f"s/{k}"] = np.asarray(v)
    meta = {"version": VERSION, "step": int(step), "time": float(time), "scenario_hash": digest,
            "rows": {k: int(n) for k, n in rows.items()}, "none": none, "identity": identity or {}}
    arrays["meta"] = np.array(json.dumps(meta))
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_checkpoint(path: Path) -> Checkpoint:
    """Read a checkpoint (:func:`write_checkpoint`); scalars come back as Python scalars.

    Raises
    ------
    ResumeError
        Unreadable, or of another :data:`VERSION`.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"][()]))
            state: _state.State = {}
            for name in z.files:
                if name.startswith("s/"):
                    a = z[name]
                    state[name[2:]] = a.item() if a.ndim == 0 else a
    except (OSError, ValueError, KeyError) as exc:
        raise ResumeError(f"cannot read the checkpoint {path}: {exc}") from None
    if meta.get("version") != VERSION:
        raise ResumeError(f"{path} is a checkpoint of version {meta.get('version')}, this cosim reads {VERSION}")
    for k in meta["none"]:
        state[k] = None
    return Checkpoint(int(meta["step"]), float(meta["time"]), str(meta["scenario_hash"]),
                      {k: int(n) for k, n in meta["rows"].items()}, state, dict(meta.get("identity", {})))


class Checkpointer:
    """Writes the checkpoints of a run every ``every`` [s] of simulated time.

    Parameters
    ----------
    path
        The checkpoint file.
    every
        Simulated time between checkpoints [s] (> 0).
    dt
        Structural step [s].
    digest
        :func:`scenario_hash` of the run's scenario.
    start
        The step the loop starts after (0, or the step of the checkpoint resumed from).
    identity
        :func:`scenario_identity` of the run's scenario (stored with every checkpoint).
    """

    def __init__(self, path: Path, every: float, dt: float, digest: str, start: int = 0,
                 identity: dict[str, Any] | None = None) -> None:
        self.path = Path(path)
        self.every_steps = max(1, round(every / dt))
        self.dt = dt
        self.digest = digest
        self.identity = identity or {}
        self.next = (start // self.every_steps + 1) * self.every_steps
        self.written = 0
        self.last: int | None = None

    def due(self, kb: int) -> bool:
        """A checkpoint is due after a block ending at step ``kb``."""
        return kb >= self.next

    def write(self, run: Any, kb: int, bound: Any) -> None:
        """Flush the results file, then write the checkpoint of the state after step ``kb``."""
        run.writer.flush()
        state = run_state(run, bound)
        write_checkpoint(self.path, kb, kb * self.dt, self.digest, run.writer.rows(), state, self.identity)
        self.written += 1
        self.last = kb
        while self.next <= kb:
            self.next += self.every_steps
        log.debug("checkpoint at step %d (t = %.3f s): %s", kb, kb * self.dt, self.path)
        if after_write is not None:
            after_write(self.path, kb)


# -- resume ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Resume:
    """What a resume starts from (:func:`open_resume`).

    Attributes
    ----------
    checkpoint
        The checkpoint.
    source
        The interrupted run's results file (renamed ``NAME.resume-source.h5``).
    path
        The checkpoint file.
    """

    checkpoint: Checkpoint
    source: Path
    path: Path


def open_resume(scenario: Scenario, out: Path) -> Resume:
    """Find and check what a resume of ``out`` needs, before any long work.

    The interrupted run's ``NAME.partial.h5`` is renamed ``NAME.resume-source.h5`` (a source left by a
    resume that was itself interrupted during its setup is used as it is).

    Raises
    ------
    ResumeError
        The run is complete (``out`` exists), there is no checkpoint, no partial results file, or the
        checkpoint is of another scenario.
    """
    from cosim.io.writer import partial_path

    out = Path(out)
    ck = checkpoint_path(out)
    if out.exists():
        raise ResumeError(f"{out} exists: the run is complete, there is nothing to resume")
    if not ck.exists():
        raise ResumeError(f"no checkpoint {ck} to resume from (was run.checkpoint_every 0, or did the run "
                          "stop before its first checkpoint?)")
    cp = read_checkpoint(ck)
    digest = scenario_hash(scenario)
    if cp.scenario_hash != digest:
        changed = what_changed(cp.identity, scenario_identity(scenario))
        what = ("changed: " + "; ".join(changed)) if changed else (f"hash {cp.scenario_hash[:12]}, now {digest[:12]}")
        raise ResumeError(f"the scenario or one of its input files is not the one checkpointed in {ck} ({what}): "
                          "resume with the same scenario file, --set overrides and data files, or start again "
                          "with --overwrite")
    src = source_path(out)
    part = partial_path(out)
    if not src.exists():
        if not part.exists():
            raise ResumeError(f"the partial results file {part} of the interrupted run is missing")
        os.replace(part, src)
    return Resume(cp, src, ck)
