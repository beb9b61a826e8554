"""The package's co-simulation master: a system of FMUs (an .ssp) over fmpy, fixed step.

Orderings of a communication step from t to t + H:

- jacobi: every FMU steps with the inputs set at t, then every connection is transferred
  (the outputs at t + H become the inputs for the next step). This is what libcosim's
  fixed-step algorithm does, and the initialization follows it too: in initialization mode
  the connections are transferred once per FMU, and once more after it.
- gauss-seidel: the FMUs step one after another (the plant first, by default); before its
  step an FMU gets the newest outputs of its sources, so a controller stepping after the
  plant sees the plant at t + H.

The plant is the component whose FMU is the biped; one record is written per heel strike,
with the keys of `pvpdw gait --json`'s steps (simulate.STEP_FIELDS and state_plus), and the
biped's inputs over the communication step that held the heel strike (dphi, u1_ext, u2_ext).
"""
from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from ctypes import c_double, c_int, c_uint
from dataclasses import dataclass, field

import fmpy
from fmpy.fmi2 import FMU2Slave, fmi2Discard, fmi2True, fmi2Warning

from pvpdw_cosim.errors import FMUError, InputError
from pvpdw_cosim.fmi_logging import make_callbacks, release
from pvpdw_cosim.params import STATES
from pvpdw_cosim.simulate import RECORD_VARIABLES, json_record, make_record
from pvpdw_cosim.systems.ssp import System

ORDERINGS = ("jacobi", "gauss-seidel")
PLANT_MODEL = "pvpdw_biped"
PLANT_INPUTS = ("dphi", "u1_ext", "u2_ext")
SECTION = ("theta1", "dtheta1", "dtheta2")
Schedule = Callable[[float], Mapping[tuple[str, str], float]]


def perturbed(state: Sequence[float], eps: float) -> list[float]:
    """`state` moved by eps in theta1, dtheta1 and dtheta2, with theta2 = -theta1 kept."""
    th1 = state[0] + eps
    return [th1, -th1, state[2] + eps, state[3] + eps]


def _the_plant(where: str, models: Mapping[str, str]) -> str:
    """The one component (name -> model name) that is the biped, else InputError."""
    plants = [n for n, m in models.items() if m == PLANT_MODEL]
    if len(plants) != 1:
        raise InputError(f"{where}: needs exactly one {PLANT_MODEL} component, found {len(plants)}")
    return plants[0]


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

    def column(self, key: str) -> list:
        return [s[key] for s in self.steps]

    def to_dict(self) -> dict:
        return {"ordering": self.ordering, "step_size": self.step_size, "fell": self.fell,
                "reason": self.reason, "end_time": self.end_time,
                "start_state": list(self.start_state),
                "steps": [json_record(s) for s in self.steps]}


class _Unit:
    """One component's FMU instance, with value references by name and direct C calls."""

    def __init__(self, name: str, fmu_path, messages: list) -> None:
        self.name = name
        self.md = fmpy.read_model_description(str(fmu_path))
        self.dir = fmpy.extract(str(fmu_path))
        self.var = {v.name: v for v in self.md.modelVariables}
        self._callbacks, self._key = make_callbacks(lambda s, c, m: messages.append((name, s, m)))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._callbacks)
        dll = self.fmu.dll
        self.c = self.fmu.component
        self.do_step = dll.fmi2DoStep
        self.get = {"Real": dll.fmi2GetReal, "Integer": dll.fmi2GetInteger, "Boolean": dll.fmi2GetBoolean}
        self.set = {"Real": dll.fmi2SetReal, "Integer": dll.fmi2SetInteger, "Boolean": dll.fmi2SetBoolean}

    def vr(self, name: str) -> int:
        try:
            return self.var[name].valueReference
        except KeyError:
            raise InputError(f"{self.name} ({self.md.modelName}) has no variable {name!r}") from None

    def set_value(self, name: str, value: float | int | bool) -> None:
        v = self.var.get(name)
        if v is None:
            raise InputError(f"{self.name} ({self.md.modelName}) has no variable {name!r}")
        if v.type == "Boolean":
            self.fmu.setBoolean([v.valueReference], [bool(value)])
        elif v.type == "Integer":
            self.fmu.setInteger([v.valueReference], [int(value)])
        else:
            self.fmu.setReal([v.valueReference], [float(value)])

    def close(self) -> None:
        self.fmu.freeInstance()
        release(self._key)
        shutil.rmtree(self.dir, ignore_errors=True)


