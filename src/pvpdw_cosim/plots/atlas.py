"""Heat maps of an atlas (pvpdw_cosim.atlas): gait class, speed and SR over two parameters.

The class map has a discrete legend (1, 2, 4, 8, 16, another period, aperiodic, fall, not
computed); speed and SR have colour bars, and so has the Lyapunov exponent of the aperiodic
cells (red: chaos, blue: a slow transient), a fourth map when the store has any. Further grid
dimensions are fixed with `at`.
Curves are drawn over all three maps: the JSON files of `pvpdw curve` (curve.json: doubling,
fold and validity curves, pvpdw_cosim.plots.curves), or CSV files (a column for each of the
two parameters, optionally `curve` to split them into lines and `label` to name them).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import patheffects
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.patches import Patch

from pvpdw_cosim.atlas.row import Code
from pvpdw_cosim.errors import DataError, InputError
from pvpdw_cosim.plots import save, subplots
from pvpdw_cosim.plots.curves import draw_curves
from pvpdw_cosim.records import read_csv

OTHER = 3   # the legend's code for a period that is no power of two
# class code (atlas.row.Code, a period, OTHER) -> (label, colour): greens for the periods,
# browns, purple and greys for the rest, none of them near a colour of the curves and markers
# drawn over the map (plots.curves: red, orange, gold, blues, teal, black, greys, magenta)
CLASSES = [(int(Code.NO_GAIT), "no gait (at rest, dying out)", "#bdbdbd"),
           (int(Code.NOT_DONE), "not computed", "#ffffff"), (int(Code.FALL), "fall", "#5e3c99"),
           (int(Code.APERIODIC), "aperiodic", "#8c510a"),
           (1, "period 1", "#e5f5e0"), (2, "period 2", "#a1d99b"), (OTHER, "other period", "#dfc27d"),
           (4, "period 4", "#41ab5d"), (8, "period 8", "#006d2c"), (16, "period 16", "#00441b")]
_CODES = [c for c, _, _ in CLASSES]


def class_codes(period: np.ndarray) -> np.ndarray:
    """The period map as legend codes (a period that is no power of two -> OTHER)."""
    p = np.asarray(period).astype(int)
    power = (p > 0) & ((p & (p - 1)) == 0)
    return np.where((p > 0) & ~power, OTHER, p)


def axis_label(name: str) -> str:
    """'l_T [m]': a parameter with the unit of the model's variable table."""
    from pvpdw_cosim.model.variables import load
    unit = next((v.unit for v in load().model_parameters if v.name == name), None)
    return f"{name} [{unit}]" if unit and unit != "1" else name


def select(ds, x: str | None, y: str | None, at: Mapping[str, float] | None):
    """The 2-D slice (y, x) of the atlas: x default the carried axis, y the next grid axis;
    every other grid dimension fixed by `at` (InputError when one is missing or off-grid)."""
    names = list(ds.attrs.get("grid_parameters") or [d for d in ds["period"].dims])
    along = ds.attrs.get("along", names[0])
    x = x or along
    y = y or next(n for n in names if n != x)
    for n in (x, y):
        if n not in names:
            raise InputError(f"{n} is not a parameter of this atlas ({', '.join(names)})")
    if x == y:
        raise InputError(f"--x and --y are both {x}")
    at = dict(at or {})
    sel = {}
    for n, v in at.items():
        if n not in names:
            raise InputError(f"--at {n}: not a parameter of this atlas ({', '.join(names)})")
        if n in (x, y):
            raise InputError(f"--at {n}: {n} is plotted; fix only the other parameters")
        values = ds[n].values
        i = int(np.argmin(np.abs(values - v)))
        if not np.isclose(values[i], v, rtol=1e-9, atol=1e-12):
            shown = ", ".join(f"{w:g}" for w in values[:12]) + (" ..." if len(values) > 12 else "")
            raise InputError(f"--at {n}={v:g} is not on the grid; its values are {shown}")
        sel[n] = i
    missing = [n for n in names if n not in (x, y) and n not in sel]
    if missing:
        raise InputError(f"give --at {missing[0]}=VALUE (the atlas also maps {', '.join(missing)})")
    return ds.isel(sel).transpose(y, x, ...), x, y


