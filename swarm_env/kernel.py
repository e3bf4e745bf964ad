"""The compiled control period: every robot of every world in one numba call.

One period, per world (:func:`_world`), in this order:

A. per robot (:func:`_act`): the input stage, then RK4 of eq. (26) over the period with
   the input held (:func:`swarm_env.dynamics.rk4_robot`):

   * ``MODE_TORQUE``: the action is the normalised armature voltage, ``u = a · u_max``;
   * ``MODE_VELOCITY``: the action is the normalised stage-1 command; it is shaped,
     ``q_d`` advances (21), and the PD (27) gives ``u``;
   * ``MODE_REFERENCE``: no action; the PD (27) tracks the command set at the end of the
     last period (the paper's controller, used by :func:`swarm_env.sim.simulate`);

   then the voltage limit, and the tracking errors against the desired values that were
   in force during the period.
B. per robot: sensing at the new positions (:mod:`swarm_env.sensing`), all pairs or a
   cell grid.
C. per robot (:func:`_control`): for the torque and reference modes, stage 1 (DPD,
   eqs. 5, 14, 16) with shaping and ``q_d`` for the next period; the observation
   (float32, the layout of :class:`swarm_env.observation.ObsLayout`), the reward terms
   (:mod:`swarm_env.rewards`) and the per-robot infos.
D. per world (:func:`_summarise`): the running metrics and the world infos.

A reset runs B-D only (``advance = False``). The drivers run worlds in parallel threads
(:func:`run_worlds`), robots of a large world in parallel threads (:func:`run_robots`),
or everything serially (:func:`run_serial`); all three give the same bits, because each
robot is computed by one thread in a fixed order and every sum over a world is serial.

Parameters arrive as a float vector ``P`` and an int vector ``I`` whose entries are
named below; :class:`swarm_env.engine.Engine` builds them once per task.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit, pjit, prange
from .controllers import advance, dpd, lyapunov, pd, polar, shape
from .dynamics import (
    BETA,
    C_A4,
    C_B,
    C_F,
    C_INV11,
    C_INV12,
    C_UPV,
    Q1,
    Q2,
    QD1,
    QD2,
    UB,
    UV,
    W1,
    W2,
    WD1,
    WD2,
    X,
    Y,
    body_rates,
    rk4_robot,
    voltage_limit,
)
from .rewards import torque_terms, velocity_terms
from .sensing import (
    S_CONTACTS,
    S_COUNT,
    S_EDGE_ERR,
    S_EDGE_OK,
    S_EX,
    S_EY,
    S_MIN_DIST,
    S_ONSETS,
    S_TRUE,
    SENSED_DIM,
    build_grid,
    no_grid,
    pair_distances,
    sense_robot,
)

MODE_TORQUE, MODE_VELOCITY, MODE_REFERENCE = 0, 1, 2

# float parameters P
(P_DT, P_R, P_L, P_EPS_F, P_V_MAX_VOLT, P_PERIOD, P_DELTA, P_SR, P_DIAM, P_REACH, P_RSTD, P_BSTD,
 P_DROP, P_BAND, P_K_DP, P_K_DD, P_LAM, P_V_MAX, P_WS_MAX, P_ACC_MAX, P_EPS_P, P_BD_MAX, P_K_P, P_K_D,
 P_ET_MAX, P_CONV_TOL, P_W_SPEED, P_SPEED_SCALE, P_W_ANGLE, P_ANGLE_SCALE, P_W_EFFORT, P_W_FORM,
 P_W_COLL, P_W_ISO, P_W_ACT) = range(35)
P_DIM = 35
P_SENSING = slice(P_DELTA, P_BAND + 1)  # the sensing vector ``sp`` of swarm_env.sensing
# int parameters I
(I_SUBSTEPS, I_K, I_GRID, I_NOISY, I_O_ET, I_O_W, I_O_WD, I_O_CMD, I_O_EV, I_O_PSI, I_O_NB,
 I_O_MASK, I_OBS_DIM, I_INFO) = range(14)
I_DIM = 14

# per-robot info columns (robot)
ROBOT_COLUMNS = (
    "e_delta", "psi", "lyapunov", "n_neighbours", "contacts", "v_a", "beta_dot", "speed_error",
    "action_clipped", "voltage_clipped", "reward", "reward_0", "reward_1", "reward_2", "reward_3",
    "sensed", "min_distance", "u_1", "u_2",
)
(R_E_DELTA, R_PSI, R_LYAP, R_N_NEIGH, R_CONTACTS, R_V_A, R_BETA_DOT, R_SPEED_ERR, R_ACT_CLIP,
 R_VOLT_CLIP, R_REWARD, R_T0, R_T1, R_T2, R_T3, R_SENSED, R_MIN_DIST, R_U1, R_U2) = range(19)
ROBOT_DIM = 19

# running metrics of a world (acc), part of the state
ACC_COLUMNS = ("steps", "sq_speed", "sq_angle", "effort", "collisions", "min_distance",
               "clipped_actions", "clipped_voltage", "converged_at")
(A_STEPS, A_SQ_SPEED, A_SQ_ANGLE, A_EFFORT, A_COLLISIONS, A_MIN_DIST, A_CLIP_ACT, A_CLIP_VOLT,
 A_CONVERGED) = range(9)
ACC_DIM = 9

# world info columns (world)
WORLD_COLUMNS = (
    "time", "edge_error_mean", "edge_fraction_within_10pct", "neighbours_mean", "isolated_robots",
    "e_delta_max", "convergence_time", "min_distance", "collisions", "tracking_rmse_speed",
    "tracking_rmse_angle", "effort", "clipped_actions", "clipped_voltage", "radius_of_gyration",
)
(W_TIME, W_EDGE_ERR, W_EDGE_FRAC, W_NEIGH, W_ISOLATED, W_E_MAX, W_CONV, W_MIN_DIST, W_COLLISIONS,
 W_RMSE_SPEED, W_RMSE_ANGLE, W_EFFORT, W_CLIP_ACT, W_CLIP_VOLT, W_RG) = range(15)
WORLD_DIM = 15

# the per-robot outputs written every period (core)
C_REWARD, C_E_DELTA, C_PSI = range(3)
CORE_DIM = 3

# per-robot scratch of one world (work space, never returned)
(T_SE1, T_SE2, T_AE1, T_AE2, T_ASQ, T_ACT_CLIP, T_VOLT_CLIP, T_U1, T_U2, T_E_DELTA) = range(10)
SCRATCH_DIM = 10


@jit
def _clip1(v):
    """Clip to [-1, 1]; returns (value, whether it was clipped)."""
    if v > 1.0:
        return 1.0, True
    if v < -1.0:
        return -1.0, True
    return v, False


@jit
def _act(mode, advance_, w, i, x_in, x, coef, act, P, I, scratch):
    """Phase A for robot ``i`` of world ``w``: input stage, voltage limit, RK4 of eq. (26).

    Straight-line code on locals: the robot's state is read once and written once (every
    array may alias every other for the compiler, and branches that leave variables
    undefined on some paths cost numba more than the arithmetic)."""
    px, py, beta, q1, q2, w1, w2 = (x_in[w, i, X], x_in[w, i, Y], x_in[w, i, BETA], x_in[w, i, Q1],
                                    x_in[w, i, Q2], x_in[w, i, W1], x_in[w, i, W2])
    qd1, qd2, wd1, wd2, uv, ub = (x_in[w, i, QD1], x_in[w, i, QD2], x_in[w, i, WD1], x_in[w, i, WD2],
                                  x_in[w, i, UV], x_in[w, i, UB])
    if not advance_:  # a reset: nothing moves, nothing was applied
        x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2] = px, py, beta, q1, q2
        x[w, i, W1], x[w, i, W2], x[w, i, QD1], x[w, i, QD2] = w1, w2, qd1, qd2
        x[w, i, WD1], x[w, i, WD2], x[w, i, UV], x[w, i, UB] = wd1, wd2, uv, ub
        for col in range(SCRATCH_DIM):
            scratch[i, col] = 0.0
        return
    r, l = P[P_R], P[P_L]
    u_max = coef[w, i, C_UPV] * P[P_V_MAX_VOLT]
    if mode != MODE_REFERENCE:  # (the reference mode passes no action array of full shape)
        a1, c1 = _clip1(act[w, i, 0])
        a2, c2 = _clip1(act[w, i, 1])
    else:
        a1, c1, a2, c2 = 0.0, False, 0.0, False
    if mode == MODE_TORQUE:
        u1, u2 = a1 * u_max, a2 * u_max  # V = a V_max, u = K_M / (r_k R) V (26)
    else:
        if mode == MODE_VELOCITY:
            uv, ub = shape(a1 * P[P_V_MAX], a2 * P[P_BD_MAX], uv, P[P_V_MAX], P[P_ACC_MAX], P[P_PERIOD],
                           P[P_WS_MAX], r, l)
            qd1, qd2, wd1, wd2 = advance(qd1, qd2, q1, q2, uv, ub, r, l, P[P_PERIOD], P[P_ET_MAX])
        u1, u2 = pd(qd1 - q1, qd2 - q2, w1, w2, P[P_K_P], P[P_K_D])
    v1, v2, volt_clipped = voltage_limit(u1, u2, u_max)
    px, py, beta, q1, q2, w1, w2 = rk4_robot(px, py, beta, q1, q2, w1, w2, v1, v2, coef[w, i, C_A4],
                                             coef[w, i, C_B], coef[w, i, C_F], coef[w, i, C_INV11],
                                             coef[w, i, C_INV12], r, l, P[P_EPS_F], P[P_DT], I[I_SUBSTEPS])
    x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2] = px, py, beta, q1, q2
    x[w, i, W1], x[w, i, W2], x[w, i, QD1], x[w, i, QD2] = w1, w2, qd1, qd2
    x[w, i, WD1], x[w, i, WD2], x[w, i, UV], x[w, i, UB] = wd1, wd2, uv, ub
    # errors against the desired values in force during the period
    scratch[i, T_SE1], scratch[i, T_SE2] = wd1 - w1, wd2 - w2
    scratch[i, T_AE1], scratch[i, T_AE2] = qd1 - q1, qd2 - q2
    scratch[i, T_ASQ] = a1 * a1 + a2 * a2
    scratch[i, T_ACT_CLIP] = 1.0 if (c1 or c2) else 0.0
    scratch[i, T_VOLT_CLIP] = 1.0 if volt_clipped else 0.0
    scratch[i, T_U1], scratch[i, T_U2] = v1, v2


@jit
def _encode(obs, w, i, o, value, scale, lo, hi):
    v = value / scale[o]
    obs[w, i, o] = np.float32(min(max(v, lo[o]), hi[o]))


@jit
def _control(mode, advance_, w, i, x, sensed, near, n_near, P, I, scale, lo, hi, obs, core, rinfo, scratch):
    """Phase C for robot ``i`` of world ``w``: stage 1 (DPD) for the next period, the
    observation, the reward, e_δ and ψ (``core``) and, if asked (``I_INFO``), the robot's
    infos."""
    beta, q1, q2, w1, w2 = x[w, i, BETA], x[w, i, Q1], x[w, i, Q2], x[w, i, W1], x[w, i, W2]
    qd1, qd2, wd1, wd2 = x[w, i, QD1], x[w, i, QD2], x[w, i, WD1], x[w, i, WD2]
    uv, ub = x[w, i, UV], x[w, i, UB]
    ex, ey = sensed[i, S_EX], sensed[i, S_EY]
    contacts, count = sensed[i, S_CONTACTS], sensed[i, S_COUNT]
    e_delta, psi = polar(ex, ey, beta)  # (5)
    r, l = P[P_R], P[P_L]
    if mode != MODE_VELOCITY:
        raw_v, raw_b = dpd(e_delta, psi, P[P_K_DP], P[P_K_DD], P[P_LAM], P[P_EPS_P])  # (14), (16)
        uv, ub = shape(raw_v, raw_b, uv, P[P_V_MAX], P[P_ACC_MAX], P[P_PERIOD], P[P_WS_MAX], r, l)
        qd1, qd2, wd1, wd2 = advance(qd1, qd2, q1, q2, uv, ub, r, l, P[P_PERIOD], P[P_ET_MAX])
        x[w, i, QD1], x[w, i, QD2], x[w, i, WD1], x[w, i, WD2], x[w, i, UV], x[w, i, UB] = (
            qd1, qd2, wd1, wd2, uv, ub)
    if I[I_OBS_DIM] > 0:  # the observation, robot frame (swarm_env.observation.ObsLayout)
        c, s = math.cos(beta), math.sin(beta)
        o = I[I_O_ET]
        _encode(obs, w, i, o, qd1 - q1, scale, lo, hi)
        _encode(obs, w, i, o + 1, qd2 - q2, scale, lo, hi)
        o = I[I_O_W]
        _encode(obs, w, i, o, w1, scale, lo, hi)
        _encode(obs, w, i, o + 1, w2, scale, lo, hi)
        o = I[I_O_WD]
        _encode(obs, w, i, o, wd1, scale, lo, hi)
        _encode(obs, w, i, o + 1, wd2, scale, lo, hi)
        o = I[I_O_CMD]
        _encode(obs, w, i, o, uv, scale, lo, hi)
        _encode(obs, w, i, o + 1, ub, scale, lo, hi)
        o = I[I_O_EV]
        _encode(obs, w, i, o, c * ex + s * ey, scale, lo, hi)
        _encode(obs, w, i, o + 1, -s * ex + c * ey, scale, lo, hi)
        _encode(obs, w, i, I[I_O_PSI], psi, scale, lo, hi)
        o = I[I_O_NB]
        m = I[I_O_MASK]
        for q in range(I[I_K]):
            if q < n_near:
                dx, dy = near[i, q, 1], near[i, q, 2]
                _encode(obs, w, i, o + 2 * q, c * dx + s * dy, scale, lo, hi)
                _encode(obs, w, i, o + 2 * q + 1, -s * dx + c * dy, scale, lo, hi)
                obs[w, i, m + q] = np.float32(1.0)
            else:
                obs[w, i, o + 2 * q] = np.float32(0.0)
                obs[w, i, o + 2 * q + 1] = np.float32(0.0)
                obs[w, i, m + q] = np.float32(0.0)
    se1, se2 = scratch[i, T_SE1], scratch[i, T_SE2]
    # rewards (swarm_env.rewards), zero at a reset
    if not advance_:
        t0 = t1 = t2 = t3 = 0.0
    elif mode == MODE_VELOCITY:
        t0, t1, t2, t3 = velocity_terms(e_delta, contacts, count, scratch[i, T_ASQ], P[P_SR], P[P_W_FORM],
                                        P[P_W_COLL], P[P_W_ISO], P[P_W_ACT])
    else:
        t0, t1, t2, t3 = torque_terms(se1, se2, scratch[i, T_AE1], scratch[i, T_AE2], scratch[i, T_ASQ],
                                      P[P_W_SPEED], P[P_SPEED_SCALE], P[P_W_ANGLE], P[P_ANGLE_SCALE],
                                      P[P_W_EFFORT])
    reward = 0.0 + t0 + t1 + t2 + t3
    core[w, i, C_REWARD], core[w, i, C_E_DELTA], core[w, i, C_PSI] = reward, e_delta, psi
    scratch[i, T_E_DELTA] = e_delta
    if I[I_INFO] == 0:
        return
    v_a, beta_dot = body_rates(w1, w2, r, l)
    rinfo[w, i, R_E_DELTA] = e_delta
    rinfo[w, i, R_PSI] = psi
    rinfo[w, i, R_LYAP] = lyapunov(e_delta, psi)
    rinfo[w, i, R_N_NEIGH] = sensed[i, S_TRUE]
    rinfo[w, i, R_CONTACTS] = contacts
    rinfo[w, i, R_V_A] = v_a
    rinfo[w, i, R_BETA_DOT] = beta_dot
    rinfo[w, i, R_SPEED_ERR] = math.sqrt(se1 * se1 + se2 * se2)
    rinfo[w, i, R_REWARD] = reward
    rinfo[w, i, R_ACT_CLIP] = scratch[i, T_ACT_CLIP]
    rinfo[w, i, R_VOLT_CLIP] = scratch[i, T_VOLT_CLIP]
    rinfo[w, i, R_U1] = scratch[i, T_U1]
    rinfo[w, i, R_U2] = scratch[i, T_U2]
    rinfo[w, i, R_T0] = t0
    rinfo[w, i, R_T1] = t1
    rinfo[w, i, R_T2] = t2
    rinfo[w, i, R_T3] = t3
    rinfo[w, i, R_SENSED] = count
    rinfo[w, i, R_MIN_DIST] = sensed[i, S_MIN_DIST]


@jit
def _summarise(advance_, w, x, sensed, scratch, acc_in, acc, world, P):
    """Phase D for world ``w``: the running metrics (``acc``) and the world infos."""
    n = x.shape[1]
    for col in range(acc.shape[1]):
        acc[w, col] = acc_in[w, col]
    se = ae = eff = 0.0
    clip_a = clip_v = 0.0
    onsets = 0.0
    d_min = np.inf
    e_max = -np.inf
    n_edges = edge_err = edge_ok = isolated = 0.0
    cx = cy = 0.0
    for i in range(n):
        se += scratch[i, T_SE1] * scratch[i, T_SE1] + scratch[i, T_SE2] * scratch[i, T_SE2]
        ae += scratch[i, T_AE1] * scratch[i, T_AE1] + scratch[i, T_AE2] * scratch[i, T_AE2]
        eff += scratch[i, T_U1] * scratch[i, T_U1] + scratch[i, T_U2] * scratch[i, T_U2]
        clip_a += scratch[i, T_ACT_CLIP]
        clip_v += scratch[i, T_VOLT_CLIP]
        onsets += sensed[i, S_ONSETS]
        d_min = min(d_min, sensed[i, S_MIN_DIST])
        e_max = max(e_max, scratch[i, T_E_DELTA])
        n_edges += sensed[i, S_TRUE]
        edge_err += sensed[i, S_EDGE_ERR]
        edge_ok += sensed[i, S_EDGE_OK]
        if sensed[i, S_TRUE] == 0.0:
            isolated += 1.0
        cx += x[w, i, X]
        cy += x[w, i, Y]
    if advance_:
        acc[w, A_STEPS] += 1.0
        acc[w, A_SQ_SPEED] += se / (2.0 * n)
        acc[w, A_SQ_ANGLE] += ae / (2.0 * n)
        acc[w, A_EFFORT] += eff / n * P[P_PERIOD]
        acc[w, A_CLIP_ACT] += clip_a
        acc[w, A_CLIP_VOLT] += clip_v
    acc[w, A_COLLISIONS] += onsets
    acc[w, A_MIN_DIST] = min(acc[w, A_MIN_DIST], d_min)
    t = acc[w, A_STEPS] * P[P_PERIOD]
    if e_max < P[P_CONV_TOL]:
        if math.isnan(acc[w, A_CONVERGED]):
            acc[w, A_CONVERGED] = t
    else:
        acc[w, A_CONVERGED] = np.nan
    cx /= n
    cy /= n
    rg = 0.0
    for i in range(n):
        dx, dy = x[w, i, X] - cx, x[w, i, Y] - cy
        rg += dx * dx + dy * dy
    steps = max(acc[w, A_STEPS], 1.0)
    delta = P[P_DELTA] if P[P_DELTA] > 0.0 else 1.0
    world[w, W_TIME] = t
    world[w, W_EDGE_ERR] = edge_err / n_edges / delta if n_edges > 0 else np.nan
    world[w, W_EDGE_FRAC] = edge_ok / n_edges if n_edges > 0 else 0.0
    world[w, W_NEIGH] = n_edges / n
    world[w, W_ISOLATED] = isolated
    world[w, W_E_MAX] = e_max
    world[w, W_CONV] = acc[w, A_CONVERGED]
    world[w, W_MIN_DIST] = acc[w, A_MIN_DIST]
    world[w, W_COLLISIONS] = acc[w, A_COLLISIONS]
    world[w, W_RMSE_SPEED] = math.sqrt(acc[w, A_SQ_SPEED] / steps)
    world[w, W_RMSE_ANGLE] = math.sqrt(acc[w, A_SQ_ANGLE] / steps)
    world[w, W_EFFORT] = acc[w, A_EFFORT]
    world[w, W_CLIP_ACT] = acc[w, A_CLIP_ACT]
    world[w, W_CLIP_VOLT] = acc[w, A_CLIP_VOLT]
    world[w, W_RG] = math.sqrt(rg / n)


@jit
def _candidates(x_out, w, use_grid, P, dist):
    """Between phases A and B: the cell grid of world ``w`` or its all-pairs distances."""
    if use_grid:
        return build_grid(x_out, w, P[P_REACH])
    geom, start, items, cpos = no_grid()
    pair_distances(x_out, w, dist)
    return geom, start, items, cpos


@jit
def _world(w, mode, advance_, x_in, coef, act, acc_in, keys, P, I, scale, lo, hi,
           x_out, acc_out, obs, core, rinfo, world, scratch, sensed, near, dist, cand):
    """Phases A-D for world ``w``, serially; ``scratch``, ``sensed``, ``near``, ``cand`` are
    one world's work space (``(N, ...)``, reused from world to world; ``dist`` ``(N, N)``
    for all pairs)."""
    n = x_in.shape[1]
    for i in range(n):
        _act(mode, advance_, w, i, x_in, x_out, coef, act, P, I, scratch)
    use_grid = I[I_GRID] != 0
    geom, start, items, cpos = _candidates(x_out, w, use_grid, P, dist)
    step = int(acc_in[w, A_STEPS]) + (1 if advance_ else 0)
    noisy = I[I_NOISY] != 0
    sp = P[P_SENSING]
    for i in range(n):  # (the same two calls as in run_robots: a shared helper measured 20 % slower)
        n_near = sense_robot(w, i, x_out, x_in, not advance_, use_grid, geom, start, items, cpos, dist, sp,
                             noisy, keys[w], step, sensed, near, I[I_K], cand)
        _control(mode, advance_, w, i, x_out, sensed, near, n_near, P, I, scale, lo, hi, obs, core, rinfo,
                 scratch)
    _summarise(advance_, w, x_out, sensed, scratch, acc_in, acc_out, world, P)


@jit
def _workspace(n, k, use_grid):
    """One world's work space: scratch, sensed rows, K nearest, all-pairs distances."""
    m = 1 if use_grid else n
    return (np.empty((n, SCRATCH_DIM)), np.empty((n, SENSED_DIM)), np.empty((n, max(k, 1), 4)),
            np.empty((m, m)))


