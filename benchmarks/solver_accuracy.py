"""The co-simulation solver's cost at equal accuracy, before and after, in one run.

    python benchmarks/solver_accuracy.py --before 4ae9b2d   # about 15 s (the former solver)
    python benchmarks/solver_accuracy.py --before main --repeats 5 --no-callgrind

Variants (all through `pvpdw_cosim.simulate.Simulator`, from the table's start state):

  before   the FMU built from the sources of git revision --before (default main), measured
           with this tree's Simulator (its solver: Dormand-Prince 5(4), abs_work under
           error control)
  dopri5   this tree, setting dop853 = false (Dormand-Prince 5(4), quadratures out of the
           error control, kinks integrated piecewise)
  dop853   this tree's default (DOP853)

Accuracy: Simulator.run_steps(20, tol), errors of alpha, T and SR over the first 3 and all 20
steps against a reference run (dop853 at tol 1e-14, the smallest the FMU accepts). How far
that reference can be trusted is shown by the other variants at tol 1e-14 and by the
independent scipy step map (DOP853, rtol = atol = 1e-13). The Table I 1-period gait is
flip-unstable (multiplier -1.58), so an error grows about 2000x over 20 steps.

Cost: Simulator.run_steps(1000, tol): the FMU's counters per gait step and CPU time per step
(time.process_time, median of --repeats, variants interleaved); a C driver that makes the
same FMI calls (the FMU without Python): its CPU time per step natively (the steps after the
20th, median of --repeats) and its instructions per step under callgrind (a 220-step run
minus a 20-step run, so start-up is left out; repeatable under load). The 1000-step runs leave the unstable
1-period gait for the stable 2-period one after about 40 steps, so their cost is mostly that
gait's; the accuracy columns are for the first 20 steps only.

Uses only the public Simulator API, fmpy and the standard library (scipy's cross-check
imports pvpdw_cosim.periodic and is left out with a note if that has moved).
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
import zipfile
from pathlib import Path

import numpy as np

from pvpdw_cosim.simulate import Simulator

KEYS = ("alpha", "T", "SR")
COUNTERS = ("rhs_evaluations", "solver_steps", "rejected_steps", "quadrature_evaluations")
TOL_REF = 1e-14
TARGET = 1e-10            # alpha error over the first 3 steps for the equal-accuracy rows
TOL_GRID = [float(f"{10 ** e:.3g}") for e in np.arange(-7.0, -13.01, -1 / 3)]


# ---------------------------------------------------------------------------- the "before" FMU
BUILD_CODE = """
import sys
from pathlib import Path
site, out = sys.argv[1], sys.argv[2]
sys.path.insert(0, site)
import pvpdw_cosim
assert pvpdw_cosim.__file__.startswith(site), pvpdw_cosim.__file__
try:                                   # the layout since "one room per job"
    from pvpdw_cosim.fmu.build import build_fmu
except ImportError:                    # before it
    from pvpdw_cosim.fmu import build_fmu
