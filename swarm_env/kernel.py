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

from ._jit import borrowed, jit, pjit, prange
from .contact import (
    CONTACT_TOL,
    RESTITUTION_SPEED,
    SETTLED,
    SLIP_TOL,
    body_velocity,
    finish,
    grip_forces,
    grip_holds,
    pair_push,
    pair_row,
    slip_free,
    slipping,
    wall_row,
    wheels,
)
from .controllers import (
    advance,
    dpd,
    goal_term,
    leader_command,
    leader_term,
    lyapunov,
    obstacle_term,
    pd,
    polar,
    shape,
)
from .dynamics import (
    BETA,
    C_A4,
    C_B,
    C_F,
    C_GRIP,
    C_IC,
    C_INV11,
    C_INV12,
    C_IW,
    C_MASS,
    C_MD,
    C_UPV,
    GRIP,
    OM,
    Q1,
    Q2,
    QD1,
    QD2,
    RB,
    ROLE,
    ROLE_ABSENT,
    ROLE_ACTIVE,
    ROLE_LEADER,
    ROLE_STOPPED,
    RV,
    STATE_DIM,
    UB,
    UV,
    W1,
    W2,
    WD1,
    WD2,
    U,
    V,
    X,
    Y,
    rk4_robot,
    rk4_step,
    voltage_limit,
    wheel_acc_of,
    wheel_drive,
)
from .rewards import goal_reward, leader_reward, torque_terms, velocity_terms
from .sensing import (
    S_CONTACTS,
    S_COUNT,
    S_EDGE_ERR,
    S_EDGE_OK,
    S_EX,
    S_EY,
    S_MIN_DIST,
    S_ONSETS,
    S_OVERFLOW,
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
 P_DROP, P_BAND, P_CAND, P_K_DP, P_K_DD, P_LAM, P_V_MAX, P_WS_MAX, P_ACC_MAX, P_EPS_P, P_BD_MAX, P_K_P,
 P_K_D, P_ET_MAX, P_CONV_TOL, P_W_SPEED, P_SPEED_SCALE, P_W_ANGLE, P_ANGLE_SCALE, P_W_EFFORT, P_W_FORM,
 P_W_COLL, P_W_ISO, P_W_ACT, P_EPS_EXIT, P_BACC_MAX, P_RADIUS, P_SLOP, P_W_SLIP, P_FORM_POW,
 P_LEAD_A, P_LEAD_OM, P_LEAD_KX, P_LEAD_KY, P_LEAD_KTH, P_LEAD_GAIN, P_GOAL_X, P_GOAL_Y, P_GOAL_R,
 P_GOAL_GAIN, P_GOAL_SAT, P_OBS_RANGE, P_OBS_GAIN, P_OBS_SWIRL, P_GOAL_HOLD, P_W_LEADER, P_W_GOAL,
 P_W_OBSTACLE, P_REST, P_SHELL_MU, P_W_EDGES) = range(63)
P_DIM = 63
P_SENSING = slice(P_DELTA, P_CAND + 1)  # the sensing vector ``sp`` of swarm_env.sensing
# int parameters I
(I_SUBSTEPS, I_K, I_GRID, I_NOISY, I_O_ET, I_O_W, I_O_WD, I_O_CMD, I_O_EV, I_O_PSI, I_O_NB,
 I_O_MASK, I_OBS_DIM, I_INFO, I_CONTACTS, I_ITERS, I_PITERS, I_NAV, I_PATH, I_KO, I_O_LEAD, I_O_GOAL,
 I_O_OBS, I_O_OMASK, I_RESIDUAL) = range(25)
I_DIM = 25
#: what a scenario adds (I_NAV): nothing, a leader (robot 0), a goal with obstacles
NAV_LATTICE, NAV_LEADER, NAV_GOAL = 0, 1, 2

# per-robot info columns (robot); the infos of the environments lead, up to the reward terms
ROBOT_COLUMNS = (
    "e_delta", "psi", "lyapunov", "n_neighbours", "contacts", "v_a", "beta_dot", "speed_error",
    "action_clipped", "voltage_clipped", "slip", "slip_speed", "contact_force", "overlap",
    "reward", "reward_0", "reward_1", "reward_2", "reward_3", "reward_4", "sensed", "min_distance", "u_1",
    "u_2",
)
(R_E_DELTA, R_PSI, R_LYAP, R_N_NEIGH, R_CONTACTS, R_V_A, R_BETA_DOT, R_SPEED_ERR, R_ACT_CLIP,
 R_VOLT_CLIP, R_SLIP, R_SLIP_SPEED, R_FORCE, R_OVERLAP, R_REWARD, R_T0, R_T1, R_T2, R_T3, R_T4, R_SENSED,
 R_MIN_DIST, R_U1, R_U2) = range(24)
ROBOT_DIM = 24

# running metrics of a world (acc), part of the state
ACC_COLUMNS = ("steps", "sq_speed", "sq_angle", "effort", "collisions", "min_distance",
               "clipped_actions", "clipped_voltage", "converged_at", "overlap_max", "contact_time",
               "contact_force_max", "slip_time", "slip_speed_max", "candidates_dropped",
               "leader_distance_sum", "arrived_at", "obstacle_contacts", "obstacle_clearance_min",
               "leader_distance_steps")
(A_STEPS, A_SQ_SPEED, A_SQ_ANGLE, A_EFFORT, A_COLLISIONS, A_MIN_DIST, A_CLIP_ACT, A_CLIP_VOLT,
 A_CONVERGED, A_OVERLAP, A_CTIME, A_FORCE, A_SLIP, A_SLIP_SPEED, A_DROPPED, A_LEAD_SUM, A_ARRIVED,
 A_OBS_CONTACTS, A_CLEARANCE, A_LEAD_STEPS) = range(20)
ACC_DIM = 20
#: the share of robots in the goal region at which the swarm has arrived
ARRIVED_FRACTION = 0.9

# world info columns (world)
WORLD_COLUMNS = (
    "time", "edge_error_mean", "edge_fraction_within_10pct", "neighbours_mean", "isolated_robots",
    "e_delta_max", "convergence_time", "min_distance", "collisions", "tracking_rmse_speed",
    "tracking_rmse_angle", "effort", "clipped_actions", "clipped_voltage", "radius_of_gyration",
    "in_contact", "overlap_max", "contact_time", "contact_force_max", "slip_fraction", "slip_speed_max",
    "pushing", "candidates_dropped", "robots_active", "leader_distance", "leader_distance_mean",
    "robots_lost",     "goal_reached_fraction", "arrival_time", "obstacle_contacts", "obstacle_clearance_min",
)
(W_TIME, W_EDGE_ERR, W_EDGE_FRAC, W_NEIGH, W_ISOLATED, W_E_MAX, W_CONV, W_MIN_DIST, W_COLLISIONS,
 W_RMSE_SPEED, W_RMSE_ANGLE, W_EFFORT, W_CLIP_ACT, W_CLIP_VOLT, W_RG, W_IN_CONTACT, W_OVERLAP, W_CTIME,
 W_FORCE, W_SLIP_FRAC, W_SLIP_SPEED, W_PUSHING, W_DROPPED, W_ACTIVE, W_LEAD_D, W_LEAD_MEAN, W_LOST,
 W_GOAL_FRAC, W_ARRIVAL, W_OBS_CONTACTS, W_CLEARANCE) = range(31)
WORLD_DIM = 31

# the per-robot outputs written every period (core)
C_REWARD, C_E_DELTA, C_PSI = range(3)
CORE_DIM = 3

# per-robot scratch of one world (work space, never returned)
(T_ASQ, T_ACT_CLIP, T_VOLT_CLIP, T_U1, T_U2, T_E_DELTA, T_COUPLED, T_SLIP, T_SLIP_SPEED, T_FORCE,
 T_OVERLAP, T_CTIME, T_SE1, T_SE2, T_AE1, T_AE2, T_CLEAR, T_OBS_ONSET) = range(18)
SCRATCH_DIM = 18

# the coupled solve's per-robot rows (body) and per-pair rows (pairs), swarm_env.contact
(B_VX, B_VY, B_OM, B_W1, B_W2, B_VX0, B_VY0, B_OM0, B_W10, B_W20, B_CE, B_SE, B_INVM, B_INVI, B_DC,
 B_IWINV, B_CONE, B_A1, B_A2, B_LAT, B_C1, B_C2, B_DIRTY, B_ROOT, B_EB, B_EA) = range(26)
BODY_DIM = 26
(PR_I, PR_J, PR_NX, PR_NY, PR_T, PR_K, PR_LAM, PR_TAN, PR_KT, PR_AI, PR_AJ) = range(11)
PAIR_DIM = 11
#: the impulses a solve leaves for the next period (``SwarmState.lam``), per candidate slot:
#: the index of the other body (−1 ends the list), the normal and the tangential impulse
(L_J, L_N, L_T) = range(3)
LAM_DIM = 3
#: static bodies (geo rows): a disc (centre, radius) or a wall segment (two end points)
GEO_DISC, GEO_WALL = 0, 1
GEO_DIM = 5


