"""The package's one binding of an FMU's co-simulation interface, FMI 2.0 and FMI 3.0.

`Instance` opens an extracted FMU's binary through fmpy (FMU2Slave or FMU3Slave) and makes
the calls a master's loop repeats straight to the binary with buffers made once (fmpy's
wrappers cost more than the FMU's own work for a step: see benchmarks/). Both versions are
seen the same way: `do_step` answers (ended, time reached), where an FMI 2 fmi2Discard and
an FMI 3 terminateSimulation both end the run at fmi*LastSuccessfulTime, and an FMI 3 FMU
that may return early (mightReturnEarlyFromDoStep) does so at each heel strike.

FMI2_SIGNATURES are the exact C signatures of the 44 FMI 2.0 functions, for the conformance
checks that call them raw, with arguments fmpy would never pass (NULL pointers, NaN).
"""
from __future__ import annotations

import ctypes
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from ctypes import POINTER, byref, c_char, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from functools import partial
from pathlib import Path

from pvpdw_cosim.errors import DataError, FMUError
from pvpdw_cosim.fmi_logging import make_callbacks, release

OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)   # the status codes of both versions
ME, CS = 0, 1
REAL, INTEGER, BOOLEAN = "Real", "Integer", "Boolean"   # a variable's kind, either version
KIND = {"Real": REAL, "Float64": REAL, "Integer": INTEGER, "Int32": INTEGER, "Boolean": BOOLEAN}
Sink = Callable[[int, str, str], None]   # (status, category, message)


class EventInfo(ctypes.Structure):
    _fields_ = [("newDiscreteStatesNeeded", c_int), ("terminateSimulation", c_int),
                ("nominalsOfContinuousStatesChanged", c_int),
                ("valuesOfContinuousStatesChanged", c_int), ("nextEventTimeDefined", c_int),
                ("nextEventTime", c_double)]


PC = POINTER(c_char)
FMI2_SIGNATURES = {
    "fmi2GetTypesPlatform": (c_char_p, []),
    "fmi2GetVersion": (c_char_p, []),
    "fmi2Instantiate": (c_void_p, [c_char_p, c_int, c_char_p, c_char_p, c_void_p, c_int, c_int]),
    "fmi2FreeInstance": (None, [c_void_p]),
    "fmi2SetDebugLogging": (c_int, [c_void_p, c_int, c_size_t, POINTER(c_char_p)]),
    "fmi2SetupExperiment": (c_int, [c_void_p, c_int, c_double, c_double, c_int, c_double]),
    "fmi2EnterInitializationMode": (c_int, [c_void_p]),
    "fmi2ExitInitializationMode": (c_int, [c_void_p]),
    "fmi2Terminate": (c_int, [c_void_p]),
    "fmi2Reset": (c_int, [c_void_p]),
    "fmi2GetReal": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)]),
    "fmi2GetInteger": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2GetBoolean": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2GetString": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_char_p)]),
    "fmi2SetReal": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)]),
    "fmi2SetInteger": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2SetBoolean": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)]),
    "fmi2SetString": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_char_p)]),
    "fmi2GetFMUstate": (c_int, [c_void_p, POINTER(c_void_p)]),
    "fmi2SetFMUstate": (c_int, [c_void_p, c_void_p]),
    "fmi2FreeFMUstate": (c_int, [c_void_p, POINTER(c_void_p)]),
    "fmi2SerializedFMUstateSize": (c_int, [c_void_p, c_void_p, POINTER(c_size_t)]),
    "fmi2SerializeFMUstate": (c_int, [c_void_p, c_void_p, PC, c_size_t]),
    "fmi2DeSerializeFMUstate": (c_int, [c_void_p, PC, c_size_t, POINTER(c_void_p)]),
    "fmi2GetDirectionalDerivative": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_uint),
                                             c_size_t, POINTER(c_double), POINTER(c_double)]),
    "fmi2EnterEventMode": (c_int, [c_void_p]),
    "fmi2NewDiscreteStates": (c_int, [c_void_p, POINTER(EventInfo)]),
    "fmi2EnterContinuousTimeMode": (c_int, [c_void_p]),
    "fmi2CompletedIntegratorStep": (c_int, [c_void_p, c_int, POINTER(c_int), POINTER(c_int)]),
    "fmi2SetTime": (c_int, [c_void_p, c_double]),
    "fmi2SetContinuousStates": (c_int, [c_void_p, POINTER(c_double), c_size_t]),
    "fmi2GetDerivatives": (c_int, [c_void_p, POINTER(c_double), c_size_t]),
    "fmi2GetEventIndicators": (c_int, [c_void_p, POINTER(c_double), c_size_t]),
    "fmi2GetContinuousStates": (c_int, [c_void_p, POINTER(c_double), c_size_t]),
    "fmi2GetNominalsOfContinuousStates": (c_int, [c_void_p, POINTER(c_double), c_size_t]),
    "fmi2SetRealInputDerivatives": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int), POINTER(c_double)]),
    "fmi2GetRealOutputDerivatives": (c_int, [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int), POINTER(c_double)]),
    "fmi2DoStep": (c_int, [c_void_p, c_double, c_double, c_int]),
    "fmi2CancelStep": (c_int, [c_void_p]),
    "fmi2GetStatus": (c_int, [c_void_p, c_int, POINTER(c_int)]),
    "fmi2GetRealStatus": (c_int, [c_void_p, c_int, POINTER(c_double)]),
    "fmi2GetIntegerStatus": (c_int, [c_void_p, c_int, POINTER(c_int)]),
    "fmi2GetBooleanStatus": (c_int, [c_void_p, c_int, POINTER(c_int)]),
    "fmi2GetStringStatus": (c_int, [c_void_p, c_int, POINTER(c_char_p)]),
}


