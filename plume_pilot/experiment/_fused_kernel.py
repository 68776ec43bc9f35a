"""The compiled batch loop of ``plume_pilot.experiment.fused`` (numba; imported on first use);
the fliers' step is ``_step_kernel``'s, their readings ``_readings_kernel``'s.

One call advances every flier of a batch (both passes: the strategy's fliers and their
straight-upwind twins, which share the puffs and the wind draws) and the puffs, step after
step, until the batch ends or Python is needed: the puffs' retirement (every 0.5 s, numpy's
arithmetic, ``sim.plume.PuffField.n_retirable``), an exact re-summation of a reading within
the threshold's band (``sim.plume.reference_concentration``), more wind draws, or more puff
room. Each step is the numpy reference's (``batch._fly``) operation for operation: the
same IEEE operations in the same order, where the reference's numpy functions give the
scalar library's bits (``hypot``, ``sin``, ``cos``, tested); powers of the cast growth come
from a table numpy computed. Readings are windowed sums with the scalar ``exp``, in two
passes: a coarse window (each term left out below 1e-3 C*/P) settles every reading more than
1e-3 C* from the threshold, on its side; the rest are summed over the fine window (terms
below 1e-12 C*/P left out), equal to the reference's to far inside the threshold's band, and
readings within the band are resummed exactly, so detections are the reference's. (A
reading's value is used only for its side of the threshold.)
"""

from __future__ import annotations

import math

import numba

