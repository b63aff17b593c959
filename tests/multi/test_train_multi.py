"""FormationMulti6DOF-v0 through train.py's env factory (one SB3 row per follower)."""

from __future__ import annotations

import numpy as np

from agents.envs import make_raw_venv
from formation_env import core


def test_the_env_factory_builds_one_row_per_follower_and_keeps_the_step_clock():
    venv = make_raw_venv("FormationMulti6DOF-v0", 2, "auto", 0,
                         {"formation": "triangle", "observation": {"time_to_go": True}})
    try:
        assert venv.num_envs == 2 * 3
        obs = venv.reset()
        blocks = {b.name: start for b, start in core.observation_blocks(
            core.make_params(venv.plant.config))}
        j = blocks["time_to_go"]
        limit = venv.plant.config.task.max_episode_steps
        np.testing.assert_allclose(obs[:, j], 1.0, rtol=1e-6)
        for k in range(1, 6):
            obs, *_ = venv.step(np.zeros((venv.num_envs, 6), dtype=np.float32))
            # (T - t) / T after k steps: the multi batch carries the core's step counter
            np.testing.assert_allclose(obs[:, j], (limit - k) / limit, rtol=1e-6)
    finally:
        venv.close()


def test_evaluation_counts_whole_formations(tmp_path):
    """train.py evaluates one episode per follower row and ranks / stops on the formation's
    success (every follower and no collision), reported per formation."""
    import yaml

    from agents.train import main
    from tests.agents.conftest import TINY

    easy = ("task:{success_position: 1000.0, success_velocity: 10.0, success_attitude_deg: 180.0, "
            "success_rate_deg: 1000.0, success_hold_time: 0.0}")
    main(["--algo", "ppo", "--env", "FormationMulti6DOF-v0", "-n", "400", "--seed", "0",
          "-f", str(tmp_path), "--n-envs", "1", "--eval-freq", "60", "--eval-episodes", "2",
          "--stop-success", "0.9", "--stop-patience", "2", "--save-freq", "-1",
          "--summary-episodes", "2", "--no-progress", "--verbose", "0",
          "--env-kwargs", "formation:triangle", "max_episode_steps:10", easy,
          "-params", *TINY["ppo"]])
    (run_dir,) = (tmp_path / "ppo").iterdir()
    with np.load(run_dir / "evaluations.npz") as ev:
        # 2 formations x 3 followers: one episode per row in every evaluation
        assert ev["successes"].shape == (2, 6) and ev["successes"].all()
        # the evaluation frequency counts env steps (follower rows): 60 steps = 20 vector steps
        assert ev["timesteps"].tolist() == [60, 120]
    summary = yaml.safe_load((run_dir / "summary.yml").read_text())
    assert summary["stopped_by"] == ("solved: success >= 90% in 2 consecutive evaluations of "
                                     "2 formations")
    final = summary["final_evaluation"]
    assert final["episodes"] == 6  # 2 formations x 3 followers
    assert final["formation_success_rate"] == 1.0 and final["collision_rate"] == 0.0
