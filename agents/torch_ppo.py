"""A minimal on-device PPO (CleanRL-style, plain torch) over the torch core's vector env.

    python agents/torch_ppo.py --device cuda --num-envs 4096 --total-steps 50000000
    python agents/torch_ppo.py --device cpu --threads 1 --num-envs 64 --total-steps 200000

Everything stays on ``--device``: the envs (:class:`formation_env.torch_core.vector.
TorchVectorEnv`), the rollout buffers, the networks and the updates; per iteration one small
summary (mean episodic return, lengths, success rate) is read to the host and printed. The
algorithm is CleanRL's ``ppo_continuous_action.py`` (GAE, clipped surrogate, clipped value
loss, advantage normalisation, a state-independent log-std, linear learning-rate decay),
without Gymnasium's numpy wrappers: the observations are the env's (bounded features, not
normalised), the rewards are divided by a running standard deviation of the discounted
return (CleanRL's ``NormalizeReward``, here on the device), and an env cut by the time limit
bootstraps from the value of its last observation (``info["final_obs"]``).
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass

import torch
from torch import nn

from formation_env.torch_core.vector import TorchVectorEnv

_SQRT2 = math.sqrt(2.0)


@dataclass
class PPOConfig:
    """The run's settings (the CLI's flags)."""

    scenario: str = "default"
    device: str = "cpu"
    dtype: str = "float64"
    num_envs: int = 64
    num_steps: int = 64
    total_steps: int = 200_000
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    num_minibatches: int = 8
    update_epochs: int = 5
    clip_coef: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: int = 64
    seed: int = 1
    pool_episodes: int = 16
    max_episode_steps: int | None = None  # None: the task's
    threads: int = 0  # torch's CPU threads (0: torch's default; 1 for small CPU runs)

    def check(self) -> None:
        """ValueError naming a field out of its range."""
        for name in ("num_envs", "num_steps", "total_steps", "num_minibatches", "update_epochs",
                     "hidden", "pool_episodes"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if not isinstance(self.threads, int) or self.threads < 0:
            raise ValueError(f"threads must be an int >= 0, got {self.threads!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        if self.learning_rate <= 0.0 or self.clip_coef <= 0.0:
            raise ValueError("learning_rate and clip_coef must be > 0")
        if (self.num_envs * self.num_steps) % self.num_minibatches:
            raise ValueError(f"num_minibatches ({self.num_minibatches}) must divide num_envs "
                             f"x num_steps ({self.num_envs * self.num_steps})")
        if self.dtype not in ("float64", "float32"):
            raise ValueError(f"dtype must be 'float64' or 'float32', got {self.dtype!r}")


def _layer(i, o, std=_SQRT2):
    layer = nn.Linear(i, o)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, 0.0)
    return layer


class Agent(nn.Module):
    """CleanRL's continuous-action actor-critic: two tanh MLPs and a learned log-std."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.critic = nn.Sequential(_layer(obs_dim, hidden), nn.Tanh(), _layer(hidden, hidden),
                                    nn.Tanh(), _layer(hidden, 1, 1.0))
        self.actor = nn.Sequential(_layer(obs_dim, hidden), nn.Tanh(), _layer(hidden, hidden),
                                   nn.Tanh(), _layer(hidden, act_dim, 0.01))
        self.logstd = nn.Parameter(torch.zeros(1, act_dim))

    def value(self, obs):
        return self.critic(obs).squeeze(-1)

    def act(self, obs, action=None):
        """(action, its log-probability, the entropy, the value) of observations ``obs``."""
        mean = self.actor(obs)
        dist = torch.distributions.Normal(mean, self.logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), self.value(obs)


