"""Traffic sources: SUMO (libsumo), the cellular automaton, listed vehicles, replay."""

from __future__ import annotations

from cosim.config import Scenario
from cosim.traffic.base import RoadPath, TrafficFrame, TrafficSource

__all__ = ["RoadPath", "TrafficFrame", "TrafficSource", "make_source", "road_path"]


def road_path(scenario: Scenario) -> RoadPath:
    """The roadway-bridge-roadway path of a scenario."""
    t = scenario.traffic
    return RoadPath(
        approach=scenario.road.approach_length, bridge=scenario.bridge.length, exit=scenario.road.exit,
        lanes=t.lanes, lane_width=t.lane_width, periodic=(t.boundary == "periodic" and t.source != "listed") or t.source == "ca",
    )


def make_source(scenario: Scenario) -> TrafficSource:
    """The traffic source named by ``traffic.source`` (not yet started: call ``reset()``)."""
    src = scenario.traffic.source
    if src == "sumo":
        from cosim.traffic.sumo import SumoTraffic

        return SumoTraffic(scenario)
    if src == "ca":
        from cosim import seeds
        from cosim.traffic.ca import CATraffic

        return CATraffic.from_scenario(scenario, seeds.generator(scenario.run.seed, "ca"))
    if src == "listed":
        from cosim.traffic.listed import ListedTraffic

        return ListedTraffic.from_scenario(scenario)
    raise ValueError(f"unknown traffic source {src!r}")  # config validation prevents this
