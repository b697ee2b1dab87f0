"""Projection onto a small polytope: ``min ½‖x − x0‖²  s.t.  A x ≤ b`` (SAFETY_SPEC §4).

The Hessian is the identity, so Goldfarb and Idnani's dual active-set method needs no factorisation of
the Hessian: the unconstrained optimum ``x0`` is dual feasible, the most violated row enters, and the
step is ``x0``'s motion along that row's normal projected on the null space of the active rows. The
active rows stay linearly independent, so at most ``n`` are active and every linear system is at most
``n × n`` (n = 3, or 4 with a slack variable). The kernel allocates nothing: callers in a hot loop pass
work arrays; :func:`solve_qp` wraps it for Python callers.
"""

from __future__ import annotations

import numpy as np

from swarmgnc.core.errors import UserError
from swarmgnc.core.jit import njit

OPTIMAL = 0
INFEASIBLE = 1
MAXITER = 2
STATUS_NAMES = ("optimal", "infeasible", "maxiter")

DEFAULT_TOL = 1e-9
DEFAULT_MAX_ITER = 50
# a normal whose part outside the active rows' span is this small (relative) is taken as dependent
_DEPENDENT = 1e-20


@njit
def _solve_small(g, rhs, q, out):
    """Solve the q×q symmetric positive definite system ``g r = rhs`` (g is overwritten) by Gaussian
    elimination with partial pivoting; returns False if it is singular."""
    for c in range(q):
        piv = c
        best = abs(g[c, c])
        for r in range(c + 1, q):
            if abs(g[r, c]) > best:
                best = abs(g[r, c])
                piv = r
        if not best > 1e-300:
            return False
        if piv != c:
            for k in range(q):
                t = g[c, k]
                g[c, k] = g[piv, k]
                g[piv, k] = t
            t = rhs[c]
            rhs[c] = rhs[piv]
            rhs[piv] = t
        for r in range(c + 1, q):
            f = g[r, c] / g[c, c]
            if f != 0.0:
                for k in range(c, q):
                    g[r, k] -= f * g[c, k]
                rhs[r] -= f * rhs[c]
    for c in range(q - 1, -1, -1):
        s = rhs[c]
        for k in range(c + 1, q):
            s -= g[c, k] * out[k]
        out[c] = s / g[c, c]
    return True


