"""The torch core's parameters: :class:`TorchParams`, made once from a configuration by
:func:`make` (the physics as Python floats and small constant tensors on the device, the task's
coefficient vector as floats, the action map), and the refusal of what the torch core does not
implement (:func:`unsupported`).

The torch core implements the ideal pipeline (:class:`formation_env.pipeline.Pipeline`: the
action map, RK4 of the nominal model, the observation of the true state) and of the realistic
scenario's options the deterministic ones: ``scenario.actuators.pulse_width`` (the on-off
thrusters' rounding of the command), ``scenario.navigation.delay`` (the observation shows the
previous step's state) and ``scenario.perturbations.drag_torque``. The random ones (the
navigation noise and bias, the thrust error, misalignment and torque noise, the dispersion of
the follower) are drawn in the numpy pipeline from per-env numpy generators
(:mod:`formation_env.realism`); the torch core would need those streams bit for bit to equal
it, which it does not reproduce: a configuration with any of them on is refused with a
``ValueError`` naming each field (as is ``scenario.leader_attitude`` other than ``lvlh``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from formation_env import core
from formation_env.config import EnvConfig, make_config
from formation_env.dynamics import layout as L
from formation_env.torch_core.algebra import Atmosphere, ipow

#: The random realistic options the torch core refuses: (section, field), each must be 0.
RANDOM_FIELDS = (
    ("navigation", "position_noise"), ("navigation", "velocity_noise"),
    ("navigation", "attitude_noise_deg"), ("navigation", "rate_noise_deg"),
    ("navigation", "position_bias"), ("navigation", "velocity_bias"),
    ("navigation", "attitude_bias_deg"), ("navigation", "rate_bias_deg"),
    ("actuators", "thrust_error_pct"), ("actuators", "misalignment_deg"),
    ("actuators", "torque_noise"),
    ("dispersion", "mass_pct"), ("dispersion", "inertia_pct"), ("dispersion", "cp_offset"),
    ("dispersion", "drag_coefficient_pct"),
)
#: The dtypes the core runs in.
DTYPES = (torch.float64, torch.float32)


def unsupported(config: EnvConfig) -> list[str]:
    """The fields of ``config`` the torch core does not implement, each as
    ``"scenario.<section>.<field> = <value> (allowed: ...)"`` (empty: it implements it)."""
    sc = config.scenario
    out = [f"scenario.{sec}.{name} = {getattr(getattr(sc, sec), name)!r} (allowed: 0)"
           for sec, name in RANDOM_FIELDS if getattr(getattr(sc, sec), name) != 0]
    if sc.leader_attitude != "lvlh":
        out.append(f"scenario.leader_attitude = {sc.leader_attitude!r} (allowed: 'lvlh')")
    return out


def check_supported(config: EnvConfig) -> None:
    """ValueError naming every field of ``config`` that the torch core does not implement."""
    bad = unsupported(config)
    if bad:
        raise ValueError(
            "the torch core does not implement " + "; ".join(bad) + " (it does not draw the "
            "realistic scenario's random numbers, which the numpy pipeline draws from per-env "
            "numpy generators; it implements the ideal pipeline and the deterministic options "
            "actuators.pulse_width, navigation.delay, perturbations.drag_torque: docs/gpu.md)")


def _rows_matrix(m9, device, dtype):
    """A row-major 9-sequence as the (3, 3, 1) rows tensor of :func:`algebra.rows`."""
    return torch.tensor(list(m9), device=device, dtype=dtype).reshape(3, 3, 1)


@dataclass(frozen=True, eq=False)
class TorchParams:
    """Everything the torch step reads, on one device in one dtype (made by :func:`make`).

    Attributes:
        config: the configuration; base: its numpy :class:`formation_env.core.Params`.
        device, dtype: where and in what the core runs.
        mu, re, we, m_f, m_l, cda_f, cda_l, p_sun, cra_f, cra_l, c_j2, c_j3: the physics
            (floats, as the kernel's :class:`~formation_env.dynamics.kernel.Prm`).
        free, body_force, use_j2, use_j3, use_drag, use_srp, use_gg, use_dtq: the switches.
        j_f, jinv_f (3, 3, 1), cp_f, sun, kz (3, 1): constant tensors.
        atmosphere: the density table on the device.
        c: the task's coefficient vector as floats (index :data:`formation_env.core.K`).
        scale (6, 1): the actuator limits; k: the action exponent; dt, substeps, obs_dim.
        pulses: dt / pulse width (0: no rounding); max_pulses; delay: observe the previous
            step's state; measured: the observation is of the measured state (the realistic
            pipeline's, here the true state with its q_r renormalised: every error is 0).
    """

    config: EnvConfig
    base: core.Params
    device: torch.device
    dtype: torch.dtype
    mu: float
    re: float
    we: float
    m_f: float
    m_l: float
    cda_f: float
    cda_l: float
    p_sun: float
    cra_f: float
    cra_l: float
    c_j2: float
    c_j3: float
    free: bool
    body_force: bool
    use_j2: bool
    use_j3: bool
    use_drag: bool
    use_srp: bool
    use_gg: bool
    use_dtq: bool
    j_f: torch.Tensor
    jinv_f: torch.Tensor
    cp_f: torch.Tensor
    sun: torch.Tensor
    kz: torch.Tensor
    atmosphere: Atmosphere
    c: tuple
    scale: torch.Tensor
    k: float
    dt: float
    substeps: int
    obs_dim: int
    pulses: float
    max_pulses: float
    delay: bool
    measured: bool


def _dtype(dtype) -> torch.dtype:
    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {[str(d) for d in DTYPES]}, got {dtype!r}")
    return dtype


def make(config=None, device="cpu", dtype=torch.float64, **overrides) -> TorchParams:
    """The :class:`TorchParams` of a configuration (an EnvConfig, a scenario name, a mapping
    or None for the default, with ``gym.make``-style overrides) on ``device`` in ``dtype``
    (float64 or float32); ValueError naming any field the torch core does not implement."""
    cfg = config if isinstance(config, EnvConfig) and not overrides \
        else make_config(config or "default", **overrides)
    check_supported(cfg)
    dtype = _dtype(dtype)
    # the device as its tensors report it ("cuda" -> "cuda:0"), so that a tensor's device
    # compares equal to it
    device = torch.empty(0, device=device).device
    base = core.make_params(cfg)
    m = [float(v) for v in base.model]
    mu, re = m[L.MU], m[L.RE]

    def t(v):
        return torch.tensor(v, device=device, dtype=dtype)

    act = cfg.scenario.actuators
    pulses = float(base.dt) / act.pulse_width if act.pulse_width > 0.0 else 0.0
    return TorchParams(
        cfg, base, device, dtype, mu, re, m[L.WE], m[L.M_F], m[L.M_L], m[L.CDA_F], m[L.CDA_L],
        m[L.P_SUN], m[L.CRA_F], m[L.CRA_L], 1.5 * mu * m[L.J2] * re * re,
        2.5 * mu * m[L.J3] * ipow(re, 3),
        m[L.LEADER_MODE] == L.FREE, m[L.FORCE_FRAME] == L.FRAME_BODY, m[L.USE_J2] != 0.0,
        m[L.USE_J3] != 0.0, m[L.USE_DRAG] != 0.0, m[L.USE_SRP] != 0.0, m[L.USE_GG] != 0.0,
        m[L.USE_DRAG_TORQUE] != 0.0,
        _rows_matrix(m[L.J_F], device, dtype), _rows_matrix(m[L.JINV_F], device, dtype),
        t(m[L.CP_F]).reshape(3, 1), t(m[L.SUN]).reshape(3, 1), t([0.0, 0.0, 1.0]).reshape(3, 1),
        Atmosphere(device, dtype), tuple(float(v) for v in base.coef),
        t(list(base.action_scale)).reshape(6, 1), float(base.action_exponent), float(base.dt),
        int(base.substeps), int(base.obs_dim), pulses, float(int(pulses + 1e-9)) if pulses else 0.0,
        bool(cfg.scenario.navigation.delay), bool(cfg.scenario.realistic),
    )
