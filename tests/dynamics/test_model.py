"""The matrix form: the seed's claimed properties, and the compiled kernel held equal to it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.dynamics import layout as L
from formation_env.dynamics.integrators import derivative
from formation_env.dynamics.model import derivative_reference, system_matrices

from .conftest import ALL_MODES, full_params, random_states

seeds = st.integers(0, 2**32 - 1)


@pytest.mark.parametrize(("leader_mode", "attitude", "force_frame"), ALL_MODES)
def test_kernel_equals_matrix_form(rng, leader_mode, attitude, force_frame):
    prm = full_params(leader_mode, attitude, force_frame).pack()
    X = random_states(rng, 16)
    U = rng.normal(size=(16, 6)) * [0.5, 0.5, 0.5, 1e-4, 1e-4, 1e-4]
    fast = derivative(X, U, prm)
    ref = derivative_reference(X, U, prm)
    scale = np.abs(ref).max(axis=0) + 1e-30
    assert np.max(np.abs(fast - ref) / scale) < 1e-11


@pytest.mark.parametrize(("leader_mode", "attitude", "force_frame"), ALL_MODES[::2])
def test_every_perturbation_changes_the_derivative(rng, leader_mode, attitude, force_frame):
    """Each switch must do something (a switch wired to nothing would pass the other tests)."""
    X = random_states(rng, 4)
    U = np.zeros(6)
    base = derivative(X, U, full_params(leader_mode, attitude, force_frame).pack())
    for flag in ("j2", "drag", "gravity_gradient", "drag_torque"):
        off = derivative(
            X, U, full_params(leader_mode, attitude, force_frame, **{flag: False}).pack()
        )
        assert np.any(off[:, L.V] != base[:, L.V]) or np.any(off[:, L.W_R] != base[:, L.W_R]), flag


@given(seeds)
@settings(max_examples=25, deadline=None)
def test_M_symmetric_positive_definite_and_constant(seed):
    rng = np.random.default_rng(seed)
    X = random_states(rng, 4)
    M = system_matrices(X, np.zeros(6), full_params().pack())["M"]
    np.testing.assert_array_equal(M, np.swapaxes(M, 1, 2))
    assert np.all(np.linalg.eigvalsh(M) > 0)
    np.testing.assert_array_equal(
        M, np.broadcast_to(M[0], M.shape)
    )  # same at every state: M_dot = 0


@given(seeds, st.sampled_from(ALL_MODES))
@settings(max_examples=40, deadline=None)
def test_C_Ct_Cr_skew_symmetric(seed, modes):
    rng = np.random.default_rng(seed)
    X = random_states(rng, 4, w_scale=0.5)
    sm = system_matrices(X, np.zeros(6), full_params(*modes).pack())
    for name in ("C", "Ct", "Cr"):
        A = sm[name]
        np.testing.assert_allclose(
            A, -np.swapaxes(A, 1, 2), atol=1e-15 * np.abs(A).max(), err_msg=name
        )
    # C does no work: x2^T C x2 = 0
    x2 = np.concatenate([X[:, L.V], X[:, L.W_R]], 1)
    work = np.einsum("ni,nij,nj->n", x2, sm["C"], x2)
    assert np.all(np.abs(work) < 1e-12 * np.abs(sm["C"]).max())


def test_Dt_depends_on_p_and_is_not_symmetric(rng):
    """docs/model.md, correction 12: Dt is not a symmetric 'spring' matrix and depends on p
    through r_f."""
    X = random_states(rng, 2)
    prm = full_params("controlled", "lvlh").pack()
    Dt = system_matrices(X, np.zeros(6), prm)["Dt"]
    assert np.abs(Dt[0] - Dt[0].T).max() > 1e-9
    X2 = X.copy()
    X2[:, L.P] *= 10.0
    assert np.any(system_matrices(X2, np.zeros(6), prm)["Dt"] != Dt)


def test_controlled_translation_matches_the_written_out_equations(rng):
    """Correction 12, the scalar equations of relative translation for a Keplerian leader."""
    from formation_env.dynamics.orbit import anomaly_rates, eci_to_elements

    prm = full_params("controlled", "lvlh", j2=False, drag=False).pack()
    X = random_states(rng, 6)
    F = rng.normal(size=(6, 3))
    dx = derivative(X, np.c_[F, np.zeros((6, 3))], prm)
    mu = prm[L.MU]
    for i in range(6):
        el = eci_to_elements(X[i, 0:3], X[i, 3:6])
        r, _, nd, ndd = anomaly_rates(el.nu, el.a, el.e)
        x, y, z = X[i, L.P]
        xd, yd, _ = X[i, L.V]
        rf = np.linalg.norm([r + x, y, z])
        a = F[i] / prm[L.M_F]
        expected = [
            2 * nd * yd + ndd * y + nd**2 * x - mu * (r + x) / rf**3 + mu / r**2 + a[0],
            -2 * nd * xd - ndd * x + nd**2 * y - mu * y / rf**3 + a[1],
            -mu * z / rf**3 + a[2],
        ]
        np.testing.assert_allclose(dx[i, L.V], expected, rtol=1e-8, atol=1e-12)


def test_Lambda_maps_rates_to_the_kinematics(rng):
    X = random_states(rng, 3)
    sm = system_matrices(X, np.zeros(6), full_params().pack())
    x2 = np.concatenate([X[:, L.V], X[:, L.W_R]], 1)
    x1dot = np.einsum("nij,nj->ni", sm["Lambda"], x2)
    dx = derivative(X, np.zeros(6), full_params().pack())
    np.testing.assert_allclose(x1dot[:, :3], dx[:, L.P])
    np.testing.assert_allclose(x1dot[:, 3:], dx[:, L.Q_R], atol=1e-15)
