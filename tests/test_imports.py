"""The physics imports without Gymnasium or SB3; the env still registers however it is reached."""

import subprocess
import sys

import pytest


def _run(code):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.parametrize("module", ["formation_env.dynamics", "formation_env.dynamics.kernel",
                                    "formation_env.simulation", "formation_env.config",
                                    "formation_env.core"])
def test_physics_imports_without_gymnasium_or_sb3(module):
    loaded = _run(f"import sys, {module}; "
                  "print(sorted(m for m in ('gymnasium', 'stable_baselines3', 'torch') "
                  "if m in sys.modules))")
    assert loaded == "[]"


@pytest.mark.parametrize("code", [
    "import gymnasium as gym, formation_env; gym.make('Formation6DOF-v0')",
    "import formation_env, gymnasium as gym; gym.make('Formation6DOF-v0')",
    "import formation_env.dynamics; import gymnasium as gym; gym.make('Formation6DOF-v0')",
    "import gymnasium as gym; gym.make('formation_env:Formation6DOF-v0')",
    "import formation_env, gymnasium as gym; gym.make_vec('Formation6DOF-v0', 2, "
    "vectorization_mode='vector_entry_point')",
])
def test_registration_in_any_import_order(code):
    _run(code + "; print('ok')")
