"""The real rl-baselines3-zoo on this env: ``python -m rl_zoo3.train ... --gym-packages
formation_env`` must train and evaluate on the same env settings (:mod:`formation_env.zoo`).

The tests that need rl_zoo3 (``pip install -c constraints.txt -e ".[zoo]"``) are skipped
without it; the patch itself is tested on a stand-in of the zoo's ExperimentManager.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.goal import FormationHerReplayBuffer, GoalFeaturesExtractor
from agents.hyperparams import config_path, load_hyperparams
from formation_env.config import make_config
from formation_env.zoo import main, patch_rl_zoo3, project_hyperparams

REPO = Path(__file__).resolve().parents[2]
ENV_ID = "Formation6DOF-v0"
GOAL = "FormationGoal6DOF-v0"


def _env():
    """The subprocesses' environment: the work tree importable (as in an editable install)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


class StandInManager:
    """The zoo's handling of env_kwargs (rl_zoo3 2.9.2, exp_manager.py), reduced to it."""

    def __init__(self, env_kwargs=None, eval_env_kwargs=None):
        self.env_kwargs = env_kwargs or {}
        self._eval_env_kwargs_args = eval_env_kwargs
        self.eval_env_kwargs = eval_env_kwargs or self.env_kwargs

    def _preprocess_hyperparams(self, hyperparams):
        if "env_kwargs" in hyperparams:
            self.env_kwargs = hyperparams.pop("env_kwargs")
        return hyperparams, None, [], None


RECIPE = {"env_kwargs": {"actuators": {"action_exponent": 3.0}}, "gamma": 0.98}


def test_stand_in_shows_the_zoo_bug():
    m = StandInManager()
    m._preprocess_hyperparams(dict(RECIPE))
    assert m.env_kwargs == RECIPE["env_kwargs"] and m.eval_env_kwargs == {}


def test_patch_makes_eval_follow_the_recipe_and_keeps_explicit_eval_kwargs():
    class Manager(StandInManager):
        pass

    assert patch_rl_zoo3(Manager) is True
    assert patch_rl_zoo3(Manager) is False  # once only
    m = Manager()
    hp, *_ = m._preprocess_hyperparams(dict(RECIPE))
    assert hp == {"gamma": 0.98}
    assert m.eval_env_kwargs == m.env_kwargs == RECIPE["env_kwargs"]
    # --eval-env-kwargs given: the zoo's choice stands
    m = Manager(eval_env_kwargs={"task": {"success_position": 0.5}})
    m._preprocess_hyperparams(dict(RECIPE))
    assert m.eval_env_kwargs == {"task": {"success_position": 0.5}}
    # --env-kwargs given (the zoo replaces the file's env_kwargs with them): eval follows
    m = Manager(env_kwargs={"dt": 2.0})
    m._preprocess_hyperparams({"env_kwargs": {"dt": 2.0}})
    assert m.eval_env_kwargs == {"dt": 2.0}
    m = StandInManager()  # the class itself is left as it was
    m._preprocess_hyperparams(dict(RECIPE))
    assert m.eval_env_kwargs == {}


def test_patch_leaves_an_unknown_manager_alone():
    class Other:
        pass

    assert patch_rl_zoo3(Other) is False
    assert not hasattr(Other, "_preprocess_hyperparams")


ALGOS = ("a2c", "ddpg", "ppo", "sac", "td3", "tqc")


