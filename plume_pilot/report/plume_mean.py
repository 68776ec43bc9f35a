"""The time-mean concentration of the puff plume, for the backdrop of the flight figures.

Sampling the simulated plume at a fixed interval aliases it: at a sampling interval equal to
the release period ``T`` every sample sees the puffs at the same places, and the "mean" is
a row of blobs ``U T`` apart. The long-time mean of Eq. (1) is computed here instead, from
the same model (``sim.plume``'s growth laws ``sigma_h(a)``, ``sigma_z(a)`` and ``sim.wind``'s
Eq. 3), by integrating over release times.

Derivation. A puff released at ``t - a`` has age ``a`` at time ``t``; its centre has moved
``U a`` downwind, plus the wander of Eq. (2)'s fluctuations (independent Gaussian steps of
rms ``TI U h``, ``h`` the simulation step ``dt_s`` per step or the hold when held: variance
``w^2 = (TI U)^2 h a`` per component) and the meander's lateral drift
``int V_m dt = D(a) sin(theta)``, ``D(a) = (A_m P_m / pi) |sin(pi a / P_m)|``, with ``theta``
uniform over a long time. At a time ``t`` uniform over a long record, the live ages are
``tau + k T`` with ``tau`` uniform on ``[0, T)``, so the mean of the sum over puffs is
``1/T`` times an integral over ages, and ``m = q T`` leaves

    C_mean(x, y, z) = q int_0^inf da  N(x - U a; s^2) E_theta[N(y - D(a) sin theta; s^2)]
                                      N(z - z0; sigma_z(a)^2),
    s^2 = sigma_h(a)^2 + w(a)^2,

``N(u; s^2)`` the normal density. Far from the source (``s << x``) it is the continuous
Gaussian plume ``q / U * N(y; s^2) N(z - z0; sigma_z^2)`` at age ``a = x / U`` (before the
meander's smearing); the integral holds nearer too. Left out: gusts (``U_g``; the mean speed
``U`` carries the puffs) and the retirement of puffs that can no longer reach the detection
threshold. Checked (tests/test_figures.py) against the simulator sampled at times not locked
to ``T``, and against the conserved flux ``q / U`` across the plume.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from plume_pilot.threshold import world_threshold
from sim.config import WorldConfig
from sim.plume import fluctuation_hold_s, puff_sigmas, spread_coefficients

# Age quadrature: steps of this fraction of a puff's downwind spread (over U), so the
# integrand is resolved at every age; ages from _AGE_MIN_S (younger puffs only matter
# within microns of the source).
_AGE_STEP_OF_SPREAD = 0.2
_AGE_MIN_S = 1e-4
# Meander phases of the average over theta (midpoint rule on a smooth periodic integrand):
# at least this many, and enough that the drift between two phases, D dtheta, stays below
# half the spread s at every age.
_MIN_PHASES = 16
_MAX_PHASES = 4096


def _normal(u: np.ndarray, s: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * (u / s) ** 2) / (math.sqrt(2 * math.pi) * s)


def age_grid(world: WorldConfig, x_max_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature ages (s) and their trapezoid weights (s) for points up to ``x_max_m`` downwind."""
    u = world.wind.mean_speed_m_s
    a_h, _ = spread_coefficients(world.plume, world.wind.turbulence_intensity, u)
    # Beyond this age a puff is several spreads past x_max_m.
    a_end = 2.0 * (max(x_max_m, 1.0) + 1.0) / u
    ages = [_AGE_MIN_S]
    while ages[-1] < a_end:
        s = _spread_m(world, a_h, np.array(ages[-1]))
        ages.append(ages[-1] + max(_AGE_STEP_OF_SPREAD * float(s) / u, 1e-6))
    a = np.array(ages)
    w = np.zeros_like(a)
    w[1:] += 0.5 * np.diff(a)
    w[:-1] += 0.5 * np.diff(a)
    return a, w


