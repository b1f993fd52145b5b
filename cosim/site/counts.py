"""Site counts per lane, class and interval.

File (``docs/site_data.md``): CSV with the columns ``interval_start,
interval_end, lane, class, count``.  Times are seconds from the start of the
day or ISO 8601 date-times; intervals may have any length (15 min, 1 h) and
are replayed in time order as a day profile; they must cover the span from the
first to the last without a gap or an overlap.  Lanes are numbered from 1 (the
rightmost, slow lane) to the number of lanes; ``class`` is an FHWA class
number or a model class name (:mod:`cosim.site.classes`).
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.core.errors import ConfigError
from cosim.site import tables
from cosim.site.classes import DEFAULT_CLASS_MAP, ClassMap

log = logging.getLogger(__name__)

GAP_TOLERANCE: float = 1.0e-6
"""Largest difference [s] between an interval's end and the next interval's start that still counts as
contiguous (round-off of ``hh:mm:ss.f`` times); more is a gap in the counts."""


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Counts:
    """Counts per lane x class x interval (all arrays read-only).

    Attributes
    ----------
    source
        The file the counts came from.
    n_lanes
        Number of lanes; lane index 0 is the rightmost lane (file lane 1).
    classes
        Class labels as in the file (``"2"``, ``"9"``, ``"car"``), sorted by FHWA
        number then name.
    model_classes
        The model class of each label.
    start, end
        (n_intervals,) interval bounds [s] from the start of the day, in time
        order, not overlapping.
    count
        (n_lanes, n_classes, n_intervals) vehicles counted (int64).
    """

    source: str
    n_lanes: int
    classes: tuple[str, ...]
    model_classes: tuple[str, ...]
    start: np.ndarray
    end: np.ndarray
    count: np.ndarray

    def __post_init__(self) -> None:
        for name in ("start", "end", "count"):
            object.__setattr__(self, name, _ro(getattr(self, name)))

    @property
    def duration(self) -> np.ndarray:
        """(n_intervals,) interval lengths [s]."""
        return self.end - self.start

    def hourly(self) -> np.ndarray:
        """(n_lanes, n_classes, n_intervals) hourly-equivalent flows [veh/h]."""
        return self.count * (3600.0 / self.duration)

    def total(self) -> int:
        """All vehicles counted."""
        return int(self.count.sum())

    def by_model_class(self) -> Counts:
        """The counts summed over the labels of each model class (labels = model classes)."""
        names = tuple(dict.fromkeys(self.model_classes))
        agg = np.zeros((self.n_lanes, len(names), len(self.start)), dtype=np.int64)
        for j, mc in enumerate(self.model_classes):
            agg[:, names.index(mc), :] += self.count[:, j, :]
        return Counts(self.source, self.n_lanes, names, names, self.start, self.end, agg)


def _sort_key(label: str) -> tuple[int, float, str]:
    try:
        return (0, float(label), label)
    except ValueError:
        return (1, 0.0, label)


def read_counts(path: str | Path, n_lanes: int, class_map: ClassMap = DEFAULT_CLASS_MAP) -> Counts:
    """Read a counts CSV file.

    Parameters
    ----------
    path
        The file.
    n_lanes
        Number of lanes of the road; file lanes must be 1..``n_lanes``.
    class_map
        Resolves the class labels.

    Raises
    ------
    ConfigError
        Missing or misspelled columns; a negative or non-integer count; an
        interval that runs backwards or overlaps another; a gap between the
        intervals (a time between the first interval's start and the last
        one's end that no interval covers: missing data, while a measured
        zero is a line with count 0); a lane out of range; a class the map
        does not know; a repeated (interval, lane, class); an empty file.  The
        error names the file and line, the column and the value.

    A lane of the road that no line names is logged as a warning (it stays empty all day).
    """
    t = tables.read_table(path, ("interval_start", "interval_end", "lane", "class", "count"))
    if not t.rows:
        raise ConfigError(t.path, "count", None, "the file has no data lines")
    times = tables.times_of_day(t, t.rows, ("interval_start", "interval_end"))
    recs = []
    labels: dict[str, str] = {}
    for row in t.rows:
        a, b = times[(row.line, "interval_start")], times[(row.line, "interval_end")]
        if not b > a:
            raise ConfigError(t.where(row), "interval_end", row.values["interval_end"],
                              f"the interval runs backwards or is empty (interval_start = {row.values['interval_start']})")
        lane = tables.as_int(t, row, "lane", lo=1, hi=n_lanes) - 1
        label = tables.cell(t, row, "class")
        if label not in labels:
            labels[label] = class_map.resolve(label, t.where(row), "class", t.columns["class"].index)[1]
        n = tables.as_int(t, row, "count", lo=0)
        recs.append((a, b, lane, label, n, row))
    intervals: dict[tuple[float, float], int] = {}
    first_row: dict[tuple[float, float], tables.Row] = {}
    for a, b, _, _, _, row in recs:
        if (a, b) not in intervals:
            intervals[(a, b)] = 0
            first_row[(a, b)] = row
    ordered = sorted(intervals)
    for (a0, b0), (a1, b1) in itertools.pairwise(ordered):
        r0, r1 = first_row[(a0, b0)], first_row[(a1, b1)]
        if a1 < b0:
            raise ConfigError(t.where(r1), "interval_start", a1,
                              f"interval [{a1:g}, {b1:g}) s overlaps [{a0:g}, {b0:g}) s of line {r0.line}")
        if a1 > b0 + GAP_TOLERANCE:
            gap_start, gap_end = r0.values["interval_end"], r1.values["interval_start"]
            raise ConfigError(t.where(r1), "interval_start", gap_end,
                              f"gap in the counts: no interval covers [{gap_start}, {gap_end}), from the interval_end "
                              f"of line {r0.line} to this line; a missing interval is missing data: give its lines, "
                              "with count 0 where no vehicle passed")
    for k, iv in enumerate(ordered):
        intervals[iv] = k
    classes = tuple(sorted(labels, key=_sort_key))
    count = np.zeros((n_lanes, len(classes), len(ordered)), dtype=np.int64)
    seen: dict[tuple[int, int, int], int] = {}
    for a, b, lane, label, n, row in recs:
        key = (lane, classes.index(label), intervals[(a, b)])
        if key in seen:
            raise ConfigError(t.where(row), "count", n, f"lane {lane + 1}, class {label} and this interval are already counted on line {seen[key]}")
        seen[key] = row.line
        count[key] = n
    unnamed = sorted(set(range(n_lanes)) - {lane for _, _, lane, _, _, _ in recs})
    if unnamed:  # a lane no line names: missing data or a wrong number of lanes, not a measured zero
        log.warning("%s: no line counts lane%s %s of the road's %d lanes: no vehicle will drive there all day; "
                    "a lane without traffic needs its lines with count 0, else check traffic.lanes against the "
                    "site's lanes", t.path, "s" if len(unnamed) > 1 else "", ", ".join(str(k + 1) for k in unnamed),
                    n_lanes)
    return Counts(t.path, n_lanes, classes, tuple(labels[c] for c in classes),
                  np.array([iv[0] for iv in ordered]), np.array([iv[1] for iv in ordered]), count)
