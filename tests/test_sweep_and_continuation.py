"""The two ways of finding gaits agree: a simulation sweep (FMU) and the continuation (BVP)."""
from __future__ import annotations

import numpy as np

from pvpdw_cosim.periodic.gait import solve_from_simulation
from pvpdw_cosim.plots.bifurcation import read_sweep
from pvpdw_cosim.steady.sweep import SweepSpec, paths, run_sweep


def test_sweep_file_overlays_and_matches_the_collocation_gaits(tmp_path, sim):
    """A short l_T sweep below the first doubling settles on 1-period gaits; the diagram reader
    takes its every recorded alpha, and each equals the collocation solution at that l_T."""
    spec = SweepSpec(param="l_T", start=0.10, stop=0.14, step=0.02, transient=150, record=4)
    records = run_sweep(spec, tmp_path, sim=sim)
    assert [r["period"] for r in records] == [1, 1, 1]
    meta, data = paths(tmp_path, spec)
    for path in (meta, data):
        x, alpha = read_sweep(path)
        assert len(x) == 3 * 4
        assert np.allclose(x, np.repeat([0.10, 0.12, 0.14], 4))
    for r in records:   # the sweep's last post-impact state seeds the BVP's guess
        gait = solve_from_simulation(1, {"l_T": r["value"]}, x_start=tuple(r["steps"]["state_plus"][-1]))
        assert gait.stable
        assert np.allclose(r["steps"]["alpha"], gait.steps[0]["alpha"], atol=1e-7)
