"""Hold an atlas map after its first rows, so a test that kills something mid-map kills it
mid-map however fast the rows are and however late the test's own process is scheduled.

Two uses, neither touching the map's code (the row function is wrapped by name where it is
looked up):
- a Dask worker preload, `dask worker --preload tests/row_gate.py`: the worker runs the first
  row task of each map (each client's token) and holds every later one of that map until it
  gets SIGUSR1, which lets the maps begun so far through (a later map is held again);
- a process, `python tests/row_gate.py K atlas ARGS...` (or `hold_after(K)` in a child the
  test forked): a serial map that holds for good before its row K + 1 (the test kills it there).
"""
from __future__ import annotations

import functools
import signal
import sys
import threading

_gate = threading.Condition()
_started: set[str] = set()    # maps whose first row task has run
_released: set[str] = set()   # maps let through by a SIGUSR1


def _map_token(key: str) -> str:
    """`pvpdw-atlas-row-<token>-<i>` -> <token>: the map a row task belongs to."""
    return key.rsplit("-", 1)[0]


def _release(*_) -> None:
    with _gate:
        _released.update(_started)
        _gate.notify_all()


def dask_setup(worker) -> None:
    import pvpdw_cosim.atlas.worker as atlas_worker
    signal.signal(signal.SIGUSR1, _release)
    row_task = atlas_worker.row_task

    @functools.wraps(row_task)
    def gated(*args, **kwargs):
        token = _map_token(str(worker.get_current_task()))
        with _gate:
            if token in _started:
                _gate.wait_for(lambda: token in _released)
            _started.add(token)
        return row_task(*args, **kwargs)

    atlas_worker.row_task = gated


def kill_mid_map(rows_done, running, workers, limit: float = 300.0) -> int:
    """Once `rows_done()` >= 1 (or the map stopped `running()`), kill -9 the first of two gated
    `workers` and open the gate on the second; the rows done at the kill. `limit` (s) bounds
    the wait for that event on a loaded machine: it is not a pause."""
    import time
    deadline = time.monotonic() + limit
    while running() and time.monotonic() < deadline and rows_done() < 1:
        time.sleep(0.01)
    rows = rows_done()
    victim, survivor = workers
    victim.send_signal(signal.SIGKILL)
    victim.wait(30)
    survivor.send_signal(signal.SIGUSR1)   # the rest of the map runs there
    return rows


def hold_after(rows: int) -> None:
    """In this process, a serial map computes `rows` rows and then waits for good before the
    next one (the test kills the process there)."""
    import pvpdw_cosim.atlas.run as atlas_run
    compute_row = atlas_run.compute_row
    done = 0

    @functools.wraps(compute_row)
    def gated(*args, **kwargs):
        nonlocal done
        if done >= rows:
            threading.Event().wait()
        done += 1
        return compute_row(*args, **kwargs)

    atlas_run.compute_row = gated


if __name__ == "__main__":
    from pvpdw_cosim.cli import main
    hold_after(int(sys.argv[1]))
    sys.exit(main(sys.argv[2:]))