class RewardScale:
    """Rewards divided by the running standard deviation of the discounted return (on the
    device; CleanRL's ``NormalizeReward``)."""

    def __init__(self, n, gamma, device):
        self.ret = torch.zeros(n, device=device)
        self.gamma = gamma
        self.count, self.mean, self.var = 1e-4, torch.zeros((), device=device), \
            torch.ones((), device=device)

    def __call__(self, r, done):
        self.ret = self.ret * self.gamma + r
        b_mean, b_var, b_n = self.ret.mean(), self.ret.var(unbiased=False), r.numel()
        delta, tot = b_mean - self.mean, self.count + b_n
        self.mean = self.mean + delta * b_n / tot
        self.var = (self.var * self.count + b_var * b_n + delta ** 2 * self.count * b_n / tot) / tot
        self.count = tot
        self.ret = torch.where(done, torch.zeros_like(self.ret), self.ret)
        return r / torch.sqrt(self.var + 1e-8)


def _buffers(cfg: PPOConfig, obs_dim: int, device):
    shape = (cfg.num_steps, cfg.num_envs)
    z = {k: torch.zeros(shape, device=device) for k in
         ("logp", "reward", "done", "value", "terminal")}
    z["obs"] = torch.zeros((*shape, obs_dim), device=device)
    z["action"] = torch.zeros((*shape, 6), device=device)
    return z


def rollout(env, agent, obs, buf, stats, scale, gamma):
    """Fill the buffers with ``num_steps`` steps of every env from ``obs``; the last
    observation. ``stats`` accumulates the finished episodes' returns and the rewards (raw,
    before the scaling) on the device."""
    for t in range(buf["obs"].shape[0]):
        with torch.no_grad():
            action, logp, _, value = agent.act(obs)
        buf["obs"][t], buf["action"][t], buf["logp"][t], buf["value"][t] = obs, action, logp, value
        obs, r, term, trunc, info = env.step(action.clamp(-1.0, 1.0))
        r = r.float()
        done = term | trunc
        stats["ret"] += r
        stats["sum_reward"] += r.sum()
        stats["len"] += 1
        stats["sum_ret"] += (stats["ret"] * done).sum()
        stats["sum_len"] += (stats["len"] * done).sum()
        stats["episodes"] += done.sum()
        stats["success"] += (info["is_success"] & done).sum()
        stats["ret"] = torch.where(done, torch.zeros_like(r), stats["ret"])
        stats["len"] = torch.where(done, torch.zeros_like(r), stats["len"])
        r = scale(r, done)
        with torch.no_grad():  # a time-limit cut bootstraps from its last observation's value
            cut = trunc & ~term
            r = r + gamma * torch.where(cut, agent.value(info["final_obs"]), torch.zeros_like(r))
        buf["reward"][t], buf["done"][t], buf["terminal"][t] = r, done.float(), term.float()
    return obs


def advantages(agent, obs, buf, gamma, lam):
    """GAE advantages and returns (num_steps, num_envs) of the buffers; ``done`` cuts the
    recursion (a time-limit cut has already bootstrapped in its reward)."""
    with torch.no_grad():
        next_value = agent.value(obs)
    adv = torch.zeros_like(buf["reward"])
    last = torch.zeros_like(next_value)
    for t in reversed(range(buf["reward"].shape[0])):
        nv = next_value if t == buf["reward"].shape[0] - 1 else buf["value"][t + 1]
        nonterminal = 1.0 - buf["done"][t]
        delta = buf["reward"][t] + gamma * nv * nonterminal - buf["value"][t]
        last = delta + gamma * lam * nonterminal * last
        adv[t] = last
    return adv, adv + buf["value"]


def update(agent, opt, buf, adv, ret, cfg: PPOConfig, gen):
    """PPO's clipped updates over ``update_epochs`` shuffled passes; (policy loss, value loss,
    approximate KL) of the last minibatch."""
    b = {k: v.reshape(-1, *v.shape[2:]) for k, v in buf.items()}
    b_adv, b_ret = adv.reshape(-1), ret.reshape(-1)
    size = b_adv.numel()
    mb = size // cfg.num_minibatches
    for _ in range(cfg.update_epochs):
        order = torch.randperm(size, device=b_adv.device, generator=gen)
        for start in range(0, size, mb):
            i = order[start:start + mb]
            _, logp, ent, value = agent.act(b["obs"][i], b["action"][i])
            ratio = (logp - b["logp"][i]).exp()
            a = b_adv[i]
            a = (a - a.mean()) / (a.std() + 1e-8)
            pg = torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef))
            v_clip = b["value"][i] + (value - b["value"][i]).clamp(-cfg.clip_coef, cfg.clip_coef)
            v_loss = 0.5 * torch.max((value - b_ret[i]) ** 2, (v_clip - b_ret[i]) ** 2).mean()
            loss = pg.mean() - cfg.ent_coef * ent.mean() + cfg.vf_coef * v_loss
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
            opt.step()
    with torch.no_grad():
        kl = ((ratio - 1) - (logp - b["logp"][i])).mean()
    return float(pg.mean().detach()), float(v_loss.detach()), float(kl)


