"""What FMI 3.0 early return buys the two-FMU stabilized system (issue 18).

The system: the FMI 3.0 biped (it returns from fmi3DoStep at each heel strike) and the
FMI 2.0 step-to-step controller, run by the package's master with early return on and off,
for a range of communication steps H. The reference: the one-FMU closed loop, the FMI 2.0
biped alone (pvpdw_cosim.simulate) with the controller's law (model/controllers.py, through
CasADi in this process) applied at each heel strike, from the same start state. The law's
first value is that of the start state, held from t = 0, as the master's first
communication step gives it (see Master.run).

Compared: the heel-strike times (max over the steps) and the dphi sequence (max over the
steps); both independent of H on the reference's side (its communication steps follow the
gait, and the FMU's solver reads them off its dense output).
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from pvpdw_cosim.params import STATES
from pvpdw_cosim.records import replacing
from pvpdw_cosim.systems.catalog import make_system
from pvpdw_cosim.systems.master import Master, perturbed
from pvpdw_cosim.systems.ssp import System
from pvpdw_cosim.systems.stepcontrol import step_law

__all__ = ["closed_loop", "early_return_study", "run_part", "step_law", "tolerance_effect"]

HS = (0.1, 0.03, 0.01, 3e-3, 1e-3)   # from the longest down, so a small study is a quick one
N_STEPS, PERTURB = 20, 1e-3
SECTION_PLUS = ("theta1_plus", "dtheta1_plus", "dtheta2_plus")
TOLS = (1e-8, 1e-12)   # besides the FMU's default, 1e-10
RESULT, FIGURE = "early_return.json", "systems_early_return.png"
Tally = Callable[[int], None]


def closed_loop(system: System, n_steps: int, perturb: float | None = None,
                tally: Tally | None = None) -> list[dict]:
    """The one-FMU closed loop of the stabilized `system`: records per heel strike, with
    the dphi held over the step that the heel strike ends (stepcontrol.step_law of the
    controller component's parameter values)."""
    from pvpdw_cosim.simulate import Simulator
    biped = system.component("biped")
    law = step_law(system.component("stepcontrol").parameters)
    params = {k: v for k, v in biped.parameters.items() if k not in STATES}
    state = [float(biped.parameters[n]) for n in STATES]
    if perturb:
        state = perturbed(state, perturb)
    held = [law([state[0], state[2], state[3]])]   # the start state's (theta1, dtheta1, dtheta2)
    with Simulator() as sim:   # the FMI 2.0 biped
        def schedule(k: int) -> dict[str, float]:
            if k > 0:
                held.append(law(sim.get(SECTION_PLUS)))
            return {"dphi": held[k]}
        run = sim.run_steps(n_steps, state=state, params=params, schedule=schedule)
    if tally is not None:
        tally(len(run.steps))
    if run.fell or len(run.steps) < n_steps:
        raise RuntimeError(f"the one-FMU closed loop ended after {len(run.steps)} steps: {run.reason}")
    return [{**s, "dphi": d} for s, d in zip(run.steps, held, strict=False)]


def _max_diff(run_steps: list[dict], ref: list[dict], key: str, n: int) -> float:
    if len(run_steps) < n:
        return math.inf
    return float(np.max(np.abs(np.array([s[key] for s in run_steps[:n]])
                               - np.array([s[key] for s in ref[:n]]))))


def early_return_study(hs: Sequence[float] = HS, n_steps: int = N_STEPS, perturb: float = PERTURB,
                       overrides: Mapping[str, object] | None = None, ordering: str = "jacobi",
                       tally: Tally | None = None, system: System | None = None) -> dict:
    """Errors of the two-FMU stabilized system (made for `overrides` unless given) against
    the one-FMU closed loop, per H, with early return on and off."""
    if system is None:
        system, _ = make_system("stabilized", overrides, fmi_version=3)
    ref = closed_loop(system, n_steps, perturb, tally)
    errors = {mode: {"t_impact": [], "dphi": []} for mode in ("on", "off")}
    seconds = {mode: [] for mode in errors}
    for mode in errors:
        with Master(system, ordering, early_return=mode == "on") as m:
            for h in hs:
                t0 = time.perf_counter()
                run = m.run(h, steps=n_steps, perturb=perturb)
                seconds[mode].append(round(time.perf_counter() - t0, 2))
                if tally is not None:
                    tally(len(run.steps))
                for q in errors[mode]:
                    errors[mode][q].append(_max_diff(run.steps, ref, q, n_steps))
    return {"h": list(map(float, hs)), "n_steps": n_steps, "perturb": perturb, "ordering": ordering,
            "params": dict(overrides or {}), "errors": errors, "seconds": seconds,
            "reference": {"t_impact": [s["t_impact"] for s in ref], "dphi": [s["dphi"] for s in ref]}}


def tolerance_effect(system: System, h: float = HS[0], tols: Sequence[float] = TOLS,
                     n_steps: int = N_STEPS, perturb: float = PERTURB,
                     tally: Tally | None = None) -> list[dict]:
    """With early return, the error against the one-FMU closed loop at one H for other
    solver tolerances of the biped (both FMUs): what is left of the error is the solver's."""
    out = []
    bound = system.component("biped").parameters
    default = bound.get("tol")
    for tol in tols:
        bound["tol"] = float(tol)
        ref = closed_loop(system, n_steps, perturb, tally)
        with Master(system, early_return=True) as m:
            run = m.run(h, steps=n_steps, perturb=perturb)
        if tally is not None:
            tally(len(run.steps))
        out.append({"tol": float(tol), "h": h, **{q: _max_diff(run.steps, ref, q, n_steps)
                                                  for q in ("t_impact", "dphi")}})
    if default is None:
        del bound["tol"]
    else:
        bound["tol"] = default
    return out


def run_part(out_dir: str | Path, points: int | None = None, progress: bool = True) -> dict:
    """The early-return part of the systems study: RESULT and FIGURE in out_dir, at the
    first `points` values of HS (all five by default)."""
    import os

    from pvpdw_cosim.errors import InputError
    from pvpdw_cosim.plots.early_return import early_return_figure
    from pvpdw_cosim.progress import Progress
    n = len(HS) if points is None else points
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"points must be a whole number >= 1, got {points!r}")
    hs = HS[:n]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bar = Progress(["early return"], [N_STEPS * (1 + 2 * len(hs) + 2 * len(TOLS))], enabled=progress,
                   unit="step")
    done = [0]

    def tally(k: int) -> None:
        done[0] += k
        bar.update(0, done[0], "running")
    start = time.perf_counter()
    try:
        system, _ = make_system("stabilized", fmi_version=3)
        res = early_return_study(hs, tally=tally, system=system)
        res["tolerance"] = tolerance_effect(system, tally=tally)
        bar.finish(0, "done")
    finally:
        bar.close()
    res["machine"] = {"cpus": os.cpu_count(), "load_average_at_start": list(os.getloadavg())}
    res["seconds_total"] = round(time.perf_counter() - start, 1)
    with replacing(out_dir / RESULT) as tmp:
        tmp.write_text(json.dumps(res, indent=1))
    res["figure"] = str(early_return_figure(res, out_dir / FIGURE))
    return res
