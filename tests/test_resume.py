"""Checkpoint and resume (issue 16): an interrupted run resumed from its checkpoint gives the results file
of the uninterrupted run, bit for bit.

The reference is the uninterrupted run of the same scenario; every dataset and every attribute of the two
results files must be equal (NaN equal to NaN), except the wall-clock attributes.  The interruptions: an
in-process stop raised from the checkpoint hook (fast) and a ``cosim run`` subprocess killed with SIGKILL
once its first checkpoint is on disk.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import site_beam_text

from cosim.cli.main import main
from cosim.core.errors import ConfigError, ResumeError
from cosim.io.reader import Results, file_datasets, same_values
from cosim.io.writer import partial_path
from cosim.pipeline import checkpoint as ckp
from cosim.pipeline.run import run_simulation
from cosim.scenario.loading import load_scenario, loads_scenario

ROOT = Path(__file__).resolve().parents[1]

VOLATILE = {"created", "wall_time_s", "realtime_factor", "us_per_step_traffic", "us_per_step_contact",
            "us_per_step_solve", "us_per_step_recorders", "us_per_step_correction"}

CA = """
format_version = 1
[run]
name = "ca-resume"
duration = {duration}
warmup = 10.0
dt = 0.002
seed = 3
checkpoint_every = {every}
output = "{out}"
[bridge]
model = "beam"
spans = [22.1, 29.5, 22.1]
n_modes = 8
[road]
roughness = "good"
[traffic]
source = "ca"
lanes = 2
density = 30.0
step = 1.0
[output]
rate = 100.0
figures = false
flush_interval = 0.2
"""

LISTED = """
format_version = 1
[run]
name = "listed-resume"
duration = 8.0
warmup = 0.0
dt = 0.002
seed = 5
checkpoint_every = {every}
output = "{out}"
[bridge]
model = "beam"
spans = [22.1, 29.5, 22.1]
n_modes = 10
[road]
roughness = "poor"
approach_length = 40.0
[traffic]
source = "listed"
lanes = 1
step = 0.1
[[traffic.vehicles]]
model = "heavy_truck"
speed = 22.0
enter = 0.0
position = -30.0
[[traffic.vehicles]]
model = "car"
speed = 30.0
enter = 1.5
position = -30.0
[[traffic.vehicles]]
model = "light_truck"
speed = 25.0
enter = 3.3
position = -20.0
[output]
rate = 200.0
figures = false
"""


def differences(fa: Path, fb: Path, ignore: set[str] = frozenset()) -> list[str]:
    """Datasets and attributes (outside :data:`VOLATILE` and ``ignore``) that differ between two files."""
    bad: list[str] = []
    with h5py.File(fa, "r") as A, h5py.File(fb, "r") as B:
        da, db = file_datasets(A), file_datasets(B)
        bad += [f"only in one: {k}" for k in sorted(set(da) ^ set(db))]
        bad += [k for k in sorted(set(da) & set(db)) if not same_values(da[k][()], db[k][()])]
        for k in ["/"] + sorted(set(da) & set(db)):
            oa, ob = A[k], B[k]
            for key in sorted((set(oa.attrs) | set(ob.attrs)) - VOLATILE - set(ignore)):
                if key not in oa.attrs or key not in ob.attrs:
                    bad.append(f"{k}@{key} in one file only")
                elif not same_values(oa.attrs[key], ob.attrs[key]):
                    bad.append(f"{k}@{key}")
        n = len(da)
    assert n > 20, "the comparison must cover the results datasets"
    return bad


def _scenario(tmp_path: Path, text: str, name: str, every: float, duration: float = 20.0):
    out = tmp_path / f"{name}.h5"
    toml = tmp_path / f"{name}.toml"
    toml.write_text(text.format(out=out.as_posix(), every=every, duration=duration))
    return load_scenario(toml), out, toml


class _Stop(Exception):
    pass


def _interrupted(sc, out: Path, after: int, monkeypatch) -> int:
    """Run ``sc`` and stop it (an exception) right after its ``after``-th checkpoint; the step it stopped at."""
    seen: list[int] = []

    def hook(path: Path, step: int) -> None:
        seen.append(step)
        assert path == ckp.checkpoint_path(out) and path.exists()
        if len(seen) == after:
            raise _Stop(step)

    monkeypatch.setattr(ckp, "after_write", hook)
    with pytest.raises(_Stop):
        run_simulation(sc, out, progress=False, figures=False, report=False)
    monkeypatch.setattr(ckp, "after_write", None)
    return seen[-1]


def _run(sc, out: Path, **kw) -> Path:
    return run_simulation(sc, out, progress=False, figures=False, report=False, **kw)


@pytest.mark.e2e
def test_ca_resumed_equals_uninterrupted_and_checkpoints_change_nothing(tmp_path, monkeypatch) -> None:
    sc, ref, _ = _scenario(tmp_path, CA, "ref", every=5.0)
    _run(sc, ref)
    assert not ckp.checkpoint_path(ref).exists(), "the checkpoint is removed when the run completes"
    sc0, none, _ = _scenario(tmp_path, CA, "none", every=0.0)
    _run(sc0, none)
    assert differences(ref, none, ignore={"scenario"}) == []  # checkpointing changes no bit of the results
    with Results(ref) as a, Results(none) as b:
        assert a.scenario.replace("checkpoint_every = 5.0", "checkpoint_every = 0.0").replace(
            "ref.h5", "none.h5") == b.scenario

    out = tmp_path / "int.h5"
    step = _interrupted(sc, out, after=2, monkeypatch=monkeypatch)
    assert step == 5000  # 10 s at dt = 2 ms: the second checkpoint
    assert partial_path(out).exists() and not out.exists()
    cp = ckp.read_checkpoint(ckp.checkpoint_path(out))
    # samples 0 .. 10 s at 100 Hz: on disk, or in the recorder's buffer (in the checkpoint)
    assert cp.step == step and cp.rows["time"] + cp.state["response/_nbuf"] == 10 * 100 + 1
    with Results(partial_path(out)) as r:
        assert r.status == "failed" and len(r.get("time")) >= cp.rows["time"]
    _run(sc, out, resume=True)
    assert differences(ref, out) == []
    assert not ckp.checkpoint_path(out).exists() and not partial_path(out).exists()
    assert not ckp.source_path(out).exists()


@pytest.mark.e2e
def test_listed_resumed_equals_uninterrupted(tmp_path, monkeypatch) -> None:
    """Vehicles entering and leaving on both sides of the checkpoints, a rough road, contact states."""
    sc, ref, _ = _scenario(tmp_path, LISTED, "ref", every=1.0)
    _run(sc, ref)
    for after in (1, 3, 6):  # before any vehicle left, while one is on, after the first left
        out = tmp_path / f"int{after}.h5"
        step = _interrupted(sc, out, after=after, monkeypatch=monkeypatch)
        assert step == 500 * after
        _run(sc, out, resume=True)
        assert differences(ref, out) == [], after
    with Results(ref) as r:
        assert int(r.attrs["vehicles_entered"]) == 3 and int(r.attrs["vehicles_left"]) >= 1


@pytest.mark.e2e
@pytest.mark.parametrize("traffic", ["ca", pytest.param("site", marks=pytest.mark.sumo)])
def test_a_run_killed_with_sigkill_resumes_to_the_same_file(tmp_path, traffic: str) -> None:
    """``cosim run`` in a subprocess, SIGKILL once its first checkpoint is on disk, ``cosim run --resume`` in
    another process: CA traffic, and site traffic (whose WIM-record vehicle types must have the same keys in
    every process: they were the models' memory addresses once, and a resume after a kill was refused)."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    # site: the 7-axle WIM record of 10:08:16.77 is on the path at the first checkpoint (10 s)
    text = CA if traffic == "ca" else site_beam_text(
        60.0, "replay", "10:08:10", 'checkpoint_every = {every}\noutput = "{out}"\n', "flush_interval = 0.2\n")
    every = 3.0 if traffic == "ca" else 10.0
    sc, ref, _ = _scenario(tmp_path / "a", text, "run", every=every, duration=60.0)
    _run(sc, ref)
    sc, out, toml = _scenario(tmp_path / "b", text, "run", every=every, duration=60.0)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "-q", "run", str(toml), "--no-report"], env=env,
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ck = ckp.checkpoint_path(out)
    t_end = time.monotonic() + 120
    while not ck.exists() and proc.poll() is None and time.monotonic() < t_end:
        time.sleep(0.01)
    assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read()}"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists() and partial_path(out).exists()
    cp = ckp.read_checkpoint(ck)
    assert 0 < cp.step < 30000
    with Results(partial_path(out)) as r:
        assert r.status == "killed"
    if traffic == "site":  # a WIM-record model among the vehicle types of the checkpoint
        assert any(k.startswith("model.wim_") for k in json.loads(str(cp.state["fleet/integ/type_keys"])))
    assert main(["-q", "run", str(toml), "--resume", "--no-report"]) == 0
    assert differences(ref, out, ignore={"scenario"}) == []
    with Results(ref) as a, Results(out) as b:  # the same scenario but for the folder of run.output
        assert a.scenario.replace(ref.parent.as_posix(), out.parent.as_posix()) == b.scenario


