"""Run-time assurance for the docking task (in progress)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Filtered(NamedTuple):
    applied: np.ndarray
    intervened: np.ndarray
    correction: np.ndarray


def filter_commands(x, ps, applied, dp) -> Filtered:
    n = applied.shape[0]
    return Filtered(applied, np.zeros(n, dtype=bool), np.zeros(n))