@njit
def qp_project(x0, A, b, m, tol, max_iter, x, lam, active, work):
    """Solve ``min ½‖x − x0‖²`` s.t. ``A[:m] x ≤ b[:m]`` for x in Rⁿ, n = ``x0.shape[0]`` ≤ 4.

    Writes the solution into ``x`` (n,) and the multipliers of the rows into ``lam`` (≥ m,; 0 for
    inactive rows). ``active`` is an int64 work array of length ≥ n, ``work`` a float work array of
    shape ≥ (n, 2n + 4). A row counts as satisfied when ``aᵀx − b ≤ tol·max(1, ‖a‖)``.
    Returns ``(status, iterations)``: OPTIMAL, INFEASIBLE (no x satisfies the rows) or MAXITER.
    """
    n = x0.shape[0]
    for k in range(n):
        x[k] = x0[k]
    for i in range(m):
        lam[i] = 0.0
    q = 0
    # work columns: [0:n] Gram matrix, n: right-hand side, n+1: r, n+2: z
    g = work[:, :n]
    z = work[0, n + 2:2 * n + 2]
    it = 0
    while True:
        # most violated row (scaled by its norm so that the tolerance means a distance)
        k_in = -1
        worst = 0.0
        for i in range(m):
            if lam[i] > 0.0:
                continue
            s = 0.0
            nrm = 0.0
            for c in range(n):
                s += A[i, c] * x[c]
                nrm += A[i, c] * A[i, c]
            viol = s - b[i]
            scale = max(1.0, np.sqrt(nrm))
            if viol > tol * scale and viol / scale > worst:
                in_set = False
                for a in range(q):
                    if active[a] == i:
                        in_set = True
                if not in_set:
                    worst = viol / scale
                    k_in = i
        if k_in < 0:
            return OPTIMAL, it
        lam_k = 0.0
        while True:
            it += 1
            if it > max_iter:
                return MAXITER, it
            # r = (N Nᵀ)⁻¹ N a_k,  z = a_k − Nᵀ r
            for a in range(q):
                ra = active[a]
                for c in range(q):
                    rc = active[c]
                    s = 0.0
                    for k in range(n):
                        s += A[ra, k] * A[rc, k]
                    g[a, c] = s
                s = 0.0
                for k in range(n):
                    s += A[ra, k] * A[k_in, k]
                work[a, n] = s
            ok = True
            if q > 0:
                rhs = work[:q, n]
                r = work[:q, n + 1]
                ok = _solve_small(g, rhs, q, r)
            zz = 0.0
            aa = 0.0
            for k in range(n):
                s = A[k_in, k]
                aa += s * s
                if ok:
                    for a in range(q):
                        s -= A[active[a], k] * work[a, n + 1]
                z[k] = s
                zz += s * s
            if not ok:
                # the active rows became dependent by rounding: treat as no progress possible
                return INFEASIBLE, it
            viol = -b[k_in]
            for k in range(n):
                viol += A[k_in, k] * x[k]
            t1 = np.inf
            # with n rows active the null space is {0}: z is rounding only
            if q < n and zz > _DEPENDENT * max(aa, 1e-300) and zz > 0.0:
                t1 = viol / zz
            t2 = np.inf
            j_out = -1
            for a in range(q):
                ra = work[a, n + 1]
                if ra > 0.0:
                    t = lam[active[a]] / ra
                    if t < t2:
                        t2 = t
                        j_out = a
            if t1 == np.inf and t2 == np.inf:
                for a in range(q):
                    lam[active[a]] = 0.0
                return INFEASIBLE, it
            t = min(t1, t2)
            if t1 < np.inf:
                for k in range(n):
                    x[k] -= t * z[k]
            for a in range(q):
                lam[active[a]] -= t * work[a, n + 1]
            lam_k += t
            if t2 < t1:
                # drop the blocking row and take a further step toward the entering one
                lam[active[j_out]] = 0.0
                for a in range(j_out, q - 1):
                    active[a] = active[a + 1]
                q -= 1
            else:
                active[q] = k_in
                q += 1
                lam[k_in] = max(lam_k, 1e-300)
                break


@njit
def _solve_alloc(x0, A, b, tol, max_iter):
    n = x0.shape[0]
    m = A.shape[0]
    x = np.empty(n)
    lam = np.zeros(max(m, 1))
    active = np.zeros(n + 1, dtype=np.int64)
    work = np.zeros((n + 1, 2 * n + 4))
    status, it = qp_project(x0, A, b, m, tol, max_iter, x, lam, active, work)
    return x, lam, status, it


def solve_qp(x0, A, b, tol: float = DEFAULT_TOL, max_iter: int = DEFAULT_MAX_ITER):
    """``min ½‖x − x0‖²`` s.t. ``A x ≤ b``: returns ``(x, status, multipliers, iterations)`` with status
    OPTIMAL, INFEASIBLE or MAXITER. ``x0`` (n,) with n ≤ 4, ``A`` (m, n), ``b`` (m,)."""
    x0 = np.ascontiguousarray(x0, dtype=float).reshape(-1)
    n = x0.shape[0]
    A = np.ascontiguousarray(A, dtype=float).reshape(-1, n)
    b = np.ascontiguousarray(b, dtype=float).reshape(-1)
    if not 1 <= n <= 4:
        raise UserError(f"x0: the solver takes 1 to 4 variables, got {n}")
    if b.shape[0] != A.shape[0]:
        raise UserError(f"b: expected {A.shape[0]} bounds, got {b.shape[0]}")
    if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        raise UserError("x0, A, b: must be finite")
    x, lam, status, it = _solve_alloc(x0, A, b, float(tol), int(max_iter))
    return x, int(status), lam, int(it)
