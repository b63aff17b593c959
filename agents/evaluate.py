"""Evaluate a trained run or a model-based controller: ``python -m agents.evaluate TARGET``.

``TARGET`` is a run folder written by ``train.py`` (``logs/sac/Formation6DOF-v0_1``) or a
controller name (``pd``, ``smc``, ``mpc``; see :data:`agents.CONTROLLERS`). One evaluation
serves both: any object with SB3's ``predict(obs, state, episode_start, deterministic)`` runs
``N`` episodes in parallel in one vector env, each env playing exactly one episode.

Printed and written to ``<out>/evaluation.yml``: success rate (the env's ``is_success`` at the
episode end), final and time-averaged position [m] and attitude [deg] errors (over the whole
episode and over the last ``--tail`` seconds), settling time (from when on the errors stay
inside the success tolerances), delta-v [m/s] and return, and -- with the ``opt`` extra --
each episode's fuel floor (:mod:`agents.optimal`, cached on disk) and the mean of delta-v /
floor (``delta_v_floor_ratio``; ``--no-floor`` skips it). Figures (PNG, in ``<out>``):

* ``trajectory_fig3.png`` -- relative position and velocity vs time (like the seed's Fig. 3);
* ``trajectory_fig4.png`` -- relative attitude quaternion and angular velocity (seed Fig. 4);
* ``errors.png`` -- position and attitude errors of every episode (log scale);
* ``learning_curve.png`` -- for runs: Monitor CSV returns and success, evaluations.npz;
* ``frames/frame_XXXX.png`` -- with ``--frames K``: K frames of the env's ``rgb_array`` render.

``--prefix P`` puts ``P`` before each file name (e.g. ``-o docs/figures --prefix sac_``).

3-D replays (the ``replay`` extra, :mod:`agents.replay`): ``--rerun FILE.rrd`` writes every
episode to a Rerun recording (open it with ``rerun FILE.rrd``; FormationDock6DOF-v0's too),
``--video FILE.mp4`` the first episode as a video of the ``rgb_array`` render (one frame per
state: reset and each step; not for the docking env, which has no renderer).

Examples (``formation-evaluate`` is the same command, installed with the package)::

    python -m agents.evaluate logs/sac/Formation6DOF-v0_1 --episodes 20
    python -m agents.evaluate pd --episodes 50 --no-plots
    python -m agents.evaluate pd --episodes 5 --rerun pd.rrd --video pd.mp4
    python -m agents.evaluate dock --env FormationDock6DOF-v0 --episodes 2 --rerun dock.rrd

Only load run folders you trust: loading a run unpickles the files in it (the SB3 model zips,
``vecnormalize.pkl``), and a pickle can run any code.

Bad flag values end in a one-line ``SystemExit("error: ...")`` naming the flag and what it
allows (:func:`check_args`), before any env is built or anything is written. ``--help``
imports neither torch nor SB3 from this module (they are imported after the flags are parsed).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents import replay
from agents.env_ids import DEFAULT_ENV, VEC_ENVS
from agents.plots import (  # noqa: F401  (re-exported)
    plot_errors,
    plot_learning_curve,
    plot_trajectory,
    read_monitor,
    render_frames,
)
from agents.rollout import (  # noqa: F401  (re-exported)
    OPT_HINT,
    Episode,
    episode_metrics,
    evaluate,
    floor_ratios,
    format_summary,
    run_episodes,
    settling_time,
    success_tolerances,
    summarize,
)
from agents.run_folder import load_policy, model_file, read_run  # noqa: F401  (re-exported)

#: the largest ``--episodes`` (one env per episode, all in one vector env) and ``--frames``
MAX_EPISODES = 100_000
MAX_FRAMES = 10_000
#: the ``--load`` names besides a checkpoint step
LOAD_NAMES = ("best", "final", "last")


def make_venv(*args, **kwargs):
    """:func:`agents.envs.make_venv` (imported on first use: it imports SB3)."""
    from agents.envs import make_venv

    return make_venv(*args, **kwargs)


def _clean(d):
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


#: the program name in ``--help`` and the errors (``formation-evaluate`` passes its own)
PROG = "python -m agents.evaluate"

_EPILOG = """\
examples:
  {prog} logs/sac/Formation6DOF-v0_1 --episodes 20
  {prog} pd --episodes 50 --no-plots
  {prog} pd --episodes 5 --rerun pd.rrd --video pd.mp4   (then: rerun pd.rrd)

