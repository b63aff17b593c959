"""Offline-RL datasets of Formation6DOF-v0 in Minari format: ``python -m agents.datasets``.

Each dataset holds the episodes of one policy -- the MPC (:mod:`agents.mpc`), PD+ or the
sliding-surface law (:mod:`agents.controllers`), a behaviour-cloned policy file
(:mod:`agents.bc`, ``*.pt``) or a trained run folder of ``train.py`` -- on one scenario
(``default``, ``hard``, ``realistic``: ``configs/envs/``), played in one batched vector env
(env seeds ``seed``, ``seed + 1``, ...; one episode per env). The env's Gymnasium spec is stored
with it (its id, entry point and kwargs), so that offline::

    import minari
    dataset = minari.load_dataset("formation/default/mpc-v0")
    env = dataset.recover_environment()        # gym.make of the stored spec
    for episode in dataset.iterate_episodes():
        episode.observations, episode.actions, episode.infos["state"]

Stored per episode: observations (T + 1 rows, the reset's first), the policy's normalised
actions (T), rewards, terminations, truncations, the env seed, and the infos (T + 1 rows)
``state`` (the 26 physical states, :mod:`formation_env.dynamics.layout`), ``target`` (p_d, q_d),
``position_error`` [m], ``attitude_error`` [deg], ``delta_v`` [m/s, so far] and
``is_success``. The env is Formation6DOF-v0 with the scenario and :data:`DATASET_ENV_KWARGS`
(the cubic action map of the SAC recipe, the guidance-error features and the time to go; none
of them changes the dynamics, the success test or the fuel floor). A learned policy's
episodes are recorded in the env it was trained in (its env kwargs, the scenario replaced:
its observation layout), a run folder's with the raw (not VecNormalize'd) observations.

Datasets are written under ``--root`` (default: Minari's, ``$MINARI_DATASETS_PATH`` or
``~/.minari/datasets``) in Minari's Arrow format (pyarrow). Needs the ``data`` extra
(``pip install -c constraints.txt -e ".[data]"``); the MPC also the ``opt`` extra::

    python -m agents.datasets --policy mpc --scenario default -n 100
    python -m agents.datasets --policy pd --scenario hard -n 100 --root data/minari
    python -m agents.datasets --policy logs/bc/default.pt --scenario default -n 100

Only load policy files and run folders you trust: loading them unpickles their files.
"""

from __future__ import annotations

import argparse
import os
import warnings
from pathlib import Path

import numpy as np

ENV_ID = "Formation6DOF-v0"
SCENARIOS = ("default", "hard", "realistic")
#: The env kwargs of every dataset beside its scenario: nothing the dynamics, the success test
#: or the floor (agents.optimal.config_key) depend on.
DATASET_ENV_KWARGS = {"actuators": {"action_exponent": 3.0},
                      "observation": {"guidance_features": True, "time_to_go": True}}
#: The per-step infos kept in a dataset (each row: the reset's, then each step's).
INFO_KEYS = ("state", "target", "position_error", "attitude_error", "delta_v", "is_success")
CONTROLLER_NAMES = ("mpc", "pd", "smc")
DATA_HINT = 'pip install -c constraints.txt -e ".[data]"'


def env_kwargs_for(scenario: str, extra: dict | None = None) -> dict:
    """The dataset env's kwargs: ``scenario``, :data:`DATASET_ENV_KWARGS` and ``extra`` merged
    over them section by section."""
    from formation_env.config import merge_overrides

    kwargs = merge_overrides({"scenario": scenario}, DATASET_ENV_KWARGS)
    return merge_overrides(kwargs, extra or {})


def dataset_id(scenario: str, policy: str, version: int = 0) -> str:
    """``formation/<scenario>/<policy>-v<version>``; a path's stem names a file or folder."""
    name = policy if policy in CONTROLLER_NAMES else Path(policy).stem or Path(policy).name
    name = "".join(c if c.isalnum() or c in "_." else "_" for c in name)
    return f"formation/{scenario}/{name}-v{version}"


def require_minari():
    """Import minari, or an ImportError naming the extra."""
    try:
        import minari
    except ImportError as err:
        raise ImportError(f"the datasets need the data extra (minari): {DATA_HINT}") from err
    return minari


