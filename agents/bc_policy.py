"""The cloned policy of :mod:`agents.bc`: an MLP with SB3's ``predict`` (numpy forward pass),
saved as a ``.pt`` file of tensors and plain values (``torch.load(weights_only=True)``).

Its own module so that :mod:`agents.datasets` records a policy file's episodes without
importing :mod:`agents.bc` (which builds on the datasets)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


# --- the policy -------------------------------------------------------------------------------
def _torch():
    import torch

    return torch


class BCPolicy:
    """An MLP from the (standardised) observation to the normalised action (tanh output), with
    SB3's ``predict``; ``forward`` is the torch module's."""

    def __init__(self, obs_dim: int, act_dim: int, net_arch=(256, 256), obs_mean=None,
                 obs_std=None, env_kwargs: dict | None = None, meta: dict | None = None):
        torch = _torch()
        layers, width = [], obs_dim
        for h in net_arch:
            layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
            width = h
        layers += [torch.nn.Linear(width, act_dim), torch.nn.Tanh()]
        self.net = torch.nn.Sequential(*layers)
        self.obs_dim, self.act_dim, self.net_arch = obs_dim, act_dim, tuple(net_arch)
        self.obs_mean = np.zeros(obs_dim, np.float32) if obs_mean is None else \
            np.asarray(obs_mean, np.float32)
        self.obs_std = np.ones(obs_dim, np.float32) if obs_std is None else \
            np.asarray(obs_std, np.float32)
        self.env_kwargs = env_kwargs or {}
        self.meta = meta or {}
        self._numpy = None

    def set_normalisation(self, obs: np.ndarray) -> None:
        self.obs_mean = obs.mean(0).astype(np.float32)
        self.obs_std = np.maximum(obs.std(0), 1e-3).astype(np.float32)

    def forward(self, obs):
        torch = _torch()
        mean, std = torch.as_tensor(self.obs_mean), torch.as_tensor(self.obs_std)
        return self.net((obs - mean) / std)

    def _weights(self):
        """The layers as numpy arrays (for the numpy forward pass of ``predict``)."""
        if self._numpy is None:
            mods = [m for m in self.net if hasattr(m, "weight")]
            self._numpy = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
                           for m in mods]
        return self._numpy

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """``(action, state)`` as SB3 returns it: the network's action for one observation
        (1-D) or a batch (2-D), computed in numpy (a few microseconds for one observation)."""
        x = (np.asarray(observation, np.float32) - self.obs_mean) / self.obs_std
        layers = self._weights()
        for w, b in layers[:-1]:
            x = np.maximum(x @ w + b, 0.0)
        w, b = layers[-1]
        return np.tanh(x @ w + b).astype(np.float32), state

    def invalidate(self) -> None:
        """Forget the numpy copy of the weights (after training)."""
        self._numpy = None


def save(policy: BCPolicy, path) -> Path:
    torch = _torch()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": policy.net.state_dict(), "obs_dim": policy.obs_dim,
                "act_dim": policy.act_dim, "net_arch": list(policy.net_arch),
                "obs_mean": policy.obs_mean.tolist(), "obs_std": policy.obs_std.tolist(),
                "env_kwargs": policy.env_kwargs, "meta": policy.meta}, path)
    return path


def load(path) -> BCPolicy:
    """A :class:`BCPolicy` from :func:`save`'s file (``weights_only``: no pickled code)."""
    torch = _torch()
    d = torch.load(Path(path), weights_only=True)
    pol = BCPolicy(d["obs_dim"], d["act_dim"], d["net_arch"], d["obs_mean"], d["obs_std"],
                   d["env_kwargs"], d["meta"])
    pol.net.load_state_dict(d["state_dict"])
    return pol
