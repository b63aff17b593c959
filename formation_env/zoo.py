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
"""

from __future__ import annotations

import functools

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
    def _preprocess_hyperparams(self, *args, **kwargs):
        result = original(self, *args, **kwargs)
        # ``_eval_env_kwargs_args`` is the zoo's record of --eval-env-kwargs (None: not given).
        if hasattr(self, "_eval_env_kwargs_args") and self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs
        return result

    manager_cls._preprocess_hyperparams = _preprocess_hyperparams
    setattr(manager_cls, _MARK, True)
    return True
