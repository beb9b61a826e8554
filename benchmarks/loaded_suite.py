"""The README's test command on a loaded machine: two CPU-bound processes run beside it.

    python benchmarks/loaded_suite.py [PYTEST_ARGS ...]   # default: the whole suite

It starts two `python3 -c 'while 1: pass'`, runs `python3 -m ruff check . && python3 -m
pytest -q -rs -n auto [PYTEST_ARGS]` from the repository's root, stops the two whatever happens
(failure, Ctrl-C), and prints the suite's last line, its status, the wall time and the load
average before and after. Its exit status is the suite's. A test that depends on the
machine's speed fails here; docs/robustness.md says what it checks.
"""
from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BURNERS = 2
COMMAND = "python3 -m ruff check . && python3 -m pytest -q -rs -n auto --dist worksteal"


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _sigint_default() -> None:
    """The suite gets the usual Ctrl-C even when this script was started in the background
    (where SIGINT is ignored and a child would inherit that: its Ctrl-C tests would fail)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def main(argv: list[str]) -> int:
    command = COMMAND + "".join(" " + shlex.quote(a) for a in argv)
    burners = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(BURNERS)]
    before, t0 = _load(), time.monotonic()
    status, tail = 130, ""
    try:
        run = subprocess.run(command, shell=True, cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, preexec_fn=_sigint_default)
        sys.stdout.write(run.stdout)
        status = run.returncode
        lines = [ln for ln in run.stdout.strip().splitlines() if ln.strip()]
        tail = lines[-1] if lines else ""
    except KeyboardInterrupt:
        tail = "interrupted"
    finally:
        for p in burners:
            p.kill()
        for p in burners:
            p.wait()
    seconds = time.monotonic() - t0
    print(f"\nloaded suite ({BURNERS} CPU-bound processes beside it, {os.cpu_count()} cores): {command}")
    print(f"result: {tail} (status {status}) in {seconds:.0f} s; load average {before} before, "
          f"{_load()} after")
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
