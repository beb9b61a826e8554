"""The fmpy harness: steady gaits, parameter sweeps, the paper's figures, an animation.

Every number here comes from the FMU through `pvpdw_cosim.simulate.Simulator`; Python only
groups the per-step records (period detection, cycle values) and draws the biped from the
FMU's outputs (`stick`).

    gait.py      steady-gait finder by simulation, period detection, cycle values
    sweep.py     parameter sweeps with state carry-over, JSON-lines output, resume, parallel
    stick.py     the biped's points from hip position and angles (for drawing only)
    figures.py   the paper's Figs. 4-9
    animate.py   a GIF of the biped walking
    commands.py  the `gait`, `sweep`, `figures` and `animate` subcommands
"""