@pytest.mark.e2e
def test_resume_refuses_what_it_cannot_resume(tmp_path, monkeypatch, capsys) -> None:
    sc, out, toml = _scenario(tmp_path, LISTED, "run", every=2.0)
    with pytest.raises(ResumeError, match="no checkpoint"):
        _run(sc, out, resume=True)
    _interrupted(sc, out, after=1, monkeypatch=monkeypatch)
    changed = loads_scenario(sc.text.replace("speed = 30.0", "speed = 31.0"), toml)
    with pytest.raises(ResumeError, match="not the one checkpointed") as refused:
        _run(changed, out, resume=True)
    assert "speed = 30.0, now 31.0" in str(refused.value)  # the refusal names what changed
    assert main(["-q", "run", str(toml), "--resume", "--overwrite"]) == 2
    assert "--resume" in capsys.readouterr().err
    part = partial_path(out)
    os.replace(part, tmp_path / "elsewhere.h5")
    with pytest.raises(ResumeError, match="partial results file .* is missing"):
        _run(sc, out, resume=True)
    os.replace(tmp_path / "elsewhere.h5", part)
    _run(sc, out, resume=True)  # the partial file back: it resumes
    with pytest.raises(ResumeError, match="the run is complete"):
        _run(sc, out, resume=True)
    assert main(["-q", "run", str(toml), "--resume"]) == 2  # nothing to resume: bad input, not a failed run
    assert "the run is complete" in capsys.readouterr().err


