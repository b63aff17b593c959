"""benchmarks/learning.py's --scenario: the controllers and the training runs fly it."""

from __future__ import annotations

import pytest

from .conftest import load_benchmark


@pytest.fixture(scope="module")
def learning():
    return load_benchmark("learning")


def test_with_scenario_joins_the_env_kwargs(learning):
    assert learning.with_scenario([], "realistic") == ["--env-kwargs", "scenario:realistic"]
    assert learning.with_scenario(["-n", "100", "--env-kwargs", "task:{a: 1}"], "hard") == [
        "-n", "100", "--env-kwargs", "scenario:hard", "task:{a: 1}"]


def test_controllers_fly_the_scenario(learning, monkeypatch, tmp_path):
    seen = []

    class Stop(Exception):
        pass

    def fake_make_venv(env_id, n, kind, seed, env_kwargs, **kw):
        seen.append(env_kwargs)
        raise Stop

    monkeypatch.setattr(learning, "make_venv", fake_make_venv)
    with pytest.raises(Stop):
        learning.main(["--scenario", "realistic", "--algos", "ppo", "--seeds", "0",
                       "--episodes", "1", "-f", str(tmp_path)])
    assert seen == [{"scenario": "realistic"}]


def _results(tmp_path, successes):
    """Benchmark results of one algorithm whose seeds reached ``successes`` (held-out)."""
    def row(s):
        return {"success_rate": s, "success_rate_low": max(0.0, s - 0.05),
                "success_rate_high": min(1.0, s + 0.05), "final_position_error_median": 0.1,
                "final_attitude_error_median": 0.01, "delta_v": 1.0, "dv_ratio_pd": 0.8,
                "dv_ratio_floor": 3.0 + s}

    runs = [{"algo": "sac", "seed": k, "run_dir": str(tmp_path / f"s{k}"), "wall_s": 10.0,
             "timesteps": 1000, "stopped_by": "budget", "best": {"row": row(s)},
             "final": {"row": row(s)}} for k, s in enumerate(successes)]
    return {"machine": "test", "jobs": 1, "episodes": 20, "train_args": [],
            "baselines": {"pd": {"summary": {}, "row": row(1.0)}}, "runs": runs}


def test_the_tables_give_the_iqm_and_its_interval_over_seeds(learning, tmp_path):
    successes = [0.0, 0.9, 0.95, 1.0, 1.0]
    out = learning.write(_results(tmp_path, successes), ["header"], tmp_path)
    best = next(a for a in out["aggregates"] if a["model"] == "best")
    value, low, high = best["success_iqm"]
    assert value == pytest.approx(learning.stats.iqm(successes))
    assert low <= value <= high and low < high  # five seeds that disagree: a real interval
    assert best["dv_floor_iqm"][0] == pytest.approx(3.0 + value)
    md = (tmp_path / "results.md").read_text()
    assert f"{value:.2f} [{low:.2f}, {high:.2f}]" in md
    assert "90% [85%, 95%]" in md  # a seed's interval over its episodes
    assert (tmp_path / "profiles.png").stat().st_size > 1000


def test_one_seed_has_no_interval_over_seeds(learning, tmp_path):
    out = learning.write(_results(tmp_path, [0.5]), ["header"], tmp_path)
    value, low, high = out["aggregates"][0]["success_iqm"]
    assert value == 0.5 and low != low and high != high  # NaN bounds



@pytest.mark.parametrize("env_id, flown", [
    ("Formation6DOF-v0", ["pd", "smc", "mpc"]),
    ("FormationGoal6DOF-v0", ["pd", "smc", "mpc"]),
    ("FormationDock6DOF-v0", ["dock", "dock_mpc"]),
])
def test_only_the_env_s_own_controllers_are_flown(learning, monkeypatch, tmp_path, env_id,
                                                  flown):
    seen = []

    class Stop(Exception):
        pass

    def fake_controller(name, episodes, env_id, env_kwargs=None):
        seen.append(name)
        return {}, [{"delta_v": 1.0}]

    def fake_train(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(learning, "evaluate_controller", fake_controller)
    monkeypatch.setattr(learning, "train_one", fake_train)
    with pytest.raises(Stop):
        learning.main(["--env", env_id, "--algos", "ppo", "--seeds", "0", "--episodes", "1",
                       "-f", str(tmp_path)])
    assert seen == flown


def test_the_tables_come_back_from_the_csv(learning, tmp_path):
    """--from-csv: the per-seed rows as written, the aggregates over seeds the same, and a
    success interval over the episodes from a row's count where the file has none."""
    first = learning.write(_results(tmp_path, [1.0, 0.5, 0.9]), ["machine: test"],
                           tmp_path)
    csv_file = tmp_path / "results.csv"
    again = learning.main(["--from-csv", str(csv_file), "--episodes", "20",
                           "-f", str(tmp_path / "again")])
    assert again["aggregates"] == first["aggregates"]
    assert "machine: test" in (tmp_path / "again" / "results.md").read_text()
    text = csv_file.read_text().replace(",0.45,0.55,", ",,,")  # seed 1's interval dropped
    (tmp_path / "bare.csv").write_text(text)
    bare = learning.main(["--from-csv", str(tmp_path / "bare.csv"), "--episodes", "20",
                          "-f", str(tmp_path / "bare")])
    row = next(r for r in bare["runs"] if r["seed"] == 1)["best"]["row"]
    assert row["success_rate_low"] < 0.5 < row["success_rate_high"] < 1.0
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(SystemExit, match=r"not a benchmarks/learning\.py results\.csv"):
        learning.main(["--from-csv", str(tmp_path / "other.csv"), "-f", str(tmp_path)])


@pytest.mark.parametrize("seed", [70_001, 99_999, 100_050])
def test_training_seeds_that_could_meet_the_held_out_episodes_are_refused(learning, seed,
                                                                          capsys):
    with pytest.raises(SystemExit):
        learning.main(["--seeds", "0", str(seed), "--episodes", "100"])
    assert f"seed {seed} trains" in capsys.readouterr().err


def test_seeds_clear_of_the_held_out_episodes_pass(learning):
    learning.check_seeds([0, 4, 70_000, 100_100], 100)
    with pytest.raises(ValueError, match=">= 0"):
        learning.check_seeds([-1], 100)
