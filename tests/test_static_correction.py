"""Static correction of the truncated modes (residual flexibility, ``cosim.bridge.residual``), verified
against independent references:

* identity: modes + full residual = the direct static FE solve of the same mesh under the same wheel
  loads (consistent nodal loads), for 5, 30 and 100 modes, at every node and element, to 1e-8 of
  the peak, through the compiled kernels and through ``cosim run`` with a parked truck;
* plate: a centred patch load on a simply supported plate against Navier's double sine series
  (computed here), 10 modes with and without the correction; a slowly moving force against the
  static influence line (direct static solves);
* the cut-off of the deck-wide envelopes: what it costs, measured;
* convergence in the number of modes at the report's element 1087 (slow).
"""

from __future__ import annotations

from cosim.bridge.modal_io import write_modal

import logging
import math

import h5py
import numpy as np
import pytest

from cosim.bridge import modal as mmod
from cosim.bridge import plate as plmod
from cosim.bridge import residual as rmod
from cosim.bridge.residual_io import read_residual, write_residual
from cosim.pipeline.correction import selected_rows
from cosim.response.correction import StaticCorrection
from cosim.vehicles.models import vehicle_model

from conftest import make_scenario

pytestmark = pytest.mark.verification

PLATE = plmod.PlateData(span=12.0, width=6.0, thickness=0.3, element_size=0.75)


@pytest.fixture(scope="module")
def plate_model():
    st = plmod.build(PLATE)
    mm = mmod.modal_model_from_structure(st, n_modes=100)
    return st, mm, rmod.StaticSolver(st)


def modal_matrix(mm) -> np.ndarray:
    """(R, m) output rows per modal coordinate: node (vertical, lateral, torsional), element stresses."""
    N = mm.mesh.node_ids.size
    return np.vstack([mm.shapes[:, [2, 1, 3], :].reshape(N * 3, -1), mm.stress.reshape(-1, mm.n_modes)])


def modal_static_outputs(mm, x, y, P) -> np.ndarray:
    """Modal part of the static response: q = Omega^-2 Phi^T f with the modal force -phi(x, y) P."""
    sh = mm.shape_at(x, y)
    q = -(sh.w.T @ P) / mm.omega**2
    return modal_matrix(mm) @ q


def truck_wheels(x_front: float, y_centre: float, mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    vm = vehicle_model("heavy_truck")
    return mesh.grid_x[0] + x_front - vm.wheel_x, y_centre + vm.wheel_y, np.asarray(vm.static_wheel_load)


def rel_err(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a - ref)) / np.max(np.abs(ref)))


# ------------------------------------------------------------------------------------------------
# identity with the full residual
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("m", [5, 30, 100])
def test_full_residual_plus_modes_is_the_static_solution(plate_model, m: int) -> None:
    st, mm100, solver = plate_model
    mm = mm100.select(np.arange(m))
    mesh = st.mesh
    N, E = mesh.node_ids.size, mesh.element_ids.size
    x, y, P = truck_wheels(10.5, 0.3, mesh)
    ref = rmod.static_deck_response(st, x, y, P, solver)  # direct static FE solve, no modes
    modal = modal_static_outputs(mm, x, y, P)
    inf = rmod.build_residual(st, mm, radius=math.inf, solver=solver)
    full = modal + inf.evaluate(mesh, x, y, P)
    for sl in (slice(0, 3 * N, 3), slice(3 * N, None)):  # vertical displacement; all stresses
        assert rel_err(full[sl], ref[sl]) < 1e-8
    assert rel_err(full, ref) < 1e-8 or rel_err(full[3 * N:], ref[3 * N:]) < 1e-8
    for c in range(3):  # vertical, lateral (zero on a plate), torsional: each to 1e-8 of its own peak
        if np.max(np.abs(ref[c:3 * N:3])) > 0:
            assert rel_err(full[c:3 * N:3], ref[c:3 * N:3]) < 1e-8
    # the modes alone are far off (10 modes: tens of per cent on the stresses)
    assert rel_err(modal[3 * N:], ref[3 * N:]) > (0.05 if m < 100 else 1e-3)
    # compiled kernels: exact selected outputs (all rows) in float64, the deck field in float32
    rows = np.arange(3 * N + 6 * E)
    corr = StaticCorrection(mesh, inf, rmod.selected_residual(st, mm, rows, solver), N)
    s, yl = x - mesh.grid_x[0], y - 0.5 * (mesh.grid_y[0] + mesh.grid_y[-1])
    offsets = np.array([0, len(x)], np.int64)
    sel = modal + corr.selected_of(s, yl, P, offsets)[0]
    assert rel_err(sel[3 * N:], ref[3 * N:]) < 1e-8 and rel_err(sel[0:3 * N:3], ref[0:3 * N:3]) < 1e-8
    Y = modal.astype(np.float32)[None].copy()
    corr.add_field(Y, s, yl, P, offsets)
    assert rel_err(Y[0, 3 * N:].astype(float), ref[3 * N:]) < 2e-6  # float32 envelope arithmetic


