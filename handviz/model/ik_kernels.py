"""Compiled damped least squares for inverse kinematics: the whole iteration in one loop.

Each iteration is the forward kinematics of one pose (:mod:`handviz.model.fk_kernels`), its
Jacobian tables, the rows of the targeted joints and their second derivatives
(:mod:`handviz.model.jacobian_kernels`), and a damped Newton (or Gauss-Newton) step inside the
parameter box, solved by a small Cholesky factorisation. Compiled because a solve is tens of
such iterations and the goal is a millisecond: in NumPy each iteration alone costs more.
:mod:`handviz.model.ik` validates the input, chooses what is free and where to start, and calls
:func:`solve_starts`.
"""

from __future__ import annotations

import numba
import numpy as np

from handviz.model.fk_kernels import frame_loop, joint_loop
from handviz.model.jacobian_kernels import point_hessian_dot, point_rows, pose_tables

#: How a start ended: the iteration limit, every target within the tolerance, or a stationary
#: point inside the box (no step lowers the cost: the best the free parameters reach from there).
LIMIT, REACHED, STATIONARY = 0, 1, 2

_LAMBDA0, _LAMBDA_MIN, _LAMBDA_MAX = 1e-3, 1e-9, 1e10


@numba.njit(cache=True)
def _evaluate(theta, columns, slot, joints_idx, targets, sqrt_w, kin, work, r, jac, second):
    """Residuals r (3K) = sqrt(w) (p - target), their Jacobian (3K, n) over ``columns`` and the
    second-order part of the cost's Hessian, sum r . d2 p (n, n); returns the cost."""
    (mcp_x, mcp_z, third, ypr, mcp_rest, second_rest, dip_rest, lengths, dip_per_pip,
     finger_segments, pitch_index, chain_line, chain_param, chain_mult, chain_len,
     joint_segment) = kin  # fmt: skip
    frames, joints, lines, tables = work
    t2 = theta.reshape(1, theta.shape[0])
    frame_loop(t2, mcp_x, mcp_z, third, ypr, mcp_rest, second_rest, dip_rest, dip_per_pip, frames)
    joint_loop(t2, mcp_x, mcp_z, third, ypr, mcp_rest, lengths, 1.0 + dip_per_pip, joints)
    pose_tables(theta, frames[0], finger_segments, pitch_index, mcp_rest, second_rest, dip_rest,
                chain_line, chain_param, chain_mult, chain_len, lines, tables)  # fmt: skip
    second[:] = 0.0
    cost = 0.0
    for k in range(joints_idx.shape[0]):
        n = joints_idx[k]
        segment = joint_segment[n]
        p = joints[0, n]
        point_rows(tables, segment, p[0], p[1], p[2], columns, jac, 3 * k)
        rk = r[3 * k : 3 * k + 3]
        for d in range(3):
            rk[d] = sqrt_w[k] * (p[d] - targets[k, d])
            cost += rk[d] * rk[d]
            for c in range(columns.shape[0]):
                jac[3 * k + d, c] *= sqrt_w[k]
        point_hessian_dot(lines, chain_line, chain_param, chain_mult, chain_len, segment, p,
                          rk * sqrt_w[k], slot, second)  # fmt: skip
    return cost


@numba.njit(cache=True, inline="always")
def _all_reached(r, sqrt_w, tolerance):
    for k in range(sqrt_w.shape[0]):
        d2 = r[3 * k] ** 2 + r[3 * k + 1] ** 2 + r[3 * k + 2] ** 2
        if d2 > (tolerance * sqrt_w[k]) ** 2:
            return False
    return True


