"""SAC + HER on FormationGoal6DOF-v0: the buffer, the goal features, the recipe, PD+ on goals."""

from __future__ import annotations

import subprocess

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3 import SAC, HerReplayBuffer

import formation_env  # noqa: F401  (registers the envs)
from agents.controllers import PDPlusController
from agents.envs import make_venv, resolve_vec_env
from agents.goal import FormationHerReplayBuffer, GoalFeaturesExtractor
from agents.hyperparams import load_hyperparams, named_class, split
from formation_env import core
from formation_env.config import make_config

from .conftest import ROOT

GOAL = "FormationGoal6DOF-v0"
SHORT = {"task": {"max_episode_steps": 50}}


def _sac(venv, buffer_class, share=False, **buffer_kwargs):
    return SAC("MultiInputPolicy", venv, replay_buffer_class=buffer_class,
               replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future",
                                     **buffer_kwargs},
               learning_starts=120, batch_size=32, buffer_size=5000, seed=0,
               policy_kwargs={"net_arch": [16], "features_extractor_class": GoalFeaturesExtractor,
                              "share_features_extractor": share})


@pytest.mark.parametrize("buffer_class, kwargs", [(FormationHerReplayBuffer, {}),
                                                  (HerReplayBuffer, {"copy_info_dict": True})])
@pytest.mark.parametrize("vec_env", ["batched", "dummy"])
def test_her_smoke_and_relabelled_rewards(buffer_class, kwargs, vec_env):
    venv = make_venv(GOAL, 2, vec_env, 0, SHORT)
    model = _sac(venv, buffer_class, **kwargs)
    model.learn(300)
    buf = model.replay_buffer
    assert buf.pos == 150 and model.num_timesteps == 300
    # the virtual samples' rewards are compute_reward on the stored reward inputs
    idx = np.arange(0, 140)
    stored = buf.infos[idx, np.zeros_like(idx)]
    ag = buf.next_observations["achieved_goal"][idx, 0]
    dg = buf.observations["desired_goal"][idx, 0]
    (got,) = venv.env_method("compute_reward", ag, dg, stored, indices=[0])  # what HER calls
    got = got.astype(np.float32)  # SB3 stores float32
    assert np.array_equal(got, buf.rewards[idx, 0])


def test_goal_features_are_the_default_env_features():
    """GoalFeaturesExtractor rebuilds Formation6DOF-v0's goal-dependent observation features
    (with guidance features) from the two goals."""
    env = gym.make(GOAL)
    obs, _ = env.reset(seed=4)
    for _ in range(30):
        obs, *_ = env.step(np.random.default_rng(0).uniform(-1, 1, 6))
    plant = env.unwrapped.plant
    p = core.make_params(make_config(task={"randomize_target": True,
                                           "target_distribution": "shell"},
                                     observation={"guidance_features": True}))
    ref = core.observation(core.State(plant.state, np.r_[plant.target_p[0], plant.target_q[0]]
                                      [None], np.zeros(1, dtype=np.int64), np.zeros(1)), p)[0]
    ext = GoalFeaturesExtractor(env.observation_space)
    with th.no_grad():
        f = ext({k: th.as_tensor(v[None], dtype=th.float32) for k, v in obs.items()})[0].numpy()
    assert f.shape == (14 + 32,)
    pairs = [(slice(14, 17), slice(0, 3)),     # e_p / 100 m
             (slice(17, 21), slice(6, 10)),    # q_e
             (slice(21, 24), slice(15, 18)),   # tanh(e_p / 3 m)
             (slice(24, 27), slice(21, 24)),   # tanh(phi / 0.05 rad)
             (slice(27, 39), slice(34, 46)),   # guidance errors, coarse and fine
             (slice(39, 46), slice(27, 34))]   # the target
    for a, b in pairs:
        np.testing.assert_allclose(f[a], ref[b], atol=2e-4)
    np.testing.assert_array_equal(f[:14], obs["observation"])


def test_recipe_and_named_classes():
    hp = load_hyperparams("sac", GOAL)
    settings, kwargs = split(hp, 6)
    assert settings["policy"] == "MultiInputPolicy"
    assert kwargs["replay_buffer_class"] is FormationHerReplayBuffer
    assert kwargs["policy_kwargs"]["features_extractor_class"] is GoalFeaturesExtractor
    assert hp["learning_starts"] > hp["n_envs"] * 2000  # HER samples after one episode
    with pytest.raises(ValueError, match="replay_buffer_class must be one of"):
        named_class("replay_buffer_class", "NoSuchBuffer")
    assert resolve_vec_env("auto", GOAL) == "batched"  # FormationGoalSB3VecEnv
    assert resolve_vec_env("dummy", GOAL) == "dummy"


