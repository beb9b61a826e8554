"""Rough terrain: one floor step per heel strike, drawn from a seeded generator and applied
through the Simulator's per-step input schedule.

A run of a Monte Carlo study has its own terrain, from numpy's generator seeded with the pair
(seed, run): it depends only on the seed and the run's index, not on how the runs are split
among workers or in which order they are computed.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from pvpdw_cosim.errors import InputError


def check_sigma(sigma: object) -> float:
    """The terrain's standard deviation (m): a finite number >= 0, else InputError."""
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.integer, np.floating)):
        raise InputError(f"sigma must be a number of m, got {sigma!r}")
    if not (sigma >= 0 and np.isfinite(sigma)):
        raise InputError(f"sigma must be a finite number >= 0, got {sigma!r}")
    return float(sigma)


def rough_terrain(n: int, sigma: float, seed: int, run: int | None = None) -> list[float]:
    """n floor steps dh (m), normal with standard deviation sigma, from numpy's default
    generator seeded with `seed` (with `run`: with the pair (seed, run)); the same list for
    the same arguments."""
    sigma = check_sigma(sigma)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"the seed must be a whole number >= 0, got {seed!r}")
    entropy = int(seed) if run is None else [int(seed), int(run)]
    return [float(v) for v in np.random.default_rng(entropy).normal(0.0, sigma, n)]


def walk_rough(sim, n_steps: int, sigma: float, seed: int, state: Sequence[float] | None = None,
               params: Mapping[str, float] | None = None):
    """The run of n_steps steps over rough terrain: strike k lands on rough_terrain(...)[k]."""
    return sim.run_steps(n_steps, state=state, params=params, schedule=rough_terrain(n_steps, sigma, seed))