build_fmu(Path(out))
"""


def _git(*args: str, cwd: Path) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


def _lay_out_package(tree: Path, site: Path) -> None:
    """Copy the tree's packages to site/ as pyproject.toml's [tool.setuptools] maps them."""
    cfg = tomllib.loads((tree / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapping = cfg.get("package-dir", {})
    for pkg in cfg["packages"]:
        parts = pkg.split(".")
        src = tree.joinpath(*parts)                       # no mapping: the package's own folder
        for n in range(len(parts), -1, -1):               # the longest mapped prefix wins
            key = ".".join(parts[:n])
            if key in mapping:
                src = (tree / mapping[key]).joinpath(*parts[n:])
                break
        dest = site / Path(*parts)
        dest.mkdir(parents=True, exist_ok=True)
        for f in src.iterdir():
            if f.is_file():
                shutil.copy2(f, dest / f.name)


def before_fmu(rev: str, cache: Path) -> tuple[Path, str]:
    """The FMU of revision `rev` (built once, then cached by commit)."""
    top = Path(_git("rev-parse", "--show-toplevel", cwd=Path(__file__).parent))
    sha = _git("rev-parse", rev, cwd=top)
    out = cache / f"before-{sha[:12]}.fmu"
    if not out.exists():
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            tree, site = Path(tmp) / "tree", Path(tmp) / "site"
            tree.mkdir()
            archive = subprocess.run(["git", "archive", sha], cwd=top, capture_output=True, check=True).stdout
            subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
            _lay_out_package(tree, site)
            subprocess.run([sys.executable, "-c", BUILD_CODE, str(site), str(out)], check=True)
    return out, sha


# ---------------------------------------------------------------------------- measurements
class Variant:
    def __init__(self, name: str, sim: Simulator, params: dict | None):
        self.name, self.sim, self.params = name, sim, params

    def run(self, n: int, tol: float):
        return self.sim.run_steps(n, tol=tol, params=self.params)

    def counters(self) -> list[float]:
        return [float(self.sim.fmu.getInteger([self.sim.vr[c]])[0]) if c in self.sim.vr else math.nan
                for c in COUNTERS]


def columns(run) -> dict[str, np.ndarray]:
    return {k: run.column(k) for k in KEYS}


def errors(x: dict, ref: dict) -> dict[str, float]:
    out = {}
    for k in KEYS:
        d = np.abs(x[k] - ref[k][:len(x[k])])
        out[f"{k}3"], out[f"{k}20"] = float(d[:3].max()), float(d.max())
    return out


def scipy_reference(n: int) -> dict | str:
    """The independent step map (periodic.simulation: scipy DOP853, rtol = atol = 1e-13)."""
    try:
        from pvpdw_cosim.params import default_state, vector
        from pvpdw_cosim.periodic.scipy_map import simulate
    except ImportError as e:   # moved by a restructuring: say so rather than fail
        return f"not run ({e})"
    run = simulate(np.array(default_state()), vector(), n, rtol=1e-13, atol=1e-13)
    if len(run.steps) < n:
        return f"not run (scipy: {run.reason})"
    return {k: np.array([s.record[k] for s in run.steps]) for k in KEYS}


def tol_for_target(grid_errors: dict[float, float]) -> float | None:
    """The loosest grid tol from which on every tighter grid tol meets TARGET."""
    best = None
    for tol in sorted(grid_errors):          # tightest first
        if grid_errors[tol] <= TARGET:
            best = tol
        else:
            break
    return best


# ---------------------------------------------------------------------------- callgrind
DRIVER_C = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*alloc)(size_t, size_t);
    void (*free)(void *);
    void (*step_finished)(void *, int);
    void *env;
} Callbacks;
static void logger(void *e, const char *i, int s, const char *c, const char *m, ...) {
    (void)e; (void)i; (void)s; (void)c; (void)m;
}
typedef void *(*Inst)(const char *, int, const char *, const char *, const Callbacks *, int, int);
typedef int (*Setup)(void *, int, double, double, int, double);
typedef int (*Plain)(void *);
typedef int (*SetR)(void *, const unsigned *, size_t, const double *);
typedef int (*SetB)(void *, const unsigned *, size_t, const int *);
typedef int (*GetI)(void *, const unsigned *, size_t, int *);
typedef int (*GetR)(void *, const unsigned *, size_t, double *);
typedef int (*Step)(void *, double, double, int);
typedef void (*FreeI)(void *);
#define SYM(T, n) T n = (T)dlsym(so, #n); if (!n) { fprintf(stderr, "no %s\n", #n); return 2; }
int main(int argc, char **argv) {
    /* so guid n_strikes tol vr_tol vr_step_count vr_T_last [vr_boolean value] */
    void *so = dlopen(argv[1], RTLD_NOW);
    Callbacks cb = {logger, calloc, free, NULL, NULL};
    const int n = atoi(argv[3]);
    const double tol = atof(argv[4]);
    const unsigned vr_tol = atoi(argv[5]), vr_count = atoi(argv[6]), vr_T = atoi(argv[7]);
    int count = 0;
    double t = 0, h = 0.3, cpu20 = 0;
    struct timespec ts;
    if (!so) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    SYM(Inst, fmi2Instantiate) SYM(Setup, fmi2SetupExperiment) SYM(Plain, fmi2EnterInitializationMode)
    SYM(Plain, fmi2ExitInitializationMode) SYM(SetR, fmi2SetReal) SYM(SetB, fmi2SetBoolean)
    SYM(GetI, fmi2GetInteger) SYM(GetR, fmi2GetReal) SYM(Step, fmi2DoStep) SYM(Plain, fmi2Terminate)
    SYM(FreeI, fmi2FreeInstance)
    void *c = fmi2Instantiate("loop", 1, argv[2], "", &cb, 0, 0);
    if (!c) return 3;
    fmi2SetReal(c, &vr_tol, 1, &tol);
    if (argc > 9) { unsigned vr = atoi(argv[8]); int v = atoi(argv[9]); fmi2SetBoolean(c, &vr, 1, &v); }
    fmi2SetupExperiment(c, 0, 0, 0, 0, 0);
    if (fmi2EnterInitializationMode(c) || fmi2ExitInitializationMode(c)) return 4;
    while (count < n) {   /* the Simulator's gait-following communication step */
        int now;
        if (fmi2DoStep(c, t, h, 1) != 0) return 5;
        t += h;
        fmi2GetInteger(c, &vr_count, 1, &now);
        if (now > count) {
            double T;
            fmi2GetReal(c, &vr_T, 1, &T);
            count = now;
            h = 0.8 * T > 1e-3 ? 0.8 * T : 1e-3;
            if (count == 20) {
                clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
                cpu20 = ts.tv_sec + 1e-9 * ts.tv_nsec;
            }
        }
    }
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    /* strikes, time, CPU seconds a step after the 20th */
    printf("%d %.17g %.17g\n", count, t, (ts.tv_sec + 1e-9 * ts.tv_nsec - cpu20) / (count - 20));
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    return 0;
}
"""


