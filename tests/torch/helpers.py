"""The comparison of the torch core with the numba core: both vector envs stepped side by side
from the same seeds under the same actions, with auto-resets (Gymnasium's SAME_STEP)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

import formation_env  # noqa: F401  (registers Formation6DOF-v0)
from formation_env.torch_core.batch import TorchBatch
from formation_env.torch_core.params import RANDOM_FIELDS

#: The tolerance of the float64 comparison, relative (the state: to each column's largest
#: magnitude over the batch; the reward: to 1 + |r|).
RTOL = 1e-12
#: The observations are float32 in both cores: one float32 rounding apart at most.
OBS_ATOL = 2e-7


def deterministic_realistic() -> dict:
    """The ``realistic`` scenario's overrides with every random option 0: its deterministic
    options (pulse width, navigation delay, drag torque) stay on."""
    out: dict = {}
    for section, name in RANDOM_FIELDS:
        out.setdefault(section, {})[name] = 0.0
    return out


#: The scenarios of configs/envs, as (scenario, overrides): realistic with its random options
#: off (the torch core refuses them).
SCENARIOS = {
    "default": ("default", {}),
    "hard": ("hard", {}),
    "seed": ("seed", {}),
    "fuel": ("fuel", {}),
    "realistic": ("realistic", deterministic_realistic()),
}


def compare(scenario, overrides, n_steps, n_envs=8, limit=100, seed=11, action_seed=3,
            torque=None, pool_episodes=None, device="cpu", rtol=RTOL):
    """Step the numba vector env and the torch batch side by side for ``n_steps`` steps;
    assert equality at every step; return (the largest relative error seen, the number of
    episode ends: terminations and truncations). ``torque``: the z torque of every action
    (else uniform like the rest); ``pool_episodes``: the torch batch's pool (default: the
    episodes the time limit allows, so that no env's pool wraps); ``device``: the torch
    core's; ``rtol``: the tolerance of the state, reward and delta-v."""
    venv = gym.make_vec("Formation6DOF-v0", num_envs=n_envs,
                        vectorization_mode="vector_entry_point", autoreset_mode="SameStep",
                        scenario=scenario, max_episode_steps=limit, **overrides)
    obs_np, _ = venv.reset(seed=seed)
    pool = pool_episodes or n_steps // limit + 2
    tb = TorchBatch(n_envs, scenario, max_episode_steps=limit, pool_episodes=pool,
                    device=device, **overrides)
    with torch.no_grad():
        obs_t = tb.reset(seed=seed)
    np.testing.assert_allclose(obs_t.cpu().numpy(), obs_np, rtol=0, atol=OBS_ATOL)
    rng = np.random.default_rng(action_seed)
    worst, ends = 0.0, 0
    batch = venv.unwrapped._batch
    for k in range(n_steps):
        a = rng.uniform(-1.0, 1.0, (n_envs, 6)).astype(np.float32)
        if torque is not None:
            a[:, 5] = torque
        o, r, term, trunc, info = venv.step(a)
        with torch.no_grad():
            b = tb.step(torch.as_tensor(a, device=tb.device))
        np.testing.assert_array_equal(b.terminated.cpu().numpy(), term, err_msg=f"step {k}")
        np.testing.assert_array_equal(b.truncated.cpu().numpy(), trunc, err_msg=f"step {k}")
        ends += int((term | trunc).sum())
        st = tb.state
        x_np, x_t = batch.state.x, st.x.T.cpu().numpy()
        err_x = np.max(np.abs(x_t - x_np) / np.maximum(np.abs(x_np).max(axis=0), 1e-300))
        err_r = np.max(np.abs(b.reward.cpu().numpy() - r) / (1.0 + np.abs(r)))
        err_dv = np.max(np.abs(st.delta_v.cpu().numpy() - batch.state.delta_v)
                        / (1.0 + np.abs(batch.state.delta_v)))
        worst = max(worst, err_x, err_r, err_dv)
        assert worst <= rtol, f"step {k}: relative error {worst:.3g} > {rtol:g}"
        np.testing.assert_array_equal(st.held.cpu().numpy(), batch.state.held)
        np.testing.assert_array_equal(st.target.T.cpu().numpy(), batch.state.target)
        np.testing.assert_allclose(b.obs.cpu().numpy(), o, rtol=0, atol=OBS_ATOL,
                                   err_msg=f"step {k}")
        done = term | trunc
        if done.any():
            final = np.stack([info["final_obs"][i] for i in np.flatnonzero(done)])
            np.testing.assert_allclose(b.final_obs.cpu().numpy()[done], final, rtol=0,
                                       atol=OBS_ATOL)
    venv.close()
    return worst, ends
