"""The compiled (numba) loops of ``sim.kernels``, imported only on first use: numba's import
(~0.7 s) is paid only by a process that sums concentrations, not by every importer of
``sim`` (the SITL, the CLI). Compiled once and cached on disk (``cache=True``).

IEEE arithmetic written here in the order numpy evaluates an expression gives numpy's
bits (no fast-math, no fused multiply-add); numpy's SIMD ``exp``/``log``/``pow`` do not
equal the scalar ones, so code that must match numpy leaves those to numpy.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)


@_jit
def window_terms(px, py, order, ih, iz, rc, field, qx, qy, dz_m):
    """Per query point, the exponents ``r^2 ih + dz^2 iz`` of the puffs of its window within
    ``rc`` of it, packed: point ``i``'s are ``expo[start[i]:start[i + 1]]`` (puff indices in
    ``puff``), in window (x) order."""
    n_f, n_p = px.shape
    xs = np.empty((n_f, n_p))
    ys = np.empty((n_f, n_p))
    hi_env = np.empty((n_f, n_p))
    lo_env = np.empty((n_f, n_p))
    for f in range(n_f):
        m = -np.inf
        for i in range(n_p):
            o = order[f, i]
            xs[f, i] = px[f, o]
            ys[f, i] = py[f, o]
            m = max(m, xs[f, i] + rc[o])
            hi_env[f, i] = m
        m = np.inf
        for i in range(n_p - 1, -1, -1):
            m = min(m, xs[f, i] - rc[order[f, i]])
            lo_env[f, i] = m
    rc2 = np.empty(n_p)
    zterm = np.empty(n_p)
    dz2 = dz_m * dz_m
    for j in range(n_p):
        rc2[j] = rc[j] * rc[j] if rc[j] > 0 else -1.0
        zterm[j] = dz2 * iz[j]
    k_n = field.size
    lo = np.empty(k_n, dtype=np.int64)
    hi = np.empty(k_n, dtype=np.int64)
    total = 0
    for i in range(k_n):
        f = field[i]
        # First puff whose prefix envelope reaches q; one past the last puff whose suffix
        # envelope starts at or before q (as the numpy reference).
        lo[i] = np.searchsorted(hi_env[f], qx[i], side="left")
        hi[i] = np.searchsorted(lo_env[f], qx[i], side="right")
        if hi[i] > lo[i]:
            total += hi[i] - lo[i]
    start = np.empty(k_n + 1, dtype=np.int64)
    expo = np.empty(total)
    puff = np.empty(total, dtype=np.int64)
    n = 0
    for i in range(k_n):
        start[i] = n
        f = field[i]
        q = qx[i]
        y = qy[i]
        for w in range(lo[i], hi[i]):
            o = order[f, w]
            dx = q - xs[f, w]
            dy = y - ys[f, w]
            r2 = dx * dx + dy * dy
            # Beyond rc a term is below the cut-off floor: left out.
            if r2 <= rc2[o]:
                expo[n] = r2 * ih[o] + zterm[o]
                puff[n] = o
                n += 1
    start[k_n] = n
    return start, expo[:n], puff[:n]


@_jit
def segment_sums(start, terms):
    k_n = start.size - 1
    out = np.zeros(k_n)
    for i in range(k_n):
        s = 0.0
        for t in range(start[i], start[i + 1]):
            s += terms[t]
        out[i] = s
    return out


@_jit
def dense_exponents(px, py, ih, iz, qx, qy, dz_m):
    n_f, n_p = px.shape
    m = qx.size
    out = np.empty((n_f, m, n_p))
    dz2 = dz_m * dz_m
    for f in range(n_f):
        for i in range(m):
            for j in range(n_p):
                dx = qx[i] - px[f, j]
                dy = qy[i] - py[f, j]
                out[f, i, j] = (dx * dx + dy * dy) * ih[j] + dz2 * iz[j]
    return out


@_jit
def scaled_row_sums(e, amp):
    """Per row of ``e`` (F, m, P): the pairwise sum of ``amp * e``, as ``.sum(axis=2)``."""
    n_f, m, n_p = e.shape
    out = np.empty((n_f, m))
    row = np.empty(n_p)
    for f in range(n_f):
        for i in range(m):
            for j in range(n_p):
                row[j] = amp[j] * e[f, i, j]
            out[f, i] = 0.0 + pairwise_sum(row, 0, n_p)
    return out


@_jit
def _pairwise_leaf(a, s, n):
    if n < 8:
        r = 0.0
        for i in range(n):
            r += a[s + i]
        return r
    r0, r1, r2, r3 = a[s], a[s + 1], a[s + 2], a[s + 3]
    r4, r5, r6, r7 = a[s + 4], a[s + 5], a[s + 6], a[s + 7]
    m = n - n % 8
    for i in range(8, m, 8):
        r0 += a[s + i]
        r1 += a[s + i + 1]
        r2 += a[s + i + 2]
        r3 += a[s + i + 3]
        r4 += a[s + i + 4]
        r5 += a[s + i + 5]
        r6 += a[s + i + 6]
        r7 += a[s + i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(m, n):
        res += a[s + i]
    return res


@_jit
def pairwise_sum(a, s, n):
    """numpy's summation of ``a[s:s + n]`` (float64 ``add.reduce`` over a contiguous axis):
    sequential below 8 terms, eight interleaved partial sums up to 128, and above that the
    sum of the two halves (cut at a multiple of 8), left first. Written without recursion
    (an explicit stack), so it compiles and caches like any loop."""
    if n <= 128:
        return _pairwise_leaf(a, s, n)
    # Post-order walk: a node is (start, length); its value is left + right.
    st_s = np.empty(64, dtype=np.int64)
    st_n = np.empty(64, dtype=np.int64)
    st_state = np.empty(64, dtype=np.int64)  # 0: left not done, 1: right not done
    st_left = np.empty(64)
    top = 0
    st_s[0], st_n[0], st_state[0] = s, n, 0
    result = 0.0
    while top >= 0:
        ns, nn = st_s[top], st_n[top]
        n2 = nn // 2
        n2 -= n2 % 8
        if st_state[top] == 0:
            st_state[top] = 1
            cs, cn = ns, n2
        elif st_state[top] == 1:
            st_state[top] = 2
            cs, cn = ns + n2, nn - n2
        else:
            # Both children done: the right one's value is in ``result``.
            result = st_left[top] + result
            top -= 1
            if top >= 0:
                if st_state[top] == 1:
                    st_left[top] = result
            continue
        if cn <= 128:
            v = _pairwise_leaf(a, cs, cn)
            if st_state[top] == 1:
                st_left[top] = v
            else:
                result = v
        else:
            top += 1
            st_s[top], st_n[top], st_state[top] = cs, cn, 0
    return result


@_jit
def _power(x, p):
    # x ** p, its cube when p is 3 (B_z = B_h): within 2 ulps of pow, and 10x faster.
    if p == 3.0:
        return x * x * x
    return x**p


@_jit
def retire_bound(x, n, w, max_reach, edges, amp, sh, p, floor, stop_above):
    """``sim.retire._total_below``'s bound for puff ``n`` (its largest cell over fields), with
    the scalar ``exp`` and ``pow``: numpy's to ~1e-13 relative (positive terms, a few ulps
    each, in whatever order: here each field's window in index order, gathered by a scan,
    which costs less than sorting the puffs). The first cell found above ``stop_above`` is
    returned at once (that already decides)."""
    n_f, n_p = x.shape
    n_cells = edges.size - 1
    sqp = math.sqrt(p)
    e_half = math.exp(-p / 2)
    best = -np.inf
    gx = np.empty(n_p)
    gamp = np.empty(n_p)
    gsh = np.empty(n_p)
    for f in range(n_f):
        xj = x[f, n]
        # The puffs within w + max_reach in x (as the reference's two searchsorted).
        lo_x = xj - w - max_reach
        hi_x = xj + w + max_reach
        k = 0
        for j in range(n_p):
            if lo_x <= x[f, j] and x[f, j] <= hi_x:
                gx[k] = x[f, j]
                gamp[k] = amp[j]
                gsh[k] = sh[j]
                k += 1
        for cc in range(n_cells):
            # From the puff's own cell outwards: the largest cells come first.
            c = (n_cells // 2 + (cc + 1) // 2 * (1 if cc % 2 else -1)) % n_cells
            c_lo = xj + w * edges[c]
            c_hi = xj + w * edges[c + 1]
            b = 0.0
            for a in range(k):
                d = max(0.0, max(c_lo - gx[a], gx[a] - c_hi))
                s_star = d / sqp
                if s_star <= gsh[a]:
                    q = d / gsh[a]
                    b += gamp[a] * math.exp(-0.5 * (q * q))
                else:
                    b += gamp[a] * _power(gsh[a] / s_star, p) * e_half
            b += floor
            if b > best:
                best = b
            if best > stop_above:
                return best
    return best


@numba.njit(cache=True)
def normal_fill(rng, scale, out):
    """``out[:] = rng.normal(0.0, scale, out.size)``, bit for bit and leaving ``rng`` in the
    same state: numpy draws ``loc + scale * z`` with ``z`` its ziggurat standard normal, and
    numba's ``Generator.standard_normal`` is that ziggurat on the same bit generator (tested
    in ``tests/test_kernels.py``), without numpy's per-call overhead."""
    for i in range(out.size):
        out[i] = 0.0 + scale * rng.standard_normal()