# --- the policies -----------------------------------------------------------------------------
def make_policy(policy: str, n_envs: int, seed: int, env_kwargs: dict,
                policy_kwargs: dict | None = None):
    """``(policy, venv)`` for a controller name (built with ``policy_kwargs``, e.g. the MPC's
    ``margin_p``), a BC file (``*.pt``) or a run folder: the venv of ``n_envs`` envs seeded
    ``seed + i``, the run's VecNormalize where it has one."""
    from agents.envs import make_venv

    if policy in CONTROLLER_NAMES:
        venv = make_venv(ENV_ID, n_envs, "auto", seed, env_kwargs)
        return controller(policy, venv, policy_kwargs), venv
    path = Path(policy)
    if path.suffix == ".pt":
        from agents import bc_policy

        pol = bc_policy.load(path)
        return pol, make_venv(ENV_ID, n_envs, "auto", seed, env_kwargs)
    if (path / "args.yml").is_file():
        from agents.run_folder import load_policy, read_run

        run_args, _ = read_run(path)
        if run_args.get("residual"):
            raise ValueError(f"{path}: a residual run's actions are corrections; not supported")

        def factory(vecnorm):
            return make_venv(ENV_ID, n_envs, "auto", seed, env_kwargs,
                             normalize={} if vecnorm else None, normalize_path=vecnorm,
                             training=False)

        model, venv, _ = load_policy(path, factory, "best")
        return model, venv
    raise ValueError(f"--policy {policy!r} is neither a controller ({', '.join(CONTROLLER_NAMES)})"
                     ", a BC policy file (*.pt) nor a run folder (args.yml)")


def policy_env_kwargs(policy: str, scenario: str, extra: dict | None = None) -> dict:
    """The env a policy's dataset is recorded in: :func:`env_kwargs_for` for a controller;
    for a BC file or a run folder the env kwargs it was trained with (its observation layout),
    the scenario set to ``scenario`` and ``extra`` merged over them."""
    from formation_env.config import merge_overrides

    path = Path(policy)
    own = None
    if policy not in CONTROLLER_NAMES and path.suffix == ".pt":
        from agents import bc_policy

        own = bc_policy.load(path).env_kwargs
    elif policy not in CONTROLLER_NAMES and (path / "args.yml").is_file():
        from agents.run_folder import read_run

        own = read_run(path)[0].get("env_kwargs") or {}
    if own is None:
        return env_kwargs_for(scenario, extra)
    return merge_overrides(merge_overrides(dict(own), {"scenario": scenario}), extra or {})


def controller(name: str, venv, kwargs: dict | None = None):
    """The controller ``name`` of :data:`agents.CONTROLLERS` on ``venv``, built with
    ``kwargs``; for the MPC also ``hold_time`` [s]: the success ball is held in its plans
    over the last ``hold_time`` s instead of the task's ``success_hold_time`` (a longer one
    arrives earlier, leaving a follower of its plans time to settle)."""
    from agents import CONTROLLERS

    kwargs = dict(kwargs or {})
    hold = kwargs.pop("hold_time", None)
    ctrl = CONTROLLERS[name](venv, **kwargs)
    if hold is not None:
        if name != "mpc":
            raise ValueError(f"hold_time is an MPC setting, not {name}'s")
        from agents import optimal
        from formation_env.dynamics import layout as L

        ctrl.transfer_tpl = optimal.Transfer.from_config(
            ctrl.config, np.zeros(L.STATE_SIZE), np.zeros(7), ctrl.n_steps, hold_time=hold)
    return ctrl


def _raw(venv):
    """Map of the venv's observations to the env's own (a VecNormalize's undone)."""
    norm = getattr(venv, "unnormalize_obs", None)
    return (lambda o: np.asarray(norm(o), dtype=np.float32)) if norm else \
        (lambda o: np.asarray(o, dtype=np.float32))


# --- recording --------------------------------------------------------------------------------
def _info_row(info: dict) -> dict:
    return {k: np.asarray(info[k], dtype=np.float64 if k != "is_success" else bool)
            for k in INFO_KEYS if k in info}


