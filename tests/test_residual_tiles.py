"""The block low-rank (tiled) residual of the deck-wide static correction (``bridge.correction_tile``,
:mod:`cosim.bridge.residual_tiles`, :mod:`cosim.response.tile_field`), against independent references:

* near field + far field with the full rank of every tile = the full residual: modes + both parts equal
  the direct static FE solve (no modes involved) to 1e-8 at every row;
* the compiled kernels against the numpy reference evaluation (coefficients, the far field);
* the bound of the skipping envelope contains the far field, and the envelopes with and without skipping
  are the same bits with the tiled far field (a truck crossing the plate);
* ``cosim run`` with a parked truck: the float32 deck envelopes equal the direct static solve (full rank);
* on the prototype (slow): a parked heavy truck within the issue's 2 % of the direct static solve at every
  element stressed above 10 % of the peak with the default tile rank (measured figures in docs/local_stress.md).
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from test_envelope_skip import _crossing, skip_equals_full
from test_residual_lowrank import (
    parked_envelope_errors,
    prototype_static,
    stress_errors,
)
from test_static_correction import (
    PLATE,
    _plate_scenario,
    modal_static_outputs,
    truck_wheels,
)

from cosim.bridge import modal as mmod
from cosim.bridge import plate as plmod
from cosim.bridge import residual as rmod
from cosim.bridge import residual_tiles as rt
from cosim.bridge.residual_io import read_tiles, write_tiles
from cosim.response.correction import StaticCorrection

pytestmark = pytest.mark.verification

TILE = 1.5  # m: 8 x 4 tiles on the 12 m x 6 m plate


@pytest.fixture(scope="module")
def plate():
    st = plmod.build(PLATE)
    mm = mmod.modal_model_from_structure(st, n_modes=12)
    solver = rmod.StaticSolver(st)
    return st, mm, solver


@pytest.fixture(scope="module")
def full_rank(plate):
    st, mm, solver = plate
    return rt.build_tiles(st, mm, TILE, rank=3 * st.mesh.node_ids.size, solver=solver)


def test_full_rank_is_the_static_solution(plate, full_rank) -> None:
    """Full rank per tile: modes + near + far field = the direct static FE solve at every row (1e-8 of each
    kind's peak); the far field is not empty (some tiles are beyond the neighbourhood of the loads)."""
    st, mm, solver = plate
    mesh = st.mesh
    N = mesh.node_ids.size
    near, far = full_rank
    x, y, P = truck_wheels(10.5, 0.3, mesh)
    ref = rmod.static_deck_response(st, x, y, P, solver)
    far_part = far.evaluate(mesh, x, y, P)
    out = modal_static_outputs(mm, x, y, P) + near.evaluate(mesh, x, y, P) + far_part
    for sl in (slice(0, 3 * N, 3), slice(3 * N, None)):
        assert np.max(np.abs(out[sl] - ref[sl])) < 1e-8 * np.max(np.abs(ref[sl]))
    assert np.max(np.abs(far_part[3 * N:])) > 1e-3 * np.max(np.abs(ref[3 * N:]))
    # the near field of an element holds exactly the rows of the tiles around its corner nodes' tiles
    assert near.nnz < 0.8 * near.n_rows * near.n_elements


def test_rank_sweep_on_the_plate(plate) -> None:
    """The far-field error falls with the rank (the block singular values decay): measured on the 12 m plate
    with a parked heavy truck, 12 modes, tiles of 1.5 m."""
    st, mm, solver = plate
    mesh = st.mesh
    N, E = mesh.node_ids.size, mesh.element_ids.size
    x, y, P = truck_wheels(10.5, 0.3, mesh)
    ref = rmod.static_deck_response(st, x, y, P, solver)
    errs = []
    for k in (2, 8, 24):
        near, far = rt.build_tiles(st, mm, TILE, rank=k, solver=solver)
        out = modal_static_outputs(mm, x, y, P) + near.evaluate(mesh, x, y, P) + far.evaluate(mesh, x, y, P)
        errs.append(stress_errors(out, ref, N, E))
    assert errs[0][0] > errs[1][0] > errs[2][0], errs
    assert errs[2][0] < 1e-3 and errs[2][1] < 0.01, errs


def test_file_round_trip(plate, tmp_path) -> None:
    st, mm, solver = plate
    near, far = rt.build_tiles(st, mm, TILE, rank=4, solver=solver, attrs={"modes_key": "x"})
    n2, f2 = read_tiles(write_tiles(near, far, tmp_path / "t.h5"))
    assert f2.tile == TILE and f2.rank == 4 and f2.shape == far.shape and f2.attrs["modes_key"] == "x"
    assert math.isnan(n2.radius)
    for k in ("row_tile", "sigma_ratio", "origin"):
        np.testing.assert_array_equal(getattr(f2, k), getattr(far, k))
    for k in ("U", "W"):  # stored in float32, the precision of the run's kernels
        np.testing.assert_array_equal(getattr(f2, k), getattr(far, k).astype(np.float32))
    for k in ("ptr", "rows"):
        np.testing.assert_array_equal(getattr(n2, k), getattr(near, k))
    np.testing.assert_array_equal(n2.H, near.H.astype(np.float32))


def _check_kernels(mesh, near, far, corr, part) -> None:
    """:func:`tile_coefficients`, :func:`tile_add` and :func:`tile_bound` on the contacts ``part`` (one
    ``(s, y, force)`` per step) against the numpy reference :meth:`TiledFarField.coordinates` / ``evaluate``."""
    from cosim.response import tile_field as tf

    tp = corr._tile_pack
    k, n_tiles = tp.rank, tp.n_tiles
    s = np.concatenate([c[0] for c in part])
    y = np.concatenate([c[1] for c in part])
    f = np.concatenate([c[2] for c in part])
    offsets = np.concatenate([[0], np.cumsum([len(c[0]) for c in part])]).astype(np.int64)
    nb = len(part)
    C = np.empty((nb, n_tiles * k), np.float32)
    tf.tile_coefficients(s, y, f, offsets, corr.gx, corr.gy, corr.x0, corr.y_mid, tp.Cinv, tp.group, tp.enodes,
                         tp.W, C)
    R = near.n_rows
    Y = np.zeros((nb, R), np.float32)
    tf.tile_add(Y, np.arange(R, dtype=np.int64), 0, nb, offsets, tp.U, tp.row_tile, C, k, n_tiles)
    extra = np.zeros(R)
    assert tf.tile_bound(tp.trows, tp.tptr, tp.UabsT, C, 0, nb, offsets, k, extra)
    for b in range(nb):
        if len(part[b][0]) == 0:
            assert not C[b].any() and not Y[b].any()
            continue
        xb = part[b][0] + mesh.grid_x[0]
        yb = part[b][1] + 0.5 * (mesh.grid_y[0] + mesh.grid_y[-1])
        c_ref = far.coordinates(mesh, xb, yb, part[b][2]).ravel()
        assert np.max(np.abs(C[b] - c_ref)) < 1e-5 * np.max(np.abs(c_ref))
        ref = far.evaluate(mesh, xb, yb, part[b][2])
        assert np.max(np.abs(Y[b] - ref)) < 1e-5 * np.max(np.abs(ref))
        assert np.all(np.abs(Y[b].astype(np.float64)) <= extra)


def test_kernels_against_the_reference(plate) -> None:
    """Compiled coefficients and far field of a block of steps = the numpy reference (float32 accuracy), and the
    bound of the skipping envelope contains the computed far field of every row at every step."""
    st, mm, solver = plate
    near, far = rt.build_tiles(st, mm, TILE, rank=6, solver=solver)
    corr = StaticCorrection(st.mesh, near, tiles=far)
    _, contacts = _crossing(st.mesh, 60)
    _check_kernels(st.mesh, near, far, corr, contacts[20:60])


def test_kernels_with_wandering_and_shared_contacts(plate) -> None:
    """The coefficients group the contacts of an element by lateral coordinate: wheels that drift sideways
    at every step, two wheels on one element at the same step, a wheel that comes back to an earlier lateral
    position, steps without contacts and wheels on element edges still give the numpy reference."""
    st, mm, solver = plate
    mesh = st.mesh
    near, far = rt.build_tiles(st, mm, TILE, rank=6, solver=solver)
    corr = StaticCorrection(mesh, near, tiles=far)
    rng = np.random.default_rng(7)
    length = mesh.grid_x[-1] - mesh.grid_x[0]
    half = 0.5 * (mesh.grid_y[-1] - mesh.grid_y[0])
    part = []
    for b in range(30):
        sb = [2.0 + 0.25 * b, 2.0 + 0.25 * b + 1e-3, length - 1.0 - 0.1 * b, mesh.grid_x[3] - mesh.grid_x[0]]
        yb = [0.8 * half * np.sin(0.3 * b), 0.8 * half * np.sin(0.3 * b), (-0.5 if b % 3 else 0.25) * half,
              mesh.grid_y[2] - 0.5 * (mesh.grid_y[0] + mesh.grid_y[-1])]
        fb = rng.uniform(2e4, 6e4, 4)
        if b % 7 == 3:
            sb, yb, fb = [], [], []
        part.append((np.array(sb, float), np.array(yb, float), np.asarray(fb, float)))
    _check_kernels(mesh, near, far, corr, part)


def test_skipping_envelope_with_the_tiled_far_field(plate) -> None:
    """A truck crossing the plate with the tiled correction: the same bits with and without skipping, rows
    skipped (and some candidate rows need no far field); the far field changed the envelopes."""
    st, mm, solver = plate
    mesh = st.mesh
    near, far = rt.build_tiles(st, mm, TILE, rank=6, solver=solver)
    fast = skip_equals_full(mm, StaticCorrection(mesh, near, tiles=far))
    assert fast.rows_evaluated < 0.6 * fast.rows_total
    # the far field is evaluated on part of the candidate rows only (residual_needed)
    assert 0 < fast.rows_far < 0.9 * fast.rows_evaluated
    near_only = skip_equals_full(mm, StaticCorrection(mesh, near))
    assert not np.array_equal(near_only.vmax, fast.vmax)


def test_envelope_through_cosim_run(plate, tmp_path) -> None:
    """``cosim run`` with a parked heavy truck on the 12 m plate, tiles of full rank: the float32 deck envelopes
    equal the direct static solve (2e-6 of the peak) at every element and node; the results say how the
    deck-wide residual was taken."""
    from cosim.pipeline.run import run_simulation

    st, _, solver = plate
    mesh = st.mesh
    N = mesh.node_ids.size
    truck = '[{ model = "heavy_truck", speed = 0.0, lane = 0, position = 10.5, offset = 0.3 }]'
    sc = _plate_scenario(10, {"correction_tile": str(TILE), "correction_tile_rank": str(3 * N), "cache": "false"},
                         truck)
    out = run_simulation(sc, tmp_path / "tiles.h5", progress=False, figures=False, report=False)
    with h5py.File(out) as f:
        b = f["bridge"].attrs
        assert b["correction_tile"] == TILE and b["correction_tile_rank"] == 3 * N
        assert math.isnan(b["correction_radius"])
    assert max(parked_envelope_errors(out, st, solver)) < 2e-6
    from cosim.io.reader import Results
    from cosim.viz.report import _deck_field_note

    with Results(out) as r:  # the report says how the map was made
        assert f"block low-rank residual (tiles of {TILE:g} m, {3 * N} basis vectors" in _deck_field_note(r)


def test_tiles_and_global_far_field_exclude_each_other() -> None:
    from cosim.core.errors import ConfigError

    with pytest.raises(ConfigError, match="correction_rank"):
        _plate_scenario(10, {"correction_tile": "2.0", "correction_rank": "20"},
                        '[{ model = "heavy_truck", speed = 0.0, lane = 0, position = 10.5 }]')


def test_tiles_too_small_for_memory_are_refused_before_the_build(tmp_path) -> None:
    """Tiles of 1 cm on the 12 m plate would need about 100 GiB: a clear error naming the key, before any solve."""
    import time

    from cosim.core.errors import ConfigError
    from cosim.pipeline.run import run_simulation

    sc = _plate_scenario(10, {"correction_tile": "0.01", "cache": "false"},
                         '[{ model = "heavy_truck", speed = 0.0, lane = 0, position = 10.5 }]')
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"bridge.correction_tile = 0.01: .* GiB to build"):
        run_simulation(sc, tmp_path / "x.h5", progress=False, figures=False, report=False)
    assert time.perf_counter() - t0 < 30.0


