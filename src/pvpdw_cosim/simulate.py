"""Drive the FMU through fmpy: run N steps or T seconds from a post-impact state.

One `Simulator` holds one extracted FMU and one co-simulation instance; each run resets the
instance (fmi2Reset) instead of extracting the FMU again. The dynamics live only in the FMU.
"""
from __future__ import annotations

import math
import shutil
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import fmpy
import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2Discard, fmi2Integer, fmi2Real, fmi2True,
                       fmi2ValueReference, fmi2Warning)

from pvpdw_cosim.fmi_logging import make_callbacks, release
from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim import params as parameters
from pvpdw_cosim.params import STATES, default_state

# per-step record: key -> FMU output it is read from
STEP_FIELDS = {
    "t_impact": "t_impact_last", "alpha_prev": "alpha_prev_last", "alpha": "alpha_last",
    "T": "T_last", "dX": "dX_last", "v": "v_last", "dE": "dE_last", "abs_work": "abs_work_last",
    "SR": "SR_last", "impulse_x": "impulse_x_last", "impulse_y": "impulse_y_last",
    "liftoff_speed": "liftoff_speed_last", "E_loss": "E_loss_last",
}
PLUS = ("theta1_plus", "theta2_plus", "dtheta1_plus", "dtheta2_plus")
# The gait-following communication step: the first is FIRST_COMM_STEP, then COMM_STEP_FRACTION
# of the last step period (at least MIN_COMM_STEP). The benchmark's loops use the same rule.
FIRST_COMM_STEP = 0.3
COMM_STEP_FRACTION = 0.8
MIN_COMM_STEP = 1e-3

SERIES = ("theta1", "theta2", "dtheta1", "dtheta2", "work", "abs_work", "theta3", "thetaH", "u1", "u2", "E", "power",
          "x_hip", "y_hip", "swing_clearance", "step_count")


@dataclass
class Run:
    """The result of one run: per-step records, how it ended, optional time series."""

    steps: list[dict] = field(default_factory=list)
    fell: bool = False
    reason: str | None = None
    end_time: float = 0.0
    state: tuple[float, ...] = ()
    series: dict[str, np.ndarray] | None = None

    def column(self, key: str) -> np.ndarray:
        return np.array([s[key] for s in self.steps])


