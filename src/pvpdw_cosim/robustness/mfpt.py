"""Mean first-passage time (MFPT) on rough terrain, by Monte Carlo (Byl & Tedrake 2009).

The terrain is i.i.d. normal: every heel strike lands on a floor step dh ~ N(0, sigma^2).
The first-passage time of a run is the number of heel strikes it takes, from the gait's
post-impact state, before it falls; the MFPT is its mean. Each run is capped at `max_steps`
strikes: a run that reaches the cap is censored, it counts with max_steps (so with censored
runs the mean is a lower bound, and the result says so).

Runs are computed in chunks on Dask (a LocalCluster by default, or a scheduler by address, as
the atlas: `atlas.run`'s client helpers, and its workers' FMU cache) or in this process
(`serial`); run i walks `terrain.rough_terrain(max_steps, sigma, seed, run=i)`, so the result
depends only on the seed and the number of runs. The 95 % interval is the normal one of the
mean, mean +- 1.96 s / sqrt(n).
"""
from __future__ import annotations

import contextlib
import math
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.progress import Progress

from .terrain import check_sigma, rough_terrain
from .walker import Walker, steps_before_fall

RUNS = 200
MAX_STEPS = 10_000
CHUNK = 10          # runs per Dask task
WAIT_S = 1.0        # seconds between looks for finished tasks
Z95 = 1.959963984540054


def run_chunk(sim, walker: Walker, sigma: float, seed: int, runs: Sequence[int], max_steps: int) -> list[int]:
    """First-passage times of the given runs; -1 for a censored run."""
    out = []
    for i in runs:
        r = walker.walk(sim, rough_terrain(max_steps, sigma, seed, run=i))
        n = steps_before_fall(r, max_steps)
        out.append(-1 if n is None else n)
    return out


def chunk_task(fmus: Mapping[str, tuple[str, bytes]], walker: Walker, sigma: float, seed: int,
               runs: list[int], max_steps: int) -> list[int]:
    """`run_chunk` on a Dask worker, in the walker's session on the worker's copies of the
    FMUs it needs (role -> (SHA-256 digest, bytes))."""
    from pvpdw_cosim.atlas.fmu_copies import fmu_copy
    paths = {role: fmu_copy(key, data).path for role, (key, data) in fmus.items()}
    with walker.session(paths) as sim:
        return run_chunk(sim, walker, sigma, seed, runs, max_steps)


def summary(times: Sequence[int], max_steps: int) -> dict:
    """MFPT and its 95 % interval from first-passage times (-1: censored, counted as max_steps)."""
    t = np.array(times, dtype=float)
    censored = int(np.sum(t < 0))
    t[t < 0] = max_steps
    n = len(t)
    mean = float(t.mean())
    half = Z95 * float(t.std(ddof=1)) / math.sqrt(n) if n > 1 else math.nan
    out = {"mfpt": mean, "ci95": [mean - half, mean + half] if n > 1 else None,
           "runs": n, "falls": n - censored, "censored": censored, "max_steps": max_steps,
           "min_steps": int(t.min()), "max_steps_seen": int(t.max())}
    if censored:
        out["lower_bound"] = True   # censored runs count with max_steps
    return out


