"""The package's co-simulation master: a system of FMUs (an .ssp) over fmpy, fixed step.

Orderings of a communication step from t to t + H:

- jacobi: every FMU steps with the inputs set at t, then every connection is transferred
  (the outputs at t + H become the inputs for the next step). This is what libcosim's
  fixed-step algorithm does, and the initialization follows it too: in initialization mode
  the connections are transferred once per FMU, and once more after it.
- gauss-seidel: the FMUs step one after another (the plant first, by default); before its
  step an FMU gets the newest outputs of its sources, so a controller stepping after the
  plant sees the plant at t + H.

Early return (FMI 3.0, when the biped's FMU offers it; Master's early_return): the biped
steps first and returns at each heel strike; the other components get its outputs, step to
the strike time, and their outputs go to the biped there (Master.run). Each FMU, FMI 2.0 or
3.0, is an instance of the package's one FMI binding (fmi_binding.Instance).

The plant is the component whose FMU is the biped; one record is written per heel strike,
with the keys of `pvpdw gait --json`'s steps (simulate.STEP_FIELDS and state_plus), and the
biped's inputs over the communication step that held the heel strike (dphi, u1_ext, u2_ext).

What a run may be (check_run, before anything starts): the systems exchange one heel strike
per communication step (the step controller sees it at the next communication point and
acts once per heel strike), so H is at most MAX_COMM_STEP, and a step that holds two heel
strikes ends the run with an error; a run is at most MAX_STEPS heel strikes, MAX_TIME
simulated seconds and MAX_SAMPLES communication steps (simulate's limits for one run).
"""
from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pvpdw_cosim.errors import DataError, FMUError, InputError
from pvpdw_cosim.fmi_binding import BOOLEAN, INTEGER, REAL, WARNING, Instance, Values, offers_early_return
from pvpdw_cosim.params import STATES
from pvpdw_cosim.simulate import MAX_SAMPLES, MAX_STEPS, MAX_TIME, RECORD_VARIABLES, json_record, make_record, read_fmu
from pvpdw_cosim.systems.ssp import System, extract_fmu, step_size, structure_problems

ORDERINGS = ("jacobi", "gauss-seidel")
PLANT_MODEL = "pvpdw_biped"
PLANT_INPUTS = ("dphi", "u1_ext", "u2_ext")
SECTION = ("theta1", "dtheta1", "dtheta2")
# The largest communication step: less than a tenth of a step period (Table I: 1.27 s), where the
# heel strike, seen at the next communication point and answered one step later (Jacobi),
# still falls in the step it belongs to; docs/systems.md shows the error up to this H.
MAX_COMM_STEP = 0.1
SECONDS_PER_STEP = 5.0   # a run asked for N heel strikes ends at 5 N + 10 s whatever happens
Schedule = Callable[[float], Mapping[tuple[str, str], float]]
OnStep = Callable[[dict], None]


def perturbed(state: Sequence[float], eps: float) -> list[float]:
    """`state` moved by eps in theta1, dtheta1 and dtheta2, with theta2 = -theta1 kept."""
    from pvpdw_cosim.params import check_state
    state = check_state(state)
    eps = _number("perturb", eps)
    th1 = state[0] + eps
    return [th1, -th1, state[2] + eps, state[3] + eps]


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class RunSize:
    """A checked request: communication step h, heel strikes, stop time, perturbation."""

    h: float
    steps: int | None
    stop: float | None
    perturb: float | None

    @property
    def horizon(self) -> float:
        """The simulated time the run ends at, at the latest."""
        by_steps = math.inf if self.steps is None else SECONDS_PER_STEP * self.steps + 10.0
        return min(by_steps, math.inf if self.stop is None else self.stop)


def check_run(h: object, steps: object = None, stop: object = None, perturb: object = None) -> RunSize:
    """The run's size, or InputError naming the argument, its value and the bound."""
    h = step_size(h, "the communication step H")
    if h > MAX_COMM_STEP:
        raise InputError(f"the communication step H = {h:g} s is longer than {MAX_COMM_STEP:g} s: "
                         "the FMUs exchange one heel strike per communication step, a step "
                         "period is about 1 s")
    if steps is None and stop is None:
        raise InputError("give a number of heel strikes (steps) or a stop time")
    if steps is not None:
        if isinstance(steps, bool) or not isinstance(steps, int):
            raise InputError(f"steps must be a whole number, got {steps!r}")
        if not 0 <= steps <= MAX_STEPS:
            raise InputError(f"steps = {steps} must be from 0 to {MAX_STEPS} (the heel strikes one run holds)")
    if stop is not None:
        stop = _number("the stop time", stop)
        if not 0 < stop <= MAX_TIME:
            raise InputError(f"the stop time {stop:g} s must be > 0 and at most {MAX_TIME:g} s")
    if perturb is not None:
        perturb = _number("perturb", perturb)
    size = RunSize(h, steps, stop, perturb)
    n = size.horizon / h
    if n > MAX_SAMPLES:
        raise InputError(f"a run to t = {size.horizon:g} s in communication steps of H = {h:g} s is "
                         f"{n:.3g} steps, more than {MAX_SAMPLES} (one run's limit); use a longer H "
                         "or a shorter run")
    return size


