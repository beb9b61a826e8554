"""The early-return figure (pvpdw_cosim.systems.early_return): error against H, both modes."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pvpdw_cosim.plots import save, subplots

TITLES = {"t_impact": "heel-strike times", "dphi": "dphi sequence"}
MODES = {"on": ("o-", "C0", "early return (FMI 3.0)"), "off": ("s--", "C3", "no early return")}
FLOOR = 1e-16   # an error of exactly 0 drawn here (log axes)


def early_return_figure(res: dict, path: str | Path) -> Path:
    """|two-FMU - one-FMU closed loop| (max over the steps) against H, log-log, for the
    heel-strike times and dphi, with early return on and off."""
    fig, axes = subplots(1, 2, figsize=(10, 4.2))
    h = np.array(res["h"])
    for ax, q in zip(axes, TITLES, strict=False):
        for mode, (style, color, label) in MODES.items():
            err = np.maximum(np.array(res["errors"][mode][q], float), FLOOR)
            ax.loglog(h, err, style, color=color, ms=5, label=label)
        ax.axhline(1e-9, color="0.6", lw=0.8, ls=":", label="1e-9 (the agreement asked for)")
        ax.set_xlabel("communication step H [s]")
        ax.set_title(f"error in the {TITLES[q]} (max over {res['n_steps']} steps)", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("|two-FMU - one-FMU closed loop|")
    axes[1].legend(fontsize=8, loc="center right")
    fig.suptitle(f"stabilized system (biped FMI 3.0 + step controller FMI 2.0, {res['ordering']}), "
                 f"started {res['perturb']:g} off the gait", fontsize=11)
    fig.tight_layout()
    return save(fig, path)
