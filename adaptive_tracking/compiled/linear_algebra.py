"""The right inverse's linear algebra on CasADi SX entries, where the Python path calls LAPACK:
the LU with partial pivoting of a square J_hat (getrf / getrs) and the inverse of J_hat J_hat^T
beyond three rows (potrf / potri, a pose task's 5 or 6 rows). Each records the Python path's
singularity test through the `check` it is given (the compiled laws' SingularityRecorder)
instead of raising; `controllers.inverse` takes them as its `square_solver` and `spd_inverse`
(adaptive_tracking.compiled.laws). Tests compare both with LAPACK, refusals included.

Units: those of J_hat (m/rad, m/m) and its products.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from adaptive_tracking.controllers.inverse import spd_inverse as closed_form_spd_inverse


def lu_solver(J, tolerance: float, check):
    """The SX counterpart of `controllers.inverse.lu_solver`: b -> J^-1 b for a square object
    array J by LU with partial pivoting as LAPACK's getrf pivots (at step k the first row of
    largest |a_ik|, i >= k, swapped with row k; on symbols the choice is an if_else), so the
    factors and the singularity test are the Python path's up to rounding. `check` receives the
    test min |u_kk| > tolerance max(max |u_kk|, 1e-300) (the negation of the Python path's
    refusal, so NaN compares as it does there)."""
    rows = [[ca.SX(value) for value in row] for row in np.asarray(J, dtype=object).tolist()]
    n = len(rows)
    swaps = []  # per step k: the SX index of its pivot row
    for k in range(n):
        best, index = ca.fabs(rows[k][k]), ca.SX(k)
        for i in range(k + 1, n):
            larger = ca.fabs(rows[i][k]) > best
            best = ca.if_else(larger, ca.fabs(rows[i][k]), best)
            index = ca.if_else(larger, i, index)
        swaps.append(index)
        pivot_row = rows[k]
        for i in range(k + 1, n):
            pivot_row = [ca.if_else(index == i, a, b) for a, b in zip(rows[i], pivot_row)]
        for i in range(k + 1, n):
            rows[i] = [ca.if_else(index == i, a, b) for a, b in zip(rows[k], rows[i])]
        rows[k] = pivot_row
        for i in range(k + 1, n):
            factor = rows[i][k] / pivot_row[k]
            rows[i] = ([*rows[i][:k], factor]
                       + [rows[i][j] - factor * pivot_row[j] for j in range(k + 1, n)])
    pivots = [ca.fabs(rows[k][k]) for k in range(n)]
    smallest, largest = pivots[0], pivots[0]
    for value in pivots[1:]:
        smallest, largest = ca.fmin(smallest, value), ca.fmax(largest, value)
    check(ca.logic_not(smallest <= tolerance * ca.fmax(largest, 1e-300)))

    def solve(b):
        y = [ca.SX(value) for value in np.asarray(b, dtype=object).tolist()]
        for k, index in enumerate(swaps):  # the row interchanges, in order (getrs' laswp)
            for i in range(k + 1, n):
                y[k], y[i] = ca.if_else(index == i, y[i], y[k]), ca.if_else(index == i, y[k], y[i])
        for i in range(n):  # L (unit diagonal), then U
            for j in range(i):
                y[i] = y[i] - rows[i][j] * y[j]
        for i in range(n - 1, -1, -1):
            for j in range(i + 1, n):
                y[i] = y[i] - rows[i][j] * y[j]
            y[i] = y[i] / rows[i][i]
        out = np.empty(n, dtype=object)
        for i, value in enumerate(y):
            out[i] = value
        return out

    return solve


def spd_inverse(a, tolerance: float, check):
    """The SX counterpart of `controllers.inverse.spd_inverse` (A^-1 of J J^T): its closed
    forms for m <= 3 as they are; beyond, an unrolled Cholesky factorization (LAPACK's potrf
    there) with the same test, every squared pivot d_j = L_jj^2 above tolerance * trace(A)
    (potrf's info != 0, a pivot <= 0, fails it too), recorded by `check`, and the inverse
    L^-T L^-1."""
    m = a.shape[0]
    if m <= 3:
        return closed_form_spd_inverse(a, tolerance, check)
    entries = [[ca.SX(value) for value in row] for row in np.asarray(a, dtype=object).tolist()]
    trace = entries[0][0]
    for i in range(1, m):
        trace = trace + entries[i][i]
    L = [[ca.SX(0)] * m for _ in range(m)]
    well_posed = ca.SX(1)
    for j in range(m):
        pivot = entries[j][j]
        for k in range(j):
            pivot = pivot - L[j][k] * L[j][k]
        well_posed = ca.logic_and(well_posed, pivot > tolerance * trace)
        L[j][j] = ca.sqrt(pivot)
        for i in range(j + 1, m):
            total = entries[i][j]
            for k in range(j):
                total = total - L[i][k] * L[j][k]
            L[i][j] = total / L[j][j]
    check(well_posed)
    inverse_L = [[ca.SX(0)] * m for _ in range(m)]  # L^-1, lower triangular
    for j in range(m):
        inverse_L[j][j] = 1.0 / L[j][j]
        for i in range(j + 1, m):
            total = ca.SX(0)
            for k in range(j, i):
                total = total - L[i][k] * inverse_L[k][j]
            inverse_L[i][j] = total / L[i][i]
    out = np.empty((m, m), dtype=object)
    for i in range(m):
        for j in range(i + 1):
            total = ca.SX(0)
            for k in range(i, m):
                total = total + inverse_L[k][i] * inverse_L[k][j]
            out[i, j] = out[j, i] = total
    return out