def record(policy, venv, seed: int, first_id: int = 0, progress=None) -> list:
    """Play one episode in each env of ``venv`` (env ``i`` seeded ``seed + i``) with
    ``policy.predict`` (deterministic) and return them as Minari ``EpisodeBuffer``'s with ids
    ``first_id + i``. ``progress``: a tqdm bar advanced by one per env step taken."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    n, raw = venv.num_envs, _raw(venv)
    obs = venv.reset()
    resets = list(getattr(venv.unwrapped, "reset_infos", None) or [{}] * n)
    seen = [[o] for o in raw(obs)]
    acts = [[] for _ in range(n)]
    rew, term, trunc = ([[] for _ in range(n)] for _ in range(3))
    infos = [[_info_row(resets[i])] for i in range(n)]
    active, start, state = np.ones(n, dtype=bool), np.ones(n, dtype=bool), None
    while active.any():
        actions, state = policy.predict(obs, state=state, episode_start=start,
                                        deterministic=True)
        obs, rewards, dones, step_infos = venv.step(actions)
        start = dones
        nxt = raw(obs)
        if progress is not None:
            progress.update(int(active.sum()))
        for i in np.flatnonzero(active):
            info = step_infos[i]
            end = bool(dones[i])
            truncated = end and bool(info.get("TimeLimit.truncated", False))
            seen[i].append(raw(info["terminal_observation"]) if end else nxt[i])
            acts[i].append(np.asarray(actions[i], dtype=np.float32))
            rew[i].append(float(rewards[i]))
            term[i].append(end and not truncated)
            trunc[i].append(truncated)
            infos[i].append(_info_row(info))
            active[i] = not end
    return [EpisodeBuffer(id=first_id + i, seed=seed + i,
                          observations=np.stack(seen[i]), actions=np.stack(acts[i]),
                          rewards=rew[i], terminations=term[i], truncations=trunc[i],
                          infos=_stack_infos(infos[i]))
            for i in range(n)]


def _stack_infos(rows: list[dict]) -> dict:
    """Per-key stacks of the info rows: arrays for the vector keys, lists for the scalars
    (Minari 0.5.4's Arrow storage cannot read back a 1-D array's empty shape)."""
    out = {}
    for k in rows[0]:
        values = np.stack([r[k] for r in rows])
        out[k] = values if values.ndim > 1 else values.tolist()
    return out


def _describe(policy: str, scenario: str, seed: int, episodes: int, policy_kwargs) -> str:
    who = {"mpc": "the shrinking-horizon fuel-optimal MPC (agents.mpc) with the PD+ attitude law",
           "pd": "the PD+ controller (agents.controllers.PDPlusController)",
           "smc": "the sliding-surface controller (agents.controllers)"}.get(
        policy, f"the learned policy {Path(policy).name}")
    if policy_kwargs:
        who += " (" + ", ".join(f"{k} = {v}" for k, v in policy_kwargs.items()) + ")"
    return (f"{episodes} episodes of {who} on Formation6DOF-v0, scenario {scenario} "
            f"(formation-env configs/envs/{scenario}.yml), env seeds {seed}-{seed + episodes - 1}; "
            "infos: state, target, position_error, attitude_error, delta_v, is_success.")


def generate(policy: str, scenario: str = "default", episodes: int = 100, seed: int = 0,
             batch: int = 32, root: str | os.PathLike | None = None, name: str | None = None,
             env_extra: dict | None = None, progress: bool = True,
             policy_kwargs: dict | None = None):
    """Record ``episodes`` episodes of ``policy`` on ``scenario`` (in venvs of ``batch`` envs)
    and write them as the Minari dataset ``name`` (default :func:`dataset_id`) under ``root``
    (default: Minari's folder); returns the ``MinariDataset``. ``policy_kwargs``: a
    controller's keyword arguments (``{"margin_p": 0.3}`` for the MPC). An existing dataset
    of that id is replaced. ``env_extra``: env kwargs over the dataset's (e.g. ``{"task":
    {"max_episode_steps": 100}}``; the top-level ``max_episode_steps`` kwarg is not the same: the
    single env's time-to-go feature keeps counting to ``task.max_episode_steps``)."""
    minari = require_minari()
    before = os.environ.get("MINARI_DATASETS_PATH")
    if root is not None:
        os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        return _generate(minari, policy, scenario, episodes, seed, batch, name, env_extra,
                         progress, policy_kwargs or {})
    finally:
        if root is not None and before is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        elif root is not None:
            os.environ["MINARI_DATASETS_PATH"] = before


