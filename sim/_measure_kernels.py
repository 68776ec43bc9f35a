"""The compiled loops of the virtual-plume measurement (``sim.stats``), imported on first use
as ``sim._compiled``: the approximate grid sum, and the exact re-summation of every kept
sample at a few stations (``sim.kernels.dense_concentration``'s arithmetic, stacked).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sim._compiled import pairwise_sum

_jit = numba.njit(cache=True, nogil=True)


@_jit
def grid_add(px, py, toff, amp, ih, zterm, rc, xs, ys, out):
    """Add each puff's terms at the stations within ``rc`` of it to ``out`` (nx, ny), summed
    over the samples stacked in ``toff`` (sample ``s``'s puffs are ``toff[s]:toff[s + 1]``
    of the per-puff arrays; its centres ``px``/``py`` are field-major from ``n_f * toff[s]``).
    A term is ``amp ex ey``, ``ex``/``ey`` its x and y factors (one ``exp`` per station row
    and column rather than per station): the dense sum's to a few ulps a term."""
    n_f = px.size // max(toff[-1], 1)
    ny = ys.size
    ey = np.empty(ny)
    for s in range(toff.size - 1):
        t0 = toff[s]
        n_p = toff[s + 1] - t0
        for f in range(n_f):
            xb = n_f * t0 + f * n_p
            for j in range(n_p):
                r = rc[t0 + j]
                if not r > 0:
                    continue
                r2c = r * r
                x0 = px[xb + j]
                y0 = py[xb + j]
                hj = ih[t0 + j]
                # Stations within rc in x, then in y: a sorted grid gives both as index ranges.
                a = np.searchsorted(xs, x0 - r, side="left")
                b = np.searchsorted(xs, x0 + r, side="right")
                if a >= b:
                    continue
                c0 = np.searchsorted(ys, y0 - r, side="left")
                d0 = np.searchsorted(ys, y0 + r, side="right")
                for iy in range(c0, d0):
                    dy = ys[iy] - y0
                    ey[iy] = math.exp(-(dy * dy) * hj)
                for ix in range(a, b):
                    dx = xs[ix] - x0
                    rem = r2c - dx * dx
                    if rem < 0:
                        continue
                    h = np.sqrt(rem)
                    c = np.searchsorted(ys, y0 - h, side="left")
                    d = np.searchsorted(ys, y0 + h, side="right")
                    ax = amp[t0 + j] * math.exp(-(dx * dx * hj + zterm[t0 + j]))
                    for iy in range(c, d):
                        out[ix, iy] += ax * ey[iy]


@_jit
def stacked_exponents(px, py, toff, ih, iz, n_f, qx, qy, dz_m, s0, s1, zero_from):
    """``dense_exponents`` of the samples ``s0 .. s1 - 1`` stacked as in ``grid_add``, only
    those below ``zero_from`` (the rest have ``exp(-x) == 0``), packed row after row (row
    ``(s, f, i)``: sample, field, point): (start of each row, exponents, puff index)."""
    m = qx.size
    n_rows = (s1 - s0) * n_f * m
    start = np.empty(n_rows + 1, dtype=np.int64)
    cap = n_f * m * (toff[s1] - toff[s0])
    expo = np.empty(cap)
    puff = np.empty(cap, dtype=np.int64)
    dz2 = dz_m * dz_m
    n = 0
    r = 0
    for s in range(s0, s1):
        t0 = toff[s]
        n_p = toff[s + 1] - t0
        for f in range(n_f):
            xb = n_f * t0 + f * n_p
            for i in range(m):
                start[r] = n
                r += 1
                for j in range(n_p):
                    dx = qx[i] - px[xb + j]
                    dy = qy[i] - py[xb + j]
                    e = (dx * dx + dy * dy) * ih[t0 + j] + dz2 * iz[t0 + j]
                    if e < zero_from:
                        expo[n] = e
                        puff[n] = j
                        n += 1
    start[n_rows] = n
    return start, expo[:n], puff[:n]


@_jit
def stacked_row_sums(start, lo, hi, puff, toff, amp, n_f, m, s0, s1):
    """Per row of ``stacked_exponents``: the pairwise sum of ``amp * exp(-x)`` over every puff
    of the sample, zeros included, as ``.sum(axis=2)``: (S, F, m), from the terms ``lo``;
    and whether each row's sum from the terms ``hi`` (>= ``lo``) is another. A sum is
    monotone in each term, so a row whose two sums agree has that sum for any terms
    between ``lo`` and ``hi``."""
    out = np.empty((s1 - s0, n_f, m))
    apart = np.zeros((s1 - s0, n_f, m), dtype=np.bool_)
    n_max = 0
    for s in range(s0, s1):
        n_max = max(n_max, toff[s + 1] - toff[s])
    row = np.zeros(n_max)
    r = 0
    for s in range(s0, s1):
        t0 = toff[s]
        n_p = toff[s + 1] - t0
        for f in range(n_f):
            for i in range(m):
                wide = False
                for a in range(start[r], start[r + 1]):
                    row[puff[a]] = amp[t0 + puff[a]] * lo[a]
                    wide = wide or hi[a] != lo[a]
                v = 0.0 + pairwise_sum(row, 0, n_p)
                out[s - s0, f, i] = v
                if wide:
                    for a in range(start[r], start[r + 1]):
                        row[puff[a]] = amp[t0 + puff[a]] * hi[a]
                    apart[s - s0, f, i] = 0.0 + pairwise_sum(row, 0, n_p) != v
                for a in range(start[r], start[r + 1]):
                    row[puff[a]] = 0.0
                r += 1
    return out, apart
