"""What every row shares: the row, the sizes, the context, the clocks and the FMU's counters."""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

TOL = 1e-8                      # solver tolerance of every step row


@dataclass
class Row:
    """One line of the table."""

    key: str
    label: str
    seconds: float | None           # median of the repeats (per step for step rows)
    unit: str                       # "step" (CPU time per step) or "run" (wall time)
    n_rhs: float | None = None      # RHS evaluations per unit (None: not known)
    repeats: list[float] = field(default_factory=list)
    note: str = ""
    extra: dict = field(default_factory=dict)   # row-specific figures (also in the JSON)

    @property
    def per_rhs(self) -> float | None:
        if self.seconds is None or not self.n_rhs:
            return None
        return self.seconds / self.n_rhs


def not_available(key: str, label: str, unit: str, why: str) -> Row:
    return Row(key, label, None, unit, note=f"n/a: {why}")


@dataclass
class Sizes:
    """How much each row does; `quick` is for the smoke test."""

    repeats: int = 5               # repeats of the step rows (fmpy-sim and c-loop interleaved)
    fmu_steps: int = 1000          # steps per repeat, FMU rows
    warmup_steps: int = 20         # one untimed run before the FMU rows' repeats
    rhs_calls: int = 200_000       # calls of the generated RHS per repeat of the floor
    scipy_steps: int = 20          # steps per repeat, scipy rows
    scipy_repeats: int = 3
    cvodes_calls: int = 20
    lt_start: float = -0.3
    lt_step: float = 0.01
    lt_stop: float = 1.0           # the sweep stops at the first fall before this
    transient: int = 300
    recorded: int = 32
    sweep_repeats: int = 3
    branch_points: int = 80
    periodic_repeats: int = 3
    curve_points: int = 50
    atlas_n: int = 100

    @classmethod
    def quick(cls) -> Sizes:
        return cls(repeats=1, fmu_steps=5, warmup_steps=2, rhs_calls=1000, scipy_steps=2, scipy_repeats=1,
                   cvodes_calls=1, lt_start=0.28, lt_stop=0.31, transient=3, recorded=2, sweep_repeats=1,
                   branch_points=3, periodic_repeats=1, atlas_n=4)


@dataclass
class Context:
    """What the rows of one run share."""

    sizes: Sizes
    fmu_path: Path
    sim: object                     # simulate.Simulator, open for the whole run
    keys: tuple[str, ...]           # the rows of this run (rows measured together look here)
    driver: Path | None = None      # the C loop's program (native.driver), when c-loop runs
    log: Callable[[str], None] = print
    results: dict = field(default_factory=dict)   # values shared between rows (reference gait, ...)


# ---------------------------------------------------------------------------- clocks
def median(values: list[float]) -> float:
    return float(statistics.median(values))


def cpu_time(fn: Callable[[], object]) -> tuple[float, object]:
    """CPU seconds of this process (time.process_time) for one call of fn, and its result."""
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def wall_repeats(fn: Callable[[], object], repeats: int) -> tuple[list[float], list[float], object]:
    """Wall seconds and CPU seconds of this process for `repeats` calls of fn, and the last result."""
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu, out


# ---------------------------------------------------------------------------- the FMU's counters
COUNTERS = ("rhs_evaluations", "solver_steps", "rejected_steps")   # diagnostic outputs


def fmu_counters(sim) -> tuple[int, int, int] | None:
    """(RHS evaluations, accepted, rejected solver steps) since initialization, or None when the
    FMU does not publish them."""
    if not all(n in sim.vr for n in COUNTERS):
        return None
    return tuple(sim.get(COUNTERS))   # type: ignore[return-value]


class Counting:
    """Adds up the steps and the FMU's RHS evaluations of every run of a Simulator.

    Wraps the Simulator's `run` (one integer read per run) and its binding's `restore_state`
    (the work a rollback undoes is added back: one read per rare rollback), so it can stay on while
    timing. `steps` counts every heel strike simulated, whoever asked for the run.
    """

    def __init__(self, sim) -> None:
        self.sim, self.rhs, self.steps, self.runs = sim, 0, 0, 0
        self.available = fmu_counters(sim) is not None

    def __enter__(self) -> Counting:
        sim = self.sim
        run, set_state = sim.run, sim.inst.restore_state

        def counted_run(*a, **kw):
            result = None
            try:
                result = run(*a, **kw)
                return result
            finally:
                if self.available:
                    self.rhs += fmu_counters(sim)[0]
                self.steps += len(result.steps) if result is not None else 0
                self.runs += 1

        def counted_set(state):
            if not self.available:
                return set_state(state)
            now = fmu_counters(sim)[0]
            set_state(state)
            self.rhs += now - fmu_counters(sim)[0]

        sim.run, sim.inst.restore_state = counted_run, counted_set
        return self

    def __exit__(self, *exc) -> None:
        self.sim.__dict__.pop("run", None)
        self.sim.inst.__dict__.pop("restore_state", None)

    @property
    def n_rhs(self) -> int | None:
        return self.rhs if self.available else None
