"""The evaluation's command line: bad flag values are one-line errors naming the flag and what
it allows (no traceback, nothing written), ``--help`` gives every flag a default and names the
command that was run, and building the parser imports neither torch nor SB3."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from agents import evaluate as ev
from agents.evaluate import build_parser, main

from .conftest import ROOT, SHORT

#: (flags, words the message must hold: the flag and what it allows)
BAD = [
    (["-n", "0"], ["-n/--episodes", "[1, 100000]", "got 0"]),
    (["-n", "-3"], ["-n/--episodes", "[1, 100000]"]),
    (["--episodes", "100000000"], ["-n/--episodes", "[1, 100000]"]),
    (["--seed", "-1"], ["--seed", ">= 0", "got -1"]),
    (["--tail", "-5"], ["--tail", "> 0", "got -5"]),
    (["--tail", "0"], ["--tail", "> 0"]),
    (["--tail", "nan"], ["--tail", "> 0"]),
    (["--tail", "inf"], ["--tail", "> 0"]),
    (["--frames", "-3"], ["--frames", "[0, 10000]", "got -3"]),
    (["--frames", "1000000"], ["--frames", "[0, 10000]"]),
    (["--load", "xyz"], ["--load", "best, final, last or a checkpoint step", "'xyz'"]),
    (["--load", "-200"], ["--load", "integer >= 0"]),
    (["--device", "gpu9"], ["--device", "cpu, cuda", "'gpu9'"]),
    (["--prefix", "a/b"], ["--prefix", "no /"]),
    (["--prefix", "../x"], ["--prefix", "no /"]),
    (["--env-kwargs", "foo"], ["--env-kwargs", "key:value"]),
    (["--env-kwargs", "task:[1"], ["--env-kwargs", "YAML"]),
    (["--env-kwargs", "foo:1"], ["--env-kwargs", "unknown argument 'foo'"]),
    (["--env-kwargs", "max_episode_steps:-1"], ["--env-kwargs", "max_episode_steps", "[1, "]),
    (["--env-kwargs", "max_episode_steps:abc"], ["--env-kwargs", "max_episode_steps"]),
    (["--env-kwargs", "dt:-1"], ["--env-kwargs", "scenario.dt", "> 0"]),
    (["--env-kwargs", "task:3"], ["--env-kwargs", "task must be a mapping"]),
    (["--env", "Nope-v0"], ["--env 'Nope-v0'", "not a registered Gymnasium env"]),
    (["--env", "no_such_module:Bar-v0"], ["--env", "No module named 'no_such_module'"]),
    (["--env", "bad id!"], ["--env", "not a registered Gymnasium env"]),
    (["--env", "CartPole-v1"], ["--env 'CartPole-v1'", "need a Formation env"]),
    (["--vec-env", "batched", "--env", "CartPole-v1"], ["--env 'CartPole-v1'"]),
]


def _one_line_error(capsys, argv):
    """main(argv) ends in SystemExit with one line "error: ..."; nothing else was printed to
    stderr and no traceback."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    text = str(exc.value.code)
    assert text.startswith("error: ") and "\n" not in text, text
    err = capsys.readouterr().err
    assert "Traceback" not in err and "Traceback" not in text
    return text


@pytest.mark.parametrize(("flags", "words"), BAD, ids=[" ".join(f) for f, _ in BAD])
def test_bad_value_is_a_one_line_error(capsys, tmp_path, flags, words):
    out = tmp_path / "out"
    text = _one_line_error(capsys, ["pd", "--no-plots", "--no-floor", "-o", str(out), *flags])
    for word in words:
        assert word in text, (word, text)
    assert not out.exists()  # nothing written


