"""SUMO demand (vehicle types, routes, vehicles, flows) for the path network.

* Ring: every vehicle is inserted at time 0 at a fixed position and lane on a
  route that starts on its edge and repeats the ring often enough to outlast the
  simulation; with ``--time-to-teleport -1`` nobody leaves, so the count and the
  density are fixed.
* Open road: one flow per lane on ``lead_in .. run_out`` whose vehicle type is
  drawn from a ``vTypeDistribution`` with the requested composition; headways are
  uniform (``vehsPerHour``) or exponential (Poisson arrivals, ``period="exp(rate)"``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from sumo_net.network import NetworkSpec, cache_root


@dataclass(frozen=True)
class VType:
    """A SUMO vehicle type (units SI: m, m/s, m/s^2, s)."""

    id: str
    length: float
    min_gap: float
    accel: float
    decel: float
    max_speed: float
    sigma: float
    tau: float
    speed_dev: float
    vclass: str
    car_follow_model: str = "Krauss"

    def xml(self, probability: float | None = None) -> str:
        """The ``<vType>`` element."""
        prob = f' probability="{probability:.9g}"' if probability is not None else ""
        emergency = max(9.0, self.decel)
        return (
            f'    <vType id={quoteattr(self.id)} length="{self.length:.6g}" minGap="{self.min_gap:.6g}" '
            f'accel="{self.accel:.6g}" decel="{self.decel:.6g}" emergencyDecel="{emergency:.6g}" '
            f'maxSpeed="{self.max_speed:.6g}" sigma="{self.sigma:.6g}" tau="{self.tau:.6g}" '
            f'speedDev="{self.speed_dev:.6g}" vClass="{self.vclass}" carFollowModel="{self.car_follow_model}"{prob}/>'
        )


@dataclass(frozen=True)
class Placement:
    """One vehicle placed on the ring at time 0.

    Attributes
    ----------
    id
        SUMO vehicle id.
    vtype
        Vehicle type id.
    edge
        Edge the front bumper is on.
    pos
        Front bumper position along the edge [m].
    lane
        Lane index (0 = rightmost).
    """

    id: str
    vtype: str
    edge: str
    pos: float
    lane: int


def _key(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def _write(path: Path, text: str) -> Path:
    """Write ``text`` atomically (the cache folder is keyed, so identical inputs give identical files)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and path.read_text() == text:
        return path
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def ring_routes(spec: NetworkSpec, vtypes: list[VType], placements: list[Placement], horizon: float,
                cache_dir: Path | None = None) -> Path:
    """Write the ring demand: all vehicles inserted at t = 0 at their placements.

    Parameters
    ----------
    spec
        The (periodic) network.
    vtypes
        Vehicle types used by the placements.
    placements
        Where every vehicle starts.
    horizon
        Simulated time the routes must last [s]; the ring is repeated so that
        a vehicle at the highest maximum speed does not reach the route's end.
    cache_dir
        Cache root (default :func:`sumo_net.network.cache_root`).
    """
    if not spec.periodic:
        raise ValueError("ring_routes needs a periodic network")
    vmax = max(v.max_speed for v in vtypes) * 1.3  # speed factors above 1
    repeat = int(math.ceil(vmax * horizon / spec.ring_length)) + 4
    edges = list(spec.edges)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
    lines += [v.xml() for v in vtypes]
    for i, e in enumerate(edges):
        order = edges[i:] + edges[:i]
        lines.append(f'    <route id="ring_{e}" edges="{" ".join(order)}" repeat="{repeat}"/>')
    for p in sorted(placements, key=lambda p: p.id):
        lines.append(
            f'    <vehicle id={quoteattr(p.id)} type={quoteattr(p.vtype)} route="ring_{p.edge}" depart="0" '
            f'departPos="{p.pos:.4f}" departLane="{p.lane}" departSpeed="0"/>'
        )
    lines.append("</routes>")
    text = "\n".join(lines) + "\n"
    payload = {"spec": spec.key(), "text": _key({"t": text})}
    return _write((cache_dir or cache_root()) / "sumo" / spec.key() / f"ring_{_key(payload)}.rou.xml", text)


def open_flows(spec: NetworkSpec, vtypes: list[VType], shares: dict[str, float], flow_per_lane: float,
               horizon: float, arrivals: str = "uniform", cache_dir: Path | None = None) -> Path:
    """Write the open-road demand: one flow per lane with a type distribution.

    Parameters
    ----------
    spec
        The (open) network.
    vtypes
        Vehicle types, ids as in ``shares``.
    shares
        Share of each type (sums to 1).
    flow_per_lane
        Inflow per lane [veh/h].
    horizon
        End of the flows [s].
    arrivals
        ``"uniform"`` (constant headway) or ``"poisson"`` (exponential headways).
    """
    if spec.periodic:
        raise ValueError("open_flows needs an open network")
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>", '    <vTypeDistribution id="mix">']
    for v in vtypes:
        if shares.get(v.id, 0.0) > 0:
            lines.append("    " + v.xml(probability=shares[v.id]))
    lines.append("    </vTypeDistribution>")
    lines.append(f'    <route id="open" edges="{" ".join(spec.edges)}"/>')
    for lane in range(spec.lanes):
        if arrivals == "poisson":
            rate = flow_per_lane / 3600.0
            rate_attr = f'period="exp({rate:.9g})"'
        else:
            rate_attr = f'vehsPerHour="{flow_per_lane:.9g}"'
        lines.append(
            f'    <flow id="lane{lane}" type="mix" route="open" begin="0" end="{horizon:.3f}" {rate_attr} '
            f'departLane="{lane}" departSpeed="max" departPos="base"/>'
        )
    lines.append("</routes>")
    text = "\n".join(lines) + "\n"
    payload = {"spec": spec.key(), "text": _key({"t": text}), "types": [asdict(v) for v in vtypes]}
    return _write((cache_dir or cache_root()) / "sumo" / spec.key() / f"open_{_key(payload)}.rou.xml", text)
