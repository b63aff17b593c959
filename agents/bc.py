"""Behaviour cloning and DAgger from the MPC: ``python -m agents.bc``.

A policy that flies like the shrinking-horizon fuel-optimal MPC (:mod:`agents.mpc`) at
microseconds per step, learned in two stages (the recipe: ``configs/bc.yml``):

1. **Cloning** -- an MLP regressed (mean squared error, plain torch) on the MPC's normalised
   actions over the observations of a Minari dataset of MPC episodes (:mod:`agents.datasets`;
   generated first if it is not there).
2. **DAgger** (Ross, Gordon & Bagnell 2011) -- the cloned policy flies ``episodes`` new episodes
   (env seeds below the held-out 100000); an MPC attached to the same envs labels every state
   the policy visits with its own action (it replans from the policy's states every
   ``label_replan_every`` steps, its attitude law is state feedback), the labelled states join
   the data and the policy is refitted; ``iterations`` times.

The env is the dataset's (:data:`agents.datasets.DATASET_ENV_KWARGS`: cubic action map,
guidance errors and the time to go observed: the MPC plans to the end of the episode). The
policy (:class:`BCPolicy`) has SB3's ``predict`` signature, so :func:`agents.evaluate.evaluate`
and ``benchmarks/near_floor.py`` evaluate it; it is saved as a ``.pt`` file of tensors and
plain values (read with ``torch.load(weights_only=True)``)::

    python -m agents.bc --scenario default --seed 0 -o logs/bc/default_s0.pt
    python -m agents.bc --scenario hard --seed 0 -o logs/bc/hard_s0.pt

Needs the ``data`` extra (minari) and the ``opt`` extra (cvxpy, clarabel) for the MPC.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import yaml

from agents import datasets
from agents.bc_policy import BCPolicy, load, save

__all__ = ["BCPolicy", "fit", "label_episodes", "load", "recipe", "save", "train"]


def _torch():
    import torch

    return torch

RECIPE = "bc.yml"


# --- fitting ----------------------------------------------------------------------------------
def fit(policy: BCPolicy, obs: np.ndarray, act: np.ndarray, epochs: int = 30,
        batch_size: int = 1024, lr: float = 1e-3, seed: int = 0) -> list[float]:
    """Regress ``policy`` on (obs, act) with Adam (mean squared error); the loss of each epoch.
    The learning rate decays linearly to a tenth over the epochs."""
    torch = _torch()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    X, Y = torch.as_tensor(obs), torch.as_tensor(act)
    opt = torch.optim.Adam(policy.net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.LinearLR(opt, 1.0, 0.1, total_iters=max(epochs, 1))
    losses = []
    for _ in range(epochs):
        perm = torch.as_tensor(rng.permutation(len(X)))
        total = 0.0
        for k in range(0, len(X), batch_size):
            idx = perm[k:k + batch_size]
            loss = torch.mean((policy.forward(X[idx]) - Y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        losses.append(total / len(X))
    policy.invalidate()
    return losses


# --- DAgger -----------------------------------------------------------------------------------
def mpc_expert(replan_every: int = 10, **kwargs):
    """A factory ``venv -> MPCController(venv, replan_every, **kwargs)``: DAgger's
    labeller (``kwargs`` may hold ``hold_time``, :func:`agents.datasets.controller`)."""

    def make(venv):
        return datasets.controller("mpc", venv, dict(kwargs, replan_every=replan_every))

    return make


def label_episodes(policy, scenario: str, episodes: int, seed: int, expert=None,
                   batch: int = 32, env_kwargs: dict | None = None):
    """Fly ``policy`` on ``episodes`` episodes (env seeds ``seed + i``) with an expert
    (``expert(venv)``, default :func:`mpc_expert`) attached to the same envs; return
    (observations, the expert's actions, stats) of every step (the policy's actions are the
    ones applied). Stats: success rate, delta-v, seconds."""
    from agents.envs import make_venv

    expert = expert or mpc_expert()
    kwargs = env_kwargs or policy.env_kwargs or datasets.env_kwargs_for(scenario)
    obs_all, act_all, success, dv = [], [], [], []
    t0 = time.perf_counter()
    for first in range(0, episodes, batch):
        n = min(batch, episodes - first)
        venv = make_venv(datasets.ENV_ID, n, "auto", seed + first, kwargs)
        labeller = expert(venv)
        obs = venv.reset()
        active, start = np.ones(n, bool), np.ones(n, bool)
        while active.any():
            label, _ = labeller.predict(obs, episode_start=start)
            action, _ = policy.predict(obs)
            obs_all.append(obs[active].astype(np.float32))
            act_all.append(label[active].astype(np.float32))
            obs, _, dones, infos = venv.step(action)
            start = dones
            for i in np.flatnonzero(active & dones):
                active[i] = False
                success.append(bool(infos[i].get("is_success", False)))
                dv.append(float(infos[i].get("delta_v", np.nan)))
        venv.close()
    stats = {"success_rate": float(np.mean(success)), "delta_v": float(np.nanmean(dv)),
             "seconds": time.perf_counter() - t0}
    return np.concatenate(obs_all), np.concatenate(act_all), stats


# --- the recipe -------------------------------------------------------------------------------
def recipe(scenario: str, path=None) -> dict:
    """The ``scenario`` block of ``configs/bc.yml`` (or ``path``) over its ``default`` block."""
    from agents.hyperparams import CONFIG_DIR

    path = Path(path) if path else CONFIG_DIR / RECIPE
    blocks = yaml.safe_load(path.read_text())
    out = dict(blocks.get("default", {}))
    out.update(blocks.get(scenario, {}) or {})
    return out


def _extra(cfg: dict) -> dict | None:
    """The env kwargs over the dataset's that ``cfg`` asks for (``episode_steps``)."""
    steps = cfg.get("episode_steps")
    return {"task": {"max_episode_steps": int(steps)}} if steps else None


