"""Modal analysis: the prototype bridge, participation, damping, cache, modal files, SAP2000 import, CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cosim.pipeline import bridge as pbridge
from cosim.bridge import beam, modal, prototype, sap2000
from cosim.bridge.modal_io import read_modal, write_modal
from cosim.cli.modes import REPORT_TABLE_3_1, run_modes
from cosim.scenario.model import BridgeConfig
from cosim.bridge.prototype import PrototypeData
from cosim.scenario.loading import loads_scenario
from cosim.core.errors import ConfigError

pytestmark = pytest.mark.verification

SMALL = PrototypeData(spans=(12.0, 15.0), elements_per_span=(6, 8), n_girders=3, strips_between_girders=2)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "modes-cache"))


@pytest.fixture(scope="module")
def proto() -> tuple[prototype.fe.StructureModel, modal.ModalModel]:
    s = prototype.build(PrototypeData())
    return s, modal.modal_model_from_structure(s, n_modes=30)


@pytest.fixture(scope="module")
def small():
    s = prototype.build(SMALL)
    return s, modal.modal_model_from_structure(s, n_modes=10)


# ----------------------------------------------------------------------------------------------
# the prototype
# ----------------------------------------------------------------------------------------------

def test_prototype_mesh_in_report_numbering(proto):
    s, mm = proto
    assert mm.node_ids.size == 1824 and mm.element_ids.size == 1725
    assert mm.grid_x.size == 76 and mm.grid_y.size == 24
    np.testing.assert_allclose(np.diff(mm.grid_x)[[0, 24, 25, 49, 50, 74]], [0.884, 0.884, 1.18, 1.18, 0.884, 0.884])
    np.testing.assert_allclose(np.diff(mm.grid_y)[:5], [0.914, 0.806333, 0.806333, 0.806333, 0.806333], atol=1e-6)
    assert mm.mesh.width == pytest.approx(18.761)
    gx, gy, cols, rows = prototype.grid(PrototypeData())
    assert cols.tolist() == [0, 25, 50, 75]
    assert (rows + 1).tolist() == [2, 5, 8, 11, 14, 17, 20, 23]  # report rows of the girders
    k = mm.mesh.node_index([1102])[0]
    assert mm.node_xyz[k, 0] == pytest.approx(gx[37]) and mm.node_xyz[k, 1] == pytest.approx(gy[14])
    assert gy[13] < mm.node_xyz[k, 1] < gy[16]  # between girders 5 (row 14) and 6 (row 17)
    assert mm.element_nodes[1086].tolist() == [1101, 1102, 1178, 1177]  # element 1087 = strip 15, bay 37
    assert prototype.girder_offset(PrototypeData()) == pytest.approx(0.98, abs=0.01)


def test_prototype_total_mass(proto):
    s, mm = proto
    c = PrototypeData()
    L = sum(c.spans)
    W = 2 * c.overhang + (c.n_girders - 1) * c.girder_spacing
    m = c.deck_density * c.deck_thickness * W * L + c.n_girders * (c.girder_density * c.girder_area + c.superimposed_mass) * L
    np.testing.assert_allclose(mm.total_mass[:3], m, rtol=1e-10)


def test_prototype_mass_normalised(proto):
    s, mm = proto
    full = mm.shapes.reshape(-1, mm.n_modes)  # deck nodes are all FE nodes here
    G = full.T @ (s.fe.M @ full)
    np.testing.assert_allclose(G, np.eye(mm.n_modes), atol=1e-8)
    Kq = full.T @ (s.fe.K @ full)
    np.testing.assert_allclose(np.diag(Kq), mm.omega**2, rtol=1e-8)


def test_prototype_first_modes(proto):
    s, mm = proto
    kinds = list(mm.mode_kind)
    f_vert = mm.frequencies[kinds.index("vertical")]
    assert 5.0 <= f_vert <= 5.8  # measured 5.450 Hz (report 5.425)
    f_long = mm.frequencies[kinds.index("longitudinal")]
    assert f_long == pytest.approx(1.704, rel=0.10)  # measured 1.702 Hz
    assert kinds[0] == "longitudinal"
    assert "torsional" in kinds[:10] and "lateral" in kinds[:10]
    f_tors = mm.frequencies[kinds.index("torsional")]
    assert 5.0 <= f_tors <= 5.8  # measured 5.365 Hz (docs/prototype.md)
    # the first longitudinal mode is the rigid deck on the bearing springs: sqrt(sum k / M) / 2 pi
    c = PrototypeData()
    f_rigid = np.sqrt(c.n_girders * 4 * c.bearing_longitudinal / mm.total_mass[0]) / (2 * np.pi)
    assert f_long == pytest.approx(f_rigid, rel=0.01)
    assert mm.effective_mass[0, 0] / mm.total_mass[0] > 0.99


def test_prototype_participation_bounds(proto):
    s, mm = proto
    ratio = mm.effective_mass.sum(0) / mm.total_mass
    assert np.all(ratio <= 1.0 + 1e-9)
    assert ratio[0] > 0.99 and ratio[1] > 0.9  # longitudinal and lateral captured in 30 modes
    lat = int(np.argmax(mm.effective_mass[:, 1]))
    assert mm.mode_kind[lat] == "lateral"


def test_bending_only_deck_loses_composite_action(proto):
    """Without the membrane the deck does not act with the eccentric girders (docs/prototype.md)."""
    s, mm = proto
    b = modal.modal_model_from_structure(prototype.build(PrototypeData(), membrane=False), max_frequency=4.5)
    fv_full = mm.frequencies[list(mm.mode_kind).index("vertical")]
    fv_bend = b.frequencies[list(b.mode_kind).index("vertical")]
    assert fv_bend < 0.8 * fv_full  # measured 5.450 Hz -> 3.868 Hz
    assert 3.4 < fv_bend < 4.2


# ----------------------------------------------------------------------------------------------
# damping, solve options, cache, config
# ----------------------------------------------------------------------------------------------

def test_rayleigh_damping_through_two_frequencies():
    f = np.array([1.0, 2.0, 5.0, 10.0, 20.0])
    z = modal.damping_ratios(2 * np.pi * f, "rayleigh", 0.03, (2.0, 10.0))
    assert z[1] == pytest.approx(0.03) and z[3] == pytest.approx(0.03)
    assert z[2] < 0.03 and z[0] > 0.03 and z[4] > 0.03
    np.testing.assert_array_equal(modal.damping_ratios(2 * np.pi * f, "constant", 0.02), 0.02)


def test_max_frequency_returns_all_modes_below():
    s = beam.build((30.0,), 4.865e10, 18358.0, 10.0, elements_per_span=60)
    K, M = s.fe.reduced()
    w2, _ = modal.solve_modes(K, M, max_frequency=60.0)
    f = np.sqrt(w2) / (2 * np.pi)
    exact = (np.arange(1, 20) * np.pi / 30.0) ** 2 * np.sqrt(4.865e10 / 18358.0) / (2 * np.pi)
    assert f.size == np.sum(exact < 60.0)
    assert f.max() < 60.0


def _beam_cfg(**kw) -> BridgeConfig:
    sc = loads_scenario("[bridge]\nmodel = \"beam\"\nspans = [20.0, 25.0]\nn_modes = 6\n" +
                        "".join(f"{k} = {v}\n" for k, v in kw.items()))
    return sc.bridge


def test_cache_second_run_does_not_solve(monkeypatch, tmp_path):
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path))
    cfg = _beam_cfg()
    mm1 = pbridge.modal_model_from_config(cfg)
    assert len(list(tmp_path.glob("beam-*.h5"))) == 1

    def boom(*a, **k):
        raise AssertionError("solved again")

    monkeypatch.setattr(modal, "solve_modes", boom)
    mm2 = pbridge.modal_model_from_config(cfg)
    np.testing.assert_array_equal(mm1.frequencies, mm2.frequencies)
    np.testing.assert_array_equal(mm1.shapes, mm2.shapes)
    # damping is applied after the cache: no re-solve
    mm3 = pbridge.modal_model_from_config(_beam_cfg(damping_ratio=0.05))
    np.testing.assert_array_equal(mm3.damping, 0.05)
    # another input is another key
    assert pbridge.cache_key(_beam_cfg(EI=1.0e10)) != pbridge.cache_key(cfg)
    with pytest.raises(AssertionError, match="solved again"):
        pbridge.modal_model_from_config(_beam_cfg(EI=1.0e10))


def test_beam_config_and_modal_model():
    mm = pbridge.modal_model_from_config(_beam_cfg(), None)
    assert mm.kind == "beam" and mm.n_modes == 6
    assert set(mm.mode_kind) == {"vertical"}
    ds = mm.shape_at(np.array([10.0, 10.0]), np.array([-4.0, 4.5]))
    np.testing.assert_allclose(ds.w[0], ds.w[1])
    assert ds.on_deck.tolist() == [True, True]
    assert not mm.shape_at(np.array([10.0]), np.array([5.5])).on_deck[0]  # width 10 m: |y| <= 5


def test_config_errors():
    with pytest.raises(ConfigError, match="elements_per_span"):
        loads_scenario("[bridge.prototype]\nspans = [20.0, 30.0]\n")
    with pytest.raises(ConfigError, match="supports"):
        loads_scenario("[bridge]\nmodel = \"beam\"\nspans = [20.0]\nsupports = [\"pinned\"]\n")
    with pytest.raises(ConfigError, match="bridge.prototype.deck_nu"):
        loads_scenario("[bridge.prototype]\ndeck_nu = 0.7\n")
    sc = loads_scenario("[bridge.prototype]\nspans = [20.0, 30.0]\nelements_per_span = [10, 10]\n")
    assert sc.bridge.length == pytest.approx(50.0)


# ----------------------------------------------------------------------------------------------
# modal files and SAP2000 tables
# ----------------------------------------------------------------------------------------------

def test_modal_file_round_trip(small, tmp_path):
    s, mm = small
    p = write_modal(mm, tmp_path / "m.h5")
    back = read_modal(p)
    np.testing.assert_array_equal(back.frequencies, mm.frequencies)
    np.testing.assert_array_equal(back.shapes, mm.shapes)
    np.testing.assert_array_equal(back.stress, mm.stress)
    np.testing.assert_array_equal(back.element_nodes, mm.element_nodes)
    np.testing.assert_array_equal(back.participation, mm.participation)
    assert back.mode_kind == mm.mode_kind
    x, y = np.array([3.3, 20.1]), np.array([0.4, -2.0])
    np.testing.assert_array_equal(back.shape_at(x, y).w, mm.shape_at(x, y).w)
    sc = loads_scenario(f"[bridge]\nmodel = \"modal-file\"\npath = \"{p.name}\"\nn_modes = 4\n", source=tmp_path / "s.toml")
    got = pbridge.modal_model_from_config(sc.bridge, sc.base_dir)
    np.testing.assert_array_equal(got.frequencies, mm.frequencies[:4])
    with pytest.raises(ValueError, match="not a cosim modal file"):
        import h5py

        with h5py.File(tmp_path / "bad.h5", "w") as f:
            f["x"] = 1
        read_modal(tmp_path / "bad.h5")


@pytest.mark.parametrize("delimiter", ["\t", ","])
def test_sap2000_tables_import_reproduces_modes(small, tmp_path, delimiter):
    s, mm = small
    path = sap2000.write_tables(mm, tmp_path / "modes.txt", delimiter=delimiter, extra_joints=5)
    imp = sap2000.import_tables(path, deck_E=mm.deck_E, deck_nu=mm.deck_nu, deck_h=mm.deck_h)
    np.testing.assert_allclose(imp.frequencies, mm.frequencies, rtol=1e-13)
    np.testing.assert_allclose(imp.grid_x, mm.grid_x, atol=1e-9)
    np.testing.assert_allclose(imp.grid_y, mm.grid_y, atol=1e-9)
    np.testing.assert_allclose(imp.shapes, mm.shapes, rtol=1e-12, atol=1e-14 * np.abs(mm.shapes).max())
    np.testing.assert_allclose(imp.stress, mm.stress, rtol=1e-9, atol=1e-9 * np.abs(mm.stress).max())
    assert imp.mode_kind == mm.mode_kind


def test_sap2000_import_errors(small, tmp_path):
    s, mm = small
    path = sap2000.write_tables(mm, tmp_path / "modes.txt")
    lines = path.read_text().splitlines()
    cut = lines.index('TABLE:  "Joint Displacements"')
    (tmp_path / "nodisp.txt").write_text("\n".join(lines[:cut]) + "\n")
    with pytest.raises(ValueError, match="Joint Displacements"):
        sap2000.import_tables(tmp_path / "nodisp.txt")
    # drop one deck joint: no longer a structured grid
    start = lines.index('TABLE:  "Joint Coordinates"') + 3
    holed = lines[:start] + lines[start + 1:]
    (tmp_path / "holed.txt").write_text("\n".join(holed) + "\n")
    with pytest.raises(ValueError):
        sap2000.import_tables(tmp_path / "holed.txt")


def test_modes_per_file_folder(small, tmp_path):
    """Tables in separate files of one folder, with a title-less table, import the same."""
    s, mm = small
    text = sap2000.write_tables(mm, tmp_path / "all.txt").read_text()
    blocks = text.split("\n\n")
    d = tmp_path / "export"
    d.mkdir()
    for k, b in enumerate(blocks):
        body = b.splitlines()
        if k == 1:
            body = body[1:]  # no title line
        (d / f"t{k}.txt").write_text("\n".join(body) + "\n")
    imp = sap2000.import_tables(d)
    np.testing.assert_allclose(imp.frequencies, mm.frequencies, rtol=1e-13)


# ----------------------------------------------------------------------------------------------
# the command
# ----------------------------------------------------------------------------------------------

def test_run_modes_json(capsys):
    sc = loads_scenario("[bridge]\nmodel = \"beam\"\nspans = [25.0]\nn_modes = 4\n")
    assert run_modes(sc, True, None) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"frequencies_hz", "periods_s", "participation", "mode_kind"}
    f = np.array(out["frequencies_hz"])
    exact = (np.arange(1, 5) * np.pi / 25.0) ** 2 * np.sqrt(4.865e10 / 18358.0) / (2 * np.pi)
    np.testing.assert_allclose(f, exact, rtol=1e-3)
    np.testing.assert_allclose(np.array(out["periods_s"]), 1 / f)
    assert len(out["participation"]) == 4 and all(len(r) == 6 for r in out["participation"])


def test_run_modes_prototype_table_and_plots(capsys, tmp_path, proto):
    s, mm = proto
    sc = loads_scenario("[bridge]\nmodel = \"prototype\"\nn_modes = 12\n")
    # seed the cache with the fixture's solve (same inputs), so the command does not solve again
    write_modal(mm.select(np.arange(12)), pbridge.cache_dir() / f"prototype-{pbridge.cache_key(sc.bridge)[:20]}.h5")
    assert run_modes(sc, False, tmp_path / "plots", export=tmp_path / "proto.h5") == 0
    out = capsys.readouterr().out
    assert "report" in out and f"{REPORT_TABLE_3_1[1][1]:7.3f}" in out
    assert (tmp_path / "plots" / "mode_01.png").exists() and (tmp_path / "plots" / "modes_overview.png").exists()
    back = read_modal(tmp_path / "proto.h5")
    np.testing.assert_allclose(back.frequencies, mm.frequencies[:12], rtol=1e-8)


def test_exported_modes_keep_support_and_girder_lines(tmp_path, proto):
    """``cosim modes --export`` keeps the prototype's support and girder lines, so a run from the file has the
    prototype's spans (22.1 + 29.5 + 22.1 m, report Sec. 3) and default output nodes, not one 73.7 m span."""
    from cosim.pipeline.setup import representative_nodes, structure_lines

    s, mm = proto
    sc = loads_scenario("[bridge]\nmodel = \"prototype\"\nn_modes = 12\n")
    write_modal(mm.select(np.arange(12)), pbridge.cache_dir() / f"prototype-{pbridge.cache_key(sc.bridge)[:20]}.h5")
    assert run_modes(sc, True, None, export=tmp_path / "proto.h5") == 0
    back = read_modal(tmp_path / "proto.h5")
    np.testing.assert_allclose(back.support_x, [0.0, 22.1, 51.6, 73.7], atol=1e-9)
    assert back.girder_y.size == PrototypeData().n_girders
    np.testing.assert_allclose(np.diff(back.girder_y), np.diff(back.girder_y)[0])
    np.testing.assert_allclose(back.girder_y.mean(), 0.0, atol=1e-9)
    sf = loads_scenario(f"[bridge]\nmodel = \"modal-file\"\npath = \"proto.h5\"\n", source=tmp_path / "s.toml")
    from_file = pbridge.modal_model_from_config(sf.bridge, sf.base_dir)
    built = pbridge.modal_model_from_config(sc.bridge)
    for a, b in zip(structure_lines(sf, from_file), structure_lines(sc, built)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(representative_nodes(from_file, structure_lines(sf, from_file)[0]),
                    representative_nodes(built, structure_lines(sc, built)[0])):
        np.testing.assert_array_equal(a, b)
    # a modal file without the lines (another program's) still runs, with the deck ends as supports
    plain = write_modal(dataclasses.replace(back, support_x=None, girder_y=None), tmp_path / "plain.h5")
    mp = read_modal(plain)
    assert mp.support_x is None and mp.girder_y is None
    np.testing.assert_allclose(structure_lines(sf, mp)[0], [0.0, 73.7], atol=1e-9)