@jit
def _clip1(v):
    """Clip to [-1, 1]; returns (value, whether it was clipped)."""
    if v > 1.0:
        return 1.0, True
    if v < -1.0:
        return -1.0, True
    return v, False


@jit(inline="always")
def _act(mode, advance_, w, i, x_in, x, coef, act, P, I, scratch):
    """Phase A for robot ``i`` of world ``w``: the input stage and the voltage limit, then,
    for a robot with no contact candidate, its substeps (:func:`_lone`); a robot with one
    (``scratch[i, T_COUPLED]``) is integrated with its world in :func:`_coupled`.

    Straight-line code on locals: the robot's state is read once and written once (every
    array may alias every other for the compiler, and branches that leave variables
    undefined on some paths cost numba more than the arithmetic)."""
    role = x_in[w, i, ROLE]
    # a reset (nothing moves, nothing was applied), or a robot absent from this episode
    if not advance_ or role == ROLE_ABSENT:
        for col in range(STATE_DIM):
            x[w, i, col] = x_in[w, i, col]
        for col in range(SCRATCH_DIM):
            if col != T_COUPLED:
                scratch[i, col] = 0.0
        return
    x[w, i, ROLE] = role
    x[w, i, RV], x[w, i, RB] = x_in[w, i, RV], x_in[w, i, RB]
    # the leader and a stopped robot take no action: the leader tracks its own command
    m = mode if role == ROLE_ACTIVE else MODE_REFERENCE
    px, py, beta, q1, q2, w1, w2 = (x_in[w, i, X], x_in[w, i, Y], x_in[w, i, BETA], x_in[w, i, Q1],
                                    x_in[w, i, Q2], x_in[w, i, W1], x_in[w, i, W2])
    qd1, qd2, wd1, wd2, uv, ub = (x_in[w, i, QD1], x_in[w, i, QD2], x_in[w, i, WD1], x_in[w, i, WD2],
                                  x_in[w, i, UV], x_in[w, i, UB])
    r, l = P[P_R], P[P_L]
    u_max = coef[w, i, C_UPV] * P[P_V_MAX_VOLT]
    if m != MODE_REFERENCE:  # (the reference mode passes no action array of full shape)
        a1, c1 = _clip1(act[w, i, 0])
        a2, c2 = _clip1(act[w, i, 1])
    else:
        a1, c1, a2, c2 = 0.0, False, 0.0, False
    residual = I[I_RESIDUAL] != 0
    if role == ROLE_STOPPED:  # motors off: the back-emf brakes the wheels
        u1, u2 = 0.0, 0.0
    elif m == MODE_TORQUE:
        u1, u2 = a1 * u_max, a2 * u_max  # V = a V_max, u = K_M / (r_k R) V (26)
        if residual:  # the PD (27) plus the action
            p1, p2 = pd(qd1 - q1, qd2 - q2, w1, w2, P[P_K_P], P[P_K_D])
            u1, u2 = u1 + p1, u2 + p2
    else:
        if m == MODE_VELOCITY:
            c_v, c_b = a1 * P[P_V_MAX], a2 * P[P_BD_MAX]
            if residual:  # the DPD's command for this period plus the action
                c_v, c_b = c_v + x_in[w, i, RV], c_b + x_in[w, i, RB]
            uv, ub = shape(c_v, c_b, uv, ub, P[P_V_MAX], P[P_ACC_MAX],
                           P[P_BACC_MAX], P[P_PERIOD], P[P_WS_MAX], r, l)
            qd1, qd2, wd1, wd2 = advance(qd1, qd2, q1, q2, uv, ub, r, l, P[P_PERIOD], P[P_ET_MAX])
        u1, u2 = pd(qd1 - q1, qd2 - q2, w1, w2, P[P_K_P], P[P_K_D])
    v1, v2, volt_clipped = voltage_limit(u1, u2, u_max)
    x[w, i, QD1], x[w, i, QD2], x[w, i, WD1], x[w, i, WD2] = qd1, qd2, wd1, wd2
    x[w, i, UV], x[w, i, UB] = uv, ub
    scratch[i, T_ASQ] = a1 * a1 + a2 * a2
    scratch[i, T_ACT_CLIP] = 1.0 if (c1 or c2) else 0.0
    scratch[i, T_VOLT_CLIP] = 1.0 if volt_clipped else 0.0
    scratch[i, T_U1], scratch[i, T_U2] = v1, v2
    scratch[i, T_SLIP] = scratch[i, T_SLIP_SPEED] = scratch[i, T_FORCE] = 0.0
    scratch[i, T_OVERLAP] = scratch[i, T_CTIME] = 0.0
    if scratch[i, T_COUPLED] != 0.0:  # integrated with its world in _coupled
        x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2] = px, py, beta, q1, q2
        x[w, i, W1], x[w, i, W2] = w1, w2
        x[w, i, U], x[w, i, V], x[w, i, OM], x[w, i, GRIP] = (x_in[w, i, U], x_in[w, i, V], x_in[w, i, OM],
                                                              x_in[w, i, GRIP])
        return
    _lone(w, i, x_in, x, coef, P, I, scratch, px, py, beta, q1, q2, w1, w2, v1, v2)


@jit(inline="always")
def _lone(w, i, x_in, x, coef, P, I, scratch, px, py, beta, q1, q2, w1, w2, u1, u2):
    """The substeps of a robot that touches nothing this period, on locals.

    Perfect grip (no traction limit) and a gripping robot: RK4 of eq. (26) over the
    period, the paper's model. Otherwise per substep: if the wheels grip and the forces
    the step needs fit the friction discs, one RK4 step; else a slip step
    (:func:`swarm_env.contact.slip_free`, then both wheels' friction solved exactly by
    :func:`swarm_env.contact.wheels`)."""
    r, l, eps_f, h = P[P_R], P[P_L], P[P_EPS_F], P[P_DT]
    a4, b, f, i11, i12 = coef[w, i, C_A4], coef[w, i, C_B], coef[w, i, C_F], coef[w, i, C_INV11], coef[w, i,
                                                                                                       C_INV12]
    grip_lim = coef[w, i, C_GRIP]
    grip = x_in[w, i, GRIP]
    n_sub = I[I_SUBSTEPS]
    if grip != 0.0 and grip_lim == np.inf:  # the paper's model
        px, py, beta, q1, q2, w1, w2 = rk4_robot(px, py, beta, q1, q2, w1, w2, u1, u2, a4, b, f, i11, i12,
                                                 r, l, eps_f, h, n_sub)
        uu, vv, om = 0.5 * r * (w1 + w2), 0.0, r / (2.0 * l) * (w1 - w2)
    else:
        mass, md, iw = coef[w, i, C_MASS], coef[w, i, C_MD], coef[w, i, C_IW]
        dc = md / mass
        invm, invi, iwinv = 1.0 / mass, 1.0 / coef[w, i, C_IC], 1.0 / (iw + h * b)
        cone = grip_lim * h
        uu, vv, om = x_in[w, i, U], x_in[w, i, V], x_in[w, i, OM]
        cb, sb = math.cos(beta), math.sin(beta)
        n_slip = 0.0
        v_slip = 0.0
        for _ in range(n_sub):
            if grip != 0.0:
                d1, d2 = wheel_drive(w1, w2, u1, u2, b, f, eps_f)
                a11, a12 = wheel_acc_of(d1, d2, w1, w2, a4, i11, i12)
                f1, f2, g = grip_forces(w1, w2, a11, a12, d1, d2, iw, mass, md, r, l)
                if grip_holds(f1, f2, g, grip_lim):
                    px, py, beta, cb, sb, q1, q2, w1, w2 = rk4_step(
                        px, py, beta, cb, sb, q1, q2, w1, w2, a11, a12, u1, u2, a4, b, f, i11, i12, r, l,
                        eps_f, h)
                    uu, vv, om = 0.5 * r * (w1 + w2), 0.0, r / (2.0 * l) * (w1 - w2)
                    continue
            px, py, beta, ce, se, q1, q2, vx, vy, om, w1, w2 = slip_free(
                px, py, beta, cb, sb, q1, q2, w1, w2, uu, vv, om, u1, u2, b, f, iw, dc, eps_f, h)
            vx0, vy0, om0, w10, w20 = vx, vy, om, w1, w2
            vx, vy, om, w1, w2, _a1, _a2, _b, k1, k2 = wheels(
                vx, vy, om, w1, w2, ce, se, invm, invi, dc, iwinv, r, l, 0.0, 0.0, 0.0, cone)
            s1, s2, stuck = slipping(vx, vy, om, w1, w2, ce, se, dc, r, l, k1, k2)
            n_slip += (1.0 if s1 > SLIP_TOL else 0.0) + (1.0 if s2 > SLIP_TOL else 0.0)
            v_slip = max(v_slip, max(s1, s2))
            px, py, beta, cb, sb, q1, q2, w1, w2, uu, vv, om = finish(
                px, py, beta, q1, q2, vx, vy, om, w1, w2, vx0, vy0, om0, w10, w20, ce, se, dc, stuck, r, l, h)
            grip = 1.0 if stuck else 0.0
        scratch[i, T_SLIP] = n_slip
        scratch[i, T_SLIP_SPEED] = v_slip
    x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2] = px, py, beta, q1, q2
    x[w, i, W1], x[w, i, W2] = w1, w2
    x[w, i, U], x[w, i, V], x[w, i, OM], x[w, i, GRIP] = uu, vv, om, grip