from plume_pilot.experiment._kernel_layout import (  # noqa: F401 - fused reads them here
    ALPHA,
    AT_DECIDE,
    AT_OBSERVE,
    AT_PUFFS,
    C_BLOCK,
    C_CENTRED,
    C_ENTRY,
    C_EXPANDING,
    C_HAS_PREV,
    C_MIN_HITS,
    C_N_EXACT,
    C_N_STEPS,
    C_NEXT_RELEASE,
    C_ORDER_N,
    C_ORDER_PE,
    C_PAPER,
    C_PE,
    C_POS,
    C_PS,
    C_ROWS_USED,
    C_STEP,
    CAST_START,
    CASTS,
    CONC,
    COS_A,
    CYCLES,
    DETECTIONS,
    DONE,
    DONE_F,
    DRAWS,
    END_STEP,
    EXACT,
    F_CYCLES,
    F_DETECTIONS,
    F_SEARCH_T,
    F_TURNS,
    IN_PUFF,
    K_AH,
    K_AZ,
    K_BAND,
    K_BH,
    K_BZ,
    K_CLOSE_CALL,
    K_COARSE,
    K_DT,
    K_DZ,
    K_FLOOR,
    K_MASS,
    K_MEANDER_A,
    K_MEANDER_P,
    K_NEGLIGIBLE,
    K_NORM,
    K_PERIOD,
    K_RETIRE_EVERY,
    K_RMS,
    K_THR,
    K_U,
    L_NEXT_RETIRE,
    L_PUFF_T,
    L_T_PREV,
    LEG_INDEX,
    LEG_LEN,
    LEG_START,
    LEGS,
    N_CST,
    N_FS,
    N_IS,
    N_LC,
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
    RETIRE,
    ROOM,
    RUN,
    S_COUNTER,
    S_CROSSING,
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
from plume_pilot.experiment._readings_kernel import _readings
from plume_pilot.experiment._step_kernel import _decide_and_move, _open_block
from sim.primitives import advect_field, mean_wind, retire_count

_jit = numba.njit(cache=True, nogil=True)


@_jit
def _mean_wind(t, cst, g_start, g_hold, g_amp, phase, f):
    """(U + U_g, V_m) of field ``f`` at ``t`` (``sim.primitives.mean_wind``)."""
    return mean_wind(t, cst[K_U], cst[K_MEANDER_A], cst[K_MEANDER_P], g_start, g_hold, g_amp, phase, f)


@_jit
def run(
    fs,
    ist,
    seeds,
    field_of,
    nav,
    growth,
    cst,
    lst,
    lc,
    pxy,
    rel_t,
    g_start,
    g_hold,
    g_amp,
    m_phase,
    draws,
    pool,
    bcol,
    bbase,
    bncol,
    onset,
    traj_slot,
    onset_slot,
    exact_idx,
    order,
    mode,
    sf,
    si,
    tab,
    s_out,
    d_out,
    rcoef,
    edges,
):
    """Advance the batch; returns a status (module constants). ``lc[C_ENTRY]`` says where
    step ``lc[C_STEP]`` resumes. Fliers ``i < K`` fly pass 0, the rest pass 1 (K = M / 2).
    Flier ``i``'s flight (its positions from the step it starts to its last) goes to flight
    ``traj_slot[i]`` of the blocks ``pool``, ``bcol``, ``bbase``, ``bncol``
    (``experiment.trajectories``) and its detection onsets to ``onset_slot[i]`` of ``onset``
    (-1: not kept). ``mode`` 2 feeds
    ``_stream_kernel`` (the second run of a batch flown twice, ``fused``). ``rcoef`` and
    ``edges``: the retirement count's inputs (``sim.retire.n_retirable``)."""
    m_all = fs.shape[1]
    k_half = m_all // 2
    n_f = pxy.shape[0]
    n_per = k_half // n_f
    dt = cst[K_DT]
    thr = cst[K_THR]
    n_steps = lc[C_N_STEPS]
    while True:
        k = lc[C_STEP]
        entry = lc[C_ENTRY]
        if entry == AT_OBSERVE:
            # -- the observation at step k (k >= 1): wind at every flier, then readings.
            if lc[C_POS] + 2 * n_per > draws.shape[1]:
                return DRAWS
            t = k * dt
            pos = lc[C_POS]
            for f in range(n_f):
                u, v = _mean_wind(t, cst, g_start, g_hold, g_amp, m_phase, f)
                for j in range(n_per):
                    du = draws[f, pos + 2 * j]
                    dv = draws[f, pos + 2 * j + 1]
                    for p in range(2):
                        i = p * k_half + f * n_per + j
                        fs[WX, i] = u + du
                        fs[WY, i] = v + dv
            if cst[K_RMS] > 0:
                lc[C_POS] = pos + 2 * n_per
            n_exact = _readings(fs, ist, field_of, cst, lst, lc, pxy, rel_t, exact_idx, order)
            lc[C_ENTRY] = AT_DECIDE
            if n_exact > 0:
                lc[C_N_EXACT] = n_exact
                return EXACT
            entry = AT_DECIDE
        if entry == AT_DECIDE:
            if k >= n_steps:
                return DONE
            # The block the step's new positions go to opens (with every flier not done).
            if k == 0:
                _open_block(0, ist, traj_slot, bcol, bbase, bncol, lc)
            if (k + 1) % lc[C_BLOCK] == 0:
                _open_block((k + 1) // lc[C_BLOCK], ist, traj_slot, bcol, bbase, bncol, lc)
            _decide_and_move(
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
            )
            lc[C_ENTRY] = AT_PUFFS
            entry = AT_PUFFS
            all_done = True
            for i in range(m_all):
                if ist[DONE_F, i] == 0:
                    all_done = False
                    break
            if all_done:
                lc[C_STEP] = k + 1
                return DONE
        # -- the puffs' step (PuffField.step): advect, release, then retirement if due.
        ps, pe = lc[C_PS], lc[C_PE]
        n_p = pe - ps
        rms_on = cst[K_RMS] > 0
        if rms_on and lc[C_POS] + 2 * n_p > draws.shape[1]:
            return DRAWS
        tp = lst[L_PUFF_T]
        t_next = tp + dt
        last = math.floor(t_next / cst[K_PERIOD] + 1e-9)
        nr = lc[C_NEXT_RELEASE]
        if last >= nr and pe + (last + 1 - nr) > rel_t.size:
            return ROOM
        if n_p:
            pos = lc[C_POS]
            for f in range(n_f):
                u, v = _mean_wind(tp, cst, g_start, g_hold, g_amp, m_phase, f)
                advect_field(pxy, f, ps, n_p, draws, pos, rms_on, u, v, dt)
            if rms_on:
                lc[C_POS] = pos + 2 * n_p
        lst[L_PUFF_T] = t_next
        if last >= nr:
            for a in range(last + 1 - nr):
                rel_t[pe + a] = (nr + a) * cst[K_PERIOD]
                for f in range(n_f):
                    pxy[f, pe + a, 0] = 0.0
                    pxy[f, pe + a, 1] = 0.0
            lc[C_PE] = pe + (last + 1 - nr)
            lc[C_NEXT_RELEASE] = last + 1
        lc[C_STEP] = k + 1
        lc[C_ENTRY] = AT_OBSERVE
        if t_next + 1e-9 >= lst[L_NEXT_RETIRE]:
            lst[L_NEXT_RETIRE] = t_next + cst[K_RETIRE_EVERY]
            if not _retire_settled(pxy, rel_t, lc, t_next, rcoef, edges, cst):
                return RETIRE


@_jit
def _retire_settled(pxy, rel_t, lc, t, rcoef, edges, cst):
    """The puffs' retirement as ``PuffField.n_retirable`` starts it: the compiled count
    (``sim.primitives.retire_count``) on the live puffs at time ``t``. Applied here if it
    settles (returns True); else Python decides (numpy, ``sim.retire``) from the same state."""
    ps, pe = lc[C_PS], lc[C_PE]
    n_p = pe - ps
    limit = n_p - 1
    if limit <= 0:
        return True
    # The floor, n_p * negligible * C*, in Python's order of operations.
    rcoef[8] = n_p * cst[K_NEGLIGIBLE] * cst[K_THR]
    n, settled = retire_count(pxy[:, ps:pe, 0], rel_t[ps:pe], t, rcoef, edges, limit, cst[K_CLOSE_CALL])
    if settled:
        lc[C_PS] = ps + n
        return True
    return False
