"""Basin maps (robustness.basin) side by side: the attractor class over two section coordinates.

Each store is one panel, coloured by the atlas's class legend (plots.atlas.CLASSES), with the
gait its cells should reach marked (a cross at the store's section point) and that gait's
basin fraction in the title.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.patches import Patch

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.plots import save, subplots
from pvpdw_cosim.plots.atlas import _CODES, CLASSES, _edges, class_codes, select

UNITS = {"alpha": "rad", "dtheta1": "rad/s", "dtheta2": "rad/s"}


def _title(ds) -> str:
    cell = ds.attrs["grid"]["settings"]["cell"]
    loop = "step-to-step controller" if cell.get("controller") else "open loop"
    att = ds["attractor"].values
    computed = att != -2
    share = float((att == cell["period"]).sum() / max(computed.sum(), 1))
    return f"{loop}: period-{cell['period']} basin {share:.3f} of the cells"


def plot_basins(datasets: Sequence, x: str | None = None, y: str | None = None,
                at: Mapping[str, float] | None = None):
    """The figure: one class map per basin dataset (atlas.store.load), side by side."""
    if not datasets:
        raise InputError("basin-plot needs at least one basin store")
    fig, axes = subplots(1, len(datasets), figsize=(6.2 * len(datasets), 5.0), squeeze=False)
    fig.set_layout_engine("constrained")
    cmap = ListedColormap([c for _, _, c in CLASSES])
    norm = BoundaryNorm(np.arange(len(CLASSES) + 1) - 0.5, len(CLASSES))
    present: dict[int, tuple[str, str]] = {}
    for ax, ds in zip(axes[0], datasets, strict=True):
        if "attractor" not in ds:
            raise InputError("not a basin store (no attractor variable): draw atlases with atlas-plot")
        sl, xn, yn = select(ds, x, y, at)
        codes = class_codes(sl["attractor"].values)
        X, Y = _edges(sl[xn].values), _edges(sl[yn].values)
        ax.pcolormesh(X, Y, np.searchsorted(_CODES, codes), cmap=cmap, norm=norm, shading="flat")
        present |= {c: (lab, col) for c, lab, col in CLASSES if (codes == c).any()}
        point = ds.attrs["grid"]["settings"]["cell"]["section"]
        ax.plot([point[xn]], [point[yn]], marker="x", color="black", ms=10, mew=2,
                label="the gait the cells should reach")
        ax.set_xlabel(f"{xn} [{UNITS[xn]}]")
        ax.set_ylabel(f"{yn} [{UNITS[yn]}]")
        ax.set_title(_title(ds), fontsize=10)
        ax.legend(loc="lower right", fontsize=8)
    handles = [Patch(facecolor=col, edgecolor="0.6", label=lab) for _, (lab, col) in sorted(present.items())]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8)
    fixed = ", ".join(f"{k} = {v:g}" for k, v in (at or {}).items())
    fig.suptitle("basins of attraction on the post-impact section" + (f" at {fixed}" if fixed else ""))
    return fig


def basin_figure(stores: Sequence[str | Path], out: str | Path = "basin.png", x: str | None = None,
                 y: str | None = None, at: Mapping[str, float] | None = None) -> Path:
    """Draw the basin stores side by side into `out` (PNG); return the path."""
    from pvpdw_cosim.atlas.store import load
    return save(plot_basins([load(s) for s in stores], x, y, at), out)