def test_residual_file_round_trip(plate_model, tmp_path) -> None:
    st, mm, solver = plate_model
    res = rmod.build_residual(st, mm.select(np.arange(10)), radius=2.0, solver=solver, attrs={"modes_key": "x"})
    back = read_residual(write_residual(res, tmp_path / "r.h5"))
    assert back.radius == 2.0 and back.n_modes == 10 and back.attrs["modes_key"] == "x"
    for k in ("ptr", "rows", "H"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k))
    assert back.cutoff_error == pytest.approx(res.cutoff_error)


def _plate_scenario(m: int, extra: dict | None = None, vehicles: str = "", **sections):
    bridge = {"model": '"plate"', "n_modes": str(m), "damping_ratio": "0.0",
              "plate": "{ span = 12.0, width = 6.0, thickness = 0.3, element_size = 0.75 }"}
    bridge.update(extra or {})
    sc = dict(run={"duration": "0.02", "warmup": "0.0", "dt": "0.002", "output": '"x.h5"'}, bridge=bridge,
              road={"roughness": '"none"', "approach_length": "15.0"},
              traffic={"source": '"listed"', "lanes": "1", "step": "0.01", "vehicles": vehicles},
              output={"rate": "500.0", "figures": "false"})
    for k, v in sections.items():
        sc.setdefault(k, {}).update(v)
    return make_scenario(**sc)


@pytest.mark.parametrize("m", [5, 30, 100])
def test_parked_truck_through_cosim_run_equals_static_solve(plate_model, tmp_path, m: int) -> None:
    """``cosim run`` with a parked heavy truck: stored histories of every node and element and the
    deck-wide envelopes (full residual, ``correction_radius = inf``) against the direct static solve
    under the tyre forces the run stored."""
    from cosim.pipeline.run import run_simulation

    st, _, solver = plate_model
    mesh = st.mesh
    N, E = mesh.node_ids.size, mesh.element_ids.size
    nodes = ", ".join(str(i) for i in mesh.node_ids)
    elems = ", ".join(str(i) for i in mesh.element_ids)
    truck = '[{ model = "heavy_truck", speed = 0.0, lane = 0, position = 10.5, offset = 0.3 }]'
    sc = _plate_scenario(m, {"correction_radius": "inf"}, truck,
                         output={"nodes": f"[{nodes}]", "elements": f"[{elems}]"})
    out = run_simulation(sc, tmp_path / "parked.h5", progress=False, figures=False, report=False)
    with h5py.File(out) as f:
        assert bool(f["bridge"].attrs["static_correction"]) and math.isinf(f["bridge"].attrs["correction_radius"])
        force = f["vehicles/contact_force"][-1, 0]
        disp = f["nodes/displacement"][...]
        stress = f["elements/stress"][...]
        env = {k: f[f"envelopes/{k}"][...] for k in ("stress_min", "stress_max", "displacement_min",
                                                       "displacement_max")}
        ext = {k: f[k][...] for k in ("elements/stress_min", "elements/stress_max", "nodes/displacement_min",
                                      "nodes/displacement_max")}
    vm = vehicle_model("heavy_truck")  # `position` is the front axle's (the bumper is min(wheel_x) ahead)
    x, y, _ = truck_wheels(10.5 + float(np.min(vm.wheel_x)), 0.3, mesh)  # lane 0 of 1: on the centreline
    ref = rmod.static_deck_response(st, x, y, force, solver)
    ref_d, ref_s = ref[:3 * N].reshape(N, 3), ref[3 * N:].reshape(E, 2, 3)
    for k in range(disp.shape[0]):  # every sample (the state stays static)
        assert rel_err(disp[k, :, 0], ref_d[:, 0]) < 1e-8
        assert rel_err(disp[k, :, 2], ref_d[:, 2]) < 1e-8
        assert rel_err(stress[k], ref_s) < 1e-8
    for name in ("stress_min", "stress_max"):  # float32 fields
        assert rel_err(env[name], ref_s) < 2e-6
    assert rel_err(env["displacement_min"][:, 0], ref_d[:, 0]) < 2e-6
    # the exact extremes over every step of the selected outputs (float64: modes + full residual; the parked
    # truck loads the deck from the first step on)
    for name in ("elements/stress_min", "elements/stress_max"):
        assert rel_err(ext[name], ref_s) < 1e-8
    for name in ("nodes/displacement_min", "nodes/displacement_max"):
        assert rel_err(ext[name][:, 0], ref_d[:, 0]) < 1e-8