def test_checkpoint_every_is_validated(tmp_path) -> None:
    with pytest.raises(ConfigError) as exc:
        loads_scenario("[run]\ncheckpoint_every = -5.0\n", tmp_path / "bad.toml")
    assert exc.value.key == "run.checkpoint_every" and exc.value.value == -5.0
    assert "bad.toml" in str(exc.value)
    assert loads_scenario("[run]\ncheckpoint_every = 0\n", tmp_path / "ok.toml").run.checkpoint_every == 0.0


def test_checkpoint_file_holds_plain_data(tmp_path) -> None:
    """Arrays, Python scalars, strings and None come back as written, from a file numpy reads without
    unpickling; the write replaces the old file atomically (no temporary left)."""
    path = tmp_path / "x.checkpoint.npz"
    state = {"a/q": np.array([1.0, np.nan, -0.0]), "a/k": 7, "a/f": 0.1, "a/b": True, "a/s": '{"x": 1}',
             "a/none": None, "a/ids": np.arange(3, dtype=np.int64), "a/empty": np.zeros((0, 2))}
    ckp.write_checkpoint(path, 12, 0.024, "abc", {"time": 4}, state)
    ckp.write_checkpoint(path, 13, 0.026, "abc", {"time": 5}, state)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.checkpoint.npz"]
    cp = ckp.read_checkpoint(path)
    assert (cp.step, cp.time, cp.scenario_hash, cp.rows) == (13, 0.026, "abc", {"time": 5})
    assert set(cp.state) == set(state)
    for k, v in state.items():
        got = cp.state[k]
        if isinstance(v, np.ndarray):
            assert got.dtype == v.dtype and same_values(got, v) and np.signbit(got).tolist() == np.signbit(v).tolist()
        else:
            assert type(got) is type(v) and got == v
    with np.load(path, allow_pickle=False) as z:
        assert all(z[n].dtype != object for n in z.files)


SUMO = CA.replace('source = "ca"', 'source = "sumo"').replace("step = 1.0", "step = 0.1\n{boundary}")


@pytest.mark.e2e
@pytest.mark.sumo
@pytest.mark.parametrize("boundary", ['boundary = "periodic"\ndensity = 30.0',
                                      'boundary = "open"\nflow = 1200.0'], ids=["ring", "open"])