@jit
def _mark(w, advance_, nbr, lam_out, I, scratch):
    """Which robots of world ``w`` have a contact candidate this period (``T_COUPLED``);
    returns whether any has (never at a reset or with contacts off). Every robot's list of
    impulses for the next period (``lam_out``) starts empty; :func:`_coupled` fills those
    of its pairs."""
    n = nbr.shape[1]
    for i in range(n):
        scratch[i, T_COUPLED] = 0.0
        lam_out[w, i, 0, L_J] = -1.0
    if not advance_ or I[I_CONTACTS] == 0:
        return False
    any_pair = False
    for i in range(n):
        cnt = nbr[w, i, 0]
        if cnt > 0:
            any_pair = True
            scratch[i, T_COUPLED] = 1.0
            for c in range(cnt):
                j = nbr[w, i, 1 + c]
                if j < n:
                    scratch[j, T_COUPLED] = 1.0
    return any_pair


@jit
def _free(w, i, x, coef, P, body, h, u1, u2):
    """The free step of coupled robot ``i`` (one substep): RK4 of eq. (26) if its wheels
    grip and can keep gripping, with the traction impulses of that step as the solver's
    starting point; else :func:`swarm_env.contact.slip_free`. Fills ``body[i]``."""
    r, l, eps_f = P[P_R], P[P_L], P[P_EPS_F]
    px, py, beta, q1, q2, w1, w2 = (x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2],
                                    x[w, i, W1], x[w, i, W2])
    a4, b, f, i11, i12 = coef[w, i, C_A4], coef[w, i, C_B], coef[w, i, C_F], coef[w, i, C_INV11], coef[w, i,
                                                                                                       C_INV12]
    mass, md, iw, grip_lim = coef[w, i, C_MASS], coef[w, i, C_MD], coef[w, i, C_IW], coef[w, i, C_GRIP]
    dc = md / mass
    a1 = a2 = lat = 0.0
    gripped = False
    if x[w, i, GRIP] != 0.0:
        d1, d2 = wheel_drive(w1, w2, u1, u2, b, f, eps_f)
        a11, a12 = wheel_acc_of(d1, d2, w1, w2, a4, i11, i12)
        f1, f2, g = grip_forces(w1, w2, a11, a12, d1, d2, iw, mass, md, r, l)
        if grip_holds(f1, f2, g, grip_lim):
            gripped = True
            cb, sb = math.cos(beta), math.sin(beta)
            px, py, beta, cb, sb, q1, q2, w1, w2 = rk4_step(px, py, beta, cb, sb, q1, q2, w1, w2, a11, a12,
                                                            u1, u2, a4, b, f, i11, i12, r, l, eps_f, h)
            a1, a2, lat = f1 * h, f2 * h, g * h
            om = r / (2.0 * l) * (w1 - w2)
            vx, vy = body_velocity(0.5 * r * (w1 + w2), 0.0, om, cb, sb, dc)
            ce, se = cb, sb
    if not gripped:
        px, py, beta, ce, se, q1, q2, vx, vy, om, w1, w2 = slip_free(
            px, py, beta, math.cos(beta), math.sin(beta), q1, q2, w1, w2, x[w, i, U], x[w, i, V], x[w, i, OM],
            u1, u2, b, f, iw, dc, eps_f, h)
    x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2] = px, py, beta, q1, q2
    body[i, B_VX], body[i, B_VY], body[i, B_OM], body[i, B_W1], body[i, B_W2] = vx, vy, om, w1, w2
    body[i, B_VX0], body[i, B_VY0], body[i, B_OM0], body[i, B_W10], body[i, B_W20] = vx, vy, om, w1, w2
    body[i, B_CE], body[i, B_SE] = ce, se
    body[i, B_INVM], body[i, B_INVI], body[i, B_DC] = 1.0 / mass, 1.0 / coef[w, i, C_IC], dc
    body[i, B_IWINV] = 1.0 / (iw + h * b)
    body[i, B_CONE] = grip_lim * h
    body[i, B_A1], body[i, B_A2], body[i, B_LAT] = a1, a2, lat
    # a gripping step's impulses already solve the wheels' block (zero slip, inside the
    # discs): it needs solving again only once a contact changes the robot's velocity
    body[i, B_C1] = body[i, B_C2] = 0.0
    body[i, B_DIRTY] = 0.0 if gripped else 1.0


@jit
def _other(w, j, n, x, geo, px, py, radius):
    """Body ``j`` of a contact candidate seen from a robot at ``(px, py)``: the unit normal,
    the gap and whether it is static (``j ≥ n``: ``geo[w, j − n]``, a disc or a wall)."""
    if j < n:
        nx, ny, gap = pair_row(x[w, j, X] - px, x[w, j, Y] - py, 2.0 * radius)
        return nx, ny, gap
    g = j - n
    if geo[w, g, 0] == GEO_DISC:
        return pair_row(geo[w, g, 1] - px, geo[w, g, 2] - py, radius + geo[w, g, 3])
    return wall_row(px, py, geo[w, g, 1], geo[w, g, 2], geo[w, g, 3], geo[w, g, 4], radius)


@jit
def _va_n(body, i, nx, ny):
    """Velocity of robot ``i``'s point A along ``(nx, ny)`` (the normal speed of its disc)."""
    ce, se, dc, om = body[i, B_CE], body[i, B_SE], body[i, B_DC], body[i, B_OM]
    return (body[i, B_VX] + om * dc * se) * nx + (body[i, B_VY] - om * dc * ce) * ny


@jit
def _rows_velocity(body, p, pairs, n):
    """The relative velocities of pair ``p``: normal (of the points A, along the line of
    centres ``n``) and tangential (of the contact points, along ``t = (−n_y, n_x)``), body
    ``j`` relative to robot ``i`` (a static ``j`` is at rest) [m/s]."""
    i, j = int(pairs[p, PR_I]), int(pairs[p, PR_J])
    nx, ny = pairs[p, PR_NX], pairs[p, PR_NY]
    vn = -_va_n(body, i, nx, ny)
    vt = -(-body[i, B_VX] * ny + body[i, B_VY] * nx + body[i, B_OM] * pairs[p, PR_AI])
    if j < n:
        vn += _va_n(body, j, nx, ny)
        vt += -body[j, B_VX] * ny + body[j, B_VY] * nx + body[j, B_OM] * pairs[p, PR_AJ]
    return vn, vt


@jit
def _push(body, p, pairs, n, dn, dt):
    """Apply the impulse changes of pair ``p``: ``dn`` along the normal through the points A
    and ``dt`` along the tangent at the contact point, ``+`` on body ``j``, ``−`` on robot
    ``i`` (equal and opposite) [N·s]."""
    i, j = int(pairs[p, PR_I]), int(pairs[p, PR_J])
    nx, ny = pairs[p, PR_NX], pairs[p, PR_NY]
    fx, fy = dn * nx - dt * ny, dn * ny + dt * nx
    ni = -body[i, B_SE] * nx + body[i, B_CE] * ny
    body[i, B_VX] -= fx * body[i, B_INVM]
    body[i, B_VY] -= fy * body[i, B_INVM]
    body[i, B_OM] += (dn * body[i, B_DC] * ni - dt * pairs[p, PR_AI]) * body[i, B_INVI]
    body[i, B_DIRTY] = 1.0
    if j < n:
        nj = -body[j, B_SE] * nx + body[j, B_CE] * ny
        body[j, B_VX] += fx * body[j, B_INVM]
        body[j, B_VY] += fy * body[j, B_INVM]
        body[j, B_OM] += (-dn * body[j, B_DC] * nj + dt * pairs[p, PR_AJ]) * body[j, B_INVI]
        body[j, B_DIRTY] = 1.0


@jit
def _root(body, i):
    """The representative of robot ``i``'s cluster (union-find on ``B_ROOT``, path halving)."""
    while int(body[i, B_ROOT]) != i:
        parent = int(body[i, B_ROOT])
        body[i, B_ROOT] = body[parent, B_ROOT]
        i = parent
    return i


