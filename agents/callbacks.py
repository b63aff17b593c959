"""Training callbacks: TensorBoard episode statistics, the wall-time budget, the evaluation that
picks the best model by success and stops a solved run -- and the run's crash-safe files
(written by :mod:`agents.run_files`, signals deferred by :mod:`agents.interrupts`; their names
are re-exported here).

Crash-safe files (:func:`write_files`): every file of a run is written to a hidden temporary
name in its own folder (``.<name>.<pid>.tmp``), flushed to disk and only then ``os.replace``-d
over the old one, so a reader (``--resume``, the evaluation) sees either the previous complete
file or the new complete one, never a half-written file. While files are written, Ctrl-C,
SIGTERM and SIGHUP are deferred (:class:`Interrupts`): they cannot raise inside ``torch.save``
or pickle.

Each run folder also holds ``manifest.json``: the size and SHA-256 of every file written there
(:func:`write_files` keeps it for the folders registered with :func:`track_manifest`), so that
``--resume`` and the evaluation can refuse a truncated or altered file *before* unpickling it
(:func:`check_run_files`). It guards against damage, not against a malicious folder: the SB3
zips, ``vecnormalize.pkl`` and the replay buffers are pickles, and loading a run folder from
someone else runs their code, like any pickle (whoever wrote the files can write the manifest).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
)

from agents.envs import MULTI_EPISODE_INFO_KEYS, find_vecnormalize
from agents.interrupts import (  # noqa: F401  (re-exported)
    INTERRUPTS,
    STOP_SIGNALS,
    Interrupts,
    PipeSafeStream,
    pipe_safe_output,
)
from agents.run_files import (  # noqa: F401  (re-exported)
    MANIFEST,
    RunFileError,
    Writer,
    check_run_files,
    file_problem,
    is_temp_file,
    model_writer,
    npz_writer,
    read_manifest,
    remove_files,
    replay_buffer_writer,
    save_model,
    sha256_file,
    temp_file_pid,
    temp_path,
    track_manifest,
    untrack_manifest,
    vecnormalize_writer,
    write_file,
    write_files,
    yaml_writer,
)


class StoppableCallbackList(CallbackList):
    """``CallbackList`` that ends training at the step boundary once a stop was requested
    (before its callbacks run: no evaluation or checkpoint starts after a Ctrl-C).

    When it ends an off-policy run (for a signal, or because one of its callbacks said so) it
    stores the transition of that last step in the replay buffer, which SB3 would drop, so the
    saved buffer holds every counted step."""

    _TRANSITION = ("replay_buffer", "buffer_actions", "new_obs", "rewards", "dones", "infos")

    def __init__(self, callbacks, interrupts: Interrupts = INTERRUPTS):
        super().__init__(callbacks)
        self.interrupts = interrupts

    def _on_step(self) -> bool:
        if self.interrupts.requested or not super()._on_step() or self.interrupts.requested:
            self._keep_last_transition()
            return False
        return True

    def _keep_last_transition(self) -> None:
        store = getattr(self.model, "_store_transition", None)
        if store is None or not all(k in self.locals for k in self._TRANSITION):
            return
        if self.locals["replay_buffer"] is None:
            return
        store(*(self.locals[k] for k in self._TRANSITION))


class AtomicCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback`` (same file names) writing through :func:`write_files`:
    the VecNormalize statistics and the replay buffer first, the model zip last, so that a
    checkpoint zip that exists has its companions.

    With ``save_replay_buffer`` only the newest checkpoint keeps its replay buffer
    (``rl_model_replay_buffer_<steps>_steps.pkl``; the older ones are deleted once the new one
    is in place): a buffer is the size of ``buffer_size`` transitions (174 MB for the SAC
    recipe: 348 bytes x 500,000), a model zip a few hundred kB."""

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq != 0:
            return True
        files: list[tuple[Path | str, Writer]] = []
        vecnorm = self.model.get_vec_normalize_env()
        if self.save_vecnormalize and vecnorm is not None:
            files.append((self._checkpoint_path("vecnormalize_", extension="pkl"),
                          vecnormalize_writer(vecnorm)))
        buffer_path = None
        if self.save_replay_buffer and getattr(self.model, "replay_buffer", None) is not None:
            buffer_path = Path(self._checkpoint_path("replay_buffer_", extension="pkl"))
            files.append((buffer_path, replay_buffer_writer(self.model)))
        model_path = self._checkpoint_path(extension="zip")
        files.append((model_path, model_writer(self.model)))
        write_files(files)
        if buffer_path is not None:
            pattern = f"{self.name_prefix}_replay_buffer_*_steps.pkl"
            old = [p for p in buffer_path.parent.glob(pattern) if p.name != buffer_path.name]
            with INTERRUPTS.deferred():
                remove_files(old)
        if self.verbose >= 2:
            print(f"Saving model checkpoint to {model_path}")
        return True