class NativeLoop:
    """The C driver: instructions per step under callgrind, CPU time per step natively."""

    def __init__(self, workdir: Path):
        self.workdir = workdir
        self.problem = None
        self.exe = workdir / "solver_loop"
        cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        self.valgrind = shutil.which("valgrind")
        if not cc:
            self.problem = "no C compiler"
        else:
            (workdir / "solver_loop.c").write_text(DRIVER_C)
            subprocess.run([cc, "-O2", str(workdir / "solver_loop.c"), "-ldl", "-o", str(self.exe)], check=True)

    def _instructions(self, so: Path, guid: str, n: int, tol: float, vrs: list[str]) -> int:
        out = self.workdir / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(self.exe),
                        str(so), guid, str(n), repr(tol), *vrs], check=True, capture_output=True)
        m = re.search(r"^(?:summary|totals):\s*(\d+)", out.read_text(), re.M)
        return int(m.group(1))

    def _target(self, fmu: Path, params: dict | None) -> tuple[Path, str, list[str]]:
        import fmpy
        md = fmpy.read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        d = self.workdir / f"{fmu.parent.name}-{fmu.stem}"
        if not d.exists():
            with zipfile.ZipFile(fmu) as z:
                z.extractall(d)
        so = next((d / "binaries").rglob("*.so"))
        args = [str(vr["tol"]), str(vr["step_count"]), str(vr["T_last"])]
        for name, value in (params or {}).items():
            args += [str(vr[name]), str(int(bool(value)))]
        return so, md.guid, args

    def instructions(self, fmu: Path, tol: float, params: dict | None) -> float:
        """Instructions per step: a 220-step run minus a 20-step run, over 200."""
        so, guid, args = self._target(fmu, params)
        a = self._instructions(so, guid, 20, tol, args)
        b = self._instructions(so, guid, 220, tol, args)
        return (b - a) / 200

    def cpu_us(self, fmu: Path, tol: float, params: dict | None, steps: int) -> float:
        """CPU time per step (us) of a native run, the steps after the 20th."""
        so, guid, args = self._target(fmu, params)
        out = subprocess.run([str(self.exe), str(so), guid, str(steps + 20), repr(tol), *args],
                             capture_output=True, text=True, check=True).stdout.split()
        return float(out[2]) * 1e6


# ---------------------------------------------------------------------------- main
def _load() -> list[str]:
    path = Path("/proc/loadavg")
    return path.read_text().split()[:3] if path.exists() else ["?"]


