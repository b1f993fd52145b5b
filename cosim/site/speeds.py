"""Spot speeds per lane and class: mean and standard deviation.

File (``docs/site_data.md``): CSV with ``lane, class`` and either ``mean, sd``
or two or more percentile columns ``pNN`` (e.g. ``p15, p50, p85``), to which a
normal distribution is fitted (:func:`normal_from_percentiles`); an optional
``n`` column weights lines that pool into one model class.  One line per lane
and class (a repeated one is refused).  Default unit m/s
(``mean[km/h]`` or ``# units: speed=km/h`` for others).  Speeds can also come
from the WIM records (:func:`speeds_from_wim`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import ndtri

from cosim.core.errors import ConfigError
from cosim.site import tables
from cosim.site.classes import DEFAULT_CLASS_MAP, ClassMap
from cosim.site.wim import WimData, WimRecord

_PCOL = re.compile(r"^p(\d{1,2}(?:_\d+)?)$")


@dataclass(frozen=True)
class SpeedEntry:
    """Spot speeds of one lane and class.

    Attributes
    ----------
    lane
        Lane index, 0 = rightmost.
    label
        Class label as in the file; ``model_class`` its model class.
    mean, sd
        Mean and standard deviation [m/s].
    n
        Weight when pooling entries of one model class (vehicles observed; 1 if not given).
    line
        Line in the file (0 if derived).
    """

    lane: int
    label: str
    model_class: str
    mean: float
    sd: float
    n: float = 1.0
    line: int = 0


@dataclass(frozen=True)
class SpotSpeeds:
    """The spot speeds of a site: entries per lane and class."""

    source: str
    n_lanes: int
    entries: tuple[SpeedEntry, ...]


def normal_from_percentiles(p: Sequence[float], v: Sequence[float]) -> tuple[float, float]:
    """Mean and sd of the normal distribution fitted to percentiles.

    Least squares of ``v_i = mean + sd * z(p_i)`` with ``z`` the standard normal
    quantile; two percentiles give the exact solution (e.g. p15/p85:
    ``sd = (v85 - v15) / (2 * 1.0364)``).

    Parameters
    ----------
    p
        Percentiles in (0, 100).
    v
        The speeds at them [m/s].

    Raises
    ------
    ValueError
        Fewer than two distinct percentiles, or speeds that decrease.
    """
    pp = np.asarray(p, dtype=float)
    vv = np.asarray(v, dtype=float)
    if len(set(pp.tolist())) < 2:
        raise ValueError("need at least two distinct percentiles")
    order = np.argsort(pp)
    if np.any(np.diff(vv[order]) < 0):
        raise ValueError("the speeds must not decrease with the percentile")
    z = ndtri(pp / 100.0)
    A = np.column_stack([np.ones_like(z), z])
    (mean, sd), *_ = np.linalg.lstsq(A, vv, rcond=None)
    return float(mean), float(max(sd, 0.0))


MAX_MEAN_SPEED: float = 55.0
"""Mean spot speed [m/s] (198 km/h) above which a speeds file is taken to be in the wrong unit (km/h read as
m/s turns 80 km/h into 288 km/h)."""


def read_spot_speeds(path: str | Path, n_lanes: int, class_map: ClassMap = DEFAULT_CLASS_MAP) -> SpotSpeeds:
    """Read a spot-speed CSV file.

    Raises
    ------
    ConfigError
        Missing or misspelled columns, neither ``mean, sd`` nor two
        percentile columns, negative or non-numeric values, decreasing
        percentiles, a lane out of range, an unknown class, a lane and class
        given twice (``"9"`` and ``"9.0"`` are one class; different labels of
        one model class, ``"2"`` and ``"car"``, pool in :func:`speed_table`).
    """
    src = str(path)
    # percentile columns are open-ended: read the header first to allow them
    header = _header(path)
    pcols = tuple(c for c in header if _PCOL.match(c))
    t = tables.read_table(path, ("lane", "class"), optional=("n",) + pcols, one_of=(("mean", "sd"),) + ((pcols,) if len(pcols) >= 2 else ()))
    out = []
    seen: dict[tuple[int, int | str], int] = {}
    for row in t.rows:
        lane = tables.as_int(t, row, "lane", lo=1, hi=n_lanes) - 1
        label = tables.cell(t, row, "class")
        fhwa, mc = class_map.resolve(label, t.where(row), "class", t.columns["class"].index)
        key = (lane, fhwa if fhwa is not None else mc)
        if key in seen:
            raise ConfigError(t.where(row), "lane, class", (row.values["lane"], label),
                              f"duplicate line: lane {lane + 1}, class {label} already has spot speeds on line {seen[key]} "
                              f"(lines {seen[key]} and {row.line}); give one line per lane and class")
        seen[key] = row.line
        n = tables.as_float(t, row, "n", positive=True) if "n" in t.columns and row.values.get("n", "") != "" else 1.0
        if "mean" in t.columns and row.values.get("mean", "") != "":
            mean = tables.as_float(t, row, "mean", quantity="speed", positive=True)
            sd = tables.as_float(t, row, "sd", quantity="speed", nonneg=True)
        else:
            ps, vs = [], []
            for c in pcols:
                if row.values.get(c, "") != "":
                    ps.append(float(_PCOL.match(c).group(1).replace("_", ".")))
                    vs.append(tables.as_float(t, row, c, quantity="speed", positive=True))
            try:
                mean, sd = normal_from_percentiles(ps, vs)
            except ValueError as e:
                raise ConfigError(t.where(row), ", ".join(pcols), tuple(vs), str(e)) from None
        out.append(SpeedEntry(lane, label, mc, mean, sd, n, row.line))
    if not out:
        raise ConfigError(src, "lines", 0, "the file has no data lines")
    fast = max(out, key=lambda e: e.mean)
    if fast.mean > MAX_MEAN_SPEED:
        raise ConfigError(f"{src} line {fast.line}", "mean", fast.mean,
                          f"a mean spot speed of {fast.mean:.4g} m/s ({3.6 * fast.mean:.0f} km/h) is no road traffic's: "
                          "are the speeds in km/h? Say so with a '# units: speed=km/h' line or mean[km/h]")
    return SpotSpeeds(src, n_lanes, tuple(out))


def _header(path: str | Path) -> list[str]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(str(path), "file", str(path), "no such file")
    for text in p.read_text(encoding="utf-8-sig").splitlines():
        s = text.strip()
        if s and not s.startswith("#"):
            return [re.sub(r"\[.*\]", "", c).strip() for c in s.split(",")]
    return []


def speeds_from_wim(data: WimData | Sequence[WimRecord], class_map: ClassMap = DEFAULT_CLASS_MAP,
                    n_lanes: int | None = None) -> SpotSpeeds:
    """Spot speeds from the WIM records' speeds: sample mean and sd (ddof 1) per lane and model class."""
    from cosim.site.trucks import model_class

    recs = data.records if isinstance(data, WimData) else tuple(data)
    nl = n_lanes if n_lanes is not None else (data.n_lanes if isinstance(data, WimData) else max(r.lane for r in recs) + 1)
    groups: dict[tuple[int, str], list[float]] = {}
    for r in recs:
        groups.setdefault((r.lane, model_class(r, class_map)), []).append(r.speed)
    out = []
    for (lane, mc), v in sorted(groups.items()):
        a = np.asarray(v)
        out.append(SpeedEntry(lane, mc, mc, float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0, float(len(a))))
    src = data.source if isinstance(data, WimData) else "<wim>"
    return SpotSpeeds(src, nl, tuple(out))


def speed_table(speeds: SpotSpeeds, classes: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(mean, sd) [m/s] per lane x model class, each (n_lanes, len(classes)); NaN where none.

    Entries of one lane whose labels map to the same model class (e.g. FHWA
    6..13 -> ``heavy_truck``) pool as a mixture weighted by ``n``:
    ``mean = sum(n m) / sum(n)``, ``var = sum(n (sd^2 + m^2)) / sum(n) - mean^2``.
    """
    mean = np.full((speeds.n_lanes, len(classes)), np.nan)
    sd = np.full_like(mean, np.nan)
    for lane in range(speeds.n_lanes):
        for j, c in enumerate(classes):
            es = [e for e in speeds.entries if e.lane == lane and e.model_class == c]
            if not es:
                continue
            w = np.array([e.n for e in es])
            m = np.array([e.mean for e in es])
            s = np.array([e.sd for e in es])
            mu = float(np.sum(w * m) / np.sum(w))
            var = float(np.sum(w * (s**2 + m**2)) / np.sum(w) - mu**2)
            mean[lane, j], sd[lane, j] = mu, math.sqrt(max(var, 0.0))
    return mean, sd
