"""The compiled (numba) twin of infotaxis's belief update and entropy decision
(``plume_pilot.infotaxis``, whose numpy code is the definition), imported only on first use.

Per flier it evaluates the same formulas in the same order as the numpy reference (the
encounter rate of ``infotaxis_model.EncounterModel.log_rate``, K0 by the same A&S
polynomials, the same clips), and where it departs from it, it stays within float
tolerance (tests/test_infotaxis_kernel.py compares both on seeded inputs, and whole flights):

* sums are left to right, numpy's pairwise (relative differences ~1e-15);
* a cell whose rate is provably negligible skips its transcendental functions. For
  x = |r - r0| / lambda > 2, ln K0(x) < -x (A&S 9.8.6: sqrt(x) e^x K0(x) <= 1.2534), so
  ln R <= ln(amplitude) + du V / (2 D) - x, tested as a squared distance (:func:`_far2`).
  In the decision, a cell with R T < e^-40 has exp(-R T) == 1.0 exactly, so its hit weight
  is exactly 0 and its miss weight exactly its belief, as in numpy; only its ln-weight
  ln b - R T is taken as ln b (an absolute difference below 5e-18). Cells with belief below
  1e-30 are left out of the decision's sums (each term below 1e-30 x 700).
* the no-detection factor skips a cell only where it is a no-op in numpy too (|ln b| >= 1
  and c R < 2^-54); the detection factor is ln(1e-300) exactly where numpy clips R dt to
  1e-300, and ln R + ln dt where R dt < 1e-20 (numpy: ln(-expm1(-exp(ln R) dt)), the same
  to ~1e-16 relative).

The choice among the moves (:func:`best_moves`, the tie-break's counter-based uniforms of
``navigation._uniform``) is compiled too; the heading and the counters stay in numpy.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from plume_pilot.navigation import splitmix64

_jit = numba.njit(cache=True, nogil=True)

# A&S 9.8.1, 9.8.5, 9.8.6 (the same tuples as infotaxis_model).
_I0 = np.array((1.0, 3.5156229, 3.0899424, 1.2067492, 0.2659732, 0.0360768, 0.0045813))
_K0_SMALL = np.array((-0.57721566, 0.42278420, 0.23069756, 0.03488590, 0.00262698, 0.00010750, 0.00000740))
_K0_LARGE = np.array((1.25331414, -0.07832358, 0.02189568, -0.01062446, 0.00587872, -0.00251540, 0.00053208))
# Below this bound on ln(R T), exp(-R T) is exactly 1.0 in double precision.
_NEGLIGIBLE_LOG = -40.0
# Below this bound on ln(c R), c R < 2^-54: subtracting it from |x| >= 1 leaves x exactly.
_NO_OP_LOG = -38.0
# Below this bound on ln(R dt), -expm1(-R dt) is R dt to the last bit (R dt < 1e-20).
_LINEAR_LOG = -46.0
# Belief below this is left out of the decision's sums (each term < 1e-30 x 700).
_DEAD_B = 1e-30
# ln(1e-300): the detection factor of a rate clipped at 1e-300 (numpy's clip).
_LOG_TINY = math.log(1e-300)


@_jit
def _poly(c, t):
    out = c[c.size - 1]
    for k in range(c.size - 2, -1, -1):
        out = out * t + c[k]
    return out


@_jit
def _log_k0(x):
    x = max(x, 1e-300)
    if x <= 2.0:
        i0 = _poly(_I0, (x / 3.75) * (x / 3.75))
        return math.log(-math.log(x / 2.0) * i0 + _poly(_K0_SMALL, (x / 2.0) * (x / 2.0)))
    return -x - 0.5 * math.log(x) + math.log(_poly(_K0_LARGE, 2.0 / x))


@_jit
def _log_rate(du, dw, v, lam, log_amp, two_d, sensor):
    """EncounterModel.log_rate at one offset, in its order of operations."""
    dist = max(math.hypot(du, dw), sensor)
    return log_amp + du * v / two_d + _log_k0(dist / lam)


@_jit
def _far2(du, v, lam, log_amp, two_d, floor):
    """The squared distance beyond which ln R < ``floor`` at downwind offset ``du``: for
    x = dist / lambda > 2, ln R <= ln(amplitude) + du V / (2 D) - x (A&S 9.8.6), so
    dist > lambda (ln(amplitude) + du V / (2 D) - floor) suffices; never within 2 lambda,
    where that bound does not hold (one multiply-add per cell instead of a square root)."""
    rho = max(lam * (log_amp + du * v / two_d - floor), 2.0 * lam)
    return rho * rho


@_jit
def _frame(j, x, y, origin, axis):
    dx = x - origin[j, 0]
    dy = y - origin[j, 1]
    return dx * axis[j, 0] + dy * axis[j, 1], -dx * axis[j, 1] + dy * axis[j, 0]


@_jit
def _lam(v, d, tau):
    return math.sqrt(d * tau / (1.0 + v * v * tau / (4.0 * d)))


@_jit
def flush_clean(idx, log_b, leg_clean_s, leg_start, pos, origin, axis, wind_speed, cu, cw, model):
    """``InfotaxisNavigator._flush_clean``: the no-detection factors of each leg, at its midpoint."""
    d, tau, log_amp, sensor = model[0], model[1], model[2], model[3]
    two_d = 2.0 * d
    for j in idx:
        if leg_clean_s[j] > 0:
            v = wind_speed[j]
            lam = _lam(v, d, tau)
            mid_x = 0.5 * (leg_start[j, 0] + pos[j, 0])
            u, w = _frame(j, mid_x, 0.5 * (leg_start[j, 1] + pos[j, 1]), origin, axis)
            c = leg_clean_s[j]
            # Where c R < 2^-54 |ln b| (|ln b| >= 1), subtracting c R leaves ln b's bits as they are.
            floor = _NO_OP_LOG - math.log(c)
            for g in range(cu.size):
                du = u - cu[g]
                dw = w - cw[g]
                if abs(log_b[j, g]) >= 1.0 and du * du + dw * dw > _far2(du, v, lam, log_amp, two_d, floor):
                    continue
                log_b[j, g] -= c * math.exp(_log_rate(du, dw, v, lam, log_amp, two_d, sensor))
        leg_clean_s[j] = 0.0
        leg_start[j, 0] = pos[j, 0]
        leg_start[j, 1] = pos[j, 1]


@_jit
def hit(idx, dt_s, log_b, pos, origin, axis, wind_speed, cu, cw, model):
    """``InfotaxisNavigator._hit``: ln(1 - exp(-R dt)) added at each flier's position."""
    d, tau, log_amp, sensor = model[0], model[1], model[2], model[3]
    two_d = 2.0 * d
    dt = max(dt_s, 1e-6)
    log_dt = math.log(dt)
    for j in idx:
        v = wind_speed[j]
        lam = _lam(v, d, tau)
        u, w = _frame(j, pos[j, 0], pos[j, 1], origin, axis)
        floor = _LINEAR_LOG - log_dt
        clip = _LOG_TINY - 1.0 - log_dt
        for g in range(cu.size):
            du = u - cu[g]
            dw = w - cw[g]
            if du * du + dw * dw > _far2(du, v, lam, log_amp, two_d, clip):
                # R dt < 1e-300 / e: numpy's clip makes the factor ln(1e-300) exactly.
                log_b[j, g] += _LOG_TINY
                continue
            lr = _log_rate(du, dw, v, lam, log_amp, two_d, sensor)
            if lr < floor:
                # R dt < 1e-20: ln(-expm1(-R dt)) is ln(R dt) (numpy's clip at 1e-300 kept).
                log_b[j, g] += max(lr + log_dt, _LOG_TINY)
                continue
            r = math.exp(lr)
            log_b[j, g] += math.log(-math.expm1(-max(r * dt, 1e-300)))