def fmt(v: float, spec: str = ".2e") -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="main", help="git revision of the 'before' FMU (default main)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=1000, help="steps of the timed runs")
    ap.add_argument("--no-callgrind", action="store_true")
    ap.add_argument("--no-before", action="store_true", help="this tree's variants only")
    args = ap.parse_args(argv)
    t_start = time.time()
    cache = Path(os.environ.get("PVPDW_CACHE") or Path.home() / ".cache" / "pvpdw-cosim") / "solver-accuracy"

    after = Simulator()
    variants = []
    if not args.no_before:
        fmu, sha = before_fmu(args.before, cache)
        variants.append(Variant("before", Simulator(fmu), None))
        print(f"before: {args.before} = {sha[:12]} ({fmu})")
    variants += [Variant("dopri5", after, {"dop853": False}), Variant("dop853", after, {"dop853": True})]
    print(f"after: this tree ({after.path})")

    # -------------------------------------------------------------- reference and its floor
    ref_variant = variants[-1]
    ref = columns(ref_variant.run(20, TOL_REF))
    print(f"\nReference: dop853 at tol {TOL_REF:g}, 20 steps. Its disagreement with other references:")
    print(f"{'reference':28s} " + " ".join(f"{k + n:>9s}" for k in KEYS for n in ("3", "20")))
    for v in variants[:-1]:
        e = errors(columns(v.run(20, TOL_REF)), ref)
        print(f"{v.name + ' tol 1e-14':28s} " + " ".join(f"{e[k + n]:9.1e}" for k in KEYS for n in ("3", "20")))
    sp = scipy_reference(20)
    if isinstance(sp, str):
        print(f"{'scipy DOP853 1e-13':28s} {sp}")
    else:
        e = errors(sp, ref)
        print(f"{'scipy DOP853 1e-13':28s} " + " ".join(f"{e[k + n]:9.1e}" for k in KEYS for n in ("3", "20")))

    # -------------------------------------------------------------- accuracy over the tol grid
    print("\nalpha error over the first 3 steps and RHS evaluations per step (20-step runs) by tol:")
    print(f"{'tol':>9s} " + " ".join(f"{v.name + ' err':>12s} {'evals':>7s}" for v in variants))
    grid: dict[str, dict[float, float]] = {v.name: {} for v in variants}
    for tol in TOL_GRID:
        cells = []
        for v in variants:
            e = errors(columns(v.run(20, tol)), ref)
            grid[v.name][tol] = e["alpha3"]
            cells.append(f"{e['alpha3']:12.1e} {v.counters()[0] / 20:7.0f}")
        print(f"{tol:9.2g} " + " ".join(cells))
    target_tol = {v.name: tol_for_target(grid[v.name]) for v in variants}
    print(f"tol from which on the alpha error stays <= {TARGET:g}: "
          + ", ".join(f"{k} {fmt(t, '.3g')}" for k, t in target_tol.items()))

    # -------------------------------------------------------------- cost rows
    rows = []
    for v in variants:
        tols = [1e-8, 1e-10] + ([target_tol[v.name]] if target_tol[v.name] else [])
        for tol in dict.fromkeys(tols):
            rows.append({"variant": v, "tol": tol, "label": "alpha 1e-10" if tol == target_tol[v.name] else ""})
    for r in rows:
        v, tol = r["variant"], r["tol"]
        r.update(errors(columns(v.run(20, tol)), ref))
        v.run(args.steps, tol)
        c = v.counters()
        r["evals"], r["steps"], r["rejected"], r["quad"] = (x / args.steps for x in c)
        r["times"] = []
    native = NativeLoop(Path(tempfile.mkdtemp(prefix="solver-loop-")))
    load_before = _load()
    for r in rows:
        r["c_times"] = []
    for _ in range(args.repeats):
        for r in rows:
            t0 = time.process_time()
            r["variant"].run(args.steps, r["tol"])
            r["times"].append((time.process_time() - t0) / args.steps * 1e6)
            if not native.problem:
                r["c_times"].append(native.cpu_us(r["variant"].sim.path, r["tol"], r["variant"].params,
                                                  args.steps))
    load_after = _load()
    for r in rows:
        v = r["variant"]
        r["instr"] = math.nan
        if not args.no_callgrind and not native.problem and native.valgrind:
            r["instr"] = native.instructions(v.sim.path, r["tol"], v.params)

    base = {r["tol"]: r for r in rows if r["variant"].name == variants[0].name}
    print(f"\nCost per gait step (Simulator.run_steps({args.steps}), CPU median of {args.repeats}) and errors "
          f"against the reference (max over the first 3 / 20 steps):")
    head = (f"{'variant':8s} {'tol':>8s} {'':11s} {'evals':>6s} {'steps':>6s} {'rej':>5s} {'quad':>5s} "
            f"{'us':>6s} {'C us':>6s} {'Minstr':>7s} {'vs before':>9s} "
            + " ".join(f"{k + n:>8s}" for k in KEYS for n in ("3", "20")))
    print(head)
    ref = base.get(1e-10)
    for r in rows:
        us, c_us = statistics.median(r["times"]), statistics.median(r["c_times"]) if r["c_times"] else math.nan
        ratio = r["instr"] if not math.isnan(r["instr"]) else c_us
        ref_ratio = (ref["instr"] if not math.isnan(ref["instr"]) else statistics.median(ref["c_times"])) \
            if ref and ref["c_times"] else math.nan
        print(f"{r['variant'].name:8s} {r['tol']:8.2g} {r['label']:11s} {r['evals']:6.1f} {r['steps']:6.2f} "
              f"{r['rejected']:5.2f} {fmt(r['quad'], '5.0f')} {us:6.1f} {fmt(c_us, '6.1f')} "
              f"{fmt(r['instr'] / 1e6, '7.3f')} {fmt(ref_ratio / ratio, '8.2f')}x "
              + " ".join(f"{r[k + n]:8.1e}" for k in KEYS for n in ("3", "20")))
    print(f"\nload average {' '.join(load_before)} before the timed runs, {' '.join(load_after)} after "
          f"({os.cpu_count()} CPUs).")
    print("evals: right-hand-side evaluations; quad: evaluations of the quadratures' integrand and kink "
          "functions (not counted by 'before', which had none); both per gait step. us: CPU time of "
          "Simulator.run_steps (Python, ctypes and the FMU); C us: CPU time of the C driver making the same "
          "FMI calls (the FMU alone); Minstr: its instructions under callgrind; 'vs before': the "
          "instruction ratio to before at tol 1e-10 (C us if callgrind did not run).")
    if native.problem:
        print(f"C driver: not run ({native.problem})")
    elif not native.valgrind:
        print("callgrind: not run (valgrind not found)")
    print(f"total {time.time() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