def _the_plant(where: str, models: Mapping[str, str]) -> str:
    """The one component (name -> model name) that is the biped, else InputError."""
    plants = [n for n, m in models.items() if m == PLANT_MODEL]
    if len(plants) != 1:
        raise InputError(f"{where}: needs exactly one {PLANT_MODEL} component, found {len(plants)}")
    return plants[0]


def checked(system: System) -> System:
    """`system`, refused with one line if it is no System or its structure is not sound
    (ssp.structure_problems: connections, connectors, bound values against the FMUs)."""
    if not isinstance(system, System):
        raise InputError(f"a master runs a System, not {type(system).__name__}")
    system.validate()
    problems = structure_problems(system)
    if problems:
        more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
        raise DataError(f"{system.label}: {problems[0]}{more}")
    return system


@dataclass
class CosimRun:
    """Per-heel-strike records of a system run and how it ended."""

    ordering: str
    step_size: float
    steps: list[dict] = field(default_factory=list)
    fell: bool = False
    reason: str | None = None
    end_time: float = 0.0
    start_state: tuple[float, ...] = ()
    interrupted: bool = False
    params: dict = field(default_factory=dict)   # the plant's bound values, its start state aside
    early_return: bool = False   # the biped returned early at each heel strike
    notice: str | None = None    # early return asked for but not offered

    def column(self, key: str) -> list:
        return [s[key] for s in self.steps]

    def to_dict(self) -> dict:
        return {"ordering": self.ordering, "step_size": self.step_size, "fell": self.fell,
                "reason": self.reason, "end_time": self.end_time,
                "start_state": list(self.start_state), "interrupted": self.interrupted,
                "params": self.params, "early_return": self.early_return, "notice": self.notice,
                "steps": [json_record(s) for s in self.steps]}


def short_run(count: int, steps: int | None, stop: float | None, t: float) -> str | None:
    """Why a run that did not fall ended before its `steps` heel strikes (None if it did not)."""
    if steps is None or count >= steps or (stop is not None and t >= stop - 1e-12):
        return None
    return (f"{count} of {steps} heel strikes by t = {t:g} s, where a run of {steps} ends "
            f"({SECONDS_PER_STEP:g} s a heel strike)")


def two_strikes(h: float, t: float, count: int, new: int) -> InputError:
    """The error of a communication step that held more than one heel strike."""
    return InputError(f"the communication step H = {h:g} s from t = {t - h:.6g} s held heel strikes "
                      f"{count + 1} to {new}: each heel strike needs a communication step of its own "
                      "(the controller acts once per heel strike); use a shorter H")


