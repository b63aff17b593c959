"""The batched RK4 on several threads: bit-identical to the serial loop, safe for concurrent
callers and in a forked child."""

import subprocess
import sys
import threading

import numpy as np

from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L

from .conftest import full_params, random_states


def _batch(rng, n):
    X = random_states(rng, n)
    U = rng.normal(size=(n, 6)) * [0.5, 0.5, 0.5, 1e-4, 1e-4, 1e-4]
    P = np.ascontiguousarray(np.broadcast_to(full_params("free", "rigid").pack(),
                                             (n, L.PARAM_SIZE)))
    return X, U, P


def test_parallel_rows_equal_serial_rows_bit_for_bit(rng):
    n = kernel.PARALLEL_MIN_ROWS + 37  # not a multiple of the chunk
    X, U, P = _batch(rng, n)
    serial, parallel, batch = (np.empty_like(X) for _ in range(3))
    kernel._rk4_serial(X, U, P, 1.0, 2, serial)
    kernel._rk4_parallel(X, U, P, 1.0, 2, parallel)
    kernel.rk4_batch(X, U, P, 1.0, 2, batch)
    assert np.array_equal(serial, parallel) and np.array_equal(serial, batch)
    assert not np.array_equal(serial, X)
    inplace = X.copy()
    kernel.rk4_batch(inplace, U, P, 1.0, 2, inplace)
    assert np.array_equal(inplace, serial)


def test_concurrent_callers(rng):
    X, U, P = _batch(rng, 2 * kernel.PARALLEL_MIN_ROWS)
    ref = np.empty_like(X)
    kernel._rk4_serial(X, U, P, 1.0, 2, ref)
    outs = [np.empty_like(X) for _ in range(3)]

    def work(out):
        for _ in range(5):
            kernel.rk4_batch(X, U, P, 1.0, 2, out)

    threads = [threading.Thread(target=work, args=(o,)) for o in outs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(np.array_equal(o, ref) for o in outs)


def test_parallel_batch_in_a_forked_child():
    code = """
import os, numpy as np
from formation_env import core
from formation_env.config import make_config
p = core.make_params(make_config())
s = core.initial(np.random.default_rng(0), p, 128)
ref = core.step(s, np.zeros((128, 6)), p).state.x
pid = os.fork()
if pid == 0:
    os._exit(0 if np.array_equal(core.step(s, np.zeros((128, 6)), p).state.x, ref) else 3)
_, status = os.waitpid(pid, 0)
print(status)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=1800, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "0", out.stderr


def test_fused_step_in_parallel_equals_serial_bit_for_bit():
    # core.advance (action map, RK4 and evaluation in one compiled call) on several threads
    from formation_env import core
    from formation_env.config import make_config

    n = kernel.PARALLEL_MIN_ROWS + 37  # not a multiple of the chunk
    p = core.make_params(make_config(task={"randomize_target": True}))
    st = core.initial(np.random.default_rng(3), p, n)
    A = np.random.default_rng(4).uniform(-1.5, 1.5, (n, 6))
    results = []
    for fn in (core._advance_serial, core._advance_parallel):
        out = (np.empty_like(st.x), *core._outputs(st.x, p.obs_dim)[1:])
        assert fn(st.x, A, p.action_scale, p.action_exponent, p.model[None, :], p.dt,
                  p.substeps, st.target, st.held, st.delta_v, core._steps(st), p.coef,
                  *out) == 0
        results.append(out)
    for a, b in zip(*results):
        assert np.array_equal(a, b)
    assert not np.array_equal(results[0][0], st.x)