@jit
def _warm_start(body, pairs, n_pairs, members, n_mem, n):
    """Apply the impulses carried from the last physics step (Box2D's warm start), scaled
    per cluster (robots joined by carried impulses) by the ``α ∈ [0, 1]`` that minimises
    the cluster's kinetic energy along them when the whole of them would add energy (a
    cluster that has begun to separate): with ``Δv`` the velocity change,
    ``E(α) = E0 + α b + ½ α² a`` and ``α = −b/a``. So the warm start never adds energy, and
    no cluster's scale depends on bodies it does not touch."""
    for m in range(n_mem):
        i = members[m]
        body[i, B_ROOT] = i
        body[i, B_EB] = body[i, B_EA] = 0.0
    for p in range(n_pairs):
        if pairs[p, PR_LAM] == 0.0 and pairs[p, PR_TAN] == 0.0:
            continue
        _push(body, p, pairs, n, pairs[p, PR_LAM], pairs[p, PR_TAN])
        j = int(pairs[p, PR_J])
        if j < n:
            ri, rj = _root(body, int(pairs[p, PR_I])), _root(body, j)
            if ri != rj:  # (the smaller index represents the cluster)
                body[max(ri, rj), B_ROOT] = min(ri, rj)
    for m in range(n_mem):
        i = members[m]
        dvx, dvy = body[i, B_VX] - body[i, B_VX0], body[i, B_VY] - body[i, B_VY0]
        dom = body[i, B_OM] - body[i, B_OM0]
        mass, ic = 1.0 / body[i, B_INVM], 1.0 / body[i, B_INVI]
        r = _root(body, i)
        body[r, B_EB] += mass * (body[i, B_VX0] * dvx + body[i, B_VY0] * dvy) + ic * body[i, B_OM0] * dom
        body[r, B_EA] += mass * (dvx * dvx + dvy * dvy) + ic * dom * dom
    for m in range(n_mem):  # each cluster's scale, kept in B_EB of its representative
        i = members[m]
        if int(body[i, B_ROOT]) == i:
            b, a = body[i, B_EB], body[i, B_EA]
            body[i, B_EB] = max(min(-b / a, 1.0), 0.0) if a > 0.0 and b + 0.5 * a > 0.0 else 1.0
    for m in range(n_mem):
        i = members[m]
        alpha = body[_root(body, i), B_EB]
        if alpha < 1.0:
            body[i, B_VX] = body[i, B_VX0] + alpha * (body[i, B_VX] - body[i, B_VX0])
            body[i, B_VY] = body[i, B_VY0] + alpha * (body[i, B_VY] - body[i, B_VY0])
            body[i, B_OM] = body[i, B_OM0] + alpha * (body[i, B_OM] - body[i, B_OM0])
    for p in range(n_pairs):
        alpha = body[_root(body, int(pairs[p, PR_I])), B_EB]
        if alpha < 1.0:
            pairs[p, PR_LAM] *= alpha
            pairs[p, PR_TAN] *= alpha


@jit
def _coupled(w, x, coef, nbr, lam_in, lam_out, geo, P, I, scratch, body, pairs, members):
    """The robots of world ``w`` with contact candidates, substep by substep, serially:
    free steps (:func:`_free`), the impulse solve (wheel blocks and contact rows,
    ``I_ITERS`` sweeps, warm started from the impulses of the last physics step:
    ``lam_in`` for the first substep, matched to this period's pairs by index), the pose
    update, the position pass (``I_PITERS`` sweeps) and the contact metrics of each
    substep (swarm_env.contact). The last substep's impulses go to ``lam_out``.
    ``members`` is room for the robots' indices (a large world has few of them)."""
    n = x.shape[1]
    slots = lam_in.shape[2]
    h, r, l, radius, slop = P[P_DT], P[P_R], P[P_L], P[P_RADIUS], P[P_SLOP]
    e_rest, mu_s = P[P_REST], P[P_SHELL_MU]
    touch = 2.0 * radius * CONTACT_TOL
    n_pairs = 0
    n_mem = 0
    for i in range(n):
        if scratch[i, T_COUPLED] != 0.0:
            members[n_mem] = i
            n_mem += 1
        q = 0  # the last period's pairs of robot i, in index order as this period's
        for c in range(nbr[w, i, 0]):
            j = nbr[w, i, 1 + c]
            while q < slots and 0.0 <= lam_in[w, i, q, L_J] < j:
                q += 1
            ln = lt = 0.0
            if q < slots and lam_in[w, i, q, L_J] == j:
                ln, lt = lam_in[w, i, q, L_N], lam_in[w, i, q, L_T]
            pairs[n_pairs, PR_I] = i
            pairs[n_pairs, PR_J] = j
            pairs[n_pairs, PR_LAM] = ln
            pairs[n_pairs, PR_TAN] = lt
            n_pairs += 1
    for _s in range(I[I_SUBSTEPS]):
        for m in range(n_mem):
            i = members[m]
            _free(w, i, x, coef, P, body, h, scratch[i, T_U1], scratch[i, T_U2])
        # contact rows at the positions after the free steps
        for p in range(n_pairs):
            i, j = int(pairs[p, PR_I]), int(pairs[p, PR_J])
            nx, ny, gap = _other(w, j, n, x, geo, x[w, i, X], x[w, i, Y], radius)
            pairs[p, PR_NX], pairs[p, PR_NY] = nx, ny
            # the contact point's lever arm about C along the tangent: (p − C)·n
            ai = radius - body[i, B_DC] * (body[i, B_CE] * nx + body[i, B_SE] * ny)
            ni = -body[i, B_SE] * nx + body[i, B_CE] * ny
            k = body[i, B_INVM] + body[i, B_DC] * body[i, B_DC] * ni * ni * body[i, B_INVI]
            kt = body[i, B_INVM] + ai * ai * body[i, B_INVI]
            aj = 0.0
            if j < n:
                aj = -radius - body[j, B_DC] * (body[j, B_CE] * nx + body[j, B_SE] * ny)
                nj = -body[j, B_SE] * nx + body[j, B_CE] * ny
                k += body[j, B_INVM] + body[j, B_DC] * body[j, B_DC] * nj * nj * body[j, B_INVI]
                kt += body[j, B_INVM] + aj * aj * body[j, B_INVI]
            pairs[p, PR_AI], pairs[p, PR_AJ] = ai, aj
            vn, _vt = _rows_velocity(body, p, pairs, n)
            target = min(0.0, vn - gap / h)
            # a pair that touched at the step's start (the speculative target of the last step
            # ends an approach touching) and closes fast bounces: Newton's restitution
            if gap - h * vn <= slop and vn < -RESTITUTION_SPEED:
                target = max(target, -e_rest * vn)
            pairs[p, PR_T] = target
            pairs[p, PR_K] = 1.0 / k
            pairs[p, PR_KT] = 1.0 / kt
        _warm_start(body, pairs, n_pairs, members, n_mem, n)
        for _it in range(I[I_ITERS]):
            change = 0.0  # the largest impulse change of the sweep, and the largest impulse [N·s]
            largest = 0.0
            for m in range(n_mem):
                i = members[m]
                p1, p2, p3 = body[i, B_A1], body[i, B_A2], body[i, B_LAT]
                if body[i, B_DIRTY] == 0.0:  # nothing changed its velocity since its last solve
                    largest = max(largest, abs(p1), abs(p2), abs(p3))
                    continue
                body[i, B_DIRTY] = 0.0
                vx, vy, om, w1, w2, a1, a2, lat, k1, k2 = wheels(
                    body[i, B_VX], body[i, B_VY], body[i, B_OM], body[i, B_W1], body[i, B_W2], body[i, B_CE],
                    body[i, B_SE], body[i, B_INVM], body[i, B_INVI], body[i, B_DC], body[i, B_IWINV], r, l,
                    p1, p2, p3, body[i, B_CONE])
                body[i, B_VX], body[i, B_VY], body[i, B_OM], body[i, B_W1], body[i, B_W2] = vx, vy, om, w1, w2
                body[i, B_A1], body[i, B_A2], body[i, B_LAT] = a1, a2, lat
                body[i, B_C1] = 1.0 if k1 else 0.0
                body[i, B_C2] = 1.0 if k2 else 0.0
                change = max(change, abs(a1 - p1), abs(a2 - p2), abs(lat - p3))
                largest = max(largest, abs(a1), abs(a2), abs(lat))
            for p in range(n_pairs):
                lam, tan = pairs[p, PR_LAM], pairs[p, PR_TAN]
                vn, vt = _rows_velocity(body, p, pairs, n)
                # the shell's friction, within μ_s times the normal impulse so far, then the normal
                bound = mu_s * lam
                new_t = min(max(tan - vt * pairs[p, PR_KT], -bound), bound)
                dt = new_t - tan
                if dt != 0.0:
                    _push(body, p, pairs, n, 0.0, dt)
                    pairs[p, PR_TAN] = new_t
                    change = max(change, abs(dt))
                    largest = max(largest, abs(new_t))
                    vn, vt = _rows_velocity(body, p, pairs, n)
                new = max(lam + (pairs[p, PR_T] - vn) * pairs[p, PR_K], 0.0)
                d = new - lam
                if d == 0.0:
                    continue
                change = max(change, abs(d))
                largest = max(largest, new)
                pairs[p, PR_LAM] = new
                _push(body, p, pairs, n, d, 0.0)  # -d n on robot i at A_i, +d n on body j at A_j
            if change <= SETTLED * largest:
                break
        # the pose moves by h Δv; back to the robot-frame state
        for m in range(n_mem):
            i = members[m]
            vx, vy, om, w1, w2 = body[i, B_VX], body[i, B_VY], body[i, B_OM], body[i, B_W1], body[i, B_W2]
            ce, se, dc = body[i, B_CE], body[i, B_SE], body[i, B_DC]
            s1, s2, stuck = slipping(vx, vy, om, w1, w2, ce, se, dc, r, l, body[i, B_C1] != 0.0,
                                     body[i, B_C2] != 0.0)
            scratch[i, T_SLIP] += (1.0 if s1 > SLIP_TOL else 0.0) + (1.0 if s2 > SLIP_TOL else 0.0)
            scratch[i, T_SLIP_SPEED] = max(scratch[i, T_SLIP_SPEED], max(s1, s2))
            px, py, beta, _c, _s, q1, q2, w1, w2, uu, vv, om = finish(
                x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2], vx, vy, om, w1, w2,
                body[i, B_VX0], body[i, B_VY0], body[i, B_OM0], body[i, B_W10], body[i, B_W20], ce, se, dc,
                stuck, r, l, h)
            x[w, i, X], x[w, i, Y], x[w, i, BETA], x[w, i, Q1], x[w, i, Q2] = px, py, beta, q1, q2
            x[w, i, W1], x[w, i, W2] = w1, w2
            x[w, i, U], x[w, i, V], x[w, i, OM] = uu, vv, om
            x[w, i, GRIP] = 1.0 if stuck else 0.0
        # position pass: overlap beyond the slop is pushed apart (velocities untouched)
        for _it in range(I[I_PITERS]):
            for p in range(n_pairs):
                i, j = int(pairs[p, PR_I]), int(pairs[p, PR_J])
                nx, ny, gap = _other(w, j, n, x, geo, x[w, i, X], x[w, i, Y], radius)
                invj = body[j, B_INVM] if j < n else 0.0
                si, sj = pair_push(gap, slop, body[i, B_INVM], invj)
                if si == 0.0 and sj == 0.0:
                    continue
                x[w, i, X] -= si * nx
                x[w, i, Y] -= si * ny
                if j < n:
                    x[w, j, X] += sj * nx
                    x[w, j, Y] += sj * ny
        # contact metrics of the substep
        for p in range(n_pairs):
            i, j = int(pairs[p, PR_I]), int(pairs[p, PR_J])
            nx, ny, gap = _other(w, j, n, x, geo, x[w, i, X], x[w, i, Y], radius)
            force = pairs[p, PR_LAM] / h
            if gap < touch:
                scratch[i, T_CTIME] += h
            over = max(-gap, 0.0)
            scratch[i, T_OVERLAP] = max(scratch[i, T_OVERLAP], over)
            scratch[i, T_FORCE] = max(scratch[i, T_FORCE], force)
            if j < n:
                scratch[j, T_OVERLAP] = max(scratch[j, T_OVERLAP], over)
                scratch[j, T_FORCE] = max(scratch[j, T_FORCE], force)
    # the impulses of the last substep, for the next period's warm start
    p = 0
    while p < n_pairs:
        i = int(pairs[p, PR_I])
        c = 0
        while p < n_pairs and int(pairs[p, PR_I]) == i:
            lam_out[w, i, c, L_J] = pairs[p, PR_J]
            lam_out[w, i, c, L_N] = pairs[p, PR_LAM]
            lam_out[w, i, c, L_T] = pairs[p, PR_TAN]
            c += 1
            p += 1
        if c < slots:
            lam_out[w, i, c, L_J] = -1.0


