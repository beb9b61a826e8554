"""FMI 2 callbacks whose log messages reach a per-instance sink, safely in one process.

fmpy formats an FMU's variadic log messages in a native proxy that forwards to ONE Python
logger per process (the last one registered with `addLoggerProxy`). Registering a logger per
instance therefore sends every instance's messages to the newest logger, and to freed memory
once that logger is gone. Here the process-wide logger is a single dispatcher that lives as
long as the module and routes each message by the callbacks' componentEnvironment.
"""
from __future__ import annotations

import itertools
from collections.abc import Callable
from ctypes import byref

from fmpy.fmi1 import printLogMessage
from fmpy.fmi2 import (
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)
from fmpy.logging import addLoggerProxy

Sink = Callable[[int, str, str], None]   # (status, category, message)

_SINKS: dict[int, Sink] = {}
_KEYS = itertools.count(1)


def _dispatch(env, instance_name, status, category, message) -> None:
    sink = _SINKS.get(env or 0)
    if sink is None:   # an instance made with fmpy's own callbacks: print, as fmpy does
        printLogMessage(env, instance_name, status, category, message)
        return
    sink(status, category.decode(errors="replace"), message.decode(errors="replace"))


_DISPATCH = fmi2CallbackLoggerTYPE(_dispatch)
_ALLOC = fmi2CallbackAllocateMemoryTYPE(calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(free)


def make_callbacks(sink: Sink) -> tuple[fmi2CallbackFunctions, int]:
    """Callbacks for fmi2Instantiate that deliver log messages to `sink`; returns them and
    the key to pass to `release` when the instance is freed."""
    key = next(_KEYS)
    cb = fmi2CallbackFunctions()
    cb.logger = _DISPATCH
    cb.allocateMemory = _ALLOC
    cb.freeMemory = _FREE
    cb.componentEnvironment = key
    addLoggerProxy(byref(cb))   # the process-wide logger becomes _DISPATCH (always the same)
    _SINKS[key] = sink
    return cb, key


def release(key: int) -> None:
    """Stop delivering messages for `key` (after fmi2FreeInstance)."""
    _SINKS.pop(key, None)
