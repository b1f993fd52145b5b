"""The study file (TOML, format version 1): one base scenario, axes of scenario keys, replicates.

::

    format_version = 1

    [study]
    name = "report-section4"            # default: the file's stem
    scenario = "../prototype.toml"      # base scenario, relative to this file (or give [base] alone)
    combine = "product"                 # "product": every combination; "zip": the i-th value of every axis
    replicates = 1                      # runs per axis point, seeds from numpy SeedSequence(seed)
    seed = 2024                         # study seed (needed for replicates > 1)
    output = "results/report-section4"  # study folder (relative to the working directory)
    tabulate = ["extreme_emtl", "max_damage_per_hour", "node.1102.vertical", "element.1087.bottom.tau_xy"]

    [base]                              # scenario tables merged over the base file (or the whole scenario)
    run.duration = 3600.0

    [axes]                              # dotted scenario keys, each a list of values
    road.roughness = ["very_good", "good", "average", "poor"]
    traffic.composition = [{ heavy_truck = 0.0, light_truck = 0.5, car = 0.5 },
                           { heavy_truck = 0.2, light_truck = 0.3, car = 0.5 }]

Every run's scenario is built and validated here, before any run starts; a bad axis, value or
combination raises :class:`~cosim.core.errors.ConfigError` naming the study file, the axis and
the value.  A ``tabulate`` given in the file is checked against the runs too (:func:`check_tabulate`): a
node or element the deck mesh lacks, or a vehicle class no run has, would only give an empty column.  A ring
run whose seed deals more vehicles to a lane than it holds is refused too (:func:`check_rings`).
A run is identified by the SHA-256 of its effective scenario
(:meth:`~cosim.scenario.model.Scenario.to_toml`): its results file is ``runs/<key>.h5`` in the
study folder, so a rerun finds the runs already done whatever their order in the file.

Replicate seeds: with ``study.seed`` given, replicate ``r`` (0-based) of every axis point runs with
``run.seed = SeedSequence(study.seed).spawn(replicates)[r].generate_state(1, uint64)[0] >> 1`` (a
non-negative 63-bit integer), so every axis point sees the same seeds (common random numbers, as
the report's section 4.1 keeps "the same pattern of busy traffic" across road classes).  Without
``study.seed`` (and one replicate) the base scenario's ``run.seed`` is used.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import logging
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.core.errors import ConfigError
from cosim.core.schema import build, opt
from cosim.scenario.loading import apply_overrides, scenario_from_dict
from cosim.scenario.model import Scenario

log = logging.getLogger(__name__)

STUDY_FORMAT_VERSION = 1

#: Tabulated by default (the report's Tables 4.1-4.3).
DEFAULT_TABULATE: tuple[str, ...] = (
    "extreme_emtl", "max_damage_per_hour", "node.1102.vertical", "node.1102.torsional",
    "element.1087.bottom.sigma_xx", "element.1087.bottom.tau_xy",
)

#: Scalar results a study can tabulate besides ``node.ID.COMPONENT``, ``element.ID.SURFACE.COMPONENT`` and
#: the wheel loads of a vehicle class ``dlc.CLASS`` and ``peak_factor.CLASS`` (``/wheel_loads``), with units.
SCALAR_RESULTS: dict[str, str] = {
    "extreme_emtl": "N", "max_damage_per_hour": "1/h", "max_damage_per_hour_rainflow": "1/h",
    "max_damage_per_hour_passage": "1/h", "min_life_years": "years", "vehicles_entered": "-",
    "vehicles_left": "-", "traffic.measured_mean_speed": "m/s", "traffic.measured_density": "veh/km/lane",
    "traffic.measured_flow": "veh/h/lane", "tyre_force_min": "N", "liftoffs": "-", "air_fraction": "-",
    "road.iri_left": "m/km", "road.iri_right": "m/km", "road.iri_implied": "m/km",
}
_NODE = re.compile(r"^node\.(\d+)\.(vertical|lateral|torsional)$")
_ELEMENT = re.compile(r"^element\.(\d+)\.(top|bottom)\.(sigma_xx|sigma_yy|tau_xy)$")
_WHEELS = re.compile(r"^(dlc|peak_factor)\.(\w+)$")


def result_unit(name: str) -> str:
    """Unit of a tabulated result name (raises KeyError for an unknown name)."""
    if name in SCALAR_RESULTS:
        return SCALAR_RESULTS[name]
    m = _NODE.match(name)
    if m:
        return "rad" if m.group(2) == "torsional" else "m"
    if _ELEMENT.match(name) or _WHEELS.match(name):
        return "Pa" if _ELEMENT.match(name) else "-"
    raise KeyError(name)


@dataclass(frozen=True)
class StudyConfig:
    """``[study]``: the study's own keys."""

    name: str | None = opt(None, "name of the study (default: the study file's stem)")
    scenario: str | None = opt(None, "base scenario file, relative to the study file (or give [base] alone)")
    combine: str = opt("product", "how axes combine: every combination, or the i-th value of each",
                       choices=("product", "zip"))
    replicates: int = opt(1, "runs per axis point, each with its own seed", min=1, max=100_000)
    seed: int | None = opt(None, "study seed: replicate seeds from numpy SeedSequence(seed)", min=0, max=2**63 - 1)
    output: str | None = opt(None, "study folder, relative to the working directory (default results/<name>)")
    tabulate: tuple[str, ...] = opt(factory=lambda: DEFAULT_TABULATE,
                                    doc="results in study.csv: extreme_emtl, max_damage_per_hour, "
                                        "node.ID.COMPONENT, element.ID.SURFACE.COMPONENT, ...")

    def _check(self) -> list[tuple[str, Any, str]]:
        out = []
        for name in self.tabulate:
            try:
                result_unit(name)
            except KeyError:
                out.append(("tabulate", name, "unknown result; known: " + ", ".join(SCALAR_RESULTS)
                            + ", node.ID.(vertical|lateral|torsional), "
                              "element.ID.(top|bottom).(sigma_xx|sigma_yy|tau_xy), dlc.CLASS, peak_factor.CLASS "
                              "(CLASS a vehicle class of the runs, e.g. heavy_truck)"))
        return out