@jit
def _static_candidates(w, i, x, geo, nbr, P, sensed):
    """Static bodies (discs, walls) near robot ``i``: appended to its contact candidates."""
    n = x.shape[1]
    if x[w, i, ROLE] == ROLE_ABSENT:
        return
    px, py = x[w, i, X], x[w, i, Y]
    reach = P[P_CAND] - 2.0 * P[P_RADIUS]  # the skin
    cnt = nbr[w, i, 0]
    for g in range(geo.shape[1]):
        nx, ny, gap = _other(w, n + g, n, x, geo, px, py, P[P_RADIUS])
        if gap < reach:
            if cnt < nbr.shape[2] - 1:
                nbr[w, i, 1 + cnt] = n + g
                cnt += 1
            else:
                sensed[i, S_OVERFLOW] += 1.0
    nbr[w, i, 0] = cnt


@jit
def _surfaces(w, i, x, geo, P, I, obst):
    """The static bodies (obstacle discs, walls) seen from robot ``i``: its least clearance
    to any (``inf`` with none), and the ``I_KO`` nearest surface points within
    ``P_OBS_RANGE`` of its edge in ``obst[i]`` (rows ``(distance, dx, dy)`` from its centre,
    world frame, nearest first). Returns ``(count, clearance)``."""
    n = x.shape[1]
    px, py, radius = x[w, i, X], x[w, i, Y], P[P_RADIUS]
    k, reach = I[I_KO], P[P_OBS_RANGE]
    clear = np.inf
    cnt = 0
    for g in range(geo.shape[1]):
        nx, ny, gap = _other(w, n + g, n, x, geo, px, py, radius)
        clear = min(clear, gap)
        if k == 0 or gap >= reach:
            continue
        d = gap + radius
        q = min(cnt, k - 1)  # insertion into the sorted rows, the farthest falls off
        if cnt == k and d >= obst[i, q, 0]:
            continue
        while q > 0 and obst[i, q - 1, 0] > d:
            for col in range(3):
                obst[i, q, col] = obst[i, q - 1, col]
            q -= 1
        obst[i, q, 0], obst[i, q, 1], obst[i, q, 2] = d, nx * d, ny * d
        cnt = min(cnt + 1, k)
    return cnt, clear


@jit
def _touching_static(w, i, x, geo, P):
    """Whether robot ``i`` at the positions ``x`` touches a static body."""
    n = x.shape[1]
    touch = 2.0 * P[P_RADIUS] * CONTACT_TOL
    for g in range(geo.shape[1]):
        _, _, gap = _other(w, n + g, n, x, geo, x[w, i, X], x[w, i, Y], P[P_RADIUS])
        if gap < touch:
            return True
    return False


@jit
def _encode(obs, w, i, o, value, scale, lo, hi):
    v = value / scale[o]
    obs[w, i, o] = np.float32(min(max(v, lo[o]), hi[o]))


@jit(inline="always")
def _encode_points(obs, w, i, o, m, k, filled, pts, c, s, scale, lo, hi):
    """``k`` slots of points (``pts[i, q, 1:3]``, world frame; the first ``filled`` hold
    one) from entry ``o`` in the robot frame, and their mask from entry ``m``."""
    for q in range(k):
        if q < filled:
            dx, dy = pts[i, q, 1], pts[i, q, 2]
            _encode(obs, w, i, o + 2 * q, c * dx + s * dy, scale, lo, hi)
            _encode(obs, w, i, o + 2 * q + 1, -s * dx + c * dy, scale, lo, hi)
            obs[w, i, m + q] = np.float32(1.0)
        else:
            obs[w, i, o + 2 * q] = np.float32(0.0)
            obs[w, i, o + 2 * q + 1] = np.float32(0.0)
            obs[w, i, m + q] = np.float32(0.0)


