"""Reading the site CSV files: header, unit suffixes, line numbers, times.

Every error names the file and the line (``source = "site/counts.csv line 12"``),
the column (``key``) and the value, as :class:`cosim.core.errors.ConfigError`.
Lines are counted from 1 as a text editor shows them; blank lines and lines
starting with ``#`` are skipped (a ``# units: ...`` line sets units).
"""

from __future__ import annotations

import csv
import datetime as _dt
import difflib
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cosim.core.errors import ConfigError
from cosim.site.units import QUANTITIES, SI

_UNIT_LINE = re.compile(r"^#\s*units\s*:\s*(.*)$", re.IGNORECASE)
_SUFFIX = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[\s*([^\]]+?)\s*\])?\s*$")


@dataclass(frozen=True)
class Column:
    """One column of a site CSV file.

    Attributes
    ----------
    name
        Column name without its unit suffix.
    index
        Position in the header, from 1.
    unit
        Unit written in the header suffix (``None`` if none).
    """

    name: str
    index: int
    unit: str | None


@dataclass(frozen=True)
class Row:
    """One data line: its line number and the raw text of each column."""

    line: int
    values: dict[str, str]


@dataclass(frozen=True)
class Table:
    """A parsed site CSV file.

    Attributes
    ----------
    path
        The file, as given (used in error messages).
    columns
        The header columns by name.
    units
        Units per quantity from a ``# units:`` line (default SI).
    rows
        The data lines.
    """

    path: str
    columns: dict[str, Column]
    units: dict[str, str]
    rows: tuple[Row, ...]

    def where(self, row: Row) -> str:
        """``"<file> line <n>"`` for error messages."""
        return f"{self.path} line {row.line}"

    def factor(self, name: str, quantity: str) -> float:
        """SI factor of column ``name`` holding ``quantity`` (suffix, else the units line, else SI)."""
        col = self.columns[name]
        unit = col.unit if col.unit is not None else self.units.get(quantity, SI[quantity])
        table = QUANTITIES[quantity]
        if unit not in table:
            raise ConfigError(f"{self.path} line 1", name, unit,
                              f"unknown {quantity} unit (column {col.index}); allowed: {', '.join(table)}")
        return table[unit]


