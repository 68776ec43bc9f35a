"""Retirement of the oldest puffs of a ``sim.plume.PuffField`` (the rule is in that module's
docstring): the bound on the total concentration over a retiring puff's reach.

The bound is numpy arithmetic, and its comparison with the margin decides. Once the process
has loaded the compiled kernels (``sim.kernels``), the bound is first computed by a compiled
loop with the scalar ``exp``/``pow`` (equal to numpy's to ~1e-13 relative: a sum of positive terms, each
within a few ulps); only when that lies within ``_DECIDE_BAND`` of the margin is the numpy
bound computed to decide. The decisions, so the puffs retired, are numpy's either way.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import numpy as np

from sim import kernels

# Relative band around the margin inside which the compiled bound does not decide.
_DECIDE_BAND = 1e-9
# Relative band around the amplitude tests inside which the compiled count does not decide
# (the scalar pow/log are numpy's to a few ulps). Public: compiled twins outside sim call
# the count with it (sim.fastpath).
CLOSE_CALL = 1e-12
# (2 pi)^1.5, as sim.plume's NORM (the amplitude's normalisation).
_NORM = (2 * math.pi) ** 1.5


class RetireInputs(NamedTuple):
    """What a compiled loop needs to count retirements as ``PuffField.n_retirable`` does
    (``sim.primitives.retire_count``): the count's coefficients (:func:`count_coefficients`,
    floor 0: the loop sets it per count from the live puffs), the cells' edges, the
    close-call band, the negligible level over C* and the retirement interval, s."""

    coef: np.ndarray
    edges: np.ndarray
    close_call: float
    negligible: float
    every_s: float


@functools.lru_cache(maxsize=8)
def cell_edges(cells: int) -> np.ndarray:
    """The cells of a reach on which the bound is taken: ``cells + 1`` edges on [-1, 1]
    (in units of the reach), cached."""
    return np.linspace(-1.0, 1.0, cells + 1)


def reach_m(amp: np.ndarray, sigma_h_m: np.ndarray, negligible: float) -> np.ndarray:
    """Per puff: the distance beyond which it adds less than ``negligible``, m (0 if less
    everywhere)."""
    with np.errstate(divide="ignore"):
        lg = np.log(amp / negligible)
    return sigma_h_m * np.sqrt(2.0 * np.maximum(lg, 0.0))


def future_max(amp: np.ndarray, sigma_h_m: np.ndarray, d_m: np.ndarray, p: float) -> np.ndarray:
    """The largest concentration a puff can add at horizontal distance ``d_m`` from its centre,
    now or at any later age (its peak falls as sigma^-p while it spreads)."""
    s_star = d_m / math.sqrt(p)
    now = amp * np.exp(-0.5 * (d_m / sigma_h_m) ** 2)
    ratio = sigma_h_m / np.maximum(s_star, sigma_h_m)
    later = amp * ratio**p * math.exp(-p / 2)
    return np.where(s_star <= sigma_h_m, now, later)


def count_coefficients(field: Any, negligible: float, margin: float, floor: float) -> np.ndarray:
    """The coefficients of the compiled count (``sim._compiled.retire_count``): a_h, a_z,
    B_h, B_z, puff mass, (2 pi)^1.5, the negligible and margin levels, the ``floor`` and
    the growth power."""
    prm, thr = field.params, field.threshold
    return np.array(
        [
            field.a_h,
            field.a_z,
            prm.growth_exponent_h,
            prm.growth_exponent_z,
            prm.puff_mass,
            _NORM,
            negligible * thr,
            margin * thr,
            floor,
            field._growth_power(),
        ]
    )


def n_retirable(field: Any, max_n: int | None, negligible: float, margin: float, cells: int) -> int:
    """How many of the oldest puffs of ``field`` provably cannot change a detection."""
    n_p = field.n_puffs
    limit = n_p - 1 if max_n is None else min(max_n, n_p - 1)
    if limit <= 0:
        return 0
    thr = field.threshold
    # Only where the compiled kernels are already loaded: a process that never sums with them
    # (the SITL's world) must not import numba mid-flight for this (a ~1 s stall).
    compiled = kernels.backend() == "compiled" and kernels.loaded()
    start = 0
    if compiled:
        # The whole count compiled; numpy takes over only at a decision too close to call.
        coef = count_coefficients(field, negligible, margin, n_p * negligible * thr)
        start, settled = kernels.retire_count(
            field.xy[:, :, 0], field.release_t_s, field.t_s, coef, cell_edges(cells), limit, CLOSE_CALL
        )
        if settled:
            return start
    amp, ih, _iz = field._terms()
    sh = np.sqrt(0.5 / ih)
    reach = reach_m(amp, sh, negligible * thr)
    max_reach = float(reach.max())
    x = field.xy[:, :, 0]
    order = np.argsort(x, axis=1, kind="stable")
    xs = np.take_along_axis(x, order, axis=1)
    edges = np.linspace(-1.0, 1.0, cells + 1)
    p = field._growth_power()
    lim = margin * thr
    floor = n_p * negligible * thr
    n = start
    while n < limit:
        # Necessary: the puff's own peak (part of the total) is below the margin.
        if amp[n] >= lim:
            break
        w = reach[n]
        if w > 0:
            below = None
            xj = field.xy[:, n, 0]
            if compiled:
                hi_band = lim * (1 + _DECIDE_BAND)
                b = kernels.retire_bound(x, n, w, max_reach, edges, amp, sh, p, floor, hi_band)
                if b < lim * (1 - _DECIDE_BAND):
                    below = True
                elif b > hi_band:
                    below = False
            if below is None:
                below = _total_below(xj, w, max_reach, edges, amp, sh, order, xs, p, floor, lim)
            if not below:
                break
        n += 1
    return n


def _total_below(
    xj: np.ndarray,
    w: float,
    max_reach: float,
    edges: np.ndarray,
    amp: np.ndarray,
    sh: np.ndarray,
    order: np.ndarray,
    xs: np.ndarray,
    p: float,
    floor: float,
    lim: float,
) -> bool:
    """Whether the total over a puff's reach (+-w around its centres ``xj``, one per field)
    is bounded below the margin ``lim`` in every field (numpy's arithmetic)."""
    n_f, n_p = xs.shape
    # Puffs farther in x than w + max_reach add less than the negligible level each there.
    lo = np.array([np.searchsorted(xs[f], xj[f] - w - max_reach, side="left") for f in range(n_f)])
    hi = np.array([np.searchsorted(xs[f], xj[f] + w + max_reach, side="right") for f in range(n_f)])
    width = int((hi - lo).max())
    idx = lo[:, None] + np.arange(width)
    valid = idx < hi[:, None]
    idx = np.minimum(idx, n_p - 1)
    pid = np.take_along_axis(order, idx, axis=1)  # (F, W) puff index
    px = np.take_along_axis(xs, idx, axis=1)
    cell_lo = xj[:, None] + w * edges[:-1]
    cell_hi = xj[:, None] + w * edges[1:]
    d = np.maximum(
        0.0, np.maximum(cell_lo[:, :, None] - px[:, None, :], px[:, None, :] - cell_hi[:, :, None])
    )
    contrib = future_max(amp[pid][:, None, :], sh[pid][:, None, :], d, p)
    bound = np.where(valid[:, None, :], contrib, 0.0).sum(axis=2)
    bound = bound + floor
    return bool(bound.max() < lim)
