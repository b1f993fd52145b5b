"""Measurements on the CA (fundamental diagrams) and the closed forms they are checked against.

Flow estimator: the space-mean flow of a lane, ``J = (1/L) * sum(v)`` over the
lane's vehicles [veh/step], averaged over the measured steps (equal on average
to the number of vehicles crossing a fixed point per step).  Statistical errors
are batch-means standard errors over ``n_batches`` consecutive blocks of steps.

Conversions (7.5 m cells, 1 s steps): ``k [veh/km/lane] = 133.3 * rho``,
``q [veh/h/lane] = 3600 * J``, ``1 cell/step = 27 km/h``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ca_reference.model import CAModel, CAParams


def deterministic_flow(rho: np.ndarray | float, vmax: int, lbar: float = 1.0) -> np.ndarray:
    """Exact flow of the deterministic (p = 0) NaSch ring: ``min(rho vmax, 1 - rho lbar)``.

    Parameters
    ----------
    rho
        Density [veh/cell].
    vmax
        Maximum speed of all vehicles [cells/step].
    lbar
        Mean vehicle length [cells].
    """
    rho = np.asarray(rho, dtype=float)
    return np.minimum(rho * vmax, 1.0 - rho * lbar)


def vmax1_flow(rho: np.ndarray | float, p: float) -> np.ndarray:
    """Exact flow of the vmax = 1 NaSch ring (parallel update): ``(1 - sqrt(1 - 4(1-p) rho (1-rho))) / 2``."""
    rho = np.asarray(rho, dtype=float)
    return 0.5 * (1.0 - np.sqrt(1.0 - 4.0 * (1.0 - p) * rho * (1.0 - rho)))


def free_flow(rho: np.ndarray | float, vmax: int, p: float) -> np.ndarray:
    """Free-flow branch for small density: ``rho (vmax - p)`` [veh/step]."""
    return np.asarray(rho, dtype=float) * (vmax - p)


def batch_se(series: np.ndarray, n_batches: int = 20) -> float:
    """Batch-means standard error of the time mean of a correlated series.

    Parameters
    ----------
    series
        ``(steps,)`` values.
    n_batches
        Number of consecutive blocks (each block mean treated as independent).
    """
    series = np.asarray(series, dtype=float)
    nb = min(n_batches, len(series))
    if nb < 2:
        return float("nan")
    m = len(series) // nb
    means = series[: nb * m].reshape(nb, m).mean(axis=1)
    return float(means.std(ddof=1) / np.sqrt(nb))


@dataclass(frozen=True)
class Measurement:
    """Time averages of one stationary run.

    Attributes
    ----------
    density
        Vehicles per cell and lane (actual, after rounding) [veh/cell].
    flow, flow_se
        Flow per lane averaged over lanes and steps [veh/step/lane] and its
        batch-means standard error.
    flow_lane
        ``(lanes,)`` flow of each lane [veh/step].
    speed
        Mean speed [cells/step].
    lane_changes
        Lane changes per vehicle per step [-].
    share, share_se
        ``(lanes,)`` time-averaged fraction of the vehicles in each lane and
        batch-means standard errors.
    changes_left, changes_right
        Total lane changes to a higher / lower lane index.
    out_left, out_right
        ``(lanes,)`` total changes out of each lane to the left / right.
    """

    density: float
    flow: float
    flow_se: float
    flow_lane: np.ndarray
    speed: float
    lane_changes: float
    share: np.ndarray
    share_se: np.ndarray
    changes_left: int
    changes_right: int
    out_left: np.ndarray
    out_right: np.ndarray


def measure(
    params: CAParams,
    rng: np.random.Generator | int | None,
    warmup: int,
    steps: int,
    density: float | None = None,
    n_per_lane: int | np.ndarray | None = None,
    shares: np.ndarray | None = None,
    check: bool = False,
    n_batches: int = 20,
) -> Measurement:
    """Place vehicles at random, discard ``warmup`` steps and average over ``steps``.

    Parameters
    ----------
    params
        Ring and type table.
    rng
        Generator or seed.
    warmup, steps
        Discarded and measured steps.
    density, n_per_lane
        Initial state (see :meth:`CAModel.init_random`).
    shares
        Type shares (default equal).
    check
        Check invariants after every step.
    n_batches
        Blocks for the batch-means errors.
    """
    model = CAModel(params, rng)
    model.init_random(density=density, n_per_lane=n_per_lane, shares=shares)
    model.run(warmup, check=check, record=False)
    rec = model.run(steps, check=check, record=True)
    assert rec is not None
    n = model.n_vehicles
    lanes = params.lanes
    flow_t = rec.flow.mean(axis=1)
    share_t = rec.count / max(n, 1)
    return Measurement(
        density=n / (params.cells * lanes),
        flow=float(flow_t.mean()),
        flow_se=batch_se(flow_t, n_batches),
        flow_lane=rec.flow.mean(axis=0),
        speed=float(rec.speed.mean()),
        lane_changes=float((rec.changes_left + rec.changes_right).sum() / (max(n, 1) * steps)),
        share=share_t.mean(axis=0),
        share_se=np.array([batch_se(share_t[:, k], n_batches) for k in range(lanes)]),
        changes_left=int(rec.changes_left.sum()),
        changes_right=int(rec.changes_right.sum()),
        out_left=rec.out_left.sum(axis=0),
        out_right=rec.out_right.sum(axis=0),
    )


def fundamental_diagram(
    params: CAParams,
    densities: list[float] | np.ndarray,
    warmup: int,
    steps: int,
    seed: int | None = 0,
    shares: np.ndarray | None = None,
    check: bool = False,
) -> dict[str, list[float]]:
    """Flow, speed and lane-change rate per density (one independent run each).

    Parameters
    ----------
    params
        Ring and type table.
    densities
        Vehicles per cell and lane; N = round(density * cells) per lane.
    warmup, steps
        Discarded and measured steps per density.
    seed
        Master seed; each density gets its own child of ``SeedSequence(seed)``.
    shares
        Type shares (default equal).
    check
        Check invariants after every step.

    Returns
    -------
    dict
        ``density`` (as requested), ``flow`` [veh/step/lane], ``flow_se``,
        ``speed`` [cells/step], ``lane_changes`` [per vehicle per step].
    """
    children = np.random.SeedSequence(seed).spawn(len(densities))
    out: dict[str, list[float]] = {"density": [], "flow": [], "flow_se": [], "speed": [], "lane_changes": []}
    for rho, ss in zip(densities, children):
        m = measure(params, np.random.default_rng(ss), warmup, steps, density=float(rho), shares=shares, check=check)
        out["density"].append(float(rho))
        out["flow"].append(m.flow)
        out["flow_se"].append(m.flow_se)
        out["speed"].append(m.speed)
        out["lane_changes"].append(m.lane_changes)
    return out
