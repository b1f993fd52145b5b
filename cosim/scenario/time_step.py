"""Whether ``run.dt`` resolves the road roughness the vehicles ride over (a warning, checked before any run).

The tyre forces carry the roughness up to the band's highest spatial frequency ``road.n_max`` [cycle/m], so
up to the temporal frequency ``v n_max`` [Hz] at speed ``v``; their damping part ``c r'`` has a nearly flat
spectrum up to there (the roughness slope's PSD ``(2 pi n)^2 phi(n)`` is flat for ``phi ~ n^-2``, report Eq. 5).
The coupled step (Newmark's average acceleration, report section 2.3) sees these forces only at the structural
steps, so a step that covers a good part of the shortest wavelength ``1 / n_max`` resolves the fast part of
the wheel loads coarsely.  Extremes and, much more, the fatigue damage then come out low: Matsui's S-N law
``N = (C2 / S)^(1 / C1)`` (report Eq. 14b-c, ``C1 = 0.0784``) makes the damage grow with the load to the power
12.8, so 0.6 % on the extreme EMTL is about 7 % on the damage.

Measured (``docs/time_step.md``): the main job on the poor road (``road.roughness = "poor"``, 30 s, SUMO traffic
at a 30 m/s limit, the default tyre footprint), each step against ``run.dt = 0.5 ms`` (23.6 steps per
wavelength):

========  ====================  ==============  ===================
run.dt    steps per wavelength  extreme EMTL    largest damage/hour
========  ====================  ==============  ===================
1 ms      11.8                  -0.12 %         -1.4 %
2 ms      5.9 (the default)     -0.60 %         -7.1 %
4 ms      2.9                   -2.7 %          -27 %
5 ms      2.4                   -4.2 %          -39 %
10 ms     1.2                   -12 %           -82 %
========  ====================  ==============  ===================

With the band cut at ``n_max = 1 cycle/m`` the same runs agree within 0.6 % up to 10 ms, so the roughness band,
not the vehicles' own frequencies (up to 21 Hz, the heavy truck's axle hop), sets the step.  A measured
profile (``road.profile``) is not checked: its content is that of its file.
"""

from __future__ import annotations

from cosim.scenario.model import Scenario, resolve_phi0

STEPS_PER_WAVELENGTH_WARN = 5.0
"""Fewest structural steps over the shortest roughness wavelength at the highest speed before a warning
(below it the largest damage is more than about 10 % low on a poor road, the table above)."""
STEPS_PER_WAVELENGTH_GOOD = 10.0
"""Steps per shortest wavelength of the step the warning suggests (damage within about 2 %, the table above)."""
NICE_STEPS = (0.005, 0.004, 0.0025, 0.002, 0.001, 0.0005, 0.0004, 0.00025, 0.0002, 0.0001, 0.00005)
"""Candidate steps [s] for the suggestion (the largest that divides ``traffic.step`` is offered)."""


def highest_speed(scenario: Scenario) -> float:
    """The highest speed [m/s] a vehicle of the run is expected to reach: the largest listed speed, else the
    speed limit (SUMO's drivers spread a few per cent around it)."""
    t = scenario.traffic
    if t.source == "listed":
        return max((float(v.speed) for v in t.vehicles), default=0.0)
    return float(t.speed_limit)


def steps_per_wavelength(scenario: Scenario) -> float | None:
    """Structural steps over the shortest roughness wavelength ``1 / road.n_max`` at :func:`highest_speed`,
    or None when the road has no random roughness (none, or a measured profile) or no vehicle moves."""
    road = scenario.road
    if road.profile is not None or resolve_phi0(road)[0] == 0.0:
        return None
    v = highest_speed(scenario)
    if v <= 0.0:
        return None
    return 1.0 / (v * road.n_max * scenario.run.dt)


def suggested_step(scenario: Scenario, steps: float = STEPS_PER_WAVELENGTH_GOOD) -> float:
    """The largest of :data:`NICE_STEPS` [s] that gives at least ``steps`` steps per shortest wavelength and
    divides ``traffic.step`` (as ``run.dt`` must), else ``traffic.step / k`` for the smallest such ``k``."""
    target = 1.0 / (highest_speed(scenario) * scenario.road.n_max * steps)
    step = scenario.traffic.step
    for dt in NICE_STEPS:
        k = step / dt
        if dt <= target * (1.0 + 1e-9) and abs(k - round(k)) < 1e-9:
            return dt
    k = 1
    while step / k > target * (1.0 + 1e-9):
        k += 1
    return step / k


def time_step_warning(scenario: Scenario) -> str | None:
    """The warning for a ``run.dt`` that gives fewer than :data:`STEPS_PER_WAVELENGTH_WARN` steps over the
    shortest roughness wavelength at the highest speed, with the step that gives
    :data:`STEPS_PER_WAVELENGTH_GOOD`, or None."""
    n = steps_per_wavelength(scenario)
    if n is None or n >= STEPS_PER_WAVELENGTH_WARN:
        return None
    road, dt = scenario.road, scenario.run.dt
    v = highest_speed(scenario)
    good = suggested_step(scenario)
    return (f"run.dt = {dt:g} s takes {n:.1f} steps over the shortest roughness wavelength (1 / road.n_max = "
            f"{1.0 / road.n_max:.3g} m at {v:g} m/s: {v * road.n_max:.0f} Hz), so the fast part of the tyre forces is "
            "resolved coarsely and extremes and fatigue damage come out low (the prototype's poor road at 30 m/s: "
            "2.9 steps gave the extreme EMTL 2.7 % and the largest damage 27 % low, 1.2 steps 12 % and 82 %; "
            f"docs/time_step.md); run.dt = {good:g} s gives {1.0 / (v * road.n_max * good):.0f} steps "
            "(damage within about 2 %)")
