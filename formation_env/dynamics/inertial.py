"""The 6-DOF model a second time, in the Earth-centred-inertial representation (seed section 3.4,
eq. 34-37, with docs/model.md corrections 17-19), built on the LVLH Euler-Lagrange model of
:mod:`formation_env.dynamics.model`.

Coordinates and velocities
--------------------------
``gamma = [p^i; q]`` (7,): the relative position in ECI components, ``p^i = R^i_l p``, and the
relative quaternion ``q = q_r`` (follower body relative to leader body, as in the LVLH state).

The seed writes ``p^i_dot = R^i_l v`` (3.4.1). That omits the transport term (correction 18): ``v``
is the rate of the LVLH *components* of ``p``, and the LVLH frame turns at ``w`` (its angular
velocity relative to ECI, LVLH axes, from :func:`~formation_env.dynamics.model.leader_kinematics`)::

    p^i_dot = R^i_l (v + w x p).

With the LVLH model's ``x2 = [v; w_r]`` the kinematics are therefore *affine*,
``gamma_dot = J x2 + J [w x p; 0]``. **Design choice:** the inertial representation uses the
inertial relative velocity instead of ``v``::

    x2_i = [v_i; w_r],   v_i = v + w x p   (the inertial rate of p, in LVLH components)
    gamma_dot = J x2_i,  J = blkdiag(R^i_l, T(q))                    (7 x 6, exactly linear)

so that the seed's derivation goes through verbatim. The change of variables
``x2_i = x2 + K [p; 0]`` with ``K = blkdiag(S(w), 0_3)`` turns the LVLH equations
``M x2_dot + C x2 + D [p; 0] + n = U + W`` into the same Euler-Lagrange form in ``x2_i``::

    M x2_i_dot + C_i x2_i + D_i [p; 0] + n = U + W,
    C_i = C - M K,   D_i = D - M K_dot - C_i K,

built from the model's own ``M, C, D, n, U, W``. Written out, ``C_i = blkdiag(m_f S(w), Cr)``
(still skew-symmetric: C_i does no work) and ``D_i = blkdiag(m_f mu / r_f^3 I, 0)`` (now
symmetric): the translational part is Newton's relative two-body equation in a rotating basis.
Functions :func:`transport` and :func:`inertial_velocity` give the map between ``x2`` and ``x2_i``.

The inertial representation (eq. 34-37)
---------------------------------------
::

    J_dagger = (J^T J)^-1 J^T = blkdiag(R^l_i, 4 T(q)^T)      (34)  (correction 19: 4 T^T, not T^T)
    x2_i = J_dagger gamma_dot                                (35)
    x2_i_dot = J_dagger_dot gamma_dot + J_dagger gamma_ddot   (36)
    J_dagger_dot = blkdiag(-S(w) R^l_i, 4 T(q_dot)^T)

    M_g gamma_ddot + C_g gamma_dot + D_g gamma + n_g = J_dagger^T U + J_dagger^T W
    M_g = J_dagger^T M J_dagger,  C_g = J_dagger^T (C_i J_dagger + M J_dagger_dot),
    D_g = J_dagger^T D_i J_dagger,  n_g = J_dagger^T n

(``D_g gamma = J_dagger^T D_i [p; 0]`` because ``T(q)^T q = 0``: correction 17's reading of the
seed's "J_dagger^T D gamma".) Properties, all tested in ``tests/dynamics/test_inertial.py``:
``J_dagger J = I_6`` (the printed ``T^T`` gives ``blkdiag(I_3, I_3 / 4)``); ``M_g`` is symmetric
positive SEMI-definite with null space ``span([0; q])`` (eigenvalues ``m_f`` x3, ``4 eig(J_f)``,
0); ``M_g_dot = J_dagger_dot^T M J_dagger + J_dagger^T M J_dagger_dot = C_g + C_g^T``;
``M_g_dot - 2 C_g`` is skew-symmetric (37); ``C_g`` itself is not.

``M_g`` is singular, so the dynamic equation fixes ``gamma_ddot`` only modulo ``[0; q]``; that
component is fixed by the unit-norm constraint ``d^2/dt^2 |q|^2 = 0``, i.e.
``q^T q_ddot = -|q_dot|^2`` (:func:`gamma_ddot` solves both together). The matrices depend on time
through the leader (``R^i_l``, ``w``, ``w_dot``) and on the seed's ``nu_dot, w_r, r_f`` besides
``gamma``: the kinematic matrices take ``R^i_l``, ``w``, ``q`` explicitly; the dynamic terms take
the LVLH state ``x`` (n, 26) (or the inertial state ``z``, below) and the parameter vector, and
evaluate the LVLH model there.

Inertial state ``z`` (n, 27): ``z[:, :13]`` the leader (as ``x[:, :13]``, see
:mod:`~formation_env.dynamics.layout`), ``z[:, 13:20] = gamma``, ``z[:, 20:27] = gamma_dot``.
Quaternions are assumed unit (``J_dagger`` is the pseudo-inverse only for ``|q| = 1``). All
functions are batch-first; SI units (m, s, kg, N, N m, rad).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_T, skew
from formation_env.dynamics.integrators import (
    as_batch,
    density_bodies,
    derivative,
    solve_across_bands,
)
from formation_env.dynamics.model import leader_kinematics, system_matrices

LEADER = slice(0, 13)
GAMMA = slice(13, 20)
GAMMA_DOT = slice(20, 27)
INERTIAL_STATE_SIZE = 27


def _mv(A, x):
    return np.einsum("...ij,...j->...i", A, x)


def _mT(A):
    return np.swapaxes(A, -1, -2)


def _blkdiag(A, B):
    """blkdiag of (n, a, b) and (n, c, d) -> (n, a + c, b + d)."""
    n = A.shape[0]
    out = np.zeros((n, A.shape[1] + B.shape[1], A.shape[2] + B.shape[2]))
    out[:, : A.shape[1], : A.shape[2]] = A
    out[:, A.shape[1] :, A.shape[2] :] = B
    return out


# --- kinematics (eq. 34-36) ------------------------------------------------------------------
def kinematic_matrix(R_il, q):
    """J = blkdiag(R^i_l, T(q)) (n, 7, 6): gamma_dot = J x2_i (3.4.3).

    ``R_il`` (n, 3, 3) LVLH -> ECI, ``q`` (n, 4) the relative quaternion.
    """
    return _blkdiag(np.asarray(R_il, dtype=float), quat_T(q))


def kinematic_matrix_dot(R_il, w, q, q_dot):
    """J_dot = blkdiag(R^i_l S(w), T(q_dot)) (n, 7, 6); ``w`` (n, 3) the LVLH rate [rad/s]."""
    return _blkdiag(np.asarray(R_il, dtype=float) @ skew(w), quat_T(q_dot))


def kinematic_pinv(R_il, q, printed=False):
    """J_dagger = (J^T J)^-1 J^T = blkdiag(R^l_i, 4 T(q)^T) (n, 6, 7), eq. (34) per correction 19.

    ``printed=True`` returns the seed's printed blkdiag(R^l_i, T(q)^T), which is NOT a left
    inverse (J_dagger J = blkdiag(I_3, I_3 / 4)); it is kept for the test that shows it.
    """
    k = 1.0 if printed else 4.0
    return _blkdiag(_mT(np.asarray(R_il, dtype=float)), k * _mT(quat_T(q)))


def kinematic_pinv_dot(R_il, w, q_dot):
    """J_dagger_dot = blkdiag(-S(w) R^l_i, 4 T(q_dot)^T) (n, 6, 7), as in eq. (36).

    Uses d/dt R^i_l = R^i_l S(w) and the linearity of T in q.
    """
    return _blkdiag(-skew(w) @ _mT(np.asarray(R_il, dtype=float)), 4.0 * _mT(quat_T(q_dot)))


def transport(x, prm, kin=None):
    """The LVLH transport velocity [w x p; 0] (n, 6) [m/s, rad/s] that the seed omits
    (correction 18).

    ``x2_i = x2 + transport``, and ``gamma_dot = J x2 + J transport``.
    """
    x, _, prm = _batch(x, prm)
    kin = leader_kinematics(x, prm) if kin is None else kin
    out = np.zeros((x.shape[0], 6))
    out[:, :3] = np.cross(kin["w"], x[:, L.P])
    return out


def inertial_velocity(x, prm, kin=None):
    """x2_i = [v + w x p; w_r] (n, 6): the velocities of the inertial representation."""
    x, _, prm = _batch(x, prm)
    return np.concatenate([x[:, L.V], x[:, L.W_R]], -1) + transport(x, prm, kin)


def to_inertial(x, prm):
    """The inertial state z (n, 27) = [leader; gamma; gamma_dot] of LVLH states x (n, 26)."""
    x, _, prm = _batch(x, prm)
    kin = leader_kinematics(x, prm)
    q = x[:, L.Q_R]
    J = kinematic_matrix(kin["R_il"], q)
    gamma = np.concatenate([_mv(kin["R_il"], x[:, L.P]), q], -1)
    z = np.empty((x.shape[0], INERTIAL_STATE_SIZE))
    z[:, LEADER] = x[:, LEADER]
    z[:, GAMMA] = gamma
    z[:, GAMMA_DOT] = _mv(J, inertial_velocity(x, prm, kin))
    return z


def from_inertial(z, prm):
    """The LVLH states x (n, 26) of inertial states z (n, 27): p = R^l_i p^i, q_r = q,
    x2_i = J_dagger gamma_dot (35), v = v_i - w x p, w_r = 4 T(q)^T q_dot."""
    z = np.atleast_2d(np.asarray(z, dtype=float))
    n = z.shape[0]
    prm = np.broadcast_to(np.asarray(prm, dtype=float), (n, L.PARAM_SIZE))
    x = np.zeros((n, L.STATE_SIZE))
    x[:, LEADER] = z[:, LEADER]
    kin = leader_kinematics(x, prm)
    gamma, gdot = z[:, GAMMA], z[:, GAMMA_DOT]
    Jd = kinematic_pinv(kin["R_il"], gamma[:, 3:])
    x2_i = _mv(Jd, gdot)
    p = _mv(_mT(kin["R_il"]), gamma[:, :3])
    x[:, L.P] = p
    x[:, L.Q_R] = gamma[:, 3:]
    x[:, L.V] = x2_i[:, :3] - np.cross(kin["w"], p)
    x[:, L.W_R] = x2_i[:, 3:]
    return x


# --- the dynamic equation -------------------------------------------------------------------
def _batch(x, prm, u=None):
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = x.shape[0]
    prm = np.broadcast_to(np.asarray(prm, dtype=float), (n, L.PARAM_SIZE))
    u = np.zeros((n, 6)) if u is None else np.broadcast_to(np.asarray(u, dtype=float), (n, 6))
    return x, u, prm


def inertial_matrices(x, u, prm):
    """The terms of the inertial representation at LVLH states x (n, 26), inputs u (n, 6).

    Returns a dict:

    * ``gamma``, ``gamma_dot`` (n, 7); ``x2_i`` (n, 6) = J_dagger gamma_dot (35);
    * ``J`` (n, 7, 6), ``J_dot`` (n, 7, 6), ``Jd`` = J_dagger (n, 6, 7) (34), ``Jd_dot`` (n, 6, 7);
    * ``C_i``, ``D_i`` (n, 6, 6): the LVLH model's C and D for the velocities x2_i;
    * ``M_g``, ``C_g``, ``D_g``, ``M_g_dot`` (n, 7, 7): J_dagger^T M J_dagger,
      J_dagger^T (C_i J_dagger + M J_dagger_dot), J_dagger^T D_i J_dagger, and
      J_dagger_dot^T M J_dagger + J_dagger^T M J_dagger_dot (the seed's M_gamma_dot, before 37);
    * ``n_g``, ``U_g``, ``W_g`` (n, 7): J_dagger^T n, J_dagger^T U [N, N m], J_dagger^T W;
    * ``lvlh``: the :func:`~formation_env.dynamics.model.system_matrices` dict it was built on.
    """
    x, u, prm = _batch(x, prm, u)
    sm = system_matrices(x, u, prm)
    kin = sm["kin"]
    R_il, w, w_dot = kin["R_il"], kin["w"], kin["w_dot"]
    n_env = x.shape[0]
    M, C, D = sm["M"], sm["C"], sm["D"]
    K = np.zeros((n_env, 6, 6))
    K[:, :3, :3] = skew(w)
    K_dot = np.zeros((n_env, 6, 6))
    K_dot[:, :3, :3] = skew(w_dot)
    C_i = C - M @ K
    D_i = D - M @ K_dot - C_i @ K

    q, w_r = x[:, L.Q_R], x[:, L.W_R]
    q_dot = _mv(quat_T(q), w_r)
    x2_i = inertial_velocity(x, prm, kin)
    J = kinematic_matrix(R_il, q)
    Jd = kinematic_pinv(R_il, q)
    Jd_dot = kinematic_pinv_dot(R_il, w, q_dot)
    JdT = _mT(Jd)
    M_g = JdT @ M @ Jd
    return {
        "gamma": np.concatenate([_mv(R_il, x[:, L.P]), q], -1),
        "gamma_dot": _mv(J, x2_i),
        "x2_i": x2_i,
        "J": J,
        "J_dot": kinematic_matrix_dot(R_il, w, q, q_dot),
        "Jd": Jd,
        "Jd_dot": Jd_dot,
        "C_i": C_i,
        "D_i": D_i,
        "M_g": M_g,
        "C_g": JdT @ (C_i @ Jd + M @ Jd_dot),
        "D_g": JdT @ D_i @ Jd,
        "M_g_dot": _mT(Jd_dot) @ M @ Jd + JdT @ M @ Jd_dot,
        "n_g": _mv(JdT, sm["n"]),
        "U_g": _mv(JdT, sm["U"]),
        "W_g": _mv(JdT, sm["W"]),
        "lvlh": sm,
    }


def gamma_ddot(z, u, prm, terms=None, x=None):
    """gamma_ddot (n, 7) from M_g gamma_ddot = U_g + W_g - C_g gamma_dot - D_g gamma - n_g.

    ``z`` (n, 27) inertial states. M_g has the null vector a = [0; q] / |q|, and the right-hand
    side lies in range(J_dagger^T), orthogonal to it: the equation fixes gamma_ddot up to a
    multiple of a, which the unit-norm constraint a^T gamma_ddot = -|q_dot|^2 / |q| supplies. Both
    are solved together as (M_g + a a^T) gamma_ddot = rhs - a |q_dot|^2 / |q| (nonsingular).
    ``terms`` (a dict) receives the :func:`inertial_matrices` evaluated at z; ``x`` may pass
    ``from_inertial(z, prm)`` when the caller has it.
    """
    z = np.atleast_2d(np.asarray(z, dtype=float))
    x = from_inertial(z, prm) if x is None else x
    t = inertial_matrices(x, u, prm)
    gamma, gdot = z[:, GAMMA], z[:, GAMMA_DOT]
    rhs = t["U_g"] + t["W_g"] - _mv(t["C_g"], gdot) - _mv(t["D_g"], gamma) - t["n_g"]
    qn = np.linalg.norm(gamma[:, 3:], axis=-1)
    a = np.zeros_like(gamma)
    a[:, 3:] = gamma[:, 3:] / qn[:, None]
    c = -np.sum(gdot[:, 3:] ** 2, -1) / qn
    A = t["M_g"] + a[:, :, None] * a[:, None, :]
    if terms is not None:
        terms.update(t)
    return np.linalg.solve(A, (rhs + a * c[:, None])[..., None])[..., 0]


def inertial_derivative(z, u, prm):
    """dz/dt (n, 27): the leader's rows from the compiled kernel (they do not depend on the
    relative state), ``gamma_dot``, and :func:`gamma_ddot` from the inertial equations."""
    z = np.atleast_2d(np.asarray(z, dtype=float))
    x, u, prm = as_batch(from_inertial(z, prm), u, prm)
    dz = np.empty_like(z)
    dz[:, LEADER] = derivative(x, u, prm)[:, LEADER]
    dz[:, GAMMA] = z[:, GAMMA_DOT]
    dz[:, GAMMA_DOT] = gamma_ddot(z, u, prm, x=x)
    return dz


def solve_inertial(
    x0, u, prm, t_span, t_eval=None, rtol=1e-10, atol=None, method="DOP853", band_edges=True
):
    """Integrate a batch of formations in the inertial representation with constant inputs.

    ``x0`` (k, 26) or (26,) LVLH states (mapped across with :func:`to_inertial`), ``u`` (k, 6) or
    (6,) [N, N m] (force in the axes of the force_frame parameter, torque in follower body
    axes), ``prm`` (k, P) or (P,). The k formations are integrated together by scipy's
    ``solve_ivp`` (one error control over all). ``atol`` defaults per component: 1e-6 m and
    1e-9 m/s on the leader, 1e-12 on its attitude and rate, 1e-9 m and 1e-12 m/s on p^i and its
    rate, 1e-12 on q and q_dot.

    Accuracy: here q is integrated as a second-order variable, in which |q| and q^T q_dot are
    neutral (a velocity error makes |q| drift linearly), so at equal ``rtol`` the attitude is
    ~10-30x less accurate than the LVLH model's first-order q_dot = T(q) w_r (measured: |dq|
    ~1e-6 over one orbit at rtol 1e-10 with a 0.03 rad/s tumble). It converges with ``rtol``.

    With drag on and ``band_edges`` true (the default), the integration restarts at every
    density-band crossing of any spacecraft whose density enters the derivative, as
    :func:`~formation_env.dynamics.integrators.solve_adaptive` does (measured on the free seed
    scenario over one orbit, rtol 1e-10: 1.1e-5 m from the LVLH reference without the restarts).

    Returns ``(t, z)``: times (m,) [s] and inertial states (m, k, 27).
    """
    x0, u, prm = as_batch(x0, u, prm)
    z0 = to_inertial(x0, prm)
    k = z0.shape[0]
    if atol is None:
        atol = np.full(INERTIAL_STATE_SIZE, 1e-12)
        atol[L.R_L], atol[L.V_L] = 1e-6, 1e-9
        atol[13:16], atol[20:23] = 1e-9, 1e-12
        atol = np.tile(atol, k)

    def f(_t, y):
        return inertial_derivative(y.reshape(k, INERTIAL_STATE_SIZE), u, prm).ravel()

    # the bodies whose density enters the derivative: (formation, 0 leader / 1 follower)
    watch = [(j, b) for j in range(k) for b, on in enumerate(density_bodies(prm[j])) if on]
    if band_edges and watch:
        rows = np.array([j for j, _ in watch])
        follower = np.array([b == 1 for _, b in watch])[:, None]
        r_earth = prm[rows, L.RE]

        def altitude_of(y):
            zz = y.reshape(k, INERTIAL_STATE_SIZE)[rows]
            r = zz[:, L.R_L] + follower * zz[:, 13:16]
            return np.sqrt(np.sum(r * r, axis=-1)) - r_earth

        sol = solve_across_bands(f, t_span, z0.ravel(), altitude_of, t_eval, rtol, atol, method)
    else:
        sol = solve_ivp(f, t_span, z0.ravel(), method=method, t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"inertial integration failed: {sol.message}")
    return sol.t, sol.y.T.reshape(len(sol.t), k, INERTIAL_STATE_SIZE)
