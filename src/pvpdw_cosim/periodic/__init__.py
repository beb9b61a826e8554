"""Periodic gaits of the PVPDW biped as CasADi boundary-value problems.

collocation   a step by direct collocation; the k-period gait as one square system
gait          guesses, the solve, descriptors and validity of a solution (PeriodicGait)
stability     step Jacobians by the implicit function theorem, Floquet multipliers
continuation  pseudo-arclength branches, located bifurcations, branch switching
simulation    an independent scipy simulation of the step map (guesses and checks)
compiled      C code generation of the collocation functions
commands      the `pvpdw periodic` and `pvpdw continue` subcommands
"""
from .collocation import PeriodicBVP, Scheme
from .gait import GaitNotFound, PeriodicGait, find_gait

__all__ = ["GaitNotFound", "PeriodicBVP", "PeriodicGait", "Scheme", "find_gait"]
