"""Plots of a simulated run (time series from `Simulator.run(series_dt=...)`)."""
from __future__ import annotations

from pathlib import Path

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.plots import save, subplots
from pvpdw_cosim.simulate import Run


def plot_run(run: Run, path: str | Path, title: str = "") -> Path:
    """Angles, angular velocities and mechanical energy against time, heel strikes marked."""
    if run.series is None:
        raise InputError("the run has no time series; simulate with series_dt")
    s = run.series
    t = s["time"]
    fig, axes = subplots(3, 1, figsize=(9, 8), sharex=True)
    for name, label in (("theta1", r"$\theta_1$ stance"), ("theta2", r"$\theta_2$ swing"),
                        ("theta3", r"$\theta_3$ torso")):
        axes[0].plot(t, s[name], label=label)
    axes[0].set_ylabel("angle [rad]")
    for name, label in (("dtheta1", r"$\dot\theta_1$"), ("dtheta2", r"$\dot\theta_2$")):
        axes[1].plot(t, s[name], label=label)
    axes[1].set_ylabel("angular velocity [rad/s]")
    axes[2].plot(t, s["E"], color="k", label="E")
    axes[2].set_ylabel("mechanical energy [J]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        for step in run.steps:
            ax.axvline(step["t_impact"], color="0.85", lw=0.8, zorder=0)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title(title or "PVPDW biped")
    fig.tight_layout()
    return save(fig, path, dpi=110)
