"""The vehicle library: one TOML data file per vehicle class.

Each file in ``cosim/vehicles/data`` holds a ``[traffic]`` table (the SUMO vType
and the cellular-automaton class) and the dynamic model tables.  Traffic and
dynamics read the same file so they never disagree.  Class names are the file
names without ``.toml``; :data:`CLASS_ORDER` fixes the integer class codes used
in traffic frames and results files.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError
from cosim.schema import build, opt

DATA_DIR = Path(__file__).parent / "data"

CLASS_ORDER: tuple[str, ...] = ("car", "light_truck", "heavy_truck")
"""Integer class codes: ``CLASS_ORDER.index(name)``."""


@dataclass(frozen=True)
class TrafficType:
    """Traffic-side description of a vehicle class (SUMO vType, CA class).

    Attributes
    ----------
    length
        Bumper-to-bumper length [m].
    min_gap
        Standstill gap to the leader [m].
    accel, decel
        Maximum acceleration and comfortable deceleration [m/s^2].
    max_speed
        Maximum speed [m/s].
    sigma
        Krauss driver imperfection [-], 0..1.
    tau
        Desired time headway [s].
    speed_dev
        Standard deviation of the speed factor [-].
    vclass
        SUMO vehicle class.
    ca_cells
        Cells of the cellular automaton the vehicle occupies [-].
    """

    length: float = opt(doc="bumper-to-bumper length", unit="m", min=0.5, max=40.0)
    min_gap: float = opt(2.5, "standstill gap to the leader", unit="m", min=0.0, max=20.0)
    accel: float = opt(2.6, "maximum acceleration", unit="m/s^2", min=0.0, min_open=True, max=10.0)
    decel: float = opt(4.5, "comfortable deceleration", unit="m/s^2", min=0.0, min_open=True, max=15.0)
    max_speed: float = opt(30.0, "maximum speed", unit="m/s", min=0.0, min_open=True, max=80.0)
    sigma: float = opt(0.5, "Krauss driver imperfection", min=0.0, max=1.0)
    tau: float = opt(1.0, "desired time headway", unit="s", min=0.0, min_open=True, max=10.0)
    speed_dev: float = opt(0.1, "standard deviation of the speed factor", min=0.0, max=1.0)
    vclass: str = opt("passenger", "SUMO vehicle class")
    ca_cells: int = opt(1, "cellular-automaton cells occupied", min=1, max=10)


def class_code(name: str) -> int:
    """Integer code of a vehicle class (index in :data:`CLASS_ORDER`)."""
    return CLASS_ORDER.index(name)


def available() -> tuple[str, ...]:
    """Names of the vehicle classes in the library, in :data:`CLASS_ORDER`."""
    names = {p.stem for p in DATA_DIR.glob("*.toml")}
    ordered = [n for n in CLASS_ORDER if n in names]
    return tuple(ordered)


def data_file(name: str) -> Path:
    """Path of the data file of class ``name``.

    Raises
    ------
    ConfigError
        If there is no such class.
    """
    path = DATA_DIR / f"{name}.toml"
    if name not in CLASS_ORDER or not path.exists():
        raise ConfigError(DATA_DIR, "vehicle class", name, f"unknown vehicle class; known: {', '.join(available())}")
    return path


@functools.lru_cache(maxsize=None)
def _raw(name: str) -> dict[str, Any]:
    path = data_file(name)
    with path.open("rb") as fh:
        return tomllib.load(fh)


def raw_data(name: str) -> dict[str, Any]:
    """The parsed TOML data of class ``name`` (a fresh copy of the cached parse)."""
    import copy

    return copy.deepcopy(_raw(name))


@functools.lru_cache(maxsize=None)
def traffic_type(name: str) -> TrafficType:
    """The :class:`TrafficType` of class ``name`` from its ``[traffic]`` table."""
    data = _raw(name)
    if "traffic" not in data:
        raise ConfigError(data_file(name), "traffic", None, "the [traffic] table is missing")
    return build(TrafficType, data["traffic"], data_file(name), prefix="traffic")