@numba.njit(cache=True)
def _cholesky_solve(a, b, n):
    """Solve a x = b in place (x in b) for a symmetric positive definite a; False if not."""
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if s <= 0.0:
            return False
        a[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / a[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * b[k]
        b[i] = s / a[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= a[k, i] * b[k]
        b[i] = s / a[i, i]
    return True


@numba.njit(cache=True)
def solve_one(
    theta,  # (21,) the start, in the box; overwritten with the result
    columns,  # (n,) indices of the free parameters
    lower,  # (21,)
    upper,  # (21,)
    damping,  # (n,) the damping's scale per free parameter (mm^2 per unit^2)
    joints_idx,  # (K,) targeted joints (JOINT_NAMES indices)
    targets,  # (K, 3) their targets, mm
    sqrt_w,  # (K,) square roots of the weights
    tolerance,  # mm: a target is reached within it
    max_iterations,
    max_step,  # mm (a degree counts as sqrt(damping) mm): the longest step taken
    kin,  # the kinematic constants (see handviz.model.ik)
):
    """Levenberg-Marquardt from one start: (iterations, how it ended, final cost)."""
    n, m = columns.shape[0], 3 * joints_idx.shape[0]
    work = (np.empty((1, 15, 4, 4)), np.empty((1, 20, 3)), np.empty((22, 6)),
            np.empty((15, 6, theta.shape[0])))  # fmt: skip
    slot = np.full(theta.shape[0], -1)
    for i in range(n):
        slot[columns[i]] = i
    r, r_t = np.empty(m), np.empty(m)
    jac, jac_t = np.empty((m, n)), np.empty((m, n))
    second, second_t = np.empty((n, n)), np.empty((n, n))
    grad, step = np.empty(n), np.empty(n)
    a = np.empty((n, n))
    hold = np.zeros(n, dtype=np.bool_)
    trial = theta.copy()
    cost = _evaluate(theta, columns, slot, joints_idx, targets, sqrt_w, kin, work, r, jac, second)
    lam = _LAMBDA0
    for it in range(max_iterations + 1):
        if _all_reached(r, sqrt_w, tolerance):
            return it, REACHED, cost
        if it == max_iterations:
            break
        for i in range(n):
            s = 0.0
            for q in range(m):
                s += jac[q, i] * r[q]
            grad[i] = s
            c = columns[i]
            # a parameter on a bound that the descent pushes outwards stays there
            hold[i] = (theta[c] <= lower[c] and s > 0.0) or (theta[c] >= upper[c] and s < 0.0)
        # Newton's step on the full Hessian J^T J + sum r . d2 p where that is positive definite
        # (it is near a minimum: far targets converge quadratically, not linearly as
        # Gauss-Newton's do when the residual stays large), else Gauss-Newton's
        newton = True
        solved = True
        while True:
            for i in range(n):
                for j in range(i + 1):
                    if hold[i] or hold[j]:
                        v = 1.0 if i == j else 0.0
                    else:
                        v = second[i, j] if newton else 0.0
                        for q in range(m):
                            v += jac[q, i] * jac[q, j]
                        if i == j:
                            v += lam * damping[i]
                    a[i, j] = v
                    a[j, i] = v
                step[i] = 0.0 if hold[i] else -grad[i]
            if not _cholesky_solve(a, step, n):
                if newton:
                    newton = False
                    continue
                solved = False  # J^T J + lam D too ill-conditioned: damp more
                break
            # a step may still point out of the box from a bound: hold those, solve again
            more = False
            for i in range(n):
                c = columns[i]
                if not hold[i] and (
                    (theta[c] <= lower[c] and step[i] < 0.0)
                    or (theta[c] >= upper[c] and step[i] > 0.0)
                ):
                    hold[i] = True
                    more = True
            if not more:
                break
        if not solved:
            lam *= 4.0
            if lam > _LAMBDA_MAX:
                return it + 1, STATIONARY, cost
            continue
        size = 0.0
        for i in range(n):
            size = max(size, abs(step[i]) * np.sqrt(damping[i]))
        if size <= 1e-9:  # under a nanometre: nowhere left to go
            return it + 1, STATIONARY, cost
        if size > max_step:  # a trust region: far from the solution the linear model misleads
            for i in range(n):
                step[i] *= max_step / size
        trial[:] = theta
        for i in range(n):
            c = columns[i]
            trial[c] = min(max(theta[c] + step[i], lower[c]), upper[c])
        cost_t = _evaluate(trial, columns, slot, joints_idx, targets, sqrt_w, kin, work, r_t,
                           jac_t, second_t)  # fmt: skip
        if cost_t < cost:
            small = cost - cost_t <= 1e-12 * cost + 1e-18
            theta[:] = trial
            cost = cost_t
            r, r_t = r_t, r
            jac, jac_t = jac_t, jac
            second, second_t = second_t, second
            lam = max(lam / 3.0, _LAMBDA_MIN)
            if small:
                return it + 1, STATIONARY, cost
        else:
            lam *= 4.0
            if lam > _LAMBDA_MAX:
                return it + 1, STATIONARY, cost
    return max_iterations, LIMIT, cost


@numba.njit(cache=True)
def solve_starts(
    thetas,  # (B, 21) starts, each overwritten with its result
    columns,
    lower,
    upper,
    damping,
    joints_idx,
    targets,
    sqrt_w,
    tolerance,
    max_iterations,
    max_step,
    kin,
    until_reached,  # stop after the first start that reaches every target
    iterations,  # (B,) out
    status,  # (B,) out
    costs,  # (B,) out; starts not run (after one reached) get +inf
):
    """:func:`solve_one` from each of B starts in turn."""
    iterations[:] = 0
    status[:] = LIMIT
    costs[:] = np.inf
    for b in range(thetas.shape[0]):
        it, st, cost = solve_one(thetas[b], columns, lower, upper, damping, joints_idx, targets,
                                 sqrt_w, tolerance, max_iterations, max_step, kin)  # fmt: skip
        iterations[b], status[b], costs[b] = it, st, cost
        if until_reached and st == REACHED:
            break
