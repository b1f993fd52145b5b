"""What a study tabulates for a run equals what the run's own report shows.

``node.ID.*`` and ``element.ID.*`` of the nodes and elements with histories are the exact extremes over every
structural step (``/nodes/displacement_min`` ..., the modes plus the full residual), as in the run's report
(:func:`cosim.io.summary.node_extremes`), not the deck envelopes, whose static correction is cut off at
``bridge.correction_radius`` (on the prototype up to 40 % off at the representative elements).  A node or
element without histories still takes its envelope.  A real run (plate, a listed heavy truck) and its HDF5 file.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from cosim.io import summary as S
from cosim.io.reader import Results
from cosim.pipeline.run import run_simulation
from cosim.scenario.loading import load_scenario
from cosim.study.worker import tabulate

PLATE = """
format_version = 1
[run]
name = "plate-truck"
duration = 0.6
warmup = 0.0
dt = 0.002
output = "{out}"
[bridge]
model = "plate"
n_modes = 6
[road]
roughness = "none"
approach_length = 5.0
[traffic]
source = "listed"
lanes = 2
step = 0.01
[[traffic.vehicles]]
model = "heavy_truck"
speed = 20.0
lane = 0
enter = 0.0
position = 2.0
[output]
rate = 100.0
figures = false
"""


@pytest.fixture(scope="module")
def plate_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("tabulate")
    toml = tmp / "plate.toml"
    out = tmp / "plate.h5"
    toml.write_text(PLATE.format(out=out.as_posix()))
    return run_simulation(load_scenario(toml), out, progress=False, figures=False, report=False)


@pytest.mark.e2e
def test_tabulated_extremes_are_the_exact_ones_of_the_report(plate_run) -> None:
    with h5py.File(plate_run, "r") as f:
        nid = int(f["nodes/ids"][0])
        eid = int(f["elements/ids"][0])
        exact_node = np.maximum(np.abs(f["nodes/displacement_min"][0]), np.abs(f["nodes/displacement_max"][0]))
        exact_elem = np.maximum(np.abs(f["elements/stress_min"][0]), np.abs(f["elements/stress_max"][0]))
        node_ids = f["bridge/deck/node_ids"][()].tolist()
        elem_ids = f["bridge/deck/element_ids"][()].tolist()
        env_node = np.maximum(np.abs(f["envelopes/displacement_min"][node_ids.index(nid)]),
                              np.abs(f["envelopes/displacement_max"][node_ids.index(nid)]))
        env_elem = np.maximum(np.abs(f["envelopes/stress_min"][elem_ids.index(eid)]),
                              np.abs(f["envelopes/stress_max"][elem_ids.index(eid)]))
    names = [f"node.{nid}.vertical", f"element.{eid}.top.sigma_xx", f"element.{eid}.bottom.sigma_yy",
             f"element.{eid}.top.tau_xy"]
    t = tabulate(plate_run, names)
    assert t[names[0]] == float(exact_node[0])
    assert t[names[1]] == float(exact_elem[0, 0])
    assert t[names[2]] == float(exact_elem[1, 1])
    assert t[names[3]] == float(exact_elem[0, 2])
    # the envelopes differ here (the cut-off residual): the test would not see the wrong source otherwise
    assert float(env_node[0]) != float(exact_node[0])
    assert abs(float(env_elem[0, 0]) / float(exact_elem[0, 0]) - 1.0) > 1e-3
    # and the run's report shows the same numbers
    with Results(plate_run) as r:
        node_row = next(row for row in S.node_extremes(r) if row["id"] == nid)
        elem_row = next(row for row in S.element_extremes(r) if row["id"] == eid and row["surface"] == "top")
    assert node_row["source"] == "every step"
    assert t[names[0]] == node_row["vertical"] and t[names[1]] == elem_row["sigma_xx"]


@pytest.mark.e2e
def test_a_node_without_histories_takes_its_envelope(plate_run) -> None:
    with h5py.File(plate_run, "r") as f:
        hist = set(f["nodes/ids"][()].tolist())
        node_ids = f["bridge/deck/node_ids"][()].tolist()
        nid = next(n for n in node_ids if n not in hist)
        i = node_ids.index(nid)
        env = max(abs(float(f["envelopes/displacement_min"][i, 0])), abs(float(f["envelopes/displacement_max"][i, 0])))
    assert tabulate(plate_run, [f"node.{nid}.vertical"])[f"node.{nid}.vertical"] == env


def test_a_tabulated_class_that_never_crossed_is_named() -> None:
    """``dlc.car`` on runs in which no car crossed gave an empty column without a word; a failed run's missing
    values do not count, and a column with one value is not empty."""
    from cosim.study.table import empty_columns

    nan = float("nan")
    rows = [{"status": "complete", "dlc.car": nan, "dlc.heavy_truck": 0.08, "node.1102.vertical": nan},
            {"status": "complete", "dlc.car": None, "dlc.heavy_truck": nan, "node.1102.vertical": 1.5e-4},
            {"status": "failed", "dlc.car": 0.1, "extreme_emtl": 1.0}]
    names = ["dlc.car", "dlc.heavy_truck", "node.1102.vertical", "extreme_emtl"]
    assert empty_columns(names, rows) == [
        "dlc.car: no value (no vehicle of class 'car' was on the bridge in any of the 2 complete runs)",
        "extreme_emtl: no value (none of the 2 complete runs' results files holds it)"]
    assert empty_columns(names, rows[2:]) == []
