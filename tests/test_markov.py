"""The Markov chain's MFPT against Monte Carlo (issue 19: "the two must agree within the
interval on at least three sigmas"), both computed here on Table I at short MFPTs."""
from __future__ import annotations

import numpy as np
import pytest

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.robustness import markov as mk
from pvpdw_cosim.robustness.mfpt import monte_carlo
from pvpdw_cosim.robustness.walkers import make_walker

SIGMAS = (0.003, 0.004, 0.005)
# a small chain (the defaults take minutes): coarser mesh, 5-step level-ground probe, 60 pilots
SMALL = dict(resolution=0.7, bins=21, probe=5, pilots=60, edge_tol=1e-2)


@pytest.fixture(scope="module")
def table1():
    return make_walker(None, "none")


@pytest.mark.parametrize("sigma", SIGMAS)
def test_chain_inside_the_monte_carlo_interval(sim, table1, sigma):
    """The chain's MFPT lies in the 95 % interval of 300 seeded runs; and the interval is narrow
    enough that a chain 25 % short would lie below it."""
    chain = mk.markov(sim, table1, sigma, progress=False, **SMALL)
    mc = monte_carlo(table1, sigma, runs=300, seed=0, max_steps=2000, serial=True, progress=False)
    low, high = mc["ci95"]
    assert mc["censored"] == 0
    assert low <= chain["mfpt"] <= high, (sigma, chain["mfpt"], mc["ci95"])
    assert 0.75 * chain["mfpt"] < low


def test_pilots_place_the_mesh_from_a_seed_of_their_own(sim, table1):
    """The mesh's points after the gait's are pilot states, the same for the same call; the
    pilots' terrains are not Monte Carlo run 0's."""
    from pvpdw_cosim.robustness.terrain import rough_terrain
    kw = dict(resolution=2.0, bins=5, probe=3, pilots=4, max_points=12)
    a = mk.markov_chain(sim, table1, 0.004, progress=False, **kw)
    b = mk.markov_chain(sim, table1, 0.004, progress=False, **kw)
    pilots = mk.pilot_states(sim, table1, 0.004, pilots=4)
    assert np.array_equal(a["points"], b["points"]) and a["Q"].nnz == b["Q"].nnz
    extra = a["points"][len(table1.cycle):]
    assert len(extra) > 0 and all(np.min(np.abs(pilots - p).sum(axis=1)) == 0 for p in extra)
    assert rough_terrain(5, 0.004, mk.PILOT_SEED, run=0) != rough_terrain(5, 0.004, 0, run=0)


def test_bad_mesh_sizes_are_clear_errors(sim, table1):
    for kw, msg in ((dict(pilots=-1), "pilots must be a whole number >= 0, got -1"),
                    (dict(pilot_steps=0), "pilot_steps must be a whole number >= 1, got 0"),
                    (dict(max_points=2.5), "max_points must be a whole number >= 1, got 2.5")):
        with pytest.raises(InputError) as e:
            mk.markov_chain(sim, table1, 0.004, progress=False, **kw)
        assert str(e.value) == msg
