"""The truth's "soft" Coulomb friction (MuJoCo's frictionloss with stiction) in CasADi SX: the
minimizer `simulation.friction.soft_coulomb_acceleration` computes for the Pinocchio plant,
as a FIXED sequence of operations that generated C can run without data-dependent loops.

The problem (the friction module's docstring): q'' minimizes the strictly convex, piecewise
quadratic cost

    1/2 (a - a0)^T M (a - a0) + sum_i h_i(a_i - aref_i),   aref = -b q'  (b: SOFT_VELOCITY_GAIN)

with h_i MuJoCo's Huber-like friction row of limit F_i and softness R_i (soft_regularization),
a0 the frictionless q''. Here every joint is a row; a joint with F_i = 0 contributes nothing
(its zone is never quadratic and its force clip is [0, 0]), so the Coulomb values stay inputs.

How: one solve with every friction row in its quadratic zone (a closer start than a0), then
NEWTON_STEPS Newton steps, each with the Hessian of the current zone pattern (M + diag(1/R_i)
on the quadratic rows, chosen per row by `if_else`) solved by the unrolled Cholesky
factorization, and an EXACT line search along the step (the cost along a ray is a convex
piecewise quadratic: its slope is evaluated at every breakpoint at once and the root is
interpolated between the bracketing ones, no sorting). Once the pattern is the minimizer's, a
full step lands on the minimizer and every later step is zero (the gradient vanishes), so extra
steps cost time but not accuracy. Why not plain pattern iterations (a full step without line
search, the Python plant's first phase): from a cold start they never settle (cycle) in 85 %
of the solves along xarm7's `run`; the line search makes each step decrease the cost, so the
sequence converges.

Measured (`python benchmarks/soft_friction_solve.py`: 400 configurations x 6 speed scales
per robot): over 2400 random states each of xarm7, z1 and panda with --friction 1,0.5
(speeds from 0 to 3 rad/s, some joints exactly at rest, torques gravity compensation plus
0.3 to 10 times F of noise) and the 3001 logged states of each one's 3 s `run`, the worst
difference of q'' from the Python plant's solve, max |q''_k - q''| / max(1 rad/s^2, max |q''|),
is still up to 0.1 after k = 5 steps on random states and up to 3.7 after 4 on run states,
and at rounding from 6 steps on (4e-14 random, 5e-13 run); NEWTON_STEPS = 10 keeps a margin
of 4. The compiled plant end to end (its symbolic M(q) and bias, then this solve) differs by
at most 5e-13. Cost: about 1.7k operations per Newton step, 17.7k per solve for 7 joints, so
an xarm7 ABTTC continuous tick (four solves) evaluates ~113k operations instead of ~48k with
the tanh model; `models.SymbolicPlant` makes the solve one never-inlined function, so the C
code holds it once however many RK4 stages and sub-steps call it.

Units: rad/s^2, N m, kg m^2 (those of the plant).
"""

from __future__ import annotations

import casadi as ca

from adaptive_tracking.compiled.symbolic import cholesky_solve
from adaptive_tracking.simulation.friction import SOFT_VELOCITY_GAIN

NEWTON_STEPS = 10  # fixed; see the module docstring for the measured convergence


def _clip(x, lower, upper):
    """np.clip by fmin/fmax (two operations). It would turn a NaN into a bound, but a NaN r
    comes with a NaN gradient, step and result here, so NaN still reaches q''."""
    return ca.fmin(ca.fmax(x, lower), upper)


def exact_line_search(c0, curvature, r, d, regularization, limit):
    """argmin over alpha >= 0 of phi(alpha) = cost(a + alpha d), from its slope

        phi'(alpha) = c0 + alpha curvature + sum_i d_i clip((r_i + alpha d_i) / R_i, -F_i, F_i),

    nondecreasing and piecewise linear with breakpoints where a row enters or leaves its
    quadratic zone (the friction module's `_line_search`, without sorting): alpha = 0 if
    phi'(0) >= 0; else the root, between the largest breakpoint with phi' < 0 (or 0) and the
    smallest with phi' >= 0, where phi' is linear (no breakpoint lies between them); past the
    last breakpoint every moving row is saturated and phi'' = d^T M d (`curvature`)."""
    scaled_r, scaled_d = r / regularization, d / regularization

    def slope(alpha):
        return c0 + alpha * curvature + ca.dot(d, _clip(scaled_r + alpha * scaled_d, -limit,
                                                         limit))

    band = regularization * limit
    moving = d != 0
    safe = ca.if_else(moving, d, 1.0)
    points = ca.vertcat(ca.if_else(moving, (band - r) / safe, -1.0),
                        ca.if_else(moving, (-band - r) / safe, -1.0))
    lower, upper = ca.SX(0.0), ca.SX(ca.inf)
    for j in range(points.shape[0]):
        point = points[j]
        rising = slope(point) >= 0
        valid = point > 0
        lower = ca.fmax(lower, ca.if_else(ca.logic_and(valid, ca.logic_not(rising)), point, 0.0))
        upper = ca.fmin(upper, ca.if_else(ca.logic_and(valid, rising), point, ca.inf))
    bracketed = upper < ca.inf
    upper = ca.if_else(bracketed, upper, lower + 1.0)  # finite: the unused branch stays finite
    at_lower, at_upper = slope(lower), slope(upper)
    between = lower - (upper - lower) * at_lower / ca.if_else(bracketed, at_upper - at_lower,
                                                               1.0)
    beyond = lower - at_lower / ca.if_else(curvature > 0, curvature, 1.0)
    return ca.if_else(slope(0.0) >= 0, 0.0, ca.if_else(bracketed, between, beyond))


def soft_coulomb_acceleration(M, rhs, dq, regularization, limit, steps: int = NEWTON_STEPS):
    """q'' (SX column) of the soft model: M the true mass matrix (armature included), rhs the
    frictionless torque balance tau - D q' - b(q, q') (so a0 = M^-1 rhs), dq the joint speeds,
    regularization R (n, > 0) and limit F (n, >= 0) per joint. Starts at the minimizer with
    every friction row quadratic (one solve), then `steps` Newton steps with an exact line
    search (module docstring). M (a - a0) is M a - rhs: a0 itself is never formed."""
    aref = -SOFT_VELOCITY_GAIN * dq
    band = regularization * limit
    rows = limit > 0
    inverse_regularization = 1.0 / regularization
    every_row = ca.if_else(rows, inverse_regularization, 0.0)
    a = cholesky_solve(M + ca.diag(every_row), rhs + every_row * aref)
    for _ in range(steps):
        r = a - aref
        quadratic = ca.logic_and(rows, ca.fabs(r) <= band)
        residual = ca.mtimes(M, a) - rhs  # M (a - a0)
        gradient = residual + _clip(r / regularization, -limit, limit)
        hessian = M + ca.diag(ca.if_else(quadratic, inverse_regularization, 0.0))
        d = -cholesky_solve(hessian, gradient)
        Md = ca.mtimes(M, d)
        alpha = exact_line_search(ca.dot(d, residual), ca.dot(Md, d), r, d, regularization,
                                  limit)
        a = a + alpha * d
    return a
