"""Drive the FMU through fmpy: run N steps or T seconds from a post-impact state.

One `Simulator` holds one extracted FMU and one co-simulation instance; each run resets the
instance (fmi2Reset) instead of extracting the FMU again. The dynamics live only in the FMU.

Settings: `tol` (the FMU's solver tolerance) may come as the `tol` argument or in `params`
(as any other setting, e.g. from `--param tol=1e-8`); both at once must agree. Work that
cannot finish or would not fit in memory (more than MAX_STEPS steps, MAX_SAMPLES samples or
MAX_TIME simulated seconds) is refused before it starts.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import gc
import math
import shutil
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import fmpy
import numpy as np

from pvpdw_cosim import params as parameters
from pvpdw_cosim import presets
from pvpdw_cosim.errors import DataError, FMUError, InputError, PvpdwError
from pvpdw_cosim.fmi_binding import REAL, WARNING, Instance
from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim.model.variables import load
from pvpdw_cosim.params import STATES

# per-step record: key -> FMU output it is read from
STEP_FIELDS = {
    "t_impact": "t_impact_last", "alpha_prev": "alpha_prev_last", "alpha": "alpha_last",
    "T": "T_last", "dX": "dX_last", "v": "v_last", "dE": "dE_last", "abs_work": "abs_work_last",
    "SR": "SR_last", "impulse_x": "impulse_x_last", "impulse_y": "impulse_y_last",
    "liftoff_speed": "liftoff_speed_last", "E_loss": "E_loss_last",
}
PLUS = ("theta1_plus", "theta2_plus", "dtheta1_plus", "dtheta2_plus")
RECORD_VARIABLES = (*STEP_FIELDS.values(), *PLUS)   # the FMU outputs a record is read from
INPUTS = tuple(load().names("input"))
TORQUES = ("u1_ext", "u2_ext")   # u_ext; other inputs (dphi) are given by name
# The gait-following communication step: the first is FIRST_COMM_STEP, then COMM_STEP_FRACTION
# of the last step period (at least MIN_COMM_STEP). The benchmark's loops use the same rule.
FIRST_COMM_STEP = 0.3
COMM_STEP_FRACTION = 0.8
MIN_COMM_STEP = 1e-3
DEFAULT_TOL = float(load()["tol"].start)   # the FMU's own default (variables.toml, setting tol)
MAX_STEPS = 10_000_000      # steps of one run (their records are kept in memory)
MAX_SAMPLES = 10_000_000    # time-series samples of one run
MAX_TIME = 1e6              # simulated seconds of one run (about 10^6 steps)
# a per-step input schedule takes effect this long after the heel strike that starts the step
# (the swing foot cannot strike again that soon; the inputs change only where they differ)
SCHEDULE_LAG = 1e-9
# with FMI 3 early return a communication step ends at the next heel strike; it is at most
# this long, so a run without a stop time still comes back to Python (Ctrl-C) now and then;
# one that goes through a bulk of heel strikes (BulkRecords) is at most this long per row
FMI3_HORIZON = 10.0
Schedule = Sequence[Mapping[str, float] | float] | Callable[[int], Mapping[str, float] | float]

SERIES = ("theta1", "theta2", "dtheta1", "dtheta2", "work", "abs_work", "theta3", "thetaH", "u1", "u2", "E", "power",
          "x_hip", "y_hip", "swing_clearance", "step_count")


@dataclass
class Run:
    """The result of one run: per-step records (`steps`), how it ended, optional time series.
    Records read in bulk are kept as their rows and made dicts when `steps` is first read."""

    fell: bool = False
    reason: str | None = None
    end_time: float = 0.0
    state: tuple[float, ...] = ()
    series: dict[str, np.ndarray] | None = None
    _steps: list[dict] = field(default_factory=list, repr=False)
    _rows: list[np.ndarray] = field(default_factory=list, repr=False)   # bulk rows not yet dicts

    @property
    def steps(self) -> list[dict]:
        if self._rows:
            rows, self._rows = self._rows, []
            with _gc_off():   # many small dicts, no cycles: the collector's passes were 15 % more instructions
                self._steps += make_records(np.concatenate(rows))
        return self._steps

    @steps.setter
    def steps(self, records: list[dict]) -> None:
        self._steps, self._rows = list(records), []

    def column(self, key: str) -> np.ndarray:
        return np.array([s[key] for s in self.steps])


def make_record(values: Sequence[float]) -> dict:
    """A heel strike's record from the values of RECORD_VARIABLES: the keys of STEP_FIELDS
    and state_plus (the post-impact state)."""
    n = len(STEP_FIELDS)
    rec = dict(zip(STEP_FIELDS, values[:n]))
    rec["state_plus"] = tuple(values[n:])
    return rec


def make_records(rows: np.ndarray) -> list[dict]:
    """The records of rows of RECORD_VARIABLES values (as make_record each; by columns, which
    makes the dicts in a third less time than row by row)."""
    n = len(STEP_FIELDS)
    cols = rows.T.tolist()
    return [dict(zip(STEP_FIELDS, v), state_plus=p) for v, p in zip(zip(*cols[:n]), zip(*cols[n:]))]


def json_record(rec: Mapping) -> dict:
    """A record as plain JSON-able values (state_plus as a list)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in rec.items()}


