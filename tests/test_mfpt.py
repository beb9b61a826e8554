"""Mean first-passage time on rough terrain (issue 19): seeded Monte Carlo, the Markov chain."""
from __future__ import annotations

import json

import numpy as np
import pytest

from pvpdw_cosim import presets
from pvpdw_cosim.cli import main
from pvpdw_cosim.errors import InputError
from pvpdw_cosim.robustness import markov as mk
from pvpdw_cosim.robustness.mfpt import monte_carlo, run_chunk, summary
from pvpdw_cosim.robustness.terrain import check_sigma, rough_terrain
from pvpdw_cosim.robustness.walkers import make_walker


@pytest.fixture(scope="module")
def compass():
    return make_walker(presets.get("compass-gait").params, "none")


def test_sigma_zero_never_falls(sim, compass):
    """On level ground the stable gait walks on: every run is censored at the cap, the mean is
    the cap and flagged as a lower bound; the chain has no fall to reach."""
    res = monte_carlo(compass, 0.0, runs=3, seed=1, max_steps=40, serial=True, progress=False)
    assert (res["censored"], res["falls"], res["mfpt"], res["lower_bound"]) == (3, 0, 40.0, True)
    chain = mk.markov(sim, compass, 0.0, progress=False)
    assert chain["never_falls"] and chain["mfpt"] is None


def test_same_seed_same_result_and_runs_do_not_depend_on_the_split(sim, compass):
    """A run's terrain depends only on (seed, run index): the same runs computed alone, in
    another order or in a different chunk give the same first-passage times."""
    a = run_chunk(sim, compass, 0.005, 7, range(6), 300)
    b = run_chunk(sim, compass, 0.005, 7, [5, 4, 3], 300)[::-1]
    assert a[3:] == b
    assert run_chunk(sim, compass, 0.005, 7, [2], 300) == [a[2]]
    assert rough_terrain(5, 0.005, 7, run=2) != rough_terrain(5, 0.005, 7, run=3)
    assert rough_terrain(5, 0.005, 7, run=2) != rough_terrain(5, 0.005, 8, run=2)
    assert len(set(a)) > 1                       # the runs do differ from each other
    assert all(0 <= n < 300 for n in a)          # at 5 mm the compass gait falls within the cap


def test_dask_and_serial_agree(compass):
    """The same seed on a LocalCluster (chunks of runs on a worker) and in this process."""
    kw = dict(runs=12, seed=3, max_steps=200, progress=False)
    serial = monte_carlo(compass, 0.005, serial=True, **kw)
    dask = monte_carlo(compass, 0.005, workers=1, **kw)
    assert dask["where"].startswith("dask LocalCluster")
    for key in ("mfpt", "ci95", "censored", "min_steps", "max_steps_seen"):
        assert dask[key] == serial[key]


def test_summary_interval_and_censoring():
    """mean +- 1.96 s / sqrt(n); a censored run (-1) counts with the cap."""
    s = summary([1, 3, -1], 5)
    assert s["mfpt"] == pytest.approx(3.0) and s["censored"] == 1 and s["lower_bound"]
    half = 1.959963984540054 * np.std([1, 3, 5], ddof=1) / np.sqrt(3)
    assert s["ci95"] == pytest.approx([3 - half, 3 + half])


def test_chain_conserves_probability_and_counts_steps_as_monte_carlo(sim, compass):
    """Each mesh point's transitions and its fall probability sum to 1; and on a chain built
    by hand whose only point falls with probability f, the MFPT is (1 - f) / f steps."""
    chain = mk.markov_chain(sim, compass, 0.006, bins=9, resolution=2.0, max_points=30, probe=5,
                            progress=False)
    total = np.asarray(chain["Q"].sum(axis=1)).ravel() + chain["fall"]
    assert np.allclose(total, 1.0, atol=1e-12)
    from scipy import sparse
    one = mk.solve_chain({"Q": sparse.csr_matrix([[0.75]]), "fall": np.array([0.25])})
    assert one["mfpt"] == pytest.approx(3.0) and one["mfpt_lambda2"] == pytest.approx(4.0)


def test_bad_sigma_is_a_clear_error(capsys):
    for bad in (-1e-3, float("nan"), float("inf"), "0.1", True):
        with pytest.raises(InputError, match="sigma must be"):
            check_sigma(bad)
    with pytest.raises(SystemExit) as e:
        main(["mfpt", "--sigma", "nan"])
    assert e.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "pvpdw: error: argument --sigma: 'nan': every value must be finite"]
    assert main(["rough", "--sigma", "0.001", "--controller", "pid"]) == 2
    assert capsys.readouterr().err.strip() == ("pvpdw: error: unknown controller 'pid'; controllers are: "
                                               "none, stepcontrol, energy")


def test_rough_cli_prints_the_walk(capsys):
    """`pvpdw rough` walks the terrain of Monte Carlo run --run: the same steps as run_chunk."""
    status = main(["rough", "--preset", "compass-gait", "--sigma", "0.005", "--steps", "300", "--seed", "7",
                   "--run", "2", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert status == (1 if out["fell"] else 0)
    assert [s["dh"] for s in out["steps"]] == rough_terrain(300, 0.005, 7, run=2)[:len(out["steps"])]
    assert out["steps_before_fall"] == len(out["steps"])
