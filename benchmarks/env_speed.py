"""Environment throughput: Formation6DOF-v0 beside Gymnasium's Pendulum-v1 and CartPole-v1.

    python benchmarks/env_speed.py            # about a minute
    python benchmarks/env_speed.py --quick    # shorter runs, noisier figures

Prints, for the machine it runs on:

1. single-env steps/s through ``gym.make`` (all wrappers, actions sampled in advance from the
   action space, resets included when an episode ends) for Formation6DOF-v0 and Pendulum-v1,
   and their ratio (target: >= 0.2, i.e. one of our steps costs at most 5 Pendulum steps);
2. env-steps/s of the vector env (``make_vec(..., vectorization_mode="vector_entry_point")``)
   at n = 1, 16, 256, 1024 beside CartPole-v1's hand-batched ``CartPoleVectorEnv`` (its vector
   entry point) and beside ``SyncVectorEnv`` of CartPole-v1 (n single envs in a loop), with
   the ratios (target at n = 256: >= 2x CartPole's vector env), the SB3 VecEnv adapter, the
   bare RK4 kernel and the compiled step (RK4 fused with the evaluation) the vector env calls.

At n = 256 the vector env's cost is given over two references: over the compiled step
(``core.advance``, the one call the env makes: the physics and the evaluation of observation,
reward and termination that any adapter needs), which is what the adapter adds (issue 12's
target: <= 15 %); and over the bare RK4 kernel (the physics alone), which counts the compiled
evaluation too. The compiled step is timed alone, called back to back along a trajectory as the
env steps (each call from the state the previous one reached, under the next pre-sampled
action), and also on the same input at every call (its inputs hot in cache), printed beside.

Each figure is the best of several interleaved repeats, which is robust to other load on the
machine; the ratios compare runs made moments apart.

With ``--torch`` (after the above) or ``--torch-only`` (instead of it) it also prints the torch
core (:mod:`formation_env.torch_core`, docs/gpu.md) beside the numba core, env-steps/s against
n = 1, 10, ..., ``--max-n`` (default 10^6) in the same run: the numba vector env
(``make_vec``, what a user steps), the numba compiled step alone (``core.advance`` along a
trajectory) and the torch core's batch step (physics, task, time limit and on-device
auto-reset: :class:`~formation_env.torch_core.batch.TorchBatch`) on each ``--torch-device``
(default: cpu, and cuda where torch sees a GPU) in each ``--torch-dtype`` (default float64 and
float32). A GPU figure is timed between two ``torch.cuda.synchronize()``. A size that does not
fit (memory) prints as ``-``:

    python benchmarks/env_speed.py --torch-only                      # CPU (and GPU if any)
    python benchmarks/env_speed.py --torch-only --torch-device cuda  # a GPU machine
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import numba
import numpy as np
from machine import cpu_model  # benchmarks/machine.py, beside this script

import formation_env  # noqa: F401  (registers Formation6DOF-v0)
from formation_env.dynamics import kernel
from formation_env.envs.sb3 import FormationSB3VecEnv


def machine() -> str:
    return (f"{platform.platform()}; CPU {cpu_model()}; {os.cpu_count()} logical cores; "
            f"Python {platform.python_version()}; numpy {np.__version__}; "
            f"gymnasium {gym.__version__}")


def single_env_runner(env_id, n_actions):
    env = gym.make(env_id)
    env.action_space.seed(0)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(n_actions)]
    for a in actions[:200]:  # warm-up (and numba dispatch)
        env.step(a)

    def run():
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return len(actions) / (time.perf_counter() - t0)

    return run


def vector_runner(make, n, n_steps):
    env = make(n)
    env.action_space.seed(0)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(n_steps)]
    for a in actions[:3]:
        env.step(a)

    return _stepping_runner(env.step, actions, n)


def _stepping_runner(step, actions, n):
    """A timer of ``step`` over pre-sampled ``actions``: env-steps per second for n envs."""

    def run():
        t0 = time.perf_counter()
        for a in actions:
            step(a)
        return n * len(actions) / (time.perf_counter() - t0)

    return run


def sb3_runner(n, n_steps):
    env = FormationSB3VecEnv(n, seed=0)
    env.action_space.seed(0)
    env.reset()
    actions = [np.stack([env.action_space.sample() for _ in range(n)]) for _ in range(n_steps)]
    env.step(actions[0])
    return _stepping_runner(env.step, actions, n)


def kernel_runner(n, n_steps):
    """The bare RK4 kernel (``kernel.rk4_batch``, the physics alone) on the start states and
    the packed parameters the env steps (``Formation6DOF-v0``'s defaults)."""
    from formation_env import core
    from formation_env.config import make_config

    p = core.make_params(make_config())
    X = core.initial(np.random.default_rng(0), p, n).x
    U = np.zeros((n, 6))
    P = np.ascontiguousarray(np.broadcast_to(p.model, (n, p.model.size)))
    out = np.empty_like(X)
    kernel.rk4_batch(X, U, P, p.dt, p.substeps, out)

    def run():
        t0 = time.perf_counter()
        for _ in range(n_steps):
            kernel.rk4_batch(X, U, P, p.dt, p.substeps, out)
        return n * n_steps / (time.perf_counter() - t0)

    return run


def _compiled_step(n):
    """The compiled step the vector env calls (``core.advance``: action map, RK4 and evaluation
    fused) on ``Formation6DOF-v0``'s default start states of n envs: ``(params, state,
    arguments after the action, into fresh outputs)``."""
    from formation_env import core
    from formation_env.config import make_config

    p = core.make_params(make_config())
    st = core.initial(np.random.default_rng(0), p, n)
    P = np.ascontiguousarray(np.broadcast_to(p.model, (n, p.model.size)))
    rest = (p.action_scale, p.action_exponent, P, p.dt, p.substeps, st.target, st.held,
            st.delta_v, core._steps(st), p.coef, np.empty_like(st.x),
            *core._outputs(st.x, p.obs_dim)[1:])
    return p, st, rest


def step_kernel_runner(n, actions):
    """The compiled step alone, called back to back along a trajectory as the env steps: each
    call starts from the state the previous one reached (two state buffers, used in turn, the
    counters read from the outputs they are written to) under the next pre-sampled action;
    every run starts again from the start states. No Python runs between the calls."""
    from formation_env import core

    _, st, rest = _compiled_step(n)
    x = (rest[10], np.empty_like(st.x))
    ints, dv = rest[14], rest[16]
    args = [(*rest[:6], ints[1], dv, ints[2], rest[9], x[(k + 1) % 2], *rest[11:]) for k in (0, 1)]
    calls = [(x[k % 2], a, args[k % 2]) for k, a in enumerate(actions)]

    def run():
        x[0][:] = st.x
        ints[1:] = 0
        dv[:] = 0.0
        t0 = time.perf_counter()
        for x_in, a, args in calls:
            core.advance(x_in, a, *args)
        return n * len(calls) / (time.perf_counter() - t0)

    run()
    return run


def _actions(n, n_steps):
    """``n_steps`` float32 actions (n, 6), uniform in [-1, 1] (as the vector env's action space
    samples them)."""
    rng = np.random.default_rng(0)
    return [rng.uniform(-1.0, 1.0, (n, 6)).astype(np.float32) for _ in range(n_steps)]


def fixed_step_kernel_runner(n, n_steps):
    """The compiled step alone on the same input at every call (the start states, zero
    action): the figure a tight loop with its inputs hot in cache gives."""
    from formation_env import core

    _, st, rest = _compiled_step(n)
    args = (st.x, np.zeros((n, 6)), *rest)
    core.advance(*args)

    def run():
        t0 = time.perf_counter()
        for _ in range(n_steps):
            core.advance(*args)
        return n * n_steps / (time.perf_counter() - t0)

    return run


def paired_ratios(n, n_steps):
    """Per-step cost ratios at batch n, each from three calls made back to back on the same
    state and action: the vector env's step, the compiled step it makes (``core.advance`` into
    preallocated outputs) and the bare RK4 kernel. The medians over ``n_steps`` such triples:
    (vector env / compiled step, vector env / bare kernel, compiled step / bare kernel).

    Unlike a ratio of two throughputs measured seconds apart, each triple sees the same load
    on a shared machine, so the medians hold steady where the best-of figures move by 20 %."""
    from formation_env import core

    env = gym.make_vec("Formation6DOF-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.action_space.seed(0)
    env.reset(seed=0)
    b = env.unwrapped._batch
    p = b.params
    actions = [env.action_space.sample() for _ in range(n_steps + 3)]
    for a in actions[:3]:
        env.step(a)
    out = core._outputs(b.state.x, p.obs_dim)
    zero, x_out = np.zeros((n, 6)), np.empty((n, b.state.x.shape[1]))
    clock = time.perf_counter
    t = np.empty((n_steps, 3))
    for k, a in enumerate(actions[3:]):
        st = b.state
        t0 = clock()
        core.advance(st.x, a, p.action_scale, p.action_exponent, p.model, p.dt, p.substeps,
                     st.target, st.held, st.delta_v, core._steps(st), p.coef, *out)
        t1 = clock()
        kernel.rk4_batch(st.x, zero, p.model, p.dt, p.substeps, x_out)
        t2 = clock()
        env.step(a)
        t[k] = t1 - t0, t2 - t1, clock() - t2
    step_k, kern, vec = t.T
    return (float(np.median(vec / step_k)), float(np.median(vec / kern)),
            float(np.median(step_k / kern)))


def _threading_layer() -> str:
    """numba's threading layer once a parallel call started it, else why none."""
    try:
        return numba.threading_layer()
    except ValueError:  # nothing ran in parallel (one thread)
        return "none started"


def best_of(runners, repeats):
    """Interleave the runners ``repeats`` times; the best throughput of each."""
    best = [0.0] * len(runners)
    for _ in range(repeats):
        for k, run in enumerate(runners):
            best[k] = max(best[k], run())
    return best


# --- the torch core beside the numba core (--torch) ---------------------------------------------
def _sizes(max_n: int) -> list[int]:
    out, n = [], 1
    while n <= max_n:
        out.append(n)
        n *= 10
    return out


def _steps_for(n: int, budget: float) -> int:
    """Steps per timed run at batch n: about ``budget`` env-steps, 3 to 200 steps."""
    return int(max(3, min(200, budget // n)))


def _timed(fn, steps: int, sync=None) -> float:
    """Seconds per call of ``fn`` over ``steps`` calls (``sync`` before and after: a GPU)."""
    if sync:
        sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    if sync:
        sync()
    return (time.perf_counter() - t0) / steps


def numba_rates(n: int, steps: int, repeats: int) -> tuple[float, float]:
    """(vector env, compiled step) env-steps/s of the numba core at batch n."""
    env = gym.make_vec("Formation6DOF-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    a = np.random.default_rng(0).uniform(-1.0, 1.0, (n, 6)).astype(np.float32)
    env.step(a)
    vec = min(_timed(lambda: env.step(a), steps) for _ in range(repeats))
    env.close()
    kern = step_kernel_runner(n, _actions(n, steps))
    return n / vec, max(kern() for _ in range(repeats))


def torch_rate(n: int, steps: int, repeats: int, device: str, dtype) -> float:
    """env-steps/s of the torch core's batch step at batch n (start pool of 1 episode: the
    envs restart from their start states, a gather on the device); the best of ``repeats``
    runs of ``steps`` steps, or one step where a step takes over 5 s."""
    import torch

    from formation_env.torch_core.batch import TorchBatch

    b = TorchBatch(n, device=device, dtype=dtype, pool_episodes=1)
    with torch.no_grad():
        b.reset(seed=0)
        g = torch.Generator(device=device).manual_seed(0)
        a = torch.rand((n, 6), generator=g, device=device, dtype=dtype) * 2.0 - 1.0
        sync = torch.cuda.synchronize if b.device.type == "cuda" else None
        first = _timed(lambda: b.step(a), 1, sync)
        if first > 5.0:  # a slow size (10^6 envs on a CPU): one more step, timed once
            steps, repeats = 1, 1
        best = min(_timed(lambda: b.step(a), steps, sync) for _ in range(repeats))
    return n / best


def _torch_columns(args):
    import torch

    devices = args.torch_device or (["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
    dtypes = [getattr(torch, d) for d in args.torch_dtype]
    return [(d, t) for d in devices for t in dtypes]


def _torch_row(n: int, steps: int, cols, repeats: int) -> str:
    """The cells of batch n: the numba vector env and step, then each torch column (``-``
    where it failed: out of memory)."""
    cells = []
    try:
        cells += [f"{v:20,.0f}" for v in numba_rates(n, steps, repeats)]
    except MemoryError:
        cells += [f"{'-':>20}"] * 2
    for dev, dtype in cols:
        try:
            cells.append(f"{torch_rate(n, max(3, steps // 4), repeats, dev, dtype):20,.0f}")
        except (MemoryError, RuntimeError) as e:  # torch's out of memory is a RuntimeError
            cells.append(f"{'-':>20}")
            print(f"  (n = {n}, torch {dev} {dtype}: {str(e)[:100]})")
    return " ".join(cells)


def torch_section(args, repeats: int) -> None:
    """The torch core beside the numba core: env-steps/s against n (see the docstring)."""
    import torch

    cols = _torch_columns(args)
    print(f"torch core beside the numba core (env-steps/s; torch {torch.__version__}, "
          f"{torch.get_num_threads()} CPU threads; numba {numba.config.NUMBA_NUM_THREADS} "
          f"threads)")
    for dev, _ in cols:
        if dev.startswith("cuda"):
            print(f"  {dev}: {torch.cuda.get_device_name(torch.device(dev))}")
    names = ["numba vec", "numba step"] + [f"torch {d} {str(t)[6:]}" for d, t in cols]
    print("  " + f"{'n':>8} " + " ".join(f"{h:>20}" for h in names))
    budget = 2000.0 if args.quick else 20000.0
    for n in _sizes(args.max_n):
        print("  " + f"{n:>8} " + _torch_row(n, _steps_for(n, budget), cols, repeats),
              flush=True)
    print("  ('numba vec': the vector env through make_vec; 'numba step': its compiled step "
          "alone; 'torch': TorchBatch.step, the step with the time limit and the on-device "
          "auto-reset)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--torch", action="store_true", help="also the torch core against n")
    ap.add_argument("--torch-only", action="store_true", help="only the torch core against n")
    ap.add_argument("--torch-device", action="append", default=None,
                    help="a torch device for --torch (repeatable; default cpu, and cuda if any)")
    ap.add_argument("--torch-dtype", nargs="+", default=["float64", "float32"],
                    choices=["float64", "float32"], help="the torch core's dtypes")
    ap.add_argument("--max-n", type=int, default=10 ** 6, help="largest batch for --torch")
    args = ap.parse_args()
    if args.max_n < 1:
        ap.error(f"--max-n must be an int >= 1, got {args.max_n}")
    repeats = 3 if args.quick else 5
    n_single = 5000 if args.quick else 20000

    load0 = os.getloadavg()[0]
    print(f"machine: {machine()}")
    print()
    if args.torch_only:
        torch_section(args, 2 if args.quick else 3)
        print(f"  load average (1 min) at the start {load0:.2f}, at the end "
              f"{os.getloadavg()[0]:.2f} ({os.cpu_count()} logical cores)")
        return
    ours, pend = best_of([single_env_runner("Formation6DOF-v0", n_single),
                          single_env_runner("Pendulum-v1", n_single)], repeats)
    print("single env through gym.make (steps/s; actions sampled in advance)")
    print(f"  Formation6DOF-v0 {ours:12,.0f}   ({1e6 / ours:6.1f} us/step)")
    print(f"  Pendulum-v1      {pend:12,.0f}   ({1e6 / pend:6.1f} us/step)")
    print(f"  ratio Formation6DOF / Pendulum = {ours / pend:.2f}x (target >= 0.2x); "
          f"our step costs {pend / ours:.2f} Pendulum steps (issue 12 target <= 1.0x)")
    print()
    print("vector envs (env-steps/s)")
    head = (f"  {'n':>5} {'Formation vec':>14} {'SB3 VecEnv':>12} {'kernel only':>12} "
            f"{'step kernel':>12} {'CartPole vec':>13} {'CartPole sync':>14} {'vs vec':>7} "
            f"{'vs sync':>8}")
    print(head)
    overhead = {}
    for n in (1, 16, 256, 1024):
        steps = max(20, min(2000, 40000 // n))
        sync_steps = max(5, steps // 8)
        runners = [
            vector_runner(lambda k: gym.make_vec("Formation6DOF-v0", num_envs=k,
                                                 vectorization_mode="vector_entry_point"),
                          n, steps),
            sb3_runner(n, steps),
            kernel_runner(n, steps),
            step_kernel_runner(n, _actions(n, steps)),
            fixed_step_kernel_runner(n, steps),
            vector_runner(lambda k: gym.make_vec("CartPole-v1", num_envs=k,
                                                 vectorization_mode="vector_entry_point"),
                          n, steps),
            vector_runner(lambda k: gym.make_vec("CartPole-v1", num_envs=k,
                                                 vectorization_mode="sync"),
                          n, sync_steps),
        ]
        vec, sb3, kern, step_k, fixed_k, cp_vec, cp_sync = best_of(runners, repeats)
        overhead[n] = (kern / vec - 1.0, step_k / vec - 1.0, kern / step_k - 1.0,
                       step_k / sb3 - 1.0, fixed_k / vec - 1.0)
        print(f"  {n:>5} {vec:14,.0f} {sb3:12,.0f} {kern:12,.0f} {step_k:12,.0f} {cp_vec:13,.0f} "
              f"{cp_sync:14,.0f} {vec / cp_vec:6.2f}x {vec / cp_sync:7.2f}x")
    print("  (target at n = 256: Formation vec >= 2x CartPole's vector env; 'kernel only' is the "
          "bare RK4 call, the ceiling of any adapter; 'step kernel' the compiled call the vector "
          "env makes: action map, RK4 and evaluation, called back to back along a trajectory)")
    print(f"  numba {numba.__version__}: {numba.config.NUMBA_NUM_THREADS} threads, threading "
          f"layer {_threading_layer()}; parallel from {kernel.PARALLEL_MIN_ROWS} rows")
    print()
    print("issue 12 ratios (same run)")
    total, adapter, evaluation, sb3_adapter, over_fixed = overhead[256]
    pair = paired_ratios(256, 150 if args.quick else 400)
    print(f"  single env step cost / Pendulum-v1 step cost = {pend / ours:.2f}x (target <= 1.0x)")
    print(f"  at n = 256, the vector env's step over the compiled step it makes (RK4 and the "
          f"evaluation): {100 * adapter:+.1f} % (the adapter; target <= 15 %); over the "
          f"compiled step on the same input at every call {100 * over_fixed:+.1f} %")
    print(f"  at n = 256, the vector env's step over the bare RK4 kernel: {100 * total:+.1f} % "
          f"= the compiled evaluation {100 * evaluation:+.1f} %, then the adapter "
          f"{100 * adapter:+.1f} % (compounded)")
    print(f"  (the SB3 VecEnv's step over the compiled step at n = 256: "
          f"{100 * sb3_adapter:+.1f} %, its per-env info dicts)")
    print(f"  paired, step by step (median of per-step ratios, n = 256): vector env over the "
          f"compiled step {100 * (pair[0] - 1):+.1f} % (target <= 15 %); over the bare RK4 "
          f"kernel {100 * (pair[1] - 1):+.1f} %; the compiled step over the bare kernel "
          f"{100 * (pair[2] - 1):+.1f} % (the evaluation)")
    print(f"  load average (1 min) at the start {load0:.2f}, at the end {os.getloadavg()[0]:.2f} "
          f"({os.cpu_count()} logical cores)")
    if args.torch:
        print()
        torch_section(args, 2 if args.quick else 3)


if __name__ == "__main__":
    main()