def test_real_zoo_reads_every_recipe_for_both_envs(tmp_path):
    """rl_zoo3's own ExperimentManager on each configs/<algo>.yml, patched by
    ``import formation_env`` after the zoo (as --gym-packages does); no env is built. The keys
    left for the algorithm's constructor must be ones it takes."""
    pytest.importorskip("rl_zoo3")
    code = f"""
import inspect, json, sys
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import ALGOS
import formation_env  # what --gym-packages formation_env does: the patch applies here
out = {{}}
for env_id in {[ENV_ID, GOAL]!r}:
    for algo, path in {[(a, str(config_path(a))) for a in ALGOS]!r}:
        em = ExperimentManager(None, algo, env_id, {str(tmp_path)!r}, config=path)
        hp, _ = em.read_hyperparameters()
        hp, *_ = em._preprocess_hyperparams(hp)
        params = inspect.signature(ALGOS[algo].__init__).parameters
        unknown = sorted(k for k in hp if k not in params and k not in ("noise_type", "noise_std"))
        names = sorted(k for k, v in {{**hp, **hp.get("policy_kwargs", {{}})}}.items()
                       if k.endswith("_class") and isinstance(v, str))
        out[env_id + " " + algo] = {{"train": em.env_kwargs, "eval": em.eval_env_kwargs,
                                    "unknown": unknown + names}}
print(json.dumps(out))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, env=_env(), timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    for env_id in (ENV_ID, GOAL):
        for algo in ALGOS:
            got = result[f"{env_id} {algo}"]
            recipe = load_hyperparams(algo, env_id).get("env_kwargs") or {}
            assert got["train"] == got["eval"] == recipe, (env_id, algo)
            assert got["unknown"] == [], (env_id, algo)  # no eval_episodes, no class names


def test_project_keys_become_what_the_zoo_and_sb3_take():
    import yaml

    raw = yaml.safe_load(config_path("sac").read_text())[GOAL]
    assert raw["eval_episodes"] == 50 and raw["n_steps"] == 8  # the case this is about
    hp = project_hyperparams(dict(raw))
    assert "eval_episodes" not in hp and "n_steps" not in hp
    assert hp["replay_buffer_class"] is FormationHerReplayBuffer
    assert hp["replay_buffer_kwargs"]["n_steps"] == 8
    assert hp["replay_buffer_kwargs"]["gamma"] == raw["gamma"]
    assert hp["policy_kwargs"]["features_extractor_class"] is GoalFeaturesExtractor
    assert raw["policy_kwargs"]["features_extractor_class"] == "GoalFeaturesExtractor"  # a copy
    plain = {"n_timesteps": 10, "policy": "MlpPolicy", "n_steps": 8, "learning_rate": 1e-3}
    assert project_hyperparams(plain) == plain  # nothing else is touched
    with pytest.raises(ValueError, match="residual"):
        project_hyperparams({"residual": {"controller": "pd", "scale": 0.2}})


def test_patched_create_test_env_lays_the_cli_kwargs_over_the_runs():
    """rl_zoo3.record_video passes the run's config.yml (with env_kwargs) as hyperparams and
    only args.yml's env_kwargs (+ render_mode) as env_kwargs: the env must get both."""
    zoo_utils = pytest.importorskip("rl_zoo3.utils")
    patch_rl_zoo3()
    env = zoo_utils.create_test_env(
        ENV_ID, n_envs=1, hyperparams={"env_kwargs": {"actuators": {"action_exponent": 3.0}}},
        env_kwargs={"render_mode": "rgb_array"})
    (cfg,) = env.get_attr("config")
    assert cfg.scenario.actuators.action_exponent == 3.0
    assert env.get_attr("render_mode") == ["rgb_array"]
    env.close()


def test_runner_usage_and_script_arguments(monkeypatch):
    pytest.importorskip("rl_zoo3")
    with pytest.raises(SystemExit, match="usage"):
        main([])
    seen = {}

    def fake_run_module(name, run_name, alter_sys):
        seen.update(name=name, argv=list(sys.argv), run_name=run_name)

    monkeypatch.setattr("formation_env.zoo.runpy.run_module", fake_run_module)
    monkeypatch.setattr(sys, "argv", list(sys.argv))
    main(["record_video", "--algo", "sac", "--gym-packages", "formation_env", "-n", "5"])
    assert seen == {"name": "rl_zoo3.record_video", "run_name": "__main__",
                    "argv": ["rl_zoo3.record_video", "--algo", "sac", "-n", "5"]}
    main(["rl_zoo3.enjoy", "--gym-packages", "formation_env", "--algo", "sac"])
    assert seen["argv"] == ["rl_zoo3.enjoy", "--algo", "sac", "--gym-packages", "formation_env"]


