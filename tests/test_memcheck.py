"""Memory and isolation of the FMI layer, with the C stress driver (fmu_build/stress_cosim.c):
1000 instantiate/initialize/simulate/free cycles under valgrind and under AddressSanitizer,
two instances in one thread and eight in eight threads giving a lone instance's results,
ThreadSanitizer on the threads. `pvpdw memcheck` runs the same."""
from __future__ import annotations

import re
import shutil
import sys

import pytest

from pvpdw_cosim.conformance import memcheck

# the stress driver uses POSIX threads and barriers; the sanitizer flags are GCC/Clang's
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the memory checks run on Linux")

CYCLES = 1000
THREADS = 8


def _assert_ok(check):
    assert check.ok, f"{check.name}: {check.detail}\n{check.output[-4000:]}"
    assert "live_blocks 0 failures 0" in check.output, check.output[-2000:]


def test_valgrind_1000_cycles_no_error_no_leak():
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed (apt-get install valgrind); "
                    "test_address_sanitizer_cycles_pair_threads covers the same cycles")
    c = memcheck.valgrind_cycles(CYCLES)
    _assert_ok(c)
    assert f"cycles {CYCLES}" in c.output
    assert re.search(r"ERROR SUMMARY: 0 errors", c.output), c.output[-2000:]
    assert "definitely lost" not in c.output and "possibly lost" not in c.output


def _need(*libs):
    missing = [lib for lib in libs if memcheck.sanitizer_runtime(lib) is None]
    if missing:
        pytest.skip(f"the compiler's sanitizer runtimes are not installed: {', '.join(missing)}")


def test_address_sanitizer_cycles_pair_threads():
    _need("libasan.so", "libubsan.so")
    for c in memcheck.asan_checks(CYCLES, THREADS):
        _assert_ok(c)
        assert "AddressSanitizer" not in c.output and "runtime error" not in c.output, c.output[-3000:]


def test_two_instances_and_threads_do_not_share_state():
    pair, threads = memcheck.isolation_checks(THREADS)
    _assert_ok(pair)
    lines = dict(line.split(" ", 1) for line in pair.output.splitlines() if line.split(" ", 1)[0] in
                 ("lone_a", "pair_a", "lone_b", "pair_b"))
    assert lines["lone_a"] == lines["pair_a"] and lines["lone_b"] == lines["pair_b"]
    assert lines["lone_a"] != lines["lone_b"]
    assert "n=10 fell=0" in lines["lone_a"] and "n=10 fell=0" in lines["lone_b"]
    _assert_ok(threads)
    assert f"threads {THREADS} runs {3 * THREADS} mismatches 0" in threads.output


def test_thread_sanitizer_finds_no_race():
    _need("libtsan.so")
    c = memcheck.tsan_threads(THREADS)
    if "unexpected memory mapping" in c.output or "failed to allocate" in c.output.lower():
        pytest.skip(f"ThreadSanitizer cannot run in this environment: {c.output[:300]}")
    _assert_ok(c)
