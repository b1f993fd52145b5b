"""Guards of the site readers found by an edge-case sweep: each bad file is refused before any work with a
:class:`ConfigError` that names the file (and line), the column and the value.

* a gap between the count intervals (missing data; a count of 0 is a measured zero) and an overlap;
* a WIM CSV without ``axle_spacings`` (no wrong "did you mean"/"misspelled" hint);
* unknown or missing vehicle classes, naming their column;
* a lane and class given twice in a spot-speed file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.core.errors import ConfigError
from cosim.site.counts import read_counts
from cosim.site.speeds import read_spot_speeds
from cosim.site.wim import read_wim_csv

COUNTS_HEADER = "interval_start,interval_end,lane,class,count\n"


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ---------------------------------------------------------------------------
# counts: gaps and overlaps
# ---------------------------------------------------------------------------


def test_counts_gap_is_refused(tmp_path):
    # 07:15-07:30 has a line (a measured zero), 07:30-07:45 has none: a hole inside the counted span
    p = write(tmp_path, "counts.csv", COUNTS_HEADER
              + "2024-05-14T07:00:00,2024-05-14T07:15:00,1,2,3\n"
              + "2024-05-14T07:15:00,2024-05-14T07:30:00,1,2,0\n"
              + "2024-05-14T07:45:00,2024-05-14T08:00:00,1,2,4\n")
    with pytest.raises(ConfigError) as e:
        read_counts(p, 1)
    err = e.value
    assert err.source == f"{p} line 4"
    assert err.key == "interval_start" and err.value == "2024-05-14T07:45:00"
    # the first missing interval: from the end of line 3 to the start of line 4
    assert "gap" in err.message and "[2024-05-14T07:30:00, 2024-05-14T07:45:00)" in err.message
    assert "line 3" in err.message
    assert str(p) in str(err) and "interval_start" in str(err)


def test_counts_gap_reports_the_first_one(tmp_path):
    # lines out of time order, two gaps: the earliest is named
    p = write(tmp_path, "counts.csv", COUNTS_HEADER
              + "3600,4500,1,2,1\n"
              + "0,900,1,2,1\n"
              + "1800,2700,1,9,1\n")
    with pytest.raises(ConfigError) as e:
        read_counts(p, 2)
    assert e.value.source == f"{p} line 4"
    assert e.value.key == "interval_start" and e.value.value == "1800"
    assert "[900, 1800)" in e.value.message and "line 3" in e.value.message


def test_counts_zero_counts_and_missing_cells_are_not_gaps(tmp_path):
    # a whole interval of zeros and a (lane, class) without a line inside a listed interval: both measured zeros
    p = write(tmp_path, "counts.csv", COUNTS_HEADER
              + "0,900,1,2,5\n0,900,2,9,1\n"
              + "900,1800,1,2,0\n"
              + "1800,5400,2,2,7\n")
    c = read_counts(p, 2)
    np.testing.assert_array_equal(c.start, [0, 900, 1800])
    np.testing.assert_array_equal(c.end, [900, 1800, 5400])
    assert c.count[0, 0].tolist() == [5, 0, 0] and c.count[1, 1].tolist() == [1, 0, 0]


def test_counts_overlap_is_refused(tmp_path):
    p = write(tmp_path, "counts.csv", COUNTS_HEADER + "0,3600,1,2,4\n900,1800,1,9,1\n")
    with pytest.raises(ConfigError) as e:
        read_counts(p, 1)
    assert e.value.source == f"{p} line 3"
    assert e.value.key == "interval_start" and e.value.value == 900.0
    assert "overlaps" in e.value.message and "line 2" in e.value.message


# ---------------------------------------------------------------------------
# WIM CSV: a missing column
# ---------------------------------------------------------------------------


def test_wim_missing_axle_spacings_names_it(tmp_path):
    p = write(tmp_path, "wim.csv", "time,lane,speed,class,gross_weight,axle_weights\n"
                                   "0,1,20,9,100000,50000;50000\n")
    with pytest.raises(ConfigError) as e:
        read_wim_csv(p, 1)
    err = e.value
    assert err.source == f"{p} line 1"
    assert err.key == "axle_spacings" and err.value is None
    assert "'axle_spacings' missing" in err.message
    # no suggestion that a column that is there (axle_weights) is a misspelling
    assert "misspelled" not in err.message and "did you mean" not in err.message
    assert "axle_weights" in err.message  # listed as a column the header has
    assert str(p) in str(err)


def test_misspelled_column_still_suggests(tmp_path):
    p = write(tmp_path, "wim.csv", "time,lane,speed,class,gross_weight,axle_weights,axle_spacing\n"
                                   "0,1,20,9,100000,50000;50000,4\n")
    with pytest.raises(ConfigError) as e:
        read_wim_csv(p, 1)
    assert e.value.source == f"{p} line 1"
    assert e.value.key == "axle_spacing" and e.value.value == "axle_spacing"
    assert "did you mean 'axle_spacings'" in e.value.message


# ---------------------------------------------------------------------------
# classes: the column they come from
# ---------------------------------------------------------------------------


def test_counts_unknown_class_names_its_column(tmp_path):
    p = write(tmp_path, "counts.csv", "lane,interval_start,class,interval_end,count\n1,0,14,900,3\n")
    with pytest.raises(ConfigError) as e:
        read_counts(p, 1)
    err = e.value
    assert err.source == f"{p} line 2"
    assert err.key == "class" and err.value == "14"
    assert "unknown class (column 3)" in err.message
    assert str(p) in str(err)


def test_speeds_unknown_class_names_its_column(tmp_path):
    p = write(tmp_path, "speeds.csv", "class,lane,mean,sd\nbus,1,20,1\n")
    with pytest.raises(ConfigError) as e:
        read_spot_speeds(p, 1)
    assert e.value.source == f"{p} line 2"
    assert e.value.key == "class" and e.value.value == "bus"
    assert "unknown class (column 1)" in e.value.message


@pytest.mark.parametrize("header, row, key, cols", [
    ("time,lane,speed,class,axles,gross_weight,axle_weights,axle_spacings\n", "0,1,20,,,100000,50000;50000,4\n",
     "class, axles", "columns 4, 5"),
    ("time,lane,speed,axles,gross_weight,axle_weights,axle_spacings\n", "0,1,20,,100000,50000;50000,4\n",
     "axles", "column 4"),
])
def test_wim_no_class_names_the_columns(tmp_path, header, row, key, cols):
    # without a class column the error must not name one
    p = write(tmp_path, "wim.csv", header + row)
    with pytest.raises(ConfigError) as e:
        read_wim_csv(p, 1)
    assert e.value.source == f"{p} line 2"
    assert e.value.key == key and e.value.value == ""
    assert cols in e.value.message and "give the class or the axle count" in e.value.message


# ---------------------------------------------------------------------------
# spot speeds: duplicate lines
# ---------------------------------------------------------------------------


def test_speeds_duplicate_line_is_refused(tmp_path):
    p = write(tmp_path, "speeds.csv", "# units: speed=km/h\nlane,class,mean,sd\n1,2,72,7\n2,2,80,7\n1,9,70,5\n1,2,75,7\n")
    with pytest.raises(ConfigError) as e:
        read_spot_speeds(p, 2)
    err = e.value
    assert err.source == f"{p} line 6"
    assert err.key == "lane, class" and err.value == ("1", "2")
    assert "duplicate" in err.message and "lines 3 and 6" in err.message
    assert str(p) in str(err)


def test_speeds_duplicate_of_one_class_written_two_ways(tmp_path):
    p = write(tmp_path, "speeds.csv", "lane,class,p15,p85\n1,9,18,22\n1,9.0,19,23\n")
    with pytest.raises(ConfigError) as e:
        read_spot_speeds(p, 1)
    assert e.value.source == f"{p} line 3"
    assert e.value.key == "lane, class" and e.value.value == ("1", "9.0")
    assert "lines 2 and 3" in e.value.message


def test_speeds_labels_of_one_model_class_still_pool(tmp_path):
    # "2" and "car" are different labels of the model class car: they pool, not a duplicate
    p = write(tmp_path, "speeds.csv", "lane,class,mean,sd,n\n1,2,20,1,3\n1,car,24,1,1\n")
    s = read_spot_speeds(p, 1)
    assert [e.line for e in s.entries] == [2, 3]


# ---------------------------------------------------------------------------
# the scenario's class overrides name their own keys
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("table, key, value", [
    ("by_axles = { 2 = 25 }", "traffic.site.by_axles.2", 25),
    ("classes = { 4 = \"bus\" }", "traffic.site.classes.4", "bus"),
])
def test_site_class_overrides_name_their_key(tmp_path, table, key, value):
    from cosim.scenario.loading import loads_scenario

    site = Path(__file__).resolve().parents[1] / "scenarios" / "site"
    text = (f'[traffic]\nsource = "site"\nspeed_limit = 22.22\n[traffic.site]\n'
            f'counts = "{(site / "counts.csv").as_posix()}"\nwim = "{(site / "wim.csv").as_posix()}"\n'
            f'start = "07:00"\n{table}\n')
    with pytest.raises(ConfigError) as e:
        loads_scenario(text, tmp_path / "s.toml")
    assert e.value.key == key and e.value.value == value
    assert str(e.value.source).endswith("s.toml") and "model." not in str(e.value)
