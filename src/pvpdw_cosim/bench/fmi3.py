"""The FMI 3 step rows: the Simulator on the FMI 3.0 FMU against the same calls in C.

  fmpy-sim-3   Simulator.run_steps on the FMI 3.0 build of the same sources (heel strikes in
               bulk: each fmi3DoStep goes through up to 64 of them and their records are read
               in one fmi3GetFloat64 of strike_records, kept as rows: the records become
               dicts when Run.steps is first read, after the clock; no FMU state saved),
               time.process_time
  c-loop-3     those calls in C (fmu_build/bench_loop3.c) on the same binary, CPU clock

Their repeats are interleaved (one of each per round, the order alternating), so the Python
overhead over the C loop for FMI 3 (a target, <= 20 %) is the ratio of medians measured in
the same run, with the per-round ratios as its spread.
"""
from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

from pvpdw_cosim.bench import native
from pvpdw_cosim.bench.core import TOL, Context, Row, cpu_time, median, not_available
from pvpdw_cosim.cache import cache_dir, stamp, stamped
from pvpdw_cosim.errors import BuildError
from pvpdw_cosim.fmu.description import STRIKE_VARIABLES
from pvpdw_cosim.params import STATES, default_state
from pvpdw_cosim.records import replacing
from pvpdw_cosim.simulate import FMI3_HORIZON, STEP_FIELDS, Simulator

SIM3 = ("fmpy-sim-3", "FMI 3 FMU via fmpy: Simulator.run_steps")
C_LOOP3 = ("c-loop-3", "FMI 3 FMU from C: same calls, dlopen")
SOURCE = "bench_loop3.c"
OVERHEAD_GOAL = 0.2


def driver3() -> Path:
    """The built FMI 3 C loop (cached by its source's hash); BuildError when it cannot be built."""
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or sys.platform == "win32":
        raise BuildError("the FMI 3 C loop (bench_loop3.c) needs a C compiler (cc), POSIX dlopen and clock_gettime")
    source = (resources.files("pvpdw_cosim.fmu_build") / SOURCE).read_bytes()
    exe = cache_dir("bench") / f"bench_loop3-{hashlib.sha256(source).hexdigest()[:12]}"
    seal = exe.with_name(exe.name + ".json")
    if stamped(seal, "benchmark driver") is not None:
        return exe
    with replacing(exe) as tmp, tempfile.TemporaryDirectory(dir=exe.parent) as work:
        src = Path(work) / SOURCE   # never a half-written program under the final name
        src.write_bytes(source)
        r = subprocess.run([cc, "-O2", "-std=c99", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                            str(src), "-o", str(tmp), "-ldl"], capture_output=True, text=True)
        if r.returncode != 0:
            raise BuildError(f"{SOURCE} did not compile: {r.stderr.strip()[-300:]}")
    stamp(seal, {"bench": exe})
    return exe


def run_loop3(exe: Path, sim: Simulator, steps: int, repeats: int, warmup: int, tol: float) -> dict:
    """Run the FMI 3 C loop on `sim`'s binary: its JSON (CPU seconds per run in "cpu", RHS
    evaluations of the last run in "n_rhs", its first record in "first"), the command in "argv"."""
    bulk, j = sim.bulk, ",".join
    if bulk is None:
        raise BuildError(f"{sim.path} has no strike_records (an FMU built before them); rebuild it")
    argv = [str(exe), str(native.library(sim)), sim.md.guid, str(steps), str(repeats), str(warmup),
            repr(float(tol)), repr(FMI3_HORIZON * bulk.rows), str(sim.vr["tol"]),
            j(str(sim.vr[n]) for n in ("u1_ext", "u2_ext")),
            j(str(sim.vr[s]) for s in STATES), j(repr(x) for x in default_state()), str(sim.vr["step_count"]),
            str(sim.vr.get("rhs_evaluations", -1)),
            j(str(x) for x in (*(sim.vr[n] for n in STRIKE_VARIABLES), bulk.rows, bulk.array.shape[1]))]
    out = native.run_json(argv, "the FMI 3 C loop")
    if out["fell"] or out["steps"] != steps:
        raise RuntimeError(f"the FMI 3 C loop's Table I run fell after {out['steps']} steps")
    return out


