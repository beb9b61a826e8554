"""The collocation gaits against the FMU (through pvpdw_cosim.simulate.Simulator).

The FMU integrates the same model with its own Runge-Kutta solver and event location, so
these tests check the BVP's periodic states, its multipliers and the 2-period attractor on
a second, independent implementation of the step map.
"""
from __future__ import annotations

import numpy as np
import pytest

from pvpdw_cosim.periodic import gait, stability
from pvpdw_cosim.periodic import model_functions as model


@pytest.fixture(scope="module")
def one_period():
    return gait.solve_from_simulation(1)


@pytest.fixture(scope="module")
def two_period():
    return gait.solve_from_simulation(2)


def _fmu_reduced_map(sim, y: np.ndarray, k: int = 1) -> np.ndarray:
    x = model.section_embedding() @ y
    run = sim.run_steps(k, state=tuple(float(v) for v in x), tol=1e-12)
    assert not run.fell and len(run.steps) == k, run.reason
    return model.section_coordinates(np.array(run.steps[-1]["state_plus"]))


def test_one_fmu_step_returns_to_the_periodic_state(sim, one_period):
    run = sim.run_steps(1, state=tuple(float(v) for v in one_period.state_plus), tol=1e-10)
    assert not run.fell, run.reason
    step = run.steps[0]
    np.testing.assert_allclose(step["state_plus"], one_period.state_plus, atol=1e-6)
    for key in ("alpha", "T", "dX", "dE", "SR"):
        assert step[key] == pytest.approx(one_period.steps[0][key], abs=1e-6), key


def test_multipliers_match_fd_jacobian_of_fmu_step_map(sim, one_period):
    y, h = model.section_coordinates(one_period.state_plus), 1e-5
    cols = []
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        cols.append((_fmu_reduced_map(sim, y + e) - _fmu_reduced_map(sim, y - e)) / (2 * h))
    J = np.column_stack(cols)
    np.testing.assert_allclose(stability.multipliers(J), one_period.multipliers, atol=1e-3)
    np.testing.assert_allclose(J, one_period.monodromy, atol=1e-3)


def test_two_fmu_steps_return_to_the_two_period_state(sim, two_period):
    y = model.section_coordinates(two_period.state_plus)
    np.testing.assert_allclose(_fmu_reduced_map(sim, y, k=2), y, atol=1e-6)


def test_fmu_simulation_converges_to_two_period(sim, one_period, two_period):
    x = one_period.state_plus + np.array([1e-4, -1e-4, 0.0, 0.0])
    run = sim.run_steps(90, state=tuple(float(v) for v in x), tol=1e-10)
    assert not run.fell, run.reason
    last = sorted(s["alpha"] for s in run.steps[-2:])
    np.testing.assert_allclose(last, sorted(two_period.alphas), atol=1e-6)
