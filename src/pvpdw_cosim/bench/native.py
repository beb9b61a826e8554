"""The benchmark's C loop: fmu_build/bench_loop.c, built with CMake and run on an FMU binary.

`driver()` builds the program once per build of the sources (the exported C tree with
`-DPVPDW_BUILD_BENCH=ON`, see export/ctree.py) and keeps it in the FMU cache. `run_loop`
runs it on the binary a Simulator extracted, so the C loop and the Python rows time the same
library, and passes the Simulator's communication-step rule (simulate.FIRST_COMM_STEP, ...)
as arguments: the rule is defined once, in simulate.py.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

from pvpdw_cosim.cache import cache_dir, stamp, stamped
from pvpdw_cosim.errors import BuildError, FMUError
from pvpdw_cosim.export.ctree import BENCH, cmake_build, export_c
from pvpdw_cosim.fmu.build import build_key
from pvpdw_cosim.params import STATES, default_state
from pvpdw_cosim.records import replacing
from pvpdw_cosim.simulate import (
    COMM_STEP_FRACTION,
    FIRST_COMM_STEP,
    MIN_COMM_STEP,
    RECORD_VARIABLES,
    STEP_FIELDS,
)


def driver() -> Path:
    """The built C loop (cached); BuildError when it cannot be built."""
    if os.name == "nt":
        raise BuildError("the C loop (bench_loop.c) needs POSIX dlopen and clock_gettime")
    source = (resources.files("pvpdw_cosim.fmu_build") / BENCH).read_bytes()
    exe = cache_dir(build_key()) / f"bench_loop-{hashlib.sha256(source).hexdigest()[:12]}"
    seal = exe.with_name(exe.name + ".json")
    if stamped(seal, "benchmark driver") is not None:
        return exe
    work = Path(tempfile.mkdtemp(prefix=".bench-loop-build-", dir=exe.parent))
    export_c(work / "src", bench=True)
    built = cmake_build(work / "src", work / "build", "Release", bench=True)
    if "bench" not in built:
        raise BuildError(f"the build finished but bench_loop is not in {work / 'build'}")
    with replacing(exe) as tmp:    # never a half-written program under the final name
        shutil.copy2(built["bench"], tmp)
    stamp(seal, {"bench": exe})
    shutil.rmtree(work, ignore_errors=True)   # (kept when the build fails: the log is in it)
    return exe


def _floor(exe: Path, mode: str, **args) -> dict:
    """Run a floor mode of the program at the table's start state (the quadratures at 0),
    no inputs, the default parameters; its JSON."""
    from pvpdw_cosim import params as parameters
    from pvpdw_cosim.model import biped
    _, u, _, _ = biped.symbols()
    args |= {"x": _join([*default_state(), 0.0, 0.0]), "u": _join([0.0] * u.numel()),
             "p": _join(float(v) for v in parameters.vector())}
    r = subprocess.run([str(exe), mode, *(f"{k}={v}" for k, v in args.items())],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"the C floor ({mode}) failed (exit {r.returncode}): {r.stderr.strip()[-300:]}")
    return json.loads(r.stdout)


def run_rhs(exe: Path, calls: int, repeats: int) -> dict:
    """CPU seconds per call of the generated right-hand side (pvpdw_ode, linked into the
    program, compiled as the FMU's library): `repeats` runs of `calls` calls ("cpu")."""
    return _floor(exe, "rhs", calls=calls, repeats=repeats)


def run_rk8(exe: Path, stances: int, repeats: int, steps: int, T: float) -> dict:
    """The fixed-step 8th-order Runge-Kutta loop in C over one stance phase of duration T in
    `steps` steps: CPU seconds per stance ("cpu", per run), RHS calls per stance ("n_rhs"),
    the end state and that of 16 x the steps ("x_end", "x_ref")."""
    return _floor(exe, "rk8", stances=stances, repeats=repeats, steps=steps, T=repr(float(T)))


def record_layout(sim) -> tuple[list[int], int, int]:
    """Value references of the per-step record (as Simulator.record), index of T and alpha."""
    vrs = [sim.vr[n] for n in RECORD_VARIABLES]
    keys = list(STEP_FIELDS)
    return vrs, keys.index("T"), keys.index("alpha")


def library(sim) -> Path:
    """The shared library in the Simulator's extracted FMU."""
    import fmpy
    name = sim.md.coSimulation.modelIdentifier + fmpy.sharedLibraryExtension
    folder = fmpy.platform_tuple if sim.fmi_version == 3 else fmpy.platform
    return Path(sim.unzip_dir) / "binaries" / folder / name


def _join(values) -> str:
    return ",".join(repr(v) if isinstance(v, float) else str(v) for v in values)


def run_loop(exe: Path, sim, steps: int, repeats: int, warmup: int, tol: float) -> dict:
    """Run the C loop: `repeats` timed runs of `steps` heel strikes from the table's start
    state, after one untimed run of `warmup`. Returns the program's JSON (CPU seconds per run
    in "cpu", the RHS evaluations of the last run in "n_rhs", its first record in "first",
    as (alpha, T) also in "first_alpha_T"; the command line in "argv")."""
    vrs, i_T, i_alpha = record_layout(sim)
    args = {"lib": library(sim), "guid": sim.md.guid, "steps": steps, "repeats": repeats,
            "warmup": warmup, "tol": repr(float(tol)),
            "first_comm_step": repr(FIRST_COMM_STEP), "comm_step_fraction": repr(COMM_STEP_FRACTION),
            "min_comm_step": repr(MIN_COMM_STEP),
            "vr_tol": sim.vr["tol"], "vr_u": _join([sim.vr["u1_ext"], sim.vr["u2_ext"]]),
            "vr_x": _join(sim.vr[s] for s in STATES), "x": _join(default_state()),
            "vr_count": sim.vr["step_count"], "vr_rhs": sim.vr.get("rhs_evaluations", -1),
            "vr_rec": _join(vrs), "i_T": i_T}
    out = run_json([str(exe), *(f"{k}={v}" for k, v in args.items())], "the C loop")
    out["first_alpha_T"] = (out["first"][i_alpha], out["first"][i_T])
    return out


def run_json(argv: list[str], what: str) -> dict:
    """Run a C loop (exit 3: the FMU refused a call) and return the JSON it printed, with
    its command line in "argv"."""
    r = subprocess.run(argv, capture_output=True, text=True)
    if r.returncode == 3:
        raise FMUError(f"the FMU refused a call of {what}: {r.stderr.strip()[-300:]}")
    if r.returncode != 0:
        raise RuntimeError(f"{what} failed (exit {r.returncode}): {r.stderr.strip()[-300:]}")
    out = json.loads(r.stdout)
    out["argv"] = argv
    return out
