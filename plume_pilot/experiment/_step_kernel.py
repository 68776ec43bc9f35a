"""The fliers' step of the compiled batch loop (``_fused_kernel``): detection, start, the
navigator (``Navigator.step``), the move and the crossing, for every flier not done; and
where the flights' positions are kept (``experiment.trajectories``' blocks)."""

from __future__ import annotations

import math

import numba

from plume_pilot.experiment._kernel_layout import (
    ALPHA,
    C_BLOCK,
    C_CENTRED,
    C_EXPANDING,
    C_HAS_PREV,
    C_MIN_HITS,
    C_ROWS_USED,
    CAST_START,
    CASTS,
    CONC,
    COS_A,
    CYCLES,
    DETECTIONS,
    DONE_F,
    END_STEP,
    F_CYCLES,
    F_DETECTIONS,
    F_SEARCH_T,
    F_TURNS,
    IN_PUFF,
    L_T_PREV,
    LEG_INDEX,
    LEG_LEN,
    LEG_START,
    LEGS,
    P_CAST,
    P_COUNTER,
    P_GS,
    P_HI,
    P_LO,
    P_MIN_WIND,
    P_RES,
    P_STRATEGY,
    PHASE,
    PREV_DET,
    RUN,
    S_COUNTER,
    S_UPWIND,
    SEARCH_T,
    SIDE,
    SIN_A,
    START_STEP,
    STARTED,
    SURGE_END,
    T_C,
    T_ONSET,
    TURNS,
    TX,
    WX,
    WY,
    YX,
    X,
    Y,
)
from plume_pilot.experiment._stream_kernel import stream_step, uniform

_jit = numba.njit(cache=True, nogil=True)

_EPS_S = 1e-9


@_jit
def _leg_len(nav, growth, p, base, k):
    cast = int(nav[p, P_CAST])
    if cast == C_CENTRED:
        out = 0.5 * base if k == 0 else base
    elif cast == C_EXPANDING:
        out = base * growth[p, k]
    else:
        out = base * 1.0
    return max(out, 1e-9)


@_jit
def _start_leg(fs, ist, nav, growth, p, i, t):
    fs[LEG_START, i] = t
    base = nav[p, P_COUNTER] if int(nav[p, P_STRATEGY]) == S_COUNTER else fs[T_C, i]
    fs[LEG_LEN, i] = _leg_len(nav, growth, p, base, ist[LEG_INDEX, i])
    ist[LEGS, i] += 1
    if nav[p, P_RES] == 0:
        fs[TURNS, i] += 1


