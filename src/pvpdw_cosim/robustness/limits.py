"""The single floor steps a gait survives: the interval around 0 and what lies beyond it.

A floor step dh is tolerated when the walker, started on the gait and landing the first heel
strike on dh (level ground after), does not fall within `n_steps` steps. From 0, scan out in
steps of `scan_step` to the first failure, bisect between it and the last tolerated value to
`resolution`; then keep scanning to `scan_to`: the tolerated set has gaps, and the tolerated
values beyond the edge are listed (at the scan's resolution: gaps or islands narrower than
`scan_step` can be missed).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

SURVIVE_STEPS = 50
SCAN_STEP = 1e-3      # m
SCAN_TO = 0.1         # m (the input dh's range is +-0.5 m)
RESOLUTION = 1e-8     # m: the edge to about 1e-6 of a mm-sized limit (a comparison with an
                      # independent computation to 1e-5 relative needs it; 10 more bisections than 1e-5 m)


def survives(sim, state: Sequence[float], params: Mapping[str, float], dh: float,
             n_steps: int = SURVIVE_STEPS) -> bool:
    """Does the walker take n_steps steps after landing its first strike on dh?"""
    r = sim.run_steps(n_steps, state=state, params=params, schedule=[dh, 0.0])
    return not r.fell and len(r.steps) == n_steps


def _edge(sim, state, params, sign: float, n_steps, scan_step, scan_to, resolution) -> dict:
    ok, k, beyond, fail = 0.0, 1, [], None
    while k * scan_step <= scan_to + 1e-15:
        dh = sign * k * scan_step
        good = survives(sim, state, params, dh, n_steps)
        if fail is None and not good:
            fail = k * scan_step
        elif fail is None:
            ok = k * scan_step
        elif good:
            beyond.append(round(k * scan_step, 12))
        k += 1
    if fail is None:
        return {"limit": None, "scanned_to": scan_to, "beyond": []}
    lo, hi = ok, fail
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if survives(sim, state, params, sign * mid, n_steps):
            lo = mid
        else:
            hi = mid
    return {"limit": lo, "first_failure": hi, "beyond": beyond, "scanned_to": scan_to}


def step_limits(sim, state: Sequence[float], params: Mapping[str, float], n_steps: int = SURVIVE_STEPS,
                scan_step: float = SCAN_STEP, scan_to: float = SCAN_TO,
                resolution: float = RESOLUTION) -> dict:
    """max_step_down and max_step_up (positive, m) from the post-impact `state` of a gait;
    None for a side where nothing up to scan_to fails. The tolerated steps beyond each edge
    that the scan found are in tolerated_beyond_down / _up (magnitudes)."""
    down = _edge(sim, state, params, -1.0, n_steps, scan_step, scan_to, resolution)
    up = _edge(sim, state, params, 1.0, n_steps, scan_step, scan_to, resolution)
    return {"max_step_down": down["limit"], "max_step_up": up["limit"],
            "tolerated_beyond_down": down["beyond"], "tolerated_beyond_up": up["beyond"],
            "survive_steps": n_steps, "scan_step": scan_step, "scan_to": scan_to, "resolution": resolution}
