"""The fuel floor of an episode: the fixed-final-time fuel-optimal transfer, as a convex program.

For a start state, a target and the leader's orbit phase, :func:`solve_transfer` finds the force
sequence of least delta-v that brings the follower's relative translation into the success box
and keeps it there over the last ``task.success_hold_time`` seconds of the episode:

    minimise    sum_k ||F_k||_2 dt / m_f                     (the env's delta-v)
    subject to  x_{k+1} = A_k x_k + B_k F_k + c_k            (LTV, zero-order hold over dt)
                |F_k,i| <= max_force                         (per axis, as the actuator)
                ||p_k - p_d||_2 <= success_position          (Euclidean ball, as the env)
                ||v_k||_2 <= success_velocity                for the last H = hold / dt states
                x_0 = [p(0), v(0)]

x = [p; v] (LVLH, m and m/s), F the force [N] in LVLH axes (``force_frame = "lvlh"``). This is
a second-order cone program; it is modelled with cvxpy and solved with Clarabel (the optional
extra: ``pip install "formation-env[opt]"``, in a checkout ``pip install -e ".[opt]"``). Its
optimum is a lower bound on the delta-v of any policy on that episode, up to the linearisation
error (see below).

The LTV model (:func:`linearize`) is the physics core's own linearisation, not a re-derived
one: the leader's reference orbit is propagated with the compiled RK4 kernel of the env (J2 and
drag as configured; the leader's motion does not depend on the follower), and along it the
Jacobian of the kernel's derivative (:func:`formation_env.dynamics.kernel.derivative`) with
respect to the relative position and velocity, at p = v = 0, is taken by central differences
(the relative translation is nearly linear in p, v over the formation's 100 m; J2 and drag
gradients included). With that Jacobian A(t), the input matrix B = dv_dot/dF (I / m_f for
LVLH forces) and the drift c(t) = dx/dt at p = v = 0 (the differential perturbation at zero
separation, zero for identical spacecraft), each step is discretised with a zero-order hold by
the matrix exponential of the augmented system [[A, B, c], [0, 0, 0]] dt, A evaluated at the
step's midpoint (the leader is propagated at half steps; :func:`expm_batch`, a vectorised
Taylor series with scaling and squaring, tested equal to ``scipy.linalg.expm``).

The env's success test also needs the attitude inside 1 deg / 0.1 deg/s; the torque costs no
delta-v and the force is in LVLH axes, so the attitude does not enter the floor.

:func:`episode_floor` and :func:`floors` compute the floor of the episodes of an evaluation and
cache them on disk (``~/.cache/formation_env/floors`` or ``$FORMATION_FLOOR_CACHE``), keyed by a
hash of the physics and task configuration and the episode length, one file per env seed.

Checks (tests/agents/test_optimal.py, benchmarks/fuel_floor.py): on a circular leader without
perturbations the model equals the Clohessy-Wiltshire transition and input matrices (1e-10),
and an out-of-plane relocation costs n z_f, the CW closed form, to 2e-6 (the finite burn's
loss); under a coarser hold (one force per 20, 10, 5, 2 s) the floor falls monotonically to the
1 s one (20 s: +0.19 %); the optimal forces, open loop in the nonlinear env with J2 and drag,
stay inside the position ball and overshoot the 1 cm/s speed bound by at most 5e-7 m/s (the
optimum rides that bound on arrival; the env's test fails by that much: linearisation error),
and with a 1 % margin they succeed for 0.05 % more delta-v.
Default task: about 0.30 m/s on the evaluation's episodes (env seeds 1000-1009), 0.33 m/s on
average over the start anomaly (0.25 to 0.47), against PD+'s 3.9 times that.

Where the parts live: the LTV model in :mod:`agents.ltv`; the transfer, the program and its
cvxpy model in :mod:`agents.fuel_program`, its direct Clarabel form in
:mod:`agents.fuel_clarabel`. This module holds the entry points (:func:`solve_blocks`,
:func:`solve_transfer`, the episodes' floors and their cache, :func:`replay`) and re-exports
those modules' public names, so that ``agents.optimal.<name>`` is the one place to import from.
"""


from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from agents.fuel_clarabel import solve_clarabel
from agents.fuel_program import (  # noqa: F401  (require_cvxpy re-exported: callers check the extra with it)
    BlockProgram,
    Solution,
    Transfer,
    hold_nodes_of,
    require_cvxpy,
    solve_cvxpy,
)
from agents.ltv import (  # noqa: F401  (re-exported)
    EPS_F,
    EPS_P,
    EPS_V,
    PV,
    LTVModel,
    episode_steps,
    expm_batch,
    linearize,
    model_for,
)
from formation_env.config import EnvConfig, make_config
from formation_env.task.hold import hold_steps

#: Bump when the formulation or the model changes: it is part of the cache key.
FLOOR_VERSION = 1
#: The program's backends (:func:`solve_blocks`).
_BACKENDS = {"cvxpy": solve_cvxpy, "clarabel": solve_clarabel}