@jit
def run_serial(mode, advance_, x_in, coef, act, acc_in, keys, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world):
    """Every world, one after another, on the calling thread."""
    scratch, sensed, near, dist = _workspace(x_in.shape[1], I[I_K], I[I_GRID] != 0)
    cand = np.empty((x_in.shape[1], 4))
    for w in range(x_in.shape[0]):
        _world(w, mode, advance_, x_in, coef, act, acc_in, keys, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world, scratch, sensed, near, dist, cand)


@pjit
def run_worlds(mode, advance_, x_in, coef, act, acc_in, keys, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world, n_chunks):
    """Worlds in parallel threads (many small worlds): ``n_chunks`` contiguous blocks of
    worlds, each with its own work space."""
    E = x_in.shape[0]
    for c in prange(n_chunks):
        scratch, sensed, near, dist = _workspace(x_in.shape[1], I[I_K], I[I_GRID] != 0)
        cand = np.empty((x_in.shape[1], 4))
        for w in range(c * E // n_chunks, (c + 1) * E // n_chunks):
            _world(w, mode, advance_, x_in, coef, act, acc_in, keys, P, I, scale, lo, hi,
                   x_out, acc_out, obs, core, rinfo, world, scratch, sensed, near, dist, cand)


@pjit
def run_robots(mode, advance_, x_in, coef, act, acc_in, keys, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world, n_chunks):
    """Robots of each world in parallel threads (few large worlds): the phases of
    :func:`_world` on ``n_chunks`` contiguous blocks of robots, with the grid built
    serially between them."""
    n = x_in.shape[1]
    use_grid = I[I_GRID] != 0
    noisy = I[I_NOISY] != 0
    sp = P[P_SENSING]
    scratch, sensed, near, dist = _workspace(n, I[I_K], use_grid)
    cand = np.empty((n_chunks, n, 4))
    for w in range(x_in.shape[0]):
        for i in prange(n):
            _act(mode, advance_, w, i, x_in, x_out, coef, act, P, I, scratch)
        geom, start, items, cpos = _candidates(x_out, w, use_grid, P, dist)
        step = int(acc_in[w, A_STEPS]) + (1 if advance_ else 0)
        key = keys[w]
        for c in prange(n_chunks):
            for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
                n_near = sense_robot(w, i, x_out, x_in, not advance_, use_grid, geom, start, items, cpos,
                                     dist, sp, noisy, key, step, sensed, near, I[I_K], cand[c])
                _control(mode, advance_, w, i, x_out, sensed, near, n_near, P, I, scale, lo, hi, obs, core,
                         rinfo, scratch)
        _summarise(advance_, w, x_out, sensed, scratch, acc_in, acc_out, world, P)
