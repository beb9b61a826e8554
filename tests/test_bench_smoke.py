"""The benchmark runs end to end at tiny sizes (not a measurement: it only must not rot).

No time is asserted here: speed is the benchmark's business, and this test must pass on a
loaded machine. It checks what the run produced: every row, finite positive figures, the
ratios the targets are computed from, the accuracy check."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

from pvpdw_cosim import bench
from pvpdw_cosim.bench import baseline

ROOT = Path(__file__).resolve().parents[1]


def test_bench_quick_runs_every_row(tmp_path, fmu_path):
    out = tmp_path / "bench.json"
    # a subprocess: the sweep rows start worker processes, which re-import the main module
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run.py"), "--quick", "--json", str(out)],
                       capture_output=True, text=True, timeout=900)   # a hang guard, not a speed limit
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads(out.read_text())
    keys = [row["key"] for row in data["rows"]]
    expected = [k for k in bench.ALL_ROWS if k not in bench.QUICK_SKIP]
    assert keys == expected
    rows = {row["key"]: row for row in data["rows"]}
    for k in ("fmpy-sim", "c-loop", "rk8-floor", "c-loop-eq", "fmpy-sim-eq", "scipy-numpy", "scipy-casadi",
              "cvodes", "sweep-1p"):
        assert rows[k]["seconds"] and rows[k]["seconds"] > 0, k
        assert rows[k]["n_rhs"] and rows[k]["n_rhs"] > 0, k
    for row in data["rows"]:   # every measured figure is a finite positive number
        for name in ("seconds", "n_rhs", "seconds_per_rhs"):
            v = row[name]
            assert v is None or (math.isfinite(v) and v > 0), (row["key"], name, v)
        assert row["seconds"] is not None, (row["key"], row["note"])
    # the ratios behind the targets are computed (what passes is the benchmark's verdict)
    speedup = next(t for t in data["targets"] if "faster than scipy" in t["target"])
    assert speedup["value"].endswith("x"), speedup
    assert float(speedup["value"].split("x")[0]) > 0
    vs = rows["fmpy-sim"]["extra"]["vs_c_loop"]
    assert math.isfinite(vs["overhead"]) and vs["rounds"], vs
    # both FMU paths count the same evaluations: the same calls reach the same solver
    assert rows["fmpy-sim"]["n_rhs"] == rows["c-loop"]["n_rhs"]
    # and so for FMI 3, whose overhead over its own C loop is measured in the same run
    assert rows["fmpy-sim-3"]["n_rhs"] == rows["c-loop-3"]["n_rhs"]
    vs3 = rows["fmpy-sim-3"]["extra"]["vs_c_loop"]
    assert math.isfinite(vs3["overhead"]) and vs3["rounds"], vs3
    assert "the same as the Simulator's" in rows["c-loop-3"]["note"]
    assert rows["fmpy-sim-eq"]["n_rhs"] == rows["c-loop-eq"]["n_rhs"]
    # the floor: 12 steps of 12 calls (and f at the start); it costs at least its calls, and
    # 12 steps of the 8th-order formula over one stance agree with 16 x as many
    floor = rows["rk8-floor"]
    assert floor["n_rhs"] == 145 and math.isclose(floor["extra"]["rhs_calls_s"], 144 * floor["extra"]["rhs_call_s"])
    assert floor["extra"]["stance_error"] < 1e-8
    assert rows["c-loop-eq"]["n_rhs"] > rows["c-loop"]["n_rhs"]
    assert rows["fmpy-sim-eq"]["extra"]["alpha_error_3_steps"] < 1e-9
    for key in ("c-loop-eq", "fmpy-sim-eq"):   # the ratios to the floor are computed
        t = next(t for t in data["targets"] if t["value"].startswith(f"{key} "))
        assert float(t["value"].split("x the floor")[0].split()[-1]) > 0, t
    acc = data["accuracy"]
    assert acc["passed"] and acc["fmu_vs_scipy"] < 1e-6
    # step, scipy, overhead (FMI 2, 3), floor x 2, sweep, continuation, curve, atlas x 3
    assert len(data["targets"]) == 12
    share = rows["atlas"]["extra"]["bench_atlas"]["c_loop_share"]   # the atlas's C-loop share
    assert 0 < share["of_total"] < share["of_map"] and share["c_s_per_rhs"] > 0, share
    # the printed table names every row and the accuracy verdict
    for k in expected:
        assert k in r.stdout
    assert "PASSED" in r.stdout and "targets:" in r.stdout


def test_numpy_baseline_is_the_model():
    """The hand-written numpy RHS and impact agree with biped.py."""
    assert baseline.check_numpy_model(baseline.NumpyBiped()) < 1e-9
    assert baseline.check_numpy_model(baseline.NumpyBiped({"l_T": -0.2, "R": 0.5, "psi": 0.1})) < 1e-9