class _Link:
    """The connections from one component to another of one FMI type, as array calls."""

    CTYPE = {"Real": c_double, "Integer": c_int, "Boolean": c_int}

    def __init__(self, src: _Unit, dst: _Unit, vtype: str, pairs: list[tuple[str, str]]) -> None:
        self.src, self.dst, self.n = src, dst, len(pairs)
        self.src_vr = (c_uint * self.n)(*[src.vr(a) for a, _ in pairs])
        self.dst_vr = (c_uint * self.n)(*[dst.vr(b) for _, b in pairs])
        self.buf = (self.CTYPE[vtype] * self.n)()
        self._get, self._set = src.get[vtype], dst.set[vtype]
        self.dst_names = [b for _, b in pairs]

    def read(self) -> int:
        return self._get(self.src.c, self.src_vr, self.n, self.buf)

    def write(self) -> int:
        return self._set(self.dst.c, self.dst_vr, self.n, self.buf)


class Master:
    """Runs a System (from an .ssp: pvpdw_cosim.systems.ssp.SspFile(path).system)."""

    def __init__(self, system: System, ordering: str = "jacobi", order: Sequence[str] | None = None) -> None:
        if ordering not in ORDERINGS:
            raise InputError(f"unknown ordering {ordering!r}; choose from {', '.join(ORDERINGS)}")
        self.system, self.ordering = system, ordering
        self.messages: list[tuple[str, int, str]] = []
        self.units: dict[str, _Unit] = {}
        try:
            for c in system.components:
                self.units[c.name] = _Unit(c.name, c.fmu, self.messages)
            self.plant = _the_plant(f"system {system.name}",
                                    {n: u.md.modelName for n, u in self.units.items()})
            names = [c.name for c in system.components]
            self.order = list(order) if order else [self.plant] + [n for n in names if n != self.plant]
            if sorted(self.order) != sorted(names):
                raise InputError(f"order {self.order} is not a permutation of the components {names}")
            groups: dict[tuple[str, str, str], list[tuple[str, str]]] = {}
            for a, ca_, b, cb in system.connections:
                if a not in self.units or b not in self.units:
                    raise InputError(f"connection {a}.{ca_} -> {b}.{cb} names no component of the system")
                vtype = self.units[a].var[ca_].type if ca_ in self.units[a].var else None
                if vtype is None or cb not in self.units[b].var:
                    raise InputError(f"connection {a}.{ca_} -> {b}.{cb} names no variable")
                groups.setdefault((a, b, vtype), []).append((ca_, cb))
            self.links = [_Link(self.units[a], self.units[b], t, pairs)
                          for (a, b, t), pairs in groups.items()]
        except BaseException:
            self.close()
            raise
        p = self.units[self.plant]
        self._count_vr = (c_uint * 1)(p.vr("step_count"))
        self._count = (c_int * 1)()
        rec = [p.vr(n) for n in RECORD_VARIABLES]
        self._rec_vr = (c_uint * len(rec))(*rec)
        self._rec = (c_double * len(rec))()
        inputs = [n for n in PLANT_INPUTS if n in p.var]
        self._in_names = inputs
        self._in_vr = (c_uint * len(inputs))(*[p.vr(n) for n in inputs])
        self._in = (c_double * len(inputs))()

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
        bad = [f"{n}: {m}" for n, s, m in self.messages if s > fmi2Warning]
        return FMUError(f"{what}" + (f": {bad[-1]}" if bad else ""))

    def _links_into(self, name: str) -> list[_Link]:
        return [ln for ln in self.links if ln.dst.name == name]

    def _transfer(self, links: Sequence[_Link]) -> None:
        """All outputs are read first, then all inputs set: no input set here changes an
        output read here (a feedthrough FMU is seen as it was after its step)."""
        for ln in links:
            if ln.read() > fmi2Warning:
                raise self._fail(f"reading {ln.src.name} for {ln.dst.name} failed")
        for ln in links:
            if ln.write() > fmi2Warning:
                raise self._fail(f"transfer {ln.src.name} -> {ln.dst.name} refused")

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

    # ------------------------------------------------------------------ the run
    def run(self, h: float, steps: int | None = None, stop: float | None = None,
            perturb: float | None = None, schedule: Schedule | None = None,
            max_time: float | None = None) -> CosimRun:
        """Co-simulate with communication step h until `steps` heel strikes or time `stop`.

        `schedule(t)` gives values for unconnected inputs ((component, variable) -> value)
        held over the communication step from t (a torque pulse, say).
        """
        if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
            raise InputError(f"the communication step must be a positive number of seconds, got {h!r}")
        if steps is None and stop is None:
            raise InputError("give a number of steps or a stop time")
        if steps is not None and steps < 0:
            raise InputError(f"steps must be >= 0, got {steps}")
        if stop is not None and not stop > 0:
            raise InputError(f"the stop time must be positive, got {stop}")
        values, state = self.start_values(perturb)
        run = CosimRun(self.ordering, float(h), start_state=state)
        self.messages.clear()
        for name in self.order:
            u = self.units[name]
            u.fmu.reset()
            for var, value in values[name].items():
                u.set_value(var, value)
            u.fmu.setupExperiment(startTime=0.0)
        for name in self.order:
            self.units[name].fmu.enterInitializationMode()
        for _ in self.order:   # propagate start values through the connections, as libcosim does
            self._transfer(self.links)
        for name in self.order:
            try:
                self.units[name].fmu.exitInitializationMode()
            except Exception:
                raise self._fail(f"{name} refused to initialize") from None
        self._transfer(self.links)
        n_max = math.inf if steps is None else steps
        t_stop = math.inf if stop is None else stop
        t_limit = max_time if max_time is not None else (t_stop if stop is not None else 5.0 * n_max + 10)
        k, t, count = 0, 0.0, 0
        p = self.units[self.plant]
        while count < n_max and t < t_stop - 1e-12 and t < t_limit:
            if schedule is not None:
                for (comp, var), value in schedule(t).items():
                    self.units[comp].set_value(var, value)
            statuses = {}
            for n in self.order:
                if self.ordering == "gauss-seidel":
                    self._transfer(self._links_into(n))
                if n == self.plant:   # the plant's inputs over this step, for the record
                    p.get["Real"](p.c, self._in_vr, len(self._in_names), self._in)
                    inputs_now = dict(zip(self._in_names, self._in[:], strict=False))
                statuses[n] = self.units[n].do_step(self.units[n].c, t, h, fmi2True)
                if statuses[n] == fmi2Discard:
                    break
            k += 1
            t = k * h
            if any(s > fmi2Warning and s != fmi2Discard for s in statuses.values()):
                bad = [n for n, s in statuses.items() if s > fmi2Warning and s != fmi2Discard]
                raise self._fail(f"fmi2DoStep of {bad[0]} at t = {t - h:.9g} s failed")
            p.get["Integer"](p.c, self._count_vr, 1, self._count)
            new = self._count[0]
            if new > count:
                p.get["Real"](p.c, self._rec_vr, len(self._rec), self._rec)
                rec = make_record(self._rec[:])
                rec["step"] = new
                rec.update(inputs_now)
                if new > count + 1:
                    rec["missed"] = new - count - 1
                run.steps.append(rec)
                count = new
            if statuses.get(self.plant) == fmi2Discard:
                run.fell = True
                run.reason = next((m for n, s, m in reversed(self.messages)
                                   if n == self.plant and s >= fmi2Warning),
                                  "the biped's step was discarded")
                t = p.fmu.getRealStatus(2)
                break
            if self.ordering == "jacobi":
                self._transfer(self.links)
        run.end_time = t
        return run