class BulkRecords:
    """The heel-strike records of an FMI 3 FMU that keeps them in bulk (fmu_build/fmi3_biped.c:
    the array output strike_records, one row per strike of the last fmi3DoStep, in the columns
    RECORD_VARIABLES; strike_records_filled; the tunable strikes_per_return), read in one call."""

    def __init__(self, inst: Instance) -> None:
        rows, cols = (int(d.start) for d in inst.var["strike_records"].dimensions)
        if cols != len(RECORD_VARIABLES):
            raise DataError(f"{inst.label}: strike_records has {cols} columns, not the {len(RECORD_VARIABLES)} "
                            "of a heel-strike record")
        self.rows, self.label = rows, inst.label
        self.buf = (ctypes.c_double * (rows * cols))()
        self.array = np.frombuffer(self.buf).reshape(rows, cols)   # (the same memory)
        vr = (ctypes.c_uint * 1)(inst.vr("strike_records"))
        self._read = partial(inst.unchecked["get Real"], inst.handle, vr, ctypes.c_size_t(1), self.buf,
                             ctypes.c_size_t(rows * cols))
        self._filled = inst.values(["strike_records_filled"])
        self._per_return = inst.values(["strikes_per_return"])
        self.reset()

    def reset(self) -> None:
        """After fmi3Reset: strikes_per_return is at its start value, 1."""
        self._per_return.buf[0] = 1

    def per_return(self, k: int) -> None:
        """Let each fmi3DoStep go through k heel strikes before it returns (set when it changes)."""
        if self._per_return.buf[0] != k:
            self._per_return.buf[0] = k
            if self._per_return.write() > WARNING:
                raise FMUError(f"{self.label}: the FMU refused strikes_per_return = {k}")

    def rows_read(self) -> np.ndarray:
        """The records of the heel strikes of the last fmi3DoStep, one row each (a copy)."""
        n = self._filled.values()[0]
        if n == 0:
            return self.array[:0].copy()
        if n > self.rows or self._read() > WARNING:
            raise FMUError(f"{self.label}: could not read the {n} heel-strike records of the last step")
        return self.array[:n].copy()


