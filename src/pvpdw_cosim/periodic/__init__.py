"""Periodic gaits of the PVPDW biped as CasADi boundary-value problems.

collocation      a step by direct collocation; the k-period gait as one square system
gait             a solved gait (PeriodicGait): descriptors, multipliers, validity; the solve
                 from a simulated guess (solve_from_simulation)
stability        step Jacobians by the implicit function theorem, Floquet multipliers
arclength        the pseudo-arclength corrector, tangent and weighted inner product
continuation     pseudo-arclength branches, located bifurcations, branch switching, and
                 solve_periodic_gait (every route to a k-period gait at given parameters)
curves           doubling, fold and validity curves in two parameters: the start, tracing,
                 events, files
curve_system     their augmented collocation system (bordered variational form), CasADi data
model_functions  numeric access to model/biped.py's CasADi functions
scipy_map        an independent scipy simulation of the step map (guesses and checks)
compiled         C code generation of the collocation functions
output           the files of a continuation run
"""
from pvpdw_cosim.errors import GaitNotFound

from .collocation import PeriodicBVP, Scheme
from .continuation import analyse, solve_periodic_gait
from .gait import PeriodicGait

__all__ = ["GaitNotFound", "PeriodicBVP", "PeriodicGait", "Scheme", "analyse",
           "solve_periodic_gait"]
