"""The fuel floor's program handed to Clarabel directly, without cvxpy's compilation (about
half of the time of a small program; the MPC's backend).

:func:`solve_clarabel` writes :class:`agents.fuel_program.BlockProgram` in Clarabel's form
min q'z s.t. G z + s = h, s in K: z = [X (6 (n + 1)), F (3 ng), tau (ng), slack_p (nh),
slack_v (nh)] (the slacks only when soft), tau_g >= ||F_g|| the epigraph of each norm; G is
built one cone after the other (:class:`_Rows`). The tests hold it equal to the cvxpy model
(:func:`agents.fuel_program.solve_cvxpy`). Needs the ``opt`` extra (clarabel, scipy).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from agents.fuel_program import BlockProgram, Solution, solution_of


class _Columns(NamedTuple):
    """Where each variable of the Clarabel form starts in z, and its length ``nz``."""

    ix: int  # X, 6 (n + 1)
    jf: int  # F, 3 ng
    jt: int  # tau, ng
    js: int  # slack_p, slack_v, nh each (soft only)
    nz: int

    @classmethod
    def of(cls, n, ng, nh, soft):
        jf = 6 * (n + 1)
        jt = jf + 3 * ng
        js = jt + ng
        return cls(0, jf, jt, js, js + (2 * nh if soft else 0))


class _Rows:
    """G's triplets and h, built one row block (one cone) after the other; ``m`` the rows so
    far."""

    def __init__(self):
        self.rows, self.cols, self.vals, self.h, self.m = [], [], [], [], 0

    def put(self, r, cc, v):
        """G[m + r, cc] = v (broadcast), r relative to the current block's first row."""
        r, cc, v = np.broadcast_arrays(r, cc, v)
        self.rows.append(self.m + r.ravel())
        self.cols.append(cc.ravel())
        self.vals.append(np.asarray(v, dtype=float).ravel())

    def close(self, *h):
        """End the block with its h (its length the block's rows); returns that length."""
        h = np.concatenate([np.asarray(x, dtype=float).ravel() for x in h])
        self.h.append(h)
        self.m += len(h)
        return len(h)

    def matrix(self, nz):
        import scipy.sparse as sp

        return sp.csc_matrix((np.concatenate(self.vals),
                              (np.concatenate(self.rows), np.concatenate(self.cols))),
                             shape=(self.m, nz))


def _put_dynamics(G, z, A, B, c, x0, groups):
    """The zero cone: X_0 = x0; X_{j+1} - A_j X_j - B_j F_{g(j)} = c_j. Returns its rows."""
    n = len(groups)
    r0 = np.arange(6)
    G.put(r0, z.ix + r0, 1.0)
    j = np.arange(n)[:, None, None]
    rr = np.arange(6)[None, :, None]
    base = 6 + 6 * j + rr  # (n, 6, 1)
    G.put(base[:, :, 0], z.ix + 6 * (j[:, :, 0] + 1) + rr[:, :, 0], 1.0)
    G.put(np.broadcast_to(base, (n, 6, 6)), z.ix + 6 * j + np.arange(6)[None, None, :], -A)
    G.put(np.broadcast_to(base, (n, 6, 3)),
          z.jf + 3 * groups[:, None, None] + np.arange(3)[None, None, :], -B)
    return G.close(x0, c)


def _put_bounds(G, z, max_force, ng, nh, soft):
    """The nonnegative cone: +-F <= max_force, and -slack <= 0 when soft. Returns its rows."""
    fi = z.jf + np.arange(3 * ng)
    fmax = np.tile(np.asarray(max_force, dtype=float), ng)
    r = np.arange(3 * ng)
    G.put(r, fi, 1.0)
    G.put(r + 3 * ng, fi, -1.0)
    if not soft:
        return G.close(fmax, fmax)
    G.put(6 * ng + np.arange(2 * nh), z.js + np.arange(2 * nh), -1.0)
    return G.close(fmax, fmax, np.zeros(2 * nh))


def _put_cones(G, z, ng, hold, soft, tol_p, tol_v, p_d):
    """The second-order cones, 4 rows each: (tau_g, F_g) for each force; (tol_p + s_p, p - p_d)
    and (tol_v + s_v, v) for each hold node. Returns their count."""
    g = np.arange(ng)
    G.put(4 * g, z.jt + g, -1.0)
    G.put(4 * g[:, None] + 1 + np.arange(3), z.jf + 3 * g[:, None] + np.arange(3), -1.0)
    G.close(np.zeros(4 * ng))
    nh = len(hold)
    for k, (tol, off, ref) in enumerate(((tol_p, 0, p_d), (tol_v, 3, np.zeros(3)))):
        i = np.arange(nh)
        if soft:
            G.put(4 * i, z.js + k * nh + i, -1.0)
        G.put(4 * i[:, None] + 1 + np.arange(3), z.ix + 6 * hold[:, None] + off + np.arange(3),
              -1.0)
        hh = np.zeros((nh, 4))
        hh[:, 0] = tol
        hh[:, 1:] = -ref
        G.close(hh)
    return ng + 2 * nh


def solve_clarabel(prog: BlockProgram, verbose: bool = False) -> Solution:
    """``prog`` in Clarabel's conic form, solved by Clarabel."""
    import clarabel
    import scipy.sparse as sp

    ng, nh, soft = prog.n_forces, len(prog.hold_nodes), prog.soft
    z = _Columns.of(prog.n, ng, nh, soft)
    q = np.zeros(z.nz)
    q[z.jt:z.js] = prog.weights()
    if soft:
        q[z.js:z.js + nh] = prog.soft_weight
        q[z.js + nh:] = 100.0 * prog.soft_weight
    G = _Rows()
    cones = [clarabel.ZeroConeT(_put_dynamics(G, z, prog.A, prog.B, prog.c, prog.x0,
                                              prog.groups)),
             clarabel.NonnegativeConeT(_put_bounds(G, z, prog.max_force, ng, nh, soft))]
    cones += [clarabel.SecondOrderConeT(4)] * _put_cones(G, z, ng, prog.hold_nodes, soft,
                                                        prog.tol_p, prog.tol_v, prog.p_d)
    settings = clarabel.DefaultSettings()
    settings.verbose = bool(verbose)
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(sp.csc_matrix((z.nz, z.nz)), q, G.matrix(z.nz),
                                    np.concatenate(G.h), cones, settings)
    sol = solver.solve()
    solve_s = time.perf_counter() - t0
    status = str(sol.status)
    if status not in ("Solved", "AlmostSolved"):
        return solution_of(prog, status, None, None, solve_s)
    x = np.asarray(sol.x)
    viol = float(np.max(x[z.js:], initial=0.0)) if soft else 0.0
    return solution_of(prog, "optimal" if status == "Solved" else "optimal_inaccurate",
                       x[z.jf:z.jt].reshape(-1, 3).T, x[:z.jf].reshape(prog.n + 1, 6), solve_s,
                       viol)
