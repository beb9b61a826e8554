"""Cycle descriptors of a k-step gait (model/CONVENTIONS.md): over the k steps of one period,
speed = total travel / total time, SR = total absolute input work / (M g total travel)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from pvpdw_cosim.params import total_mass

KEYS = ("cycle_steps", "cycle_T", "cycle_dX", "cycle_v", "cycle_dE", "cycle_abs_work", "cycle_SR")


def cycle_values(steps: Sequence[Mapping], p: Mapping[str, float]) -> dict[str, float | int | None]:
    """Cycle values of `steps` (per-step records with T, dX, dE, abs_work) for parameters p
    (a mapping with m, m_T, g); all None for no steps."""
    if not steps:
        return {k: (0 if k == "cycle_steps" else None) for k in KEYS}
    T = sum(float(s["T"]) for s in steps)
    dX = sum(float(s["dX"]) for s in steps)
    work = sum(float(s["abs_work"]) for s in steps)
    return {"cycle_steps": len(steps), "cycle_T": T, "cycle_dX": dX, "cycle_v": dX / T,
            "cycle_dE": sum(float(s["dE"]) for s in steps), "cycle_abs_work": work,
            "cycle_SR": work / (total_mass(p) * float(p["g"]) * dX)}