def test_pd_flies_to_the_episode_goal():
    env = gym.make(GOAL, task={"max_episode_steps": 900, "success_hold_time": 100.0})
    ctrl = PDPlusController(env)
    for seed in (0,):
        obs, _ = env.reset(seed=seed)
        while True:
            action, _ = ctrl.predict(obs)
            assert action.shape == (6,)
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        assert info["is_success"] and not term
        assert np.linalg.norm(obs["achieved_goal"][:3] - obs["desired_goal"][:3]) < 0.1


@pytest.mark.slow
def test_train_py_trains_sac_her_from_the_recipe(tmp_path):
    cmd = ["python", str(ROOT / "train.py"), "--algo", "sac", "--env", GOAL, "-n", "600",
           "--seed", "0", "-f", str(tmp_path), "--eval-freq", "400", "--eval-episodes", "1",
           "--summary-episodes", "1", "--no-progress", "--verbose", "0", "--save-replay-buffer",
           "--env-kwargs", "task:{max_episode_steps: 50}",
           "-params", "n_envs:2", "learning_starts:200", "batch_size:32",
           "policy_kwargs:{net_arch: [16], features_extractor_class: GoalFeaturesExtractor, "
           "features_extractor_kwargs: {guidance_max_speed: 0.2}}"]  # the recipe's env's
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    (run,) = (tmp_path / "sac").iterdir()
    summary = yaml.safe_load((run / "summary.yml").read_text())
    assert summary["timesteps"] == 600
    assert (run / "replay_buffer.pkl").is_file()
    ev = subprocess.run(["python", "-m", "agents.evaluate", str(run), "-n", "2", "--no-plots",
                         "--no-floor", "-o", str(tmp_path / "eval")],
                        cwd=ROOT, capture_output=True, text=True)
    assert ev.returncode == 0, ev.stderr[-3000:]


def test_formation_buffer_samples_equal_sb3_her_samples():
    """FormationHerReplayBuffer.sample (one gather per array) draws the batch of SB3's
    HerReplayBuffer(copy_info_dict=True) bit for bit: the same transitions, relabelled goals,
    rewards (the env's compute_reward), dones, in the same order."""
    venv = make_venv(GOAL, 3, "auto", 0, SHORT)
    kw = dict(n_envs=3, n_sampled_goal=4, goal_selection_strategy="future")
    bufs = [FormationHerReplayBuffer(2000, venv.observation_space, venv.action_space, venv, **kw),
            HerReplayBuffer(2000, venv.observation_space, venv.action_space, venv,
                            copy_info_dict=True, **kw)]
    rng = np.random.default_rng(0)
    obs = venv.reset()
    for _ in range(130):
        a = rng.uniform(-1, 1, (3, 6)).astype(np.float32)
        nobs, r, d, infos = venv.step(a)
        for buf in bufs:
            buf.add(obs, nobs, a, r, d, infos)
        obs = nobs
    for seed in range(3):
        got = []
        for buf in bufs:
            np.random.seed(seed)  # noqa: NPY002  (both draw from the global generator)
            got.append(buf.sample(64))
        mine, sb3 = got
        for field in ("actions", "dones", "rewards"):
            assert th.equal(getattr(mine, field), getattr(sb3, field)), field
        for key in mine.observations:
            assert th.equal(mine.observations[key], sb3.observations[key]), key
            assert th.equal(mine.next_observations[key], sb3.next_observations[key]), key


def test_sac_her_trains_the_same_on_the_batched_and_the_dummy_vec_env():
    """Same seed, same training bit for bit, whichever VecEnv (the batched one's rows are the
    single envs'; HER's relabelled rewards come from either env_method)."""
    params = []
    for vec_env in ("batched", "dummy", "batched"):
        model = _sac(make_venv(GOAL, 2, vec_env, 0, SHORT), FormationHerReplayBuffer)
        model.learn(300)
        params.append([p.detach().clone() for p in model.policy.parameters()])
    for other in params[1:]:
        assert all(th.equal(a, b) for a, b in zip(params[0], other))


def test_shared_extractor_and_its_memo_change_no_result(monkeypatch):
    """The recipe's share_features_extractor (one parameter-free extractor for the actor and
    the critic) and the extractor's memo of its last two inputs give the training of separate
    extractors computing every call, bit for bit."""
    runs = []
    for share, memo in ((False, False), (True, True)):
        if not memo:
            monkeypatch.setattr(GoalFeaturesExtractor, "forward",
                                lambda self, obs: self._features(obs["observation"],
                                                                 obs["achieved_goal"],
                                                                 obs["desired_goal"]))
        else:
            monkeypatch.undo()
        model = _sac(make_venv(GOAL, 2, "batched", 0, SHORT), FormationHerReplayBuffer, share)
        model.learn(300)
        runs.append([p.detach().clone() for p in model.policy.parameters()])
    assert all(th.equal(a, b) for a, b in zip(*runs))


