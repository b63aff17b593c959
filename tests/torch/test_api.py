"""The torch core's API: bad input named, refusals, determinism, the cyclic pool, float32."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from formation_env.torch_core import make  # noqa: E402
from formation_env.torch_core.batch import TorchBatch  # noqa: E402
from formation_env.torch_core.vector import TorchVectorEnv  # noqa: E402
from tests.torch.helpers import deterministic_realistic  # noqa: E402


def test_realistic_random_options_are_refused_by_name():
    with pytest.raises(ValueError) as e:
        make("realistic")
    msg = str(e.value)
    for field in ("scenario.navigation.position_noise", "scenario.actuators.thrust_error_pct",
                  "scenario.actuators.torque_noise", "scenario.dispersion.mass_pct"):
        assert field in msg
    assert "allowed: 0" in msg
    make("realistic", **deterministic_realistic())  # its deterministic options are implemented


def test_leader_attitude_other_than_lvlh_is_refused():
    with pytest.raises(ValueError, match=r"scenario.leader_attitude = 'rigid' \(allowed: 'lvlh'\)"):
        make("default", leader_attitude="rigid")


@pytest.mark.parametrize("kwargs, match", [
    ({"num_envs": 0}, "num_envs must be an int >= 1"),
    ({"pool_episodes": 0}, "pool_episodes must be an int >= 1"),
    ({"max_episode_steps": 0}, "max_episode_steps must be an int >= 1"),
    ({"max_episode_steps": "forever"}, "max_episode_steps must be"),
    ({"dtype": torch.float16}, "dtype must be one of"),
])
def test_bad_arguments_are_named(kwargs, match):
    args = {"num_envs": 2, **kwargs}
    with pytest.raises((ValueError, TypeError), match=match):
        TorchBatch(args.pop("num_envs"), **args)


def test_bad_actions_are_named():
    b = TorchBatch(3)
    b.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(3, 6\), got \(2, 6\)"):
        b.step(torch.zeros(2, 6))
    with pytest.raises(ValueError, match="action must be a floating tensor"):
        b.step(torch.zeros(3, 6, dtype=torch.int64))
    with pytest.raises(RuntimeError, match="reset"):
        TorchBatch(1).step(torch.zeros(1, 6))


def test_nonfinite_action_checked_or_terminating():
    a = torch.zeros(2, 6, dtype=torch.float64)
    a[1, 0] = float("nan")
    checked = TorchBatch(2, check_actions=True)
    checked.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        checked.step(a)
    b = TorchBatch(2)
    b.reset(seed=0)
    x0 = b.state.x.clone()
    s = b.step(a)
    assert s.terminated.tolist() == [False, True]
    assert int(s.step.reason[1]) == 8  # NONFINITE: the state before the step kept
    assert torch.equal(s.step.state.x[:, 1], x0[:, 1])
    assert torch.isfinite(b.state.x).all()  # and the env was reset


def _trajectory(seed, steps=20):
    env = TorchVectorEnv(4, max_episode_steps=7, pool_episodes=4)
    obs, _ = env.reset(seed=seed)
    g = torch.Generator().manual_seed(0)
    out = [obs]
    for _ in range(steps):
        obs, r, _term, _trunc, info = env.step(torch.rand(4, 6, generator=g) * 2 - 1)
        out += [obs, r, info["final_obs"]]
    return out


def test_same_seed_same_trajectory_deterministic_algorithms():
    torch.use_deterministic_algorithms(True)
    try:
        a, b, c = _trajectory(5), _trajectory(5), _trajectory(6)
    finally:
        torch.use_deterministic_algorithms(False)
    assert all(torch.equal(u, v) for u, v in zip(a, b))
    assert not torch.equal(a[0], c[0])


def test_vector_env_tensors_and_final_obs():
    env = TorchVectorEnv(3, max_episode_steps=2, pool_episodes=2)
    obs, info = env.reset(seed=1)
    assert obs.dtype == torch.float32 and obs.shape == (3, env.single_observation_space.shape[0])
    assert info == {}
    first = obs.clone()
    z = torch.zeros(3, 6)
    *_, trunc, info = env.step(z)
    assert not trunc.any() and not info["_final_obs"].any()
    o2, *_, trunc, info = env.step(z)
    assert trunc.all() and info["_final_obs"].all()
    assert not torch.equal(info["final_obs"], o2)
    # episode 1 starts from pool entry 1; with 2 entries, episode 2 starts like episode 0
    env.step(z)
    o4, *_ = env.step(z)
    assert torch.equal(o4, first)
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"reset_mask": np.ones(3, bool)})


def test_float32_runs_near_float64():
    """float32 is an option (its error is measured in docs/gpu.md): over 100 steps its relative
    position stays within 1 cm of float64's (measured: 2.3 mm), its observations within 1e-2."""
    b64, b32 = TorchBatch(4), TorchBatch(4, dtype=torch.float32)
    o64, o32 = b64.reset(seed=2), b32.reset(seed=2)
    assert (o64 - o32).abs().max() < 1e-3
    g = torch.Generator().manual_seed(1)
    for _ in range(100):
        a = torch.rand(4, 6, generator=g, dtype=torch.float64) * 2 - 1
        s64, s32 = b64.step(a), b32.step(a)
    assert b32.state.x.dtype == torch.float32
    dp = (b32.state.x[13:16].double() - b64.state.x[13:16]).norm(dim=0).max()
    assert dp < 1e-2
    assert (s32.obs - s64.obs).abs().max() < 1e-2
