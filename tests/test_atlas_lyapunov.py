"""The atlas's `lyapunov` variable: the largest Lyapunov exponent of each aperiodic cell.

A tiny map along l_T at R = 0.3 m: l_T = 0.30 (the 2-period gait) carried to l_T = 0.3505,
past the cascade's accumulation near 0.3474 (docs/robustness-of-gaits.md), where the walk is
aperiodic. The stored exponent is checked against `largest_exponent` run on its own from the
cell's end state, and a store made without the variable still reads and resumes.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from pvpdw_cosim.atlas.grid import Settings, parse_grid
from pvpdw_cosim.atlas.row import LYAPUNOV_ALIGN
from pvpdw_cosim.atlas.run import run_atlas
from pvpdw_cosim.atlas.store import SUMMARY, load, read_meta
from pvpdw_cosim.errors import DataError
from pvpdw_cosim.params import robot

GRIDS = ["l_T=0.30,0.3505", "R=0.3,0.3001"]
STEPS = 40


def _map(out, fmu_path, steps, **kw):
    grid = parse_grid(GRIDS, settings=Settings(lyapunov_steps=steps))
    run_atlas(grid, out, serial=True, progress=False, report=lambda s: None, fmu_path=fmu_path, **kw)
    return out


@pytest.fixture(scope="module")
def store(tmp_path_factory, fmu_path):
    return _map(tmp_path_factory.mktemp("lyap") / "map", fmu_path, STEPS)


def test_aperiodic_cells_past_the_accumulation_are_chaotic_periodic_ones_nan(store):
    ds = load(store)
    period, lyap = ds["period"].values, ds["lyapunov"].values   # (l_T, R)
    assert period[0].tolist() == [2, 2]          # l_T = 0.30: the 2-period gait
    assert np.isnan(lyap[0]).all()
    assert period[1].tolist() == [0, 0]          # l_T = 0.3505: aperiodic
    assert (lyap[1] > 0).all()
    summary = json.loads((store / SUMMARY).read_text())["classes"]
    assert summary["aperiodic"] | {"steps_per_cell": None} == {
        "cells": 2, "fraction": 0.5, "steps_per_cell": None, "chaotic": 2, "transient": 0}
    assert "chaotic" not in summary["period 2"]


def test_stored_exponent_is_largest_exponent_from_the_cell_end_state(store):
    from pvpdw_cosim.robustness.lyapunov import largest_exponent
    from pvpdw_cosim.simulate import Simulator
    ds = load(store)
    cell = ds.isel(l_T=1, R=0)
    params = robot({"l_T": float(cell["l_T"]), "R": float(cell["R"])})
    with Simulator() as sim:
        alone = largest_exponent(params, state=tuple(cell["state"].values), steps=STEPS, discard=0,
                                 align=LYAPUNOV_ALIGN, sim=sim)
    assert alone.steps == STEPS
    assert alone.exponent == pytest.approx(float(cell["lyapunov"]), rel=1e-9, abs=0)


def test_a_store_without_the_variable_reads_and_resumes(tmp_path, fmu_path):
    out = _map(tmp_path / "off", fmu_path, 0, max_rows=1)
    # the settings as a store made before the variable existed holds them
    assert "lyapunov_steps" not in read_meta(out)["grid"]["settings"]
    with pytest.raises(DataError, match=r"settings\.lyapunov_steps: null there, 60 here"):
        run_atlas(parse_grid(GRIDS, settings=Settings(lyapunov_steps=60)), out, resume=True, serial=True,
                  progress=False, report=lambda s: None, fmu_path=fmu_path)
    _map(out, fmu_path, 0, resume=True)
    ds = load(out)
    assert "lyapunov" not in ds.data_vars
    assert ds["period"].values.T.tolist() == [[2, 0], [2, 0]]
    assert "chaotic" not in json.loads((out / SUMMARY).read_text())["classes"]["aperiodic"]


def test_cli_option_default_and_bad_value(capsys):
    from pvpdw_cosim.cli import atlas as cli
    from pvpdw_cosim.cli import main
    assert Settings().lyapunov_steps == cli.LYAPUNOV_STEPS
    with pytest.raises(SystemExit) as e:
        main(["atlas", *(w for g in GRIDS for w in ("--grid", g)), "--out", "x", "--lyapunov-steps", "-1"])
    assert e.value.code == 2
    assert "--lyapunov-steps: must be >= 0, got -1" in capsys.readouterr().err


def test_atlas_plot_draws_the_exponent_of_the_aperiodic_cells(store):
    from pvpdw_cosim.plots.atlas import plot_atlas
    ds = load(store)
    fig = plot_atlas(ds)
    panel = next(ax for ax in fig.axes if ax.get_title().startswith("aperiodic cells"))
    drawn = panel.collections[0].get_array()          # (R, l_T), NaN masked
    assert drawn.mask.tolist() == np.isnan(ds["lyapunov"].values.T).tolist()
    assert np.array_equal(drawn.compressed(), ds["lyapunov"].values.T[~drawn.mask])
    ds_off = ds.drop_vars("lyapunov")
    assert not any(ax.get_title().startswith("aperiodic cells") for ax in plot_atlas(ds_off).axes)


def test_a_basin_grid_keeps_the_exponent_setting():
    from pvpdw_cosim.robustness.basin import Reference, basin_grid
    ref = Reference(1, {"alpha": 0.2, "dtheta1": -1.0, "dtheta2": -0.5}, None)
    for steps in (0, 25):
        grid, _ = basin_grid(["alpha=0.18,0.2", "dtheta1=-1.1,-1.0"], ref=ref,
                             settings=Settings(lyapunov_steps=steps))
        assert grid.settings.lyapunov_steps == steps