def test_correction_off_and_modal_file(plate_model, tmp_path) -> None:
    from cosim.pipeline.run import run_simulation

    force = '[{ model = "moving_force", weight = 1.0e5, speed = 0.0, lane = 0, position = 6.0 }]'
    out = run_simulation(_plate_scenario(10, {"static_correction": "false"}, force), tmp_path / "off.h5",
                         progress=False, figures=False, report=False)
    with h5py.File(out) as f:
        assert not bool(f["bridge"].attrs["static_correction"])
    st, mm, _ = plate_model
    path = write_modal(mm.select(np.arange(10)), tmp_path / "modes.h5")
    sc = _plate_scenario(10, {"model": '"modal-file"', "path": f'"{path.as_posix()}"'}, force)
    out = run_simulation(sc, tmp_path / "mf.h5", progress=False, figures=False, report=False)
    with h5py.File(out) as f:
        assert not bool(f["bridge"].attrs["static_correction"])
        assert "stiffness" in f["bridge"].attrs["static_correction_note"]


# ------------------------------------------------------------------------------------------------
# simply supported plate: Navier
# ------------------------------------------------------------------------------------------------

def navier(cfg: plmod.PlateData, P: float, xi: float, eta: float, u: float, v: float, x: float, y: float,
           terms: int = 399) -> tuple[float, float, float]:
    """Navier series of a uniform patch load P [N] on u x v [m] centred at (xi, eta) (y measured from the
    edge) on a simply supported a x b plate: w [m, + down], M_x, M_y [N m/m] at (x, y) (Timoshenko &
    Woinowsky-Krieger, Theory of Plates and Shells, 2nd ed., 1959, Art. 29)."""
    a, b, D, nu = cfg.span, cfg.width, cfg.D, cfg.nu
    m = np.arange(1, terms + 1, 2)[:, None] if abs(xi - a / 2) < 1e-12 else np.arange(1, terms + 1)[:, None]
    n = np.arange(1, terms + 1)[None, :]
    am, bn = m * np.pi / a, n * np.pi / b
    q = (16.0 * P / (np.pi**2 * m * n * u * v) * np.sin(am * xi) * np.sin(bn * eta)
         * np.sin(am * u / 2) * np.sin(bn * v / 2))
    W = q / (D * (am**2 + bn**2) ** 2)
    sx, sy = np.sin(am * x), np.sin(bn * y)
    w = float(np.sum(W * sx * sy))
    Mx = float(np.sum(D * W * (am**2 + nu * bn**2) * sx * sy))
    My = float(np.sum(D * W * (bn**2 + nu * am**2) * sx * sy))
    return w, Mx, My