def _spread_m(world: WorldConfig, a_h: float, age_s: np.ndarray) -> np.ndarray:
    """s(a): the puff's own sigma_h with the wander of its centre added in quadrature."""
    sh, _ = puff_sigmas(world.plume, a_h, a_h * world.plume.vertical_ratio, age_s)
    hold = fluctuation_hold_s(world.plume)
    h = world.dt_s if hold is None else hold
    rms = world.wind.turbulence_intensity * world.wind.mean_speed_m_s
    return np.sqrt(sh * sh + rms * rms * h * np.asarray(age_s))


def mean_concentration(world: WorldConfig, x_m: np.ndarray, y_m: np.ndarray, z_m: float) -> np.ndarray:
    """The long-time mean concentration of ``world``'s plume (module docstring) on the grid
    of downwind ``x_m`` by crosswind ``y_m`` (plume frame, m) at height ``z_m``: shape
    ``(len(y_m), len(x_m))`` (``numpy.meshgrid(x_m, y_m)``'s), mass per m^3."""
    x = np.asarray(x_m, dtype=float).ravel()
    y = np.asarray(y_m, dtype=float).ravel()
    wind, plume = world.wind, world.plume
    u = wind.mean_speed_m_s
    if not u > 0:
        raise ValueError(f"the mean plume needs a mean wind > 0, got {u}")
    a_h, a_z = spread_coefficients(plume, wind.turbulence_intensity, u)
    ages, weights = age_grid(world, float(x.max()))
    s = _spread_m(world, a_h, ages)
    _, sz = puff_sigmas(plume, a_h, a_z, ages)
    per_age = plume.emission_rate_per_s * weights * _normal(np.full_like(sz, z_m - plume.source_height_m), sz)
    gx = _normal(x[:, None] - u * ages[None, :], s[None, :])  # (Nx, Na)
    drift = wind.meander_amplitude_m_s * wind.meander_period_s / math.pi
    d = drift * np.abs(np.sin(math.pi * ages / wind.meander_period_s))
    n = int(np.clip(math.ceil(4 * math.pi * float(np.max(d / s))), _MIN_PHASES, _MAX_PHASES))
    gy = np.zeros((y.size, ages.size))
    for th in (np.arange(n) + 0.5) * (2 * math.pi / n):  # E_theta: over the meander's phase
        gy += _normal(y[:, None] - d[None, :] * math.sin(th), s[None, :])
    gy /= n
    return (gy * per_age[None, :]) @ gx.T


# The backdrop's colour range, log10 of C_mean / C*: a hundredth of the threshold (below it
# the plume is blank) to a thousand times it (the mean grows without bound at the source).
_LOG_RANGE = (-2.0, 3.0)


def backdrop(
    fig: Any, ax: Any, world: WorldConfig, x_lim: tuple[float, float], y_half: float, nx: int, ny: int
) -> Any:
    """Draw :func:`mean_concentration` at the release height on ``ax`` (plume frame), as
    log10 of its ratio to the detection threshold C*, with a labelled colour bar; returns
    the ``QuadMesh``."""
    x = np.linspace(x_lim[0], x_lim[1], nx)
    y = np.linspace(-y_half, y_half, ny)
    c = mean_concentration(world, x, y, world.plume.source_height_m)
    thr = world_threshold(world)
    lo, hi = _LOG_RANGE
    im = ax.pcolormesh(
        x, y, np.log10(np.maximum(c / thr, 10**lo / 10)), shading="auto", cmap="Greens", vmin=lo, vmax=hi
    )
    # A colour bar as tall as the axes (with an equal aspect, the figure is taller).
    cax = ax.inset_axes((1.02, 0.0, 0.025, 1.0))
    fig.colorbar(
        im,
        cax=cax,
        extend="both",
        label="log10(mean concentration / C*)\nC*: detection threshold; at the source height",
    )
    return im