def test_out_and_floor_cache_must_be_folders(capsys, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me")
    text = _one_line_error(capsys, ["pd", "-o", str(a_file)])
    assert "-o/--out must be a folder" in text and str(a_file) in text
    text = _one_line_error(capsys, ["pd", "-o", str(tmp_path / "e"), "--floor-cache",
                                    str(a_file)])
    assert "--floor-cache must be a folder" in text
    assert a_file.read_text() == "keep me"


def test_out_that_cannot_be_created(capsys, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    text = _one_line_error(capsys, ["pd", "-n", "1", "--no-floor", "-o", str(a_file / "sub"),
                                    "--env-kwargs", "max_episode_steps:3"])
    assert "-o/--out: cannot create the folder" in text


def test_argparse_errors_exit_with_status_2(capsys):
    for flags in (["-n", "x"], ["--vec-env", "nope"], ["--seed", "1.5"]):
        with pytest.raises(SystemExit) as exc:
            main(["pd", *flags])
        assert exc.value.code == 2
        assert "Traceback" not in capsys.readouterr().err


def test_run_folder_with_bad_flags(sac_run, tmp_path, capsys):
    text = _one_line_error(capsys, [str(sac_run), "--no-plots", "-o", str(tmp_path / "e"),
                                    "--env-kwargs", "max_episode_steps:0"])
    assert "--env-kwargs" in text and "max_episode_steps" in text
    text = _one_line_error(capsys, [str(sac_run), "--env", "Nope-v0"])
    assert "--env 'Nope-v0'" in text
    text = _one_line_error(capsys, [str(sac_run), "--env", "CartPole-v1", "--no-plots",
                                    "-o", str(tmp_path / "e")])
    assert text.startswith("error: --env CartPole-v1 with the env kwargs of ")
    # another env's spaces: the run's VecNormalize statistics (or model) do not fit
    text = _one_line_error(capsys, [str(sac_run), "--env", "FormationMulti6DOF-v0", "-n", "1",
                                    "--no-plots", "-o", str(tmp_path / "e"), *SHORT])
    assert "does not fit env FormationMulti6DOF-v0" in text
    assert not (tmp_path / "e").exists()


def test_model_that_does_not_fit_the_env_is_one_line():
    from types import SimpleNamespace

    from gymnasium import spaces

    box = spaces.Box(-1, 1, (6,))
    model = SimpleNamespace(observation_space=spaces.Box(-1, 1, (39,)), action_space=box)
    venv = SimpleNamespace(observation_space=spaces.Box(-1, 1, (51,)), action_space=box,
                           close=lambda: None)
    with pytest.raises(SystemExit, match=r"error: m\.zip does not fit env E: its observation "
                                         r"shape is \(39,\), the env's \(51,\)"):
        ev._check_spaces(model, venv, "E", ev.Path("m.zip"))
    venv.observation_space = spaces.Box(-5, 5, (39,))  # other bounds, same shape: fine
    ev._check_spaces(model, venv, "E", ev.Path("m.zip"))


def test_run_folder_naming_an_unknown_env(sac_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(sac_run, run)
    text = (run / "args.yml").read_text().replace("env: Formation6DOF-v0", "env: Nope-v0")
    (run / "args.yml").write_text(text)
    (run / "manifest.json").unlink()  # a hand-edited run (with the manifest, refused for that)
    text = _one_line_error(capsys, [str(run), "--no-plots", "-o", str(tmp_path / "e")])
    assert "args.yml: env 'Nope-v0' is not a registered Gymnasium env" in text


def test_good_edge_values_run(tmp_path):
    s = main(["pd", "-n", "1", "--seed", "0", "--tail", "1.5", "--load", "final", "--no-plots",
              "--no-floor", "-o", str(tmp_path), "--prefix", "p_", "--env-kwargs",
              "max_episode_steps:3"])
    assert s["episodes"] == 1 and (tmp_path / "p_evaluation.yml").is_file()


def test_summary_names_the_tail_window(tmp_path, capsys):
    main(["pd", "-n", "1", "--tail", "2", "--no-plots", "--no-floor", "-o", str(tmp_path),
          "--env-kwargs", "max_episode_steps:3"])
    assert "last 2 s:" in capsys.readouterr().out


# --- --help -----------------------------------------------------------------------------------
def test_help_gives_every_flag_a_help_text_and_its_default():
    p = build_parser()
    for action in p._actions:
        if not action.option_strings or action.dest == "help":
            continue
        assert action.help, action.dest
        assert "default" in action.help, action.dest
    text = p.format_help()
    for shown in ("(default: 1000)", "(default: 300)", "(default: cpu)", "(default: auto)",
                  "(default: 20)", "(default: best)", "(default: 0, none)"):
        assert shown in text, shown
    assert text.count("(default: 1000)") == 1  # not twice
    assert "only load run folders you trust" in text.lower()
    assert "unpickles" in text


def test_help_names_the_command():
    assert build_parser().format_usage().startswith("usage: python -m agents.evaluate ")
    usage = build_parser("formation-evaluate").format_help()
    assert usage.startswith("usage: formation-evaluate ")
    assert "formation-evaluate pd --episodes 50" in usage


def test_console_script_passes_its_name(capsys):
    from agents.cli import evaluate

    with pytest.raises(SystemExit) as exc:
        evaluate(["--help"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("usage: formation-evaluate ")
    with pytest.raises(SystemExit) as exc:
        evaluate(["pd", "-n", "0"])
    assert "-n/--episodes" in str(exc.value.code)


def test_hints_name_the_wheel_install():
    assert 'pip install "formation-env[opt]"' in ev.OPT_HINT
    source = open(ev.__file__).read()
    assert "python train.py ..." not in source


def test_constants_agree_with_agents_envs():
    from agents import envs

    assert ev.DEFAULT_ENV == envs.DEFAULT_ENV
    assert ev.VEC_ENVS == envs.VEC_ENVS


def test_parser_imports_no_torch_or_sb3():
    """agents.evaluate itself imports neither at module level nor to build the parser (the
    package's ``agents/__init__`` is stubbed out: it imports SB3 for ALGOS)."""
    code = (
        "import sys, types; "
        f"pkg = types.ModuleType('agents'); pkg.__path__ = [{str(ROOT / 'agents')!r}]; "
        "sys.modules['agents'] = pkg; "
        "import agents.evaluate as ev; ev.build_parser().format_help(); "
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'sb3_contrib', 'gymnasium', "
        "'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_command_line_error_is_one_line_on_stderr():
    """The real command: exit status 1, one line on stderr."""
    out = subprocess.run([sys.executable, "-m", "agents.evaluate", "pd", "--tail", "-5"],
                         capture_output=True, text=True, cwd=ROOT, check=False)
    assert out.returncode == 1
    assert out.stderr.strip().splitlines() == ["error: --tail must be a number of seconds > 0, "
                                               "got -5"]


def test_ctrl_c_during_the_episodes_writes_nothing(tmp_path, monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    from agents import rollout  # main's evaluation runs the episodes there

    monkeypatch.setattr(rollout, "run_episodes", interrupted)
    with pytest.raises(SystemExit) as exc:
        main(["pd", "-n", "1", "--no-floor", "-o", str(tmp_path / "e"), "--env-kwargs",
              "max_episode_steps:3"])
    assert exc.value.code == 130
    assert "aborted: nothing written" in capsys.readouterr().err
    assert not list((tmp_path / "e").glob("*"))


def test_help_description_names_no_other_command():
    text = build_parser("formation-evaluate").format_help()
    assert "python -m" not in text and "``" not in text


def test_missing_opt_extra_hints_the_wheel_install(tmp_path, monkeypatch, capsys):
    from agents import optimal

    def missing():
        raise ImportError("no cvxpy")

    monkeypatch.setattr(optimal, "require_cvxpy", missing)
    text = _one_line_error(capsys, ["mpc", "-n", "1", "-o", str(tmp_path / "m")])
    assert "mpc controller needs the opt extra" in text
    assert 'pip install "formation-env[opt]"' in text
    main(["pd", "-n", "1", "--no-plots", "-o", str(tmp_path / "p"), "--env-kwargs",
          "max_episode_steps:3"])
    out = capsys.readouterr().out
    assert 'no fuel floor: it needs the opt extra (cvxpy, clarabel): pip install ' \
           '"formation-env[opt]"' in out


def test_a_model_file_as_target_names_its_run_folder(sac_run, capsys):
    text = _one_line_error(capsys, [str(sac_run / "best_model.zip")])
    assert "nor a run folder (no args.yml); give the run folder" in text
    assert str(sac_run) in text
    text = _one_line_error(capsys, ["no_such_controller"])
    assert "neither a controller (pd, smc, mpc, dock, dock_mpc) nor a run folder" in text