def test_validate_checks_the_tiled_residual_fits(tmp_path, capsys) -> None:
    """``cosim validate`` refuses tiles of 0.3 m on the prototype (about 26 GiB to build), naming the file, key and
    value; 4 m passes."""
    from cosim.cli.main import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[bridge]\ncorrection_tile = 0.3\n")
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: bridge.correction_tile = 0.3:" in err and "GiB to build" in err
    good = tmp_path / "good.toml"
    good.write_text("[bridge]\ncorrection_tile = 4.0\n")
    assert main(["validate", str(good)]) == 0


@pytest.mark.slow
def test_parked_truck_on_the_prototype_within_two_percent() -> None:
    """Parked heavy truck on the prototype's main span (front axle at x = 36.85 m on the deck centreline),
    30 modes, tiles of 4 m with the default rank 40, against the direct static FE solve: largest stress error
    0.17 % of the component's peak, 0.47 % of the local value at the elements stressed above 10 % of the peak
    (measured; the cut-off radius alone: 47.6 % and 244 %)."""
    mm, st, solver = prototype_static()
    mesh = st.mesh
    N, E = mesh.node_ids.size, mesh.element_ids.size
    near, far = rt.build_tiles(st, mm, 4.0, rt.DEFAULT_TILE_RANK, solver=solver)
    x, y, P = truck_wheels(36.85, 0.0, mesh)
    ref = rmod.static_deck_response(st, x, y, P, solver)
    out = modal_static_outputs(mm, x, y, P) + near.evaluate(mesh, x, y, P) + far.evaluate(mesh, x, y, P)
    worst, worst_local = stress_errors(out, ref, N, E)
    assert worst < 0.004 and worst_local < 0.01, (worst, worst_local)
    # the displacements too
    w = slice(0, 3 * N, 3)
    assert np.max(np.abs(out[w] - ref[w])) < 0.002 * np.max(np.abs(ref[w]))


