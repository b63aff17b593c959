"""Same seed -> same trajectory, bit for bit, against digests saved before the schema refactor.

``tests/data/golden.json`` holds, per case, the SHA-256 of every step's state, observation,
per-step record, reason, success flag, success counter and delta-v for a fixed seed and a fixed
action sequence, computed with the code as it was before the schema refactor (issue 12). A
refactor of the parameter layout, the compiled passes or the config must leave them unchanged.

Regenerate (only for an intended change of behaviour, recorded in the env's Version History):
``python tests/test_golden.py``.
"""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from formation_env import core
from formation_env.config import make_config

GOLDEN = Path(__file__).parent / "data" / "golden.json"
N_STEPS = 120

#: name -> (make_config overrides, batch size)
CASES = {
    "default": ({}, 3),
    "seed": ({"scenario": "seed"}, 2),
    "randomized_cubic": ({"task": {"randomize_target": True},
                          "actuators": {"action_exponent": 3.0}}, 3),
    "rigid_body_frame_drag_torque": ({
        "leader_attitude": "rigid",
        "actuators": {"force_frame": "body"},
        "perturbations": {"drag_torque": True},
        "leader": {"cp_offset": [0.01, -0.02, 0.03], "drag_area": 2.0,
                   "inertia": [[0.07, 0.001, 0.0], [0.001, 0.05, 0.0], [0.0, 0.0, 0.004]]},
        "follower": {"cp_offset": [0.0, 0.02, -0.01], "mass": 80.0, "drag_coefficient": 2.0},
    }, 2),
    "inertial_controlled": ({"leader_attitude": "inertial", "leader_mode": "controlled",
                             "orbit": {"eccentricity": 0.05}}, 2),
    "unperturbed": ({"perturbations": {"j2": False, "drag": False, "gravity_gradient": False}},
                    2),
    "large_batch": ({"task": {"randomize_target": True}}, 80),
}


def digest(name):
    """The hex SHA-256 over every step of case ``name``."""
    overrides, n = CASES[name]
    overrides = dict(overrides)
    cfg = make_config(overrides.pop("scenario", "default"), **overrides)
    params = core.make_params(cfg)
    rng = np.random.default_rng(12)
    state = core.initial(rng, params, n)
    h = hashlib.sha256()
    res = core.evaluate_initial(state, params)
    for k in range(N_STEPS):
        for a in (res.state.x, res.observation, res.record, res.reason, res.is_success,
                  res.state.held, res.state.delta_v, res.state.target):
            h.update(np.ascontiguousarray(a).tobytes())
        action = rng.uniform(-1.2, 1.2, (n, 6))
        action[:, :3] *= 0.2 if k % 3 else 1.0
        res = core.step(res.state, action, params)
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(CASES))
def test_trajectory_is_bit_identical_to_the_saved_digest(name):
    saved = json.loads(GOLDEN.read_text())
    assert digest(name) == saved[name]


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps({name: digest(name) for name in sorted(CASES)}, indent=1) + "\n")
    print(GOLDEN.read_text())