@_jit
def retire_count(x, rel_t, t, coef, edges, limit, band):
    """``sim.retire.n_retirable``'s loop with the scalar ``pow``/``log``/``exp`` (numpy's to a
    few ulps): returns (n, settled). Every decision whose margin is below ``band`` (relative)
    is left undecided: the count stops there with ``settled`` 0, and numpy decides from that
    puff on. ``coef``: a_h, a_z, B_h, B_z, puff mass, (2 pi)^1.5, the negligible level,
    the margin level, the floor and the growth power ``p``."""
    n_p = x.shape[1]
    a_h, a_z, bh, bz, mass, norm = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5]
    negl, lim, floor, p = coef[6], coef[7], coef[8], coef[9]
    amp = np.empty(n_p)
    sh = np.empty(n_p)
    reach = np.empty(n_p)
    max_reach = 0.0
    for j in range(n_p):
        age = max(t - rel_t[j], 1e-9)
        # pow(age, 1) is age (pow is within 0.52 ulp of the exact power), skipped.
        s_h = a_h * (age if bh == 1.0 else age**bh)
        s_z = a_z * (age if bz == 1.0 else age**bz)
        amp[j] = mass / (norm * s_h * s_h * s_z)
        ih = 0.5 / (s_h * s_h)
        sh[j] = math.sqrt(0.5 / ih)
        lg = math.log(amp[j] / negl)
        reach[j] = sh[j] * math.sqrt(2.0 * max(lg, 0.0))
        max_reach = max(max_reach, reach[j])
    n = 0
    while n < limit:
        if abs(amp[n] - lim) <= band * lim or abs(amp[n] - negl) <= band * negl:
            return n, 0
        if amp[n] >= lim:
            return n, 1
        w = reach[n]
        if w > 0:
            hi_band = lim * (1 + 1e-9)
            b = retire_bound(x, n, w, max_reach, edges, amp, sh, p, floor, hi_band)
            if b > hi_band:
                return n, 1
            if not b < lim * (1 - 1e-9):
                return n, 0
        n += 1
    return n, 1


