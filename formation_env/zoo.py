"""rl-baselines3-zoo support: ``python -m rl_zoo3.train ... --gym-packages formation_env``.

rl_zoo3 (2.8 and 2.9 at least) reads a recipe's ``env_kwargs`` from the hyperparameter file for
the training envs, but builds the evaluation env -- the one whose returns pick
``best_model.zip`` -- from the command line's ``--env-kwargs`` alone. With the shipped SAC recipe
(``env_kwargs: {actuators: {action_exponent: 3.0}}``) it would train on the cubic action map and
evaluate on the env's default linear one. The zoo's own rule is that the evaluation env takes the
training env's keyword arguments unless ``--eval-env-kwargs`` is given; :func:`patch_rl_zoo3`
makes it keep that rule for the file's ``env_kwargs`` too.

``import formation_env`` applies the patch when ``rl_zoo3.exp_manager`` is already loaded, which
is what ``rl_zoo3.train --gym-packages formation_env`` does; nothing else is changed, and
``Formation6DOF-v0`` keeps its defaults. A script that drives ``ExperimentManager`` itself and
imported formation_env first can call :func:`patch_rl_zoo3` directly.

The patch also makes the zoo train the recipes' blocks that use this project's extensions of
the zoo's schema (:mod:`agents.hyperparams`): ``eval_episodes`` (train.py's evaluation size:
the zoo has ``--eval-episodes``) is dropped, the class names ``FormationHerReplayBuffer`` /
``HerReplayBuffer`` / ``GoalFeaturesExtractor`` (and the activation and optimizer names of
``policy_kwargs``) become the classes, and SAC's ``n_steps`` beside
``FormationHerReplayBuffer`` goes into its ``replay_buffer_kwargs`` (as train.py does). A
``residual`` recipe is refused (the zoo cannot build the residual env). And it makes
``rl_zoo3.record_video`` build its env with the run's ``env_kwargs`` (saved in the run's
``config.yml``; ``rl_zoo3.enjoy`` reads them, ``record_video`` did not).

``rl_zoo3.record_video`` has no ``--gym-packages``; run any zoo script through this module,
which imports formation_env, applies the patch and runs the script with the rest of the
command line::

    python -m formation_env.zoo train --algo sac --env Formation6DOF-v0 ...
    python -m formation_env.zoo enjoy --algo sac --env Formation6DOF-v0 -f logs -n 2000
    python -m formation_env.zoo record_video --algo sac --env Formation6DOF-v0 -f logs -n 2000

(``--gym-packages`` is accepted by each and imported here.)
"""

from __future__ import annotations

import functools
import importlib
import runpy
import sys

#: Marks a patched ExperimentManager class (the patch is applied once).
_MARK = "_formation_env_eval_env_kwargs"


def patch_rl_zoo3(manager_cls=None) -> bool:
    """Make rl_zoo3's evaluation env use the training env's ``env_kwargs`` (the file's or the
    command line's) unless ``--eval-env-kwargs`` was given.

    Args:
        manager_cls: the class to patch; default ``rl_zoo3.exp_manager.ExperimentManager``.

    Returns:
        True if the class was patched now; False if it already was, or if it lacks the hooks
        the patch relies on (another rl_zoo3 version: then it is left alone).
    """
    if manager_cls is None:
        from rl_zoo3.exp_manager import ExperimentManager as manager_cls
    original = getattr(manager_cls, "_preprocess_hyperparams", None)
    if getattr(manager_cls, _MARK, False) or original is None:
        return False

    @functools.wraps(original)
    def _preprocess_hyperparams(self, hyperparams, *args, **kwargs):
        hyperparams = project_hyperparams(hyperparams)
        result = original(self, hyperparams, *args, **kwargs)
        # ``_eval_env_kwargs_args`` is the zoo's record of --eval-env-kwargs (None: not given).
        if hasattr(self, "_eval_env_kwargs_args") and self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs
        return result

    manager_cls._preprocess_hyperparams = _preprocess_hyperparams
    setattr(manager_cls, _MARK, True)
    _patch_create_test_env()
    return True


