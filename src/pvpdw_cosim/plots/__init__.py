"""Every figure of the package, drawn on matplotlib's object-oriented API.

One backend choice for all of them: figures are `matplotlib.figure.Figure` objects with an
Agg canvas (`new_figure`), never pyplot, so importing a plot module selects no GUI backend,
changes no global state and works on a machine without a display.

    run.py          time series of one run (`pvpdw demo`)
    stick.py        the biped's points from hip position and angles (drawing only)
    paper.py        the paper's Figs. 4-9 (runs the sweeps it needs)
    animate.py      a GIF of the biped walking
    bifurcation.py  branches of periodic gaits over a simulation sweep
    curves.py       bifurcation curves in a parameter plane (and over an atlas)
    basin.py        basins of attraction on the post-impact section, side by side
"""
from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def new_figure(**kw) -> Figure:
    """A Figure on an Agg canvas (keyword arguments as for Figure: figsize, dpi, ...)."""
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def subplots(*args, figsize=None, dpi=None, **kw):
    """(fig, axes) like pyplot.subplots, on a figure of `new_figure`."""
    fig = new_figure(figsize=figsize, dpi=dpi)
    return fig, fig.subplots(*args, **kw)


def save(fig: Figure, path: str | Path, dpi: float = 110) -> Path:
    """Write the figure (format from the suffix) and return its path."""
    from pvpdw_cosim.records import replacing
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:   # a second run writing the same figure never mixes with this one
        fig.savefig(tmp, dpi=dpi)
    return path