def test_extractor_memo_serves_equal_inputs_only():
    env = gym.make(GOAL)
    ext = GoalFeaturesExtractor(env.observation_space)
    env.observation_space.seed(0)
    batch = [env.observation_space.sample() for _ in range(8)]
    obs = {k: th.as_tensor(np.stack([b[k] for b in batch]), dtype=th.float32) for k in batch[0]}
    first = ext(obs)
    assert ext({k: v.clone() for k, v in obs.items()}) is first  # equal values: the memo
    obs["desired_goal"][0, :3] = 5.0  # the caller changes its tensor in place: computed anew
    again = ext(obs)
    assert again is not first and not th.equal(again, first)
    assert th.equal(again, ext._features(*(obs[k] for k in ("observation", "achieved_goal",
                                                            "desired_goal"))))


@pytest.mark.parametrize("terminate", [False, True])
def test_n_step_returns_are_the_discounted_rewards_under_the_samples_goal(terminate):
    """FormationHerReplayBuffer(n_steps=5): each sampled return is the discounted sum of the
    next m = min(5, steps left in the episode) rewards -- the stored ones for a real sample,
    compute_reward of each step's achieved pose and the sample's goal for a relabelled one --
    the next observation is that of the m-th step, the discount gamma^m, and done the m-th
    step's termination (not a time limit). Transitions are identified by their (unique)
    random actions; the expected values are computed one step at a time."""
    n, gamma = 5, 0.9
    task = {"max_episode_steps": 23}
    if terminate:  # a low tumbling limit: the random torques end episodes early
        task["max_rate"] = 0.1
    venv = make_venv(GOAL, 2, "auto", 0, {"task": task})
    buf = FormationHerReplayBuffer(1000, venv.observation_space, venv.action_space, venv,
                                   n_envs=2, n_sampled_goal=2, n_steps=n, gamma=gamma)
    rng = np.random.default_rng(1)
    obs = venv.reset()
    for _ in range(80):
        a = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
        obs_after, r, d, infos = venv.step(a)
        nobs = {k: v.copy() for k, v in obs_after.items()}
        for j in np.flatnonzero(d):  # what SB3 stores: the episode's last observation
            for k, v in infos[j]["terminal_observation"].items():
                nobs[k][j] = v
        buf.add(obs, nobs, a, r, d, infos)
        obs = obs_after
    np.random.seed(0)  # noqa: NPY002
    batch = buf.sample(200)
    actions = buf.actions[:buf.pos]
    n_real = 200 - int(buf.her_ratio * 200)
    seen_done = seen_short = 0
    for i in range(200):
        rows, envs = np.nonzero(np.all(actions == batch.actions[i].numpy(), axis=-1))
        (row,), (e,) = rows, envs
        end = buf.ep_start[row, e] + buf.ep_length[row, e]  # no wrap: the buffer is not full
        m = min(n, end - row)
        goal = batch.observations["desired_goal"][i].numpy()
        steps = range(row, row + m)
        if i < n_real:
            np.testing.assert_array_equal(goal, buf.observations["desired_goal"][row, e])
            r = [buf.rewards[k, e] for k in steps]
        else:
            r = [np.float32(venv.env_method(
                "compute_reward", buf.next_observations["achieved_goal"][k, e], goal,
                buf.infos[k, e], indices=[0])[0]) for k in steps]
        want = sum(gamma ** j * float(rj) for j, rj in enumerate(r))
        assert batch.rewards[i, 0].item() == pytest.approx(want, rel=1e-5, abs=1e-5)
        assert batch.discounts[i, 0].item() == pytest.approx(gamma ** m, rel=1e-6)
        last = row + m - 1
        np.testing.assert_array_equal(batch.next_observations["achieved_goal"][i].numpy(),
                                      buf.next_observations["achieved_goal"][last, e])
        np.testing.assert_array_equal(batch.next_observations["desired_goal"][i].numpy(), goal)
        done = buf.dones[last, e] * (1 - buf.timeouts[last, e])
        assert batch.dones[i, 0].item() == done
        seen_done += int(done)
        seen_short += int(m < n)
    assert seen_short > 0 and (seen_done > 0) == terminate


