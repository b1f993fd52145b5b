"""Vehicle classes: the FHWA 13-class scheme and its map to the model classes.

Site counts and WIM records name vehicles by the FHWA 13-category scheme
(FHWA, *Traffic Monitoring Guide*, 2016, section 4.4 and appendix C
"Vehicle types"); cosim simulates the model classes of the vehicle library
(:func:`cosim.vehicles.library.available`: ``car``, ``light_truck``,
``heavy_truck``).  :class:`ClassMap` maps one to the other and, for a record
without a class, the axle count and axle groups to an FHWA class.  Both maps
are overridable (:meth:`ClassMap.with_overrides`, :func:`load_class_map`).

Heavy vehicles that come from WIM records (model class ``heavy_truck`` by
default, :attr:`ClassMap.wim_classes`) get their own per-record dynamic model
(:mod:`cosim.site.trucks`); the others use the library model of their class.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cosim.core.errors import ConfigError
from cosim.vehicles import library

FHWA_CLASSES: dict[int, str] = {
    1: "motorcycles",
    2: "passenger cars",
    3: "other two-axle, four-tire single-unit vehicles",
    4: "buses",
    5: "two-axle, six-tire, single-unit trucks",
    6: "three-axle single-unit trucks",
    7: "four or more axle single-unit trucks",
    8: "four or fewer axle single-trailer trucks",
    9: "five-axle single-trailer trucks",
    10: "six or more axle single-trailer trucks",
    11: "five or fewer axle multi-trailer trucks",
    12: "six-axle multi-trailer trucks",
    13: "seven or more axle multi-trailer trucks",
}
"""The FHWA 13 vehicle categories (Traffic Monitoring Guide 2016, section 4.4)."""

SINGLE_UNIT: frozenset[int] = frozenset({1, 2, 3, 4, 5, 6, 7})
"""FHWA classes of one rigid unit (no trailer)."""
SINGLE_TRAILER: frozenset[int] = frozenset({8, 9, 10})
"""FHWA classes of a tractor with one semitrailer."""
MULTI_TRAILER: frozenset[int] = frozenset({11, 12, 13})
"""FHWA classes of a tractor with two or more trailers."""

DEFAULT_MODEL_CLASS: dict[int, str] = {
    1: "car", 2: "car", 3: "car",
    4: "heavy_truck",
    5: "light_truck",
    6: "heavy_truck", 7: "heavy_truck", 8: "heavy_truck", 9: "heavy_truck", 10: "heavy_truck",
    11: "heavy_truck", 12: "heavy_truck", 13: "heavy_truck",
}
"""Default FHWA class -> model class.  Classes 1-3 (motorcycles, cars, pickups and
vans) are light two-axle vehicles: ``car``; class 5 (two-axle six-tire trucks,
the library's 12 t two-axle truck): ``light_truck``; buses and every truck of
three or more axles or with a trailer: ``heavy_truck``."""

TANDEM_SPACING: float = 2.438
"""Axles closer than this [m] form one axle group (tandem, tridem): 96 in, the
largest spread of a tandem axle in 23 CFR 658.5 ("Tandem axle")."""

LIGHT_TWO_AXLE: float = 44.5e3
"""Gross weight [N] below which a two-axle record without class is FHWA class 3
(10 000 lb, the upper bound of light-duty vehicle weight classes 1-2 in the US
gross vehicle weight rating classes, 49 CFR 565.15)."""


def axle_groups(spacings: Sequence[float], threshold: float = TANDEM_SPACING) -> tuple[tuple[int, ...], ...]:
    """The axle groups of a vehicle: indices of consecutive axles closer than ``threshold`` [m]."""
    groups: list[list[int]] = [[0]]
    for i, s in enumerate(spacings, start=1):
        if s < threshold:
            groups[-1].append(i)
        else:
            groups.append([i])
    return tuple(tuple(g) for g in groups)


def fhwa_from_axles(n_axles: int, spacings: Sequence[float], gross: float) -> int:
    """The FHWA class of a record without class, from its axles (default rule).

    ``g`` is the number of axle groups (:func:`axle_groups`):

    * 2 axles: class 3 below :data:`LIGHT_TWO_AXLE`, else 5;
    * 3 axles: 6 if ``g <= 2`` (single unit with a tandem), else 8 (2S1);
    * 4 axles: 7 if ``g <= 2``, else 8;
    * 5 axles: 11 if ``g == 5`` (2S1-2 double), else 9;
    * 6 axles: 12 if ``g >= 5``, else 10;
    * 7 or more axles: 13 if ``g >= 5``, else 10.

    Raises
    ------
    ValueError
        For fewer than 2 axles.
    """
    g = len(axle_groups(spacings))
    if n_axles < 2:
        raise ValueError("a vehicle has at least 2 axles")
    if n_axles == 2:
        return 3 if gross < LIGHT_TWO_AXLE else 5
    if n_axles == 3:
        return 6 if g <= 2 else 8
    if n_axles == 4:
        return 7 if g <= 2 else 8
    if n_axles == 5:
        return 11 if g == 5 else 9
    if n_axles == 6:
        return 12 if g >= 5 else 10
    return 13 if g >= 5 else 10


@dataclass(frozen=True)
class ClassMap:
    """The map from site classes to model classes.

    Attributes
    ----------
    model
        FHWA class (1..13) -> model class name (default :data:`DEFAULT_MODEL_CLASS`).
    by_axles
        Axle count -> FHWA class, overriding :func:`fhwa_from_axles` for
        records without class (empty by default).
    wim_classes
        Model classes whose vehicles are drawn from the WIM records, each with
        its own dynamic model (default ``("heavy_truck",)``).
    """

    model: Mapping[int, str] = field(default_factory=lambda: dict(DEFAULT_MODEL_CLASS))
    by_axles: Mapping[int, int] = field(default_factory=dict)
    wim_classes: tuple[str, ...] = ("heavy_truck",)

    def model_class(self, fhwa: int) -> str:
        """The model class of FHWA class ``fhwa`` (KeyError if unmapped)."""
        return self.model[fhwa]

    def fhwa_class(self, n_axles: int, spacings: Sequence[float], gross: float) -> int:
        """FHWA class of a record without class: :attr:`by_axles`, else :func:`fhwa_from_axles`."""
        if n_axles in self.by_axles:
            return self.by_axles[n_axles]
        return fhwa_from_axles(n_axles, spacings, gross)

    def resolve(self, label: str, source: str, key: str = "class", column: int | None = None) -> tuple[int | None, str]:
        """A class label from a file -> (FHWA class or None, model class).

        A label is an FHWA class number (``"9"``) or a model class name
        (``"heavy_truck"``).

        Parameters
        ----------
        label
            The label as written.
        source
            Where it comes from (``"<file> line <n>"``).
        key
            The column (or key) it comes from.
        column
            Position of that column in the header, from 1 (named in the error), if known.

        Raises
        ------
        ConfigError
            A label the map does not know, naming ``source``, ``key`` (and ``column``) and the label.
        """
        s = label.strip()
        if s in library.available():
            return None, s
        try:
            f = float(s)
        except ValueError:
            f = math.nan
        if math.isfinite(f) and f == int(f) and int(f) in self.model:
            return int(f), self.model[int(f)]
        known = ", ".join([str(k) for k in sorted(self.model)] + list(library.available()))
        col = f" (column {column})" if column is not None else ""
        raise ConfigError(source, key, label, f"unknown class{col}; known: FHWA classes and model classes {known}")

    def with_overrides(self, model: Mapping[Any, str] | None = None, by_axles: Mapping[Any, Any] | None = None,
                       wim_classes: Sequence[str] | None = None, source: str = "<class map>",
                       keys: tuple[str, str] = ("model", "by_axles")) -> ClassMap:
        """A copy with some entries replaced (keys may be strings, as in TOML).

        ``keys`` names the two tables in errors: ``model`` and ``by_axles`` in a class-map file, the scenario's
        ``traffic.site.classes`` and ``traffic.site.by_axles`` for its overrides.

        Raises
        ------
        ConfigError
            An FHWA class outside 1..13, an unknown model class, a bad axle count.
        """
        new_model = dict(self.model)
        for k, v in (model or {}).items():
            c = _int_key(k, source, keys[0], 1, 13)
            if v not in library.available():
                raise ConfigError(source, f"{keys[0]}.{k}", v, f"unknown model class; known: {', '.join(library.available())}")
            new_model[c] = v
        new_axles = dict(self.by_axles)
        for k, v in (by_axles or {}).items():
            n = _int_key(k, source, keys[1], 2, 20)
            c = _int_key(v, source, f"{keys[1]}.{k}", 1, 13)
            new_axles[n] = c
        wc = self.wim_classes if wim_classes is None else tuple(wim_classes)
        for c in wc:
            if c not in library.available():
                raise ConfigError(source, "wim_classes", c, f"unknown model class; known: {', '.join(library.available())}")
        return replace(self, model=new_model, by_axles=new_axles, wim_classes=wc)


def _int_key(k: Any, source: str, key: str, lo: int, hi: int) -> int:
    try:
        i = int(k)
    except (TypeError, ValueError):
        raise ConfigError(source, key, k, "expected an integer") from None
    if str(k).strip() != str(i) and k != i:
        raise ConfigError(source, key, k, "expected an integer")
    if not lo <= i <= hi:
        raise ConfigError(source, key, k, f"out of range {lo}..{hi}")
    return i


DEFAULT_CLASS_MAP = ClassMap()
"""The default map (:data:`DEFAULT_MODEL_CLASS`, no axle overrides, WIM for heavy trucks)."""


def load_class_map(path: str | Path) -> ClassMap:
    """A class map from a TOML file overriding the default.

    The file may hold ``[model]`` (FHWA class -> model class, e.g. ``4 =
    "light_truck"``), ``[by_axles]`` (axle count -> FHWA class) and
    ``wim_classes = ["heavy_truck"]``; see ``docs/site_data.md``.

    Raises
    ------
    ConfigError
        Unknown keys or values.
    """
    src = str(path)
    try:
        with Path(path).open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(src, "file", src, "no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(src, "toml", None, str(e)) from None
    for k in data:
        if k not in ("model", "by_axles", "wim_classes"):
            raise ConfigError(src, k, data[k], "unknown key; allowed: model, by_axles, wim_classes")
    return DEFAULT_CLASS_MAP.with_overrides(data.get("model"), data.get("by_axles"), data.get("wim_classes"), src)
