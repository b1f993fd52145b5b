"""The International Roughness Index (IRI) of a longitudinal road profile: the Golden Car.

The IRI is the average rectified slope of a reference quarter-car (the "Golden Car") driven over the
profile at 80 km/h: the accumulated relative motion |z_s' - z_u'| of its sprung and unsprung masses
divided by the distance travelled, in m/km (Sayers, Gillespie & Queiroz 1986, *The International Road
Roughness Experiment*, World Bank Technical Paper 45; Sayers 1995, "On the calculation of
International Roughness Index from longitudinal road profile", Transportation Research Record 1501,
1-12; ASTM E1926-08, *Standard Practice for Computing International Roughness Index of Roads from
Longitudinal Profile Measurements*).

The algorithm is the one of ASTM E1926 / Sayers (1995):

1. the profile is smoothed by a moving average over the tyre base length b = 0.25 m, which for the
   slope input means ``slope_i = (y[i + k] - y[i]) / (k dx)`` with ``k = max(1, round(b / dx))``;
2. the quarter car, with the Golden Car's parameters per unit sprung mass (tyre k1 = 653 s^-2,
   suspension k2 = 63.3 s^-2, unsprung / sprung mass mu = 0.15, damping c = 6.0 s^-1), is written as
   dz/dt = A z + B slope with the state z = (z_s', z_s'' / v, z_u', z_u'' / v) in slope units, and
   advanced over each sample interval dt = dx / v by its exact state transition
   (``ST = expm(A dt)``, ``PR = A^-1 (ST - I) B``, the input held constant over the interval);
3. the state starts at the mean slope of the first 11 m (0.5 s at 80 km/h) with zero rates;
4. IRI = 1000 * mean |z_1 - z_3| [m/km].

:func:`golden_car_gain` is the continuous-time frequency response of the same model, used by the
tests as the independent reference (a sinusoidal profile has a closed-form IRI) and to compute the
IRI that a roughness PSD implies (:func:`iri_of_psd`).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from cosim.numerics import njit

GOLDEN_CAR_K1: float = 653.0
"""Tyre stiffness / sprung mass [1/s^2] (ASTM E1926)."""
GOLDEN_CAR_K2: float = 63.3
"""Suspension stiffness / sprung mass [1/s^2]."""
GOLDEN_CAR_MU: float = 0.15
"""Unsprung mass / sprung mass [-]."""
GOLDEN_CAR_C: float = 6.0
"""Suspension damping / sprung mass [1/s]."""
IRI_SPEED: float = 80.0 / 3.6
"""Simulated speed of the Golden Car, 80 km/h [m/s]."""
IRI_BASE: float = 0.25
"""Moving-average base length of the profile smoothing (tyre footprint of the reference) [m]."""
IRI_INIT_LENGTH: float = 11.0
"""Length over which the initial slope is taken (0.5 s at 80 km/h) [m]."""


IRI_IMPLAUSIBLE: float = 20.0
"""IRI [m/km] above which a road is reported as implausible: a measured profile (millimetres read as metres give
thousands) or a ``road.roughness`` number (a typo such as 1e-2 for 1e-5).  A very poor paved road is 8-12 m/km
and 16-20 m/km a rough unpaved one (Sayers, Gillespie & Paterson, World Bank Technical Paper 46, 1986, Fig. 1);
the ``road.iri`` key has the same bound."""


def golden_car_matrices() -> tuple[np.ndarray, np.ndarray]:
    """State matrix A (4, 4) [1/s] and input vector B (4,) [1/s] of the Golden Car (slope units)."""
    k1, k2, mu, c = GOLDEN_CAR_K1, GOLDEN_CAR_K2, GOLDEN_CAR_MU, GOLDEN_CAR_C
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-k2, -c, k2, c],
        [0.0, 0.0, 0.0, 1.0],
        [k2 / mu, c / mu, -(k1 + k2) / mu, -c / mu],
    ])
    B = np.array([0.0, 0.0, 0.0, k1 / mu])
    return A, B


def iri(elevation: np.ndarray, dx: float, speed: float = IRI_SPEED, base: float = IRI_BASE,
        init_length: float = IRI_INIT_LENGTH) -> float:
    """IRI [m/km] of one wheel track's profile sampled at a uniform spacing (ASTM E1926).

    Parameters
    ----------
    elevation
        (n,) profile elevations [m] at spacing ``dx``, in the direction of travel.
    dx
        Sample spacing [m] (ASTM E1926 asks for 0.3 m or less; smaller is better).
    speed
        Simulated speed [m/s] (80 km/h for the IRI; other speeds give the "RARS" statistic).
    base
        Moving-average base length [m] (0.25 m; 0 switches the smoothing off).
    init_length
        Length of the initial-slope window [m].

    Returns
    -------
    The IRI [m/km] (mm/m).

    Raises
    ------
    ValueError
        For a non-positive spacing or a profile shorter than the smoothing base plus one sample.
    """
    y = np.asarray(elevation, dtype=float).ravel()
    if not (dx > 0 and math.isfinite(dx)):
        raise ValueError(f"IRI: sample spacing must be a positive length, got {dx!r} m")
    k = max(1, int(round(base / dx))) if base > dx else 1
    n = y.size - k
    if n < 1:
        raise ValueError(f"IRI: the profile ({y.size} samples of {dx} m) is shorter than the smoothing base")
    if not np.all(np.isfinite(y)):
        raise ValueError("IRI: the profile has non-finite elevations")
    slope = (y[k:] - y[:-k]) / (k * dx)  # slope of the moving-average-smoothed profile
    A, B = golden_car_matrices()
    dt = dx / speed
    ST = scipy.linalg.expm(A * dt)
    PR = np.linalg.solve(A, (ST - np.eye(4)) @ B)
    i11 = min(y.size - 1, max(1, int(round(init_length / dx))))
    z0 = (y[i11] - y[0]) / (i11 * dx)
    z = np.array([z0, 0.0, z0, 0.0])
    return 1000.0 * _rectified_slope_mean(ST, PR, z, slope)


@njit(cache=True, nogil=True)
def _rectified_slope_mean(ST: np.ndarray, PR: np.ndarray, z: np.ndarray, slope: np.ndarray) -> float:
    """Mean of |z_1 - z_3| over the steps of the recursion z <- ST z + PR slope_i (compiled loop)."""
    z = z.copy()
    zn = np.empty(4)
    total = 0.0
    for i in range(slope.shape[0]):
        s = slope[i]
        for r in range(4):
            zn[r] = ST[r, 0] * z[0] + ST[r, 1] * z[1] + ST[r, 2] * z[2] + ST[r, 3] * z[3] + PR[r] * s
        for r in range(4):
            z[r] = zn[r]
        total += abs(z[0] - z[2])
    return total / slope.shape[0]


def golden_car_gain(wavenumber: np.ndarray | float, speed: float = IRI_SPEED) -> np.ndarray:
    """|G|: amplitude of z_1 - z_3 per unit amplitude of a sinusoidal profile slope of ``wavenumber``.

    The continuous-time frequency response C (i w I - A)^-1 B of the Golden Car at the circular
    frequency w = 2 pi n v, with C = (1, 0, -1, 0).

    Parameters
    ----------
    wavenumber
        Spatial frequency n [cycle/m].
    speed
        Speed [m/s].
    """
    A, B = golden_car_matrices()
    n = np.atleast_1d(np.asarray(wavenumber, dtype=float))
    C = np.array([1.0, 0.0, -1.0, 0.0])
    out = np.empty(n.shape)
    for i, ni in enumerate(n.ravel()):
        w = 2.0 * math.pi * ni * speed
        out.flat[i] = abs(C @ np.linalg.solve(1j * w * np.eye(4) - A, B))
    return out if np.ndim(wavenumber) else out[0]


def smoothing_gain(wavenumber: np.ndarray | float, base: float = IRI_BASE) -> np.ndarray:
    """|sinc|: amplitude factor of the moving average over ``base`` [m] at ``wavenumber`` [cycle/m]."""
    n = np.asarray(wavenumber, dtype=float)
    return np.abs(np.sinc(n * base))


def iri_of_sinusoid(amplitude: float, wavelength: float, speed: float = IRI_SPEED, base: float = IRI_BASE) -> float:
    """Steady-state IRI [m/km] of the profile ``amplitude sin(2 pi x / wavelength)`` (closed form).

    The slope amplitude 2 pi a / lambda, smoothed by the moving average and passed through the
    Golden Car, gives a sinusoidal z_1 - z_3 whose rectified mean is 2 / pi of its amplitude.
    """
    n = 1.0 / wavelength
    slope_amp = 2.0 * math.pi * amplitude * n * float(smoothing_gain(n, base))
    return 1000.0 * (2.0 / math.pi) * float(golden_car_gain(n, speed)) * slope_amp


def iri_of_psd(psd_fn, n_min: float, n_max: float, speed: float = IRI_SPEED, base: float = IRI_BASE,
               n_points: int = 4000) -> float:
    """Expected IRI [m/km] of a stationary Gaussian profile with one-sided elevation PSD ``psd_fn``.

    For a Gaussian profile the rectified mean of z_1 - z_3 is sqrt(2 / pi) of its standard
    deviation, sigma^2 = int |G(n)|^2 (2 pi n)^2 sinc^2(n b) S(n) dn over [n_min, n_max] (the slope
    PSD is (2 pi n)^2 S(n)); integrated on a logarithmic grid of ``n_points``.

    Parameters
    ----------
    psd_fn
        ``S(n)`` [m^3/cycle] for an array of n [cycle/m].
    n_min, n_max
        Band of the profile [cycle/m].
    """
    n = np.geomspace(n_min, n_max, n_points)
    integrand = (golden_car_gain(n, speed) * 2.0 * math.pi * n * smoothing_gain(n, base)) ** 2 * psd_fn(n)
    var = float(np.trapezoid(integrand, n))
    return 1000.0 * math.sqrt(2.0 / math.pi) * math.sqrt(var)


def implied_iri_of_phi0(phi0: float) -> float:
    """The IRI [m/km] that the report's Eq. 6a assigns to phi(n0) (its inverse; NaN at or below 2e-6)."""
    excess = phi0 - 2.0e-6
    return 0.4280 * math.log(excess / 6.1972e-9) if excess > 0 else float("nan")
