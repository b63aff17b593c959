"""Input validation of the functional core and its adapters: Python side, before any compiled
code runs. Each check returns the value it accepts (a copy where an array is converted) or raises
a TypeError / ValueError that names the bad part and what is allowed.

* :func:`short`, :func:`first` -- length-limited reprs for error messages;
* :func:`real_array`, :func:`is_int`, :func:`norms` -- the primitive checks;
* :func:`check_state`, :func:`check_target`, :func:`check_action` (and
  :func:`nonfinite_action_message`), :func:`check_options`, :func:`check_seed`,
  :func:`check_count`, :func:`check_bool`.

Callers: :mod:`formation_env.core` (which re-exports every name, the helpers also under their old
private names ``core._short``, ``core._first``, ``core._real_array``, ``core._is_int``,
``core._norms``), :mod:`formation_env.start`, :mod:`formation_env.envs` (formation, vector,
batch, sb3, spec, goal), :mod:`formation_env.multi` (formation, batch, parallel, vec),
:mod:`formation_env.realism`. It imports :class:`~formation_env.params.Params` from
:mod:`formation_env.params`, which imports nothing of the core: no import cycle.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from formation_env.dynamics import layout as L
from formation_env.params import Params

#: Tolerance of a unit quaternion: | |q| - 1 | <= QUAT_TOL (as ``task.target_quaternion``).
QUAT_TOL = 1e-6
#: Sanity bounds of a given state (far beyond any orbit or formation the model is meant for, far
#: below where the compiled pass overflows): |r_l|, |p| [m]; |v_l|, |v| [m/s]; |w_l|, |w_r| [rad/s].
MAX_POSITION = 1e12
MAX_SPEED = 1e6
MAX_RATE = 1e4

#: (slice, symbol, label) of each block of the state (from formation_env.dynamics.layout)
STATE_FIELDS = tuple((b.index, b.symbol, b.label) for b in L.STATE.blocks)
#: State index -> its block in :data:`STATE_FIELDS`.
FIELD_OF = {j: k for k, (sl, _, _) in enumerate(STATE_FIELDS) for j in range(sl.start, sl.stop)}


def short(value, limit=80) -> str:
    """A one-line, length-limited repr of ``value`` for an error message."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def first(items, limit=10) -> str:
    """``[a, b, ...]`` of at most ``limit`` items (and how many in all)."""
    items = list(items)
    if len(items) <= limit:
        return str(items)
    return f"{str(items[:limit])[:-1]}, ...] ({len(items)} in all)"


def real_array(value, name: str, shape: str) -> np.ndarray:
    """``np.asarray(value)`` when it is a real numeric (bool, int or float) array, else a
    ValueError naming ``name``: complex values are not truncated, strings not parsed."""
    try:
        a = np.asarray(value)
    except Exception:  # ragged lists; torch tensors that require grad or live on a GPU
        if hasattr(value, "detach") and hasattr(value, "cpu"):
            raise ValueError(
                f"{name} must be a real numeric array of shape {shape}, got a tensor numpy "
                f"cannot read (it requires grad or is not on the CPU): pass a numpy array, "
                f"{name}.detach().cpu().numpy()"
            ) from None
        raise ValueError(
            f"{name} must be a real numeric array of shape {shape}, got {short(value)}"
        ) from None
    if a.dtype.kind not in "biuf":
        raise ValueError(
            f"{name} must be a real numeric array (bool, int or float) of shape {shape}, "
            f"got dtype {a.dtype}: {short(value)}"
        )
    return a


def norms(a: np.ndarray) -> np.ndarray:
    """Row norms of a (n, k) array, without overflow for huge finite entries."""
    return np.hypot.reduce(a, axis=1) if a.shape[0] else np.zeros(0)