def read_curves(paths: Sequence[str | Path], x: str, y: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(label, x, y) lines from CSV files with columns x and y (and `curve`, `label`)."""
    out = []
    for path in paths:
        try:
            cols = read_csv(path)
        except (OSError, IndexError, ValueError) as e:
            raise DataError(f"{path}: cannot read curves ({e})") from None
        if x not in cols or y not in cols:
            raise DataError(f"{path}: curves need columns {x} and {y}; it has {', '.join(cols)}")
        groups = cols.get("curve", np.zeros(len(cols[x])))
        labels = cols.get("label")
        for g in dict.fromkeys(groups.tolist()):
            m = groups == g
            if labels is not None:
                label = str(labels[m][0])
            else:
                label = Path(path).stem if len(set(groups.tolist())) == 1 else f"{Path(path).stem} {g}"
            out.append((label, np.asarray(cols[x][m], float), np.asarray(cols[y][m], float)))
    return out


def _edges(v: np.ndarray) -> np.ndarray:
    """Cell edges for pcolormesh from cell centres (monotone, either direction)."""
    v = np.asarray(v, float)
    mid = (v[:-1] + v[1:]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def plot_atlas(ds, x: str | None = None, y: str | None = None,
               at: Mapping[str, float] | None = None, curves: Sequence[str | Path] = ()):
    """The figure: class, speed and SR maps over (x, y), and the Lyapunov exponent's."""
    sl, x, y = select(ds, x, y, at)
    X, Y = _edges(sl[x].values), _edges(sl[y].values)
    lyap = sl["lyapunov"].values if "lyapunov" in sl.data_vars else np.array([np.nan])
    chaos = bool(np.isfinite(lyap).any())
    fig, axes = subplots(1, 4 if chaos else 3, figsize=(21 if chaos else 16, 4.8))
    fig.set_layout_engine("constrained")
    cmap = ListedColormap([c for _, _, c in CLASSES])
    codes = class_codes(sl["period"].values)
    index = np.searchsorted(_CODES, codes)
    norm = BoundaryNorm(np.arange(len(CLASSES) + 1) - 0.5, len(CLASSES))
    axes[0].pcolormesh(X, Y, index, cmap=cmap, norm=norm, shading="flat")
    present = [c for c in CLASSES if (codes == c[0]).any()]
    axes[0].legend(handles=[Patch(facecolor=col, edgecolor="0.6", label=lab) for _, lab, col in present],
                   loc="upper left", fontsize=8, framealpha=0.9)
    axes[0].set_title("gait class")
    walk = sl["period"].values >= 0
    for ax, var, title in ((axes[1], "speed", "speed [m/s]"), (axes[2], "SR", "specific resistance SR [-]")):
        data = np.where(walk, sl[var].values, np.nan)
        mesh = ax.pcolormesh(X, Y, np.ma.masked_invalid(data), cmap="viridis", shading="flat")
        ax.set_facecolor("#3b3b3b")   # falls (and cells not computed) show as the fall colour
        fig.colorbar(mesh, ax=ax, label=title)
        ax.set_title(title + " (dark: no gait)")
    if chaos:
        top = float(np.nanmax(np.abs(lyap))) or 1.0
        mesh = axes[3].pcolormesh(X, Y, np.ma.masked_invalid(lyap), cmap="RdBu_r", vmin=-top, vmax=top,
                                  shading="flat")
        axes[3].set_facecolor("#d9d9d9")
        fig.colorbar(mesh, ax=axes[3], label="largest Lyapunov exponent [1/step]")
        axes[3].set_title("aperiodic cells: > 0 chaos (grey: other classes)")
    json_files = [c for c in curves if str(c).endswith(".json")]
    lines = read_curves([c for c in curves if not str(c).endswith(".json")], x, y)
    styles = ["-", "--", ":", "-."]
    halo = [patheffects.withStroke(linewidth=3.2, foreground="black")]
    for ax in axes:
        for i, (label, cx, cy) in enumerate(lines):
            ax.plot(cx, cy, color="white", lw=1.6, ls=styles[i % len(styles)], label=label,
                    path_effects=halo)
        ax.set_xlabel(axis_label(x))
        ax.set_ylabel(axis_label(y))
        ax.set_xlim(X.min(), X.max())
        ax.set_ylim(Y.min(), Y.max())
        if json_files:   # `pvpdw curve` output: doubling, fold and validity curves
            draw_curves(ax, json_files, x, y, events=ax is axes[0])
    if lines or json_files:
        axes[2].legend(loc="upper right", fontsize=8)
    fixed = ", ".join(f"{k} = {v:g}" for k, v in (at or {}).items())
    fig.suptitle(f"gait atlas over {x} and {y}" + (f" at {fixed}" if fixed else ""))
    return fig


def atlas_figure(store: str | Path, out: str | Path = "atlas.png", x: str | None = None,
                 y: str | None = None, at: Mapping[str, float] | None = None,
                 curves: Sequence[str | Path] = ()) -> Path:
    """Draw the atlas in `store` and write it to `out` (PNG); return the path."""
    from pvpdw_cosim.atlas.store import load
    return save(plot_atlas(load(store), x, y, at, curves), out)