def solve_blocks(A, B, c, x0, lengths, dt, mass, p_d, hold_nodes, tol_p, tol_v, max_force,
                 groups=None, soft_weight: float | None = None,
                 verbose: bool = False, backend: str = "cvxpy") -> Solution:
    """The fuel-optimal program over intervals: interval j lasts ``lengths[j]`` env steps with
    the composed (A[j], B[j], c[j]) and holds force F[groups[j]] (``groups`` None: one force per
    interval; a group spanning several intervals is a longer zero-order hold whose states are
    still constrained at every interval end). ``hold_nodes`` the indices (1..n) of the interval
    ends that must lie in the success ball. ``soft_weight`` [m/s of delta-v per m, and per
    cm/s]: the ball constraints become soft (an exact L1 penalty), so that the program is
    always feasible (the MPC's).

    ``backend``: ``"cvxpy"`` models the program with cvxpy (the reference, used for the
    floor; :func:`agents.fuel_program.solve_cvxpy`); ``"clarabel"`` hands the same conic
    program to Clarabel directly (:func:`agents.fuel_clarabel.solve_clarabel`), without
    cvxpy's compilation (about half of the time of a small program; the MPC's). The tests
    hold the two equal."""
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be 'cvxpy' or 'clarabel', got {backend!r}")
    prog = BlockProgram.of(A, B, c, x0, lengths, dt, mass, p_d, hold_nodes, tol_p, tol_v,
                           max_force, groups, soft_weight)
    return _BACKENDS[backend](prog, verbose)


def solve_transfer(model: LTVModel, tr: Transfer, block: int = 1, verbose: bool = False,
                   tol_scale: float = 1.0) -> Solution:
    """The fuel floor of ``tr`` on ``model``: one force per ``block`` env steps (1: the env's
    own zero-order hold; larger: a coarser control discretisation for the convergence study,
    a subset of the 1-step controls, so its optimum is never lower). The states are the env's,
    one per step, every one in the hold window constrained. ``tol_scale`` shrinks the
    tolerances (a margin)."""
    N = tr.n_steps
    if N > model.n_steps:
        raise ValueError(f"the transfer needs {N} steps, the model has {model.n_steps}")
    lengths = np.ones(N, dtype=int)
    groups = np.arange(N) // int(block)
    steps = np.arange(N + 1)
    nodes = hold_nodes_of(steps, N, tr.hold_steps)
    return solve_blocks(model.A[:N], model.B[:N], model.c[:N], tr.x0, lengths, model.dt,
                        model.mass, tr.p_d, nodes, tr.tol_p * tol_scale, tr.tol_v * tol_scale,
                        tr.max_force, groups=groups, verbose=verbose)


# --- episodes --------------------------------------------------------------------------------
def episode_start(config: EnvConfig, seed: int):
    """(x0 (26,), target (7,)) of the episode an env reset with ``seed`` starts (the adapters'
    seeding rule, :meth:`formation_env.envs.spec.AdapterSpec.start`)."""
    from formation_env.envs.spec import AdapterSpec

    st = AdapterSpec(config).start(int(seed))
    return st.x[0].copy(), st.target[0].copy()


def fuel_floor(config: EnvConfig, x0, target, n_steps: int | None = None,
               block: int = 1, hold_time: float | None = None, tol_scale: float = 1.0):
    """(Solution, LTVModel, Transfer) of the fuel-optimal transfer of one episode of
    ``n_steps`` steps (None: the task's time limit)."""
    n_steps = episode_steps(config, n_steps)
    model = model_for(config, x0, n_steps)
    tr = Transfer.from_config(config, x0, target, n_steps, hold_time)
    return solve_transfer(model, tr, block, tol_scale=tol_scale), model, tr


#: Fields of ``scenario`` and ``task`` that cannot change the floor, left out of its cache key:
#: the floor is in physical forces (the action map's exponent does not enter), the torque costs
#: no delta-v, and the program neither judges the attitude nor ends the episode early. A
#: formulation that reads one of these must take it out of here (and bump FLOOR_VERSION).
FLOOR_IGNORES = {
    "scenario": {"actuators": ("action_exponent", "max_torque")},
    "task": ("max_episode_steps",  # enters as n_steps (so keys from before it existed hold)
             "keep_out_radius", "escape_radius", "max_rate", "success_attitude_deg",
             "success_rate_deg"),
}