@_jit
def _decide_and_move(
    fs,
    ist,
    seeds,
    nav,
    growth,
    lst,
    lc,
    k,
    dt,
    thr,
    pool,
    bcol,
    bbase,
    bncol,
    onset,
    traj_slot,
    onset_slot,
    mode,
    sf,
    si,
    tab,
    s_out,
    d_out,
):
    """Step k of ``batch._fly``: detection, start, the navigator (``Navigator.step``), the
    move and the crossing, for every flier not done."""
    m_all = fs.shape[1]
    k_half = m_all // 2
    t = k * dt
    has_prev = lc[C_HAS_PREV] == 1
    t_prev = lst[L_T_PREV] if has_prev else t
    dtn = t - t_prev if has_prev else 0.0
    min_hits = lc[C_MIN_HITS]
    for i in range(m_all):
        if ist[DONE_F, i]:
            continue
        p = 0 if i < k_half else 1
        c = fs[CONC, i]
        hit = c >= thr
        if min_hits == 1:
            det = hit
        else:
            ist[RUN, i] = ist[RUN, i] + 1 if hit else 0
            det = ist[RUN, i] >= min_hits
        if det and ist[STARTED, i] == 0:
            ist[START_STEP, i] = k
            ist[STARTED, i] = 1
        if onset_slot[i] >= 0:
            onset[k, onset_slot[i]] = det and ist[PREV_DET, i] == 0
        ist[PREV_DET, i] = 1 if det else 0
        # -- Navigator.step
        res = nav[p, P_RES]
        phase0 = ist[PHASE, i]
        was_casting = phase0 == 3
        fs[SEARCH_T, i] += dtn if was_casting else 0.0
        if res != 0:
            gain = min(t - fs[CAST_START, i], res) - min(t_prev - fs[CAST_START, i], res)
            fs[CYCLES, i] += max(gain, 0.0) / res if was_casting else 0.0
            gain = min(t - fs[LEG_START, i], res) - min(t_prev - fs[LEG_START, i], res)
            fs[TURNS, i] += max(gain, 0.0) / res if was_casting else 0.0
        in_puff = ist[IN_PUFF, i] == 1
        onset_now = det and not in_puff
        left = (not det) and in_puff
        if onset_now:
            fs[T_ONSET, i] = t
            ist[DETECTIONS, i] += 1
        t_c = t - fs[T_ONSET, i]
        if left:
            fs[T_C, i] = t_c
            fs[SURGE_END, i] = t + t_c
        ist[IN_PUFF, i] = 1 if det else 0
        phase = phase0
        if det:
            phase = 1
        started = phase0 != 0
        if int(nav[p, P_STRATEGY]) == S_UPWIND:
            if (not det) and started:
                phase = 2
        else:
            surging = (not det) and started and (left or phase0 == 2)
            if surging:
                phase = 2
            start_cast = surging and (t >= fs[SURGE_END, i] - _EPS_S)
            switch = phase == 3 and was_casting and (t - fs[LEG_START, i] >= fs[LEG_LEN, i] - _EPS_S)
            if start_cast:
                cyc = ist[CASTS, i]
                u_a = uniform(seeds[i], cyc, 0)
                u_s = uniform(seeds[i], cyc, 1)
                lo, hi = nav[p, P_LO], nav[p, P_HI]
                fs[ALPHA, i] = lo + (hi - lo) * u_a
                fs[SIDE, i] = -1.0 if u_s < 0.5 else 1.0
                ist[CASTS, i] += 1
                fs[CAST_START, i] = t
                if res == 0:
                    fs[CYCLES, i] += 1
                ist[LEG_INDEX, i] = 0
                _start_leg(fs, ist, nav, growth, p, i, t)
                phase = 3
            if switch:
                fs[SIDE, i] = -fs[SIDE, i]
                ist[LEG_INDEX, i] += 1
                _start_leg(fs, ist, nav, growth, p, i, t)
            if start_cast or switch:
                # The leg's angle is fixed until the next leg: its cosine and sine once.
                ang = fs[SIDE, i] * fs[ALPHA, i]
                fs[COS_A, i] = math.cos(ang)
                fs[SIN_A, i] = math.sin(ang)
        ist[PHASE, i] = phase
        # Heading relative to the local wind (Navigator.step's last lines).
        # A waiting flier does not move (its heading is not needed); off a cast leg the
        # angle is 0, whose cosine and sine are exactly 1 and 0.
        vx = 0.0
        vy = 0.0
        if phase != 0:
            wx, wy = fs[WX, i], fs[WY, i]
            speed = math.hypot(wx, wy)
            if not speed <= nav[p, P_MIN_WIND]:
                ux = -wx / speed
                uy = -wy / speed
                if phase == 3:
                    cs, sn = fs[COS_A, i], fs[SIN_A, i]
                else:
                    cs, sn = 1.0, 0.0
                gs = nav[p, P_GS]
                vx = (cs * ux - sn * uy) * gs
                vy = (sn * ux + cs * uy) * gs
        # FlierEnv.step: the move and the crossing of x = 0.
        x0 = fs[X, i]
        y0 = fs[Y, i]
        nx = x0 + vx * dt
        ny = y0 + vy * dt
        fs[X, i] = nx
        fs[Y, i] = ny
        if x0 > 0 and nx <= 0:
            ist[DONE_F, i] = 1
            if ist[STARTED, i]:
                ist[END_STEP, i] = k + 1
                fs[F_CYCLES, i] = fs[CYCLES, i]
                fs[F_TURNS, i] = fs[TURNS, i]
                fs[F_SEARCH_T, i] = fs[SEARCH_T, i]
                ist[F_DETECTIONS, i] = ist[DETECTIONS, i]
                # The crossing as metrics.crossing interpolates it.
                f = x0 / (x0 - nx)
                fs[TX, i] = k * dt + f * ((k + 1) * dt - k * dt)
                fs[YX, i] = y0 + f * (ny - y0)
        if mode == 2 and ist[STARTED, i]:
            stream_step(
                sf, si, tab, s_out, d_out, i, k, dt, ist[START_STEP, i], x0, y0, nx, ny, fs[TX, i], fs[YX, i]
            )
        if traj_slot[i] >= 0 and ist[STARTED, i]:
            c = traj_slot[i]
            if k == ist[START_STEP, i]:
                _keep(pool, bcol, bbase, bncol, lc[C_BLOCK], c, k, x0, y0)
            _keep(pool, bcol, bbase, bncol, lc[C_BLOCK], c, k + 1, nx, ny)
    lst[L_T_PREV] = t
    lc[C_HAS_PREV] = 1


@_jit
def _open_block(b, ist, traj_slot, bcol, bbase, bncol, lc):
    """Block ``b``: a column for every kept flier not done, in flier order, after the rows
    taken so far (``experiment.trajectories``)."""
    n = 0
    for i in range(traj_slot.size):
        c = traj_slot[i]
        if c >= 0:
            if ist[DONE_F, i] == 0:
                bcol[b, c] = n
                n += 1
            else:
                bcol[b, c] = -1
    bbase[b] = lc[C_ROWS_USED]
    bncol[b] = n
    lc[C_ROWS_USED] += lc[C_BLOCK] * n


@_jit
def _keep(pool, bcol, bbase, bncol, block, c, s, x, y):
    """Flight ``c``'s position at step ``s``."""
    b = s // block
    row = bbase[b] + (s - b * block) * bncol[b] + bcol[b, c]
    pool[row, 0] = x
    pool[row, 1] = y