@dataclass(frozen=True)
class Axis:
    """One axis of a study: a dotted scenario key and its values."""

    key: str
    values: tuple[Any, ...]

    @property
    def labels(self) -> tuple[str, ...]:
        """Short text of each value (for tables and legends)."""
        return tuple(value_label(v) for v in self.values)


@dataclass(frozen=True)
class StudyRun:
    """One run of a study.

    Attributes
    ----------
    index
        Position in the study (0-based; axis points in order, replicates innermost).
    values
        ``{axis key: value}`` of this run.
    replicate
        Replicate number (0-based).
    seed
        The run's ``run.seed``.
    scenario
        The validated effective scenario.
    text
        ``scenario.to_toml()``: what the key hashes and what the results file stores.
    key
        First 16 hex digits of the SHA-256 of ``text``; the results file is ``runs/<key>.h5``.
    """

    index: int
    values: dict[str, Any]
    replicate: int
    seed: int
    scenario: Scenario
    text: str
    key: str

    @property
    def filename(self) -> str:
        """The results file name inside ``runs/``."""
        return f"{self.key}.h5"

    @property
    def labels(self) -> dict[str, str]:
        """``{axis key: value label}``."""
        return {k: value_label(v) for k, v in self.values.items()}

    @property
    def label(self) -> str:
        """``key=value, ...`` of the axes and the seed."""
        parts = [f"{k}={v}" for k, v in self.labels.items()]
        return ", ".join(parts + [f"seed={self.seed}"])


@dataclass(frozen=True)
class Study:
    """A loaded, validated study file.

    Attributes
    ----------
    path
        The study file.
    text
        Its text.
    config
        The ``[study]`` table.
    base_source
        The file the base scenario came from (the study file for an inline ``[base]``).
    axes
        The axes in file order.
    runs
        Every run, all validated.
    output
        The study folder.
    overrides
        ``--set`` overrides applied to the base scenario.
    """

    path: Path
    text: str
    config: StudyConfig
    base_source: Path
    axes: tuple[Axis, ...]
    runs: tuple[StudyRun, ...]
    output: Path
    overrides: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """Name of the study."""
        return self.config.name or self.path.stem

    @property
    def tabulate(self) -> tuple[str, ...]:
        """The tabulated result names."""
        return self.config.tabulate

    def run_path(self, run: StudyRun) -> Path:
        """The results file of a run."""
        return self.output / "runs" / run.filename


