"""Weigh-in-motion records: one per vehicle, and our documented CSV.

A :class:`WimRecord` holds, in SI: the time [s] from the start of the first
day of the file, the lane (0 = rightmost), the speed [m/s], the FHWA class
(or ``None``), the axle weights [N] from the front, the axle spacings [m]
(axle 1-2, 2-3, ...), the gross weight [N] and, if the file gives it, the
overall length [m].  Every reader (:func:`read_wim_csv` here, the fixed-width
imports in :mod:`cosim.site.wim_formats`) checks each record with
:func:`check_record` and refuses bad input with the file, line and column.

CSV columns (``docs/site_data.md``): ``time, lane, speed, class, axles,
gross_weight, axle_weights, axle_spacings`` (``class`` or ``axles`` may be
left out, not both), optional ``length`` and ``id``; ``axle_weights`` and
``axle_spacings`` hold ``;``-separated lists.  Default units SI (N, m, m/s);
suffixes such as ``gross_weight[kN]`` or a ``# units: weight=kN`` line set others.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cosim.core.errors import ConfigError
from cosim.site import tables
from cosim.site.classes import FHWA_CLASSES

GROSS_TOLERANCE: float = 0.01
"""Default largest relative difference between the sum of the axle weights and
the gross weight [-] (1 %), on top of the file format's rounding
(:func:`check_record`)."""


@dataclass(frozen=True)
class WimRecord:
    """One vehicle weighed in motion (SI units).

    Attributes
    ----------
    time
        Passage time [s] from the start of the first day of the file.
    lane
        Lane index, 0 = rightmost (file lane 1).
    speed
        Speed [m/s].
    fhwa_class
        FHWA class 1..13, or ``None`` if the file gave only the axle count.
    axle_weights
        Static axle weights [N], front to rear.
    axle_spacings
        Spacings [m] between consecutive axles (``n_axles - 1`` values).
    gross_weight
        Gross vehicle weight [N].
    length
        Overall length [m] if the file gives it, else ``None``.
    source
        The file, and ``line`` the line number (for error messages).
    line
        Line number in the file (1-based).
    id
        The record's identifier in the file ('' if none).
    """

    time: float
    lane: int
    speed: float
    fhwa_class: int | None
    axle_weights: tuple[float, ...]
    axle_spacings: tuple[float, ...]
    gross_weight: float
    length: float | None = None
    source: str = "<wim>"
    line: int = 0
    id: str = ""

    @property
    def n_axles(self) -> int:
        """Number of axles."""
        return len(self.axle_weights)

    @property
    def wheelbase(self) -> float:
        """First to last axle [m]."""
        return float(sum(self.axle_spacings))

    @property
    def where(self) -> str:
        """``"<file> line <n>"``."""
        return f"{self.source} line {self.line}"


@dataclass(frozen=True)
class WimData:
    """The records of one WIM file.

    Attributes
    ----------
    source
        The file.
    n_lanes
        Number of lanes the records were checked against.
    records
        The records in file order.
    skipped
        ``(line, reason)`` of records left out (lenient model building,
        :func:`cosim.site.trucks.build_models`); empty after reading.
    """

    source: str
    n_lanes: int
    records: tuple[WimRecord, ...]
    skipped: tuple[tuple[int, str], ...] = ()

    def __len__(self) -> int:
        return len(self.records)


def check_record(rec: WimRecord, n_lanes: int, columns: dict[str, str] | None = None,
                 gross_tolerance: float = GROSS_TOLERANCE, weight_resolution: float = 0.0) -> WimRecord:
    """Check one record; return it unchanged.

    Rules: lane in ``0 .. n_lanes-1``; speed > 0; at least 2 axles; every axle
    weight > 0; ``n_axles - 1`` spacings, each > 0; FHWA class in 1..13 or
    ``None``; and ``|sum(axle_weights) - gross| <= gross_tolerance * gross +
    (n_axles + 1) * weight_resolution / 2`` (the second term allows for the
    rounding of each stored weight to the file's resolution [N]).

    Parameters
    ----------
    columns
        Name of the file column of each field (for error messages), e.g.
        ``{"gross_weight": "columns 27-32"}``; default the field names.

    Raises
    ------
    ConfigError
        Naming ``rec.source`` and ``rec.line``, the column and the value.
    """
    col = {k: k for k in ("lane", "speed", "class", "axles", "gross_weight", "axle_weights", "axle_spacings", "length", "time")}
    col.update(columns or {})
    where = rec.where
    if not 0 <= rec.lane < n_lanes:
        raise ConfigError(where, col["lane"], rec.lane + 1, f"lane out of range 1..{n_lanes}")
    if not (math.isfinite(rec.time)):
        raise ConfigError(where, col["time"], rec.time, "expected a finite time")
    if not (rec.speed > 0 and math.isfinite(rec.speed)):
        raise ConfigError(where, col["speed"], rec.speed, "the speed must be > 0")
    if rec.fhwa_class is not None and rec.fhwa_class not in FHWA_CLASSES:
        raise ConfigError(where, col["class"], rec.fhwa_class, "unknown class; FHWA classes are 1..13")
    n = rec.n_axles
    if n < 2:
        raise ConfigError(where, col["axles"], n, "a vehicle has at least 2 axles")
    for i, w in enumerate(rec.axle_weights, start=1):
        if not (w > 0 and math.isfinite(w)):
            raise ConfigError(where, f"{col['axle_weights']} (axle {i})", w, "axle weights must be > 0")
    if len(rec.axle_spacings) != n - 1:
        raise ConfigError(where, col["axle_spacings"], len(rec.axle_spacings), f"expected {n - 1} spacings for {n} axles")
    for i, s in enumerate(rec.axle_spacings, start=1):
        if not (s > 0 and math.isfinite(s)):
            raise ConfigError(where, f"{col['axle_spacings']} (axles {i}-{i + 1})", s, "axle spacings must be > 0")
    if not (rec.gross_weight > 0 and math.isfinite(rec.gross_weight)):
        raise ConfigError(where, col["gross_weight"], rec.gross_weight, "the gross weight must be > 0")
    total = math.fsum(rec.axle_weights)
    tol = gross_tolerance * rec.gross_weight + 0.5 * (n + 1) * weight_resolution
    if abs(total - rec.gross_weight) > tol:
        raise ConfigError(where, col["gross_weight"], rec.gross_weight,
                          f"the axle weights sum to {total:.6g} N, {100 * (total / rec.gross_weight - 1):+.2f} % off the gross weight "
                          f"(tolerance {tol:.4g} N: {100 * gross_tolerance:g} % plus rounding)")
    if rec.length is not None and not (rec.length > rec.wheelbase and math.isfinite(rec.length)):
        raise ConfigError(where, col["length"], rec.length, f"the length must exceed the wheelbase {rec.wheelbase:.3f} m")
    return rec


MIN_MEDIAN_GROSS: float = 5.0e3
"""Median gross weight [N] below which a WIM file's weights are taken to be in the wrong unit (a loaded truck
weighs 100-400 kN; kilonewtons read as newtons give a few hundred)."""


MAX_MEDIAN_SPEED: float = 55.0
"""Median speed [m/s] (198 km/h) above which a WIM file's speeds are taken to be in the wrong unit (km/h read as
m/s turn a truck's 75 km/h into 270 km/h; as :data:`cosim.site.speeds.MAX_MEAN_SPEED` for spot speeds)."""


