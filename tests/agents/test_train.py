"""train.py end to end, in subprocesses: every algorithm, the run folder; the one-line errors of
bad command-line values and of damaged run folders given to --resume (Ctrl-C: test_interrupt.py).
"""

from __future__ import annotations

import shutil
import zipfile

import pytest
import yaml

from agents import ALGOS
from agents.train import main

from .conftest import (
    assert_run_intact,
    resume_args,
    run,
    saved_timesteps,
    train_args,
    train_cmd,
)


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_smoke_every_algorithm(algo, tmp_path):
    out = run(train_cmd(algo, tmp_path, 300))
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    (run_dir,) = (tmp_path / algo).iterdir()
    assert run_dir.name == "Formation6DOF-v0_1"
    for name in ("Formation6DOF-v0.zip", "best_model.zip", "rl_model_200_steps.zip",
                 "config.yml", "args.yml", "monitor.csv", "evaluations.npz", "summary.yml"):
        assert (run_dir / name).is_file(), name
    assert list((run_dir / "tb").rglob("events.out.tfevents.*"))
    assert saved_timesteps(run_dir / "Formation6DOF-v0.zip") >= 300
    if algo in ("ppo", "a2c"):  # the shipped configs normalise observations
        assert (run_dir / "vecnormalize.pkl").is_file()
    else:  # only with --save-replay-buffer
        assert not list(run_dir.glob("*replay_buffer*"))
    args = yaml.safe_load((run_dir / "args.yml").read_text())
    assert args["algo"] == algo and args["vec_env"] == "batched"
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert config["n_envs"] == 2 and config["n_timesteps"] == 300
    assert "success" in out.stdout  # the closing summary


def test_bad_hyperparameter_is_named(tmp_path):
    out = run(train_cmd("sac", tmp_path, 100, params=["learnig_rate:0.1"]))
    assert out.returncode != 0
    assert "learnig_rate" in out.stderr
    assert not (tmp_path / "sac").exists()  # nothing written for a bad config


def test_config_env_kwargs_reach_the_env_under_the_cli(tmp_path):
    """A config's env_kwargs apply; --env-kwargs merges over them section by section."""
    conf = tmp_path / "sac.yml"
    conf.write_text("Formation6DOF-v0:\n  env_kwargs:\n    actuators: {action_exponent: 3.0}\n"
                    "    task: {success_position: 2.0}\n")
    out = run(train_cmd("sac", tmp_path, 100, "--eval-freq", "-1", "--conf-file", str(conf),
                        "--env-kwargs", "max_episode_steps:100",
                        'task:{success_hold_time: 50.0}'))
    assert out.returncode == 0, out.stderr[-3000:]
    args = yaml.safe_load((tmp_path / "sac" / "Formation6DOF-v0_1" / "args.yml").read_text())
    assert args["env_kwargs"] == {
        "actuators": {"action_exponent": 3.0},
        "task": {"success_position": 2.0, "success_hold_time": 50.0},
        "max_episode_steps": 100,
    }