PLATE_RESUME = """
format_version = 1
[run]
name = "tiles-resume"
duration = {duration}
warmup = 0.0
dt = 0.002
seed = 3
checkpoint_every = {every}
output = "{out}"
[bridge]
model = "plate"
n_modes = 10
correction_tile = 1.5
correction_tile_rank = 6
cache = false
plate = {{ span = 12.0, width = 6.0, thickness = 0.3, element_size = 0.75 }}
[road]
roughness = "average"
approach_length = 20.0
[traffic]
source = "listed"
lanes = 1
step = 0.1
[[traffic.vehicles]]
model = "heavy_truck"
speed = 12.0
enter = 0.0
position = -4.0
[output]
rate = 100.0
figures = false
"""


@pytest.mark.e2e
def test_tiled_run_resumed_equals_uninterrupted(tmp_path, monkeypatch) -> None:
    """A truck crossing the plate with the tiled correction, interrupted after its second checkpoint (0.66 s, taken
    at the next traffic step, 0.7 s: inside an envelope block of 512 steps, the truck on the deck) and resumed:
    every dataset equal to the uninterrupted run's."""
    from test_resume import _interrupted, _run, _scenario, differences

    sc, ref, _ = _scenario(tmp_path, PLATE_RESUME, "ref", every=0.33, duration=2.0)
    _run(sc, ref)
    out = tmp_path / "int.h5"
    step = _interrupted(sc, out, after=2, monkeypatch=monkeypatch)
    assert step == 350
    _run(sc, out, resume=True)
    assert differences(ref, out) == []
    with h5py.File(ref) as f:
        assert f["bridge"].attrs["correction_tile"] == 1.5