def check_state(x, params: Params, name: str = "state", *, single: bool = False) -> np.ndarray:
    """The physical states x as a float64 (n, 26) array (a copy), or ValueError naming the bad
    part (``name[19:23] (relative quaternion q_r)``) and what is allowed.

    ``single``: one state, (26,) or (1, 26). Checked, in this order (the first failure is
    raised): real numeric dtype, shape, finite (:func:`_state_array`); the leader outside the
    Earth (distance from its centre >= R_E), its velocity not parallel to its position (the LVLH
    frame needs r_l x v_l != 0; with drag on a free leader also not co-rotating with the Earth)
    (:func:`_check_leader`); both quaternions unit (:data:`QUAT_TOL`) and the rates
    (:func:`_check_attitudes`); the follower outside the Earth (:func:`_check_follower`); and
    the sanity bounds :data:`MAX_POSITION`, :data:`MAX_SPEED`, :data:`MAX_RATE`.
    """
    x = _state_array(x, name, single)
    model = np.asarray(params.model).reshape(-1, L.PARAM_SIZE)[0]
    norm = [norms(x[:, sl]) for sl, _, _ in STATE_FIELDS]

    def check(k, ok, requirement, quantity, values, unit=""):
        _require(name, single, k, ok, requirement, quantity, values, unit)

    _check_leader(x, norm, model, check)
    _check_attitudes(norm, check)
    _check_follower(x, norm, float(model[L.RE]), check)
    return x


def _state_array(x, name: str, single: bool) -> np.ndarray:
    """:func:`check_state`'s dtype, shape and finiteness checks: x as a float64 (n, 26) copy."""
    shape = f"({L.STATE_SIZE},)" if single else f"(n, {L.STATE_SIZE})"
    a = real_array(x, name, shape)
    x = np.array(a, dtype=np.float64, ndmin=2)
    if x.ndim != 2 or x.shape[1] != L.STATE_SIZE or (single and x.shape[0] != 1):
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        rows, cols = np.nonzero(bad)
        cols = sorted(set(cols.tolist()))
        fields = ", ".join(
            dict.fromkeys(
                f"{STATE_FIELDS[FIELD_OF[j]][2]} {STATE_FIELDS[FIELD_OF[j]][1]}" for j in cols
            )
        )
        where = "" if single else f" in rows {first(sorted(set(rows.tolist())))}"
        raise ValueError(
            f"{name} must be finite, got NaN/inf at index {first(cols)} ({fields}){where}"
        )
    return x


def _require(name, single, k, ok, requirement, quantity, values, unit=""):
    """ValueError unless ``ok`` (n,) holds for every state: names state block k
    (:data:`STATE_FIELDS`), the requirement, the offending ``quantity`` ``values`` and rows."""
    if ok.all():
        return
    sl, sym, desc = STATE_FIELDS[k]
    rows = np.flatnonzero(~ok)
    if single:
        got, where, at = f"{values[0]:.6g}", "", ""
    else:
        got = first(f"{v:.6g}" for v in values[rows]).replace("'", "")
        where, at = f" in rows {first(rows.tolist())}", ":, "
    raise ValueError(
        f"{name}[{at}{sl.start}:{sl.stop}] ({desc} {sym}) must {requirement}, "
        f"got {quantity} {got}{unit}{where}"
    )


def _check_leader(x, norm, model, check) -> None:
    """The leader's position (outside the Earth, bounded) and velocity (bounded, not along r_l,
    not co-rotating with the atmosphere for a free leader with drag); ``norm`` the block norms
    of x, ``check`` :func:`_require` bound to the state's name."""
    r_e = float(model[L.RE])
    r, v = x[:, L.R_L], x[:, L.V_L]
    check(
        0,
        (norm[0] >= r_e) & (norm[0] <= MAX_POSITION),
        f"have norm in [R_E = {r_e:.10g} m (the leader outside the Earth), {MAX_POSITION:g} m]",
        "norm",
        norm[0],
        " m",
    )
    check(1, norm[1] <= MAX_SPEED, f"have norm <= {MAX_SPEED:g} m/s", "norm", norm[1], " m/s")
    sin = norms(np.cross(r / norm[0][:, None], v)) / np.maximum(norm[1], 1e-300)
    check(
        1,
        sin >= 1e-9,
        "not be zero or parallel to the leader position r_l (the LVLH frame needs r_l x v_l != 0)",
        "sin(angle to r_l)",
        sin,
    )
    if model[L.LEADER_MODE] == L.FREE and model[L.USE_DRAG] != 0:
        # the compiled drag derivative of a free leader divides by its air-relative speed
        air = norms(v - model[L.WE] * np.stack([-r[:, 1], r[:, 0], np.zeros(len(r))], axis=1))
        check(
            1,
            air > 1e-9,
            "differ from the co-rotating atmosphere's velocity (free leader with drag)",
            "air speed",
            air,
            " m/s",
        )