def _expert(cfg: dict):
    """DAgger's labeller factory: the MPC (``cfg["expert"]``, default) or a controller."""
    name, kwargs = cfg.get("expert", "mpc"), dict(cfg.get("expert_kwargs") or {})
    if name == "mpc":
        return mpc_expert(int(cfg.get("label_replan_every", 10)), **kwargs)
    return lambda venv: datasets.controller(name, venv, kwargs)


def expert_dataset(scenario: str, cfg: dict, root=None, progress: bool = True):
    """The Minari dataset of the expert's episodes (``cfg["expert"]``, default the MPC, with
    ``cfg["expert_kwargs"]``) for ``scenario`` (env seeds from ``cfg["dataset_seed"]``), named
    ``formation/<scenario>/<cfg["dataset_name"] or the expert>-v0``, generated if it is not
    there with enough episodes (with ``cfg["episode_steps"]``: shorter episodes, a dataset of
    their own)."""
    minari = datasets.require_minari()
    expert = cfg.get("expert", "mpc")
    name = datasets.dataset_id(scenario, cfg.get("dataset_name") or expert)
    if cfg.get("episode_steps"):
        name = name.replace("-v0", f"_{int(cfg['episode_steps'])}steps-v0")
    n, seed = int(cfg["dataset_episodes"]), int(cfg.get("dataset_seed", 0))
    import os

    before = os.environ.get("MINARI_DATASETS_PATH")
    if root is not None:
        os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        if name in minari.list_local_datasets():
            ds = minari.load_dataset(name)
            meta = ds.storage.get_episode_metadata(ds.episode_indices)
            seeds = [m.get("seed") for m in meta]
            if len(seeds) >= n and seeds[:n] == list(range(seed, seed + n)):
                return ds, n
        return datasets.generate(expert, scenario, n, seed, name=name, env_extra=_extra(cfg),
                                 progress=progress,
                                 policy_kwargs=cfg.get("expert_kwargs")), n
    finally:
        if root is not None:
            if before is None:
                os.environ.pop("MINARI_DATASETS_PATH", None)
            else:
                os.environ["MINARI_DATASETS_PATH"] = before


def _episodes_of(dataset, n: int):
    obs, act = [], []
    for k, ep in enumerate(dataset.iterate_episodes()):
        if k >= n:
            break
        obs.append(np.asarray(ep.observations)[:-1])
        act.append(np.asarray(ep.actions))
    return np.concatenate(obs).astype(np.float32), np.concatenate(act).astype(np.float32)


