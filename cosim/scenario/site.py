"""The site of a scenario with ``traffic.source = "site"``: its configuration and its checked data.

``traffic.site`` is a ``[traffic.site]`` table of the scenario or the name of a site file holding the same
keys (TOML).  Relative paths inside either are relative to the file that names them.  :func:`site_of`
resolves the configuration; :func:`load` reads and checks every site file with
:func:`cosim.site.data.load_site` (counts, spot speeds, WIM records and the heavy vehicles' models), once
per process for the same files; :func:`check` is what scenario loading runs, so a bad site file fails
``cosim validate`` and every command before any simulation starts, naming the file, line and column.
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.core.errors import ConfigError
from cosim.core.schema import build
from cosim.scenario.model import Scenario, SiteConfig, time_of_day
from cosim.site import classes as site_classes
from cosim.site.data import SiteData, load_site

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Site:
    """A scenario's site configuration with its paths resolved.

    Attributes
    ----------
    config
        The ``[traffic.site]`` keys.
    source
        The file that holds them (the scenario file or the site file), for error messages.
    base
        The folder its relative paths are relative to.
    inline
        The keys are a ``[traffic.site]`` table of the scenario (not a site file).
    """

    config: SiteConfig
    source: str
    base: Path
    inline: bool = True

    def path(self, name: str | None) -> Path | None:
        """A path of the configuration resolved against :attr:`base` (``None`` stays ``None``)."""
        if name is None:
            return None
        p = Path(name)
        return p if p.is_absolute() else self.base / p

    def key(self, name: str) -> str:
        """The dotted key of ``name`` as the user wrote it (``traffic.site.counts`` or ``counts`` in a site file)."""
        return f"traffic.site.{name}" if self.inline else name


class _Literal(str):
    """A value shown as the user wrote it in TOML (no quotes in the error message), e.g. ``07:30:00``."""

    __slots__ = ()

    def __repr__(self) -> str:
        return str(self)


def site_config(table: Mapping[str, Any], source: str | Path | None, prefix: str = "traffic.site") -> SiteConfig:
    """Build the site keys of a ``[traffic.site]`` table (``prefix`` ``"traffic.site"``) or of a site file
    (``prefix`` ``""``), with the error of the key that is wrong.

    Scenario loading runs this on an inline table before the scenario is built: ``traffic.site`` is a table
    or a file name, and the scenario's own conversion would only say that the whole table is neither.

    Raises
    ------
    ConfigError
        Naming ``source``, the key and the value: an unquoted time (TOML reads ``start = 07:30:00`` as a
        time, which cosim does not take: ``start = "07:30:00"``), an unknown key or a bad value.
    """
    dot = f"{prefix}." if prefix else ""
    value = table.get("start")
    if isinstance(value, (_dt.time, _dt.datetime, _dt.date)):
        text = value.isoformat() if not isinstance(value, _dt.datetime) else value.isoformat(sep=" ")
        example = (value.isoformat() if isinstance(value, _dt.time) else
                   value.time().isoformat() if isinstance(value, _dt.datetime) else "07:30:00")
        raise ConfigError(source, f"{dot}start", _Literal(text),
                          f'write the time as a quoted string, e.g. "{example}"')
    return build(SiteConfig, table, source, prefix=prefix)


def site_of(scenario: Scenario) -> Site:
    """The resolved site configuration of a ``source = "site"`` scenario.

    Raises
    ------
    ConfigError
        No site configured, a site file that is missing, not TOML or has unknown keys or bad values.
    """
    t = scenario.traffic
    src = scenario.source or "<scenario>"
    if t.site is None:
        raise ConfigError(src, "traffic.site", None, 'source = "site" needs site = "site.toml" or a [traffic.site] table')
    if isinstance(t.site, SiteConfig):
        return Site(t.site, src, scenario.base_dir, True)
    path = Path(t.site)
    path = path if path.is_absolute() else scenario.base_dir / path
    if not path.exists():
        raise ConfigError(src, "traffic.site", t.site, f"site file not found ({path})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "(file)", None, f"not valid TOML: {exc}") from None
    cfg = site_config(data, str(path), prefix="")
    return Site(cfg, str(path), path.parent, False)


_CACHE: dict[tuple, SiteData] = {}


def _stamp(p: Path | None) -> tuple:
    if p is None:
        return (None,)
    try:
        st = p.stat()
        return (str(p.resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        return (str(p), None, None)


def class_map(site: Site) -> site_classes.ClassMap:
    """The class map of the site: the default, the ``class_map`` file, then ``classes`` / ``by_axles``."""
    cfg = site.config
    cmap = site_classes.DEFAULT_CLASS_MAP
    if cfg.class_map is not None:
        cmap = site_classes.load_class_map(site.path(cfg.class_map))
    if cfg.classes or cfg.by_axles:
        cmap = cmap.with_overrides(cfg.classes, cfg.by_axles, source=str(site.source),
                                   keys=(site.key("classes"), site.key("by_axles")))
    return cmap


def load(scenario: Scenario) -> SiteData:
    """The site's data, read and checked (:func:`cosim.site.data.load_site`; cached per files and options).

    Raises
    ------
    ConfigError
        Any problem in a site file (file, line, column, value) or in the site keys.
    """
    site = site_of(scenario)
    cfg = site.config
    if cfg.counts is None:
        raise ConfigError(site.source, site.key("counts"), None, "the site needs a counts file (counts = \"counts.csv\")")
    files = {k: site.path(getattr(cfg, k)) for k in ("counts", "speeds", "wim", "class_map")}
    for k, p in files.items():
        if p is not None and not p.exists():
            raise ConfigError(site.source, site.key(k), getattr(cfg, k), f"file not found ({p})")
    key = (tuple(_stamp(p) for p in files.values()), cfg.wim_format, cfg.wim_direction, cfg.lenient,
           cfg.gross_tolerance, tuple(sorted(cfg.classes.items())), tuple(sorted(cfg.by_axles.items())),
           scenario.traffic.lanes)
    if key in _CACHE:
        return _CACHE[key]
    cmap = class_map(site)
    kwargs = {}
    if cfg.wim_direction is not None:
        fmt = cfg.wim_format or (files["wim"].suffix.lower().lstrip(".") if files["wim"] else None)
        if fmt in ("castor", "cas", "mon"):
            try:
                kwargs["direction"] = int(cfg.wim_direction)
            except ValueError:
                raise ConfigError(site.source, site.key("wim_direction"), cfg.wim_direction,
                                  "BTLS files number the directions 1 and 2") from None
        elif fmt in ("tmg", "wgt"):
            kwargs["direction"] = cfg.wim_direction
        else:
            raise ConfigError(site.source, site.key("wim_direction"), cfg.wim_direction,
                              "only TMG and BTLS (CASTOR, MON) files carry a direction of travel")
    data = _load(files, scenario.traffic.lanes, cfg, cmap, kwargs)
    _CACHE[key] = data
    return data


def _load(files: dict[str, Path | None], n_lanes: int, cfg: SiteConfig, cmap, kwargs: dict) -> SiteData:
    if not kwargs:
        return load_site(files["counts"], n_lanes, speeds=files["speeds"], wim=files["wim"], wim_format=cfg.wim_format,
                         class_map=cmap, lenient=cfg.lenient, gross_tolerance=cfg.gross_tolerance)
    # a direction of travel: read the WIM file here with it, the rest as load_site does
    from cosim.site.counts import read_counts
    from cosim.site.speeds import read_spot_speeds, speeds_from_wim
    from cosim.site.trucks import build_models
    from cosim.site.wim_formats import read_wim

    c = read_counts(files["counts"], n_lanes, cmap)
    w = read_wim(files["wim"], n_lanes, cfg.wim_format, gross_tolerance=cfg.gross_tolerance, **kwargs)
    fleet = build_models(w, cmap, lenient=cfg.lenient)
    s = read_spot_speeds(files["speeds"], n_lanes, cmap) if files["speeds"] is not None else speeds_from_wim(w, cmap, n_lanes)
    return SiteData(n_lanes, cmap, c, s, w, fleet)


def start_of(scenario: Scenario, data: SiteData) -> float:
    """Time of day [s] at which the recorded run starts at the bridge (``traffic.site.start``, default the first
    count interval)."""
    cfg = site_of(scenario).config
    return float(data.counts.start[0]) if cfg.start is None else time_of_day(cfg.start)


def check(scenario: Scenario) -> SiteData:
    """Read and check the site of a scenario and its run window against the counts.

    Raises
    ------
    ConfigError
        A bad site file or key; a recorded window ``[start, start + run.duration]`` outside the counted
        day; a warm-up that starts before the first count interval.
    """
    site = site_of(scenario)
    data = load(scenario)
    t0 = start_of(scenario, data)
    c = data.counts
    lo, hi = float(c.start[0]), float(c.end[-1])
    begin, end = t0 - scenario.run.warmup, t0 + scenario.run.duration
    if not (lo - 1e-6 <= t0 < hi):
        raise ConfigError(site.source, site.key("start"), site.config.start,
                          f"the run must start inside the counted period [{_hms(lo)}, {_hms(hi)})")
    if end > hi + 1e-6:
        raise ConfigError(scenario.source, "run.duration", scenario.run.duration,
                          f"the run ends at {_hms(end)}, after the last count interval ({_hms(hi)})")
    if begin < lo - 1e-6:
        raise ConfigError(scenario.source, "run.warmup", scenario.run.warmup,
                          f"the warm-up starts at {_hms(begin)}, before the first count interval ({_hms(lo)}): "
                          "start later or warm up less")
    if data.fleet is not None and len(data.fleet) == 0 and site.config.wim is not None:
        raise ConfigError(site.source, site.key("wim"), site.config.wim,
                          "no WIM record of the WIM classes is left to draw heavy vehicles from")
    return data


def warn_no_effect(scenario: Scenario) -> None:
    """Log a warning for site keys that have no effect (scenario loading runs this once, after :func:`check`):
    ``trucks = "replay"`` without a WIM file (the library's heavy vehicles run, as counted), ``garage_kernel``
    with ``trucks = "replay"`` (the kernels perturb bootstrap draws only)."""
    site = site_of(scenario)
    cfg = site.config
    if cfg.trucks == "replay" and cfg.wim is None:
        log.warning('%s: %s = "replay" without a WIM file (%s): the heavy vehicles are the library\'s, as counted',
                    site.source, site.key("trucks"), site.key("wim"))
    elif cfg.trucks == "replay" and cfg.garage_kernel:
        log.warning('%s: %s = true has no effect with %s = "replay": the records are replayed as they are '
                    "(the garage kernels perturb bootstrap draws)", site.source, site.key("garage_kernel"),
                    site.key("trucks"))


def _hms(t: float) -> str:
    """``hh:mm:ss.ss`` of a time of day [s]; a time before midnight (a warm-up that starts the day before)
    as ``-hh:mm:ss.ss``."""
    t = float(t)
    if not math.isfinite(t):
        return str(t)
    sign = "-" if t < 0 else ""
    h, r = divmod(abs(t), 3600.0)
    m, s = divmod(r, 60.0)
    return f"{sign}{int(h):02d}:{int(m):02d}:{s:05.2f}"
