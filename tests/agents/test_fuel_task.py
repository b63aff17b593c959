"""The fuel scenario's return ranks the fuel floor above PD+ (benchmarks/fuel_task.py; needs
the opt extra)."""

from __future__ import annotations

import importlib.util

import gymnasium as gym
import pytest

import formation_env  # noqa: F401
from formation_env.config import make_config

from .conftest import ENV, ROOT

pytest.importorskip("cvxpy")
pytest.importorskip("clarabel")


def _fuel_task():
    spec = importlib.util.spec_from_file_location("fuel_task", ROOT / "benchmarks" / "fuel_task.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fuel_scenario_prices_the_floor_above_pd():
    """The scenario's undiscounted return: the floor's forces beat PD+ (needs the opt extra)."""
    ft = _fuel_task()
    cfg = make_config("fuel")
    env = gym.make(ENV, scenario=cfg)
    act, floor = ft.floor_policy(cfg, 1000)
    best = ft.run(env, 1000, act)
    pd = ft.run(env, 1000, ft.pd_policy(env))
    assert best["success"] and pd["success"]
    # the floor is the least delta-v of any policy that succeeds (less 1 % for its tolerance
    # margin, which costs ~0.05 %, and the linearisation): PD+ succeeding below it would mean
    # it is not one (measured 1.05 m/s, 3.2 floors)
    assert best["delta_v"] == pytest.approx(floor, rel=0.01) and pd["delta_v"] > 0.99 * floor
    # between two policies that succeed the non-fuel terms differ by at most ~7-9
    # (configs/envs/fuel.yml: the hold bonus is the same, progress within 1, the position
    # terms within ~6, guidance ~1 per cm/s of departure; measured 8.7 in PD+'s favour), the
    # fuel term here by 73: a gap of 20, over twice what the other terms can make, is the fuel
    # price ranking them (measured 64)
    assert best["return"] > pd["return"] + 20.0