class Simulator:
    """A reusable co-simulation instance of the biped FMU."""

    def __init__(self, fmu_path: str | Path | None = None, logging: bool = False) -> None:
        self.path = Path(fmu_path) if fmu_path else ensure_fmu()
        self.md = fmpy.read_model_description(str(self.path))
        self._unzip = fmpy.extract(str(self.path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []
        messages = self.messages
        self._callbacks, self._log_key = make_callbacks(lambda *m: messages.append(m))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="pvpdw")
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging)
        self._fresh = True
        # The per-communication-step calls go straight to the binary with buffers made once:
        # fmpy's wrappers cost more than the FMU's own work for a step (see benchmarks/).
        dll, self._c = self.fmu.dll, self.fmu.component
        self._doStep, self._getInteger, self._getReal = dll.fmi2DoStep, dll.fmi2GetInteger, dll.fmi2GetReal
        self._getState = dll.fmi2GetFMUstate
        step_vrs = [self.vr[f] for f in STEP_FIELDS.values()] + [self.vr[p] for p in PLUS]
        self._step_vrs = (fmi2ValueReference * len(step_vrs))(*step_vrs)
        self._step_buf = (fmi2Real * len(step_vrs))()
        self._count_vr = (fmi2ValueReference * 1)(self.vr["step_count"])
        self._count_buf = (fmi2Integer * 1)()
        self._series_names = [n for n in SERIES if self.types[n] == "Real"]

    # ------------------------------------------------------------------ plumbing
    def close(self) -> None:
        """Free the instance and delete the extracted FMU."""
        if self.fmu is not None:
            self.fmu.freeInstance()
            release(self._log_key)
            self.fmu = None
            shutil.rmtree(self._unzip, ignore_errors=True)

    def __enter__(self) -> "Simulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _set(self, values: Mapping[str, float]) -> None:
        for name, value in values.items():
            if self.types[name] == "Boolean":
                self.fmu.setBoolean([self.vr[name]], [bool(value)])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])

    def start(self, state: Sequence[float] | None = None, params: Mapping[str, float] | None = None,
              tol: float = 1e-10, u_ext: tuple[float, float] = (0.0, 0.0)) -> None:
        """Reset the instance and initialize it at `state` (post-impact) with `params`."""
        params = parameters.check(params)
        state = tuple(state) if state is not None else default_state()
        if len(state) != 4 or not all(math.isfinite(s) for s in state):
            raise ValueError(f"state must be 4 finite numbers (theta1, theta2, dtheta1, dtheta2), got {state}")
        if not self._fresh:
            self.fmu.reset()
        self._fresh = False
        self.messages.clear()
        self._set(params)
        self._set({"tol": tol, "u1_ext": u_ext[0], "u2_ext": u_ext[1]})
        self._set(dict(zip(STATES, state)))
        self.fmu.setupExperiment(startTime=0.0)
        try:
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        except FMICallException:
            raise ValueError(self.last_message() or "the FMU refused the initial values") from None
        self.time = 0.0

    def last_message(self) -> str | None:
        bad = [m for s, _, m in self.messages if s != 0]
        return bad[-1] if bad else None

    def get(self, names: Iterable[str]) -> list[float]:
        names = list(names)
        return list(self.fmu.getReal([self.vr[n] for n in names]))

    def _advance(self, h: float) -> bool:
        """One communication step; False when the FMU ended the run (fmi2Discard)."""
        status = self._doStep(self._c, self.time, h, fmi2True)
        if status == fmi2Discard:
            self.time = self.fmu.getRealStatus(2)  # fmi2LastSuccessfulTime
            return False
        if status > fmi2Warning:
            raise RuntimeError(self.last_message() or f"fmi2DoStep returned status {status}")
        self.time += h
        return True

    def _step_count(self) -> int:
        self._getInteger(self._c, self._count_vr, 1, self._count_buf)
        return self._count_buf[0]

    def _record(self) -> dict:
        self._getReal(self._c, self._step_vrs, len(self._step_buf), self._step_buf)
        values = self._step_buf[:]
        rec = dict(zip(STEP_FIELDS, values[:len(STEP_FIELDS)]))
        rec["state_plus"] = tuple(values[len(STEP_FIELDS):])
        return rec

    # ------------------------------------------------------------------ runs
    def run(self, n_steps: int | None = None, t_end: float | None = None,
            state: Sequence[float] | None = None, params: Mapping[str, float] | None = None,
            tol: float = 1e-10, series_dt: float | None = None,
            u_ext: tuple[float, float] = (0.0, 0.0),
            stop: Callable[[list[dict]], bool] | None = None) -> Run:
        """Simulate until `n_steps` heel strikes or time `t_end` (whichever comes first), or
        until `stop(steps)`, asked after each heel strike with the records so far, is true.

        Without `series_dt` the communication step follows the gait (0.8 of the last step
        period), and a step that holds two heel strikes is redone in halves from a saved
        FMU state, so no step's record is missed. Results do not depend on the communication
        step: the FMU's solver reads communication points off its dense output.
        """
        if n_steps is None and t_end is None:
            raise ValueError("give n_steps or t_end")
        if n_steps is not None and n_steps < 0:
            raise ValueError(f"n_steps must be >= 0, got {n_steps}")
        if t_end is not None and not t_end > 0:
            raise ValueError(f"t_end must be positive, got {t_end}")
        if series_dt is not None and not series_dt > 0:
            raise ValueError(f"series_dt must be positive, got {series_dt}")
        self.start(state, params, tol, u_ext)
        run = Run()
        t_stop = math.inf if t_end is None else t_end
        n_max = math.inf if n_steps is None else n_steps
        samples: list[list[float]] = []
        counts: list[int] = []
        times: list[float] = []

        def sample() -> None:
            times.append(self.time)
            samples.append(self.get(self._series_names))
            counts.append(self._step_count())

        if series_dt:
            sample()
        count = 0
        h_gait = FIRST_COMM_STEP
        saved = None
        while count < n_max and self.time < t_stop - 1e-12:
            h = series_dt or h_gait
            h = min(h, t_stop - self.time)
            if not series_dt:
                saved = self._save_state(saved)
            ok = self._advance(h)
            new = self._step_count()
            if ok and new > count + 1:
                if series_dt:
                    raise ValueError(f"series_dt = {series_dt} s holds two heel strikes (at t = "
                                     f"{self.time:.6g} s); use a shorter series_dt")
                # two heel strikes in one communication step: redo it in halves
                self.fmu.setFMUstate(saved)
                self.time -= h
                h_gait = h / 2
                continue
            if new > count:
                run.steps.append(self._record())
                count = new
                h_gait = max(COMM_STEP_FRACTION * run.steps[-1]["T"], MIN_COMM_STEP)
                if stop is not None and ok and stop(run.steps):
                    n_max = count
            if series_dt:
                sample()
            if not ok:
                run.fell = True
                run.reason = self.last_message()
                break
        if saved is not None:
            self.fmu.freeFMUstate(saved)
        run.end_time = self.time
        run.state = tuple(self.get(STATES))
        if series_dt:
            arr = np.array(samples)
            run.series = {"time": np.array(times), **{n: arr[:, i] for i, n in enumerate(self._series_names)},
                          "step_count": np.array(counts)}
        return run

    def _save_state(self, state):
        """Save the FMU state, into the buffer of `state` when there is one (the FMU reuses it)."""
        if state is None:
            return self.fmu.getFMUstate()
        self._getState(self._c, byref(state))
        return state

    def run_steps(self, n: int, **kw) -> Run:
        """Simulate `n` heel-strike-to-heel-strike steps (see `run`)."""
        return self.run(n_steps=n, **kw)

    def step_map(self, state: Sequence[float], params: Mapping[str, float] | None = None,
                 n: int = 1, tol: float = 1e-12) -> np.ndarray:
        """The post-impact state after `n` steps from post-impact `state` (NaNs on a fall)."""
        r = self.run(n_steps=n, state=state, params=params, tol=tol)
        if r.fell or len(r.steps) < n:
            return np.full(4, np.nan)
        return np.array(r.steps[-1]["state_plus"])
