"""The memory of the selected histories (``output.nodes``, ``output.elements``).

Their exact residual is ``E x 12 x k`` float64 for ``k = 3 nodes + 6 elements`` outputs (every node and element of
the prototype: 2.6 GB), built in chunks of outputs and read from its cache a few elements at a time, with the
bits of one build of all of them. ``cosim validate`` and ``cosim run`` estimate the run's peak
(:func:`cosim.pipeline.bridge.history_memory_bytes`) and refuse one that exceeds the machine's memory, naming the
file, the key, the counts and the estimate (the machine's memory is patched small here, so the verdict does not
depend on the machine the tests run on).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from conftest import ROOT

from cosim.bridge import modal as mmod
from cosim.bridge import plate as plmod
from cosim.bridge import residual as rmod
from cosim.cli.main import main
from cosim.pipeline import bridge as pb

PROTO = ROOT / "scenarios" / "prototype.toml"
GiB = 2**30


def _with_outputs(tmp_path, name: str, nodes: list[int] | None, elements: list[int] | None):
    """The prototype scenario with these ``output.nodes`` / ``output.elements`` (None: the file's own)."""
    text = PROTO.read_text()
    if nodes is not None:
        text = text.replace("nodes = [1077, 1102, 1127]", f"nodes = {nodes}")
    if elements is not None:
        text = text.replace("elements = [1062, 1087, 1112]", f"elements = {elements}")
    path = tmp_path / name
    path.write_text(text)
    return path


def pb_mesh():
    """The prototype's deck mesh."""
    from cosim.pipeline.setup import deck_mesh
    from cosim.scenario import load_scenario

    return deck_mesh(load_scenario(PROTO))


def _machine(monkeypatch, gib: float) -> None:
    monkeypatch.setattr(pb, "available_memory", lambda: gib * GiB)


def test_validate_refuses_histories_beyond_the_machine(tmp_path, capsys, monkeypatch) -> None:
    """600 elements (3609 outputs: about 1.1 GiB at the peak) on a machine of 0.8 GiB: refused, naming the file, the
    key, the counts and the estimate; every node (a nodes-only list) names output.nodes."""
    _machine(monkeypatch, 0.8)
    bad = _with_outputs(tmp_path, "elements.toml", None, list(range(1, 601)))
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: output.elements:" in err
    assert "3 nodes and 600 elements" in err and "3609 outputs" in err and "GiB at the run's peak" in err
    assert "0.8 GiB of this machine" in err
    need = pb.history_memory_bytes(pb_mesh(), 3, 600)["total"] / GiB
    assert f"{need:.1f} GiB" in err
    nodes = _with_outputs(tmp_path, "nodes.toml", list(range(1, 1825)), None)
    assert main(["validate", str(nodes)]) == 2
    err = capsys.readouterr().err
    assert f"{nodes}: output.nodes:" in err and "1824 nodes and 3 elements" in err


def test_run_refuses_before_it_writes_anything(tmp_path, capsys, monkeypatch) -> None:
    """``cosim run`` gives the verdict of ``cosim validate`` before its loop and leaves no file."""
    _machine(monkeypatch, 0.8)
    bad = _with_outputs(tmp_path, "elements.toml", None, list(range(1, 601)))
    out = tmp_path / "r.h5"
    assert main(["-q", "run", str(bad), "-o", str(out), "--no-figures", "--no-report"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: output.elements:" in err and "600 elements" in err
    assert not out.exists() and not (tmp_path / "r.partial.h5").exists()


def test_the_main_job_passes(tmp_path, caplog, monkeypatch) -> None:
    """The main job's three nodes and three elements (estimated 0.43 GiB; 0.41 GiB measured) pass on this machine
    and without a warning on a machine of 1 GiB."""
    assert main(["validate", str(PROTO)]) == 0
    _machine(monkeypatch, 1.0)
    with caplog.at_level(logging.WARNING, logger="cosim.pipeline.bridge"):
        assert main(["validate", str(PROTO)]) == 0
    assert not [r for r in caplog.records if "full histories" in r.getMessage()]


def test_a_warning_above_half_the_machine(tmp_path, caplog, monkeypatch) -> None:
    """Between half the machine and all of it: valid, with a warning naming the key and the estimate."""
    path = _with_outputs(tmp_path, "some.toml", None, list(range(1, 301)))
    need = pb.history_memory_bytes(pb_mesh(), 3, 300)["total"]
    monkeypatch.setattr(pb, "available_memory", lambda: need / 0.75)
    with caplog.at_level(logging.WARNING, logger="cosim.pipeline.bridge"):
        assert main(["validate", str(path)]) == 0
    msgs = [r.getMessage() for r in caplog.records if "full histories" in r.getMessage()]
    assert len(msgs) == 1 and "output.elements" in msgs[0] and "300 elements" in msgs[0] and "50 %" in msgs[0]


def test_the_estimate_of_every_node_and_element() -> None:
    """What :func:`history_memory_bytes` counts for every node and element of the prototype: the residual to the
    byte, the total within 20 % of the 3.06 GiB measured (docs/performance.md); without the correction no residual."""
    mesh = pb_mesh()
    N, E = mesh.node_ids.size, mesh.element_ids.size
    est = pb.history_memory_bytes(mesh, N, E)
    assert est["residual"] == 8 * E * 12 * (3 * N + 6 * E)
    assert abs(est["total"] / GiB - 3.06) < 0.2 * 3.06
    assert est["total"] == est["base"] + est["residual"] + max(est["build"], est["loop"])
    modal_only = pb.history_memory_bytes(mesh, N, E, correction=False)
    assert modal_only["residual"] == 0 and modal_only["build"] == 0 and modal_only["total"] < 0.25 * est["total"]


@pytest.fixture(scope="module")
def plate():
    st = plmod.build(plmod.PlateData(span=12.0, width=6.0, thickness=0.3, element_size=0.75))
    mm = mmod.modal_model_from_structure(st, n_modes=30)
    return st, mm, rmod.StaticSolver(st)


def test_the_chunked_build_has_the_bits_of_one_build(plate, monkeypatch) -> None:
    """Every output of the plate in chunks of about 100 (none of one output) against one call for all of them."""
    st, mm, solver = plate
    mesh = mm.mesh
    rows = np.arange(3 * mesh.node_ids.size + 6 * mesh.element_ids.size)
    monkeypatch.setattr(pb, "SELECTED_CHUNK_BYTES", 100 * pb.selected_build_bytes(mesh))
    chunks = pb._selected_chunks(mesh, rows.size)
    assert len(chunks) > 5 and min(map(len, chunks)) >= 4
    assert np.concatenate(chunks).tolist() == rows.tolist()
    one = rmod.selected_residual(st, mm, rows, solver)
    built = pb._selected_build(st, mm, rows, solver)
    assert built.shape == (mesh.element_ids.size, 12, rows.size) and built.flags.c_contiguous
    assert np.array_equal(built, one.transpose(0, 2, 1))


def test_the_cache_file_is_what_np_save_writes(tmp_path, monkeypatch) -> None:
    """The streamed cache file has the bytes of ``np.save`` of the (E, ns, 12) array and reads back into its
    (E, 12, ns) transpose; another shape is a miss (None), a truncated file an error."""
    rng = np.random.default_rng(3)
    arr = rng.standard_normal((37, 11, 12))  # (E, ns, 12)
    monkeypatch.setattr(pb, "SELECTED_CHUNK_BYTES", 8 * 12 * 11 * 8 * 5)  # five elements per read and write
    mine, ref = tmp_path / "mine.npy", tmp_path / "ref.npy"
    pb._selected_save(mine, np.ascontiguousarray(arr.transpose(0, 2, 1)))
    np.save(ref, arr)
    assert mine.read_bytes() == ref.read_bytes()
    back = pb._selected_load(mine, 11)
    assert back.flags.c_contiguous and np.array_equal(back, arr.transpose(0, 2, 1))
    assert pb._selected_load(mine, 12) is None
    mine.write_bytes(mine.read_bytes()[:-8])
    with pytest.raises(ValueError, match="truncated"):
        pb._selected_load(mine, 11)
