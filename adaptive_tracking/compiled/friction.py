"""The truth's "soft" Coulomb friction (MuJoCo's frictionloss with stiction) in CasADi: the
minimizer `simulation.friction.soft_coulomb_acceleration` computes for the Pinocchio plant, as
a bounded sequence of CasADi operations (SX steps, chained by conditional calls that stop them
once settled) that generated C runs without data-dependent loops.

The problem (the friction module's docstring): q'' minimizes the strictly convex, piecewise
quadratic cost

    1/2 (a - a0)^T M (a - a0) + sum_i h_i(a_i - aref_i),   aref = -b q'  (b: SOFT_VELOCITY_GAIN)

with h_i MuJoCo's Huber-like friction row of limit F_i and softness R_i (soft_regularization),
a0 the frictionless q''. Here every joint is a row; a joint with F_i = 0 contributes nothing
(its zone is never quadratic and its force clip is [0, 0]), so the Coulomb values stay inputs.

How: one solve with every friction row in its quadratic zone (a closer start than a0), then
at most NEWTON_STEPS Newton steps, each with the Hessian of the current zone pattern (M +
diag(1/R_i) on the quadratic rows, chosen per row by `if_else`) solved by the unrolled Cholesky
factorization, and an EXACT line search along the step (the cost along a ray is a convex
piecewise quadratic: its slope is evaluated at every breakpoint at once and the root is
interpolated between the bracketing ones, no sorting). Once the pattern is the minimizer's, a
full step lands on the minimizer and every later step is zero (the gradient vanishes), so the
compiled solve (`soft_coulomb_solver`) skips the remaining steps once a step left every row's
zone unchanged (settled: the same test that ends the Python plant's pattern iterations); each
step is a conditional call in the generated C, so a skipped step costs a branch. Why not plain
pattern iterations (a full step without line search, the Python plant's first phase): from a
cold start they never settle (cycle) in 85 % of the solves along xarm7's `run`; the line
search makes each step decrease the cost, so the sequence converges.

Measured (`python benchmarks/soft_friction_solve.py`: 400 configurations x 6 speed scales
per robot): over 2400 random states each of xarm7, z1 and panda with --friction 1,0.5
(speeds from 0 to 3 rad/s, some joints exactly at rest, torques gravity compensation plus
0.3 to 10 times F of noise) and the 3001 logged states of each one's 3 s `run`, the worst
difference of q'' from the Python plant's solve, max |q''_k - q''| / max(1 rad/s^2, max |q''|),
is still up to 0.1 after k = 5 fixed steps on random states and up to 3.7 after 4 on run
states, and at rounding from 6 steps on (4e-14 random, 5e-13 run); NEWTON_STEPS = 10 keeps a
margin of 4. The settled solve runs 1.8-2.4 Newton steps on average (at most 6, none of the
16,206 states reached the cap; 2-17 % needed none) and differs from the Python plant by at most
5e-13, end to end with the compiled plant's symbolic M(q) and bias. Cost: about 1.7k
operations per Newton step run; on the throughput study's soft-friction cases (panda and ur5,
0.5 N m on every joint, 10 s) the skipped steps took the simulation from 0.8-1.4 s to 0.26-0.38 s,
that of the frictionless truth. `models.SymbolicPlant` makes the solve one never-inlined
function, so the C code holds it once however many RK4 stages and sub-steps call it.

Units: rad/s^2, N m, kg m^2 (those of the plant).
"""

from __future__ import annotations

import casadi as ca

from adaptive_tracking.compiled.symbolic import cholesky_solve
from adaptive_tracking.simulation.friction import SOFT_VELOCITY_GAIN

NEWTON_STEPS = 10  # the cap; see the module docstring for the measured convergence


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


def _zones(a, aref, band, rows):
    """Each row's zone at q'' = a: +1 / -1 saturated at +F / -F, 0 quadratic (and 0 on a row
    without friction), the Python plant's `zones_of`."""
    r = a - aref
    return ca.if_else(rows, ca.if_else(r > band, 1.0, ca.if_else(r < -band, -1.0, 0.0)), 0.0)


def _same(first, second):
    """1 where two zone vectors agree in every row, else 0 (an SX scalar)."""
    agree = ca.SX(1)
    for i in range(first.shape[0]):
        agree = ca.logic_and(agree, first[i] == second[i])
    return agree


def _start(M, rhs, aref, regularization, rows):
    """The minimizer with every friction row in its quadratic zone (one solve)."""
    every_row = ca.if_else(rows, 1.0 / regularization, 0.0)
    return cholesky_solve(M + ca.diag(every_row), rhs + every_row * aref)