def run_ssp(path, h: float, steps: int | None = None, stop: float | None = None,
            ordering: str = "jacobi", perturb: float | None = None,
            schedule: Schedule | None = None) -> CosimRun:
    """Read an .ssp and run it with the package's master (see Master.run)."""
    from pvpdw_cosim.systems.ssp import SspFile
    with SspFile(path) as f, Master(f.system, ordering) as m:
        return m.run(h, steps=steps, stop=stop, perturb=perturb, schedule=schedule)


def run_libcosim(path, h: float, steps: int | None = None, stop: float | None = None,
                 perturb: float | None = None) -> CosimRun:
    """Run an .ssp with libcosim (libcosimpy's CosimExecution.from_ssp_file, fixed step h,
    rounded to whole nanoseconds), recording the plant's heel strikes like Master.run.

    libcosim applies the .ssd's parameter values to parameters and inputs only; the plant's
    start state (bound too, FMI locals) is applied here with real_initial_value, as is the
    perturbation.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from pvpdw_cosim.systems.ssp import SspFile
    log_output_level(CosimLogLevel.ERROR)
    step_ns = int(round(h * 1e9))
    if not (math.isfinite(h) and step_ns > 0):
        raise InputError(f"the communication step must be at least 1 ns, got {h!r}")
    with SspFile(path) as f:
        mds = {c.name: fmpy.read_model_description(str(c.fmu)) for c in f.system.components}
        name = _the_plant(str(path), {n: md.modelName for n, md in mds.items()})
        plant = f.system.component(name)
        md = mds[name]
        vr = {v.name: v.valueReference for v in md.modelVariables}
        start = {v.name: v.start for v in md.modelVariables}
        state = [float(plant.parameters.get(n, start[n])) for n in STATES]
        if perturb:
            state = perturbed(state, perturb)
        ex = CosimExecution.from_ssp_file(str(f.path.resolve()), step_size=step_ns)
        index = ex.slave_index_from_instance_name(plant.name)
        for n, x in zip(STATES, state, strict=False):
            if not ex.real_initial_value(index, vr[n], x):
                raise FMUError(f"libcosim refused the start value {n} = {x}")
        observer = CosimObserver.create_last_value()
        ex.add_observer(observer=observer)
        run = CosimRun("libcosim", step_ns * 1e-9, start_state=tuple(state))
        inputs = [n for n in PLANT_INPUTS if n in vr]
        n_max = math.inf if steps is None else steps
        t_stop = math.inf if stop is None else stop
        k, count, prev_inputs = 0, 0, None
        try:
            while count < n_max and k * step_ns * 1e-9 < min(t_stop, 5.0 * n_max + 10) - 1e-12:
                if not ex.step():
                    run.fell = True
                    run.reason = f"libcosim: {ex.status()}"
                    break
                k += 1
                now = observer.last_real_values(index, [vr[n] for n in inputs])
                now_inputs = dict(zip(inputs, now, strict=False))
                new = observer.last_integer_values(index, [vr["step_count"]])[0]
                if new > count:
                    rec = make_record(observer.last_real_values(index, [vr[n] for n in RECORD_VARIABLES]))
                    rec["step"] = new
                    rec.update(prev_inputs or now_inputs)
                    run.steps.append(rec)
                    count = new
                prev_inputs = now_inputs
        finally:
            ex.stop()
        run.end_time = k * step_ns * 1e-9
        del observer, ex
    return run