def load_library(path: str | Path) -> tuple[ctypes.CDLL, dict[str, ctypes._CFuncPtr]]:
    """(library, {name: function}) with every FMI 2.0 function bound to its signature;
    AttributeError names a function the binary does not export."""
    lib = ctypes.CDLL(str(path))
    functions = {}
    for name, (res, args) in FMI2_SIGNATURES.items():
        f = getattr(lib, name)
        f.restype = res
        f.argtypes = args
        functions[name] = f
    return lib, functions


def _unchecked(dll, name: str):
    """`name` of `dll` as a function returning an int status that takes ctypes objects as
    they are (no argtypes; a fresh function object, fmpy's checked one stays as it is)."""
    f = dll[name]
    f.restype, f.argtypes = c_int, None
    return f


def offers_early_return(md) -> bool:
    """Whether the FMU (fmpy's model description) may return early from a co-simulation
    step: FMI 3.0 with mightReturnEarlyFromDoStep."""
    return str(md.fmiVersion).startswith("3") and bool(md.coSimulation.mightReturnEarlyFromDoStep)


class Values:
    """Variables of one kind of an Instance as one array call: `read()` fills `buf`,
    `write()` sets from it; both return the FMI status. `buf` may be shared with another
    Values (a connection copies through it)."""

    def __init__(self, inst: Instance, names: Sequence[str], buf=None) -> None:
        kinds = {inst.kind(n) for n in names}
        if len(kinds) > 1:
            raise FMUError(f"{inst.label}: {', '.join(names)} are not of one kind")
        self.kind = kinds.pop() if kinds else REAL
        n = self.n = len(names)
        self.vr = (c_uint * n)(*[inst.vr(x) for x in names])
        ctype = c_double if self.kind == REAL else ctypes.c_bool if (self.kind, inst.version) == (BOOLEAN, 3) else c_int
        self.buf = buf if buf is not None else (ctype * n)()
        # read() fills buf, write() sets from it; each the FMI status (FMI 3 also takes nValues)
        size = c_size_t(n)
        tail = (size,) if inst.version == 3 else ()
        self.read = partial(inst.unchecked[f"get {self.kind}"], inst.handle, self.vr, size, self.buf, *tail)
        self.write = partial(inst.unchecked[f"set {self.kind}"], inst.handle, self.vr, size, self.buf, *tail)

    def values(self) -> list:
        """The values read now (raises FMUError when the FMU refuses)."""
        if self.read() > WARNING:
            raise FMUError("the FMU refused to give its values")
        return self.buf[:]