#: The project's keys that the zoo does not know and that do not change what is trained.
DROPPED_KEYS = ("eval_episodes",)


def project_hyperparams(hyperparams: dict) -> dict:
    """The hyperparameters with this project's extensions turned into what the zoo and SB3
    take (a new dict; see the module docstring): ``eval_episodes`` dropped, class names
    resolved, ``n_steps`` moved into ``FormationHerReplayBuffer``'s kwargs; ValueError for
    ``residual``."""
    hp = {k: v for k, v in hyperparams.items() if k not in DROPPED_KEYS}
    if "residual" in hp:
        raise ValueError("the recipe's 'residual' key (a residual policy over a controller) is "
                         "a train.py extension the zoo cannot build: train it with "
                         "python -m agents.train")
    policy_kwargs = hp.get("policy_kwargs")
    buffer = hp.get("replay_buffer_class")
    if isinstance(policy_kwargs, dict) or (isinstance(buffer, str) and "." not in buffer):
        from agents import hyperparams as H  # the project's recipe schema

        if isinstance(policy_kwargs, dict):
            hp["policy_kwargs"] = H.build_policy_kwargs(policy_kwargs)
        if isinstance(buffer, str) and buffer in H.NAMED_CLASSES.get("replay_buffer_class", ()):
            hp["replay_buffer_class"] = H.named_class("replay_buffer_class", buffer)
            H.n_step_her(hp)
    return hp


def _patch_create_test_env() -> None:
    """Make ``rl_zoo3.utils.create_test_env`` (what enjoy and record_video build their env
    with) lay the given ``env_kwargs`` over the run's ones in ``hyperparams["env_kwargs"]``
    (the saved ``config.yml``'s: ``record_video`` passes them there and ignored them; ``enjoy``
    removes them first, so it is unchanged)."""
    try:
        import rl_zoo3.utils as zoo_utils
    except ImportError:
        return
    original = getattr(zoo_utils, "create_test_env", None)
    if original is None or getattr(original, _MARK, False):
        return

    @functools.wraps(original)
    def create_test_env(*args, hyperparams=None, env_kwargs=None, **kwargs):
        hyperparams = dict(hyperparams or {})
        run_kwargs = hyperparams.pop("env_kwargs", None)
        if isinstance(run_kwargs, dict):
            env_kwargs = {**run_kwargs, **(env_kwargs or {})}
        return original(*args, hyperparams=hyperparams, env_kwargs=env_kwargs, **kwargs)

    setattr(create_test_env, _MARK, True)
    zoo_utils.create_test_env = create_test_env
    zoo = sys.modules.get("rl_zoo3")
    if zoo is not None and getattr(zoo, "create_test_env", None) is original:
        zoo.create_test_env = create_test_env  # enjoy imports it from the package


def main(argv: list[str] | None = None) -> None:
    """``python -m formation_env.zoo SCRIPT [ARGS]``: run ``rl_zoo3.SCRIPT`` (``train``,
    ``enjoy``, ``record_video``, ...) as ``python -m rl_zoo3.SCRIPT ARGS`` would, with
    formation_env imported and :func:`patch_rl_zoo3` applied first; ``--gym-packages P ...``
    is imported here and dropped for the scripts that do not take it (``record_video``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0].startswith("-"):
        raise SystemExit("usage: python -m formation_env.zoo {train,enjoy,record_video,...} "
                         "[the script's arguments]")
    script = argv.pop(0).removeprefix("rl_zoo3.")
    packages, rest, i = [], [], 0
    while i < len(argv):
        if argv[i] == "--gym-packages":
            i += 1
            while i < len(argv) and not argv[i].startswith("-"):
                packages.append(argv[i])
                i += 1
            continue
        rest.append(argv[i])
        i += 1
    import formation_env  # noqa: F401  (registers the envs)

    for name in packages:
        importlib.import_module(name)
    patch_rl_zoo3()
    if script in ("train", "enjoy") and packages:
        rest += ["--gym-packages", *packages]
    sys.argv = [f"rl_zoo3.{script}", *rest]
    runpy.run_module(f"rl_zoo3.{script}", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