# The zoo run, recording the env settings of every vec env the zoo builds (training and
# evaluation) from the envs themselves.
DRIVER = """
import json, runpy, sys
import rl_zoo3.exp_manager as zm

records = []
create_envs = zm.ExperimentManager.create_envs

def recording_create_envs(self, n_envs, eval_env=False, no_log=False):
    venv = create_envs(self, n_envs, eval_env=eval_env, no_log=no_log)
    records.append({"eval": bool(eval_env), "n_envs": venv.num_envs,
                    "configs": [c.to_dict() for c in venv.get_attr("config")]})
    return venv

zm.ExperimentManager.create_envs = recording_create_envs
sys.argv = ["rl_zoo3.train", *sys.argv[1:]]
try:
    runpy.run_module("rl_zoo3.train", run_name="__main__", alter_sys=True)
finally:
    with open("envs.json", "w") as f:
        json.dump(records, f)
"""


@pytest.mark.slow
def test_zoo_trains_and_evaluates_on_the_recipe_env(tmp_path):
    """The README's zoo command for a few thousand steps, evaluating twice."""
    pytest.importorskip("rl_zoo3")
    (tmp_path / "driver.py").write_text(DRIVER)
    cmd = [
        sys.executable, "driver.py",
        "--algo", "sac", "--env", ENV_ID, "--gym-packages", "formation_env",
        "--conf-file", str(config_path("sac")),
        "-n", "4096", "--eval-freq", "2048", "--eval-episodes", "1", "--seed", "0",
        "--num-threads", "1", "--device", "cpu", "-f", "logs",
        "-params", "learning_starts:1024",
    ]
    out = subprocess.run(cmd, cwd=tmp_path, env=_env(), capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, (out.stdout[-3000:], out.stderr[-3000:])
    records = json.loads((tmp_path / "envs.json").read_text())
    train = [r for r in records if not r["eval"]]
    evals = [r for r in records if r["eval"]]
    assert train and evals, records
    configs = [json.dumps(c, sort_keys=True) for r in records for c in r["configs"]]
    assert len(set(configs)) == 1, "training and evaluation envs differ"
    # ... and they are the recipe's settings (SAC's: the cubic action map and more)
    recipe = load_hyperparams("sac", ENV_ID).get("env_kwargs") or {}
    assert recipe, "the SAC recipe sets env_kwargs: the case this test is about"
    assert configs[0] == json.dumps(make_config(**recipe).to_dict(), sort_keys=True)
    runs = list((tmp_path / "logs" / "sac").glob(f"{ENV_ID}_*"))
    assert len(runs) == 1
    evaluations = np.load(runs[0] / "evaluations.npz")
    assert list(evaluations["timesteps"]) == [2048, 4096]
    assert (runs[0] / "best_model.zip").is_file()


def _zoo(tmp_path, *args, timeout=900):
    out = subprocess.run([sys.executable, "-m", "formation_env.zoo", *args], cwd=tmp_path,
                         env={**_env(), "MPLBACKEND": "Agg"}, capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, (args[0], out.stdout[-3000:], out.stderr[-3000:])
    return out


@pytest.mark.slow
@pytest.mark.parametrize("env_id, params", [
    (ENV_ID, ["n_envs:1", "learning_starts:100", "batch_size:32"]),
    (GOAL, ["n_envs:2", "learning_starts:120", "batch_size:32", "buffer_size:5000"]),
])
def test_zoo_train_then_enjoy_and_record_video_with_the_recipe_env(tmp_path, env_id, params):
    """The recipe trains with the zoo (the goal block too: eval_episodes, class names, n_steps),
    and rl_zoo3.enjoy and rl_zoo3.record_video replay the run on the recipe's env (SAC's
    observation has the guidance features: a default env would not fit the policy)."""
    pytest.importorskip("rl_zoo3")
    short = ["--env-kwargs", "task:{'max_episode_steps':50}"] if env_id == GOAL else []
    _zoo(tmp_path, "train", "--algo", "sac", "--env", env_id, "--gym-packages", "formation_env",
         "--conf-file", str(config_path("sac")), "-n", "300", "--eval-freq", "-1", "--seed", "0",
         "--num-threads", "1", "--device", "cpu", "-f", "logs", *short, "-params", *params)
    common = ["--algo", "sac", "--env", env_id, "--gym-packages", "formation_env", "-f", "logs",
              "-n", "20"]
    out = _zoo(tmp_path, "enjoy", *common, "--no-render")
    assert "Error" not in out.stderr
    _zoo(tmp_path, "record_video", *common, "-o", "video")
    (video,) = (tmp_path / "video").glob("*.mp4")
    assert video.stat().st_size > 0