def check_counts(runs: object, max_steps: object, seed: object) -> None:
    for name, value, low in (("runs", runs, 1), ("max_steps", max_steps, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise InputError(f"{name} must be a whole number >= {low}, got {value!r}")


def monte_carlo(walker: Walker, sigma: float, runs: int = RUNS, seed: int = 0, max_steps: int = MAX_STEPS,
                scheduler: str | None = None, workers: int | None = None, serial: bool = False,
                progress: bool = True, say: Callable[[str], None] | None = None,
                fmu_path=None, client=None) -> dict:
    """The MFPT of `walker` at `sigma` from `runs` seeded runs (on Dask unless `serial`: on
    `client`, or on a cluster started for the call and stopped after it); `fmu_path`: the
    biped's FMU instead of the walker's."""
    sigma = check_sigma(sigma)
    check_counts(runs, max_steps, seed)
    fmus = walker.fmus() | ({"biped": Path(fmu_path)} if fmu_path else {})
    chunks = [list(range(i, min(i + CHUNK, runs))) for i in range(0, runs, CHUNK)]
    bar = Progress([f"sigma {sigma:g} m"], [runs], enabled=progress, unit="runs")
    times: list[int] = [0] * runs
    t0 = time.perf_counter()
    where = "serial"
    try:
        if serial:
            with walker.session(fmus) as sim:
                for k, chunk in enumerate(chunks):
                    for i, n in zip(chunk, run_chunk(sim, walker, sigma, seed, chunk, max_steps), strict=True):
                        times[i] = n
                    bar.update(0, sum(len(c) for c in chunks[:k + 1]))
        else:
            with dask_client(scheduler, workers, client) as cl:
                where = _on_dask(walker, sigma, seed, chunks, max_steps, times, bar, cl, fmus, say)
    finally:
        bar.close()
    out = {"method": "montecarlo", "controller": walker.controller, "sigma": sigma, "seed": seed,
           **summary(times, max_steps), "wall_s": time.perf_counter() - t0, "where": where}
    return out


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, client=None) -> Iterator:
    """`client` itself, or a client of `scheduler` (or of a LocalCluster of `workers`) for the
    block, closed after it (the atlas's helpers)."""
    if client is not None:
        yield client
        return
    from pvpdw_cosim.atlas.run import _start_client, _stop_client
    client, cluster = _start_client(scheduler, workers)
    try:
        yield client
    finally:
        _stop_client(client, cluster)


def _on_dask(walker, sigma, seed, chunks, max_steps, times, bar, client, fmus, say) -> str:
    from distributed import as_completed

    from pvpdw_cosim.atlas.fmu_copies import packed
    from pvpdw_cosim.atlas.run import _result
    shipped = {role: packed(path) for role, path in fmus.items()}
    token = uuid.uuid4().hex[:12]
    done = 0
    futures = {}
    try:
        cluster = client.cluster is not None
        where = f"dask {'LocalCluster' if cluster else 'scheduler'} {client.scheduler.address}"
        if say:
            say(f"{len(chunks)} tasks of up to {CHUNK} runs on {where}")
        for k, chunk in enumerate(chunks):
            f = client.submit(chunk_task, shipped, walker, sigma, seed, chunk, max_steps,
                              key=f"pvpdw-mfpt-{token}-{k}", pure=False)
            futures[f.key] = (chunk, f)
        pending = as_completed([f for _, f in futures.values()])
        while not pending.is_empty():
            if not pending.has_ready():   # a timed wait, so Ctrl-C gets through
                with pending.thread_condition:
                    pending.thread_condition.wait(timeout=WAIT_S)
                continue
            for f in pending.next_batch(block=False):
                chunk, _ = futures.pop(f.key)
                for i, n in zip(chunk, _result(f), strict=True):
                    times[i] = n
                done += len(chunk)
                bar.update(0, done)
        return where
    finally:
        for _, f in futures.values():
            f.cancel()


METHODS = ("montecarlo", "markov", "both")


def mfpt_study(params: dict | None, sigmas: Sequence[float], controllers: Sequence[str] = ("none",),
               method: str = "montecarlo", runs: int = RUNS, seed: int = 0, max_steps: int = MAX_STEPS,
               resolution: float | None = None, bins: int | None = None, max_points: int | None = None,
               pilots: int | None = None, scheduler: str | None = None, workers: int | None = None,
               serial: bool = False, progress: bool = True) -> dict:
    """MFPT at each sigma for each controller by `method` (montecarlo, markov or both);
    resolution, bins, max_points, pilots: the Markov mesh's (markov.markov_chain's defaults)."""
    from pvpdw_cosim.simulate import Simulator

    from . import markov as mk
    from .walker import check_chain, check_controller
    from .walkers import make_walker
    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if isinstance(controllers, str) or not controllers:
        raise InputError(f"controllers must be a non-empty list of names, got {controllers!r:.40}")
    for ctrl in controllers:
        (check_chain if method != "montecarlo" else check_controller)(ctrl)
    sigmas = [check_sigma(s) for s in sigmas]
    check_counts(runs, max_steps, seed)
    chain_kw = {k: v for k, v in (("resolution", resolution), ("bins", bins), ("max_points", max_points),
                                  ("pilots", pilots)) if v is not None}
    results = []
    mc = method in ("montecarlo", "both")
    with contextlib.ExitStack() as stack:
        client = stack.enter_context(dask_client(scheduler, workers)) if mc and not serial else None
        sim = stack.enter_context(Simulator()) if method != "montecarlo" else None
        for ctrl in controllers:
            walker = make_walker(params, ctrl)
            for sigma in sigmas:
                if mc:
                    results.append(monte_carlo(walker, sigma, runs, seed, max_steps, serial=serial,
                                               progress=progress, client=client))
                if sim is not None:
                    results.append(mk.markov(sim, walker, sigma, progress=progress, **chain_kw))
    return {"params": dict(params or {}), "sigmas": sigmas, "controllers": list(controllers), "method": method,
            "seed": seed, "runs": runs, "max_steps": max_steps, "results": results}


def rough_walk(params: dict | None, sigma: float, steps: int, seed: int = 0, run: int = 0,
               controller: str = "none") -> dict:
    """One walk over the terrain of Monte Carlo run `run` of `seed`: every step's dh, T, alpha."""
    from .walkers import make_walker
    check_counts(1, steps, seed)
    walker = make_walker(params, controller)
    terrain = rough_terrain(steps, sigma, seed, run=run)
    with walker.session(walker.fmus()) as sim:
        r = walker.walk(sim, terrain)
    n = steps_before_fall(r, steps)
    rows = [{"step": k, "dh": terrain[k], "T": s["T"], "alpha": s["alpha"], "state_plus": list(s["state_plus"])}
            for k, s in enumerate(r.steps)]
    outcome = (f"walked all {steps} steps" if n is None else f"fell after {n} steps: {r.reason}")
    return {"params": dict(params or {}), "controller": controller, "sigma": check_sigma(sigma), "seed": seed,
            "run": run, "fell": n is not None, "steps_before_fall": n, "outcome": outcome, "steps": rows}