class _Unit:
    """One component: its FMU extracted and instantiated (fmi_binding.Instance), its
    variables by name (early return allowed if asked and offered)."""

    def __init__(self, name: str, fmu_path, messages: list, early_return: bool = False) -> None:
        self.name, self.inst, self.dir = name, None, None
        fmu_path = Path(fmu_path)
        self.md = read_fmu(fmu_path)
        if self.md.coSimulation is None:
            raise DataError(f"component {name}: {fmu_path.name} is not a co-simulation FMU")
        self.var = {v.name: v for v in self.md.modelVariables}
        self.dir = extract_fmu(fmu_path)
        try:
            self.inst = Instance(self.md, self.dir, name, lambda s, c, m: messages.append((name, s, m)),
                                 label=f"component {name}: {fmu_path.name}", early_return=early_return)
        except FMUError:   # instantiation refused: the FMU said why
            self.close()
            why = "; ".join(m for n, s, m in messages if n == name) or "no message from the FMU"
            raise FMUError(f"component {name}: fmi{self.md.fmiVersion[0]}Instantiate of {fmu_path.name} "
                           f"failed: {why}") from None
        except BaseException:
            self.close()
            raise

    def require(self, names: Sequence[str]) -> None:
        """InputError naming the first of `names` the FMU does not have."""
        for name in names:
            if name not in self.var:
                raise InputError(f"{self.name} ({self.md.modelName}) has no variable {name!r}")

    def values(self, names: Sequence[str], buf=None) -> Values:
        """The variables `names` (one kind) as one array call, through `buf` if given."""
        self.require(names)
        return Values(self.inst, names, buf)

    def set_value(self, name: str, value: float | int | bool) -> bool:
        """Set a variable by name; False if the FMU refused (its message is logged)."""
        self.require([name])
        kind = self.inst.kind(name)
        ok = {REAL: lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
              INTEGER: lambda x: isinstance(x, int) and not isinstance(x, bool) and abs(x) < 2**31,
              BOOLEAN: lambda x: isinstance(x, bool)}.get(kind)
        if ok is None or not ok(value):
            raise InputError(f"{self.name}.{name} = {value!r}: not a value of its type ({self.var[name].type})")
        return self.inst.set({name: value}) <= WARNING

    def close(self) -> None:
        if self.inst is not None:
            self.inst.free()
            self.inst = None
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None


class _Link:
    """The connections from one component to another of one FMI type: one array get into a
    buffer, one array set from it (from a copy between an FMI 2.0 Boolean, an int, and an
    FMI 3.0 one, a bool)."""

    def __init__(self, src: _Unit, dst: _Unit, pairs: list[tuple[str, str]]) -> None:
        self.src, self.dst = src, dst
        self.outs = src.values([a for a, _ in pairs])
        ins = [b for _, b in pairs]
        self.ins = dst.values(ins)
        if self.ins.buf._type_ is self.outs.buf._type_:
            self.ins = dst.values(ins, buf=self.outs.buf)
        self.read = self.outs.read

    def write(self) -> int:
        if self.ins.buf is not self.outs.buf:
            self.ins.buf[:] = self.outs.buf[:]
        return self.ins.write()