def train(scenario: str = "default", seed: int = 0, cfg: dict | None = None, root=None,
          log=print, on_stage=None) -> tuple[BCPolicy, dict]:
    """Clone the MPC on ``scenario`` and run DAgger, as ``cfg`` (:func:`recipe`) says;
    returns the policy and a record of each stage (data size, loss, the DAgger flights'
    success and delta-v). ``on_stage(policy, stage)`` is called after each stage ("clone",
    "dagger1", ...), e.g. to save it."""
    cfg = dict(recipe(scenario), **(cfg or {}))
    ds, n = expert_dataset(scenario, cfg, root)
    obs, act = _episodes_of(ds, n)
    kwargs = datasets.env_kwargs_for(scenario, _extra(cfg))
    pol = BCPolicy(obs.shape[1], act.shape[1], cfg.get("net_arch", (256, 256)),
                   env_kwargs=kwargs, meta={"scenario": scenario, "seed": seed})
    pol.set_normalisation(obs)
    t0 = time.perf_counter()
    loss = fit(pol, obs, act, int(cfg["epochs"]), int(cfg["batch_size"]),
               float(cfg["learning_rate"]), seed)
    history = [{"stage": "clone", "samples": len(obs), "loss": loss[-1],
                "seconds": time.perf_counter() - t0}]
    log(f"clone: {len(obs)} samples of {n} MPC episodes, loss {loss[-1]:.4g}")
    if on_stage:
        on_stage(pol, "clone")
    base = int(cfg.get("dagger_seed", 50000)) + 1000 * seed
    for it in range(int(cfg.get("dagger_iterations", 0))):
        e = int(cfg["dagger_episodes"])
        o, a, stats = label_episodes(pol, scenario, e, base + it * e, _expert(cfg))
        obs, act = np.concatenate([obs, o]), np.concatenate([act, a])
        t0 = time.perf_counter()
        loss = fit(pol, obs, act, int(cfg.get("dagger_epochs", cfg["epochs"])),
                   int(cfg["batch_size"]), float(cfg["learning_rate"]), seed + it + 1)
        history.append({"stage": f"dagger {it + 1}", "samples": len(obs), "loss": loss[-1],
                        "flown_success": stats["success_rate"], "flown_delta_v": stats["delta_v"],
                        "label_seconds": stats["seconds"], "seconds": time.perf_counter() - t0})
        log(f"dagger {it + 1}: the policy flew {e} episodes at {stats['success_rate']:.0%} "
            f"success, {stats['delta_v']:.3f} m/s; {len(obs)} samples, loss {loss[-1]:.4g}")
        if on_stage:
            on_stage(pol, f"dagger{it + 1}")
    pol.meta.update({"history": history, "recipe": {k: v for k, v in cfg.items()
                                                     if isinstance(v, (int, float, str))},
                     "expert_kwargs": dict(cfg.get("expert_kwargs") or {})})
    return pol, {"history": history}


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m agents.bc", description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="default", choices=datasets.SCENARIOS)
    p.add_argument("--seed", type=int, default=0, help="training seed (default: %(default)s)")
    p.add_argument("-o", "--out", type=Path, required=True, help="the policy file (.pt)")
    p.add_argument("--config", type=Path, default=None, help="recipe (default: configs/bc.yml)")
    p.add_argument("--root", default=None, help="Minari datasets folder (default: Minari's)")
    p.add_argument("--dagger-iterations", type=int, default=None,
                   help="override the recipe's (0: cloning alone)")
    p.add_argument("--save-stages", action="store_true",
                   help="also save each stage's policy beside --out (<stem>_clone.pt, "
                        "<stem>_dagger1.pt, ...)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default: %(default)s; more only on an idle machine)")
    args = p.parse_args(argv)
    _torch().set_num_threads(args.threads)
    cfg = recipe(args.scenario, args.config)
    if args.dagger_iterations is not None:
        cfg["dagger_iterations"] = args.dagger_iterations

    def on_stage(pol, stage):
        if args.save_stages:
            print(f"  wrote {save(pol, args.out.with_name(f'{args.out.stem}_{stage}.pt'))}")

    pol, _ = train(args.scenario, args.seed, cfg, args.root, on_stage=on_stage)
    print(f"wrote {save(pol, args.out)}")


if __name__ == "__main__":
    main()