Only load run folders you trust: loading a run unpickles the files in it (the SB3 model
zips, vecnormalize.pkl), and a pickle can run any code.
"""


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The flags of ``main``; ``prog``: the command named in the usage line (default
    ``python -m agents.evaluate``). Building it imports neither torch nor SB3."""
    prog = prog or PROG
    p = argparse.ArgumentParser(
        prog=prog,
        description="Evaluate a run folder of formation-train or a model-based controller on\n"
                    "N episodes: success rate, errors, settling time, delta-v and the fuel\n"
                    "floor, written to <out>/evaluation.yml with PNG figures.",
        epilog=_EPILOG.format(prog=prog),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("target",
                   help="a run folder written by formation-train (python train.py), or a "
                        "controller name: pd, smc, mpc (mpc needs the opt extra); dock, dock_mpc "
                        "for FormationDock6DOF-v0 (dock_mpc needs the opt extra)")
    p.add_argument("--env", default=None,
                   help=f"env id (default: the run's, or {DEFAULT_ENV} for a controller)")
    p.add_argument(
        "--env-kwargs",
        nargs="*",
        default=None,
        metavar="KEY:VALUE",
        help="env keyword arguments (YAML values), merged over the run's section by section "
             "(default: none, the run's)",
    )
    p.add_argument("-n", "--episodes", type=int, default=20, metavar="N",
                   help=f"episodes, in [1, {MAX_EPISODES}], one env each (default: "
                        "%(default)s)")
    p.add_argument("--seed", type=int, default=1000,
                   help="seed of the first episode, >= 0; episode i has seed + i "
                        "(default: %(default)s)")
    p.add_argument("--vec-env", choices=VEC_ENVS, default="auto",
                   help="VecEnv kind: auto (batched for Formation envs, else dummy), dummy, "
                        "subproc or batched (default: %(default)s)")
    p.add_argument("--load", default="best",
                   help="the run's model: best, final (or last), or a checkpoint step "
                        "(default: %(default)s)")
    p.add_argument("--stochastic", action="store_true",
                   help="sample the policy's actions (default: off, deterministic actions)")
    _add_output_arguments(p)
    return p


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of the metrics, figures and files of an evaluation (and its device)."""
    p.add_argument("--tail", type=float, default=300.0, metavar="SECONDS",
                   help="window of the tail averages [s], > 0 (default: %(default)g)")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        help="output folder (default: <run>/eval, or logs/eval/<controller>)",
    )
    p.add_argument("--prefix", default="",
                   help="prefix of the written file names, without / (e.g. sac_ for "
                        "docs/figures; default: none)")
    p.add_argument("--no-plots", action="store_true",
                   help="skip the PNG figures (default: off, the figures are written)")
    p.add_argument("--frames", type=int, default=0, metavar="K",
                   help=f"save K rgb_array render frames of one episode, K in [0, {MAX_FRAMES}] "
                        "(default: %(default)s, none)")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                   help="write every episode to a Rerun recording (open it with: rerun "
                        "FILE.rrd; needs the replay extra; default: none)")
    p.add_argument("--video", type=Path, default=None, metavar="FILE.mp4",
                   help="write the first episode as an mp4 of the rgb_array render, one frame "
                        "per state (Formation envs; needs the replay extra; default: none)")
    p.add_argument("--device", default="cpu",
                   help="torch device of a run's model: cpu, cuda, cuda:N, mps or auto "
                        "(default: %(default)s)")
    p.add_argument("--no-floor", action="store_true",
                   help="skip the fuel floor and the delta-v / floor ratio (agents.optimal; "
                        "default: off, computed where the opt extra is installed)")
    p.add_argument("--floor-cache", type=Path, default=None,
                   help="folder of the cached fuel floors (default: $FORMATION_FLOOR_CACHE or "
                   "~/.cache/formation_env/floors)")


def _fail(message: str):
    """End the command with a one-line error (Python prints it to stderr, exit status 1)."""
    raise SystemExit(f"error: {message}")


def _is_folder_or_absent(path: Path) -> bool:
    return not path.exists() or path.is_dir()


def check_args(args: argparse.Namespace) -> None:
    """Every flag value in its range, else a one-line ``SystemExit`` naming the flag and what
    it allows. Checks only what needs no env (those come when the env is built)."""
    if not 1 <= args.episodes <= MAX_EPISODES:
        _fail(f"-n/--episodes must be an integer in [1, {MAX_EPISODES}], got {args.episodes}")
    if args.seed < 0:
        _fail(f"--seed must be an integer >= 0, got {args.seed}")
    if not (math.isfinite(args.tail) and args.tail > 0):
        _fail(f"--tail must be a number of seconds > 0, got {args.tail:g}")
    if not 0 <= args.frames <= MAX_FRAMES:
        _fail(f"--frames must be an integer in [0, {MAX_FRAMES}], got {args.frames}")
    load = str(args.load).strip()
    if load not in LOAD_NAMES and not (load.isdigit() and load.isascii()):
        _fail(f"--load must be {', '.join(LOAD_NAMES)} or a checkpoint step (an integer >= 0), "
              f"got {args.load!r}")
    if any(c in args.prefix for c in "/\\\0"):
        _fail(f"--prefix must be a file-name prefix (no /, \\ or NUL), got {args.prefix!r}")
    if args.out is not None and not _is_folder_or_absent(args.out):
        _fail(f"-o/--out must be a folder, {str(args.out)!r} is a file")
    if args.floor_cache is not None and not _is_folder_or_absent(args.floor_cache):
        _fail(f"--floor-cache must be a folder, {str(args.floor_cache)!r} is a file")
    for flag, path in (("--rerun", args.rerun), ("--video", args.video)):
        if problem := replay.file_problem(flag, path):
            _fail(problem)
    _check_device(args.device)


def _check_device(device: str) -> None:
    """``--device``: auto or a torch device (torch is imported only for uncommon names)."""
    if device in ("auto", "cpu", "cuda", "mps") or re.fullmatch(r"cuda:\d+", device):
        return
    import torch

    try:
        torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        _fail(f"--device must be cpu, cuda, cuda:N, mps, auto or another torch device, "
              f"got {device!r}")


def _check_env_id(env_id: str, flag: str = "--env") -> None:
    """A registered Gymnasium id (its package imported first), else a one-line error."""
    import importlib

    import gymnasium as gym

    from agents.envs import import_env_package, is_multi

    if is_multi(env_id):  # not a Gymnasium env (agents.multi builds its VecEnv)
        return
    module, _, name = env_id.rpartition(":")
    try:
        import_env_package(env_id)
        if module:
            importlib.import_module(module)
        gym.spec(name)
    except (gym.error.Error, ImportError) as err:
        _fail(f"{flag} {env_id!r} is not a registered Gymnasium env: "
              f"{' '.join(str(err).split())}")


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _env_error(err: BaseException, env_id: str, cli_kwargs: dict, run_dir=None,
               env_flag: bool = False) -> str:
    """The one-line message of a failure to build the env: which flags (or the run's saved
    env kwargs) made it."""
    made = []
    if env_flag:
        made.append(f"--env {env_id}")
    if run_dir is not None:
        made.append(f"the env kwargs of {Path(run_dir) / 'args.yml'}")
    if cli_kwargs:
        made.append("--env-kwargs")
    where = " with ".join(made) if made else f"env {env_id}"
    if not env_flag and made:
        where += f" (env {env_id})"
    return f"{where}: {_one_line(err)}"


def _shapes(space):
    """The shape of a space, per key for a Dict space (what a model's input must match)."""
    spaces = getattr(space, "spaces", None)
    if isinstance(spaces, dict):
        return {k: _shapes(v) for k, v in spaces.items()}
    return getattr(space, "shape", None)


def _check_spaces(model, venv, env_id: str, path: Path) -> None:
    """The model's observation and action shapes are the env's, else a one-line error (SB3
    would fail at the first step with a traceback, VecNormalize with an AssertionError)."""
    for what in ("observation", "action"):
        ours = _shapes(getattr(venv, f"{what}_space"))
        theirs = _shapes(getattr(model, f"{what}_space"))
        if ours != theirs:
            venv.close()
            _fail(f"{path.name} does not fit env {env_id}: its {what} shape is {theirs}, the "
                  f"env's {ours} (--env and --env-kwargs must keep the run's spaces)")


#: what building the env raises for bad ids, kwargs or --vec-env (FieldError is a ValueError)
_ENV_ERRORS = (ValueError, TypeError, KeyError)


@dataclass
class _Target:
    """What ``main`` evaluates: the policy and its venv, and how to name and render it."""

    name: str
    policy: Any
    venv: Any
    out: Path
    env_id: str
    env_kwargs: dict
    policy_factory: Any  # env -> policy, for the rendered single env
    run_dir: Path | None = None
    obs_fn: Any = None  # raw observation -> the policy's (a run's VecNormalize)


def _controller_target(args, cli_kwargs) -> _Target:
    from agents import CONTROLLERS
    from agents.envs import is_formation

    env_id = args.env or DEFAULT_ENV
    _check_env_id(env_id)
    if not is_formation(env_id):
        _fail(f"--env {env_id!r}: the controllers ({', '.join(CONTROLLERS)}) need a Formation "
              "env")
    make = CONTROLLERS[args.target]
    if args.target == "mpc":
        try:
            make = make.load() if hasattr(make, "load") else make
            from agents import optimal

            optimal.require_cvxpy()
        except ImportError:
            _fail(f"the mpc controller needs the opt extra (cvxpy, clarabel): {OPT_HINT}")
    try:
        venv = make_venv(env_id, args.episodes, args.vec_env, args.seed, cli_kwargs)
    except _ENV_ERRORS as err:
        _fail(_env_error(err, env_id, cli_kwargs, env_flag=bool(args.env)))
    try:
        policy = make(venv)
    except _ENV_ERRORS as err:
        venv.close()
        _fail(f"{args.target} on {env_id}: {' '.join(str(err).split())}")
    return _Target(args.target, policy, venv, args.out or Path("logs") / "eval" / args.target,
                   env_id, cli_kwargs, make)


def _run_target(args, cli_kwargs) -> _Target:
    from agents import CONTROLLERS
    from agents.hyperparams import merge_env_kwargs
    from agents.residual import ResidualPolicy

    run_dir = Path(args.target)
    if not (run_dir / "args.yml").is_file():
        hint = ""
        if run_dir.is_file() and (run_dir.parent / "args.yml").is_file():
            hint = f"; give the run folder {str(run_dir.parent)!r} (and --load for the model)"
        _fail(f"{args.target!r} is neither a controller ({', '.join(CONTROLLERS)}) nor a run "
              f"folder (no args.yml){hint}")
    try:
        run_args, _ = read_run(run_dir)
    except ValueError as err:
        _fail(str(err))
    env_id = args.env or run_args["env"]
    _check_env_id(env_id, "--env" if args.env else f"{run_dir / 'args.yml'}: env")
    where = dict(run_dir=run_dir if run_args.get("env_kwargs") else None,
                 env_flag=bool(args.env))
    try:
        env_kwargs = merge_env_kwargs(run_args.get("env_kwargs"), cli_kwargs)
    except _ENV_ERRORS as err:
        _fail(_env_error(err, env_id, cli_kwargs, **where))
    residual = run_args.get("residual")

    def factory(vecnorm_path):
        try:
            return make_venv(env_id, args.episodes, args.vec_env, args.seed, env_kwargs,
                             normalize={} if vecnorm_path else None,
                             normalize_path=vecnorm_path, training=False, residual=residual)
        except AssertionError as err:  # VecNormalize.load: the statistics' shapes
            _fail(f"{Path(vecnorm_path).name} does not fit env {env_id}: {_one_line(err)} "
                  "(--env and --env-kwargs must keep the run's spaces)")
        except _ENV_ERRORS as err:
            _fail(_env_error(err, env_id, cli_kwargs, **where))

    try:
        model, venv, path = load_policy(run_dir, factory, args.load, args.device)
    except (ValueError, FileNotFoundError) as err:
        _fail(str(err))
    _check_spaces(model, venv, env_id, path)
    vecnorm = getattr(venv, "obs_rms", None) and venv

    def policy_factory(env):
        return ResidualPolicy(model, env, **residual) if residual else model

    return _Target(f"{run_args['algo']} {path.stem}", model, venv, args.out or run_dir / "eval",
                   env_id, env_kwargs, policy_factory, run_dir,
                   vecnorm.normalize_obs if vecnorm else None)


def _write_figures(args, target: _Target, summary, episodes, metrics) -> list[Path]:
    """The PNG figures (unless ``--no-plots``) and ``--frames``; the paths written."""
    out, name, written = target.out, target.name, []
    if not args.no_plots:
        best = int(np.argmax([m["return"] for m in metrics])) if metrics else 0
        if episodes:
            written += plot_trajectory(episodes[best], out, f"{name}, episode {best}",
                                       args.prefix)
        p = plot_errors(
            episodes, out, name, (summary["tolerance_position"], summary["tolerance_attitude"]),
            args.prefix,
        )
        written += [p] if p else []
        if target.run_dir is not None:
            p = plot_learning_curve(target.run_dir, out, args.prefix)
            written += [p] if p else []
    if args.frames > 0:
        try:
            written += render_frames(target.policy_factory, target.env_id, target.env_kwargs,
                                     args.seed, args.frames, out, target.obs_fn)
        except Exception as err:  # rendering is optional: report and go on
            print(f"  no frames: {type(err).__name__}: {err}")
    return written


def _prepare_replays(args, target: _Target):
    """For ``--rerun`` / ``--video``: what the replays draw with (:func:`agents.replay.spec_of`),
    the envs set to record their states; a ``--video`` the env cannot draw is a one-line error
    before any episode runs."""
    spec = replay.spec_of(target.venv)
    if args.video is not None and (problem := replay.video_problem(spec)):
        target.venv.close()
        _fail(problem)
    replay.record_states(target.venv)
    return spec


def main(argv=None, prog: str | None = None) -> dict:
    """Evaluate the command line's target (``argv``: the flags, default ``sys.argv[1:]``;
    ``prog``: the command named in ``--help`` and the usage line); return the summary dict.
    Bad flags end in a one-line ``SystemExit("error: ...")`` (see :func:`check_args`), Ctrl-C
    during the episodes in ``SystemExit(130)`` with nothing written."""
    args = build_parser(prog).parse_args(argv)
    check_args(args)
    from agents import CONTROLLERS
    from agents.hyperparams import parse_key_values

    try:
        cli_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    except ValueError as err:
        _fail(" ".join(str(err).split()))
    make_target = _controller_target if args.target in CONTROLLERS else _run_target
    target = make_target(args, cli_kwargs)
    try:
        target.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        target.venv.close()
        _fail(f"-o/--out: cannot create the folder {str(target.out)!r}: "
              f"{err.strerror or type(err).__name__}")
    replays = args.rerun is not None or args.video is not None
    spec = _prepare_replays(args, target) if replays else None
    try:
        summary, episodes, metrics = evaluate(
            target.policy, target.venv, deterministic=not args.stochastic, tail=args.tail,
            record=replays,
        )
        if not args.no_floor:
            summary.update(floor_ratios(episodes, metrics, target.venv, args.seed,
                                        args.floor_cache))
    except KeyboardInterrupt:  # Ctrl-C: no traceback, like train.py
        print("\naborted: nothing written", file=sys.stderr, flush=True)
        raise SystemExit(130) from None
    finally:
        target.venv.close()
    summary["target"] = str(args.target)
    summary["env"] = target.env_id
    print(format_summary(target.name, summary, args.tail))
    path = target.out / f"{args.prefix}evaluation.yml"
    with open(path, "w") as f:
        yaml.safe_dump(
            {"summary": _clean(summary), "episodes": [_clean(m) for m in metrics]},
            f,
            sort_keys=False,
        )
    written = [path, *_write_figures(args, target, summary, episodes, metrics),
               *replay.write_replays(episodes, spec, args.rerun, args.video,
                                     f"{target.name} on {target.env_id}")]
    print(
        "  wrote "
        + ", ".join(str(p) for p in written[:4])
        + (f" and {len(written) - 4} more" if len(written) > 4 else "")
    )
    return summary


if __name__ == "__main__":
    main()