class Master:
    """Runs a System (from an .ssp: pvpdw_cosim.systems.ssp.SspFile(path).system)."""

    def __init__(self, system: System, ordering: str = "jacobi", order: Sequence[str] | None = None,
                 early_return: bool | None = None) -> None:
        """`early_return`: None uses it where the biped's FMU offers it (FMI 3.0), True asks
        for it (a `notice` says when the FMU does not offer it), False runs without it."""
        if not isinstance(ordering, str) or ordering not in ORDERINGS:
            raise InputError(f"unknown ordering {ordering!r}; choose from {', '.join(ORDERINGS)}")
        if early_return not in (None, True, False):
            raise InputError(f"early_return must be None, True or False, not {early_return!r}")
        self.system, self.ordering = checked(system), ordering
        self.messages: list[tuple[str, int, str]] = []
        self.units: dict[str, _Unit] = {}
        names = [c.name for c in system.components]
        if order is not None and (isinstance(order, str) or not isinstance(order, Sequence)
                                  or sorted(map(str, order)) != sorted(names)):
            raise InputError(f"order {order!r} is not a permutation of the components {names}")
        mds = {c.name: read_fmu(c.fmu) for c in system.components}
        self.plant = _the_plant(system.label, {n: md.modelName for n, md in mds.items()})
        plant_fmu = system.component(self.plant).fmu
        self.early_return = early_return is not False and offers_early_return(mds[self.plant])
        self.notice = None if self.early_return or early_return is not True else (
            f"{self.plant}: {Path(plant_fmu).name} is an FMI {mds[self.plant].fmiVersion} FMU that does not "
            "return early from a step: the run goes without early return, heel strikes seen at "
            "communication points")
        try:
            for c in system.components:
                self.units[c.name] = _Unit(c.name, c.fmu, self.messages,
                                           early_return=self.early_return and c.name == self.plant)
            self.order = list(order) if order else [self.plant] + [n for n in names if n != self.plant]
            groups: dict[tuple[str, str, str], list[tuple[str, str]]] = {}
            for a, ca_, b, cb in system.connections:
                groups.setdefault((a, b, self.units[a].inst.kind(ca_)), []).append((ca_, cb))
            self.links = [_Link(self.units[a], self.units[b], pairs) for (a, b, _), pairs in groups.items()]
            p = self.units[self.plant]
            p.require(STATES)   # the start state is read from, and set on, these
            self._count = p.values(["step_count"])
            self._rec = p.values(RECORD_VARIABLES)
            self._in_names = [n for n in PLANT_INPUTS if n in p.var]
            self._in = p.values(self._in_names)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for u in self.units.values():
            u.close()
        self.units = {}

    def __enter__(self) -> Master:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ plumbing
    def _fail(self, what: str) -> FMUError:
        bad = [f"{n}: {m}" for n, s, m in self.messages if s > WARNING]
        return FMUError(f"{what}" + (f": {bad[-1]}" if bad else ""))

    def _links_into(self, name: str) -> list[_Link]:
        return [ln for ln in self.links if ln.dst.name == name]

    def _transfer(self, links: Sequence[_Link]) -> None:
        """All outputs are read first, then all inputs set: no input set here changes an
        output read here (a feedthrough FMU is seen as it was after its step)."""
        for ln in links:
            if ln.read() > WARNING:
                raise self._fail(f"reading {ln.src.name} for {ln.dst.name} failed")
        for ln in links:
            if ln.write() > WARNING:
                raise self._fail(f"transfer {ln.src.name} -> {ln.dst.name} refused")

    def _read(self, values: Values, what: str) -> list:
        """The plant's `values` now (its `what`), or FMUError with the FMU's message."""
        if values.read() > WARNING:
            raise self._fail(f"{self.system.label}: reading {what} of {self.plant} failed")
        return values.buf[:]

    def _set(self, unit: _Unit, var: str, value: object, what: str) -> None:
        if not unit.set_value(var, value):
            raise self._fail(f"{self.system.label}: {unit.name} refused {what} {var} = {value!r}")

    def start_values(self, perturb: float | None = None) -> tuple[dict[str, dict], tuple[float, ...]]:
        """The bound values per component; with `perturb`, the plant's start state is moved
        off its bound (gait) state by EPS in each section coordinate (theta2 = -theta1)."""
        values = {c.name: dict(c.parameters) for c in self.system.components}
        plant = values[self.plant]
        state = [float(plant.get(n, self.units[self.plant].var[n].start)) for n in STATES]
        if perturb:
            state = perturbed(state, perturb)
            plant.update(zip(STATES, state, strict=False))
        return values, tuple(state)

    def plant_params(self) -> dict:
        """The plant's bound values other than its start state."""
        return {k: v for k, v in self.system.component(self.plant).parameters.items() if k not in STATES}

    def initialize(self, perturb: float | None = None) -> tuple[float, ...]:
        """Reset every FMU, apply the bound values and initialize the system (the FMUs check
        every value here); the plant's start state."""
        values, state = self.start_values(perturb)
        self.messages.clear()
        for name in self.order:
            u = self.units[name]
            u.inst.reset()
            for var, value in values[name].items():
                self._set(u, var, value, "the value")
        for name in self.order:
            self.units[name].inst.enter_initialization(0.0)
        for _ in self.order:   # propagate start values through the connections, as libcosim does
            self._transfer(self.links)
        for name in self.order:
            try:
                self.units[name].inst.exit_initialization()
            except Exception:
                raise self._fail(f"{self.system.label}: {name} refused to initialize") from None
        self._transfer(self.links)
        return state

    # ------------------------------------------------------------------ the run
    def run(self, h: float, steps: int | None = None, stop: float | None = None,
            perturb: float | None = None, schedule: Schedule | None = None,
            on_step: OnStep | None = None) -> CosimRun:
        """Co-simulate with communication step h until `steps` heel strikes or time `stop`
        (checked by check_run). Ctrl-C ends the run with the heel strikes so far
        (`interrupted`).

        `schedule(t)` gives values for unconnected inputs ((component, variable) -> value)
        held over the communication step from t (a torque pulse, say); `on_step(record)` is
        called at each heel strike.

        With early return (self.early_return) the biped steps first; when it returns at a
        heel strike the others get its outputs, step to the strike time and their outputs
        go to the biped (the controller's new dphi acts from the strike on); then the
        communication step goes on from there to its end. The first communication step is
        taken by the others first (Gauss-Seidel, the biped last), so what they make of the
        start state acts from t = 0, as what they make of a heel strike acts from it.
        """
        size = check_run(h, steps, stop, perturb)
        if schedule is not None and not callable(schedule):
            raise InputError(f"schedule must be a function of t, not {type(schedule).__name__}")
        if not self.units:
            raise InputError("the master is closed")
        h = size.h
        run = CosimRun(self.ordering, h, start_state=self.initialize(size.perturb),
                       params=self.plant_params(), early_return=self.early_return, notice=self.notice)
        n_max = math.inf if steps is None else steps
        t_stop = math.inf if stop is None else stop
        t_limit = size.horizon
        k, t, count = 0, 0.0, 0
        others = [n for n in self.order if n != self.plant]
        order = [self.plant] + others if self.early_return else self.order
        try:
            while count < n_max and t < t_stop - 1e-12 and t < t_limit - 1e-12:
                t_next = (k + 1) * h
                if schedule is not None and t == k * h:
                    self._apply(schedule, t)
                strike, t_end, fell_at = False, t_next, None
                first = self.early_return and k == 0 and t == 0.0
                for n in others + [self.plant] if first else order:
                    u = self.units[n]
                    if self.ordering == "gauss-seidel" or strike or first:
                        self._transfer(self._links_into(n))
                    if n == self.plant:   # the plant's inputs over this step, for the record
                        inputs_now = dict(zip(self._in_names, self._read(self._in, "the inputs"), strict=False))
                    # a whole step is h itself (as without early return), not t_next - t
                    ended, reached = self._step(n, t, h if t_end == t_next and t == k * h else t_end - t)
                    if ended:   # the biped ended the run (a fall)
                        fell_at = reached
                        break
                    if n == self.plant and u.inst.returned_early:   # a heel strike: the others step to it
                        if first:
                            raise InputError(f"the biped's first heel strike, at t = {reached:.6g} s, falls in "
                                             f"the first communication step (H = {h:g} s), which the "
                                             "other components take first; use a shorter H")
                        strike, t_end = True, reached
                ended = fell_at is not None
                if strike:   # the biped's new inputs from the strike on
                    self._transfer(self._links_into(self.plant))
                    t = t_end
                    if t_next - t <= 1e-12 * max(1.0, t_next):
                        k, t = k + 1, t_next
                else:
                    k += 1
                    t = t_next
                new = self._read(self._count, "the step count")[0]
                if new > count + 1 and not ended:
                    raise two_strikes(h, t, count, new)
                if new > count:
                    rec = make_record(self._read(self._rec, "the record"))
                    rec["step"] = new
                    rec.update(inputs_now)
                    run.steps.append(rec)
                    count = new
                    if on_step is not None:
                        on_step(rec)
                if ended:
                    run.fell = True
                    run.reason = next((m for n, s, m in reversed(self.messages)
                                       if n == self.plant and s >= WARNING),
                                      "the biped's step was discarded")
                    t = fell_at
                    break
                if self.ordering == "jacobi" and not strike:
                    self._transfer(self.links)
        except KeyboardInterrupt:
            run.interrupted = True
        if not (run.fell or run.interrupted):
            run.reason = short_run(count, steps, stop, t)
        run.end_time = t
        return run

    def _step(self, name: str, t: float, dt: float) -> tuple[bool, float]:
        """One doStep of component `name` from t: (the biped ended the run, the time reached);
        FMUError when the step failed or a component other than the biped ended the run."""
        inst = self.units[name].inst
        try:
            ended, reached = inst.do_step(t, dt)
            if not ended or name == self.plant:
                return ended, reached
        except FMUError:
            pass
        raise self._fail(f"fmi{inst.version}DoStep of {name} at t = {t:.9g} s failed")

    def _apply(self, schedule: Schedule, t: float) -> None:
        values = schedule(t)
        if not isinstance(values, Mapping):
            raise InputError(f"schedule({t:g}) must give a mapping (component, variable) -> value")
        for key, value in values.items():
            if not (isinstance(key, tuple) and len(key) == 2 and key[0] in self.units):
                raise InputError(f"schedule({t:g}): {key!r} is not (component, variable) of "
                                 f"{self.system.label}")
            self._set(self.units[key[0]], key[1], value, f"at t = {t:g} s")


def run_ssp(path, h: float, steps: int | None = None, stop: float | None = None,
            ordering: str = "jacobi", perturb: float | None = None,
            schedule: Schedule | None = None, on_step: OnStep | None = None,
            early_return: bool | None = None) -> CosimRun:
    """Read an .ssp and run it with the package's master (see Master and Master.run)."""
    from pvpdw_cosim.systems.ssp import SspFile
    check_run(h, steps, stop, perturb)
    with SspFile(path) as f, Master(f.system, ordering, early_return=early_return) as m:
        return m.run(h, steps=steps, stop=stop, perturb=perturb, schedule=schedule, on_step=on_step)
