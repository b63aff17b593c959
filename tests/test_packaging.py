"""Packaging: the wheel carries the named scenarios, the training recipes, ``py.typed`` and the
console scripts, and works installed outside the repository.

The wheel is built the way a release is, sdist first and the wheel from the unpacked sdist,
with setuptools' PEP 517 hooks called directly (no build isolation, nothing downloaded) on a
copy of the project in a temporary folder, so that nothing is written into the work tree.

The slow test installs it into a fresh venv outside the repository. So as not to install torch
and the rest again, that venv is made without pip and reaches this interpreter's site-packages
through a ``.pth`` file (its own site-packages, which holds the wheel, comes first on sys.path);
the wheel goes in with ``pip install --no-deps --ignore-installed`` run by the venv's python.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest
import yaml

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
#: What the build needs from the work tree (pyproject.toml names README.md as the readme and
#: LICENSE as the license file).
PROJECT_FILES = ("pyproject.toml", "README.md", "LICENSE", "formation_env", "agents", "configs")
SCENARIOS = sorted(p.name for p in (REPO / "configs" / "envs").glob("*.yml"))
RECIPES = sorted(p.name for p in (REPO / "configs").glob("*.yml"))
SEARCH_SPACES = sorted(p.name for p in (REPO / "configs" / "search").glob("*.yml"))


def _run(cmd, cwd, env=None, timeout=1800):  # a hang guard only
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{cmd} failed:\n{out.stdout[-4000:]}\n{out.stderr[-4000:]}"
    return out.stdout


def _hook(hook: str, source: Path, outdir: Path) -> Path:
    code = f"import setuptools.build_meta as b; print(b.{hook}({str(outdir)!r}))"
    name = _run([sys.executable, "-c", code], cwd=source).strip().splitlines()[-1]
    return outdir / name


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    pytest.importorskip("setuptools")
    root = tmp_path_factory.mktemp("build")
    src, dist = root / "src", root / "dist"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    for name in PROJECT_FILES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=ignore)
        else:
            shutil.copy2(REPO / name, src / name)
    sdist = _hook("build_sdist", src, dist)
    with tarfile.open(sdist) as tar:
        safe = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
        tar.extractall(root / "sdist", **safe)
    (unpacked,) = (root / "sdist").iterdir()
    return _hook("build_wheel", unpacked, dist)


# --- fast: the configuration and the wheel's contents ------------------------------------------
def test_package_list_holds_every_code_package():
    """The package list is explicit (two data packages live in configs/): nothing forgotten."""
    from setuptools import find_packages

    found = set(find_packages(str(REPO), include=["formation_env*", "agents*"]))
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"


def test_package_data_maps_onto_the_folders_the_code_falls_back_to():
    """One source of truth: the wheel's data packages are configs/envs and configs."""
    from agents import hyperparams
    from formation_env import config

    package_dir = PYPROJECT["tool"]["setuptools"]["package-dir"]
    assert REPO / package_dir["formation_env.scenarios"] == REPO / "configs" / "envs"
    assert REPO / package_dir["agents.recipes"] == REPO / "configs"
    # in the work tree (editable install) the code reads those very folders
    assert config.SCENARIO_DIR == REPO / "configs" / "envs"
    assert hyperparams.CONFIG_DIR == REPO / "configs"
    assert {"default", "seed", "hard"} <= set(config.available_scenarios())