def _newton_step(a, M, rhs, aref, regularization, limit, rows):
    """One Newton step from a with the Hessian of a's zone pattern and an exact line search."""
    r = a - aref
    quadratic = ca.logic_and(rows, ca.fabs(r) <= regularization * limit)
    residual = ca.mtimes(M, a) - rhs  # M (a - a0)
    gradient = residual + _clip(r / regularization, -limit, limit)
    hessian = M + ca.diag(ca.if_else(quadratic, 1.0 / regularization, 0.0))
    d = -cholesky_solve(hessian, gradient)
    Md = ca.mtimes(M, d)
    alpha = exact_line_search(ca.dot(d, residual), ca.dot(Md, d), r, d, regularization, limit)
    return a + alpha * d


def soft_coulomb_acceleration(M, rhs, dq, regularization, limit, steps: int = NEWTON_STEPS):
    """q'' (SX column) of the soft model after exactly `steps` Newton steps: M the true mass
    matrix (armature included), rhs the frictionless torque balance tau - D q' - b(q, q') (so
    a0 = M^-1 rhs), dq the joint speeds, regularization R (n, > 0) and limit F (n, >= 0) per
    joint. Starts at the minimizer with every friction row quadratic (one solve), then `steps`
    Newton steps with an exact line search (module docstring). M (a - a0) is M a - rhs: a0
    itself is never formed. `soft_coulomb_solver` is the same sequence stopped once settled
    (what the compiled plant runs); this fixed form measures the convergence per step count."""
    aref = -SOFT_VELOCITY_GAIN * dq
    rows = limit > 0
    a = _start(M, rhs, aref, regularization, rows)
    for _ in range(steps):
        a = _newton_step(a, M, rhs, aref, regularization, limit, rows)
    return a


def soft_coulomb_solver(n: int, steps: int = NEWTON_STEPS) -> ca.Function:
    """The compiled plant's soft Coulomb solve for n joints, a never-inlined CasADi function
    (M, rhs, dq, R, F) -> q'': the sequence of `soft_coulomb_acceleration` (start, then at
    most `steps` Newton steps), each step skipped once the iterate has SETTLED. Settled: a
    Newton step left every row in its zone (the same +1 / 0 / -1 pattern before and after it).
    The cost is then one quadratic along the whole step (a zone is an interval, so a row in the
    same zone at both ends stays in it between them), the step is its full Newton step and ends
    at that quadratic's minimizer, which lies in the pattern: the gradient vanishes there, so it
    is the unique minimizer, and every further step would only move it by rounding (the Python
    plant stops its pattern iterations on the same test). The start is settled when its own
    pattern is all-quadratic. Each step is a conditional call (`Function.if_else`): the
    generated C skips the settled ones instead of computing them and discarding the result."""
    symbols = [ca.SX.sym(name, *shape) for name, shape in (
        ("a", (n, 1)), ("M", (n, n)), ("rhs", (n, 1)), ("dq", (n, 1)), ("R", (n, 1)),
        ("F", (n, 1)))]
    a, M, rhs, dq, regularization, limit = symbols
    aref = -SOFT_VELOCITY_GAIN * dq
    band = regularization * limit
    rows = limit > 0
    start = _start(M, rhs, aref, regularization, rows)
    begin = ca.Function("at_soft_start", symbols[1:], [
        start, _same(_zones(start, aref, band, rows), ca.SX.zeros(n))])
    moved = _newton_step(a, M, rhs, aref, regularization, limit, rows)
    newton = ca.Function("at_soft_newton", symbols, [
        moved, _same(_zones(a, aref, band, rows), _zones(moved, aref, band, rows))])
    keep = ca.Function("at_soft_keep", symbols, [a, ca.SX(1)])
    step_unless_settled = ca.Function.if_else("at_soft_step", keep, newton)
    inputs = [ca.MX.sym(name, *shape) for name, shape in (
        ("M", (n, n)), ("rhs", (n, 1)), ("dq", (n, 1)), ("R", (n, 1)), ("F", (n, 1)))]
    acceleration, settled = begin(*inputs)
    for _ in range(steps):
        acceleration, settled = step_unless_settled(settled, acceleration, *inputs)
    return ca.Function("at_soft_coulomb", inputs, [acceleration], ["M", "rhs", "dq", "R", "F"],
                       ["ddq"], {"never_inline": True})
