"""Microseconds per env-step of the compiled derivative and of one control step (1 s, 2 RK4
substeps), single and batched. ``python benchmarks/dynamics_speed.py``"""

import time

import numpy as np
from machine import describe  # benchmarks/machine.py, beside this script

from formation_env.dynamics import kernel
from formation_env.dynamics.model import derivative_reference
from formation_env.simulation import seed_scenario


def per_env_us(fn, n, min_time=0.5):
    fn()  # compile / warm up
    reps, elapsed = 0, 0.0
    t0 = time.perf_counter()
    while elapsed < min_time:
        fn()
        reps += 1
        elapsed = time.perf_counter() - t0
    return elapsed / reps / n * 1e6


def main():
    params, x0 = seed_scenario("free")
    prm = params.pack()
    print(f"machine: {describe()}")
    print("default task physics: leader 'free' (J2 + drag on both), gravity-gradient torque")
    print(f"{'n':>6} {'derivative us/env':>18} {'control step us/env':>20}")
    for n in (1, 16, 256, 4096):
        X = np.ascontiguousarray(np.broadcast_to(x0, (n, 26)))
        U = np.zeros((n, 6))
        P = np.ascontiguousarray(np.broadcast_to(prm, (n, prm.size)))
        out = np.empty_like(X)
        d = per_env_us(lambda X=X, U=U, P=P, out=out: kernel.derivative_batch(X, U, P, out), n)
        s = per_env_us(lambda X=X, U=U, P=P, out=out: kernel.rk4_batch(X, U, P, 1.0, 2, out), n)
        print(f"{n:>6} {d:>18.3f} {s:>20.3f}")
    ref = per_env_us(lambda: derivative_reference(x0[None], np.zeros(6), prm), 1, 0.3)
    print(f"for scale: the numpy matrix-form reference derivative at n = 1: {ref:.0f} us")


if __name__ == "__main__":
    main()
