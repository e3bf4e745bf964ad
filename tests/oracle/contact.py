"""A plain oracle of the contact and traction model (docs/model.md §5): one control period
of one world at the torque level, in Python and numpy.

It is written from the model, not from the kernel: each robot is a generalised velocity
``ν = (v_Cx, v_Cy, β̇, α̇1, α̇2)`` with the diagonal inverse mass
``diag(1/m, 1/m, 1/I_C, 1/(I_w' + hB), 1/(I_w' + hB))``; the two wheels of a robot are a 4 × 5
Jacobian whose friction impulses are solved exactly from the KKT conditions of Coulomb's
law (numpy least squares and scipy's ``fsolve``, not the kernel's case analysis in three
unknowns and Newton on the multipliers), and each contact is a row, swept with
``K = J M⁻¹ Jᵀ`` by projected Gauss-Seidel in the order the model states (the wheels of
every robot in index order, then per pair in index order its shell friction row and its normal
row), warm started from the impulses of the last physics step (scaled down per cluster of robots
joined by them where they would add kinetic energy). A free body's pose moves exactly: its
centre of mass on a straight line while its heading turns. The grip check and the gripping step
use eq. (26) from :mod:`oracle.dynamics`; candidates come from a k-d tree (no N × N
array). The kernel must agree with it to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import fsolve
from scipy.spatial import cKDTree

from oracle.dynamics import rk4, wheel_acceleration
from swarm_env.contact import RESTITUTION_SPEED, SETTLED, SLIP_TOL
from swarm_env.dynamics import BETA, GRIP, OM, Q1, Q2, W1, W2, U, V, X, Y


def _friction(A, sigma, c):
    """The wheel impulses ``λ = (a1, b1, a2, b2)`` of one robot: the minimiser of
    ``½ λᵀ A λ + σᵀ λ`` over both friction discs ``|λ_k| ≤ c``, found as the one point that
    meets the KKT conditions of Coulomb friction with maximal dissipation (a wheel inside
    its disc has zero slip after the impulse; a wheel on it has its impulse opposing that
    slip): tried case by case, with numpy's least squares and scipy's ``fsolve``.
    ``A = J M⁻¹ Jᵀ`` is singular (both wheels share the lateral slip)."""
    blocks = (np.array([0, 1]), np.array([2, 3]))
    tol = 1e-10 * max(np.abs(sigma).max(), 1e-300)
    lam0 = np.linalg.lstsq(A, -sigma, rcond=None)[0]  # both stick: the slips all vanish
    if not np.isfinite(c):
        return lam0, [False, False]
    # the solutions form a line λ0 + t (0, 1, 0, −1) (the split of the lateral impulse)
    r1, r2 = c * c - lam0[0] ** 2, c * c - lam0[2] ** 2
    if r1 >= 0 and r2 >= 0:
        lo = max(-lam0[1] - math.sqrt(r1), lam0[3] - math.sqrt(r2))
        hi = min(-lam0[1] + math.sqrt(r1), lam0[3] + math.sqrt(r2))
        if lo <= hi:
            t = 0.5 * (lo + hi)
            return lam0 + t * np.array([0.0, 1.0, 0.0, -1.0]), [False, False]
    for j, k in ((0, 1), (1, 0)):  # wheel j sticks, wheel k slides (the lateral slip is then 0)
        bj, bk = blocks[j], blocks[k]
        for sign in (1.0, -1.0):
            lam = np.zeros(4)
            lam[bk] = -c * sign, 0.0
            lam[bj] = np.linalg.solve(A[np.ix_(bj, bj)], -(sigma[bj] + A[np.ix_(bj, bk)] @ lam[bk]))
            post = sigma + A @ lam
            if post[bk[0]] * sign > tol and np.linalg.norm(lam[bj]) <= c * (1 + 1e-12):
                slides = [False, False]
                slides[k] = True
                return lam, slides

    def kkt(lam):
        post = sigma + A @ lam
        out = np.empty(4)
        for b in blocks:
            out[b] = lam[b] + c * post[b] / np.linalg.norm(post[b])
        return out

    start = np.concatenate([-c * sigma[b] / np.linalg.norm(sigma[b]) for b in blocks])
    lam = fsolve(kkt, start, xtol=1e-15, full_output=True)[0]
    assert np.abs(kkt(lam)).max() <= 1e-11 * c, "oracle: no KKT point found"
    return lam, [True, True]


class _Robot:
    def __init__(self, x, coef, u, cfg, h):
        rob = cfg.robot
        self.x = x  # (18,) view, updated in place
        self.u = u
        self.m, self.md, self.ia, self.iw = coef.mass, coef.md, coef.I_A, coef.i_wheel
        self.ic = self.ia - self.md**2 / self.m
        self.dc = self.md / self.m
        self.b, self.f = coef.b, coef.f
        self.coef = coef
        self.grip = coef.grip
        self.r, self.l, self.eps = rob.r, rob.l, rob.eps_f
        self.h = h
        self.minv = np.array([1 / self.m, 1 / self.m, 1 / self.ic, 1 / (self.iw + h * self.b),
                              1 / (self.iw + h * self.b)])

    def forces(self):
        """Eq. (26)'s wheel accelerations and the ground forces they need: (ok, f1, f2, g)."""
        q_dot = self.x[W1:W2 + 1]
        acc = wheel_acceleration(q_dot[None], self.u[None], self.coef)[0]
        drive = self.u - self.b * q_dot - self.f * np.tanh(q_dot / self.eps)
        f = (drive - self.iw * acc) / self.r
        v = self.r * q_dot.sum() / 2
        om = self.r * (q_dot[0] - q_dot[1]) / (2 * self.l)
        om_dot = self.r * (acc[0] - acc[1]) / (2 * self.l)
        g = self.md * om_dot + self.m * om * v
        if self.grip == np.inf:
            return True, f, g
        c = self.grip**2 - f**2
        ok = bool(np.all(c >= 0) and abs(g) <= np.sqrt(np.maximum(c, 0)).sum())
        return ok, f, g

    def free(self):
        """The free step; returns (ν, λ0 (4,), heading, whether it was a gripping RK4 step)."""
        x, h, r, l = self.x, self.h, self.r, self.l
        lam = np.zeros(4)
        if x[GRIP] != 0.0:
            ok, f, g = self.forces()
            if ok:
                s = rk4(x[None, None, :7].copy(), self.u[None, None], self.coef, h, 1)[0, 0]
                x[:7] = s
                if self.grip == np.inf:
                    g1 = g2 = 0.5 * g
                else:
                    c = np.sqrt(np.maximum(self.grip**2 - f**2, 0))
                    g1, g2 = (g * c / c.sum()) if c.sum() > 0 else (0.5 * g, 0.5 * g)
                lam = np.array([f[0] * h, g1 * h, f[1] * h, g2 * h])
                v = r * (x[W1] + x[W2]) / 2
                om = r * (x[W1] - x[W2]) / (2 * l)
                ce, se = math.cos(x[BETA]), math.sin(x[BETA])
                nu = np.array([v * ce - om * self.dc * se, v * se + om * self.dc * ce, om, x[W1], x[W2]])
                x[U], x[V], x[OM] = v, 0.0, om
                return nu, lam, (ce, se), True
        ce, se = math.cos(x[BETA]), math.sin(x[BETA])
        vt = x[V] + x[OM] * self.dc
        vc = np.array([x[U] * ce - vt * se, x[U] * se + vt * ce])
        w = x[W1:W2 + 1]
        w = (self.iw * w + h * (self.u - self.f * np.tanh(w / self.eps))) / (self.iw + h * self.b)
        om = x[OM]
        x[BETA] += h * om
        c1, s1 = math.cos(x[BETA]), math.sin(x[BETA])
        # A = C − d_C ê(β): C moves on a straight line, ê turns
        x[X] += h * vc[0] + self.dc * (ce - c1)
        x[Y] += h * vc[1] + self.dc * (se - s1)
        x[Q1] += h * w[0]
        x[Q2] += h * w[1]
        ce, se = c1, s1
        return np.array([vc[0], vc[1], om, w[0], w[1]]), lam, (ce, se), False

    def wheel_jacobian(self, k, ce, se):
        side = -1.0 if k == 0 else 1.0
        J = np.zeros((2, 5))
        J[0, :3] = ce, se, -side * self.l
        J[0, 3 + k] = -self.r
        J[1, :3] = -se, ce, -self.dc
        return J


