"""Bifurcation curves in a parameter plane: the PNG of one curve, and curves over an atlas.

Both read the curve's JSON (periodic.curves.Curve.to_dict, the file `pvpdw curve --out`
writes), so an atlas figure can draw curves computed elsewhere. A doubling or fold curve is
solid where the gait's other multipliers lie inside the unit circle (there it is the edge
of the gait's stable region) and dashed where they do not.
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes

from pvpdw_cosim.errors import DataError
from pvpdw_cosim.plots import save, subplots

# marker and colour of each event type (start and end are drawn as small dots)
EVENT_STYLE = {"turning_point": ("^", "0.2"), "invalid": ("x", "black"), "fold-flip": ("s", "magenta"),
               "R1": ("D", "magenta"), "R2": ("D", "purple"), "flip-NS": ("*", "magenta"),
               "fold-NS": ("*", "magenta"), "PD": ("o", "red"), "fold": ("s", "black"),
               "NS": ("*", "magenta")}
EVENT_NAMES = {"turning_point": "turning point", "invalid": "gait stops being physical",
               "R2": "1:2 resonance", "R1": "1:1 resonance", "fold-flip": "fold-flip",
               "flip-NS": "flip-Neimark-Sacker", "fold-NS": "fold-Neimark-Sacker",
               "PD": "meets a doubling", "fold": "meets a fold", "NS": "Neimark-Sacker"}
KIND_COLORS = {("pd", 1): "red", ("pd", 2): "darkorange", ("pd", 4): "gold", ("fold", 1): "black",
               ("fold", 2): "dimgray", ("validity", 1): "royalblue", ("validity", 2): "navy",
               ("validity", 4): "teal"}
REQUIRED = ("kind", "params", "period", "points", "events")


def load_curve(source: str | Path | Mapping) -> dict:
    """A curve's JSON as a dict (a path, or the dict itself); DataError names a bad file."""
    if isinstance(source, Mapping):
        data, name = dict(source), "curve"
    else:
        name = str(source)
        try:
            data = json.loads(Path(source).read_text())
        except OSError as e:
            raise DataError(f"{name}: cannot read the curve file ({e.strerror or e})") from None
        except json.JSONDecodeError as e:
            raise DataError(f"{name}: not a curve JSON file ({e.msg}, line {e.lineno})") from None
    missing = [k for k in REQUIRED if not isinstance(data, dict) or k not in data]
    if missing:
        raise DataError(f"{name}: not a curve file of `pvpdw curve` (no {', '.join(missing)})")
    return data


def label(data: Mapping) -> str:
    """A legend label: 'PD 1->2', 'fold (1-period)', 'strike_rate = 0 (2-period)'."""
    k, kind = int(data["period"]), data["kind"]
    if kind == "pd":
        return f"PD {k}\u2192{2 * k}"
    if kind == "fold":
        return f"fold ({k}-period)"
    margin = (data.get("margin") or {}).get("name", "margin")
    return f"{margin} = 0 ({k}-period)"


def _runs(mask: np.ndarray) -> list[tuple[int, int, bool]]:
    """Maximal index runs [i, j] of equal mask values, each sharing its end with the next."""
    out, start = [], 0
    for i in range(1, len(mask) + 1):
        if i == len(mask) or mask[i] != mask[start]:
            out.append((start, min(i, len(mask) - 1), bool(mask[start])))
            start = i
    return out


def draw_curves(ax: Axes, files: Sequence[str | Path | Mapping], x_name: str, y_name: str, *,
                events: bool = True, color: str | None = None) -> list:
    """Draw curve JSON files on `ax` with x_name on x and y_name on y (e.g. over an atlas
    heat map of the same plane); returns the legend handles, one per curve.

    Each file's two parameters must be x_name and y_name (in either order): DataError
    otherwise. Events other than start and end are marked (each type labelled once, so
    that ax.legend() explains them).
    """
    handles, labelled = [], set()
    for src in files:
        data = load_curve(src)
        if set(data["params"]) != {x_name, y_name}:
            raise DataError(f"{src if not isinstance(src, Mapping) else 'curve'}: the curve is in "
                            f"({', '.join(data['params'])}), the axes are ({x_name}, {y_name})")
        pts = data["points"]
        if not pts:
            continue
        x = np.array([p[x_name] for p in pts], float)
        y = np.array([p[y_name] for p in pts], float)
        c = color or KIND_COLORS.get((data["kind"], int(data["period"])), "gray")
        solid = (np.ones(len(pts), bool) if data["kind"] == "validity"
                 else np.array([bool(p.get("others_inside", True)) for p in pts]))
        first = None
        for i, j, s in _runs(solid):
            (line,) = ax.plot(x[i:j + 1], y[i:j + 1], color=c, lw=1.8, ls="-" if s else "--")
            if first is None:
                first = line
        first.set_label(label(data))
        handles.append(first)
        if events:
            for ev in data["events"]:
                if ev["type"] in ("start", "end"):
                    continue
                marker, ec = EVENT_STYLE.get(ev["type"], ("+", "gray"))
                name = None if ev["type"] in labelled else EVENT_NAMES.get(ev["type"], ev["type"])
                labelled.add(ev["type"])
                ax.plot(ev[x_name], ev[y_name], marker, color=ec, mfc="none", ms=8, mew=1.5, label=name)
    return handles


def _axis_label(name: str) -> str:
    from pvpdw_cosim.params import variable
    unit = variable(name).unit
    return f"{name} [{unit}]" if unit else name


def curve_figure(source: str | Path | Mapping, path: str | Path) -> Path:
    """PNG of one curve: the curve in its plane with its events, and the moduli of the
    multipliers along it (the critical one must stay at 1)."""
    data = load_curve(source)
    n1, n2 = data["params"]
    fig, (ax, bx) = subplots(1, 2, figsize=(11, 4.6))
    draw_curves(ax, [data], n1, n2)
    start = next((e for e in data["events"] if e["type"] == "start"), None)
    if start is not None:
        ax.plot(start[n1], start[n2], "o", color="green", ms=5, label="start")
    ax.set_xlabel(_axis_label(n1))
    ax.set_ylabel(_axis_label(n2))
    fixed = ", ".join(f"{k}={v:g}" for k, v in (data.get("fixed") or {}).items())
    ax.set_title(f"{label(data)} in ({n1}, {n2})" + (f", {fixed}" if fixed else ""), fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    pts = data["points"]
    y2 = np.array([p[n2] for p in pts], float)
    mods = [np.abs([complex(*m) for m in p["multipliers"]]) for p in pts]
    for i in range(max((len(m) for m in mods), default=0)):
        bx.plot(y2, [m[i] if i < len(m) else np.nan for m in mods], ".", ms=3, color=f"C{i}",
                label=f"|mu_{i + 1}|")
    bx.axhline(1.0, color="0.4", lw=0.8)
    bx.set_yscale("log")
    bx.set_xlabel(_axis_label(n2))
    bx.set_ylabel("multiplier modulus")
    bx.set_title("multipliers along the curve (largest first)", fontsize=10)
    bx.legend(fontsize=8, loc="best")
    bx.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, path, dpi=120)
