"""formation_env.pipeline: one step interface, the fused ideal step and the realistic one."""

import numpy as np

from formation_env import core, pipeline
from formation_env.config import make_config
from formation_env.envs.batch import FormationBatch
from formation_env.envs.formation import Formation6DOFEnv
from formation_env.envs.spec import AdapterSpec


def _start(params, n, seed=0):
    return core.evaluate_initial(core.initial(np.random.default_rng(seed), params, n), params)


def test_make_picks_the_fused_step_unless_a_realistic_option_is_on():
    real = pipeline.RealisticPipeline
    for kw, cls in (({}, pipeline.Pipeline), ({"scenario": "realistic"}, real),
                    ({"dispersion": {"mass_pct": 1.0}}, real)):
        assert type(pipeline.make(core.make_params(make_config(**kw)), 2)) is cls
    for adapter in (Formation6DOFEnv(scenario="realistic")._pipeline,
                    FormationBatch(AdapterSpec(make_config("realistic")), 3).pipeline):
        assert type(adapter) is pipeline.RealisticPipeline


def test_the_ideal_pipeline_is_the_core_step_bit_for_bit():
    p = core.make_params(make_config())
    pipe = pipeline.make(p, 4)
    res = _start(p, 4)
    assert pipe.reset_rows(range(4), res) is res
    st = ref = res.state
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, (30, 4, 6))
    for a in actions:
        out, want = pipe.step(st, a), core.step(ref, a, p)
        for got, exp in zip(out[1:], want[1:]):
            assert np.array_equal(got, exp)
        assert all(np.array_equal(g, e) for g, e in zip(out.state, want.state))
        assert pipe.observed(out.state) is out.state
        st, ref = out.state, want.state


def test_the_realistic_models_follow_each_envs_generator():
    p = core.make_params(make_config("realistic"))
    pipe = pipeline.make(p, 2)
    g0, g1 = np.random.default_rng(0), np.random.default_rng(1)
    pipe.seed(0, g0)
    pipe.seed(1, g1)
    first = list(pipe.rngs)
    pipe.seed(0, g0)  # the same generator: the models keep drawing from theirs
    assert pipe.rngs == first
    pipe.seed(0, np.random.default_rng(0))  # a new one (a reseed): spawned again
    assert pipe.rngs[0] is not first[0] and pipe.rngs[1] is first[1]
    res = pipe.reset_rows([0, 1], _start(p, 2))
    assert pipe.observed(res.state).x is pipe.measured
    assert not np.array_equal(pipe.measured, res.state.x)