def test_tensorboard_has_reward_terms_and_success(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = run(train_cmd("sac", tmp_path, 1000, "--eval-freq", "-1"))
    assert out.returncode == 0, out.stderr[-3000:]
    (events,) = (tmp_path / "sac").rglob("events.out.tfevents.*")
    acc = EventAccumulator(str(events))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("episode/reward_velocity", "episode/reward_terminal", "rollout/success_rate",
                "episode/position_error", "episode/delta_v"):
        assert tag in tags, sorted(tags)


# --- bad command-line values: one line naming the flag, nothing written --------------------------
BAD_CLI = [
    (["-n", "-5"], "-n must be an integer in [1, 1e+12], or -1"),
    (["-n", "0"], "-n must be an integer in [1, 1e+12], or -1"),
    (["--max-minutes", "-1"], "--max-minutes must be a number of minutes > 0"),
    (["--max-minutes", "0"], "--max-minutes must be a number of minutes > 0"),
    (["--n-envs", "0"], "--n-envs must be a positive integer, or -1"),
    (["--eval-freq", "0"], "--eval-freq must be a positive integer, or -1"),
    (["--save-freq", "-2"], "--save-freq must be a positive integer, or -1"),
    (["--eval-episodes", "0"], "--eval-episodes must be an integer >= 1, or -1"),
    (["-params", "eval_episodes:0"], "eval_episodes must be an integer >= 1, got 0"),
    (["--stop-success", "1.5"], "--stop-success must be a number in [0, 1]"),
    (["--stop-success", "-0.1"], "--stop-success must be a number in [0, 1]"),
    (["--stop-patience", "0"], "--stop-patience must be an integer >= 1"),
    (["--threads", "0"], "--threads must be an integer >= 1"),
    (["--summary-episodes", "-1"], "--summary-episodes must be an integer >= 0"),
    (["--seed", "-3"], "--seed must be an integer in [0, 2147483647], or -1"),
    (["-params", "batch_size:0"], "batch_size must be an integer >= 1, got 0"),
    (["-params", "batch_size:32.5"], "batch_size must be an integer >= 1"),
    (["-params", "learning_rate:0"], "learning_rate must be a number > 0"),
    (["-params", "learning_rate:lin_-1"], "learning_rate must be a number > 0"),
    (["-params", "buffer_size:0"], "buffer_size must be an integer >= 1"),
    (["-params", "gamma:0"], "gamma must be a number in (0, 1]"),
    (["-params", "gamma:1.01"], "gamma must be a number in (0, 1]"),
    (["-params", "n_steps:0"], "n_steps must be an integer >= 1"),
    (["-params", "train_freq:0"], "train_freq must be an integer >= 1"),
    (["-params", "train_freq:[4, steps]"], "train_freq must be an integer >= 1"),
    (["-params", "gradient_steps:0"], "gradient_steps must be an integer >= 1, or -1"),
    (["-params", "tau:2"], "tau must be a number in (0, 1]"),
    (["-params", "learning_starts:-1"], "learning_starts must be an integer >= 0"),
    (["-params", "noise_type:pink"], "noise_type must be 'normal' or 'ornstein-uhlenbeck'"),
    (["-n", "99999999999999999999"], "-n must be an integer in [1, 1e+12], or -1"),
    (["--device", "potato"], "--device must be cpu, cuda, cuda:<k>, mps or auto, got 'potato'"),
]


@pytest.mark.parametrize(("flags", "message"), BAD_CLI, ids=[" ".join(f) for f, _ in BAD_CLI])
def test_bad_cli_value_is_one_line_naming_the_flag(tmp_path, capsys, flags, message):
    with pytest.raises(SystemExit) as exc:
        main(train_args("sac", tmp_path, 100, *flags))
    text = str(exc.value)
    assert text.startswith("error: ") and message in text and "\n" not in text, text
    if flags[0] == "-params":
        assert "configs/sac.yml (with -params)" in text
    assert not (tmp_path / "sac").exists()  # checked before the run folder is made


def test_ppo_hyperparameter_ranges(tmp_path):
    for value, message in (("n_epochs:0", "n_epochs must be an integer >= 1"),
                           ("gae_lambda:1.5", "gae_lambda must be a number in [0, 1]"),
                           ("clip_range:0", "clip_range must be a number > 0"),
                           ("max_grad_norm:-1", "max_grad_norm must be a number > 0")):
        with pytest.raises(SystemExit, match=message.replace("[", r"\[").replace("]", r"\]")):
            main(train_args("ppo", tmp_path, 100, params=[value]))
    assert not (tmp_path / "ppo").exists()


def test_minus_one_keeps_the_configs_values(tmp_path):
    conf = tmp_path / "sac.yml"
    conf.write_text("Formation6DOF-v0:\n  n_timesteps: 64\n  n_envs: 2\n")
    args = train_args("sac", tmp_path, -1, "--n-envs", "-1", "--eval-freq", "-1",
                      "--save-freq", "-1", "--summary-episodes", "0", "--conf-file", str(conf))
    summary = main(args)
    assert summary["target_timesteps"] == 64 and summary["timesteps"] >= 64
    config = yaml.safe_load((tmp_path / "sac" / "Formation6DOF-v0_1" / "config.yml").read_text())
    assert config["n_envs"] == 2


@pytest.mark.parametrize(("extra", "params", "message"), [
    (["--env-kwargs", "task:{success_position: -1}"], [], "--env-kwargs"),
    (["--env-kwargs", "no_such_kwarg:1"], [], "no_such_kwarg"),
    ([], ["policy_kwargs:{net_arch: abc}"], "policy_kwargs.net_arch must be a list of layer"),
    ([], ["policy_kwargs:{net_arch: [-5]}"], "policy_kwargs.net_arch must be a list of layer"),
    ([], ["policy_kwargs:{net_arch: {pi: [0]}}"], "policy_kwargs.net_arch must be"),
    ([], ["policy_kwargs:{no_such_kwarg: 1}"], "no_such_kwarg"),
    ([], ["policy_kwargs:{activation_fn: nope}"], "activation_fn"),
])
def test_rejected_env_or_model_value_leaves_no_run_folder(tmp_path, extra, params, message):
    """Rejected by the env or by the algorithm: one line, and no (empty) run folder stays."""
    with pytest.raises(SystemExit) as exc:
        main(train_args("sac", tmp_path, 100, *extra, params=params))
    text = str(exc.value)
    assert text.startswith("error: ") and message in text and "\n" not in text, text
    assert not (tmp_path / "sac").exists()


# --- damaged run folders given to --resume ---------------------------------------------------
@pytest.fixture
def run_copy(sac_run, tmp_path):
    """A copy of the finished SAC run (400 steps, checkpoints at 200 and 400), to damage."""
    copy = tmp_path / "run"
    shutil.copytree(sac_run, copy)
    return copy


def _truncate(path, keep=0.5):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _resume_error(run_dir, *extra):
    with pytest.raises(SystemExit) as exc:
        main(resume_args(run_dir, 500, *extra))
    text = str(exc.value)
    assert text.startswith("error: ") and "\n" not in text, text
    return text


def test_resume_falls_back_from_a_truncated_final_model(run_copy, capsys):
    """The truncated final zip (SB3 itself: 'AssertionError: No data found') is skipped with
    one line; the run continues from the newest intact checkpoint."""
    final = run_copy / "Formation6DOF-v0.zip"
    _truncate(final)
    (run_copy / "rl_model_400_steps.zip").unlink()  # the final one's twin: fall back further
    summary = main(resume_args(run_copy, 300))
    out = capsys.readouterr().out
    assert ("resume: Formation6DOF-v0.zip is damaged (" in out and "truncated" in out
            and "falling back to rl_model_200_steps.zip, the newest intact checkpoint" in out)
    assert "rl_model_200_steps.zip at 200 steps -> 300" in out
    assert summary["timesteps"] >= 300 and saved_timesteps(final) == summary["timesteps"]
    assert_run_intact(run_copy)


def test_resume_skips_a_zip_with_a_corrupt_member(run_copy, capsys):
    final = run_copy / "Formation6DOF-v0.zip"
    with zipfile.ZipFile(final) as zf:
        info = zf.getinfo("policy.pth")
    data = bytearray(final.read_bytes())
    middle = info.header_offset + 30 + len(info.filename) + info.compress_size // 2
    data[middle] ^= 0xFF  # a flipped byte inside policy.pth: the CRC no longer checks out
    final.write_bytes(bytes(data))
    corrupt = bytes(data)
    main(resume_args(run_copy, 500))
    out = capsys.readouterr().out
    assert "Formation6DOF-v0.zip is damaged (its SHA-256 differs from manifest.json" in out
    assert "falling back to rl_model_400_steps.zip" in out
    # a run without a manifest (older): the zip's own CRCs find it
    (run_copy / "rl_model_400_steps.zip").write_bytes(corrupt)
    (run_copy / "manifest.json").unlink()
    main(resume_args(run_copy, 600))
    assert "rl_model_400_steps.zip (member policy.pth is corrupt)" in capsys.readouterr().out


def test_resume_without_any_loadable_model(run_copy):
    for path in run_copy.glob("*.zip"):
        if path.name != "best_model.zip":
            _truncate(path)
    text = _resume_error(run_copy)
    assert "no loadable model" in text and "Formation6DOF-v0.zip" in text
    assert "rl_model_200_steps.zip" in text and "rl_model_400_steps.zip" in text


def test_resume_refuses_missing_vecnormalize(run_copy, capsys):
    (run_copy / "vecnormalize.pkl").unlink()
    text = _resume_error(run_copy)
    assert "vecnormalize.pkl" in text and "missing" in text and "--fresh-normalization" in text
    summary = main(resume_args(run_copy, 500, "--fresh-normalization"))
    assert "starting new VecNormalize statistics" in capsys.readouterr().out
    assert summary["timesteps"] >= 500 and (run_copy / "vecnormalize.pkl").is_file()


def test_resume_refuses_damaged_vecnormalize(run_copy):
    _truncate(run_copy / "vecnormalize.pkl")
    text = _resume_error(run_copy)
    assert "vecnormalize.pkl" in text and "damaged" in text and "--fresh-normalization" in text


@pytest.mark.parametrize(("name", "content", "message"), [
    ("args.yml", "", "args.yml: the file is empty"),
    ("args.yml", "algo: [unclosed\n", "args.yml: not valid YAML"),
    ("args.yml", "- just\n- a list\n", "args.yml: must be a mapping"),
    ("config.yml", "", "config.yml: the file is empty"),
])
def test_resume_reports_a_damaged_file(run_copy, name, content, message):
    (run_copy / name).write_text(content)
    text = _resume_error(run_copy)  # the manifest: refused before it is read
    assert f"{name}: " in text and "manifest.json records" in text, text
    (run_copy / "manifest.json").unlink()  # a run from before manifests: its own checks
    assert message in _resume_error(run_copy)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("algo", "dqn", "field algo is 'dqn', not one of a2c, ddpg, ppo, sac, td3, tqc"),
    ("seed", "abc", "field seed must be an integer"),
    ("n_envs", 0, "field n_envs must be a positive integer"),
    ("env_kwargs", "oops", "field env_kwargs must be a mapping"),
    ("env", None, "field env must be an env id"),
])
def test_resume_reports_a_bad_args_field(run_copy, field, value, message):
    (run_copy / "manifest.json").unlink()  # else refused as altered, before these checks
    args = yaml.safe_load((run_copy / "args.yml").read_text())
    args[field] = value
    (run_copy / "args.yml").write_text(yaml.safe_dump(args))
    text = _resume_error(run_copy)
    assert "args.yml" in text and message in text, text