class EpisodeInfoCallback(BaseCallback):
    """Log each finished training episode's reward terms and outcome to TensorBoard.

    ``episode/<reward_term>``: the term summed over the episode (every ``reward_*`` info key);
    ``episode/<key>``: the final value of :data:`~agents.envs.MULTI_EPISODE_INFO_KEYS` an env
    provides (success, final errors, delta-v; a formation's success and collision), averaged
    over the episodes between two log dumps. SB3 itself logs ``rollout/success_rate`` and
    ``eval/success_rate`` from ``info["is_success"]``.
    """

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        self._keys: list[str] | None = None  # the reward_* keys, read from the first step's info
        self._sums = np.zeros((0, 0))

    def _on_training_start(self) -> None:
        self._keys = None

    def _on_step(self) -> bool:
        """Add this step's reward terms to each env's running sums (one array operation: this
        runs after every vector step, and a per-key Python loop over 32 infos cost ~7 % of a SAC
        run's wall time); log and reset the sums of the envs whose episode ended."""
        infos, dones = self.locals.get("infos", ()), self.locals.get("dones", ())
        if not infos:
            return True
        if self._keys is None:
            self._keys = [key for key, value in infos[0].items()
                          if key.startswith("reward_") and np.ndim(value) == 0]
            self._sums = np.zeros((len(infos), len(self._keys)))
        keys = self._keys
        self._sums += [[info.get(key, 0.0) for key in keys] for info in infos]
        for i in np.flatnonzero(np.asarray(dones, dtype=bool)[: len(infos)]):
            for key, total in zip(keys, self._sums[i].tolist()):
                self.logger.record_mean(f"episode/{key}", total)
            info = infos[i]
            for key in MULTI_EPISODE_INFO_KEYS:  # those the env has
                value = info.get(key)
                if value is not None and np.ndim(value) == 0:
                    self.logger.record_mean(f"episode/{key}", float(value))
            self._sums[i] = 0.0
        return True


class WallTimeLimit(BaseCallback):
    """Stop training cleanly once ``max_seconds`` of wall time have passed."""

    def __init__(self, max_seconds: float, verbose: int = 0):
        super().__init__(verbose)
        self.max_seconds = float(max_seconds)
        self.reached = False

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._start > self.max_seconds:
            self.reached = True
            return False
        return True


class SuccessEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that ranks models by evaluated success first, then return, and
    stops training once the agent is solved.

    After every evaluation the model is saved as ``best_model.zip`` (with its VecNormalize
    statistics in ``best_model_vecnormalize.pkl``) when ``(success rate, mean return)`` beats
    the best so far, compared in that order: a model that succeeds more often wins whatever its
    return. SB3's own rule (return only) can keep a model that fails where a later one succeeds.

    Stopping rule: training ends when ``patience`` consecutive evaluations each reached a success
    rate of at least ``stop_success`` (``None`` disables it). ``stopped_by_success`` says whether
    it fired. The rule reads the env's ``info[success_key]`` (default ``"is_success"``) at each
    episode's end; an env without it never stops.

    Args:
        eval_env: the evaluation VecEnv (one episode per env and evaluation).
        best_model_save_path: folder for ``best_model.zip`` (``None``: no saving).
        stop_success: success rate in (0, 1] that counts as solved, or ``None``.
        patience: consecutive solved evaluations needed to stop, >= 1.
        save_fn: ``save_fn(model, path)`` writes a model (default ``model.save``); the trainer
            passes its crash-safe writer.
        success_key: the info key that says an episode succeeded (``"formation_success"`` for
            FormationMulti6DOF: every follower at its pose and no collision).
        **kwargs: passed to ``EvalCallback`` (``n_eval_episodes``, ``eval_freq``, ...).
    """

    def __init__(self, eval_env, *, best_model_save_path: str | None = None,
                 stop_success: float | None = 0.95, patience: int = 2, save_fn=None,
                 success_key: str = "is_success", **kwargs):
        if stop_success is not None and not 0.0 < stop_success <= 1.0:
            raise ValueError(f"stop_success must be in (0, 1] or None, got {stop_success!r}")
        if patience < 1:
            raise ValueError(f"patience must be >= 1, got {patience!r}")
        kwargs.pop("callback_on_new_best", None)
        super().__init__(eval_env, best_model_save_path=None, **kwargs)
        # the parent's return-only "best" would only print a misleading "New best mean reward!"
        self.best_mean_reward = float("inf")
        self.save_dir = None if best_model_save_path is None else Path(best_model_save_path)
        self.stop_success = stop_success
        self.patience = int(patience)
        self.save_fn = save_fn
        self.success_key = success_key
        self.best_key: tuple[float, float] = (-np.inf, -np.inf)
        self.best_timestep: int | None = None
        self.solved_streak = 0
        self.stopped_by_success = False
        self.evaluations_wall_time: list[float] = []
        self._wall_offset = 0.0

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        n_before = len(self.evaluations_timesteps)
        log_path = self.log_path
        if log_path is not None:  # SB3 writes evaluations.npz in place: let it write a scratch
            self.log_path = str(temp_path(log_path).with_suffix(".sb3.npz"))  # one instead
        try:
            continue_training = super()._on_step()
        finally:
            if log_path is not None:
                Path(self.log_path).unlink(missing_ok=True)
                self.log_path = log_path
        if len(self.evaluations_timesteps) == n_before:
            return continue_training
        self.evaluations_wall_time.append(
            self._wall_offset + time.perf_counter() - getattr(self, "_t0", time.perf_counter()))
        if self.log_path is not None:
            self._write_log()
        success, key = self.ranking(len(self.evaluations_timesteps) - 1)
        if key > self.best_key:
            self.best_key = key
            self.best_timestep = int(self.num_timesteps)
            if self.verbose >= 1:
                print(f"New best model: success {key[0]:.0%}, return {key[1]:.1f}")
            if self.save_dir is not None:
                self._save_best()
        solved = self.stop_success is not None and success >= self.stop_success
        self.solved_streak = self.solved_streak + 1 if solved else 0
        if self.solved_streak >= self.patience:
            self.stopped_by_success = True
            if self.verbose >= 1:
                print(f"Solved: success >= {self.stop_success:.0%} in {self.patience} "
                      "consecutive evaluations; stopping")
            return False
        return continue_training

    def _log_success_callback(self, locals_, globals_) -> None:
        """SB3's, reading ``info[self.success_key]``."""
        if locals_["done"]:
            success = locals_["info"].get(self.success_key)
            if success is not None:
                self._is_success_buffer.append(success)

    def ranking(self, k: int) -> tuple[float, tuple[float, float]]:
        """(success rate or NaN when the env reports none, the ranking key (success, return))
        of evaluation k."""
        have = len(self.evaluations_successes) == len(self.evaluations_timesteps)
        success = float(np.mean(self.evaluations_successes[k])) if have else float("nan")
        mean_return = float(np.mean(self.evaluations_results[k]))
        return success, (0.0 if np.isnan(success) else success, mean_return)

    def _write_log(self) -> None:
        """``evaluations.npz`` as SB3 writes it, plus ``wall_time`` [s] of each evaluation
        since the run started (resumed sessions continue the clock)."""
        extra = {}
        if len(self.evaluations_successes) == len(self.evaluations_timesteps):
            extra["successes"] = self.evaluations_successes
        path = self.log_path if self.log_path.endswith(".npz") else f"{self.log_path}.npz"
        write_file(path, npz_writer(
            timesteps=self.evaluations_timesteps, results=self.evaluations_results,
            ep_lengths=self.evaluations_length, wall_time=self.evaluations_wall_time, **extra))

    def _save_best(self) -> None:
        path = self.save_dir / "best_model.zip"
        vecnorm = find_vecnormalize(self.model.get_env())
        if vecnorm is not None:  # the statistics first: a best_model.zip has its companion
            write_file(self.save_dir / "best_model_vecnormalize.pkl", vecnormalize_writer(vecnorm))
        if self.save_fn is None:
            self.model.save(str(path))
        else:
            self.save_fn(self.model, path)

    def restore(self, npz_path: Path | str) -> str | None:
        """Continue the history of ``evaluations.npz`` after a resume: the best key and the
        solved streak are recomputed from it. A file that does not load (truncated, a member
        missing) leaves the history empty and returns why (None: restored, or no file)."""
        try:
            restore_eval_history(self, npz_path)
            path = Path(npz_path)
            if path.is_file():
                with np.load(path, allow_pickle=False) as data:
                    if "wall_time" in data.files:
                        self.evaluations_wall_time = [float(t) for t in data["wall_time"]]
            lengths = {len(self.evaluations_results), len(self.evaluations_length)}
            if lengths != {len(self.evaluations_timesteps)}:
                raise ValueError("its arrays differ in length")
        except Exception as err:  # any damage: an empty history, said in one line
            self.evaluations_timesteps, self.evaluations_results = [], []
            self.evaluations_length, self.evaluations_successes = [], []
            self.evaluations_wall_time = []
            problem = f"damaged ({type(err).__name__}: {err})"
        else:
            problem = None
        self.best_mean_reward = float("inf")
        if len(self.evaluations_wall_time) != len(self.evaluations_timesteps):
            self.evaluations_wall_time = [float("nan")] * len(self.evaluations_timesteps)
        finite = [t for t in self.evaluations_wall_time if np.isfinite(t)]
        self._wall_offset = max(finite) if finite else 0.0
        self.best_key, self.best_timestep, self.solved_streak = (-np.inf, -np.inf), None, 0
        for k, t in enumerate(self.evaluations_timesteps):
            success, key = self.ranking(k)
            if key > self.best_key:
                self.best_key, self.best_timestep = key, int(t)
            solved = self.stop_success is not None and success >= self.stop_success
            self.solved_streak = self.solved_streak + 1 if solved else 0
        return problem

    def forget_history(self) -> None:
        """Start the evaluation history empty (a resume whose ``evaluations.npz`` is damaged)."""
        self.evaluations_timesteps, self.evaluations_results = [], []
        self.evaluations_length, self.evaluations_successes = [], []
        self.evaluations_wall_time = []


def restore_eval_history(callback: EvalCallback, npz_path: Path | str) -> None:
    """Continue an ``EvalCallback``'s ``evaluations.npz`` and best score after a resume."""
    path = Path(npz_path)
    if not path.is_file():
        return
    data = np.load(path, allow_pickle=False)
    callback.evaluations_timesteps = list(data["timesteps"])
    callback.evaluations_results = [list(r) for r in data["results"]]
    callback.evaluations_length = [list(r) for r in data["ep_lengths"]]
    if "successes" in data.files:
        callback.evaluations_successes = [list(r) for r in data["successes"]]
    if len(callback.evaluations_results):
        callback.best_mean_reward = float(np.max([np.mean(r) for r in data["results"]]))
