"""The torch core: the batched step of Formation6DOF-v0 (the same physics and task as the
numba core, :mod:`formation_env.core`) in torch, on CPU or CUDA, float64 by default (float32 as
an option), every state on the device.

* :mod:`.params` -- :func:`~.params.make` the :class:`~.params.TorchParams` of a configuration
  (refusing, field by field, what is not implemented: the realistic scenario's random draws);
* :mod:`.step` -- :func:`~.step.step` one control step (action map, RK4 with J2, drag and
  torques, observation, reward, termination), :class:`~.step.TorchState`;
* :mod:`.batch` -- :class:`~.batch.TorchBatch`: n envs with their counters, time limit and an
  on-device auto-reset from a pool of start states;
* :mod:`.vector` -- :class:`~.vector.TorchVectorEnv`: a Gymnasium-style vector env that takes
  and returns torch tensors on its device;
* :mod:`.dynamics`, :mod:`.task`, :mod:`.algebra` -- the ports of the kernel, the task's
  evaluation and the tuple algebra, in the numba code's operation order.

See docs/gpu.md (the equality with the numba core, the speed, the GPU command).
"""

from formation_env.torch_core.params import TorchParams, check_supported, make, unsupported
from formation_env.torch_core.step import (
    TorchState,
    TorchStep,
    evaluate_initial,
    numpy_state,
    state_of,
    step,
)

__all__ = [
    "TorchParams",
    "TorchState",
    "TorchStep",
    "check_supported",
    "evaluate_initial",
    "make",
    "numpy_state",
    "state_of",
    "step",
    "unsupported",
]