def test_resume_reports_missing_args_field_and_bad_config_value(run_copy):
    (run_copy / "manifest.json").unlink()  # else refused as altered, before these checks
    args = yaml.safe_load((run_copy / "args.yml").read_text())
    config = yaml.safe_load((run_copy / "config.yml").read_text())
    (run_copy / "args.yml").write_text(yaml.safe_dump({k: v for k, v in args.items()
                                                       if k != "seed"}))
    assert "args.yml: field 'seed' is missing" in _resume_error(run_copy)
    (run_copy / "args.yml").write_text(yaml.safe_dump(args))
    (run_copy / "config.yml").write_text(yaml.safe_dump({**config, "batch_size": 0}))
    text = _resume_error(run_copy)
    assert "config.yml: batch_size must be an integer >= 1, got 0" in text
    (run_copy / "config.yml").write_text(yaml.safe_dump({**config, "learnig_rate": 0.1}))
    assert "config.yml: unknown hyperparameter 'learnig_rate'" in _resume_error(run_copy)


def test_resume_of_a_folder_that_is_no_run(tmp_path):
    assert "not a run folder (no args.yml)" in _resume_error(tmp_path)


def test_resume_removes_stale_temporary_files(run_copy):
    """A process killed with SIGKILL while writing leaves a hidden temporary file; the old file
    beside it is whole and the next --resume removes the leftover."""
    stale = run_copy / ".Formation6DOF-v0.zip.999999999.tmp"
    stale.write_bytes(b"PK\x03\x04 half a zip")
    scratch = run_copy / ".evaluations.999999999.sb3.npz"  # SB3's own evaluations write
    scratch.write_bytes(b"PK")
    main(resume_args(run_copy, 500))
    assert not stale.exists() and not scratch.exists()
    assert_run_intact(run_copy)


def test_args_yml_holds_the_run_flags_not_the_sweep_flags(sac_run):
    """``args.yml`` records what a resume and the evaluation read; the flags of ``--optimize``
    (:data:`agents.train.SWEEP_KEYS`) are not a run's."""
    from agents.train import SWEEP_KEYS

    args = yaml.safe_load((sac_run / "args.yml").read_text())
    assert {"algo", "env", "seed", "n_timesteps", "env_kwargs", "eval_freq"} <= set(args)
    assert not set(SWEEP_KEYS) & set(args)