def config_key(config: EnvConfig, n_steps: int) -> str:
    """Hash of what the floor depends on: physics, task, episode length, formulation, less the
    fields of :data:`FLOOR_IGNORES` (configs differing only there share their floors)."""
    d = config.to_dict()
    for name in FLOOR_IGNORES["scenario"]["actuators"]:
        d["scenario"]["actuators"].pop(name, None)
    for name in FLOOR_IGNORES["task"]:
        d["task"].pop(name, None)
    blob = json.dumps({"scenario": d["scenario"], "task": d["task"], "n_steps": int(n_steps),
                       "version": FLOOR_VERSION}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cache_dir(cache: str | os.PathLike | None = None) -> Path:
    """The floor cache folder: ``cache``, else ``$FORMATION_FLOOR_CACHE``, else
    ``~/.cache/formation_env/floors``."""
    if cache is not None:
        return Path(cache)
    env = os.environ.get("FORMATION_FLOOR_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "formation_env" / "floors"


def episode_floor(config: EnvConfig, seed: int, x0=None, target=None,
                  n_steps: int | None = None, cache=None) -> dict:
    """The floor of the ``n_steps`` episode (None: the task's time limit) of env seed ``seed``
    (its start drawn from the seed unless x0 and target are given), from the cache when it
    holds the same start, else solved and stored. Returns ``{"seed", "delta_v", "status",
    "solve_s", "cached"}`` (delta_v NaN when the transfer is infeasible, e.g. episodes too short
    to reach the target)."""
    if x0 is None or target is None:
        x0, target = episode_start(config, seed)
    x0, target = np.asarray(x0, dtype=float), np.asarray(target, dtype=float)
    n_steps = episode_steps(config, n_steps)
    folder = cache_dir(cache) / config_key(config, n_steps)
    path = folder / f"seed_{int(seed)}.json"
    if path.is_file():
        try:
            rec = json.loads(path.read_text())
            if (np.allclose(rec["x0"], x0, rtol=0, atol=1e-9)
                    and np.allclose(rec["target"], target, rtol=0, atol=1e-12)):
                dv = rec["delta_v"]
                return {"seed": int(seed), "delta_v": math.nan if dv is None else float(dv),
                        "status": rec["status"], "solve_s": rec["solve_s"], "cached": True}
        except (OSError, ValueError, KeyError):
            pass
    hold = hold_steps(config.task.success_hold_time, config.scenario.dt)
    if n_steps < hold + 1:  # the start must lie in the ball: not the task's
        return {"seed": int(seed), "delta_v": math.nan, "solve_s": 0.0, "cached": False,
                "status": f"infeasible: {n_steps} steps, not more than the {hold}-step hold"}
    sol, _, _ = fuel_floor(config, x0, target, n_steps)
    rec = {"seed": int(seed), "delta_v": sol.delta_v if sol.ok else None, "status": sol.status,
           "solve_s": round(sol.solve_s, 3), "x0": x0.tolist(), "target": target.tolist(),
           "n_steps": int(n_steps), "version": FLOOR_VERSION}
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(rec))
        tmp.replace(path)
    except OSError:
        pass  # a read-only cache: the floor is still returned
    return {"seed": int(seed), "delta_v": sol.delta_v if sol.ok else math.nan,
            "status": sol.status, "solve_s": sol.solve_s, "cached": False}


def floors(config: EnvConfig, seeds, starts=None, n_steps: int | None = None,
           cache=None, progress=None) -> list[dict]:
    """:func:`episode_floor` for each seed (``starts``: optional (x0, target) pairs)."""
    out = []
    for i, s in enumerate(seeds):
        x0, tg = (None, None) if starts is None else starts[i]
        out.append(episode_floor(config, s, x0, tg, n_steps, cache))
        if progress:
            progress(i, out[-1])
    return out


# --- checking a plan in the nonlinear env ------------------------------------------------------
def replay(config: EnvConfig, seed: int, forces, x0=None, n_steps: int | None = None) -> dict:
    """Apply ``forces`` (n, 3) [N, LVLH] open loop in the nonlinear env (episode of ``seed``, or
    started from x0), the attitude held by the PD+ attitude law (its torque alone; it costs no
    delta-v). Returns the env's outcome and the misses over the hold window: ``success``,
    ``delta_v``, ``max_position_error`` / ``max_speed`` over the last hold steps, the final
    errors, ``termination``."""
    import gymnasium as gym

    import formation_env  # noqa: F401
    from agents.controllers import PDPlusController

    forces = np.asarray(forces, dtype=float)
    n = len(forces) if n_steps is None else n_steps
    env = gym.make("Formation6DOF-v0", scenario=config, task={"max_episode_steps": int(n)})
    pd = PDPlusController(env)
    _, info = env.reset(seed=int(seed), options=None if x0 is None else {"state": x0})
    hold = hold_steps(config.task.success_hold_time, config.scenario.dt)
    plant = env.unwrapped.plant
    pe, sp, ae, re = [], [], [], []
    for k in range(n):
        torque = pd.input(pd.plant())[0, 3:]
        action = plant.action_of(np.r_[forces[k], torque])  # the env's map, its exponent too
        _, _, terminated, truncated, info = env.step(action)
        pe.append(info["position_error"])
        sp.append(info["velocity_error"])
        ae.append(info["attitude_error"])
        re.append(info["rate_error"])
        if terminated or truncated:
            break
    env.close()
    pe, sp = np.array(pe), np.array(sp)
    return {
        "success": bool(info["is_success"]), "delta_v": float(info["delta_v"]),
        "termination": info["termination"], "steps": len(pe),
        "max_position_error": float(pe[-hold:].max()), "max_speed": float(sp[-hold:].max()),
        "max_attitude_error": float(np.max(ae[-hold:])), "max_rate": float(np.max(re[-hold:])),
        "final_position_error": float(pe[-1]), "final_speed": float(sp[-1]),
        "position_error": pe, "speed": sp,
    }


def default_config() -> EnvConfig:
    return make_config("default")