# -- the puffs' step, shared with the runner's compiled batch loop ---------------------------
@_jit
def mean_wind(t, u0, a_m, p_m, g_start, g_hold, g_amp, phase, f):
    """(U + U_g, V_m) of field ``f`` at ``t``, as ``sim.wind.WindField.mean``. Without
    meandering, V_m is 0.0 where numpy's A * sin is +-0.0: the callers only ever add it to a
    draw, never -0.0 (0.0 + scale * z), or to 0.0, so the sums are the same."""
    gust = 0.0
    for g in range(g_start.shape[1] - 1, -1, -1):
        if g_start[f, g] <= t and t < g_start[f, g] + g_hold[f, g]:
            gust = g_amp[f, g]
            break
    v = 0.0 if a_m == 0.0 else a_m * math.sin(2 * math.pi * t / p_m + phase[f])
    return u0 + gust, v


@_jit
def advect_field(pxy, f, ps, n_p, draws, pos, rms_on, u, v, dt):
    """Field ``f``'s live puffs ``ps..ps+n_p`` over ``dt`` (Eq. 2, explicit Euler) in the mean
    wind (u, v) plus each puff's two draws from ``draws[f, pos:]``."""
    for j in range(n_p):
        du = draws[f, pos + 2 * j] if rms_on else 0.0
        dv = draws[f, pos + 2 * j + 1] if rms_on else 0.0
        pxy[f, ps + j, 0] = pxy[f, ps + j, 0] + (u + du) * dt
        pxy[f, ps + j, 1] = pxy[f, ps + j, 1] + (v + dv) * dt