MIN_MEDIAN_SPACING: float = 0.5
"""Median of the records' shortest axle spacing [m] below which a WIM file's lengths are taken to be in the wrong
unit (tandem axles are 1.0-1.5 m apart, a tyre is about 1 m across; metres read as feet or millimetres give less)."""

MAX_MEDIAN_WHEELBASE: float = 40.0
"""Median wheelbase [m] above which a WIM file's lengths are taken to be in the wrong unit (a truck's is 3-20 m, the
longest road trains' about 50 m; feet or millimetres read as metres give more)."""


def _median(values: Sequence[float]) -> float:
    v = sorted(values)
    return 0.5 * (v[(len(v) - 1) // 2] + v[len(v) // 2])


def finish(source: str, n_lanes: int, records: Sequence[WimRecord]) -> WimData:
    """Wrap the checked records of a file; an empty file, or one whose weights cannot be in newtons, whose axle
    spacings cannot be in metres or whose speeds cannot be in m/s, is an error."""
    if not records:
        raise ConfigError(source, "records", 0, "the WIM file has no records")
    median = _median([r.gross_weight for r in records])
    if median < MIN_MEDIAN_GROSS:
        raise ConfigError(source, "gross_weight", median,
                          f"the median gross weight is {median:.4g} N, not a road vehicle's (trucks weigh 100-400 kN): "
                          "are the weights in kN? Say so with a '# units: weight=kN' line or gross_weight[kN]")
    shortest = _median([min(r.axle_spacings) for r in records])
    wheelbase = _median([r.wheelbase for r in records])
    if shortest < MIN_MEDIAN_SPACING or wheelbase > MAX_MEDIAN_WHEELBASE:
        what = (f"the median shortest axle spacing is {shortest:.4g} m, closer than two tyres can be (tandem axles "
                "are 1.0-1.5 m apart)" if shortest < MIN_MEDIAN_SPACING else
                f"the median wheelbase is {wheelbase:.4g} m, not a road vehicle's (a truck's is 3-20 m)")
        bad = shortest if shortest < MIN_MEDIAN_SPACING else wheelbase
        raise ConfigError(source, "axle_spacings", float(f"{bad:.4g}"),
                          f"{what}: are the lengths in another unit? Say so with a '# units: length=ft' (or mm, cm) "
                          "line or axle_spacings[ft]")
    speed = _median([r.speed for r in records])
    if speed > MAX_MEDIAN_SPEED:
        raise ConfigError(source, "speed", speed,
                          f"the median speed is {speed:.4g} m/s ({3.6 * speed:.0f} km/h), not a road vehicle's: "
                          "are the speeds in km/h? Say so with a '# units: speed=km/h' line or speed[km/h]")
    return WimData(source, n_lanes, tuple(records))


def read_wim_csv(path: str | Path, n_lanes: int, gross_tolerance: float = GROSS_TOLERANCE) -> WimData:
    """Read WIM records from our CSV format (``docs/site_data.md``).

    Parameters
    ----------
    path
        The file.
    n_lanes
        Number of lanes; file lanes are 1..``n_lanes``.
    gross_tolerance
        Largest relative difference between the axle weights' sum and the
        gross weight (default :data:`GROSS_TOLERANCE`).

    Raises
    ------
    ConfigError
        Missing or misspelled columns, bad values (:func:`check_record`), an
        ``axles`` column that disagrees with the number of axle weights, an
        empty file.
    """
    t = tables.read_table(path, ("time", "lane", "speed", "gross_weight", "axle_weights", "axle_spacings"),
                          optional=("length", "id"), one_of=(("class",), ("axles",)))
    times = tables.times_of_day(t, t.rows, ("time",))
    out = []
    for row in t.rows:
        w = tables.as_list(t, row, "axle_weights", quantity="weight")
        spacing_text = row.values.get("axle_spacings", "")
        s = () if (len(w) == 1 and spacing_text == "") else tables.as_list(t, row, "axle_spacings", quantity="length")
        if "axles" in t.columns and row.values.get("axles", "") != "":
            n = tables.as_int(t, row, "axles", lo=2, hi=20)
            if n != len(w):
                raise ConfigError(t.where(row), "axle_weights", row.values["axle_weights"], f"{len(w)} axle weights but axles = {n}")
        cls = None
        if "class" in t.columns and row.values.get("class", "") != "":
            cls = tables.as_int(t, row, "class", lo=1, hi=13)
        elif "axles" not in t.columns or row.values.get("axles", "") == "":
            blank = [c for c in ("class", "axles") if c in t.columns]
            raise ConfigError(t.where(row), ", ".join(blank), "",
                              f"empty value (column{'s' if len(blank) > 1 else ''} "
                              f"{', '.join(str(t.columns[c].index) for c in blank)}): give the class or the axle count")
        length = tables.as_float(t, row, "length", quantity="length", positive=True) \
            if "length" in t.columns and row.values.get("length", "") != "" else None
        rec = WimRecord(
            time=times[(row.line, "time")],
            lane=tables.as_int(t, row, "lane", lo=1, hi=n_lanes) - 1,
            speed=tables.as_float(t, row, "speed", quantity="speed", positive=True),
            fhwa_class=cls, axle_weights=w, axle_spacings=s,
            gross_weight=tables.as_float(t, row, "gross_weight", quantity="weight", positive=True),
            length=length, source=t.path, line=row.line, id=row.values.get("id", ""),
        )
        out.append(check_record(rec, n_lanes, gross_tolerance=gross_tolerance))
    return finish(t.path, n_lanes, out)
