"""Robustness of gaits to uneven ground (issue 19): floor steps dh at heel strikes.

gsn      Hobbelen & Wisse's gait sensitivity norm of a stable (k-period) gait, from the
         collocation's linearized step map and from the FMU by central differences
limits   the largest single floor step down and up a gait survives, and the tolerated steps
         beyond the first failure
terrain  rough terrain: one floor step per heel strike from a seeded generator
basin    basins of attraction on the post-impact section, on the atlas's engine
walker   a walker on rough terrain (open loop, step-to-step law, energy tracking) and its
         step map; CONTROLLERS, the one list of the commands' controllers
closed_loop  the biped with a controller FMU under the package's master, behind the
         Simulator's run interface (gsn, limits, basin cells and walks measure it unchanged)
mfpt     mean first-passage time by seeded Monte Carlo runs (Dask or this process)
markov   mean first-passage time from a Markov chain on a mesh of the step map
"""
from .gsn import fmu_gsn, linear_gsn, stable_gait
from .limits import step_limits
from .terrain import rough_terrain, walk_rough

__all__ = ["fmu_gsn", "linear_gsn", "rough_terrain", "stable_gait", "step_limits", "walk_rough"]
