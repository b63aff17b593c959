"""The parameter vector is declared once, in params.py, each block with its packing; layout.py
re-exports its names, and the packed vector is the blocks' values in order."""

import numpy as np

from formation_env.dynamics import layout as L
from formation_env.dynamics import params
from formation_env.dynamics.params import ModelParams, Perturbations


def test_every_parameter_block_packs_and_is_reexported():
    assert L.PARAMS is params.PARAMS and L.PARAM_SIZE == params.PARAM_SIZE == L.PARAMS.size
    for b in params.PARAMS.blocks:
        assert b.pack is not None, b.name
        assert getattr(L, b.name) == getattr(params, b.name) == b.index
    assert sum(b.size for b in params.PARAMS.blocks) == L.PARAM_SIZE


def test_pack_is_the_blocks_in_order():
    m = ModelParams(leader_mode="controlled",
                    perturbations=Perturbations(srp=True, sun_direction=(0.0, 3.0, 4.0)))
    prm = m.pack()
    assert prm.shape == (L.PARAM_SIZE,) and prm.dtype == np.float64
    for b in params.PARAMS.blocks:
        np.testing.assert_array_equal(prm[b.index], np.asarray(b.pack(m), dtype=float))
    assert prm[L.LEADER_MODE] == L.CONTROLLED
    np.testing.assert_array_equal(prm[L.SUN], [0.0, 0.6, 0.8])
    assert prm[L.P_SUN] == m.solar_pressure == 4.56e-6
