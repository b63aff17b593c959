"""The residual option: the agent's action corrects the PD+ command."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from agents.controllers import PDPlusController
from agents.envs import make_raw_venv
from agents.evaluate import main as evaluate_main
from agents.residual import ResidualVecEnv, check_residual

from .conftest import ENV, run, saved_timesteps, train_cmd


def test_zero_correction_is_the_controller():
    """With a = 0 the residual env is flown by PD+, bit for bit; a correction adds scale * a."""
    plain, wrapped = make_raw_venv(ENV, 3, "batched", 4), make_raw_venv(ENV, 3, "batched", 4)
    res = ResidualVecEnv(wrapped, "pd", 0.3)
    plain.reset()
    res.reset()
    ctrl = PDPlusController(plain)
    for _ in range(50):
        base, _ = ctrl.predict(None)
        o1, r1, *_ = plain.step(base)
        o2, r2, *_ = res.step(np.zeros((3, 6), dtype=np.float32))
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
    a = np.full((3, 6), 0.5, dtype=np.float32)
    base, _ = ctrl.predict(None)
    plain.step(np.clip(base.astype(np.float64) + 0.3 * 0.5, -1, 1).astype(np.float32))
    res.step(a)
    np.testing.assert_array_equal(plain.get_attr("state"), res.get_attr("state"))


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ({"controller": "lqr"}, "residual.controller must be one of"),
        ({"scale": 0.0}, r"residual.scale must be a number in \(0, 2\]"),
        ({"scale": "big"}, "residual.scale"),
        ({"gain": 1.0}, "unknown key"),
        ("pd", "must be a mapping"),
    ],
)
def test_bad_residual_is_named(spec, message):
    with pytest.raises(ValueError, match=message):
        check_residual(spec)


def test_residual_action_is_checked():
    res = ResidualVecEnv(make_raw_venv(ENV, 2, "batched", 0))
    res.reset()
    with pytest.raises(ValueError, match=r"shape \(2, 6\)"):
        res.step(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="finite"):
        res.step(np.full((2, 6), np.nan))


def test_train_evaluate_resume_a_residual_run(tmp_path):
    """The residual survives evaluation, frames and --resume: with a tiny correction scale the
    run flies like PD+ (its untrained policy alone would not)."""
    out = run(train_cmd("sac", tmp_path, 200, "--eval-freq", "-1",
                        params=["residual:{controller: pd, scale: 0.001}"]))
    assert out.returncode == 0, out.stderr[-3000:]
    (run_dir,) = (tmp_path / "sac").iterdir()
    args = yaml.safe_load((run_dir / "args.yml").read_text())
    assert args["residual"] == {"controller": "pd", "scale": 0.001}
    assert args["env_kwargs"]["actuators"] == {"action_exponent": 3.0}  # sac.yml's
    common = ["--episodes", "2", "--no-plots", "--env-kwargs", "max_episode_steps:100"]
    res = evaluate_main([str(run_dir), "--load", "final", "--frames", "1",
                         "-o", str(tmp_path / "eval"), *common])
    pd = evaluate_main(["pd", "-o", str(tmp_path / "pd"), *common])
    assert res["length"] == pd["length"] == 100
    assert res["delta_v"] == pytest.approx(pd["delta_v"], rel=0.02)
    assert res["final_position_error"] == pytest.approx(pd["final_position_error"], rel=0.02)
    assert list((tmp_path / "eval" / "frames").glob("*.png"))
    more = run([*train_cmd("sac", tmp_path, 0)[:2], "--resume", str(run_dir), "-n", "400",
                "--eval-freq", "-1", "--no-progress", "--verbose", "0", "--summary-episodes", "0"])
    assert more.returncode == 0, more.stderr[-3000:]
    assert yaml.safe_load((run_dir / "args.yml").read_text())["residual"]["scale"] == 0.001
    assert saved_timesteps(run_dir / "Formation6DOF-v0.zip") >= 400


def test_bad_residual_in_params_is_named(tmp_path):
    bad = run(train_cmd("sac", tmp_path, 100, params=["residual:{scale: 5}"]))
    assert bad.returncode != 0 and "residual.scale" in bad.stderr and "-params" in bad.stderr
