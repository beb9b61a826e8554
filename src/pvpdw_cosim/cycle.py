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


MIN_ALPHA = 1e-3        # rad: half inter-leg angle below which the biped is at rest, not walking
MIN_BALANCE = -0.01     # restored minus lost energy over a window, relative to the loss


def smallest_step(steps: Sequence[Mapping]) -> float:
    """The smallest half inter-leg angle (alpha or alpha_prev) of the steps, in rad."""
    return min(min(float(s["alpha"]), float(s["alpha_prev"])) for s in steps)


def at_rest(steps: Sequence[Mapping]) -> bool:
    """The steps have shrunk below MIN_ALPHA: the biped is at rest, and waiting longer will
    not give it a period."""
    return bool(steps) and smallest_step(steps) < MIN_ALPHA


def not_a_gait(steps: Sequence[Mapping], settled: bool) -> str | None:
    """Why the steps are no gait, or None. Steps shorter than MIN_ALPHA (about 2 mm) are the
    biped coming to rest; and a motion that has not settled, whose steps shrink one after the
    other while the heel strikes take more energy than the control restores (by more than
    1 %), is a walk dying out. Both happen without energy input (phi = 0), where the paper's
    gaits do not exist."""
    if not steps:
        return None
    if at_rest(steps):
        return (f"no gait: the steps have shrunk to alpha = {smallest_step(steps):.3g} rad (below {MIN_ALPHA:g} rad): "
                "the biped is at rest, not walking")
    lost = sum(float(s["E_loss"]) for s in steps)
    restored = sum(float(s["dE"]) for s in steps)
    alphas = [float(s["alpha"]) for s in steps]
    shrinking = len(alphas) > 2 and all(b < a for a, b in zip(alphas, alphas[1:]))
    if not settled and shrinking and lost > 0 and (restored - lost) / lost < MIN_BALANCE:
        return (f"no gait: the walk is dying out (the control restores {100 * restored / lost:.1f} % "
                "of the energy the heel strikes take)")
    return None