def _generate(minari, policy, scenario, episodes, seed, batch, name, env_extra, progress,
              policy_kwargs):
    from tqdm.auto import tqdm

    name = name or dataset_id(scenario, policy)
    kwargs = policy_env_kwargs(policy, scenario, env_extra)
    import gymnasium as gym

    import formation_env  # noqa: F401  (registers the env ids)
    from agents.rollout import time_limit

    env = gym.make(ENV_ID, **kwargs)
    steps = time_limit(env)
    buffers = []
    with tqdm(total=episodes * steps, desc=name, unit="step", disable=not progress,
              unit_scale=True) as bar:
        for first in range(0, episodes, batch):
            n = min(batch, episodes - first)
            pol, venv = make_policy(policy, n, seed + first, kwargs, policy_kwargs)
            try:
                new = record(pol, venv, seed + first, first, bar)
            finally:
                venv.close()
            bar.update(sum(steps - len(b) for b in new))  # episodes that ended early
            buffers += new
    if name in minari.list_local_datasets():
        minari.delete_dataset(name)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*author_email.*", category=UserWarning)
        dataset = minari.create_dataset_from_buffers(
            dataset_id=name, buffer=buffers, env=env, eval_env=env.spec,
            algorithm_name=policy if policy in CONTROLLER_NAMES else f"learned:{Path(policy).name}",
            author="the formation-env developers",
            code_permalink="formation-env: agents/datasets.py",
            description=_describe(policy, scenario, seed, episodes, policy_kwargs),
            data_format="arrow", requirements=["formation-env"])
    env.close()
    return dataset


def transitions(dataset) -> tuple[np.ndarray, np.ndarray]:
    """``(observations, actions)`` of every step of a Minari dataset, stacked (each step's
    observation is the one its action answered)."""
    obs, act = [], []
    for ep in dataset.iterate_episodes():
        obs.append(np.asarray(ep.observations)[:-1])
        act.append(np.asarray(ep.actions))
    return np.concatenate(obs).astype(np.float32), np.concatenate(act).astype(np.float32)


# --- command line -----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m agents.datasets",
        description="Record episodes of a controller or a learned policy on Formation6DOF-v0 "
                    "as a Minari dataset (the env spec stored: dataset.recover_environment()).")
    p.add_argument("--policy", default="mpc",
                   help="mpc, pd, smc, a BC policy file (*.pt, agents.bc) or a run folder "
                        "(default: %(default)s)")
    p.add_argument("--scenario", default="default", choices=SCENARIOS,
                   help="configs/envs scenario (default: %(default)s)")
    p.add_argument("-n", "--episodes", type=int, default=100, help="(default: %(default)s)")
    p.add_argument("--seed", type=int, default=0,
                   help="env seed of the first episode (default: %(default)s; the held-out "
                        "evaluations use 100000+)")
    p.add_argument("--batch", type=int, default=32,
                   help="episodes played at once in one vector env (default: %(default)s)")
    p.add_argument("--root", default=None,
                   help="datasets folder (default: $MINARI_DATASETS_PATH or ~/.minari/datasets)")
    p.add_argument("--id", default=None,
                   help="dataset id (default: formation/<scenario>/<name>-v0)")
    p.add_argument("--max-episode-steps", type=int, default=None,
                   help="episode length (default: the scenario's, 2000)")
    p.add_argument("--policy-kwargs", nargs="*", default=None, metavar="KEY:VALUE",
                   help="a controller's keyword arguments, e.g. margin_p:0.3 for the MPC")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.episodes < 1 or args.batch < 1 or args.seed < 0:
        raise SystemExit("error: --episodes and --batch must be >= 1, --seed >= 0")
    try:
        require_minari()
    except ImportError as err:
        raise SystemExit(f"error: {err}") from None
    extra = {"task": {"max_episode_steps": args.max_episode_steps}} \
        if args.max_episode_steps else None
    from agents.hyperparams import parse_key_values

    try:
        pkw = parse_key_values(args.policy_kwargs, "--policy-kwargs") if args.policy_kwargs \
            else None
    except ValueError as err:
        raise SystemExit(f"error: {' '.join(str(err).split())}") from None
    ds = generate(args.policy, args.scenario, args.episodes, args.seed, args.batch, args.root,
                  args.id, extra, not args.no_progress, pkw)
    print(f"wrote {ds.spec.dataset_id}: {ds.total_episodes} episodes, {ds.total_steps} steps, "
          f"in {Path(ds.spec.data_path).parent}")
    return ds


if __name__ == "__main__":
    main()
