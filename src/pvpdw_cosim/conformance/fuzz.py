"""Random sequences of FMI 2.0 calls against the FMU binary.

    python -m pvpdw_cosim.conformance.fuzz [--fmu FMU] [--seed N] [--calls N] [--verbose]

drives the shared library directly through ctypes: instantiation of both interface types
(also with a wrong GUID, missing callbacks or no logger), every setter and getter with valid
and unknown value references and random, extreme, NaN and infinite values, calls in the wrong
state and on the wrong interface type, doStep with odd step sizes and communication points,
model-exchange calls with wrong array sizes, FMU states (get, set, free; serialize and
deserialize, also truncated, extended and corrupted bytes), reset and free.

It checks that every call returns a valid status, that no call takes long, and that every
fmi2Error (and fmi2Discard) of an instance with a logger comes with a logger message of that
status or worse, sent during the call. It prints a JSON summary and exits 1 on a violation.
A crash kills the process, so run it in a subprocess (tests/test_fuzz.py does). Run it in a
process of its own anyway: it registers its logger with fmpy's logger proxy, which holds one
logger for the whole process (fmpy.logging.addLoggerProxy keeps it in a global), so in a
process with other fmpy instances their messages would be routed here, and to a freed
callback once the fuzzer is gone.

`--self-test` checks the checker instead: an error whose message is lost, a status outside
fmi2Status and a wrong GUID must all be caught.

The seed is --seed, else $PVPDW_FUZZ_SEED, else DEFAULT_SEED: a failure is reproducible.
"""
from __future__ import annotations

import ctypes
import math
import random
import sys
import time
from ctypes import byref, c_char, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

from pvpdw_cosim.fmi_binding import (
    CS,
    DISCARD,
    ERROR,
    FATAL,
    FMI2_SIGNATURES,
    ME,
    OK,
    PENDING,
    WARNING,
    EventInfo,
    load_library,
)

DEFAULT_SEED = 20260513
SEED_ENV = "PVPDW_FUZZ_SEED"
SLOW_CALL = 5.0  # s: a call slower than this counts as a hang
STATUS_NAMES = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}

EXTREME = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, 5e-324, -5e-324, 1e300, -1e300,
           1.7976931348623157e308, math.nan, math.inf, -math.inf, 1e-14, 1e4, 100.0]
STEP_SIZES = [0.0, -0.01, -1e-300, math.nan, math.inf, -math.inf, 1e-300, 5e-324, 1e-15,
              1e-9, 1e-3, 0.01, 0.05, 0.3, 0.7, 1.3, 3.0, 20.0]
CATEGORIES = [b"logEvents", b"logStatusWarning", b"logStatusError", b"logAll", b"noSuchCategory", b""]


class Instance:
    def __init__(self, handle: int, kind: int, name: str, has_logger: bool) -> None:
        self.handle = handle
        self.kind = kind
        self.name = name
        self.has_logger = has_logger
        self.time = 0.0       # where the fuzzer believes the FMU's time is
        self.states: list[c_void_p] = []   # FMU states got through this instance