def test_n_steps_go_into_the_her_buffer_with_the_recipes_gamma():
    hp = {"replay_buffer_class": "FormationHerReplayBuffer", "n_steps": 8, "gamma": 0.97,
          "replay_buffer_kwargs": {"n_sampled_goal": 4}}
    _, kwargs = split(hp, 6)
    assert "n_steps" not in kwargs
    assert kwargs["replay_buffer_kwargs"] == {"n_sampled_goal": 4, "n_steps": 8, "gamma": 0.97}
    with pytest.raises(ValueError, match=r"replay_buffer_kwargs\.gamma = 0\.99 differs"):
        split({**hp, "replay_buffer_kwargs": {"gamma": 0.99}}, 6)
    venv = make_venv(GOAL, 1, "auto", 0, SHORT)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
            FormationHerReplayBuffer(100, venv.observation_space, venv.action_space, venv,
                                     n_steps=bad)


def test_train_refuses_an_extractor_that_is_not_the_envs():
    """The goal recipe's GoalFeaturesExtractor must compute the env's features: a guidance
    field or scale changed on one side only is a one-line error naming both fields."""
    from agents.train import build_parser, prepare

    argv = ["--algo", "sac", "--env", GOAL, "--seed", "0", "-f", "/nonexistent-not-written"]
    assert prepare(build_parser().parse_args(argv))["args"].env == GOAL  # the recipe agrees
    for extra, message in [
        (["--env-kwargs", "reward:{guidance_max_speed: 0.3}"],
         "features_extractor_kwargs.guidance_max_speed = 0.2 but the env's "
         "reward.guidance_max_speed = 0.3"),
        (["--env-kwargs", "observation:{fine_position: 2.0}"],
         "features_extractor_kwargs.fine_position = 3 (the default) but the env's "
         "observation.fine_position = 2"),
    ]:
        with pytest.raises(ValueError, match="GoalFeaturesExtractor must compute") as err:
            prepare(build_parser().parse_args([*argv, *extra]))
        assert message in str(err.value)
    # both sides changed together: accepted
    prepare(build_parser().parse_args([
        *argv, "--env-kwargs", "reward:{guidance_max_speed: 0.3}", "-params",
        "policy_kwargs:{net_arch: [64, 64], features_extractor_class: GoalFeaturesExtractor, "
        "features_extractor_kwargs: {guidance_max_speed: 0.3}}"]))


@pytest.mark.parametrize("venv_of", [
    lambda: gym.make(GOAL, **SHORT),
    lambda: make_venv(GOAL, 2, "dummy", 0, SHORT),
    lambda: make_venv(GOAL, 2, "batched", 0, SHORT),
], ids=["gym.make", "dummy", "batched"])
def test_stock_sb3_her_with_default_kwargs(venv_of):
    """SB3's HER docs as they are: SAC("MultiInputPolicy", env, replay_buffer_class=
    HerReplayBuffer) with the default replay_buffer_kwargs (copy_info_dict=False: SB3 keeps no
    infos and passes empty dicts to compute_reward). The rewards it recomputes are the env's:
    for the real goals they equal the stored rewards. The memory starts empty, so each adapter
    must record its own steps (the batched one did not; it passed after the others had flown
    the same seed-0 poses)."""
    from formation_env.envs.goal import TRANSITION_MEMORY_SIZE, TRANSITIONS

    TRANSITIONS.resize(TRANSITION_MEMORY_SIZE)
    env = venv_of()
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                learning_starts=120, batch_size=32, buffer_size=5000, seed=0,
                policy_kwargs={"net_arch": [16]})
    assert not model.replay_buffer.copy_info_dict
    model.learn(300)
    buf, venv = model.replay_buffer, model.get_env()
    n = buf.pos
    for e in range(buf.n_envs):
        ag = buf.next_observations["achieved_goal"][:n, e]
        dg = buf.observations["desired_goal"][:n, e]
        (got,) = venv.env_method("compute_reward", ag, dg, [{} for _ in range(n)],
                                 indices=[0])  # what HER calls
        assert np.array_equal(got.astype(np.float32), buf.rewards[:n, e])
    batch = buf.sample(64, None)  # real and relabelled transitions
    assert np.isfinite(batch.rewards.numpy()).all()


def test_train_turns_the_transition_memory_off_where_the_buffer_keeps_infos():
    from agents.session import _transition_memory_off_if_unused
    from formation_env.envs.goal import TRANSITION_MEMORY_SIZE, TRANSITIONS

    try:
        for hp, capacity in (({}, TRANSITION_MEMORY_SIZE),
                             ({"replay_buffer_class": "HerReplayBuffer"}, TRANSITION_MEMORY_SIZE),
                             ({"replay_buffer_class": "HerReplayBuffer",
                               "replay_buffer_kwargs": {"copy_info_dict": True}}, 0),
                             ({"replay_buffer_class": "FormationHerReplayBuffer"}, 0)):
            TRANSITIONS.resize(TRANSITION_MEMORY_SIZE)
            _transition_memory_off_if_unused(hp)
            assert TRANSITIONS.capacity == capacity, hp
    finally:
        TRANSITIONS.resize(TRANSITION_MEMORY_SIZE)