@jit(inline="always")
def _control(mode, advance_, w, i, step, n_present, x, x_prev, geo, sensed, near, n_near, obst, P, I, scale,
             lo, hi, obs, core, rinfo, scratch):
    """Phase C for robot ``i`` of world ``w``: the tracking errors of the period, stage 1
    for the next period (the DPD on the error vector plus the scenario's navigational
    terms, or the leader's path tracking at ``step`` periods), the observation, the reward, e_δ and ψ
    (``core``) and, if asked (``I_INFO``), the robot's infos. A robot that is not an
    active member of the swarm (the leader, a stopped or an absent robot) observes zeros
    and earns no reward."""
    role = x[w, i, ROLE]
    beta, q1, q2, w1, w2 = x[w, i, BETA], x[w, i, Q1], x[w, i, Q2], x[w, i, W1], x[w, i, W2]
    qd1, qd2, wd1, wd2 = x[w, i, QD1], x[w, i, QD2], x[w, i, WD1], x[w, i, WD2]
    uv, ub = x[w, i, UV], x[w, i, UB]
    # errors against the desired values in force during the period (0 at a reset)
    live = role == ROLE_ACTIVE or role == ROLE_LEADER
    if advance_ and live:
        se1, se2, ae1, ae2 = wd1 - w1, wd2 - w2, qd1 - q1, qd2 - q2
    else:
        se1 = se2 = ae1 = ae2 = 0.0
    scratch[i, T_SE1], scratch[i, T_SE2], scratch[i, T_AE1], scratch[i, T_AE2] = se1, se2, ae1, ae2
    ex, ey = sensed[i, S_EX], sensed[i, S_EY]
    contacts, count = sensed[i, S_CONTACTS], sensed[i, S_COUNT]
    e_delta, psi = polar(ex, ey, beta)  # (5)
    r, l = P[P_R], P[P_L]
    px, py = x[w, i, X], x[w, i, Y]
    nav = I[I_NAV]
    # the scenario's navigational terms (swarm_env.controllers), world frame
    nvx = nvy = 0.0
    lead = False
    ldx = ldy = 0.0
    if nav == NAV_LEADER and i != 0:
        ldx, ldy = x[w, 0, X] - px, x[w, 0, Y] - py
        lead = math.hypot(ldx, ldy) < P[P_SR]
        if lead:
            nvx, nvy = leader_term(ldx, ldy, P[P_DELTA], P[P_LEAD_GAIN])
    gdx = gdy = 0.0
    if nav == NAV_GOAL:
        gdx, gdy = P[P_GOAL_X] - px, P[P_GOAL_Y] - py
        tx, ty = goal_term(gdx, gdy, P[P_GOAL_GAIN], P[P_GOAL_SAT], P[P_GOAL_HOLD])
        nvx += tx
        nvy += ty
    n_obs = 0
    scratch[i, T_CLEAR] = np.inf
    scratch[i, T_OBS_ONSET] = 0.0
    if geo.shape[1] > 0 and role != ROLE_ABSENT:
        n_obs, clear = _surfaces(w, i, x, geo, P, I, obst)
        scratch[i, T_CLEAR] = clear
        touching = clear < 2.0 * P[P_RADIUS] * CONTACT_TOL
        if advance_ and touching and not _touching_static(w, i, x_prev, geo, P):
            scratch[i, T_OBS_ONSET] = 1.0
        for q in range(n_obs):
            tx, ty = obstacle_term(obst[i, q, 1], obst[i, q, 2], P[P_RADIUS], P[P_OBS_RANGE], P[P_OBS_GAIN],
                                   P[P_OBS_SWIRL], gdx, gdy)
            nvx += tx
            nvy += ty
    # stage 1 for the next period
    set_cmd = False
    if role == ROLE_LEADER:
        raw_v, raw_b = leader_command(px, py, beta, step * P[P_PERIOD], I[I_PATH], P[P_LEAD_A], P[P_LEAD_OM],
                                      P[P_LEAD_KX], P[P_LEAD_KY], P[P_LEAD_KTH])
        set_cmd = True
    elif role == ROLE_ACTIVE and (mode != MODE_VELOCITY or I[I_RESIDUAL] != 0):
        stopped = uv == 0.0 and ub == 0.0  # the zone's memory: the command in force is a standstill
        terms = nav != NAV_LATTICE or n_obs > 0
        e_nav, psi_nav = polar(ex + nvx, ey + nvy, beta) if terms else (e_delta, psi)
        raw_v, raw_b, _ = dpd(e_nav, psi_nav, P[P_K_DP], P[P_K_DD], P[P_LAM], P[P_EPS_P], P[P_EPS_EXIT],
                              stopped)  # (14), (16)
        if mode == MODE_VELOCITY:  # kept for the residual action of the coming period
            x[w, i, RV], x[w, i, RB] = raw_v, raw_b
        else:
            set_cmd = True
    if set_cmd:
        uv, ub = shape(raw_v, raw_b, uv, ub, P[P_V_MAX], P[P_ACC_MAX], P[P_BACC_MAX], P[P_PERIOD],
                       P[P_WS_MAX], r, l)
        qd1, qd2, wd1, wd2 = advance(qd1, qd2, q1, q2, uv, ub, r, l, P[P_PERIOD], P[P_ET_MAX])
        x[w, i, QD1], x[w, i, QD2], x[w, i, WD1], x[w, i, WD2], x[w, i, UV], x[w, i, UB] = (
            qd1, qd2, wd1, wd2, uv, ub)
    elif role == ROLE_STOPPED:  # no command: q_d = q, nothing desired
        x[w, i, QD1], x[w, i, QD2], x[w, i, WD1], x[w, i, WD2], x[w, i, UV], x[w, i, UB] = (
            q1, q2, 0.0, 0.0, 0.0, 0.0)
    if I[I_OBS_DIM] > 0 and role != ROLE_ACTIVE:  # black death: a non-member observes zeros
        for o in range(I[I_OBS_DIM]):
            obs[w, i, o] = np.float32(0.0)
    elif I[I_OBS_DIM] > 0:  # the observation, robot frame (swarm_env.observation.ObsLayout)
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
        _encode_points(obs, w, i, I[I_O_NB], I[I_O_MASK], I[I_K], n_near, near, c, s, scale, lo, hi)
        o = I[I_O_LEAD]
        if o >= 0:
            if lead:
                _encode(obs, w, i, o, c * ldx + s * ldy, scale, lo, hi)
                _encode(obs, w, i, o + 1, -s * ldx + c * ldy, scale, lo, hi)
                obs[w, i, o + 2] = np.float32(1.0)
            else:
                obs[w, i, o] = obs[w, i, o + 1] = obs[w, i, o + 2] = np.float32(0.0)
        o = I[I_O_GOAL]
        if o >= 0:
            dg = math.hypot(gdx, gdy)
            cg, sg = (gdx / dg, gdy / dg) if dg > 0.0 else (1.0, 0.0)
            _encode(obs, w, i, o, c * cg + s * sg, scale, lo, hi)
            _encode(obs, w, i, o + 1, -s * cg + c * sg, scale, lo, hi)
            _encode(obs, w, i, o + 2, dg, scale, lo, hi)
        if I[I_O_OBS] >= 0:
            _encode_points(obs, w, i, I[I_O_OBS], I[I_O_OMASK], I[I_KO], n_obs, obst, c, s, scale, lo, hi)
    # rewards (swarm_env.rewards), zero at a reset and for a robot that is not a member
    t4 = 0.0
    if not advance_ or role != ROLE_ACTIVE:
        t0 = t1 = t2 = t3 = 0.0
    elif mode == MODE_VELOCITY:
        t0, t1, t2, t3 = velocity_terms(e_delta, contacts, count, scratch[i, T_ASQ], P[P_SR], P[P_W_FORM],
                                        P[P_W_COLL], P[P_W_ISO], P[P_W_ACT], P[P_FORM_POW],
                                        sensed[i, S_TRUE], sensed[i, S_EDGE_OK], P[P_W_EDGES])
        if nav == NAV_LEADER:
            t4 = leader_reward(math.hypot(ldx, ldy), P[P_DELTA], n_present, P[P_W_LEADER])
        elif nav == NAV_GOAL:
            d_prev = math.hypot(P[P_GOAL_X] - x_prev[w, i, X], P[P_GOAL_Y] - x_prev[w, i, Y])
            t4 = goal_reward(d_prev, math.hypot(gdx, gdy), P[P_V_MAX], P[P_PERIOD],
                             scratch[i, T_CLEAR] < 2.0 * P[P_RADIUS] * CONTACT_TOL, P[P_W_GOAL],
                             P[P_W_OBSTACLE])
    else:
        t0, t1, t2, t3 = torque_terms(se1, se2, ae1, ae2, scratch[i, T_ASQ],
                                      P[P_W_SPEED], P[P_SPEED_SCALE], P[P_W_ANGLE], P[P_ANGLE_SCALE],
                                      P[P_W_EFFORT], scratch[i, T_SLIP] / (2.0 * I[I_SUBSTEPS]), P[P_W_SLIP])
    reward = 0.0 + t0 + t1 + t2 + t3 + t4
    core[w, i, C_REWARD], core[w, i, C_E_DELTA], core[w, i, C_PSI] = reward, e_delta, psi
    scratch[i, T_E_DELTA] = e_delta
    # the deepest overlap: in the coupled robots' physics steps, and at the period's end
    # between any two robots (which also catches a pair that no candidate list held)
    scratch[i, T_OVERLAP] = max(scratch[i, T_OVERLAP], 2.0 * P[P_RADIUS] - sensed[i, S_MIN_DIST])
    if I[I_INFO] == 0:
        return
    rinfo[w, i, R_E_DELTA] = e_delta
    rinfo[w, i, R_PSI] = psi
    rinfo[w, i, R_LYAP] = lyapunov(e_delta, psi)
    rinfo[w, i, R_N_NEIGH] = sensed[i, S_TRUE]
    rinfo[w, i, R_CONTACTS] = contacts
    rinfo[w, i, R_V_A] = x[w, i, U]
    rinfo[w, i, R_BETA_DOT] = x[w, i, OM]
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
    rinfo[w, i, R_T4] = t4
    rinfo[w, i, R_SLIP] = scratch[i, T_SLIP] / (2.0 * I[I_SUBSTEPS])
    rinfo[w, i, R_SLIP_SPEED] = scratch[i, T_SLIP_SPEED]
    rinfo[w, i, R_FORCE] = scratch[i, T_FORCE]
    rinfo[w, i, R_OVERLAP] = scratch[i, T_OVERLAP]
    rinfo[w, i, R_SENSED] = count
    rinfo[w, i, R_MIN_DIST] = sensed[i, S_MIN_DIST]