def test_sumo_resumed_equals_uninterrupted(tmp_path, monkeypatch, boundary) -> None:
    """SUMO replayed from its start to the checkpoint gives the uninterrupted run's results bit for bit, on
    the ring and on the open road with flows, with checkpoints at 3.3 s and 6.6 s: off the whole second, where
    SUMO's own saved state (its Krauss drivers' held dawdling acceleration to six digits) did not; a SUMO run
    with checkpoints equals one without, and no SUMO state file is written."""
    text = SUMO.replace("density = 30.0\n", "").replace("{boundary}", boundary)
    sc, ref, _ = _scenario(tmp_path, text, "ref", every=3.3, duration=12.0)
    _run(sc, ref)
    sc0, none, _ = _scenario(tmp_path, text, "none", every=0.0, duration=12.0)
    _run(sc0, none)
    assert differences(ref, none, ignore={"scenario"}) == []
    out = tmp_path / "int.h5"
    assert _interrupted(sc, out, after=2, monkeypatch=monkeypatch) == 3300
    assert not ckp.sumo_state_files(ckp.checkpoint_path(out))
    _run(sc, out, resume=True)
    assert differences(ref, out) == []
    with Results(ref) as r:
        assert int(r.attrs["vehicles_entered"]) > 0


@pytest.mark.e2e
@pytest.mark.sumo
def test_site_resumed_equals_uninterrupted(tmp_path, monkeypatch) -> None:
    """A coupled site run (the example site at 10:08, WIM-record trucks, induction loops) interrupted after
    its second checkpoint and resumed equals the uninterrupted run in every dataset (the fit, the detections
    and the WIM tables included) and attribute."""
    text = site_beam_text(12.0, "bootstrap", "10:08:10", 'seed = 2\ncheckpoint_every = {every}\noutput = "{out}"\n',
                          "flush_interval = 0.2\n")
    sc, ref, _ = _scenario(tmp_path, text, "ref", every=3.3)
    _run(sc, ref)
    out = tmp_path / "int.h5"
    assert _interrupted(sc, out, after=2, monkeypatch=monkeypatch) == 3300
    _run(sc, out, resume=True)
    assert differences(ref, out) == []
    with h5py.File(ref, "r") as f:
        assert int(f.attrs["vehicles_entered"]) > 0
        assert len(f["traffic/detections"]) > 0 and len(f["traffic/fit"]) > 0


@pytest.mark.sumo
def test_a_sumo_replay_that_does_not_reproduce_the_checkpoint_is_refused(tmp_path, monkeypatch) -> None:
    """A checkpoint whose saved SUMO frame the replay does not reproduce (here: one speed changed by one
    unit in the last place, as another SUMO version could) is refused with a clear error, not resumed."""
    text = SUMO.replace("density = 30.0\n", "").replace("{boundary}", 'boundary = "periodic"\ndensity = 30.0')
    sc, out, _ = _scenario(tmp_path, text, "int", every=2.0, duration=6.0)
    _interrupted(sc, out, after=1, monkeypatch=monkeypatch)
    path = ckp.checkpoint_path(out)
    with np.load(path, allow_pickle=False) as z:
        data = {n: z[n] for n in z.files}
    key = next(n for n in data if n.endswith("source/cur/speed"))
    data[key] = np.nextafter(data[key], np.inf)
    np.savez(path, **data)
    with pytest.raises(ResumeError, match="does not reproduce the checkpoint"):
        _run(sc, out, resume=True)


def test_a_study_run_killed_after_a_checkpoint_is_resumed_by_its_worker(tmp_path, monkeypatch) -> None:
    """A study's task (:func:`cosim.study.worker.run_task`) finds the checkpoint an earlier, killed attempt
    of its run left (a lost worker, a killed study) and resumes it: the result equals the uninterrupted run."""
    from cosim.study.worker import run_task

    sc, ref, _ = _scenario(tmp_path, CA, "ref", every=5.0)
    _run(sc, ref)
    sc2, out, toml = _scenario(tmp_path, CA, "task", every=5.0)
    step = _interrupted(sc2, out, 1, monkeypatch)
    assert ckp.checkpoint_path(out).exists() and partial_path(out).exists()
    resumed: list[int] = []
    monkeypatch.setattr(ckp, "after_write", lambda path, k: resumed.append(k))
    info = run_task("k", sc2.to_toml(), str(toml), str(out), False, ("extreme_emtl",))
    assert info["status"] == "complete", info
    assert resumed and min(resumed) > step  # it went on from the checkpoint, not from the start
    assert differences(ref, out, ignore={"scenario"}) == []