# The navigator's own hash, compiled (as ``experiment.kernels.stream`` does): one definition.
_splitmix64 = _jit(splitmix64)


@_jit
def _uniform(seed, counter, stream):
    """``navigation._uniform`` for one flier: uniform [0, 1) from (seed, counter, stream)."""
    key = _splitmix64(seed ^ _splitmix64(np.uint64(counter) * np.uint64(4) + np.uint64(stream)))  # type: ignore[arg-type]
    return np.float64(key >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@_jit
def best_moves(idx, d_s, seeds, decisions, tie_stream, tie_scale, best):
    """``InfotaxisNavigator._decide``'s choice: the first minimum of Delta S plus the
    per-flier tie-break uniform of each move (stream ``tie_stream + 4 m``)."""
    for r in range(idx.size):
        j = idx[r]
        k_best = 0
        v_best = np.inf
        for k in range(d_s.shape[1]):
            v = d_s[r, k] + tie_scale * _uniform(seeds[j], decisions[j], tie_stream + 4 * k)
            if v < v_best:
                v_best = v
                k_best = k
        best[r] = k_best


@_jit
def expected_entropy_change(
    idx, log_b, pos, origin, axis, wind_speed, cu, cw, model, moves, step_m, interval_s, half_m, out
):
    """The entropy terms of ``InfotaxisNavigator._decide`` after its flush: renormalises each
    flier's ``log_b`` in the log domain (as numpy does) and writes Delta S of each move into
    ``out`` (k, 4)."""
    d, tau, log_amp, sensor = model[0], model[1], model[2], model[3]
    two_d = 2.0 * d
    g_n = cu.size
    b = np.empty(g_n)
    lb = np.empty(g_n)
    live = np.empty(g_n, dtype=np.int64)
    floor = _NEGLIGIBLE_LOG - math.log(interval_s)
    for r in range(idx.size):
        j = idx[r]
        m = -np.inf
        for g in range(g_n):
            m = max(m, log_b[j, g])
        z = 0.0
        for g in range(g_n):
            log_b[j, g] -= m
            b[g] = math.exp(log_b[j, g])
            z += b[g]
        for g in range(g_n):
            b[g] /= z
            lb[g] = math.log(max(b[g], 1e-300))
        z = 0.0
        e = 0.0
        n_live = 0
        for g in range(g_n):
            z += b[g]
            if b[g] > 0:
                e += b[g] * lb[g]
            if b[g] >= _DEAD_B:
                live[n_live] = g
                n_live += 1
        zs = max(z, 1e-300)
        s = math.log(zs) - e / zs
        v = wind_speed[j]
        lam = _lam(v, d, tau)
        u0, w0 = _frame(j, pos[j, 0], pos[j, 1], origin, axis)
        for k in range(moves.shape[0]):
            u = u0 + step_m * moves[k, 0]
            w = w0 + step_m * moves[k, 1]
            p_f = 0.0
            z_hit = 0.0
            e_hit = 0.0
            z_miss = 0.0
            e_miss = 0.0
            for q in range(n_live):
                g = live[q]
                du = u - cu[g]
                dw = w - cw[g]
                if abs(du) <= half_m and abs(dw) <= half_m:
                    p_f += b[g]
                    continue
                bg = b[g]
                if du * du + dw * dw > _far2(du, v, lam, log_amp, two_d, floor):
                    z_miss += bg
                    if bg > 0:
                        e_miss += bg * lb[g]
                    continue
                lam_t = math.exp(_log_rate(du, dw, v, lam, log_amp, two_d, sensor)) * interval_s
                miss = math.exp(-lam_t)
                w_hit = bg * (1.0 - miss)
                w_miss = bg * miss
                z_hit += w_hit
                if w_hit > 0:
                    e_hit += w_hit * (lb[g] + math.log(max(-math.expm1(-lam_t), 1e-300)))
                z_miss += w_miss
                if w_miss > 0:
                    e_miss += w_miss * (lb[g] - lam_t)
            zh = max(z_hit, 1e-300)
            zm = max(z_miss, 1e-300)
            s_hit = math.log(zh) - e_hit / zh
            s_miss = math.log(zm) - e_miss / zm
            rho1 = z_hit / max(z_hit + z_miss, 1e-300)
            out[r, k] = -p_f * s + (1.0 - p_f) * (rho1 * (s_hit - s) + (1.0 - rho1) * (s_miss - s))