def _parse_units(text: str, where: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in re.split(r"[\s,;]+", text.strip()):
        if not item:
            continue
        if "=" not in item:
            raise ConfigError(where, "units", item, "expected quantity=unit, e.g. weight=kN")
        q, u = (s.strip() for s in item.split("=", 1))
        if q not in QUANTITIES:
            raise ConfigError(where, "units", q, f"unknown quantity; allowed: {', '.join(QUANTITIES)}")
        if u not in QUANTITIES[q]:
            raise ConfigError(where, f"units.{q}", u, f"unknown {q} unit; allowed: {', '.join(QUANTITIES[q])}")
        out[q] = u
    return out


def read_table(path: str | Path, required: Iterable[str], optional: Iterable[str] = (),
               one_of: Iterable[Iterable[str]] = ()) -> Table:
    """Read a site CSV file and check its header.

    Parameters
    ----------
    path
        The file.
    required
        Column names that must be present.
    optional
        Further allowed column names.
    one_of
        Groups of columns of which at least one group must be complete
        (e.g. ``(("mean", "sd"), ("p15", "p50", "p85"))``).

    Raises
    ------
    ConfigError
        Missing file, missing or misspelled (unknown) columns, a duplicate
        column, a bad unit suffix or ``# units`` line.
    """
    p = Path(path)
    src = str(path)
    if not p.is_file():
        raise ConfigError(src, "file", src, "no such file")
    required = tuple(required)
    one_of = tuple(tuple(g) for g in one_of)
    allowed = set(required) | set(optional)
    for group in one_of:
        allowed |= set(group)
    units: dict[str, str] = {}
    header: list[str] | None = None
    header_line = 0
    rows: list[Row] = []
    with p.open(newline="", encoding="utf-8-sig") as fh:
        lines = fh.read().splitlines()
    columns: dict[str, Column] = {}
    for n, text in enumerate(lines, start=1):
        s = text.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = _UNIT_LINE.match(s)
            if m:
                if header is not None:
                    raise ConfigError(f"{src} line {n}", "units", m.group(1), "the units line must come before the header")
                units.update(_parse_units(m.group(1), f"{src} line {n}"))
            continue
        fields = next(csv.reader([text], skipinitialspace=True))
        if header is None:
            header, header_line = fields, n
            for i, raw in enumerate(fields, start=1):
                m = _SUFFIX.match(raw)
                if not m:
                    raise ConfigError(f"{src} line {n}", f"column {i}", raw, "expected a column name, optionally with a [unit] suffix")
                name, unit = m.group(1), m.group(2)
                if name not in allowed:
                    near = difflib.get_close_matches(name, sorted(allowed), n=1)
                    hint = f" (did you mean {near[0]!r}?)" if near else ""
                    raise ConfigError(f"{src} line {n}", name, raw,
                                      f"unknown column {i}{hint}; allowed: {', '.join(sorted(allowed))}")
                if name in columns:
                    raise ConfigError(f"{src} line {n}", name, raw, f"duplicate column (columns {columns[name].index} and {i})")
                columns[name] = Column(name, i, unit)
            _check_header(src, header_line, columns, required, one_of)
            continue
        if len(fields) != len(header):
            raise ConfigError(f"{src} line {n}", "columns", len(fields), f"expected {len(header)} fields as in the header (line {header_line})")
        rows.append(Row(n, {c.name: fields[c.index - 1].strip() for c in columns.values()}))
    if header is None:
        raise ConfigError(src, "header", None, "the file is empty (no header line)")
    return Table(src, columns, units, tuple(rows))


def _check_header(src: str, line: int, columns: dict[str, Column], required: tuple[str, ...],
                  one_of: Iterable[Iterable[str]]) -> None:
    # every column here is an allowed one (an unknown, misspelled name was refused with a "did you mean"):
    # a present column is never a misspelling of the missing one, so list the header instead of guessing
    for name in required:
        if name not in columns:
            raise ConfigError(f"{src} line {line}", name, None,
                              f"required column {name!r} missing; the header has {', '.join(columns)}")
    groups = [tuple(g) for g in one_of]
    if groups and not any(all(c in columns for c in g) for g in groups):
        want = " or ".join("(" + ", ".join(g) + ")" for g in groups)
        raise ConfigError(f"{src} line {line}", "columns", ", ".join(columns), f"needs the columns {want}")


def cell(table: Table, row: Row, name: str) -> str:
    """The raw text of column ``name``; a missing value is an error."""
    v = row.values.get(name, "")
    if v == "":
        raise ConfigError(table.where(row), name, v, f"empty value (column {table.columns[name].index})")
    return v


def as_float(table: Table, row: Row, name: str, *, quantity: str | None = None, positive: bool = False,
             nonneg: bool = False) -> float:
    """Column ``name`` as a finite float in SI (``quantity`` gives the unit conversion)."""
    v = cell(table, row, name)
    try:
        x = float(v)
    except ValueError:
        raise ConfigError(table.where(row), name, v, f"expected a number (column {table.columns[name].index})") from None
    if not math.isfinite(x):
        raise ConfigError(table.where(row), name, v, f"expected a finite number (column {table.columns[name].index})")
    if positive and not x > 0:
        raise ConfigError(table.where(row), name, v, f"must be > 0 (column {table.columns[name].index})")
    if nonneg and x < 0:
        raise ConfigError(table.where(row), name, v, f"must be >= 0 (column {table.columns[name].index})")
    return x * (table.factor(name, quantity) if quantity else 1.0)


def as_int(table: Table, row: Row, name: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """Column ``name`` as an integer in ``[lo, hi]`` (``"3.0"`` is accepted, ``"3.5"`` is not)."""
    v = cell(table, row, name)
    try:
        x = float(v)
    except ValueError:
        raise ConfigError(table.where(row), name, v, f"expected an integer (column {table.columns[name].index})") from None
    if not math.isfinite(x) or x != int(x):
        raise ConfigError(table.where(row), name, v, f"expected an integer (column {table.columns[name].index})")
    i = int(x)
    if (lo is not None and i < lo) or (hi is not None and i > hi):
        rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise ConfigError(table.where(row), name, v, f"out of range {rng} (column {table.columns[name].index})")
    return i


def as_list(table: Table, row: Row, name: str, *, quantity: str) -> tuple[float, ...]:
    """Column ``name`` holding ``;``-separated numbers, each converted to SI."""
    v = cell(table, row, name)
    f = table.factor(name, quantity)
    out = []
    for k, item in enumerate(v.split(";"), start=1):
        item = item.strip()
        try:
            x = float(item)
        except ValueError:
            raise ConfigError(table.where(row), f"{name}[{k}]", item,
                              f"expected ';'-separated numbers (column {table.columns[name].index})") from None
        if not math.isfinite(x):
            raise ConfigError(table.where(row), f"{name}[{k}]", item, f"expected a finite number (column {table.columns[name].index})")
        out.append(x * f)
    return tuple(out)


def parse_time(text: str) -> tuple[float, _dt.date | None]:
    """A time as seconds from the start of its day, and the date if it has one.

    Accepted: a number of seconds (``"900"``, ``"86400"`` = the next midnight),
    ``hh:mm`` or ``hh:mm:ss[.f]``, or an ISO 8601 date-time
    (``2024-05-01T06:15:00``; a time-zone offset is allowed and ignored: the
    time is the local clock time written).

    Raises
    ------
    ValueError
        If the text is none of these.
    """
    s = text.strip()
    try:
        return float(s), None
    except ValueError:
        pass
    m = re.fullmatch(r"(\d{1,2}):(\d{2})(?::(\d{2}(?:\.\d*)?))?", s)
    if m:
        h, mi, sec = int(m.group(1)), int(m.group(2)), float(m.group(3) or 0.0)
        if h > 24 or mi > 59 or sec >= 60.0 or (h == 24 and (mi or sec)):
            raise ValueError(s)
        return h * 3600.0 + mi * 60.0 + sec, None
    t = _dt.datetime.fromisoformat(s)
    midnight = t.replace(hour=0, minute=0, second=0, microsecond=0)
    return (t - midnight).total_seconds(), t.date()


def times_of_day(table: Table, rows: Iterable[Row], names: Iterable[str]) -> dict[tuple[int, str], float]:
    """Times of the ``names`` columns of ``rows`` in seconds from the start of the first date.

    ISO date-times are counted from midnight of the earliest date in the
    file, so a profile that runs past midnight keeps increasing.  Mixing
    date-times with plain times is refused.
    """
    parsed: dict[tuple[int, str], tuple[float, _dt.date | None]] = {}
    for row in rows:
        for name in names:
            v = cell(table, row, name)
            try:
                parsed[(row.line, name)] = parse_time(v)
            except ValueError:
                raise ConfigError(table.where(row), name, v,
                                  f"expected seconds, hh:mm[:ss] or an ISO 8601 date-time (column {table.columns[name].index})") from None
    dates = {d for _, d in parsed.values() if d is not None}
    if dates and any(d is None for _, d in parsed.values()):
        key = next(k for k, (_, d) in parsed.items() if d is None)
        raise ConfigError(f"{table.path} line {key[0]}", key[1], None, "mix of ISO date-times and plain times; use one kind in a file")
    first = min(dates) if dates else None
    out = {}
    for key, (sec, d) in parsed.items():
        out[key] = sec + (86400.0 * (d - first).days if d is not None and first is not None else 0.0)
    return out