def _stats(device):
    return {k: torch.zeros((), device=device) for k in
            ("sum_ret", "sum_len", "episodes", "success", "sum_reward")}


def train(cfg: PPOConfig, log=print) -> dict:
    """Train an :class:`Agent` on ``cfg.scenario`` on ``cfg.device``; a summary dict (the last
    iterations' mean episodic return, success rate, env-steps/s, the agent)."""
    cfg.check()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    device = torch.device(cfg.device)
    env = TorchVectorEnv(cfg.num_envs, device=device, dtype=getattr(torch, cfg.dtype),
                         max_episode_steps=cfg.max_episode_steps or "task",
                         pool_episodes=cfg.pool_episodes, scenario=cfg.scenario)
    obs_dim = env.single_observation_space.shape[0]
    agent = Agent(obs_dim, 6, cfg.hidden).to(device)
    opt = torch.optim.Adam(agent.parameters(), lr=cfg.learning_rate, eps=1e-5)
    gen = torch.Generator(device=device).manual_seed(cfg.seed)
    buf = _buffers(cfg, obs_dim, device)
    scale = RewardScale(cfg.num_envs, cfg.gamma, device)
    obs, _ = env.reset(seed=cfg.seed)
    stats = {"ret": torch.zeros(cfg.num_envs, device=device),
             "len": torch.zeros(cfg.num_envs, device=device), **_stats(device)}
    iterations = max(1, cfg.total_steps // (cfg.num_envs * cfg.num_steps))
    history, t0 = [], time.perf_counter()
    for it in range(iterations):
        opt.param_groups[0]["lr"] = cfg.learning_rate * (1.0 - it / iterations)
        stats.update(_stats(device))
        obs = rollout(env, agent, obs, buf, stats, scale, cfg.gamma)
        adv, ret = advantages(agent, obs, buf, cfg.gamma, cfg.gae_lambda)
        pg, vl, kl = update(agent, opt, buf, adv, ret, cfg, gen)
        n_ep = int(stats["episodes"])
        row = {"iteration": it + 1, "env_steps": (it + 1) * cfg.num_envs * cfg.num_steps,
               "episodes": n_ep, "policy_loss": pg, "value_loss": vl, "approx_kl": kl,
               "mean_reward": float(stats["sum_reward"]) / (cfg.num_envs * cfg.num_steps),
               "mean_return": float(stats["sum_ret"]) / n_ep if n_ep else float("nan"),
               "mean_length": float(stats["sum_len"]) / n_ep if n_ep else float("nan"),
               "success_rate": float(stats["success"]) / n_ep if n_ep else float("nan"),
               "steps_per_s": (it + 1) * cfg.num_envs * cfg.num_steps
               / (time.perf_counter() - t0)}
        history.append(row)
        log(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in row.items()))
    return {"config": asdict(cfg), "history": history, "agent": agent}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f, v in asdict(PPOConfig()).items():
        kind = (lambda s: None if s == "none" else int(s)) if f == "max_episode_steps" \
            else type(v)
        ap.add_argument("--" + f.replace("_", "-"), type=kind, default=v,
                        help=f"(default {v})")
    ap.add_argument("--save", default=None, help="write the agent's state_dict here")
    args = vars(ap.parse_args(argv))
    save = args.pop("save")
    out = train(PPOConfig(**args))
    if save:
        torch.save(out["agent"].state_dict(), save)
    return out


if __name__ == "__main__":
    main()