def test_plate_patch_load_navier_with_10_modes() -> None:
    """A 1 m x 1 m patch of 200 kN at the centre of an 8 m x 6 m x 0.25 m simply supported plate
    (31 x 23 ACM elements, so an element is centred on the plate centre): deflection at the node
    nearest the centre and bottom-fibre stresses of the centre element against Navier (399 x 399 terms),
    with 10 modes plus the exact residual, and with 10 modes alone."""
    cfg = plmod.PlateData(span=8.0, width=6.0, thickness=0.25, element_size=6.0 / 23 + 1e-9)
    assert cfg.divisions == (31, 23)  # odd: an element centred on the plate centre
    st = plmod.build(cfg)
    mm = mmod.modal_model_from_structure(st, n_modes=10)
    mesh = st.mesh
    N = mesh.node_ids.size
    # the patch as a 40 x 40 grid of point loads (consistent nodal loads of each)
    g = (np.arange(40) + 0.5) / 40 - 0.5
    X, Y = np.meshgrid(4.0 + g, 0.0 + g)
    Pk = np.full(X.size, 2.0e5 / X.size)
    x, y = X.ravel(), Y.ravel()
    e_c = int(mesh.locate(np.array([4.0]), np.array([0.0]))[0][0])
    n_c = int(np.argmin(np.hypot(mesh.node_xyz[:, 0] - 4.0, mesh.node_xyz[:, 1])))
    rows = np.array([3 * n_c, 3 * N + 6 * e_c + 3, 3 * N + 6 * e_c + 4])  # w at the node; bottom sxx, syy
    corr = StaticCorrection(mesh, None, rmod.selected_residual(st, mm, rows), 1)
    modal = modal_static_outputs(mm, x, y, Pk)[rows]
    resid = corr.selected_of(x - mesh.grid_x[0], y - 0.5 * (mesh.grid_y[0] + mesh.grid_y[-1]), Pk,
                             np.array([0, x.size]))[0]
    corrected = modal + resid
    xn, yn = mesh.node_xyz[n_c, 0], mesh.node_xyz[n_c, 1] + 3.0
    w_ref = -navier(cfg, 2.0e5, 4.0, 3.0, 1.0, 1.0, xn, yn)[0]
    _, Mx, My = navier(cfg, 2.0e5, 4.0, 3.0, 1.0, 1.0, 4.0, 3.0)
    h = cfg.thickness
    ref = np.array([w_ref, 6 * Mx / h**2, 6 * My / h**2])  # w up; bottom fibre in tension under sagging
    err = np.abs(corrected - ref) / np.abs(ref)
    err_modal = np.abs(modal - ref) / np.abs(ref)
    assert np.all(err < 0.02), (err, corrected, ref)
    assert err_modal[1] > 0.15 and err_modal[2] > 0.15, err_modal  # 10 modes alone: stresses far off