def _rounds(ctx: Context) -> dict:
    """CPU seconds per step of fmpy-sim-3 and c-loop-3 (those in this run), measured once."""
    if "fmi3 rounds" in ctx.results:
        return ctx.results["fmi3 rounds"]
    from pvpdw_cosim.fmu.build import ensure_fmu
    s, n = ctx.sizes, ctx.sizes.fmu_steps
    out: dict = {"sim": [], "c": [], "c_out": {}, "error": None}
    ctx.results["fmi3 rounds"] = out
    parts = [p for p, key in (("sim", SIM3[0]), ("c", C_LOOP3[0])) if key in ctx.keys]
    try:
        exe = driver3() if "c" in parts else None
    except BuildError as e:
        out["error"] = str(e)
        parts = [p for p in parts if p != "c"]
    with Simulator(ensure_fmu(fmi_version=3)) as sim:
        out["path"], out["first"] = sim.path, sim.run_steps(1, tol=TOL).steps[0]
        if "sim" in parts:
            sim.run_steps(s.warmup_steps, tol=TOL)
        for r in range(s.repeats):
            for who in parts if r % 2 == 0 else parts[::-1]:
                if who == "sim":
                    t, run = cpu_time(lambda: sim.run_steps(n, tol=TOL))
                    if run.fell or len(run.steps) != n:
                        raise RuntimeError(f"the FMI 3 Table I run fell after {len(run.steps)} steps: {run.reason}")
                    out["sim"].append(t / n)
                    out["n_rhs"] = sim.get(["rhs_evaluations"])[0] / n
                else:
                    out["c_out"] = run_loop3(exe, sim, n, 1, s.warmup_steps if r == 0 else 0, TOL)
                    out["c"].append(out["c_out"]["cpu"][0] / n)
    out["interleaved"] = len(parts) == 2
    return out


def _spread(times: list[float]) -> str:
    return "1 repeat" if len(times) < 2 else f"{len(times)} repeats {min(times) * 1e6:.1f} .. {max(times) * 1e6:.1f} us"


def fmpy_sim_3(ctx: Context) -> Row:
    """Simulator.run_steps(n, tol=1e-8) on the FMI 3 FMU: CPU time per step."""
    m = _rounds(ctx)
    n = ctx.sizes.fmu_steps
    extra = {}
    if m["interleaved"]:
        extra["vs_c_loop"] = {"overhead": median(m["sim"]) / median(m["c"]) - 1,
                              "rounds": [a / b - 1 for a, b in zip(m["sim"], m["c"])]}
    how = "interleaved with c-loop-3" if m["interleaved"] else "alone"
    return Row(*SIM3, median(m["sim"]), "step", n_rhs=m.get("n_rhs"), repeats=m["sim"], extra=extra,
               note=f"{n} steps/repeat, {_spread(m['sim'])} ({how}); heel strikes in bulk (strike_records), "
                    "records kept as rows (dicts on first read of Run.steps, not timed)")


def c_loop_3(ctx: Context) -> Row:
    """The FMI 3 Simulator's calls in C on the same binary: CPU time per step."""
    m = _rounds(ctx)
    if not m["c"]:
        return not_available(*C_LOOP3, "step", m["error"] or "the FMI 3 C loop did not run")
    n, out = ctx.sizes.fmu_steps, m["c_out"]
    first = [*(m["first"][k] for k in STEP_FIELDS), *m["first"]["state_plus"]]
    diff = max(abs(a - b) for a, b in zip(out["first"], first, strict=True))
    same = "the same as the Simulator's" if diff == 0 else f"{diff:.1e} from the Simulator's"
    return Row(*C_LOOP3, median(m["c"]), "step", n_rhs=None if out["n_rhs"] < 0 else out["n_rhs"] / n,
               repeats=m["c"], extra={"command": out["argv"]},
               note=f"{n} steps/repeat, {_spread(m['c'])}; clock_gettime CPU; {out['do_steps'] / n:.2f} "
                    f"doStep/step; first heel strike's record {same}")


def overhead_target(rows: dict[str, Row]) -> tuple[str, str, bool | None]:
    """The target: the FMI 3 Simulator's overhead over its C loop, from interleaved medians."""
    what = f"Python overhead on top of the C loop, FMI 3 <= {OVERHEAD_GOAL * 100:.0f} %"
    r = rows.get(SIM3[0])
    m = r.extra.get("vs_c_loop") if r else None
    if not m:
        return what, "n/a (needs fmpy-sim-3 and c-loop-3 in one run)", None
    rounds = m["rounds"]
    text = f"Simulator {m['overhead'] * 100:+.0f} % (medians of {len(rounds)} interleaved repeats"
    if len(rounds) > 1:
        text += f"; per repeat {min(rounds) * 100:+.0f} .. {max(rounds) * 100:+.0f} %"
    return what, text + ")", m["overhead"] <= OVERHEAD_GOAL