def _check_attitudes(norm, check) -> None:
    """Both quaternions unit, both angular rates bounded (``norm``, ``check``: as for
    :func:`_check_leader`)."""
    for k in (2, 6):
        check(
            k,
            np.abs(norm[k] - 1.0) <= QUAT_TOL,
            f"be a unit quaternion, scalar first (| |q| - 1 | <= {QUAT_TOL:g})",
            "norm",
            norm[k],
        )
    for k in (3, 7):
        check(k, norm[k] <= MAX_RATE, f"have norm <= {MAX_RATE:g} rad/s", "norm", norm[k], " rad/s")


def _check_follower(x, norm, r_e: float, check) -> None:
    """The follower's relative position (bounded, outside the Earth: |r_l + p| >= R_E) and
    velocity (bounded); ``r_e`` the Earth's radius [m], ``norm`` and ``check`` as for
    :func:`_check_leader`."""
    check(4, norm[4] <= MAX_POSITION, f"have norm <= {MAX_POSITION:g} m", "norm", norm[4], " m")
    rho = x[:, L.P].copy()
    rho[:, 0] += norm[0]  # the follower's position from the Earth's centre, LVLH axes
    rho = norms(rho)
    check(
        4,
        rho >= r_e,
        f"put the follower outside the Earth (|r_l + p| >= R_E = {r_e:.10g} m)",
        "|r_l + p|",
        rho,
        " m",
    )
    check(5, norm[5] <= MAX_SPEED, f"have norm <= {MAX_SPEED:g} m/s", "norm", norm[5], " m/s")


def check_target(target, n: int, name: str = "target") -> np.ndarray:
    """Targets as a float64 (n, 7) array [p_d (m, LVLH), q_d (unit, scalar first)] (a copy), or
    ValueError naming the bad part and what is allowed."""
    a = real_array(target, name, f"({n}, 7)")
    t = np.array(a, dtype=np.float64, ndmin=2)
    if t.shape != (n, 7):
        raise ValueError(f"{name} must have shape ({n}, 7), got {a.shape}")
    check_pose_rows(t, name, ("target position p_d", "target quaternion q_d"), ":")
    return t


def check_pose_rows(rows, name: str, parts=("position p", "quaternion q"), index: str = ":",
                    where: str = "", index_note: str = "") -> None:
    """Check the (m, 7) pose rows ``rows`` [p (m), q (scalar first)]: finite, |p| <=
    :data:`MAX_POSITION` and q unit (:data:`QUAT_TOL`), else one ValueError naming
    ``name[index, part]``, the bound, the bad values and rows; ``parts`` names p and q,
    ``where`` and ``index_note`` add context after the rows and the bad index."""
    bad = ~np.isfinite(rows)
    if bad.any():
        r, cols = np.nonzero(bad)
        raise ValueError(f"{name} must be finite, got NaN/inf at index "
                         f"{first(sorted(set(cols.tolist())))}{index_note} in rows "
                         f"{first(sorted(set(r.tolist())))}{where}")
    pos, quat = norms(rows[:, :3]), norms(rows[:, 3:])
    for ok, part, requirement, values in (
        (pos <= MAX_POSITION, f"0:3] ({parts[0]})", f"have norm <= {MAX_POSITION:g} m", pos),
        (np.abs(quat - 1.0) <= QUAT_TOL, f"3:7] ({parts[1]})",
         f"be a unit quaternion, scalar first (| |q| - 1 | <= {QUAT_TOL:g})", quat),
    ):
        if not ok.all():
            r = np.flatnonzero(~ok)
            got = first(f"{v:.6g}" for v in values[r]).replace("'", "")
            raise ValueError(f"{name}[{index}, {part} must {requirement}, got norm {got} in rows "
                             f"{first(r.tolist())}{where}")


