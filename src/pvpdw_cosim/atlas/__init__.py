"""Gait atlases: maps of the steady gait over two or more parameters, computed on Dask.

grid      the grid axes, fixed parameters and settings (parsed and checked, plain data)
settle    early settling: the transient ends when the post-impact states repeat
row       one cell and one row as pure functions of (parameters, start state, settings)
cells     other cell kinds (Settings.cell): the basin cell, started from its grid point
store     the Zarr store (xarray layout, metadata check, verified rows, the write lock)
run       the plan (a chain of first cells seeds the rows), serial or Dask execution
worker    the Dask worker side: the FMU cache (keyed by its digest) and the tasks
bench     bench_atlas: where the time goes (serial vs 1 vs 2 workers, Dask's overhead)
"""