class Simulator:
    """A reusable co-simulation instance of the biped FMU (FMI 2.0 or 3.0).

    `run` walks a whole run; the stepping API walks one heel strike at a time:
    `start(...)`, then `step_to_strike()` (the next heel strike's record, None when the run
    ended: `fell`, `reason`), `set_inputs(...)` between steps, `advance(h)` for a fixed time,
    `record()` and `step_count`. `bulk` is the FMU's heel-strike records in bulk (an FMI 3
    FMU's strike_records, BulkRecords; None without them): `run` reads them so when it needs
    no per-strike action (no schedule, stop or series).
    """

    def __init__(self, fmu_path: str | Path | None = None, logging: bool = False,
                 fmi_version: int | None = None) -> None:
        self.inst: Instance | None = None
        self.path = Path(fmu_path) if fmu_path else ensure_fmu(**({"fmi_version": fmi_version} if fmi_version else {}))
        self.md = read_fmu(self.path)
        self.unzip_dir = fmpy.extract(str(self.path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []
        messages = self.messages
        try:
            self.inst = Instance(self.md, self.unzip_dir, "pvpdw", lambda *m: messages.append(m), logging,
                                 label=str(self.path))
        except FMUError as e:   # fmpy says only that it failed; the FMU said why
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            why = "; ".join(m for s, _, m in messages if s != 0) or "no message from the FMU"
            raise FMUError(f"{e}: {why}") from None
        except PvpdwError:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            raise
        self.fmi_version = self.inst.version
        self._fresh = True
        self._record_values = self.inst.values(RECORD_VARIABLES)
        self._count_values = self.inst.values(["step_count"])
        self._series_names = [n for n in SERIES if self.inst.kind(n) == REAL]
        self._series_values = self.inst.values(self._series_names)
        self.bulk = BulkRecords(self.inst) if self.inst.early_return and "strike_records" in self.inst.var else None
        self._saved = None
        self.time, self.fell, self.reason, self._count, self._held = 0.0, False, None, 0, {}

    @property
    def fmu(self):
        """fmpy's FMU2Slave or FMU3Slave under this Simulator (None once closed)."""
        return self.inst.fmu if self.inst is not None else None

    # ------------------------------------------------------------------ plumbing
    def close(self) -> None:
        """Free the instance and delete the extracted FMU (a closed Simulator refuses runs)."""
        if self.inst is not None:
            self._free_saved()
            self.inst.free()
            self.inst = None
            shutil.rmtree(self.unzip_dir, ignore_errors=True)

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _open(self) -> None:
        if self.inst is None:
            raise InputError("this Simulator is closed (close() or the end of its `with` block "
                             "freed its FMU instance); make a new Simulator")

    def __del__(self) -> None:
        with contextlib.suppress(Exception):   # at interpreter exit fmpy may already be gone
            self.close()

    def _free_saved(self) -> None:
        if self._saved is not None:
            self.inst.free_state(self._saved)
            self._saved = None

    def start(self, state: Sequence[float] | None = None, params: Mapping[str, float] | None = None,
              tol: float | None = None, u_ext: Sequence[float] = (0.0, 0.0),
              inputs: Mapping[str, float] | None = None) -> None:
        """Reset the instance and initialize it at `state` (post-impact) with `params`;
        `u_ext` are the torques (u1_ext, u2_ext), `inputs` sets other inputs by name (e.g.
        dphi), held until `set_inputs` changes them."""
        self._open()
        params = parameters.check(params)
        tol = resolve_tol(params, tol)
        params.pop("tol", None)
        state = parameters.check_state(state) if state is not None else presets.start_state(params)
        u_ext = _inputs(u_ext)
        others = _other_inputs(inputs)
        if not self._fresh:
            self._free_saved()
            self.inst.reset()
            if self.bulk is not None:
                self.bulk.reset()
        self._fresh = False
        self.messages.clear()
        self._held = {**{n: float(load()[n].start) for n in INPUTS}, **dict(zip(TORQUES, u_ext)), **others}
        self.inst.set(params)
        self.inst.set({"tol": tol, **dict(zip(TORQUES, u_ext)), **others})
        self.inst.set(dict(zip(STATES, state)))
        try:
            self.inst.initialize(0.0)
        except FMUError:
            raise InputError(self.last_message() or "the FMU refused the initial values") from None
        self.time, self.fell, self.reason, self._count = 0.0, False, None, 0
        self._h_gait = FIRST_COMM_STEP

    def last_message(self) -> str | None:
        bad = [m for s, _, m in self.messages if s != 0]
        return bad[-1] if bad else None

    def get(self, names: Iterable[str]) -> list[float]:
        """The FMU's values of `names` now."""
        self._open()
        return self.inst.get(list(names))

    def set_inputs(self, inputs: Mapping[str, float]) -> None:
        """Hold the inputs `inputs` (NAME -> value: dh, dphi, u1_ext, ...) from now on; only
        those that change are set."""
        self._open()
        self._set_changed(_entry(inputs))

    def _set_changed(self, values: Mapping[str, float]) -> dict[str, float]:
        change = {k: v for k, v in values.items() if self._held[k] != v}
        if change:
            self.inst.set(change)
            self._held.update(change)
        return change

    @property
    def step_count(self) -> int:
        """Heel strikes since `start`."""
        self._open()
        self._count_values.read()
        return self._count_values.buf[0]

    def record(self) -> dict:
        """The record of the last heel strike (the keys of STEP_FIELDS and state_plus)."""
        self._open()
        return self._read_record()

    def _read_record(self) -> dict:
        self._record_values.read()
        return make_record(self._record_values.buf[:])

    def _end(self) -> None:
        self.fell = True
        self.reason = self.last_message()

    def advance(self, h: float) -> bool:
        """Simulate h seconds, through any heel strikes; False when the run ended (a fall)."""
        self._open()
        if self.fell:
            return False
        target = self.time + h
        while True:
            ended, self.time = self.inst.do_step(self.time, target - self.time)
            if ended:
                self._end()
                return False
            if self.time >= target - 1e-12 or not self.inst.early_return:
                return True

    def step_to_strike(self, t_end: float | None = None, then: Mapping[str, float] | None = None) -> dict | None:
        """Simulate to the next heel strike and return its record, or None when the run ended
        first (a fall: `fell` and `reason`) or `t_end` came first. A fall in the step of the
        strike returns the record and ends the run (the next call returns None).

        `then` are the inputs of the next step (as `set_inputs`), or a function of no
        arguments giving them, called once the strike is recorded (so it can read the strike's
        outputs: a feedback law on the post-impact state), set at the strike: with
        FMI 3 early return exactly there; with FMI 2, SCHEDULE_LAG after it, by redoing the
        communication step that held it from the FMU state saved before it. With FMI 2 a
        communication step that holds two heel strikes is redone in halves.
        """
        self._open()
        change = _entry(then) if then is not None and not callable(then) else None
        t_stop = math.inf if t_end is None else t_end
        rec = self._strike_early(t_stop) if self.inst.early_return else self._strike_halving(t_stop)
        if rec is not None and callable(then) and not self.fell:
            change = _entry(then())
        changes = rec is not None and change and not self.fell and any(self._held[k] != v for k, v in change.items())
        if changes and not self._apply_at_strike(rec["t_impact"], change):
            self._end()
        return rec

    def _strike_early(self, t_stop: float) -> dict | None:
        """The next heel strike with early return: one communication step, no state saved."""
        inst = self.inst
        while not self.fell and self.time < t_stop - 1e-12:
            ended, self.time = inst.do_step(self.time, min(t_stop - self.time, FMI3_HORIZON))
            if inst.returned_early:   # at a heel strike, the run goes on
                self._count += 1
                return self._read_record()
            if ended:   # a fall (after a heel strike in this step, perhaps)
                new = self.step_count
                rec = self._read_record() if new > self._count else None
                self._count = new
                self._end()
                return rec
        return None

    def _strike_halving(self, t_stop: float) -> dict | None:
        """The next heel strike in communication steps that follow the gait (0.8 of the last
        step period), each from a saved FMU state; one that holds two is redone in halves."""
        inst = self.inst
        while not self.fell and self.time < t_stop - 1e-12:
            h = self._h = min(self._h_gait, t_stop - self.time)
            self._saved = inst.save_state(self._saved)
            ended, self.time = inst.do_step(self.time, h)
            new = self.step_count
            if not ended and new > self._count + 1:   # two heel strikes: redo it in halves
                inst.restore_state(self._saved)
                self.time -= h
                self._h_gait = h / 2
                continue
            if new > self._count:
                rec = self._read_record()
                self._count = new
                self._h_gait = max(COMM_STEP_FRACTION * rec["T"], MIN_COMM_STEP)
                if ended:
                    self._end()
                return rec
            if ended:
                self._end()
        return None

    def _apply_at_strike(self, t_strike: float, change: Mapping[str, float]) -> bool:
        """Set the next step's inputs at the heel strike just recorded; False on a fall. FMI 2:
        redo the communication step that held it up to SCHEDULE_LAG after it first."""
        ok = True
        if not self.inst.early_return:
            self.inst.restore_state(self._saved)
            self.time -= self._h
            ended, self.time = self.inst.do_step(self.time, t_strike + SCHEDULE_LAG - self.time)
            ok = not ended
        self._set_changed(change)
        return ok

    # ------------------------------------------------------------------ runs
    def run(self, n_steps: int | None = None, t_end: float | None = None,
            state: Sequence[float] | None = None, params: Mapping[str, float] | None = None,
            tol: float | None = None, series_dt: float | None = None,
            u_ext: Sequence[float] = (0.0, 0.0), inputs: Mapping[str, float] | None = None,
            stop: Callable[[list[dict]], bool] | None = None, schedule: Schedule | None = None) -> Run:
        """Simulate until `n_steps` heel strikes or time `t_end` (whichever comes first), or
        until `stop(steps)`, asked after each heel strike with the records so far, is true.

        `schedule` gives the inputs of each step: schedule[k] (or schedule(k)), a mapping
        NAME -> value or a number (the floor step dh), holds from the heel strike that ends
        step k - 1 (the start for k = 0) to the one that ends step k; so schedule[k]["dh"] is
        the floor step the k-th heel strike of the run lands on. Inputs it does not name keep
        their values; a sequence shorter than the run leaves the last values on. An input is
        set only when its value changes, so a schedule of zeros gives the run without one.
        It is the loop `step_to_strike(then=lambda: schedule[k + 1])` after
        `set_inputs(schedule[0])`: a callable schedule(k + 1) is asked once heel strike k is
        recorded, so it may read that strike's outputs (a feedback law).

        Without `series_dt` the run goes from heel strike to heel strike (`step_to_strike`).
        Results do not depend on the communication step: the FMU's solver reads
        communication points off its dense output.
        """
        self._open()
        check_run_size(n_steps, t_end, series_dt)
        if stop is not None and not callable(stop):
            raise InputError(f"stop must be a function of the step records, not {type(stop).__name__}")
        if schedule is not None and series_dt:
            raise InputError("a per-step input schedule follows the heel strikes; it cannot be used "
                             "with series_dt (run without a time series)")
        plan = _schedule_at(schedule)
        self.start(state, params, tol, u_ext, inputs)
        self._set_changed(plan(0))
        run = Run()
        n_max = math.inf if n_steps is None else n_steps
        with _gc_off():
            if series_dt:
                run.series = self._series_run(run, n_max, t_end, series_dt, stop)
            elif schedule is None and stop is None and self.bulk is not None:
                self._strikes_bulk(run, n_max, t_end)
            else:
                strike = self._strike_early if self.inst.early_return else self._strike_halving
                t_stop = math.inf if t_end is None else t_end
                while len(run.steps) < n_max:   # step_to_strike, without its checks when no schedule
                    rec = strike(t_stop) if schedule is None else \
                        self.step_to_strike(t_end, then=functools.partial(plan, len(run.steps) + 1))
                    if rec is None:
                        break
                    run.steps.append(rec)
                    if stop is not None and not self.fell and stop(run.steps):
                        break
        self._free_saved()
        run.fell, run.reason = self.fell, self.reason
        run.end_time = self.time
        run.state = tuple(self.get(STATES))
        return run

    def _strikes_bulk(self, run: Run, n_max: float, t_end: float | None) -> None:
        """Heel strikes in bulk: each fmi3DoStep goes through up to `rows` of them (no more
        than the run still needs) and their records are read in one call, kept as rows. The
        same solver path as `_strike_early`: the strikes' times and records are the same, bit
        for bit."""
        inst, bulk = self.inst, self.bulk
        t_stop = math.inf if t_end is None else t_end
        done = 0
        while done < n_max and not self.fell and self.time < t_stop - 1e-12:
            bulk.per_return(int(min(bulk.rows, n_max - done)))
            ended, self.time = inst.do_step(self.time, min(t_stop - self.time, FMI3_HORIZON * bulk.rows))
            rows = bulk.rows_read()
            run._rows.append(rows)   # (made dicts when run.steps is read)
            done += len(rows)
            if ended:
                self._end()
        self._count = done
        if not self.fell:   # the stepping API returns at each heel strike
            bulk.per_return(1)

    def _series_run(self, run: Run, n_max: float, t_end: float | None, series_dt: float,
                    stop: Callable[[list[dict]], bool] | None) -> dict[str, np.ndarray]:
        """Communication steps of series_dt, a sample after each; records as they come."""
        t_stop = math.inf if t_end is None else t_end
        samples: list[list[float]] = []
        counts: list[int] = []
        times: list[float] = []

        def sample() -> None:
            times.append(self.time)
            self._series_values.read()
            samples.append(self._series_values.buf[:])
            counts.append(self.step_count)

        sample()
        ended = False
        while len(run.steps) < n_max and self.time < t_stop - 1e-12:
            target = self.time + min(series_dt, t_stop - self.time)
            while True:   # one sample step; with early return, one call per heel strike in it
                ended, self.time = self.inst.do_step(self.time, target - self.time)
                new = self.step_count
                if not ended and new > len(run.steps) + 1:
                    raise InputError(f"series_dt = {series_dt} s holds two heel strikes (at t = "
                                     f"{self.time:.6g} s); use a shorter series_dt")
                if new > len(run.steps) and len(run.steps) < n_max:
                    run.steps.append(self.record())
                    if stop is not None and not ended and stop(run.steps):
                        n_max = len(run.steps)
                if ended or not self.inst.early_return or self.time >= target - 1e-12:
                    break
            sample()
            if ended:
                self._end()
                break
        arr = np.array(samples)
        return {"time": np.array(times), **{n: arr[:, i] for i, n in enumerate(self._series_names)},
                "step_count": np.array(counts)}

    def run_steps(self, n: int, **kw) -> Run:
        """Simulate `n` heel-strike-to-heel-strike steps (see `run`)."""
        return self.run(n_steps=n, **kw)

    def step_map(self, state: Sequence[float], params: Mapping[str, float] | None = None,
                 n: int = 1, tol: float | None = 1e-12, inputs: Mapping[str, float] | None = None) -> np.ndarray:
        """The post-impact state after `n` steps from post-impact `state` (NaNs on a fall)."""
        r = self.run(n_steps=n, state=state, params=params, tol=tol, inputs=inputs)
        if r.fell or len(r.steps) < n:
            return np.full(4, np.nan)
        return np.array(r.steps[-1]["state_plus"])


@contextlib.contextmanager
def _gc_off():
    """No garbage collection during a run's loop (it makes no cycles; GC was 5 % of a step)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


# ---------------------------------------------------------------------------- checks
def read_fmu(path: Path):
    """The model description of the FMU at `path`; InputError/DataError name what is wrong."""
    import zipfile
    if not path.is_file():
        raise InputError(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise DataError(f"{path} is not an FMU (not a zip archive)")
    try:
        return fmpy.read_model_description(str(path))
    except Exception as e:   # fmpy raises whatever its XML and zip readers raise
        raise DataError(f"{path} is not a readable FMU: {e}") from None


def resolve_tol(params: Mapping[str, float], tol: float | None) -> float:
    """The FMU solver tolerance of a run: `params['tol']` or `tol` (they must agree), else
    the FMU's default; checked against the table's range."""
    given = params.get("tol")
    if given is not None and tol is not None and float(tol) != float(given):
        raise InputError(f"tol is given twice ({tol:g} as an argument, {given:g} as a parameter)")
    value = given if given is not None else (tol if tol is not None else DEFAULT_TOL)
    return float(parameters.convert("tol", value))


def _inputs(u_ext: object) -> tuple[float, ...]:
    n = len(TORQUES)
    try:
        values = tuple(float(u) for u in u_ext)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise InputError(f"u_ext must be {n} numbers ({', '.join(TORQUES)}), got {u_ext!r}") from None
    if len(values) != n or not all(math.isfinite(u) for u in values):
        raise InputError(f"u_ext must be {n} finite numbers ({', '.join(TORQUES)}), got {u_ext!r}")
    return values


def _other_inputs(inputs: object) -> dict[str, float]:
    """Inputs by name (dphi, ...), each a finite number; the torques go in u_ext."""
    if inputs is None:
        return {}
    if not isinstance(inputs, Mapping):
        raise InputError(f"inputs must be a mapping NAME -> value, not {type(inputs).__name__}")
    out = {}
    for name, value in inputs.items():
        if name not in INPUTS or name in TORQUES:
            others = [n for n in INPUTS if n not in TORQUES]
            raise InputError(f"{name!r} is not an input given by name; those are: {', '.join(others)} "
                             "(the torques go in u_ext)")
        try:
            out[name] = float(value)
        except (TypeError, ValueError):
            raise InputError(f"input {name} = {value!r} is not a number") from None
        if not math.isfinite(out[name]):
            raise InputError(f"input {name} = {value!r} is not finite")
        var = load()[name]
        if (var.min is not None and out[name] < var.min) or (var.max is not None and out[name] > var.max):
            raise InputError(f"input {name} = {out[name]:g} is outside its range [{var.min:g}, {var.max:g}]")
    return out


def _seconds(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name} must be a number of seconds, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a finite positive number of seconds, got {value}")
    return value


def check_run_size(n_steps: object, t_end: object, series_dt: object) -> None:
    """Refuse a run that cannot end or would not fit in memory, before it starts."""
    if n_steps is None and t_end is None:
        raise InputError("give n_steps or t_end")
    if n_steps is not None:
        n = parameters.whole("n_steps", n_steps)
        if n > MAX_STEPS:
            raise InputError(f"n_steps = {n} is more than one run holds ({MAX_STEPS} steps); "
                             "split the run (e.g. carry the state from run to run)")
    if t_end is not None:
        t = _seconds("t_end", t_end)
        if t > MAX_TIME:
            raise InputError(f"t_end = {t:g} s is more than one run takes ({MAX_TIME:g} s, about "
                             f"{MAX_TIME:g} steps); split the run")
    if series_dt is not None:
        dt = _seconds("series_dt", series_dt)
        horizon = float(t_end) if t_end is not None else 2.0 * float(n_steps)   # ~2 s a step at most
        if horizon / dt > MAX_SAMPLES:
            raise InputError(f"a series every {dt:g} s over {horizon:g} s is more than "
                             f"{MAX_SAMPLES} samples; use a longer series_dt")


def _schedule_at(schedule: object) -> Callable[[int], dict[str, float]]:
    """k -> the checked inputs of step k from a per-step schedule (see Simulator.run)."""
    if schedule is None:
        return lambda k: {}
    if not callable(schedule) and not isinstance(schedule, Sequence):
        raise InputError(f"schedule must be a sequence or a callable k -> inputs, not {type(schedule).__name__}")

    def at(k: int) -> dict[str, float]:
        if callable(schedule):
            return _entry(schedule(k))
        return _entry(schedule[min(k, len(schedule) - 1)]) if schedule else {}
    return at


def _entry(entry: object) -> dict[str, float]:
    """Checked inputs NAME -> value (a number alone is the floor step dh)."""
    if not isinstance(entry, Mapping):
        entry = {"dh": entry}
    torques = {n: entry[n] for n in TORQUES if n in entry}
    out = _other_inputs({n: v for n, v in entry.items() if n not in TORQUES})
    for name, value in torques.items():
        out[name] = _inputs([value] * len(TORQUES))[0]
    return out
