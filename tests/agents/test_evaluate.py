"""Evaluation of a saved run and of the controllers: metrics, files, figures."""

from __future__ import annotations

import math

import yaml

from agents.evaluate import main

from .conftest import SHORT


def test_evaluate_saved_run(sac_run, tmp_path):
    out = tmp_path / "eval"
    summary = main([str(sac_run), "--episodes", "2", "-o", str(out), *SHORT])
    assert summary["episodes"] == 2
    assert 0.0 <= summary["success_rate"] <= 1.0
    assert math.isfinite(summary["final_position_error"])
    assert math.isfinite(summary["delta_v"])
    data = yaml.safe_load((out / "evaluation.yml").read_text())
    assert len(data["episodes"]) == 2
    for name in ("trajectory_fig3.png", "trajectory_fig4.png", "errors.png",
                 "learning_curve.png"):
        assert (out / name).stat().st_size > 1000, name


def test_evaluate_prefix_names_the_files(sac_run, tmp_path):
    main([str(sac_run), "--episodes", "1", "-o", str(tmp_path), "--prefix", "sac_", *SHORT])
    for name in ("sac_evaluation.yml", "sac_trajectory_fig3.png", "sac_errors.png",
                 "sac_learning_curve.png"):
        assert (tmp_path / name).is_file(), name
    assert not (tmp_path / "evaluation.yml").exists()


def test_evaluate_final_and_checkpoint(sac_run, tmp_path):
    for which in ("final", "200"):
        s = main([str(sac_run), "--episodes", "1", "--load", which, "--no-plots",
                  "-o", str(tmp_path / which), *SHORT])
        assert s["episodes"] == 1


def test_evaluate_controller_with_frames(tmp_path):
    out = tmp_path / "pd"
    summary = main(["pd", "--episodes", "2", "-o", str(out), "--frames", "2",
                    "--env-kwargs", "max_episode_steps:300"])
    assert summary["episodes"] == 2 and summary["length"] == 300
    assert summary["final_position_error"] < summary["mean_position_error"]
    assert (out / "trajectory_fig3.png").is_file()


def test_episode_states_start_at_the_reset_state():
    """run_episodes records the start state from the innermost VecEnv's reset infos (the episode
    monitor's own are empty): T + 1 states, the first the seed's start."""
    import numpy as np

    from agents.controllers import PDPlusController
    from agents.envs import make_venv
    from agents.evaluate import run_episodes
    from formation_env.envs.spec import AdapterSpec

    venv = make_venv("Formation6DOF-v0", 2, "batched", 30, {"max_episode_steps": 5})
    episodes = run_episodes(PDPlusController(venv), venv)
    spec = AdapterSpec(venv.get_attr("config")[0])
    assert spec.max_episode_steps == 5  # --env-kwargs max_episode_steps is the task's limit
    for i, ep in enumerate(episodes):
        assert ep.states.shape == (6, 26) and len(ep.t) == 5
        np.testing.assert_array_equal(ep.states[0], spec.start(30 + i).x[0])
        assert not np.array_equal(ep.states[1], ep.states[0])
