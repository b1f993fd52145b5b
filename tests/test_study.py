"""Batch studies (cosim study): study files, Dask execution on real workers with real SUMO, resuming,
a worker killed mid-run, a run inside a study against the same scenario run alone, study figures and
the study report."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from cosim.core.errors import ConfigError
from cosim.study.spec import load_study, loads_study, replicate_seeds

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "scenarios" / "studies"
CI = STUDIES / "ci.toml"
PROTO = ROOT / "scenarios" / "prototype.toml"


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def datasets(path: Path) -> dict[str, np.ndarray]:
    """Every dataset of an HDF5 file by name."""
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[...]) if isinstance(o, h5py.Dataset) else None)
    return out


def assert_same_datasets(a: Path, b: Path) -> int:
    """The two files hold the same datasets with the same values, to the bit (NaN equal to NaN)."""
    da, db = datasets(a), datasets(b)
    assert da.keys() == db.keys(), set(da) ^ set(db)
    for name in da:
        x, y = da[name], db[name]
        assert x.dtype == y.dtype and x.shape == y.shape, name
        if x.dtype.names:
            for field in x.dtype.names:
                xf, yf = x[field], y[field]
                ok = np.array_equal(xf, yf, equal_nan=True) if xf.dtype.kind in "fc" else np.array_equal(xf, yf)
                assert ok, f"{name}.{field}"
        elif x.dtype.kind in "fc":
            assert np.array_equal(x, y, equal_nan=True), name
        else:
            assert np.array_equal(x, y), name
    return len(da)


def study_text(axes: str, study: str = "", base: str = "", scenario: str = "../prototype.toml") -> str:
    """A study file over the prototype (``scenario`` relative to the study file, or absolute)."""
    return (f'format_version = 1\n[study]\nscenario = "{scenario}"\n{study}\n'
            f"[base]\nrun.duration = 1.0\nrun.warmup = 10.0\noutput.figures = false\n{base}\n[axes]\n{axes}\n")


def bad(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        loads_study(text, STUDIES / "bad.toml")
    return info.value


# ---------------------------------------------------------------------------------------------
# the study file
# ---------------------------------------------------------------------------------------------

def test_bad_study_files_name_the_file_the_axis_and_the_value() -> None:
    e = bad(study_text('road.roughness = ["good", "bumpy"]'))
    assert "bad.toml" in str(e) and e.key == "road.roughness" and e.value == "bumpy" and "axes.road.roughness" in str(e)
    e = bad(study_text('road.roughnes = ["good"]'))
    assert "bad.toml" in str(e) and e.key == "road.roughnes" and "unknown key" in str(e)
    e = bad(study_text("traffic.density = 33.0"))
    assert e.key == "axes.traffic.density" and "list of values" in str(e)
    e = bad(study_text("traffic.density = []"))
    assert e.key == "axes.traffic.density"
    e = bad(study_text("traffic.composition = [{ heavy_truck = 0.5, light_truck = 0.3, car = 0.5 }]"))
    assert e.key == "traffic.composition" and "sum to 1" in str(e) and e.value == {
        "heavy_truck": 0.5, "light_truck": 0.3, "car": 0.5}
    e = bad(study_text("traffic.density = [-5.0, 10.0]"))
    assert e.key == "traffic.density" and e.value == -5.0
    e = bad(study_text('road.roughness = ["good", "poor"]\ntraffic.density = [10.0]', 'combine = "zip"'))
    assert e.key == "axes.traffic.density" and "one length" in str(e)
    e = bad(study_text("traffic.density = [10.0]", "replicates = 3"))
    assert e.key == "study.seed"
    e = bad(study_text("traffic.density = [10.0]", 'tabulate = ["node.1102.sideways"]'))
    assert e.key == "study.tabulate" and e.value == "node.1102.sideways"
    e = bad(study_text("traffic.density = [10.0, 10.0]"))
    assert "same scenario" in str(e)
    e = bad(study_text("traffic.density = [10.0]").replace("../prototype.toml", "../nowhere.toml"))
    assert e.key == "study.scenario" and "not found" in str(e)
    e = bad(study_text("traffic.density = [10.0]", "combine = 'diagonal'"))
    assert e.key == "study.combine"
    # a combination that only fails together: 60 % heavy trucks at 150 veh/km/lane do not fit the ring
    e = bad(study_text("traffic.density = [30.0, 150.0]\ntraffic.composition = "
                       "[{ heavy_truck = 0.6, light_truck = 0.2, car = 0.2 }]"))
    assert "traffic.composition" in str(e) and "traffic.density" in str(e) and "150" in str(e)


def test_a_seed_whose_deal_overfills_a_lane_is_refused_at_load() -> None:
    # 65 veh/km/lane of half heavy trucks fit the ring when dealt evenly (check_density passes for every run),
    # but seed 3 deals 10 heavy trucks and 5 cars to one lane: 15 vehicles needing more than the 223.7 m ring
    text = study_text("run.seed = [1, 3]", base="traffic.density = 65.0\n"
                      "traffic.composition = { heavy_truck = 0.5, light_truck = 0.0, car = 0.5 }")
    e = bad(text)
    assert e.key == "traffic.density" and e.value == 65.0
    assert "bad.toml" in str(e) and "run 1" in str(e) and "seed=3" in str(e) and "lane" in str(e)
    assert "223.7 m ring" in str(e)
    assert len(loads_study(text.replace("[1, 3]", "[1, 2]"), STUDIES / "x.toml").runs) == 2  # these seeds fit


def test_cli_study_bad_file_exit_code_2(tmp_path, capsys) -> None:
    from cosim.cli.main import main

    p = tmp_path / "_tmp_bad_study.toml"
    p.write_text(study_text('road.roughness = ["good", "bumpy"]', scenario=PROTO.as_posix()))
    assert main(["study", str(p), "-d", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "_tmp_bad_study.toml" in err and "road.roughness" in err and "bumpy" in err


def test_shipped_studies_validate() -> None:
    s = load_study(STUDIES / "report_section4.toml")
    assert len(s.runs) == 16 and all(r.scenario.run.duration == 3600.0 for r in s.runs)
    shares = sorted({r.values["traffic.composition"]["heavy_truck"] for r in s.runs})
    assert shares == [0.0, 0.2, 0.4, 0.6]
    comps = {tuple(r.scenario.traffic.composition[c] for c in ("heavy_truck", "light_truck", "car")) for r in s.runs}
    assert comps == {(0.0, 0.5, 0.5), (0.2, 0.3, 0.5), (0.4, 0.3, 0.3), (0.6, 0.2, 0.2)}
    assert {r.scenario.road.roughness for r in s.runs} == {"very_good", "good", "average", "poor"}
    assert len({r.key for r in s.runs}) == 16
    assert len(load_study(STUDIES / "roughness.toml").runs) == 4
    d = load_study(STUDIES / "density.toml")
    assert len(d.runs) == 9 and {r.scenario.road.roughness for r in d.runs} == {"poor"}
    ci = load_study(CI)
    assert len(ci.runs) == 4 and ci.runs[2].scenario.traffic.sumo.extra_args == ("--no-such-option",)


def test_run_key_is_the_hash_of_the_effective_scenario_and_survives_a_reload() -> None:
    import hashlib

    from cosim.scenario.loading import load_scenario, loads_scenario

    s = load_study(CI, ["run.seed=7"])
    for r in s.runs:
        assert r.key == hashlib.sha256(r.scenario.to_toml().encode()).hexdigest()[:16]
        again = loads_scenario(r.text, s.base_source)
        assert again.to_toml() == r.text and again == r.scenario
    # the same scenario from cosim run's loading gives the same text, so the same key
    alone = load_scenario(ROOT / "scenarios" / "prototype.toml",
                          ["road.roughness=poor", "run.duration=1.0", "run.warmup=10.0", "output.figures=false",
                           "run.seed=7", "traffic.sumo.extra_args=[]"])
    assert alone.to_toml() == s.runs[3].text


def test_replicate_seeds_from_seed_sequence() -> None:
    seeds = replicate_seeds(2024, 5)
    assert len(set(seeds)) == 5 and all(0 <= x < 2**63 for x in seeds)
    assert replicate_seeds(2024, 3) == seeds[:3]  # adding replicates keeps the runs already done
    assert replicate_seeds(2025, 3) != seeds[:3]
    s = loads_study(study_text("traffic.density = [11.0, 22.0]", "replicates = 3\nseed = 2024"), STUDIES / "x.toml")
    assert [r.seed for r in s.runs] == seeds[:3] * 2  # every axis point sees the same seeds
    assert [r.replicate for r in s.runs] == [0, 1, 2, 0, 1, 2]


# ---------------------------------------------------------------------------------------------
# figures and the report, from tables written by hand
# ---------------------------------------------------------------------------------------------

def _fake_rows(manifest: dict, rng: np.random.Generator) -> list[dict]:
    rows = []
    i = 0
    classes = manifest["axes"][0]["values"]
    comps = manifest["axes"][1]["values"]
    for c, road in enumerate(classes):
        for h, comp in enumerate(comps):
            for rep in range(3):
                rows.append({"index": i, "key": f"{i:016x}", "values": {"road.roughness": road,
                                                                        "traffic.composition": comp},
                             "replicate": rep, "seed": 100 + rep, "status": "complete", "error": None,
                             "wall_time_s": 1.0, "realtime_factor": 10.0,
                             "extreme_emtl": -1e4 * (1 + c) * (1 + h) - rep * 100.0,
                             "max_damage_per_hour": 10.0 ** (-12 + 2 * c + h) * (1 + rep),
                             "node.1102.vertical": 1e-3 * (1 + c), "element.1087.bottom.tau_xy": 1e4 * (1 + c)})
                i += 1
    rows[-1]["status"] = "failed"
    rows[-1]["error"] = "DivergenceError: made up"
    return rows


def test_group_mean_and_spread_over_replicates() -> None:
    from cosim.study.table import group

    manifest = {"axes": [{"key": "road.roughness", "values": ["good", "poor"]},
                         {"key": "traffic.composition", "values": [{"heavy_truck": 0.2}, {"heavy_truck": 0.4}]}]}
    rows = _fake_rows(manifest, np.random.default_rng(0))
    g = group(rows, "road.roughness", "extreme_emtl", ["traffic.composition"])
    assert list(g) == ["20 % heavy trucks", "40 % heavy trucks"]
    a = g["20 % heavy trucks"]
    assert a["x"] == ["good", "poor"] and a["n"] == [3, 3]
    assert a["mean"][0] == pytest.approx(-1e4 - 100.0) and a["min"][0] == -1e4 - 200.0 and a["max"][0] == -1e4
    b = g["40 % heavy trucks"]
    assert b["n"] == [3, 2]  # the failed run is left out
    assert b["mean"][1] == pytest.approx(-4e4 - 50.0)


def test_study_figures_and_report_from_tables(tmp_path) -> None:
    from cosim.study.figures import study_figures
    from cosim.study.report import write_study_report
    from cosim.study.table import read_tables, write_tables

    manifest = {"name": "fake", "study_file": "fake.toml", "base_scenario": "prototype.toml", "combine": "product",
                "replicates": 3, "seed": 1, "overrides": [],
                "axes": [{"key": "road.roughness", "values": ["very_good", "poor"], "labels": ["very_good", "poor"]},
                         {"key": "traffic.composition",
                          "values": [{"heavy_truck": 0.0, "light_truck": 0.5, "car": 0.5},
                                     {"heavy_truck": 0.6, "light_truck": 0.2, "car": 0.2}],
                          "labels": ["a", "b"]}],
                "tabulate": ["extreme_emtl", "max_damage_per_hour", "node.1102.vertical",
                             "element.1087.bottom.tau_xy"],
                "units": {"extreme_emtl": "N", "max_damage_per_hour": "1/h", "node.1102.vertical": "m",
                          "element.1087.bottom.tau_xy": "Pa"}}
    rows = _fake_rows(manifest, np.random.default_rng(1))
    p_csv, _ = write_tables(tmp_path, manifest, rows)
    lines = p_csv.read_text().splitlines()
    assert len(lines) == 1 + len(rows)
    assert lines[0].startswith("index,key,road.roughness,traffic.composition,replicate,seed,status,error")
    m2, rows2 = read_tables(tmp_path)
    assert m2 == manifest and len(rows2) == len(rows) and math.isclose(rows2[0]["extreme_emtl"], -1e4)
    files = study_figures(manifest, rows, tmp_path / "figures")
    assert {f.name for f in files} == {"emtl_by_road.png", "damage_by_road.png", "extremes_by_road.png"}
    assert all(f.stat().st_size > 10_000 for f in files)
    page = write_study_report(tmp_path)
    html = page.read_text()
    assert "report Table 4.2" in html and "report Table 4.3" in html and "FAILED" in html and "made up" in html
    assert html.count("data:image/png;base64,") == 3
    # Table 4.2 cell: very good road, no heavy trucks = mean of -1e4, -1e4-100, -1e4-200
    assert "<td class=\"l\">no heavy trucks</td><td>-1.01e+04</td>" in html


def test_density_figure_has_a_band_over_replicates(tmp_path) -> None:
    from cosim.study.figures import study_figures

    manifest = {"name": "dens", "combine": "product",
                "axes": [{"key": "traffic.density", "values": [11.0, 22.0, 33.0], "labels": ["11", "22", "33"]}],
                "tabulate": ["extreme_emtl", "max_damage_per_hour"], "units": {}}
    rows = [{"index": i, "values": {"traffic.density": d}, "status": "complete", "extreme_emtl": -1e4 * (1 + r),
             "max_damage_per_hour": 1e-9 * (1 + r)}
            for i, (d, r) in enumerate((d, r) for d in (11.0, 22.0, 33.0) for r in range(2))]
    files = study_figures(manifest, rows, tmp_path)
    assert [f.name for f in files] == ["density.png"]


# ---------------------------------------------------------------------------------------------
# real Dask, real SUMO
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ci_study(tmp_path_factory):
    """The CI study run once on two workers: (study, outcome, seconds)."""
    from cosim.study.execute import run_study

    out = tmp_path_factory.mktemp("ci-study")
    study = load_study(CI, output=out)
    t0 = time.perf_counter()
    outcome = run_study(study, workers=2, progress=False)
    return study, outcome, time.perf_counter() - t0


@pytest.mark.sumo
def test_ci_study_completes_on_two_workers_with_its_failing_run(ci_study) -> None:
    study, out, wall = ci_study
    print(f"\nCI study: {len(out.rows)} runs in {wall:.1f} s")
    assert out.ran == 3 and out.failed == 1 and out.skipped == 0
    status = [r["status"] for r in out.rows]
    assert status == ["complete", "complete", "failed", "complete"]
    fail = out.rows[2]
    assert "TrafficError" in fail["error"] and "SUMO" in fail["error"]
    assert len({r["pid"] for r in out.rows if "pid" in r}) == 2  # both workers ran something
    for r, run in zip(out.rows, study.runs):
        p = study.run_path(run)
        if r["status"] == "complete":
            with h5py.File(p, "r") as f:
                assert bool(f.attrs["complete"]) and f.attrs["scenario"] == run.text
                assert r["extreme_emtl"] == float(f["envelopes/emtl_min"][...].min()) < 0
                assert r["max_damage_per_hour"] == float(f["fatigue/damage_per_hour"][...].max()) > 0
                # node 1102 has a history: its exact extreme over every step (modes and the full residual), as
                # the run's report gives it, not the envelope of the cut-off residual
                ids = list(f["nodes/ids"][...])
                n = ids.index(1102)
                w = max(-f["nodes/displacement_min"][n, 0], f["nodes/displacement_max"][n, 0])
                assert r["node.1102.vertical"] == float(w)
                env = list(f["bridge/deck/node_ids"][...]).index(1102)
                w_env = max(-f["envelopes/displacement_min"][env, 0], f["envelopes/displacement_max"][env, 0])
                assert r["node.1102.vertical"] == pytest.approx(float(w_env), rel=0.1)  # within the cut-off's error
        else:
            assert not p.exists()
    csv = (out.folder / "study.csv").read_text().splitlines()
    assert len(csv) == 5 and ",failed,TrafficError" in csv[3]
    assert {f.name for f in out.figures} == {"emtl_by_road.png", "damage_by_road.png", "extremes_by_road.png"}
    page = next(out.folder.glob("*_study.html")).read_text()  # the study's report, as the README says
    assert "emtl_by_road.png" in page or "data:image/png" in page
    # worse road, larger response (very good < good < poor; average failed)
    e = [-r["extreme_emtl"] for r in out.rows if r["status"] == "complete"]
    assert e == sorted(e)


@pytest.mark.sumo
def test_rerun_skips_every_complete_run_and_retries_the_failed_one(ci_study) -> None:
    from cosim.study.execute import run_study

    study, first, _ = ci_study
    mtimes = {r.key: study.run_path(r).stat().st_mtime_ns for r in study.runs if study.run_path(r).exists()}
    again = run_study(load_study(CI, output=study.output), workers=2, progress=False, figures=False)
    assert again.skipped == 3 and again.ran == 0 and again.failed == 1
    assert {r.key: study.run_path(r).stat().st_mtime_ns for r in study.runs if study.run_path(r).exists()} == mtimes
    for a, b in zip(first.rows, again.rows):
        assert a["status"] == b["status"]
        for k in study.tabulate:
            assert (math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k]
    # the CLI says so and exits 1 (a run failed); the study report is one page
    r = subprocess.run([sys.executable, "-m", "cosim", "study", str(CI), "-d", str(study.output), "--workers", "1",
                        "--no-figures"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 1, r.stderr
    assert "3 complete already" in r.stdout and "1 failed" in r.stdout and "--no-such-option" in r.stdout
    r = subprocess.run([sys.executable, "-m", "cosim", "report", str(study.output)], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    page = study.output / "ci_study.html"
    assert page.exists() and "1 FAILED" in page.read_text()


@pytest.mark.sumo
def test_run_in_a_study_equals_the_same_scenario_run_alone(ci_study, tmp_path) -> None:
    """Dataset by dataset, to the bit: the study's 'poor' run against `cosim run` of the same scenario (same
    seed, same mode cache: the study's workers and this subprocess share COSIM_CACHE_DIR)."""
    study, _, _ = ci_study
    run = study.runs[3]
    assert run.values["road.roughness"] == "poor"
    alone = tmp_path / "alone.h5"
    cmd = [sys.executable, "-m", "cosim", "run", str(ROOT / "scenarios" / "prototype.toml"), "-o", str(alone),
           "--no-figures", "--no-report", "--set", "road.roughness=poor", "--set", "run.duration=1.0",
           "--set", "run.warmup=10.0", "--set", "output.figures=false"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600, env=os.environ.copy())
    assert r.returncode == 0, r.stderr
    n = assert_same_datasets(study.run_path(run), alone)
    assert n > 30