@jit
def _lost(w, x, sr):
    """Live followers not connected to the leader (robot 0) through sensing (centre
    distances below ``sr`` between live robots): a search over all pairs, ``O(N²)``."""
    n = x.shape[1]
    seen = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n, dtype=np.int64)
    seen[0] = True
    stack[0] = 0
    top = 1
    sr2 = sr * sr
    while top > 0:
        top -= 1
        i = stack[top]
        for j in range(n):
            if seen[j] or x[w, j, ROLE] != ROLE_ACTIVE:
                continue
            dx, dy = x[w, j, X] - x[w, i, X], x[w, j, Y] - x[w, i, Y]
            if dx * dx + dy * dy < sr2:
                seen[j] = True
                stack[top] = j
                top += 1
    lost = 0.0
    for j in range(1, n):
        if x[w, j, ROLE] == ROLE_ACTIVE and not seen[j]:
            lost += 1.0
    return lost


@jit
def _summarise(advance_, w, x, sensed, scratch, acc_in, acc, world, P, I):
    """Phase D for world ``w``: the running metrics (``acc``) and the world infos.

    The swarm's metrics are over its live robots (members and the leader); the physical
    ones (contacts, overlap, slip, forces) over every robot present, stopped ones too."""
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
    in_contact = over = ctime = force = slip = v_slip = pushing = dropped = 0.0
    n_live = n_present = n_follow = 0.0
    fx = fy = 0.0
    in_goal = obs_onsets = 0.0
    clear = np.inf
    goal_r2 = P[P_GOAL_R] * P[P_GOAL_R]
    for i in range(n):
        role = x[w, i, ROLE]
        if role == ROLE_ABSENT:
            continue
        n_present += 1.0
        in_contact += sensed[i, S_CONTACTS]
        dropped += sensed[i, S_OVERFLOW]
        over = max(over, scratch[i, T_OVERLAP])
        ctime += scratch[i, T_CTIME]
        force = max(force, scratch[i, T_FORCE])
        slip += scratch[i, T_SLIP]
        v_slip = max(v_slip, scratch[i, T_SLIP_SPEED])
        if scratch[i, T_FORCE] > 0.0:
            pushing += 1.0
        onsets += sensed[i, S_ONSETS]
        d_min = min(d_min, sensed[i, S_MIN_DIST])
        if role == ROLE_STOPPED:
            continue
        n_live += 1.0
        clear = min(clear, scratch[i, T_CLEAR])
        obs_onsets += scratch[i, T_OBS_ONSET]
        se += scratch[i, T_SE1] * scratch[i, T_SE1] + scratch[i, T_SE2] * scratch[i, T_SE2]
        ae += scratch[i, T_AE1] * scratch[i, T_AE1] + scratch[i, T_AE2] * scratch[i, T_AE2]
        eff += scratch[i, T_U1] * scratch[i, T_U1] + scratch[i, T_U2] * scratch[i, T_U2]
        clip_a += scratch[i, T_ACT_CLIP]
        clip_v += scratch[i, T_VOLT_CLIP]
        e_max = max(e_max, scratch[i, T_E_DELTA])
        n_edges += sensed[i, S_TRUE]
        edge_err += sensed[i, S_EDGE_ERR]
        edge_ok += sensed[i, S_EDGE_OK]
        if sensed[i, S_TRUE] == 0.0:
            isolated += 1.0
        cx += x[w, i, X]
        cy += x[w, i, Y]
        if role == ROLE_ACTIVE:
            n_follow += 1.0
            fx += x[w, i, X]
            fy += x[w, i, Y]
        gx, gy = x[w, i, X] - P[P_GOAL_X], x[w, i, Y] - P[P_GOAL_Y]
        if gx * gx + gy * gy <= goal_r2:
            in_goal += 1.0
    nl = max(n_live, 1.0)
    if advance_:
        acc[w, A_STEPS] += 1.0
        acc[w, A_SQ_SPEED] += se / (2.0 * nl)
        acc[w, A_SQ_ANGLE] += ae / (2.0 * nl)
        acc[w, A_EFFORT] += eff / nl * P[P_PERIOD]
        acc[w, A_CLIP_ACT] += clip_a
        acc[w, A_CLIP_VOLT] += clip_v
        acc[w, A_CTIME] += ctime
        acc[w, A_SLIP] += slip * P[P_DT]
        acc[w, A_OBS_CONTACTS] += obs_onsets
    acc[w, A_OVERLAP] = max(acc[w, A_OVERLAP], over)
    acc[w, A_FORCE] = max(acc[w, A_FORCE], force)
    acc[w, A_SLIP_SPEED] = max(acc[w, A_SLIP_SPEED], v_slip)
    acc[w, A_DROPPED] += dropped
    acc[w, A_COLLISIONS] += onsets
    acc[w, A_MIN_DIST] = min(acc[w, A_MIN_DIST], d_min)
    acc[w, A_CLEARANCE] = min(acc[w, A_CLEARANCE], clear)
    t = acc[w, A_STEPS] * P[P_PERIOD]
    if e_max < P[P_CONV_TOL]:
        if math.isnan(acc[w, A_CONVERGED]):
            acc[w, A_CONVERGED] = t
    else:
        acc[w, A_CONVERGED] = np.nan
    nav = I[I_NAV]
    goal_frac = in_goal / nl if nav == NAV_GOAL else np.nan
    if nav == NAV_GOAL and math.isnan(acc[w, A_ARRIVED]) and goal_frac >= ARRIVED_FRACTION:
        acc[w, A_ARRIVED] = t
    lead_d = lost = np.nan
    if nav == NAV_LEADER:
        lost = _lost(w, x, P[P_SR])
        if n_follow > 0.0:  # (undefined once every follower has failed)
            lead_d = math.hypot(fx / n_follow - x[w, 0, X], fy / n_follow - x[w, 0, Y])
            if advance_:
                acc[w, A_LEAD_SUM] += lead_d
                acc[w, A_LEAD_STEPS] += 1.0
    cx /= nl
    cy /= nl
    rg = 0.0
    for i in range(n):
        role = x[w, i, ROLE]
        if role == ROLE_ACTIVE or role == ROLE_LEADER:
            dx, dy = x[w, i, X] - cx, x[w, i, Y] - cy
            rg += dx * dx + dy * dy
    steps = max(acc[w, A_STEPS], 1.0)
    delta = P[P_DELTA] if P[P_DELTA] > 0.0 else 1.0
    world[w, W_TIME] = t
    world[w, W_EDGE_ERR] = edge_err / n_edges / delta if n_edges > 0 else np.nan
    world[w, W_EDGE_FRAC] = edge_ok / n_edges if n_edges > 0 else 0.0
    world[w, W_NEIGH] = n_edges / nl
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
    world[w, W_RG] = math.sqrt(rg / nl)
    world[w, W_IN_CONTACT] = 0.5 * in_contact
    world[w, W_OVERLAP] = acc[w, A_OVERLAP]
    world[w, W_CTIME] = acc[w, A_CTIME]
    world[w, W_FORCE] = acc[w, A_FORCE]
    world[w, W_SLIP_FRAC] = acc[w, A_SLIP] / (2.0 * max(n_present, 1.0) * t) if t > 0.0 else 0.0
    world[w, W_SLIP_SPEED] = acc[w, A_SLIP_SPEED]
    world[w, W_PUSHING] = pushing
    world[w, W_DROPPED] = acc[w, A_DROPPED]
    world[w, W_ACTIVE] = n_live - (1.0 if nav == NAV_LEADER else 0.0)
    world[w, W_LEAD_D] = lead_d
    if nav == NAV_LEADER and acc[w, A_LEAD_STEPS] > 0:
        world[w, W_LEAD_MEAN] = acc[w, A_LEAD_SUM] / acc[w, A_LEAD_STEPS]
    else:
        world[w, W_LEAD_MEAN] = lead_d
    world[w, W_LOST] = lost
    world[w, W_GOAL_FRAC] = goal_frac
    world[w, W_ARRIVAL] = acc[w, A_ARRIVED]
    world[w, W_OBS_CONTACTS] = acc[w, A_OBS_CONTACTS]
    world[w, W_CLEARANCE] = max(acc[w, A_CLEARANCE], 0.0)