class Fuzzer:
    def __init__(self, fmu_path: str | Path, seed: int, verbose: bool = False,
                 library: str | Path | None = None) -> None:
        import fmpy
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        self.rng = random.Random(seed)
        self.seed = seed
        self.verbose = verbose
        md = fmpy.read_model_description(str(fmu_path))
        self.guid = md.guid.encode()
        self.unzip = fmpy.extract(str(fmu_path))
        binary = md.coSimulation.modelIdentifier + fmpy.sharedLibraryExtension
        lib = Path(library) if library else Path(self.unzip) / "binaries" / fmpy.platform / binary
        self.lib, self.fn = load_library(lib)
        self.vars = md.modelVariables
        self.n = {t: sum(1 for v in md.modelVariables if v.type == t)
                  for t in ("Real", "Integer", "Boolean", "String")}
        # value references are unique across types: each type has a block of its own
        self.vrs = {t: [v.valueReference for v in md.modelVariables if v.type == t] for t in self.n}
        self.n_vars = len(md.modelVariables)
        self.reals = [v for v in md.modelVariables if v.type == "Real"]
        self.real_by_vr = {v.valueReference: v for v in self.reals}
        self.states_vr = [d.variable.derivative.valueReference for d in md.derivatives]
        self.der_vr = [d.variable.valueReference for d in md.derivatives]
        self.nx = len(md.derivatives)
        self.nz = md.numberOfEventIndicators
        # the interface types the FMU offers (a co-simulation-only FMU refuses model exchange)
        self.kinds = [k for k, e in ((ME, md.modelExchange), (CS, md.coSimulation)) if e is not None]
        # callbacks: with a logger (through fmpy's proxy, which formats the varargs), and without
        from fmpy import calloc, free
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._alloc = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._free = fmi2CallbackFreeMemoryTYPE(free)
        self.cb = fmi2CallbackFunctions()
        self.cb.logger = self._logger
        self.cb.allocateMemory = self._alloc
        self.cb.freeMemory = self._free
        addLoggerProxy(byref(self.cb))
        self.cb_nolog = fmi2CallbackFunctions()
        self.cb_nolog.allocateMemory = self._alloc
        self.cb_nolog.freeMemory = self._free
        self.cb_noalloc = fmi2CallbackFunctions()
        self.cb_noalloc.logger = self._logger
        addLoggerProxy(byref(self.cb_noalloc))
        self.messages: list[tuple[int, str, str]] = []
        self.instances: list[Instance] = []
        self.blobs: list[bytes] = []   # serialized states
        self.calls = 0
        self.stats: dict[str, dict[str, int]] = {}
        self.violations: list[str] = []
        self.slowest = (0.0, "")
        self.history: list[str] = []

    # ------------------------------------------------------------------ plumbing
    def _log(self, env, name, status, category, message) -> None:
        self.messages.append((status, (category or b"").decode(errors="replace"),
                              (message or b"").decode(errors="replace")))

    def violation(self, text: str) -> None:
        self.violations.append(f"call {self.calls}: {text}; last calls: " + " | ".join(self.history[-5:]))

    def call(self, name: str, inst: Instance | None, *args, expect_log: bool = True):
        """Call fmi2<name>; check the status and the log messages that came with it."""
        self.messages.clear()
        shown = ", ".join(["NULL" if inst is None else inst.name] + [_short(a) for a in args])
        desc = f"{name}({shown})"
        self.history.append(desc)
        del self.history[:-20]
        t0 = time.perf_counter()
        handle = inst.handle if inst is not None else None
        no_instance = name in ("fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2Instantiate")
        result = self.fn[name](*args) if no_instance else self.fn[name](handle, *args)
        dt = time.perf_counter() - t0
        self.calls += 1
        if dt > self.slowest[0]:
            self.slowest = (dt, desc)
        if dt > SLOW_CALL:
            self.violation(f"{desc} took {dt:.1f} s")
        res = self.fn[name].restype
        if res is c_int:
            st = self.stats.setdefault(name, {})
            key = STATUS_NAMES.get(result, f"invalid {result}")
            st[key] = st.get(key, 0) + 1
            if not 0 <= result <= PENDING:
                self.violation(f"{desc} returned {result}, not an fmi2Status")
            if result == FATAL:
                self.violation(f"{desc} returned fmi2Fatal")
            logged = any(s >= result or (result == DISCARD and s >= WARNING) for s, _, _ in self.messages)
            if result in (DISCARD, ERROR) and inst is not None and inst.has_logger and expect_log and not logged:
                self.violation(f"{desc} returned {key} without a log message of that status")
            if result == OK and any(s >= ERROR for s, _, _ in self.messages):
                self.violation(f"{desc} returned ok but logged an error")
        if self.verbose:
            print(f"{self.calls:6d} {desc} -> {result!r} {[m for _, _, m in self.messages]}", file=sys.stderr)
        return result

    # ------------------------------------------------------------------ random values
    def real_value(self, vr: int | None = None) -> float:
        r = self.rng.random()
        if r < 0.3:
            return self.rng.choice(EXTREME)
        if r < 0.5 or vr not in self.real_by_vr:
            return self.rng.gauss(0, 1) * 10 ** self.rng.uniform(-3, 3)
        start = self.real_by_vr[vr].start
        base = float(start) if start not in (None, "") else 0.0
        return base * (1 + self.rng.gauss(0, 0.05)) + self.rng.gauss(0, 1e-3)

    def vr_list(self, count: int, kind: str = "Real") -> list[int]:
        """Value references for a call on `kind`: mostly of that type, some of another type
        and some unknown ones."""
        own = self.vrs[kind]
        other = [vr for t, vrs in self.vrs.items() if t != kind for vr in vrs]
        out = []
        for _ in range(count):
            r = self.rng.random()
            if r < 0.75 and own:
                out.append(self.rng.choice(own))
            elif r < 0.82 and other:
                out.append(self.rng.choice(other))
            elif r < 0.9:
                out.append(self.n_vars + self.rng.randrange(100))
            else:
                out.append(self.rng.choice([0xFFFFFFFF, 0x7FFFFFFF, 0x80000000, self.n_vars]))
        return out

    def pick(self) -> Instance | None:
        if not self.instances or self.rng.random() < 0.03:
            return None
        return self.rng.choice(self.instances)

    @staticmethod
    def uint_array(values):
        return (c_uint * max(len(values), 1))(*values)

    @staticmethod
    def double_array(values):
        return (c_double * max(len(values), 1))(*values)

    # ------------------------------------------------------------------ actions
    def a_instantiate(self) -> None:
        if len(self.instances) >= 4:
            self.a_free()
        kind = self.rng.choice([ME, CS, CS, 2, -1]) if self.rng.random() < 0.1 else self.rng.choice([ME, CS])
        r = self.rng.random()
        bad_guids = [b"{00000000-0000-0000-0000-000000000000}", b"", None, self.guid[:-2] + b"0}"]
        guid = self.guid if r < 0.85 else self.rng.choice(bad_guids)
        which = self.rng.random()
        cb, has_logger = (self.cb, True)
        if which < 0.05:
            cb, has_logger = (self.cb_nolog, False)
        elif which < 0.08:
            cb, has_logger = (self.cb_noalloc, True)
        cb_ptr = None if self.rng.random() < 0.02 else ctypes.addressof(cb)
        name = self.rng.choice([b"fuzz", b"", None, b"x" * 300, "b\u00e9".encode()])
        label = f"inst{self.calls}"
        self.messages.clear()
        handle = self.call("fmi2Instantiate", None, name, kind, guid, self.rng.choice([b"file:///tmp", b"", None]),
                           cb_ptr, self.rng.choice([0, 1]), self.rng.choice([0, 1]))
        valid = guid == self.guid and kind in self.kinds and cb_ptr is not None and cb is not self.cb_noalloc
        if handle and not valid:
            callbacks = "NULL" if cb_ptr is None else "set"
            self.violation(f"fmi2Instantiate accepted kind={kind} guid={guid!r} callbacks={callbacks}")
        if not handle and valid:
            self.violation("fmi2Instantiate refused valid arguments")
        if not handle and cb_ptr is not None and has_logger and not any(s >= ERROR for s, _, _ in self.messages):
            self.violation(f"fmi2Instantiate returned NULL (kind={kind}, guid={guid!r}) without an error message")
        if handle:
            self.instances.append(Instance(handle, kind, label, has_logger))

    def a_free(self) -> None:
        inst = self.pick()
        if inst is None:
            self.call("fmi2FreeInstance", None)
            return
        for s in inst.states:
            if self.rng.random() < 0.7:
                self.call("fmi2FreeFMUstate", inst, byref(s))
        inst.states.clear()
        self.call("fmi2FreeInstance", inst)
        self.instances.remove(inst)

    def a_reset(self) -> None:
        inst = self.pick()
        if self.call("fmi2Reset", inst) == OK and inst:
            inst.time = 0.0

    def a_debug_logging(self) -> None:
        inst = self.pick()
        cats = [self.rng.choice(CATEGORIES) for _ in range(self.rng.randrange(4))]
        if cats and self.rng.random() < 0.1:
            self.call("fmi2SetDebugLogging", inst, 1, len(cats), None)
            return
        arr = (c_char_p * max(len(cats), 1))(*cats)
        self.call("fmi2SetDebugLogging", inst, self.rng.choice([0, 1]), len(cats), arr)

    def a_setup(self) -> None:
        inst = self.pick()
        t0 = self.rng.choice([0.0, 0.0, 0.0, 1.0, -5.0, 1e15, 1e300, math.nan, math.inf, self.rng.uniform(-10, 10)])
        tol = self.rng.choice([1e-10, 1e-6, 0.0, -1.0, 1e-20, 1.0, math.nan, 1e-3])
        stop = self.rng.choice([10.0, t0 - 1.0, math.nan, math.inf, 1e300])
        st = self.call("fmi2SetupExperiment", inst, self.rng.choice([0, 1]), tol, t0, self.rng.choice([0, 1]), stop)
        if st == OK and inst:
            inst.time = t0

    def a_mode(self) -> None:
        inst = self.pick()
        name = self.rng.choice(["fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
                                "fmi2EnterEventMode", "fmi2EnterContinuousTimeMode", "fmi2CancelStep"])
        self.call(name, inst)

    def a_init(self) -> None:
        """The usual start sequence, so that the running states are reached often."""
        inst = self.pick()
        self.call("fmi2SetupExperiment", inst, 0, 0.0, 0.0, 0, 0.0)
        if inst:
            inst.time = 0.0
        self.call("fmi2EnterInitializationMode", inst)
        if self.rng.random() < 0.5:
            self.a_set_real(inst)
        if self.call("fmi2ExitInitializationMode", inst) == OK and inst and inst.kind == ME and self.rng.random() < 0.7:
            info = EventInfo()
            self.call("fmi2NewDiscreteStates", inst, byref(info))
            self.call("fmi2EnterContinuousTimeMode", inst)

    def a_set_real(self, inst: Instance | None = None) -> None:
        inst = inst if inst is not None else self.pick()
        vrs = self.vr_list(self.rng.randrange(0, 5))
        vals = [self.real_value(v) for v in vrs]
        if vrs and self.rng.random() < 0.05:
            self.call("fmi2SetReal", inst, None, len(vrs), self.double_array(vals))
            return
        self.call("fmi2SetReal", inst, self.uint_array(vrs), len(vrs), self.double_array(vals))

    def a_get(self) -> None:
        inst = self.pick()
        kind, name, ctype = self.rng.choice([("Real", "fmi2GetReal", c_double),
                                             ("Integer", "fmi2GetInteger", c_int),
                                             ("Boolean", "fmi2GetBoolean", c_int),
                                             ("String", "fmi2GetString", c_char_p)])
        vrs = self.vr_list(self.rng.randrange(0, 6), kind)
        out = (ctype * max(len(vrs), 1))()
        if vrs and self.rng.random() < 0.05:
            self.call(name, inst, self.uint_array(vrs), len(vrs), None)
            return
        self.call(name, inst, self.uint_array(vrs), len(vrs), out)

    def a_set_other(self) -> None:
        inst = self.pick()
        kind = self.rng.choice(["Integer", "Boolean", "String"])
        vrs = self.vr_list(self.rng.randrange(0, 4), kind)
        if kind == "String":
            vals = (c_char_p * max(len(vrs), 1))(*[self.rng.choice([b"", b"abc", None]) for _ in vrs])
        else:
            vals = (c_int * max(len(vrs), 1))(*[self.rng.choice([0, 1, -1, 2, 2**31 - 1, -2**31]) for _ in vrs])
        arr = None if (vrs and self.rng.random() < 0.05) else self.uint_array(vrs)
        self.call(f"fmi2Set{kind}", inst, arr, len(vrs), vals)

    def a_do_step(self) -> None:
        inst = self.pick()
        h = self.rng.choice(STEP_SIZES) if self.rng.random() < 0.6 else self.rng.uniform(0, 0.5)
        odd = [0.0, -1.0, math.nan, 1e9, (inst.time if inst else 0) + 1e-12]
        tc = inst.time if inst and self.rng.random() < 0.85 else self.rng.choice(odd)
        st = self.call("fmi2DoStep", inst, tc, h, self.rng.choice([0, 1]))
        if st == OK and inst and math.isfinite(h) and h > 0:
            inst.time += h
        if st == DISCARD and inst:
            t = c_double(inst.time)
            self.call("fmi2GetRealStatus", inst, 2, byref(t))
            inst.time = t.value

    def a_me(self) -> None:
        inst = self.pick()
        r = self.rng.random()
        nx = self.nx if self.rng.random() < 0.85 else self.rng.choice([0, 1, self.nx + 1, 1000])
        values = [self.real_value() if self.rng.random() < 0.3 else 0.1 * self.rng.gauss(0, 1)
                  for _ in range(max(nx, self.nx))]
        buf = self.double_array(values)
        if r < 0.15:
            t = self.rng.choice([0.0, 0.01, 1.0, -1.0, math.nan, math.inf, self.rng.uniform(0, 5)])
            self.call("fmi2SetTime", inst, t)
        elif r < 0.3:
            self.call("fmi2SetContinuousStates", inst, None if self.rng.random() < 0.05 else buf, nx)
        elif r < 0.45:
            self.call(self.rng.choice(["fmi2GetDerivatives", "fmi2GetContinuousStates",
                                       "fmi2GetNominalsOfContinuousStates"]), inst,
                      None if self.rng.random() < 0.05 else buf, nx)
        elif r < 0.55:
            nz = self.nz if self.rng.random() < 0.85 else self.rng.choice([0, 1, 3])
            z = self.double_array([0.0] * max(nz, self.nz))
            self.call("fmi2GetEventIndicators", inst, z, nz)
        elif r < 0.7:
            info = EventInfo()
            self.call("fmi2NewDiscreteStates", inst, None if self.rng.random() < 0.05 else byref(info))
        elif r < 0.8:
            a, b = c_int(), c_int()
            if self.rng.random() < 0.05:
                self.call("fmi2CompletedIntegratorStep", inst, 1, None, None)
            else:
                self.call("fmi2CompletedIntegratorStep", inst, self.rng.choice([0, 1]), byref(a), byref(b))
        else:
            nu, nk = self.rng.randrange(0, 4), self.rng.randrange(0, 4)
            vu = [self.rng.choice(self.der_vr + self.vr_list(1)) for _ in range(nu)]
            vk = [self.rng.choice(self.states_vr + self.vr_list(1)) for _ in range(nk)]
            seeds = self.double_array([self.rng.choice([1.0, -2.0, 0.0, math.nan, 1e300]) for _ in range(nk)])
            out = self.double_array([0.0] * nu)
            self.call("fmi2GetDirectionalDerivative", inst, self.uint_array(vu), nu, self.uint_array(vk), nk,
                      seeds, None if (nu and self.rng.random() < 0.05) else out)

    def a_status(self) -> None:
        inst = self.pick()
        kind = self.rng.choice([0, 1, 2, 3, -1, 7, 2**31 - 1])
        name, ctype = self.rng.choice([("fmi2GetStatus", c_int), ("fmi2GetRealStatus", c_double),
                                       ("fmi2GetIntegerStatus", c_int), ("fmi2GetBooleanStatus", c_int),
                                       ("fmi2GetStringStatus", c_char_p)])
        out = ctype()
        self.call(name, inst, kind, None if self.rng.random() < 0.05 else byref(out))
        if self.rng.random() < 0.3:
            n = self.rng.randrange(0, 3)
            vrs = self.uint_array(self.vr_list(n))
            orders = (c_int * max(n, 1))(*[1] * n)
            vals = self.double_array([0.0] * n)
            self.call(self.rng.choice(["fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives"]),
                      inst, vrs, n, orders, vals)
        if self.rng.random() < 0.05:
            self.fn["fmi2GetTypesPlatform"]()
            self.fn["fmi2GetVersion"]()
            self.calls += 2

    def a_fmu_state(self) -> None:
        inst = self.pick()
        r = self.rng.random()
        if inst is None:
            s = c_void_p()
            self.call(self.rng.choice(["fmi2GetFMUstate", "fmi2FreeFMUstate"]), None, byref(s))
            return
        if r < 0.3 or not inst.states:
            s = c_void_p()
            if inst.states and self.rng.random() < 0.3:   # overwrite one of its states
                s = self.rng.choice(inst.states)
                self.call("fmi2GetFMUstate", inst, byref(s))
                return
            if self.rng.random() < 0.05:
                self.call("fmi2GetFMUstate", inst, None)
                return
            if self.call("fmi2GetFMUstate", inst, byref(s)) == OK and s.value:
                inst.states.append(s)
        elif r < 0.5:
            # a state of any instance, also of the other interface type
            owners = [i for i in self.instances if i.states]
            owner = self.rng.choice(owners)
            s = self.rng.choice(owner.states)
            if self.call("fmi2SetFMUstate", inst, s) == OK and inst:
                t = c_double()
                self.call("fmi2GetRealStatus", inst, 2, byref(t))
                inst.time = t.value if math.isfinite(t.value) else inst.time
        elif r < 0.6:
            s = self.rng.choice(inst.states)
            self.call("fmi2FreeFMUstate", inst, byref(s))
            inst.states.remove(s)
        elif r < 0.8:
            s = self.rng.choice(inst.states)
            size = c_size_t()
            if self.call("fmi2SerializedFMUstateSize", inst, s, byref(size)) != OK:
                return
            n = size.value
            claim = self.rng.choice([n, n, n, max(n - 1, 0), n // 2])
            buf = (c_char * max(n, 1))()
            if self.call("fmi2SerializeFMUstate", inst, s, buf, claim) == OK:
                self.blobs.append(bytes(buf)[:n])
                del self.blobs[:-8]
        else:
            if not self.blobs:
                return
            original = self.rng.choice(self.blobs)
            blob = bytearray(original)
            mode = self.rng.random()
            if mode < 0.3:
                pass                                             # intact
            elif mode < 0.6:
                for _ in range(self.rng.randrange(1, 8)):        # flipped bytes
                    i = self.rng.randrange(len(blob))
                    blob[i] ^= 1 << self.rng.randrange(8)
            elif mode < 0.7:
                blob = blob[:self.rng.randrange(len(blob))]       # truncated
            elif mode < 0.8:
                blob += bytes(self.rng.randrange(1, 64))           # extended
            elif mode < 0.9:
                blob = bytearray(self.rng.randbytes(len(blob)))   # random bytes
            else:
                blob[:64] = bytes(64)                              # header wiped
            buf = (c_char * max(len(blob), 1)).from_buffer_copy(bytes(blob) or b"\0")
            s = c_void_p()
            st = self.call("fmi2DeSerializeFMUstate", inst, buf, len(blob), byref(s))
            if st == OK and s.value:
                inst.states.append(s)
                if bytes(blob) != original:
                    self.violation(f"fmi2DeSerializeFMUstate accepted changed bytes (mode {mode:.2f})")

    # ------------------------------------------------------------------ run
    def run(self, n_calls: int) -> dict:
        actions = [(self.a_instantiate, 4), (self.a_free, 2), (self.a_reset, 2), (self.a_debug_logging, 2),
                   (self.a_setup, 3), (self.a_mode, 6), (self.a_init, 6), (self.a_set_real, 10),
                   (self.a_get, 10), (self.a_set_other, 3), (self.a_do_step, 14), (self.a_me, 12),
                   (self.a_status, 4), (self.a_fmu_state, 10)]
        funcs = [a for a, _ in actions]
        weights = [w for _, w in actions]
        t0 = time.perf_counter()
        while self.calls < n_calls:
            if not self.instances:
                self.a_instantiate()
                continue
            self.rng.choices(funcs, weights)[0]()
        while self.instances:   # free everything at the end
            inst = self.instances.pop()
            for s in inst.states:
                self.call("fmi2FreeFMUstate", inst, byref(s))
            self.call("fmi2FreeInstance", inst)
        covered = sorted(n for n in FMI2_SIGNATURES if n in self.stats or n in ("fmi2FreeInstance", "fmi2Instantiate",
                                                                         "fmi2GetTypesPlatform", "fmi2GetVersion"))
        return {"seed": self.seed, "calls": self.calls, "seconds": round(time.perf_counter() - t0, 3),
                "slowest_call": {"seconds": round(self.slowest[0], 4), "call": self.slowest[1]},
                "functions_called": len(covered), "functions": len(FMI2_SIGNATURES),
                "statuses": self.stats, "violations": self.violations[:50],
                "n_violations": len(self.violations)}


def self_test(fmu_path: str | Path) -> dict:
    """Inject faults into the checker and check that it reports them; and the wrong GUID."""
    fz = Fuzzer(fmu_path, seed=1)
    while not fz.instances:
        fz.a_instantiate()
    inst = fz.instances[0]
    real = fz.fn["fmi2DoStep"]

    def swallowed(*args):        # the real call (an error: not initialized), its message lost
        status = real(*args)
        fz.messages.clear()
        return status

    def invalid(*args):
        return 7

    caught = {}
    for fake in (swallowed, invalid):
        fake.restype = c_int
        fz.fn["fmi2DoStep"] = fake
        fz.violations.clear()
        fz.call("fmi2DoStep", inst, 0.0, 0.1, 1)
        caught[fake.__name__] = len(fz.violations)
    fz.fn["fmi2DoStep"] = real
    fz.violations.clear()
    real_status = fz.call("fmi2DoStep", inst, 0.0, 0.1, 1)
    caught["real_error_with_message"] = {"status": real_status, "violations": len(fz.violations),
                                         "messages": [m for _, _, m in fz.messages]}
    fz.call("fmi2FreeInstance", inst)
    fz.instances.remove(inst)
    wrong = b"{00000000-1111-2222-3333-444444444444}"
    fz.messages.clear()
    handle = fz.fn["fmi2Instantiate"](b"wrong", CS, wrong, b"", ctypes.addressof(fz.cb), 0, 0)
    caught["wrong_guid"] = {"handle": handle, "messages": [(st, m) for st, _, m in fz.messages]}
    handle = fz.fn["fmi2Instantiate"](b"right", CS, fz.guid, b"", ctypes.addressof(fz.cb), 0, 0)
    caught["right_guid"] = bool(handle)
    if handle:
        fz.fn["fmi2FreeInstance"](handle)
    caught["guid"] = fz.guid.decode()
    return caught


def _short(a) -> str:
    if isinstance(a, float):
        return repr(a)
    if isinstance(a, (int, bytes)) or a is None:
        return repr(a)[:40]
    return type(a).__name__


def run(fmu_path: str | Path, seed: int = DEFAULT_SEED, calls: int = 20000,
        library: str | Path | None = None, verbose: bool = False) -> dict:
    """Fuzz `calls` FMI calls with `seed` against the FMU's binary (or `library`, another
    build of it, e.g. with AddressSanitizer); the JSON-ready summary."""
    return Fuzzer(Path(fmu_path), seed, verbose=verbose, library=library).run(calls)