# -- many steps of PuffField.step (the virtual-plume measurement, sim.stats) ----------------
# lc (int64): first live puff, one past the last, next release index, step, steps to run,
# next draw, end of the valid draws, puffs retired, next step to sample at (-1: none).
ADV_PS, ADV_PE, ADV_NR, ADV_STEP, ADV_N, ADV_POS, ADV_END, ADV_RETIRED, ADV_SAMPLE = range(9)
# lf (float64): time, next retirement, dt, release period, U, meander amplitude and
# period, fluctuation rms, retirement interval, negligible level / C*, C*.
(ADV_T, ADV_RETIRE_T, ADV_DT, ADV_PERIOD, ADV_U, ADV_AM, ADV_PM, ADV_RMS, ADV_EVERY, ADV_NEGL, ADV_THR) = (
    range(11)
)
# Statuses: all steps done, a sample is due (before the step), more draws, numpy retires.
ADV_DONE, ADV_SAMPLED, ADV_DRAWS, ADV_RETIRE = range(4)


@_jit
def advance(pxy, rel_t, lc, lf, g_start, g_hold, g_amp, phase, draws, coef, edges, band):
    """``PuffField.step`` (per-step fluctuations) ``lc[ADV_N]`` times with the same IEEE
    operations in the same order: the mean wind as ``WindField.mean`` (numpy's ``sin`` is
    the scalar one, tested), each field's normals in the order ``WindField.fluctuation``
    draws them (pre-drawn in ``draws``), the releases of ``_release_until`` and the
    retirement count of ``sim.retire`` at the same steps (``retire_count``; a count it
    leaves to numpy returns ``ADV_RETIRE`` with the step done but for its retirement).
    Returns a status; the state in ``pxy``/``rel_t``/``lc``/``lf`` resumes the run."""
    n_f = pxy.shape[0]
    dt = lf[ADV_DT]
    rms_on = lf[ADV_RMS] > 0
    while lc[ADV_STEP] < lc[ADV_N]:
        if lc[ADV_STEP] == lc[ADV_SAMPLE]:
            return ADV_SAMPLED
        ps, pe = lc[ADV_PS], lc[ADV_PE]
        n_p = pe - ps
        if rms_on and n_p and lc[ADV_POS] + 2 * n_p > lc[ADV_END]:
            return ADV_DRAWS
        t = lf[ADV_T]
        if n_p:
            pos = lc[ADV_POS]
            for f in range(n_f):
                u, v = mean_wind(t, lf[ADV_U], lf[ADV_AM], lf[ADV_PM], g_start, g_hold, g_amp, phase, f)
                advect_field(pxy, f, ps, n_p, draws, pos, rms_on, u, v, dt)
            if rms_on:
                lc[ADV_POS] = pos + 2 * n_p
        t = t + dt
        lf[ADV_T] = t
        period = lf[ADV_PERIOD]
        last = math.floor(t / period + 1e-9)
        nr = lc[ADV_NR]
        if last >= nr:
            for a in range(last + 1 - nr):
                rel_t[pe + a] = (nr + a) * period
                for f in range(n_f):
                    pxy[f, pe + a, 0] = 0.0
                    pxy[f, pe + a, 1] = 0.0
            pe += last + 1 - nr
            lc[ADV_PE] = pe
            lc[ADV_NR] = last + 1
        lc[ADV_STEP] += 1
        if t + 1e-9 >= lf[ADV_RETIRE_T]:
            lf[ADV_RETIRE_T] = t + lf[ADV_EVERY]
            n_p = pe - ps
            if n_p - 1 > 0:
                x = np.empty((n_f, n_p))
                for f in range(n_f):
                    for j in range(n_p):
                        x[f, j] = pxy[f, ps + j, 0]
                coef[8] = n_p * lf[ADV_NEGL] * lf[ADV_THR]
                n, settled = retire_count(x, rel_t[ps:pe], t, coef, edges, n_p - 1, band)
                if not settled:
                    return ADV_RETIRE
                lc[ADV_PS] = ps + n
                lc[ADV_RETIRED] += n
    return ADV_DONE