class Instance:
    """One co-simulation instance of an extracted FMU (`md`: fmpy's model description,
    `unzip`: the folder); its log messages go to `sink`. FMI 3 instances allow early return
    when the FMU offers it and `early_return` does not say no (the `early_return` attribute)."""

    def __init__(self, md, unzip: str | Path, name: str, sink: Sink, logging: bool = False,
                 label: str | None = None, early_return: bool = True) -> None:
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave
        self.md, self.label, self.fmu, self._key = md, label or name, None, None
        self.version = 3 if str(md.fmiVersion).startswith("3") else 2
        self.var = {v.name: v for v in md.modelVariables}
        self.early_return = early_return and offers_early_return(md)
        self.returned_early = False   # the last do_step stopped early (at an event), the run goes on
        cls = FMU3Slave if self.version == 3 else FMU2Slave
        cwd = os.getcwd()
        try:   # fmpy changes into the binary's folder and does not come back when it fails
            fmu = cls(guid=md.guid, unzipDirectory=str(unzip), instanceName=name,
                      modelIdentifier=md.coSimulation.modelIdentifier)
        except Exception as e:
            why = str(e).splitlines()[0].replace(f"{unzip}/", "")
            raise DataError(f"{self.label} has no loadable binary for this platform ({why[:300]})") from None
        finally:
            os.chdir(cwd)
        try:
            if self.version == 3:
                self._log = lambda env, s, c, m: sink(s, c.decode(errors="replace"), m.decode(errors="replace"))
                fmu.instantiate(loggingOn=logging, logMessage=self._log, earlyReturnAllowed=self.early_return)
            else:
                self._callbacks, self._key = make_callbacks(sink)
                fmu.instantiate(callbacks=self._callbacks, loggingOn=logging)
        except Exception:   # fmpy says only "Failed to instantiate"; the FMU said why (sink)
            fmu.freeLibrary()
            self._release()
            raise FMUError(f"{self.label}: fmi{self.version}Instantiate failed") from None
        self.fmu, self.c, dll = fmu, fmu.component, fmu.dll
        self._single: dict[str, Values] = {}
        p = "fmi3" if self.version == 3 else "fmi2"
        names = ({REAL: "Float64", INTEGER: "Int32", BOOLEAN: "Boolean"} if self.version == 3 else
                 {REAL: "Real", INTEGER: "Integer", BOOLEAN: "Boolean"})
        # The calls a loop repeats, without argtypes: their arguments are made as ctypes objects
        # once, so ctypes does not check and convert each (that was a third of the Python work
        # per heel strike, measured with callgrind).
        self.handle = c_void_p(self.c)
        self.unchecked = {f"{op} {k}": _unchecked(dll, f"{p}{op.title()}{n}") for k, n in names.items()
                          for op in ("get", "set")}
        self._do_step = _unchecked(dll, f"{p}DoStep")
        self._get_state = _unchecked(dll, f"{p}Get{'FMUState' if self.version == 3 else 'FMUstate'}")
        self._t, self._h, self._true = c_double(), c_double(), (ctypes.c_bool if self.version == 3 else c_int)(1)
        if self.version == 3:
            flags = [ctypes.c_bool() for _ in range(3)]   # eventHandlingNeeded, terminate, earlyReturn
            self._terminate, self._early = flags[1], flags[2]
            self._refs = tuple(byref(f) for f in flags)
            self._t_last = c_double()
            self._t_ref = byref(self._t_last)

    # ------------------------------------------------------------------ variables
    def vr(self, name: str) -> int:
        try:
            return self.var[name].valueReference
        except KeyError:
            raise FMUError(f"{self.label} ({self.md.modelName}) has no variable {name!r}") from None

    def kind(self, name: str) -> str:
        """REAL, INTEGER or BOOLEAN (FMI 3's Float64 and Int32 are REAL and INTEGER)."""
        return KIND.get(self.var[name].type, self.var[name].type) if name in self.var else self.vr(name)

    def values(self, names: Sequence[str]) -> Values:
        """The variables `names` (one kind) as one array call."""
        return Values(self, names)

    def _one(self, name: str) -> Values:
        v = self._single.get(name)
        if v is None:
            v = self._single[name] = Values(self, [name])
        return v

    def set(self, values: Mapping[str, float | int | bool]) -> int:
        """Set variables by name (each converted to its kind); the worst FMI status."""
        worst = OK
        for name, value in values.items():
            v = self._one(name)
            v.buf[0] = float(value) if v.kind == REAL else int(value)
            worst = max(worst, v.write())
        return worst

    def get(self, names: Iterable[str]) -> list:
        """The values of `names` (any kinds), in order."""
        return [self._one(n).values()[0] for n in names]

    # ------------------------------------------------------------------ life cycle
    def initialize(self, start_time: float = 0.0) -> None:
        """Set up the experiment and pass through initialization mode (into step mode);
        FMUError when the FMU refuses. A master that exchanges values in initialization
        mode calls the two halves itself."""
        self.enter_initialization(start_time)
        self.exit_initialization()

    def enter_initialization(self, start_time: float = 0.0) -> None:
        self._call(lambda: self.fmu.enterInitializationMode(startTime=start_time) if self.version == 3 else
                   (self.fmu.setupExperiment(startTime=start_time), self.fmu.enterInitializationMode()))

    def exit_initialization(self) -> None:
        self._call(self.fmu.exitInitializationMode)

    def _call(self, call: Callable[[], object]) -> None:
        from fmpy.fmi1 import FMICallException
        try:
            call()
        except FMICallException:
            raise FMUError(f"{self.label}: the FMU refused the initial values") from None

    def reset(self) -> None:
        self.fmu.reset()

    def do_step(self, t: float, h: float) -> tuple[bool, float]:
        """One communication step from t, of at most h: (ended, the time reached). An FMI 3
        FMU with early return stops at its event (a heel strike: `returned_early`, while
        the run goes on); a run that ended (FMI 2:
        fmi2Discard, FMI 3: terminateSimulation) reached its last successful time. FMUError
        on an error status."""
        if self.version == 2:
            self._t.value, self._h.value = t, h
            status = self._do_step(self.handle, self._t, self._h, self._true)
            if status == DISCARD:
                return True, self.fmu.getRealStatus(2)   # fmi2LastSuccessfulTime
            if status > WARNING:
                raise FMUError(f"{self.label}: fmi2DoStep returned status {status}")
            return False, t + h
        self._t.value, self._h.value = t, h
        status = self._do_step(self.handle, self._t, self._h, self._true, *self._refs, self._t_ref)
        if status > WARNING:
            raise FMUError(f"{self.label}: fmi3DoStep returned status {status}")
        ended, early = self._terminate.value, self._early.value
        self.returned_early = early and not ended
        return ended, (self._t_last.value if ended or early else t + h)

    def save_state(self, state=None):
        """The FMU state now, into the buffer of `state` when there is one (the FMU reuses it)."""
        if state is None:
            return self.fmu.getFMUState() if self.version == 3 else self.fmu.getFMUstate()
        self._get_state(self.handle, byref(state))
        return state

    def restore_state(self, state) -> None:
        (self.fmu.setFMUState if self.version == 3 else self.fmu.setFMUstate)(state)

    def free_state(self, state) -> None:
        (self.fmu.freeFMUState if self.version == 3 else self.fmu.freeFMUstate)(state)

    def _release(self) -> None:
        if self._key is not None:
            release(self._key)
            self._key = None

    def free(self) -> None:
        """Free the instance and unload its binary (twice is fine)."""
        if self.fmu is not None:
            self.fmu.freeInstance()
            self.fmu = None
        self._release()