def test_an_edited_input_file_changes_the_scenario_hash(tmp_path) -> None:
    """The resume check and a study's run key cover the contents of the files a scenario reads (here the site's
    counts, speeds and WIM records, copied next to the scenario): one byte more in counts.csv changes both, as
    a scenario without input files keeps the hash of its text alone."""
    import hashlib
    import shutil

    from cosim.study.spec import scenario_key

    site = tmp_path / "site"
    shutil.copytree(ROOT / "scenarios" / "site", site)
    text = site_beam_text(12.0, "bootstrap", "10:08:10").replace((ROOT / "scenarios" / "site").as_posix(),
                                                                 site.as_posix())
    sc = loads_scenario(text, tmp_path / "s.toml")
    h0, k0 = ckp.scenario_hash(sc), scenario_key(sc.to_toml(), sc)
    counts = site / "counts.csv"
    data = counts.read_bytes()
    counts.write_bytes(data + b"\n")
    assert ckp.scenario_hash(sc) != h0 and scenario_key(sc.to_toml(), sc) != k0
    counts.write_bytes(data)
    assert ckp.scenario_hash(sc) == h0 and scenario_key(sc.to_toml(), sc) == k0
    plain = loads_scenario(LISTED.format(out=(tmp_path / "l.h5").as_posix(), every=1.0), tmp_path / "l.toml")
    assert scenario_key(plain.to_toml(), plain) == hashlib.sha256(plain.to_toml().encode()).hexdigest()[:16]


def _signal_at(monkeypatch, step: int, signum: int, call):
    """``call()`` with ``signum`` sent to this process in the block that holds structural step ``step``;
    returns what ``call`` returned (or raised) and the end of that block."""
    from cosim.pipeline import lockstep

    check = lockstep._check_divergence
    sent: list[int] = []

    def signal_in_block(integ, res, k, kb, dt, bound) -> None:
        check(integ, res, k, kb, dt, bound)
        if k <= step <= kb:
            sent.append(kb)
            os.kill(os.getpid(), signum)

    def untaken(num, frame):  # the signal not taken by the loop: fail here, not kill the test process
        raise RuntimeError(f"signal {num} reached the handler from before the run")

    monkeypatch.setattr(lockstep, "_check_divergence", signal_in_block)
    previous = signal.signal(signum, untaken)
    try:
        return call(), sent
    except BaseException as exc:  # noqa: BLE001 - handed to the test
        return exc, sent
    finally:
        signal.signal(signum, previous)
        monkeypatch.setattr(lockstep, "_check_divergence", check)


@pytest.mark.e2e
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_at_the_end_of_its_block_with_a_checkpoint_there(tmp_path, monkeypatch,
                                                                         signum: int) -> None:
    """SIGINT or SIGTERM at step 1234 (inside the traffic step of steps 1201 .. 1250, off every checkpoint of
    ``checkpoint_every = 5``): the loop ends that block, writes a checkpoint of step 1250 and raises
    :class:`~cosim.pipeline.stop.Interrupted`; ``--resume`` from it gives the uninterrupted run's file.  In the
    last block (steps 3951 .. 4000) the run is finished instead."""
    from cosim.pipeline.stop import Interrupted

    sc, ref, _ = _scenario(tmp_path, LISTED, "ref", every=5.0)
    _run(sc, ref)
    sc, out, _ = _scenario(tmp_path, LISTED, "run", every=5.0)
    exc, sent = _signal_at(monkeypatch, 1234, signum, lambda: _run(sc, out))
    assert isinstance(exc, Interrupted) and exc.signum == signum and sent == [1250]
    assert str(exc).endswith("stopped after step 1250 (t = 2.500000 s); checkpoint written, --resume continues "
                             "from there")
    cp = ckp.read_checkpoint(ckp.checkpoint_path(out))
    assert cp.step == 1250
    with Results(partial_path(out)) as r:
        assert r.status == "interrupted" and r.attrs["error"].startswith(f"Interrupted: {signal.Signals(signum).name}")
        # samples 0 .. 2.5 s at 200 Hz, every one up to the stop: on disk, or in the checkpoint's buffer
        assert len(r.get("time")) == cp.rows["time"] + cp.state["response/_nbuf"] == 501
    _run(sc, out, resume=True)
    assert differences(ref, out, ignore={"scenario"}) == []

    sc, last, _ = _scenario(tmp_path, LISTED, "last", every=5.0)
    done, sent = _signal_at(monkeypatch, 3990, signum, lambda: _run(sc, last))
    assert done == last and sent == [4000]
    assert differences(ref, last, ignore={"scenario"}) == []