def oracle_period(task, x, coef, u, carried=None):
    """One control period of world 0: ``x`` ``(N, STATE_DIM)`` kernel state, ``coef`` the robots'
    :class:`~swarm_env.params.Coefficients` (nominal, scalars), ``u`` ``(N, 2)`` the held
    input [N·m], ``carried`` the impulses ``{(i, j): (normal, tangential)}`` of the last
    physics step (the warm start; none if omitted). Returns the new state ``(N, STATE_DIM)``
    and the impulses of this period's last physics step, in the same form."""
    cfg = task.config
    ph = cfg.physics
    h, S = cfg.sim.dt, cfg.sim.substeps
    D = cfg.robot.diameter
    x = np.array(x, dtype=float)
    n = x.shape[0]
    skin = task.engine.skin
    pairs = sorted(cKDTree(x[:, :2]).query_pairs(D + skin)) if ph.contacts and n > 1 else []
    coupled = sorted({i for p in pairs for i in p})
    robots = [_Robot(x[i], coef, u[i], cfg, h) for i in range(n)]
    lone = np.setdiff1d(np.arange(n), coupled)
    warm = {p: np.array(carried.get(p, (0.0, 0.0)), float) for p in pairs} if carried else {
        p: np.zeros(2) for p in pairs}
    for _ in range(S):  # robots that touch nothing: alone; those that grip, all at once
        q_dot = x[lone, W1:W2 + 1]
        acc = wheel_acceleration(q_dot, u[lone], coef)
        drive = u[lone] - coef.b * q_dot - coef.f * np.tanh(q_dot / cfg.robot.eps_f)
        f = (drive - coef.i_wheel * acc) / cfg.robot.r
        k = cfg.robot.r / (2 * cfg.robot.l)
        g = coef.md * k * (acc[:, 0] - acc[:, 1]) + coef.mass * k * (q_dot[:, 0] - q_dot[:, 1]) * (
            cfg.robot.r * q_dot.sum(1) / 2)
        c = coef.grip**2 - f**2
        fits = np.all(c >= 0, axis=1) & (np.abs(g) <= np.sqrt(np.maximum(c, 0)).sum(1))
        ok = (x[lone, GRIP] != 0.0) & (fits if coef.grip != np.inf else True)
        grip = lone[ok]
        x[grip, :7] = rk4(x[None, grip, :7], u[None, grip], coef, h, 1)[0]
        w1, w2 = x[grip, W1], x[grip, W2]
        x[grip, U], x[grip, V], x[grip, OM] = cfg.robot.r * (w1 + w2) / 2, 0.0, k * (w1 - w2)
        for i in lone[~ok]:  # alone and slipping
            nu, lam, (ce, se), _ = robots[i].free()
            _solve(robots, [i], [], {i: (nu, lam, ce, se)}, h, ph, D, cfg.robot, {})
    for _ in range(S):
        if not coupled:
            break
        st = {i: robots[i].free() for i in coupled}
        st = {i: (v[0], v[1], v[2][0], v[2][1]) for i, v in st.items()}
        _solve(robots, coupled, pairs, st, h, ph, D, cfg.robot, warm)
    return x, {p: tuple(v) for p, v in warm.items()}


