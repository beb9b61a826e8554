"""An .ssp run by libcosim (libcosimpy), in a child process of its own.

libcosim ends the process on some errors (a C++ exception thrown through its C API:
`terminate`, status 134) and leaves its unpacked FMUs (libcosim_*) in the temporary folder.
So the parent checks everything it can first, with the package's own master: the archive
(ssp.SspFile: sizes, names, values), its structure (ssp.structure_problems) and every bound
value and the start state, by initializing the system once (Master.initialize: the FMUs
check them). Then a child process runs libcosim with TMPDIR set to a folder the parent
removes whatever happens, and streams one JSON line per heel strike back; any failure
becomes one line. Ctrl-C (to the parent or to both) ends the run with the heel strikes so
far.

libcosim applies the .ssd's parameter values to parameters and inputs only, so the plant's
start state is bound through its start-state parameters (theta1_start ...); the state the
package's master started from (the perturbed one, with a perturbation) is set on these
too, with real_initial_value. The communication step is rounded to whole nanoseconds.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # the child imports nothing of the package but this module
    from pvpdw_cosim.systems.master import CosimRun, OnStep


def run_libcosim(path, h: float, steps: int | None = None, stop: float | None = None,
                 perturb: float | None = None, on_step: OnStep | None = None) -> CosimRun:
    """Run an .ssp with libcosim (fixed step h), recording the plant's heel strikes like
    Master.run (see the module's docstring for how it is isolated)."""
    from pvpdw_cosim.errors import FMUError, InputError
    from pvpdw_cosim.params import STATES
    from pvpdw_cosim.simulate import RECORD_VARIABLES
    from pvpdw_cosim.systems.master import PLANT_INPUTS, CosimRun, Master, check_run, short_run, two_strikes
    from pvpdw_cosim.systems.ssp import SspFile, start_parameters
    size = check_run(h, steps, stop, perturb)
    step_ns = round(size.h * 1e9)
    if step_ns < 1:
        raise InputError(f"libcosim steps in whole nanoseconds: H = {size.h:g} s is less than 1 ns")
    with SspFile(path) as f:
        with Master(f.system) as m:   # every check the package can make, before libcosim
            state = m.initialize(size.perturb)
            plant, params = m.plant, m.plant_params()
            var = m.units[plant].var
        start = start_parameters(f.system.component(plant).fmu)   # a state is set through them
        inputs = [n for n in PLANT_INPUTS if n in var]
        job = {"dir": str(f.dir.resolve()), "step_ns": step_ns, "horizon_ns": size.horizon * 1e9,
               "steps": steps, "plant": plant, "state": [var[start.get(n, n)].valueReference for n in STATES],
               "values": list(state), "count": var["step_count"].valueReference,
               "record": [var[n].valueReference for n in RECORD_VARIABLES],
               "inputs": [var[n].valueReference for n in inputs]}
        run = CosimRun("libcosim", step_ns * 1e-9, start_state=tuple(state), params=params)
        end = _in_child(job, run, inputs, on_step)
    if "error" in end:
        raise FMUError(f"{path}: libcosim: {end['error']}")
    if "two_strikes" in end:
        count, new, t = end["two_strikes"]
        raise two_strikes(run.step_size, t, count, new)
    run.end_time, run.fell, run.reason = end["t"], end["fell"], end["reason"]
    run.interrupted = run.interrupted or end["interrupted"]
    if not (run.fell or run.interrupted):
        run.reason = short_run(len(run.steps), steps, stop, run.end_time)
    return run


def _in_child(job: dict, run: CosimRun, inputs: list[str], on_step: OnStep | None) -> dict:
    """Run `job` in a child process; its heel strikes go into `run`; the end line."""
    from pvpdw_cosim.simulate import make_record
    tmp = Path(tempfile.mkdtemp(prefix="pvpdw-libcosim-"))
    try:
        err_path = tmp / "stderr"
        with open(err_path, "w") as err:
            child = subprocess.Popen([sys.executable, "-c", f"from {__name__} import _child; _child()"],
                                     stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=err, text=True,
                                     env={**os.environ, "TMPDIR": str(tmp)})
        end = None
        try:
            try:
                child.stdin.write(json.dumps(job))
                child.stdin.close()
            except BrokenPipeError:   # the child died at once: its stderr says why
                pass
            for line in child.stdout:
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if "strike" in msg:
                    rec = make_record(msg["values"])
                    rec["step"] = msg["strike"]
                    rec.update(zip(inputs, msg["inputs"], strict=False))
                    run.steps.append(rec)
                    if on_step is not None:
                        on_step(rec)
                else:
                    end = msg
            child.wait()
        except KeyboardInterrupt:   # Ctrl-C to the parent only: ask the child to stop too
            run.interrupted = True
            child.send_signal(signal.SIGINT)
            rest = child.stdout.read()
            child.wait()
            for line in rest.splitlines():
                if line.startswith('{"t"'):
                    end = json.loads(line)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        log = err_path.read_text(errors="replace")
        if end is None and run.interrupted:   # Ctrl-C reached the child before it could answer
            t = run.steps[-1]["t_impact"] if run.steps else 0.0
            return {"t": t, "fell": False, "reason": None, "interrupted": True}
        if end is None:
            return {"error": _why(log, child.returncode)}
        said = re.findall(r"\[FMI status=\w+, category=\w+\]\s*(.*)", log)
        if end.get("fell") and said:   # the FMU's own reason, not libcosim's "step not complete"
            end["reason"] = said[-1].strip()
        return end
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _why(stderr: str, status: int) -> str:
    """libcosim's own reason for a child that ended without its end line."""
    what = re.findall(r"what\(\):\s*(.*)", stderr)
    errors = re.findall(r"\[error\]\s*(.*)", stderr)
    raised = re.findall(r"^(\w+(?:Error|Exception): .*)$", stderr, re.M)
    reason = (what or errors or raised or [f"the libcosim process ended with status {status}"])[-1]
    return reason.strip()[:500]


# ---------------------------------------------------------------------------- the child
def _child() -> None:
    """Read the job from stdin, run it, write JSON lines: {"strike", "values", "inputs"} per
    heel strike, then one end line {"t", "fell", "reason", "interrupted"} or {"error"}."""
    stop = []
    signal.signal(signal.SIGINT, lambda signum, frame: stop.append(True))
    job = json.loads(sys.stdin.read())

    def send(msg: dict) -> None:
        print(json.dumps(msg), flush=True)

    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    try:
        ex = CosimExecution.from_ssp_file(job["dir"], step_size=job["step_ns"])
    except AssertionError:
        send({"error": f"cannot create the execution: {get_last_error_message()}"})
        return
    index = ex.slave_index_from_instance_name(job["plant"])
    for ref, x in zip(job["state"], job["values"], strict=True):
        if not ex.real_initial_value(index, ref, x):
            send({"error": f"refused the start value {x} (value reference {ref}): {get_last_error_message()}"})
            return
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer=observer)
    n_max = job["steps"] if job["steps"] is not None else float("inf")
    step_ns, horizon_ns = job["step_ns"], job["horizon_ns"]
    k, count, prev, fell, reason = 0, 0, None, False, None
    while count < n_max and k * step_ns < horizon_ns - 1 and not stop:
        if not ex.step():
            fell, reason = True, f"libcosim: {get_last_error_message() or ex.status()}"
            break
        k += 1
        now = observer.last_real_values(index, job["inputs"])
        new = observer.last_integer_values(index, [job["count"]])[0]
        if new > count + 1:
            send({"two_strikes": [count, new, k * step_ns * 1e-9]})
            return
        if new > count:
            send({"strike": new, "values": observer.last_real_values(index, job["record"]),
                  "inputs": prev or now})
            count = new
        prev = now
    ex.stop()
    send({"t": k * step_ns * 1e-9, "fell": fell, "reason": reason, "interrupted": bool(stop)})