@jit
def _present(x, w):
    """How many robots of world ``w`` are in this episode (not absent)."""
    n = 0
    for i in range(x.shape[1]):
        if x[w, i, ROLE] != ROLE_ABSENT:
            n += 1
    return n


@jit
def _candidates(x_out, w, use_grid, P, dist):
    """Between phases A and B: the cell grid of world ``w`` or its all-pairs distances."""
    if use_grid:
        return build_grid(x_out, w, P[P_REACH])
    geom, start, items, cpos = no_grid()
    pair_distances(x_out, w, dist)
    return geom, start, items, cpos


@jit(inline="always")
def _borrow_io(x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi, x_out, acc_out, obs,
               core, rinfo, world, nbr_out, lam_out):
    """The kernel's inputs and outputs as borrowed views (:func:`swarm_env._jit.borrowed`):
    only for a function whose caller owns these arrays for the whole call; never returned."""
    b = borrowed
    return (b(x_in), b(coef), b(act), b(acc_in), b(keys), b(nbr_in), b(lam_in), b(geo), b(P), b(I), b(scale),
            b(lo), b(hi), b(x_out), b(acc_out), b(obs), b(core), b(rinfo), b(world), b(nbr_out), b(lam_out))


@jit(inline="always")
def _borrow_ws(ws):
    """A work space (:func:`_workspace`) as borrowed views: only for a function whose caller
    holds ``ws`` for the whole call; never returned."""
    scratch, sensed, near, dist, cand, body, pairs, obst, members = ws
    b = borrowed
    return b(scratch), b(sensed), b(near), b(dist), b(cand), b(body), b(pairs), b(obst), b(members)


@jit
def _world(w, mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
           x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out, ws):
    """Phases A-D for world ``w``, serially; ``ws`` is one world's work space
    (:func:`_workspace`, reused from world to world). The arrays are borrowed
    (:func:`swarm_env._jit.borrowed`: the callers own them) so that the per-robot calls
    below count no references."""
    (x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi, x_out, acc_out, obs, core,
     rinfo, world, nbr_out, lam_out) = _borrow_io(x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I,
                                                  scale, lo, hi, x_out, acc_out, obs, core, rinfo, world,
                                                  nbr_out, lam_out)
    scratch, sensed, near, dist, cand, body, pairs, obst, members = _borrow_ws(ws)
    n = x_in.shape[1]
    coupled = _mark(w, advance_, nbr_in, lam_out, I, scratch)
    for i in range(n):
        _act(mode, advance_, w, i, x_in, x_out, coef, act, P, I, scratch)
    if coupled:
        _coupled(w, x_out, coef, nbr_in, lam_in, lam_out, geo, P, I, scratch, body, pairs, members)
    use_grid = I[I_GRID] != 0
    geom, start, items, cpos = _candidates(x_out, w, use_grid, P, dist)
    step = int(acc_in[w, A_STEPS]) + (1 if advance_ else 0)
    n_present = _present(x_in, w) if I[I_NAV] == NAV_LEADER else n
    noisy = I[I_NOISY] != 0
    sp = P[P_SENSING]
    for i in range(n):  # (the same calls as in run_robots: a shared helper measured 20 % slower)
        n_near = sense_robot(w, i, x_out, x_in, not advance_, use_grid, geom, start, items, cpos, dist, sp,
                             noisy, keys[w], step, sensed, near, I[I_K], cand, nbr_out)
        if geo.shape[1] > 0:
            _static_candidates(w, i, x_out, geo, nbr_out, P, sensed)
        _control(mode, advance_, w, i, step, n_present, x_out, x_in, geo, sensed, near, n_near, obst, P, I,
                 scale, lo, hi, obs, core, rinfo, scratch)
    _summarise(advance_, w, x_out, sensed, scratch, acc_in, acc_out, world, P, I)


@jit
def _workspace(n, k, use_grid, slots, k_obs):
    """One world's work space: scratch, sensed rows, K nearest, all-pairs distances, the
    candidates of one robot, the coupled solve's body and pair rows (``slots`` contact
    candidates per robot), the ``k_obs`` nearest obstacle surfaces of each robot, and the
    indices of the coupled robots."""
    m = 1 if use_grid else n
    return (np.zeros((n, SCRATCH_DIM)), np.empty((n, SENSED_DIM)), np.empty((n, max(k, 1), 4)),
            np.empty((m, m)), np.empty((n, 4)), np.empty((n, BODY_DIM)), np.empty((n * slots, PAIR_DIM)),
            np.zeros((n, max(k_obs, 1), 3)), np.empty(n, np.int64))


@jit
def run_serial(mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out):
    """Every world, one after another, on the calling thread."""
    ws = _workspace(x_in.shape[1], I[I_K], I[I_GRID] != 0, nbr_in.shape[2] - 1, I[I_KO])
    for w in range(x_in.shape[0]):
        _world(w, mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out, ws)


@pjit
def run_worlds(mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out, n_chunks):
    """Worlds in parallel threads (many small worlds): ``n_chunks`` contiguous blocks of
    worlds, each with its own work space."""
    E = x_in.shape[0]
    for c in prange(n_chunks):
        ws = _workspace(x_in.shape[1], I[I_K], I[I_GRID] != 0, nbr_in.shape[2] - 1, I[I_KO])
        for w in range(c * E // n_chunks, (c + 1) * E // n_chunks):
            _world(w, mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
                   x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out, ws)


@jit
def run_robots(mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
               x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out, n_chunks):
    """Robots of each world in parallel threads (few large worlds): the phases of
    :func:`_world` on ``n_chunks`` contiguous blocks of robots, with the grid and the
    coupled robots' solve run serially between them (:func:`_robots_body`, on the work
    space allocated here)."""
    n = x_in.shape[1]
    ws = _workspace(n, I[I_K], I[I_GRID] != 0, nbr_in.shape[2] - 1, I[I_KO])
    cand = np.empty((n_chunks, n, 4))
    _robots_body(mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
                 x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out, n_chunks, ws, cand)


@pjit
def _robots_body(mode, advance_, x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi,
                 x_out, acc_out, obs, core, rinfo, world, nbr_out, lam_out, n_chunks, ws, cand):
    """:func:`run_robots` on borrowed arrays (:func:`swarm_env._jit.borrowed`; the caller owns
    them and the work space ``ws``, ``cand``)."""
    (x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I, scale, lo, hi, x_out, acc_out, obs, core,
     rinfo, world, nbr_out, lam_out) = _borrow_io(x_in, coef, act, acc_in, keys, nbr_in, lam_in, geo, P, I,
                                                  scale, lo, hi, x_out, acc_out, obs, core, rinfo, world,
                                                  nbr_out, lam_out)
    scratch, sensed, near, dist, _cand0, body, pairs, obst, members = _borrow_ws(ws)
    cand = borrowed(cand)
    n = x_in.shape[1]
    use_grid = I[I_GRID] != 0
    noisy = I[I_NOISY] != 0
    sp = P[P_SENSING]
    for w in range(x_in.shape[0]):
        coupled = _mark(w, advance_, nbr_in, lam_out, I, scratch)
        for i in prange(n):
            _act(mode, advance_, w, i, x_in, x_out, coef, act, P, I, scratch)
        if coupled:
            _coupled(w, x_out, coef, nbr_in, lam_in, lam_out, geo, P, I, scratch, body, pairs, members)
        geom, start, items, cpos = _candidates(x_out, w, use_grid, P, dist)
        step = int(acc_in[w, A_STEPS]) + (1 if advance_ else 0)
        n_present = _present(x_in, w) if I[I_NAV] == NAV_LEADER else n
        key = keys[w]
        for c in prange(n_chunks):
            for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
                n_near = sense_robot(w, i, x_out, x_in, not advance_, use_grid, geom, start, items, cpos,
                                     dist, sp, noisy, key, step, sensed, near, I[I_K], cand[c], nbr_out)
                if geo.shape[1] > 0:
                    _static_candidates(w, i, x_out, geo, nbr_out, P, sensed)
                _control(mode, advance_, w, i, step, n_present, x_out, x_in, geo, sensed, near, n_near, obst,
                         P, I, scale, lo, hi, obs, core, rinfo, scratch)
        _summarise(advance_, w, x_out, sensed, scratch, acc_in, acc_out, world, P, I)
