"""The torch core equals the numba core: float64, relative 1e-12, with auto-resets, every
scenario of configs/envs (realistic with its random options off: the torch core refuses them).

The default suite steps each scenario 300 times (8 envs, a 100-step time limit: three episodes
each); the slow tests 2000 times (a 500-step limit). The torch core's eager CPU step is bound
by its per-operation dispatch (several ms a step whatever n), which is what sets the default
run's length."""

from __future__ import annotations

import pytest

from tests.torch.helpers import RTOL, SCENARIOS, compare

torch = pytest.importorskip("torch")


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_equal_to_numba_with_resets(name):
    scenario, overrides = SCENARIOS[name]
    worst, ends = compare(scenario, overrides, n_steps=300, limit=100)
    assert ends == 8 * 3  # every env truncated three times, reset on the device
    assert worst <= RTOL


def test_equal_through_terminations():
    """A tumbling limit that full z torque reaches within a few steps: terminations (and their
    resets) mid-run, every env several times (a pool as long as the run: none wraps)."""
    worst, ends = compare("default", {"task": {"max_rate": 0.03}}, n_steps=150, limit=100,
                          torque=1.0, pool_episodes=151)
    assert ends > 8
    assert worst <= RTOL


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_equal_to_numba_2000_steps(name):
    scenario, overrides = SCENARIOS[name]
    worst, ends = compare(scenario, overrides, n_steps=2000, limit=500)
    assert ends >= 8 * 4  # four truncations per env (seed also terminates some)
    assert worst <= RTOL


#: The tolerance of the CUDA comparison: CUDA's exp, division by a scalar (a reciprocal
#: multiply) and fused multiply-adds round differently from the CPU; not measured on this
#: project's machines (no GPU), so a guess to be tightened from a GPU run (docs/gpu.md).
CUDA_RTOL = 1e-9


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_cuda_equal_to_numba(name):
    scenario, overrides = SCENARIOS[name]
    worst, ends = compare(scenario, overrides, n_steps=300, limit=100, device="cuda",
                          rtol=CUDA_RTOL)
    assert ends == 8 * 3
    assert worst <= CUDA_RTOL
