"""The FMI calls the package's master makes on one co-simulation FMU, for FMI 2.0 and 3.0.

Each class is the only place that talks to its FMU's library: instantiate, reset, initialize,
step, get and set by value reference, free. The master sees one interface: kinds of values
are "Real", "Integer", "Boolean" (FMI 3.0's Float64 and Int32 are Real and Integer), a step
is `do_step(t, h) -> Step`, and a status is FMI's number (OK 0, Warning 1, Discard 2,
Error 3, the same in both versions). The per-step calls go straight to the library with
buffers made once (fmpy's wrappers cost more than the biped's own work per step).

FMI 3.0 co-simulation is instantiated with early return allowed when the master asks for it
and the FMU offers it (mightReturnEarlyFromDoStep), without event mode: the FMU applies an
event (the biped's heel strike) inside fmi3DoStep and returns at its time.
"""
from __future__ import annotations

from ctypes import byref, c_bool, c_double, c_int, c_int32
from dataclasses import dataclass

from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64

from pvpdw_cosim.fmi_logging import make_callbacks, release

KIND_OF_TYPE = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean",
                "Float64": "Real", "Int32": "Integer"}
DISCARD, WARNING = 2, 1


@dataclass(frozen=True)
class Step:
    """How a doStep ended: its status, the time it reached, and whether the FMU returned
    before the end of the step (early) or asked to end the run (terminate)."""

    status: int
    time: float
    early: bool = False
    terminate: bool = False


def offers_early_return(md) -> bool:
    """Whether the FMU (its model description) may return early from a co-simulation step."""
    return md.fmiVersion.startswith("3") and bool(getattr(md.coSimulation, "mightReturnEarlyFromDoStep", False))


class _Calls:
    """What both versions share: the library loaded by fmpy's slave class, the life cycle."""

    SLAVE: type = FMU2Slave
    version = 0

    def __init__(self, md, unzipped: str, name: str) -> None:
        """Load the FMU's library (fmpy raises if there is none for this platform)."""
        self.fmu = self.SLAVE(guid=md.guid, unzipDirectory=unzipped,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)

    def reset(self) -> None:
        self.fmu.reset()

    def exit_initialization(self) -> None:
        self.fmu.exitInitializationMode()

    def free(self) -> None:
        if self.fmu is not None and getattr(self.fmu, "component", None):
            self.fmu.freeInstance()
        elif self.fmu is not None:
            self.fmu.freeLibrary()
        self.fmu = None


class Fmi2Calls(_Calls):
    """An FMI 2.0 co-simulation instance (fmpy's FMU2Slave, the log through fmi_logging)."""

    version = 2
    CTYPES = {"Real": c_double, "Integer": c_int, "Boolean": c_int}
    _key = None

    def instantiate(self, sink, early_return: bool = False) -> None:
        """fmi2Instantiate, log messages to sink(status, category, message); raises if refused."""
        self._callbacks, self._key = make_callbacks(sink)
        try:
            self.fmu.instantiate(callbacks=self._callbacks)
        except Exception:
            self.free()
            raise
        dll, self.c = self.fmu.dll, self.fmu.component
        self._do_step = dll.fmi2DoStep
        self.get = {"Real": dll.fmi2GetReal, "Integer": dll.fmi2GetInteger, "Boolean": dll.fmi2GetBoolean}
        self.set = {"Real": dll.fmi2SetReal, "Integer": dll.fmi2SetInteger, "Boolean": dll.fmi2SetBoolean}

    def enter_initialization(self, t0: float) -> None:
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()

    def do_step(self, t: float, h: float) -> Step:
        status = self._do_step(self.c, t, h, 1)
        if status == DISCARD:   # the FMU ended the run: where it stopped (fmi2LastSuccessfulTime)
            return Step(status, self.fmu.getRealStatus(2), terminate=True)
        return Step(status, t + h)

    def free(self) -> None:
        super().free()
        if self._key is not None:
            release(self._key)
            self._key = None


class Fmi3Calls(_Calls):
    """An FMI 3.0 co-simulation instance (fmpy's FMU3Slave for the life cycle)."""

    SLAVE = FMU3Slave
    version = 3
    CTYPES = {"Real": c_double, "Integer": c_int32, "Boolean": c_bool}

    def instantiate(self, sink, early_return: bool = False) -> None:
        """fmi3InstantiateCoSimulation, log messages to sink(status, category, message),
        early return allowed if asked; raises if refused."""
        def log(env, status, category, message) -> None:
            sink(status, category.decode(errors="replace"), message.decode(errors="replace"))
        try:
            self.fmu.instantiate(eventModeUsed=False, earlyReturnAllowed=early_return, logMessage=log)
        except Exception:
            self.free()
            raise
        dll, self.c = self.fmu.dll, self.fmu.component
        self._do_step = dll.fmi3DoStep
        self._flags = [fmi3Boolean() for _ in range(3)]
        self._last = fmi3Float64()
        self._refs = [byref(f) for f in self._flags] + [byref(self._last)]

        def counted(f):   # FMI 3.0 getters and setters also take the number of values
            return lambda c, vr, n, buf: f(c, vr, n, buf, n)
        self.get = {k: counted(getattr(dll, f"fmi3Get{t}")) for k, t in
                    (("Real", "Float64"), ("Integer", "Int32"), ("Boolean", "Boolean"))}
        self.set = {k: counted(getattr(dll, f"fmi3Set{t}")) for k, t in
                    (("Real", "Float64"), ("Integer", "Int32"), ("Boolean", "Boolean"))}

    def enter_initialization(self, t0: float) -> None:
        self.fmu.enterInitializationMode(startTime=t0)

    def do_step(self, t: float, h: float) -> Step:
        status = self._do_step(self.c, t, h, True, *self._refs)
        _, terminate, early = (bool(f.value) for f in self._flags)
        if status > WARNING:
            return Step(status, t)
        return Step(status, self._last.value if (early or terminate) else t + h, early, terminate)


def calls_for(md):
    """The class that makes the FMI calls of the FMU described by `md`."""
    return Fmi3Calls if md.fmiVersion.startswith("3") else Fmi2Calls