@pytest.mark.sumo
def test_sumo_runs_one_after_another_in_one_process(tmp_path) -> None:
    """libsumo can start a new simulation in a process after closing one, and the second run gives the
    results of a fresh process (so a worker may run SUMO tasks one after another)."""
    from cosim.pipeline.run import run_simulation
    from cosim.scenario.loading import load_scenario

    sets = ["run.duration=1.0", "run.warmup=10.0", "output.figures=false"]
    proto = ROOT / "scenarios" / "prototype.toml"
    for seed in (2, 3):
        sc = load_scenario(proto, [*sets, f"run.seed={seed}"])
        run_simulation(sc, tmp_path / f"seq-{seed}.h5", progress=False, figures=False, report=False)
    cmd = [sys.executable, "-m", "cosim", "run", str(proto), "-o", str(tmp_path / "fresh-3.h5"), "--no-report",
           "--no-figures", *[a for s in [*sets, "run.seed=3"] for a in ("--set", s)]]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    assert_same_datasets(tmp_path / "seq-3.h5", tmp_path / "fresh-3.h5")


def _holder_of(path: Path) -> int | None:
    """The pid of a descendant of this process that has ``path`` open (Linux /proc)."""
    me = os.getpid()
    target = str(path)
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            pid, ppid = int(d.name), int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            # a descendant: walk up the parents
            p = ppid
            while p not in (me, 0, 1):
                p = int((Path("/proc") / str(p) / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if p != me:
                continue
            for fd in (d / "fd").iterdir():
                if os.readlink(fd) == target:
                    return pid
        except (OSError, ValueError, IndexError):
            continue
    return None


@pytest.mark.slow
@pytest.mark.sumo
def test_study_survives_a_worker_killed_mid_run(tmp_path) -> None:
    """SIGKILL the worker process that is writing a run's results file: Dask reruns that run on a fresh
    worker and the study finishes with every run complete."""
    from cosim.study.execute import run_study

    text = study_text('road.roughness = ["very_good", "good", "poor"]', 'name = "kill"', "run.duration = 30.0",
                      scenario=PROTO.as_posix())
    path = tmp_path / "kill.toml"
    path.write_text(text.replace("run.duration = 1.0\n", ""))
    study = load_study(path, output=tmp_path / "out")
    killed: list[tuple[int, str]] = []
    stop = threading.Event()

    def killer() -> None:
        while not stop.is_set() and not killed:
            for p in sorted((study.output / "runs").glob("*.partial.h5")):
                pid = _holder_of(p.resolve())
                if pid is not None:
                    time.sleep(0.5)  # well inside the run
                    os.kill(pid, signal.SIGKILL)
                    killed.append((pid, p.name))
                    return
            time.sleep(0.05)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    try:
        out = run_study(study, workers=2, progress=False, figures=False)
    finally:
        stop.set()
        t.join(5)
    print(f"\nkilled worker {killed}; study wall {out.wall_s:.1f} s")
    assert killed, "no run was caught in progress"
    assert [r["status"] for r in out.rows] == ["complete"] * 3, [r.get("error") for r in out.rows]
    victim = killed[0][1].replace(".partial.h5", "")
    row = next(r for r in out.rows if r["key"] == victim)
    assert row["pid"] != killed[0][0]  # finished by another worker process
    for run in study.runs:
        with h5py.File(study.run_path(run), "r") as f:
            assert bool(f.attrs["complete"]) and f.attrs["duration"] == 30.0
    assert not list((study.output / "runs").glob("*.partial.h5"))


@pytest.mark.sumo
def test_study_on_an_existing_cluster_by_address_and_by_scheduler_file(tmp_path) -> None:
    """--scheduler ADDRESS and --scheduler-file: the study runs on a cluster it did not start (and leaves it up)."""
    import json

    from distributed import Client, LocalCluster

    from cosim.study.execute import run_study

    p = tmp_path / "two.toml"
    p.write_text(study_text('road.roughness = ["good", "poor"]', 'name = "two"', scenario=PROTO.as_posix()))
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as cluster:
        out = run_study(load_study(p, output=tmp_path / "a"), scheduler=cluster.scheduler_address, progress=False,
                        figures=False)
        assert [r["status"] for r in out.rows] == ["complete", "complete"]
        # two threads on the worker, yet one simulation at a time in its process (libsumo)
        assert len({r["pid"] for r in out.rows}) == 1
        (a0, a1), (b0, b1) = sorted((r["t_start"], r["t_end"]) for r in out.rows)
        assert a1 <= b0, "two simulations overlapped in one process"
        sf = tmp_path / "scheduler.json"
        sf.write_text(json.dumps({"address": cluster.scheduler_address}))
        again = run_study(load_study(p, output=tmp_path / "a"), scheduler_file=sf, overwrite=True, progress=False,
                          figures=False)
        assert again.ran == 2 and again.skipped == 0
        for a, b in zip(out.rows, again.rows):
            assert a["extreme_emtl"] == b["extreme_emtl"] and a["max_damage_per_hour"] == b["max_damage_per_hour"]
        with Client(cluster) as c:
            assert len(c.scheduler_info()["workers"]) == 1  # still up


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out.update(kids)
        todo += kids
    return out


@pytest.mark.slow
@pytest.mark.sumo
def test_sigterm_stops_a_study_cleanly(tmp_path) -> None:
    """SIGTERM to ``cosim study`` (what a batch scheduler sends) while a run is in progress: exit code 143,
    the Dask workers gone, the study lock released, the running run's partial file readable and incomplete."""
    from cosim.io.reader import Results

    text = study_text('road.roughness = ["very_good", "good"]', 'name = "term"', "run.duration = 600.0",
                      scenario=PROTO.as_posix())
    path = tmp_path / "term.toml"
    path.write_text(text.replace("run.duration = 1.0\n", ""))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "-q", "study", str(path), "--workers", "1",
                             "-d", str(out), "--no-figures"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    def streaming() -> bool:  # a run past its setup: results on disk
        for p in (out / "runs").glob("*.partial.h5"):
            try:
                with Results(p) as r:
                    return len(r.get("time")) > 100
            except (OSError, KeyError):
                pass
        return False

    t_end = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < t_end and not streaming():
        time.sleep(0.2)
    assert proc.poll() is None and streaming(), proc.stderr.read().decode()[-2000:]
    kids = _descendants(proc.pid)
    assert kids, "the study runs its work in child processes"
    t_kill = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    print(f"streaming after {t_kill - t_end + 240:.1f} s; stopped {time.monotonic() - t_kill:.1f} s after SIGTERM")
    assert proc.returncode == 143, err.decode()[-2000:]
    t_end = time.monotonic() + 30
    while time.monotonic() < t_end and any(_alive(p) for p in kids):
        time.sleep(0.2)
    assert not [p for p in kids if _alive(p)], "worker processes outlived the study"
    assert not (out / "study.lock").exists()
    partial = list((out / "runs").glob("*.partial.h5"))
    assert len(partial) == 1  # the run in progress: its worker was stopped with the cluster
    with Results(partial[0]) as r:  # readable, not complete (killed with its worker, or failed if it saw the stop)
        assert r.status in ("killed", "failed") and len(r.get("time")) > 0


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