def check_options(options, allowed) -> dict:
    """``reset``'s options as a new dict: None or a mapping with keys in ``allowed``, else
    TypeError / ValueError listing the allowed keys."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(
            f"options must be a dict or None, with keys in {list(allowed)}; "
            f"got {type(options).__name__} {short(options)}"
        )
    unknown = [k for k in options if k not in allowed]
    if unknown:
        raise ValueError(f"unknown reset option(s) {short(unknown)}; allowed: {list(allowed)}")
    return dict(options)


def is_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def check_seed(seed, name: str = "seed") -> int | None:
    """A seed as an int >= 0 (numpy integers accepted) or None, else TypeError / ValueError."""
    if seed is None:
        return None
    if not is_int(seed):
        raise TypeError(
            f"{name} must be an int >= 0 or None, got {type(seed).__name__} {short(seed)}"
        )
    if seed < 0:
        raise ValueError(f"{name} must be an int >= 0 or None, got {seed}")
    return int(seed)


def check_count(value, name: str, *, optional: bool = False) -> int | None:
    """A positive int (numpy integers accepted; None too when ``optional``), else TypeError /
    ValueError naming ``name``."""
    allowed = f"an int >= 1{' or None' if optional else ''}"
    if value is None and optional:
        return None
    if not is_int(value):
        raise TypeError(f"{name} must be {allowed}, got {type(value).__name__} {short(value)}")
    if value < 1:
        raise ValueError(f"{name} must be {allowed}, got {value}")
    return int(value)


def check_bool(value, name: str) -> bool:
    """``value`` as a bool when it is one (Python or numpy), else TypeError naming ``name``."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {type(value).__name__} {short(value)}")
    return bool(value)


def check_action(action, n, *, single=False):
    """The action as a float64 (n, 6) array, or ValueError for a wrong type, dtype or shape.

    A real numeric (bool, int or float) array-like of shape (n, 6), or (6,) when n is 1; with
    ``single`` exactly (6,) (the single env). Complex values, strings and object arrays are
    refused (not truncated or parsed), as is a torch tensor numpy cannot read (one that requires
    grad or lives on a GPU: pass ``action.detach().cpu().numpy()``). Finiteness is checked by
    :func:`step` (see :func:`nonfinite_action_message`).
    """
    if (not single and type(action) is np.ndarray and action.dtype == np.float64
            and action.shape == (n, 6)):
        return action  # already checked (the adapters check before core.step): the hot path
    shape = "(6,)" if single else f"({n}, 6)"
    a = np.asarray(real_array(action, "action", shape), dtype=np.float64)
    if a.shape != (n, 6) or single:
        if n == 1 and a.shape == (6,):
            return a.reshape(1, 6)
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    return a


def nonfinite_action_message(a) -> str:
    """The error message for a (n, 6) action with NaN or infinite entries: which rows and
    columns."""
    bad = ~np.isfinite(a)
    if a.shape[0] == 1:
        cols = np.flatnonzero(bad[0]).tolist()
        return f"action must be finite, got NaN/inf at index {cols} of {short(a[0].tolist())}"
    rows = np.flatnonzero(bad.any(axis=1)).tolist()
    cols = first(np.flatnonzero(bad[i]).tolist() for i in rows)
    return (
        f"action must be finite: action rows {first(rows)} contain NaN/inf (at columns "
        f"{cols}, row by row)"
    )