def test_wheel_contents(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        (dist_info,) = {n.split("/")[0] for n in names if n.split("/")[0].endswith(".dist-info")}
        metadata = zf.read(f"{dist_info}/METADATA").decode()
        entry_points = zf.read(f"{dist_info}/entry_points.txt").decode()
        sac = yaml.safe_load(zf.read("agents/recipes/sac.yml"))
    assert {f"formation_env/scenarios/{n}" for n in SCENARIOS} <= names
    assert {f"agents/recipes/{n}" for n in RECIPES} <= names
    assert SEARCH_SPACES and {f"agents/recipes/search/{n}" for n in SEARCH_SPACES} <= names
    assert not any(n.startswith("agents/recipes/envs/") for n in names)  # envs once, not twice
    assert "formation_env/py.typed" in names
    assert {"formation_env/config.py", "formation_env/dynamics/kernel.py",
            "formation_env/envs/formation.py", "agents/train.py", "agents/cli.py"} <= names
    assert not any(n.startswith(("tests/", "configs/", "benchmarks/")) for n in names)
    assert "License-Expression: MIT" in metadata
    assert "formation-train = agents.cli:train" in entry_points
    assert "formation-evaluate = agents.cli:evaluate" in entry_points
    assert sac == yaml.safe_load((REPO / "configs" / "sac.yml").read_text())


def test_unpacked_wheel_reads_its_own_package_data(wheel, tmp_path):
    """The package-data lookup of an installed wheel, from a folder outside the repository."""
    site, cwd = tmp_path / "site", tmp_path / "elsewhere"
    cwd.mkdir()
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(site)
    code = """
import gymnasium as gym
import formation_env
from agents import hyperparams
from formation_env import config
print(formation_env.__file__)
print(config.SCENARIO_DIR)
print(hyperparams.CONFIG_DIR)
print(sorted(config.available_scenarios()))
print(gym.make("Formation6DOF-v0", scenario="seed").unwrapped.config.name)
print(sorted(hyperparams.load_hyperparams("sac", "Formation6DOF-v0")))
print(hyperparams.search_space_path("sac").is_file())
"""
    env = {**os.environ, "PYTHONPATH": str(site)}
    lines = _run([sys.executable, "-c", code], cwd=cwd, env=env).strip().splitlines()[-7:]
    assert lines[0] == str(site / "formation_env" / "__init__.py")
    assert lines[1] == str(site / "formation_env" / "scenarios")
    assert lines[2] == str(site / "agents" / "recipes")
    assert lines[3] == str(sorted(Path(n).stem for n in SCENARIOS))
    assert lines[4] == "seed"
    assert "env_kwargs" in lines[5]
    assert lines[6] == "True"  # configs/search/sac.yml as agents/recipes/search/sac.yml


# --- slow: a real install into a fresh venv, the console scripts ------------------------------
def _site_dirs() -> list[str]:
    """This interpreter's site-packages folders (those a .pth file brought in too)."""
    dirs = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    dirs += [p for p in sys.path if p.rstrip("/").endswith(("site-packages", "dist-packages"))]
    out = []
    for d in dirs:
        if d and Path(d).is_dir() and Path(d).resolve() != REPO and d not in out:
            out.append(d)
    return out


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_trains_and_evaluates_from_elsewhere(wheel, tmp_path):
    venv, work = tmp_path / "venv", tmp_path / "work"
    work.mkdir()
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                   cwd=work).strip()
    Path(purelib, "_parent_env.pth").write_text("\n".join(_site_dirs()) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["OMP_NUM_THREADS"] = "1"
    _run([str(python), "-m", "pip", "install", "--no-deps", "--ignore-installed", "--no-index",
          "--no-compile", "--disable-pip-version-check", str(wheel)], cwd=work, env=env)

    code = """
import gymnasium as gym
import formation_env
from formation_env import config
print(formation_env.__file__)
print(gym.make("Formation6DOF-v0", scenario="seed").unwrapped.config.name)
"""
    lines = _run([str(python), "-c", code], cwd=work, env=env).strip().splitlines()[-2:]
    assert Path(lines[0]).is_relative_to(Path(purelib)), lines[0]
    assert lines[1] == "seed"

    # a few hundred steps of the shipped SAC recipe on a named scenario, evaluated once
    _run([str(venv / "bin" / "formation-train"), "--algo", "sac", "-n", "640", "--seed", "0",
          "--env-kwargs", "scenario:seed", "-params", "learning_starts:320",
          "--eval-freq", "320", "--eval-episodes", "1", "--save-freq", "-1",
          "--summary-episodes", "1", "--verbose", "0", "--no-progress"], cwd=work, env=env)
    run = work / "logs" / "sac" / "Formation6DOF-v0_1"
    args = yaml.safe_load((run / "args.yml").read_text())
    recipe = yaml.safe_load((REPO / "configs" / "sac.yml").read_text())["Formation6DOF-v0"]
    assert args["env_kwargs"] == {**(recipe.get("env_kwargs") or {}), "scenario": "seed"}
    assert args["n_envs"] == recipe.get("n_envs", 1)
    assert yaml.safe_load((run / "summary.yml").read_text())["timesteps"] >= 640
    assert (run / "best_model.zip").is_file()

    _run([str(venv / "bin" / "formation-evaluate"), str(run), "--episodes", "1", "--no-plots"],
         cwd=work, env=env)
    summary = yaml.safe_load((run / "eval" / "evaluation.yml").read_text())["summary"]
    assert summary["env"] == "Formation6DOF-v0"


def test_wheel_says_who_it_is(wheel):
    """``pip show`` (pip >= 25.1 reads License-Expression) names the license; the wheel
    carries the license text, classifiers and keywords."""
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        (meta_name,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        meta = zf.read(meta_name).decode()
        licenses = [n for n in names if n.endswith("/LICENSE") and ".dist-info/" in n]
        assert licenses and "MIT License" in zf.read(licenses[0]).decode()
    lines = meta.splitlines()
    assert "License-Expression: MIT" in lines
    assert "License-File: LICENSE" in lines
    classifiers = [line.split(": ", 1)[1] for line in lines if line.startswith("Classifier: ")]
    assert "Topic :: Scientific/Engineering :: Physics" in classifiers
    assert any(line.startswith("Keywords: ") and "gymnasium" in line for line in lines)