def value_label(v: Any) -> str:
    """Short text of an axis value: ``poor``, ``33``, ``heavy_truck 0.2, light_truck 0.3, car 0.5``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {value_label(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(value_label(x) for x in v) + "]"
    return str(v)


def replicate_seeds(study_seed: int, replicates: int) -> list[int]:
    """The ``run.seed`` of each replicate: ``SeedSequence(study_seed).spawn(replicates)[r]``, 63 bits."""
    return [int(s.generate_state(1, np.uint64)[0] >> np.uint64(1))
            for s in np.random.SeedSequence(study_seed).spawn(replicates)]


def scenario_key(text: str, scenario: Scenario | None = None) -> str:
    """The run key of an effective scenario text: 16 hex digits of its SHA-256, with ``scenario`` the digest of
    the text and of its input files' contents (:func:`cosim.scenario.inputs.content_digest`: an edited site file
    makes other runs; a scenario without input files keeps the key of its text)."""
    if scenario is not None:
        from cosim.scenario.inputs import content_digest

        return content_digest(scenario, text)[:16]
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _flatten_axes(table: Any, source: str, prefix: str = "") -> list[Axis]:
    if not isinstance(table, dict):
        raise ConfigError(source, prefix or "axes", table, "axes is a table of dotted scenario keys")
    out: list[Axis] = []
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            if not v:
                raise ConfigError(source, f"axes.{key}", v, "an empty table is not an axis")
            out.extend(_flatten_axes(v, source, key))
        elif isinstance(v, list):
            if not v:
                raise ConfigError(source, f"axes.{key}", v, "an axis needs at least one value")
            out.append(Axis(key, tuple(v)))
        else:
            raise ConfigError(source, f"axes.{key}", v, "an axis is a list of values, e.g. [1, 2, 3]")
    return out


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with the tables of ``over`` merged in (values and arrays replace)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _set(data: dict[str, Any], key: str, value: Any, source: str) -> None:
    node = data
    parts = key.split(".")
    for i, p in enumerate(parts[:-1]):
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ConfigError(source, f"axes.{key}", value, f"{'.'.join(parts[: i + 1])} is not a table")
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def _related(a: str, b: str) -> bool:
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def loads_study(text: str, path: str | Path, overrides: tuple[str, ...] | list[str] = (),
                output: str | Path | None = None) -> Study:
    """Parse and validate a study from its TOML text (see :func:`load_study`)."""
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(src, "(file)", None, f"not valid TOML: {exc}") from None
    for k, v in data.items():
        if k not in ("format_version", "study", "base", "axes"):
            raise ConfigError(src, k, v, "unknown table; allowed: format_version, study, base, axes")
    fv = data.get("format_version", STUDY_FORMAT_VERSION)
    if fv != STUDY_FORMAT_VERSION:
        raise ConfigError(src, "format_version", fv, f"this cosim reads study format {STUDY_FORMAT_VERSION}")
    if not isinstance(data.get("study", {}), dict):
        raise ConfigError(src, "study", data["study"], "must be a table")
    cfg: StudyConfig = build(StudyConfig, data.get("study", {}), src, prefix="study")
    inline = data.get("base", {})
    if not isinstance(inline, dict):
        raise ConfigError(src, "base", inline, "must be a table of scenario tables")

    # the base scenario: file, [base] merged over it, --set on top
    if cfg.scenario is not None:
        base_path = Path(cfg.scenario)
        base_path = base_path if base_path.is_absolute() else path.resolve().parent / base_path
        if not base_path.exists():
            raise ConfigError(src, "study.scenario", cfg.scenario, f"base scenario file not found ({base_path})")
        try:
            base_data = tomllib.loads(base_path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(base_path, "(file)", None, f"not valid TOML: {exc}") from None
        base_src = base_path
    elif inline:
        base_data, base_src = {}, path
    else:
        raise ConfigError(src, "study.scenario", None, "give the base scenario: study.scenario = FILE or a [base] table")
    base_data = _merge(base_data, inline)
    if overrides:
        base_data = apply_overrides(base_data, list(overrides), src)
    where = f"{src} ([base])" if inline and cfg.scenario is None else (
        f"{base_src} (with [base] of {src})" if inline else str(base_src))
    if overrides:
        where += f" (--set {' '.join(overrides)})"
    try:
        scenario_from_dict(base_data, base_src)
    except ConfigError as exc:
        raise ConfigError(where, exc.key, exc.value, exc.message) from None

    axes = _flatten_axes(data.get("axes", {}), src)
    keys = [a.key for a in axes]
    for i, a in enumerate(axes):
        for b in axes[:i]:
            if _related(a.key, b.key):
                raise ConfigError(src, f"axes.{a.key}", list(a.values), f"overlaps axis {b.key}")
    if cfg.combine == "zip" and axes:
        n = len(axes[0].values)
        for a in axes[1:]:
            if len(a.values) != n:
                raise ConfigError(src, f"axes.{a.key}", list(a.values),
                                  f'combine = "zip" needs axes of one length: {axes[0].key} has {n} values, '
                                  f"this one {len(a.values)}")
    if "run.seed" in keys and cfg.replicates > 1:
        raise ConfigError(src, "study.replicates", cfg.replicates,
                          "run.seed is an axis: give either seeds on the axis or replicates, not both")
    if cfg.replicates > 1 and cfg.seed is None:
        raise ConfigError(src, "study.seed", None, "replicates > 1 need a study seed (study.seed = INTEGER)")
    seeds: list[int | None] = replicate_seeds(cfg.seed, cfg.replicates) if cfg.seed is not None else [None]
    if cfg.seed is not None and "run.seed" in keys:
        raise ConfigError(src, "study.seed", cfg.seed, "run.seed is an axis: the study seed would be ignored")

    if not axes:
        points: list[tuple[Any, ...]] = [()]
    elif cfg.combine == "product":
        points = list(itertools.product(*(a.values for a in axes)))
    else:
        points = list(zip(*(a.values for a in axes)))

    runs: list[StudyRun] = []
    seen: dict[str, StudyRun] = {}
    for point in points:
        for r, seed in enumerate(seeds):
            d = copy.deepcopy(base_data)
            values = dict(zip(keys, point))
            for k, v in values.items():
                _set(d, k, v, src)
            if seed is not None:
                _set(d, "run.seed", seed, src)
            try:
                sc = scenario_from_dict(d, base_src)
            except ConfigError as exc:
                hit = next((k for k in keys if _related(exc.key, k)), None)
                combo = ", ".join(f"{k}={value_label(v)}" for k, v in values.items())
                if hit is not None:
                    extra = "" if exc.key == hit else f" ({exc.key} = {exc.value!r})"
                    others = ", ".join(f"{k}={value_label(v)}" for k, v in values.items() if k != hit)
                    extra += f" (in the run with {others})" if others else ""
                    raise ConfigError(f"{src} (axes.{hit})", hit, values[hit], exc.message + extra) from None
                raise ConfigError(f"{src} (axes: {combo})", exc.key, exc.value, exc.message) from None
            text_r = sc.to_toml()
            run = StudyRun(len(runs), values, r, sc.run.seed, sc, text_r, scenario_key(text_r, sc))
            if run.key in seen:
                other = seen[run.key]
                raise ConfigError(src, "axes", run.label,
                                  f"runs {other.index} ({other.label}) and {run.index} are the same scenario")
            seen[run.key] = run
            runs.append(run)
    check_rings(runs, src)
    if "tabulate" in data.get("study", {}):  # the defaults name the prototype's nodes: any bridge may leave them empty
        check_tabulate(cfg.tabulate, [r.scenario for r in runs], src)
    out = Path(output) if output is not None else Path(cfg.output or f"results/{cfg.name or path.stem}")
    return Study(path, text, cfg, base_src, tuple(axes), tuple(runs), out, tuple(overrides))


def check_rings(runs: list[StudyRun], source: str | Path) -> None:
    """Refuse a run whose ring cannot hold the vehicles its own seed deals to a lane.

    :func:`cosim.scenario.loading.check_density` (part of every scenario's validation) checks the evenest
    deal; the run's seed decides the actual one, so with long vehicles near the limit one seed of a study can
    overfill a lane that another fills.  :func:`cosim.pipeline.setup.check_ring` makes that seed's placements
    (no SUMO is started; under a millisecond a run), so such a run is refused here, before any run starts,
    instead of failing as a run.

    Raises
    ------
    ConfigError
        ``traffic.density``, naming the study file, the run's axis values and seed, the lane and its vehicles.
    """
    from cosim.pipeline.setup import check_ring

    for run in runs:
        try:
            check_ring(run.scenario)
        except ConfigError as exc:
            raise ConfigError(f"{source} (run {run.index}: {run.label})", exc.key, exc.value, exc.message) from None


def _mesh_key(sc: Scenario) -> str:
    """What the deck mesh of a run depends on (runs with the same key share the mesh)."""
    b = sc.bridge
    if b.model == "modal-file":
        p = Path(b.path)
        return f"modal-file {(p if p.is_absolute() else sc.base_dir / p).resolve()}"
    from cosim.pipeline.bridge import model_inputs

    inputs = {k: v for k, v in model_inputs(b).items() if k not in ("cache_version", "n_modes", "max_frequency")}
    return json.dumps(inputs, sort_keys=True, default=str)


def _vehicle_classes(sc: Scenario) -> list[str]:
    """The vehicle classes of a run's wheel-load summary (``/wheel_loads/classes``): the library classes, the
    models of listed vehicles and, for site traffic, the models of the site's WIM records."""
    from cosim.pipeline.lockstep import wheel_load_classes

    names = list(wheel_load_classes(sc)[0])
    if sc.traffic.source == "site":
        from cosim.scenario.site import load

        fleet = load(sc).fleet
        names += [m.name for m in (fleet.models if fleet is not None else ())]
    return names


def check_tabulate(names: tuple[str, ...] | list[str], scenarios: list[Scenario], source: str | Path) -> None:
    """Refuse a tabulated result no run can have (its column in ``study.csv`` would be empty).

    Parameters
    ----------
    names
        The tabulated result names (already of a known form, :func:`result_unit`).
    scenarios
        The scenarios of the study's runs.
    source
        The study file, for the error.

    Raises
    ------
    ConfigError
        ``study.tabulate`` and the name: ``node.ID.*`` / ``element.ID.*.*`` with an id that the deck mesh of
        no run has (the mesh is assembled, or read from the modal file, once per distinct bridge; no mode is
        solved), or ``dlc.CLASS`` / ``peak_factor.CLASS`` with a class that no run's wheel-load summary has.
    """
    nodes = [(n, int(m.group(1))) for n in names if (m := _NODE.match(n))]
    elements = [(n, int(m.group(1))) for n in names if (m := _ELEMENT.match(n))]
    classes = [(n, m.group(2)) for n in names if (m := _WHEELS.match(n))]
    if nodes or elements:
        from cosim.pipeline.setup import deck_mesh

        meshes: dict[str, Any] = {}
        for sc in scenarios:
            key = _mesh_key(sc)
            if key in meshes:
                continue
            try:
                meshes[key] = deck_mesh(sc)
            except ConfigError:
                raise
            except (OSError, ValueError, KeyError) as exc:  # an unreadable modal file: its runs will say so
                log.warning("cannot check the tabulated node and element ids against the bridge of %s: %s",
                            sc.source, exc)
                meshes[key] = None
        if any(m is None for m in meshes.values()):
            nodes, elements = [], []
        for found, what, attr in ((nodes, "node", "node_ids"), (elements, "element", "element_ids")):
            ids = [np.asarray(getattr(m, attr)).astype(np.int64) for m in meshes.values()]
            known = set(np.concatenate(ids).tolist()) if ids else set()
            for name, i in found:
                if i not in known:
                    span = f"{min(known)} .. {max(known)}" if known else "none"
                    raise ConfigError(source, "study.tabulate", name,
                                      f"no deck {what} {i} in the bridge of the runs ({what} ids {span})")
    if classes:
        known_classes: list[str] = []
        seen: set[str] = set()
        for sc in scenarios:
            key = repr((sc.traffic.vehicles, sc.traffic.source, sc.traffic.site, str(sc.base_dir)))
            if key in seen:
                continue
            seen.add(key)
            known_classes += [c for c in _vehicle_classes(sc) if c not in known_classes]
        for name, cls in classes:
            if cls not in known_classes:
                raise ConfigError(source, "study.tabulate", name,
                                  f"no vehicle class {cls!r} in the runs' wheel loads; known: "
                                  + ", ".join(known_classes))


def load_study(path: str | Path, overrides: tuple[str, ...] | list[str] = (),
               output: str | Path | None = None) -> Study:
    """Load a study file and build and validate every run's scenario.

    Parameters
    ----------
    path
        The study file (TOML).
    overrides
        ``section.key=value`` overrides applied to the base scenario (``cosim study --set``).
    output
        Study folder (default ``study.output``, else ``results/<name>``).

    Returns
    -------
    Study

    Raises
    ------
    ConfigError
        Naming the study file, the axis (or key) and the value of the first problem found.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(path, "(file)", str(path), "study file not found")
    return loads_study(path.read_text(encoding="utf-8"), path, overrides, output)


def manifest(study: Study) -> dict[str, Any]:
    """The plain description of a study written to ``study.json`` (no results)."""
    return {
        "format_version": STUDY_FORMAT_VERSION, "name": study.name, "study_file": study.path.name,
        "base_scenario": study.base_source.name, "combine": study.config.combine,
        "replicates": study.config.replicates, "seed": study.config.seed, "overrides": list(study.overrides),
        "axes": [{"key": a.key, "values": json.loads(json.dumps(list(a.values))), "labels": list(a.labels)}
                 for a in study.axes],
        "durations": sorted({r.scenario.run.duration for r in study.runs}),
        "tabulate": list(study.tabulate),
        "units": {n: result_unit(n) for n in study.tabulate},
    }


__all__ = [
    "DEFAULT_TABULATE",
    "Axis",
    "Study",
    "StudyConfig",
    "StudyRun",
    "check_tabulate",
    "load_study",
    "loads_study",
    "manifest",
    "replicate_seeds",
    "result_unit",
    "scenario_key",
    "value_label",
]
