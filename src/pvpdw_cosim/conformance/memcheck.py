"""Memory and isolation checks of the FMI layer with the C stress driver (fmu_build/stress_cosim.c).

    pvpdw memcheck [--cycles 1000] [--threads 8] [--skip-valgrind]

builds the C tree (cached per variant) and runs

- valgrind --leak-check=full on `stress_cosim cycles N` (instantiate / initialize / simulate /
  free, both interfaces, FMU-state round trips, refused calls, wrong GUID): no invalid access,
  no leak of any kind;
- the same cycles, two instances in one thread (`pair`) and N instances in N threads under
  AddressSanitizer + UndefinedBehaviorSanitizer;
- the threads under ThreadSanitizer (no data race between instances);
- pair and threads on the plain build: every instance's walk is bit for bit that of a lone
  instance.

`pvpdw memcheck` exits 0 when every check passed; tests/test_memcheck.py runs the same checks.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from dataclasses import dataclass

from pvpdw_cosim.export.ctree import ensure_build

VALGRIND_ARGS = ["--leak-check=full", "--show-leak-kinds=all", "--errors-for-leak-kinds=all",
                 "--error-exitcode=99"]


@dataclass
class Check:
    name: str
    ok: bool
    seconds: float
    detail: str
    output: str = ""

    def line(self) -> str:
        """One line of the report, with the tail of the output when it failed."""
        text = f"{'ok  ' if self.ok else 'FAIL'} {self.name:24s} {self.seconds:7.1f} s  {self.detail}"
        return text if self.ok else text + "\n" + self.output[-4000:]


def _run(name: str, cmd: list[str], env: dict | None = None, timeout: float = 600) -> Check:
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return Check(name, False, time.perf_counter() - t0, f"timed out after {timeout} s")
    dt = time.perf_counter() - t0
    out = r.stdout + r.stderr
    if r.returncode < 0:
        detail = f"killed by signal {-r.returncode}"
    elif r.returncode != 0:
        detail = f"exit code {r.returncode}"
    else:
        detail = "passed"
    return Check(name, r.returncode == 0, dt, detail, out)


def valgrind_cycles(cycles: int = 1000) -> Check:
    """`stress_cosim cycles N` under valgrind memcheck; fails on any error or leak."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        raise FileNotFoundError("valgrind is not installed (apt-get install valgrind)")
    stress = ensure_build("plain")["stress"]
    c = _run(f"valgrind cycles {cycles}", [valgrind, *VALGRIND_ARGS, str(stress), "cycles", str(cycles)])
    summary = re.findall(r"ERROR SUMMARY: (\d+) errors", c.output)
    leaks = re.findall(r"(definitely|indirectly|possibly) lost: ([\d,]+) bytes", c.output)
    in_use = re.findall(r"in use at exit: ([\d,]+) bytes", c.output)
    c.detail += (f"; valgrind errors {summary[-1] if summary else '?'}"
                 f"; in use at exit {in_use[-1] if in_use else '0'} bytes"
                 + "".join(f"; {k} lost {v} bytes" for k, v in leaks))
    return c


def sanitizer_runtime(lib: str) -> str | None:
    """Path of a sanitizer runtime of the system compiler (libasan.so, libtsan.so, ...), or None."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    r = subprocess.run([cc, f"-print-file-name={lib}"], capture_output=True, text=True)
    path = r.stdout.strip()
    return path if os.path.isabs(path) and os.path.exists(path) else None


def sanitizer_env() -> dict:
    env = dict(os.environ)
    env["ASAN_OPTIONS"] = "detect_leaks=1:abort_on_error=0:halt_on_error=1"
    env["UBSAN_OPTIONS"] = "print_stacktrace=1:halt_on_error=1"
    env["TSAN_OPTIONS"] = "halt_on_error=1:second_deadlock_stack=1"
    return env


def asan_checks(cycles: int = 1000, threads: int = 8) -> list[Check]:
    stress = str(ensure_build("asan")["stress"])
    env = sanitizer_env()
    return [_run(f"asan cycles {cycles}", [stress, "cycles", str(cycles)], env),
            _run("asan pair", [stress, "pair"], env),
            _run(f"asan threads {threads}", [stress, "threads", str(threads)], env)]


def tsan_threads(threads: int = 8) -> Check:
    stress = str(ensure_build("tsan")["stress"])
    c = _run(f"tsan threads {threads}", [stress, "threads", str(threads)], sanitizer_env())
    if "WARNING: ThreadSanitizer" in c.output:
        c.ok = False
        c.detail += "; ThreadSanitizer reported a race"
    return c


def isolation_checks(threads: int = 8) -> list[Check]:
    stress = str(ensure_build("plain")["stress"])
    return [_run("pair", [stress, "pair"]), _run(f"threads {threads}", [stress, "threads", str(threads)])]


def run_all(cycles: int = 1000, threads: int = 8, skip_valgrind: bool = False) -> list[Check]:
    """All checks: isolation, AddressSanitizer, ThreadSanitizer and (unless skipped) valgrind."""
    checks = isolation_checks(threads) + asan_checks(cycles, threads) + [tsan_threads(threads)]
    if not skip_valgrind:
        checks.append(valgrind_cycles(cycles))
    return checks