def test_exact_extremes_of_every_step(plate_model, tmp_path) -> None:
    """The extremes of the selected nodes and elements are taken over every structural step, exactly (modes
    plus the full residual, no cut-off): with the output rate at every step (1 / dt) they equal the extremes
    of the stored histories and their times; at a tenth of that rate the same run gives the same extremes to
    the bit, which the sampled histories underestimate; the report's Table 4.1 takes them."""
    from cosim.io.reader import Results
    from cosim.io.summary import element_extremes, node_extremes
    from cosim.pipeline.run import run_simulation

    st, _, _ = plate_model
    mesh = st.mesh
    e = [int(i) + 1 for i in mesh.locate(np.array([6.0, 3.0, 6.0]), np.array([0.3, -0.4, 2.4]))[0]]
    truck = '[{ model = "heavy_truck", speed = 12.0, lane = 0, position = -2.0, offset = 0.3 }]'
    got = {}
    for rate in (500.0, 50.0):
        sc = _plate_scenario(30, {}, truck, run={"duration": "2.4"},
                             road={"roughness": '"poor"'},
                             output={"rate": str(rate), "nodes": "[60, 77, 96]", "elements": str(e)})
        out = run_simulation(sc, tmp_path / f"r{int(rate)}.h5", progress=False, figures=False, report=False)
        with h5py.File(out) as f:
            got[rate] = {k: f[k][...] for k in ("time", "elements/stress", "nodes/displacement", "elements/stress_max",
                                                "elements/stress_min", "elements/stress_max_time",
                                                "nodes/displacement_max", "nodes/displacement_min")}
            assert bool(f["bridge"].attrs["static_correction"])
        if rate == 50.0:
            with Results(out) as r:
                rows = element_extremes(r)
                assert rows[0]["source"] == "every step" and node_extremes(r)[0]["source"] == "every step"
                k = 0
                assert rows[1]["sigma_xx"] == max(abs(got[rate]["elements/stress_max"][0, 1, 0]),
                                                  abs(got[rate]["elements/stress_min"][0, 1, 0]))
    a, b = got[500.0], got[50.0]
    h = a["elements/stress"]
    assert len(a["time"]) == 1201  # every step of 2.4 s, and t = 0
    np.testing.assert_allclose(a["elements/stress_max"], h.max(axis=0), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(a["elements/stress_min"], h.min(axis=0), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(a["elements/stress_max_time"], a["time"][h.argmax(axis=0)], atol=1e-12)
    np.testing.assert_allclose(a["nodes/displacement_max"], a["nodes/displacement"].max(axis=0), rtol=1e-12,
                               atol=1e-15)
    for k in ("elements/stress_max", "elements/stress_min", "nodes/displacement_max", "nodes/displacement_min"):
        assert np.array_equal(a[k], b[k]), k  # the output rate does not change them
    sampled = b["elements/stress"].max(axis=0)
    assert np.all(sampled <= b["elements/stress_max"] + 1e-9)
    assert np.max(b["elements/stress_max"] - sampled) > 1e-3 * np.max(np.abs(b["elements/stress_max"]))


def test_adding_selected_elements_changes_nothing_else(plate_model, tmp_path) -> None:
    """A rerun with more elements in ``output.elements`` (to get their exact histories and extremes) is the
    same run: the modal coordinates, tyre forces, deck envelopes, fatigue and the first element's history
    and extremes are equal to the bit (the correction is one-way: outputs never feed back)."""
    from cosim.pipeline.run import run_simulation

    st, _, _ = plate_model
    e = [int(i) + 1 for i in st.mesh.locate(np.array([6.0, 3.0, 9.0]), np.array([0.3, -0.4, 2.4]))[0]]
    truck = '[{ model = "heavy_truck", speed = 12.0, lane = 0, position = -2.0, offset = 0.3 }]'
    files = []
    for elems in (e[:1], e):
        sc = _plate_scenario(30, {}, truck, run={"duration": "1.5"}, road={"roughness": '"average"'},
                             output={"rate": "100.0", "elements": str(elems)})
        files.append(run_simulation(sc, tmp_path / f"e{len(elems)}.h5", progress=False, figures=False,
                                    report=False))
    with h5py.File(files[0]) as a, h5py.File(files[1]) as b:
        for k in ("modal/q", "vehicles/contact_force", "envelopes/stress_max", "envelopes/stress_min_time",
                  "envelopes/displacement_min", "fatigue/damage_per_hour", "nodes/displacement"):
            assert np.array_equal(a[k][...], b[k][...], equal_nan=True), k
        for k in ("elements/stress", "elements/stress_max", "elements/stress_min_time"):
            assert np.array_equal(a[k][...][..., :1, :, :] if k == "elements/stress" else a[k][...][:1],
                                  b[k][...][..., :1, :, :] if k == "elements/stress" else b[k][...][:1]), k


def test_plate_slow_moving_force_follows_the_static_influence_line(tmp_path) -> None:
    """A 100 kN force crossing the 12 m plate at 1.5 m/s: the stored bottom sigma_yy of the element
    under its path at mid-span follows the static influence line (direct static solves at the
    force's positions), with 10 modes plus the correction; 10 modes alone miss the peak."""
    from cosim.pipeline.run import run_simulation

    cfg = PLATE
    st = plmod.build(cfg)
    mesh = st.mesh
    solver = rmod.StaticSolver(st)
    e = int(mesh.locate(np.array([6.0]), np.array([0.3]))[0][0])
    force = '[{ model = "moving_force", weight = 1.0e5, speed = 1.5, lane = 0, position = -0.5, offset = 0.3 }]'
    res = {}
    for on in (True, False):
        sc = _plate_scenario(10, {"static_correction": "true" if on else "false", "damping_ratio": "0.05"}, force,
                             run={"duration": "8.6"}, output={"rate": "50.0", "elements": f"[{e + 1}]",
                                                              "deck": "false"})
        out = run_simulation(sc, tmp_path / f"move{on}.h5", progress=False, figures=False, report=False)
        with h5py.File(out) as f:
            t = f["time"][...]
            res[on] = f["elements/stress"][:, 0, 1, 1]  # bottom sigma_yy
    xs = -0.5 + 1.5 * t
    on_deck = (xs > 0.0) & (xs < cfg.span)
    line = np.zeros_like(t)
    for k in np.flatnonzero(on_deck):
        line[k] = rmod.static_deck_response(st, np.array([xs[k]]), np.array([0.3]), np.array([1.0e5]),
                                            solver)[3 * mesh.node_ids.size + 6 * e + 4]
    peak = np.max(np.abs(line))
    err_on = np.max(np.abs(res[True] - line)) / peak
    err_off = np.max(np.abs(res[False] - line)) / peak
    assert err_on < 0.03, err_on
    assert err_off > 0.2, err_off
    assert abs(res[True].max() - line.max()) / peak < 0.02


# ------------------------------------------------------------------------------------------------
# the cut-off of the envelopes
# ------------------------------------------------------------------------------------------------

def test_cutoff_error_of_the_envelope_field(plate_model) -> None:
    """What the cut-off of the deck-wide field costs, measured against the direct static solve (a parked
    heavy truck on the 12 m x 6 m plate, 30 modes, the default radius).

    Measured (radius 2.5 m): largest stress error 4.3 % of each component's peak (30 modes alone: 17.6 %;
    radius 3 m: 2.9 %, 6 m: 1.4 %); the largest error relative to the local value among the elements
    stressed above 10 % of the peak is 18 % (12 % at 6 m)
    (the target of 2 % there is NOT met by a local cut-off: beyond a few metres the residual is the
    truncation error of the global modes, which decays slowly; see docs/local_stress.md).  The stored
    histories of the selected nodes and elements do not use the cut-off (exact).
    """
    st, mm100, solver = plate_model
    mm = mm100.select(np.arange(30))
    mesh = st.mesh
    N = mesh.node_ids.size
    x, y, P = truck_wheels(10.5, 0.3, mesh)
    ref = rmod.static_deck_response(st, x, y, P, solver)
    modal = modal_static_outputs(mm, x, y, P)
    cut = rmod.build_residual(st, mm, radius=rmod.DEFAULT_RADIUS, solver=solver)
    approx = modal + cut.evaluate(mesh, x, y, P)
    worst_local = 0.0
    for comp in range(6):
        idx = 3 * N + comp + 6 * np.arange(mesh.element_ids.size)
        err, err_modal = rel_err(approx[idx], ref[idx]), rel_err(modal[idx], ref[idx])
        assert err < 0.05 and err < 0.3 * err_modal, (comp, err, err_modal)
        big = np.abs(ref[idx]) > 0.1 * np.max(np.abs(ref[idx]))
        worst_local = max(worst_local, float(np.max(np.abs(approx[idx] - ref[idx])[big] / np.abs(ref[idx])[big])))
    assert worst_local < 0.2, worst_local
    w = slice(0, 3 * N, 3)
    assert rel_err(approx[w], ref[w]) < 0.004 and rel_err(modal[w], ref[w]) > 0.008


# ------------------------------------------------------------------------------------------------
# selected rows
# ------------------------------------------------------------------------------------------------

def test_selected_rows_order(plate_model) -> None:
    st, _, _ = plate_model
    mesh = st.mesh
    N = mesh.node_ids.size
    rows = selected_rows(mesh, np.array([3, 1]), np.array([2]))
    assert rows.tolist() == [6, 7, 8, 0, 1, 2] + [3 * N + 6 + k for k in range(6)]


# ------------------------------------------------------------------------------------------------
# convergence in the number of modes at the report's element 1087 (prototype)
# ------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_element_1087_peak_converges_with_the_correction(tmp_path) -> None:
    """A heavy truck (listed, 20 m/s, smooth road) crossing the prototype in the left lane, whose right
    wheels pass over element 1087: the peak bottom sigma_xx of element 1087 with 10 / 30 / 100 / 300
    modes, with and without the static correction (stored history, exact residual)."""
    from cosim.pipeline.run import run_simulation
    from cosim.scenario.loading import load_scenario

    from conftest import ROOT

    peaks: dict[tuple[int, bool], float] = {}
    for m in (10, 30, 100, 300):
        for on in (True, False):
            sc = load_scenario(ROOT / "scenarios" / "prototype.toml", [
                f"bridge.n_modes={m}", f"bridge.static_correction={'true' if on else 'false'}",
                "run.duration=1.6", "run.warmup=0.0", "road.roughness=none", "traffic.source=listed",
                "traffic.step=0.01", "output.deck=false", "output.rate=500.0", "output.figures=false",
                'traffic.vehicles=[{ model = "heavy_truck", speed = 20.0, lane = 2, position = 15.0 }]'])
            out = run_simulation(sc, tmp_path / f"t{m}{on}.h5", progress=False, figures=False, report=False)
            with h5py.File(out) as f:
                ids = list(f["elements/ids"][...])
                peaks[m, on] = float(np.max(f["elements/stress"][:, ids.index(1087), 1, 0]))
    logging.getLogger(__name__).info("element 1087 peak bottom sigma_xx [Pa] (modes, corrected): %s", peaks)
    ref = peaks[300, True]
    for m in (30, 100):
        assert abs(peaks[m, True] - ref) / ref < 0.03, peaks
    assert abs(peaks[10, False] - ref) / ref > 0.3, peaks  # the modes alone miss the local bending


def test_selected_residual_of_some_steps_equals_that_of_every_step() -> None:
    """The residual of the selected outputs at some steps of a block (the recorder asks only for the steps its
    output samples use) has the bits of those rows computed for every step; the other rows are zero."""
    from types import SimpleNamespace

    from cosim.response.correction import StaticCorrection

    rng = np.random.default_rng(2)
    mesh = SimpleNamespace(grid_x=np.linspace(0.0, 12.0, 17), grid_y=np.linspace(-3.0, 3.0, 9))
    corr = StaticCorrection(mesh, None, rng.standard_normal((16 * 8, 27, 12)), 3)
    counts = rng.integers(0, 40, 50)
    counts[5] = 0  # a step without contacts on the deck
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    P = int(offsets[-1])
    res = SimpleNamespace(deck_s=rng.uniform(0.0, 12.0, P), deck_y=rng.uniform(-3.0, 3.0, P),
                          deck_force=rng.uniform(1e3, 5e4, P), offsets=offsets)
    full = corr.selected_of_block(res)
    for steps in ([0, 5, 6, 49], list(range(0, 50, 2)), [49], []):
        part = corr.selected_of_block(res, np.array(steps, np.int64))
        assert np.array_equal(part[steps].view(np.int64), full[steps].view(np.int64))
        rest = np.ones(50, bool)
        rest[steps] = False
        assert not part[rest].any()


def test_cutoff_error_is_zero_when_every_mode_is_kept() -> None:
    """With every mode of the model kept the residual is round-off: its cut-off loses nothing (error 0, not the
    ratio of two round-off values), while 10 modes of the same plate leave a cut-off error to measure."""
    st = plmod.build(plmod.PlateData(span=3.0, width=2.0, thickness=0.3, element_size=0.75))
    n_dof = st.fe.reduced()[0].shape[0]
    solver = rmod.StaticSolver(st)
    every = mmod.modal_model_from_structure(st, n_modes=n_dof + 5)
    assert every.n_modes == n_dof
    assert rmod.build_residual(st, every, radius=1.0, solver=solver).cutoff_error == {"displacement": 0.0,
                                                                                        "stress": 0.0}
    some = rmod.build_residual(st, every.select(np.arange(10)), radius=1.0, solver=solver).cutoff_error
    assert some["stress"] > 1e-3