def _solve(robots, ids, pairs, st, h, ph, D, rob, warm):
    """Impulses, pose update, position pass for robots ``ids`` and ``pairs`` (one substep);
    ``warm`` holds each pair's (normal, tangential) impulse, the warm start, and gets the
    new ones."""
    nu = {i: st[i][0].copy() for i in ids}
    nu0 = {i: st[i][0].copy() for i in ids}
    lam = {i: st[i][1].copy() for i in ids}
    head = {i: (st[i][2], st[i][3]) for i in ids}
    clamped = {i: [False, False] for i in ids}
    rows = []
    for i, j in pairs:
        ri, rj = robots[i], robots[j]
        d = rj.x[:2] - ri.x[:2]
        dist = np.linalg.norm(d)
        n = d / dist
        gap = dist - D
        Ji = np.zeros(5)
        Jj = np.zeros(5)
        ci, si = head[i]
        cj, sj = head[j]
        Ji[:3] = -n[0], -n[1], ri.dc * (-si * n[0] + ci * n[1])
        Jj[:3] = n[0], n[1], -rj.dc * (-sj * n[0] + cj * n[1])
        vn = Ji @ nu[i] + Jj @ nu[j]
        k = Ji @ (ri.minv * Ji) + Jj @ (rj.minv * Jj)
        # the shell friction row: the tangent t = (−n_y, n_x) at the contact point p = A_i + R n,
        # lever (p − C)·n about each centre of mass
        t = np.array([-n[1], n[0]])
        Ti, Tj = np.zeros(5), np.zeros(5)
        Ti[:3] = -t[0], -t[1], -(D / 2 - ri.dc * (ci * n[0] + si * n[1]))
        Tj[:3] = t[0], t[1], -D / 2 - rj.dc * (cj * n[0] + sj * n[1])
        kt = Ti @ (ri.minv * Ti) + Tj @ (rj.minv * Tj)
        target = min(0.0, vn - gap / h)
        if gap - h * vn <= ph.contact_slop * D and vn < -RESTITUTION_SPEED:  # touching at the start
            target = max(target, -rob.restitution * vn)
        rows.append([i, j, Ji, Jj, target, k, warm[(i, j)][0], Ti, Tj, kt, warm[(i, j)][1]])
    # the warm start, scaled per cluster (robots joined by carried impulses) to the least
    # kinetic energy along it where the whole would add energy
    cluster = {i: {i} for i in ids}
    for i, j, Ji, Jj, _t, _k, lm, Ti, Tj, _kt, lt in rows:
        if lm == 0.0 and lt == 0.0:
            continue
        nu[i] += robots[i].minv * (Ji * lm + Ti * lt)
        nu[j] += robots[j].minv * (Jj * lm + Tj * lt)
        if cluster[i] is not cluster[j]:
            merged = cluster[i] | cluster[j]
            for k in merged:
                cluster[k] = merged
    alpha = {}
    for i in ids:
        key = min(cluster[i])
        if key in alpha:
            continue
        mass = {k: 1.0 / robots[k].minv[:3] for k in cluster[i]}
        dv = {k: nu[k][:3] - nu0[k][:3] for k in cluster[i]}
        b = sum(np.sum(mass[k] * nu0[k][:3] * dv[k]) for k in sorted(cluster[i]))
        a = sum(np.sum(mass[k] * dv[k] ** 2) for k in sorted(cluster[i]))
        alpha[key] = min(max(-b / a, 0.0), 1.0) if a > 0 and b + 0.5 * a > 0 else 1.0
    for i in ids:
        nu[i][:3] = nu0[i][:3] + alpha[min(cluster[i])] * (nu[i][:3] - nu0[i][:3])
    for row in rows:
        row[6] *= alpha[min(cluster[row[0]])]
        row[10] *= alpha[min(cluster[row[0]])]
    for _ in range(ph.contact_iterations):
        change = largest = 0.0
        for i in ids:  # both wheels of a robot at once, exactly
            rb = robots[i]
            ce, se = head[i]
            J = np.vstack([rb.wheel_jacobian(0, ce, se), rb.wheel_jacobian(1, ce, se)])
            A = J @ (rb.minv[:, None] * J.T)
            old = lam[i].copy()
            new, clamped[i] = _friction(A, J @ nu[i] - A @ old, rb.grip * h)
            nu[i] += rb.minv * (J.T @ (new - old))
            lam[i] = new
            # (the change is measured on the forward impulses and the total lateral one)
            z_new, z_old = new[[0, 2]].tolist() + [new[1] + new[3]], old[[0, 2]].tolist() + [old[1] + old[3]]
            change = max(change, np.abs(np.subtract(z_new, z_old)).max())
            largest = max(largest, np.abs(z_new).max())
        for row in rows:
            i, j, Ji, Jj, t, k, lm, Ti, Tj, kt, lt = row
            vt = Ti @ nu[i] + Tj @ nu[j]
            bound = rob.shell_friction * lm
            new_t = min(max(lt - vt / kt, -bound), bound)
            if new_t != lt:
                change = max(change, abs(new_t - lt))
                largest = max(largest, abs(new_t))
                nu[i] += robots[i].minv * Ti * (new_t - lt)
                nu[j] += robots[j].minv * Tj * (new_t - lt)
                row[10] = new_t
            vn = Ji @ nu[i] + Jj @ nu[j]
            new = max(lm + (t - vn) / k, 0.0)
            d = new - lm
            if d == 0.0:
                continue
            change = max(change, abs(d))
            largest = max(largest, new)
            row[6] = new
            nu[i] += robots[i].minv * Ji * d
            nu[j] += robots[j].minv * Jj * d
        if change <= SETTLED * largest:
            break
    for i in ids:
        rb, x = robots[i], robots[i].x
        ce, se = head[i]
        dv = nu[i] - nu0[i]
        x[BETA] += h * dv[2]
        c1, s1 = math.cos(x[BETA]), math.sin(x[BETA])
        x[X] += h * dv[0] + rb.dc * (ce - c1)
        x[Y] += h * dv[1] + rb.dc * (se - s1)
        x[Q1] += h * dv[3]
        x[Q2] += h * dv[4]
        slips = [np.linalg.norm(rb.wheel_jacobian(k, ce, se) @ nu[i]) if clamped[i][k] else 0.0
                 for k in (0, 1)]
        stuck = max(slips) <= SLIP_TOL
        x[W1], x[W2] = nu[i][3], nu[i][4]
        if stuck:
            x[U], x[V], x[OM] = rb.r * (x[W1] + x[W2]) / 2, 0.0, rb.r * (x[W1] - x[W2]) / (2 * rb.l)
        else:
            c, s = math.cos(x[BETA]), math.sin(x[BETA])
            vc = nu[i][:2]
            x[U], x[V], x[OM] = vc[0] * c + vc[1] * s, -vc[0] * s + vc[1] * c - nu[i][2] * rb.dc, nu[i][2]
        x[GRIP] = 1.0 if stuck else 0.0
    for row in rows:
        warm[(row[0], row[1])] = np.array([row[6], row[10]])
    for _ in range(ph.position_iterations):
        for i, j, *_ in rows:
            ri, rj = robots[i], robots[j]
            d = rj.x[:2] - ri.x[:2]
            dist = np.linalg.norm(d)
            n = d / dist
            c = dist - D + ph.contact_slop * D
            if c >= 0.0:
                continue
            corr = -0.8 * c / (ri.minv[0] + rj.minv[0])
            ri.x[:2] -= corr * ri.minv[0] * n
            rj.x[:2] += corr * rj.minv[0] * n
