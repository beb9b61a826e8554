"""The benchmark's output: the table, the notes, the accuracy check, the targets, the machine
and the JSON form of all of it."""
from __future__ import annotations

import math
import os
import platform
import shutil
import subprocess
from pathlib import Path

from pvpdw_cosim.bench.core import Row
from pvpdw_cosim.bench.fmi3 import overhead_target


def time_text(row: Row) -> str:
    """The row's median as printed in the table."""
    if row.seconds is None:
        return "n/a"
    if row.unit == "step":
        return f"{row.seconds * 1e6:,.1f} us/step"
    return f"{row.seconds:.3f} s"


def _rhs_text(row: Row) -> str:
    if not row.n_rhs:
        return "n/a"
    return f"{row.n_rhs:,.0f}" + ("/step" if row.unit == "step" else "")


def _per_rhs_text(row: Row) -> str:
    v = row.per_rhs
    return "n/a" if v is None else f"{v * 1e9:,.0f} ns"


def ratio(rows: dict[str, Row], a: str, b: str) -> float | None:
    ra, rb = rows.get(a), rows.get(b)
    if ra is None or rb is None or not ra.seconds or not rb.seconds:
        return None
    return ra.seconds / rb.seconds


def _pct(x: float) -> str:
    return f"{x * 100:+.0f} %"


def _overhead(rows: dict[str, Row]) -> tuple[str, bool | None]:
    """The Simulator's overhead on the C loop, from the medians of interleaved repeats."""
    r = rows.get("fmpy-sim")
    m = r.extra.get("vs_c_loop") if r else None
    if not m:
        return "n/a (needs fmpy-sim and c-loop in one run: their repeats are interleaved)", None
    rounds = m["rounds"]
    text = f"Simulator {_pct(m['overhead'])} (medians of {len(rounds)} interleaved repeats"
    if len(rounds) > 1:
        text += f"; per repeat {_pct(min(rounds))} .. {_pct(max(rounds))}"
    return text + ")", m["overhead"] <= 0.2


def _vs_floor(rows: dict[str, Row], key: str, limit: float) -> tuple[str, bool | None]:
    """A row at the floor's accuracy against the floor: the ratio of the medians of their
    interleaved repeats, and the range of the per-round ratios."""
    r, f = rows.get(key), rows.get("rk8-floor")
    if not r or not f or not r.seconds or not f.seconds:
        return f"n/a (needs {key} and rk8-floor in one run)", None
    x = r.seconds / f.seconds
    rounds = [a / b for a, b in zip(r.repeats, f.repeats)]
    text = f"{key} {x:.2f}x the floor ({r.seconds * 1e6:.1f} against {f.seconds * 1e6:.1f} us/step"
    if len(rounds) > 1:
        text += f"; per round {min(rounds):.2f} .. {max(rounds):.2f}x"
    return text + ")", x <= limit


def _sweep(rows: dict[str, Row]) -> tuple[str, bool | None]:
    """sweep-1p judged; the 1e-8 and the split sweeps shown beside it."""
    parts = []
    for key in ("sweep-1p", "sweep-1p-1e-08", "sweep-2p"):
        r = rows.get(key)
        if not r or r.seconds is None:
            continue
        text = f"{key} {r.seconds:.2f} s"
        if "cpu" in r.extra:
            text += f" (CPU {r.extra['cpu']:.2f} s)"
        if r.extra.get("rhs_per_step"):
            text += f", {r.extra['rhs_per_step']:,.0f} RHS evals/step"
        if key == "sweep-2p":
            text += " (two half-range sweeps: other work, not judged)"
        elif "tol" in r.extra:
            text += f" at tol {r.extra['tol']:g}"
        parts.append(text)
    r = rows.get("sweep-1p")
    return "; ".join(parts) or "n/a", None if not r or r.seconds is None else r.seconds < 2.0


def targets(rows: dict[str, Row], acc: dict) -> list[tuple[str, str, bool | None]]:
    """(target, where it stands, passed) for the project's goals."""
    out = []
    r = rows.get("fmpy-sim")
    out.append(("step through fmpy (Simulator) <= 0.1 ms CPU",
                "n/a" if not r or r.seconds is None else f"{r.seconds * 1e3:.4f} ms",
                None if not r or r.seconds is None else r.seconds <= 1e-4))
    x = ratio(rows, "scipy-numpy", "fmpy-sim")
    eq = acc.get("passed")
    out.append((">= 150x faster than scipy solve_ivp + numpy at equal accuracy",
                "n/a" if x is None else f"{x:.0f}x" + ("" if eq else " (accuracy check failed)"),
                None if x is None else bool(x >= 150 and eq)))
    out.append(("Python overhead on top of the C loop <= 20 %", *_overhead(rows)))
    out.append(overhead_target(rows))
    out.append(("C loop at equal accuracy <= 1.3x the floor (fixed-step RK8)",
                *_vs_floor(rows, "c-loop-eq", 1.3)))
    out.append(("Python-API step at equal accuracy <= 1.5x the floor",
                *_vs_floor(rows, "fmpy-sim-eq", 1.5)))
    out.append(("R = 0.3 l_T sweep < 2 s (one sweep, the harness's default tol)", *_sweep(rows)))
    c = rows.get("continuation")
    cg = rows.get("continuation-cg")
    out.append(("continuation, 80 points with multipliers < 5 s",
                "n/a" if not c or c.seconds is None else f"{c.seconds:.2f} s (CPU {c.extra.get('cpu', math.nan):.2f} s)"
                + ("" if not cg or cg.seconds is None else f"; codegen {cg.seconds:.2f} s"),
                None if not c or c.seconds is None else c.seconds < 5.0))
    pd = rows.get("pd-curve")
    out.append(("period-1 doubling curve, 50 points with codegen <= 10 s",
                "n/a" if not pd or pd.seconds is None else f"{pd.seconds:.2f} s ({pd.extra['points']} points)",
                None if not pd or pd.seconds is None else pd.seconds <= 10.0))
    at = rows.get("atlas")
    b = at.extra.get("bench_atlas", {}) if at else {}
    full = bool(b) and b["grid"][0].endswith(":100")
    out.append(("100 x 100 atlas at tol 1e-10 <= 60 s on 2 cores",
                "n/a" if not at or at.seconds is None else f"{at.seconds:.1f} s ({b['grid'][0].split(':')[-1]} x "
                f"{b['grid'][1].split(':')[-1]})",
                None if not at or at.seconds is None or not full else at.seconds <= 60.0))
    share = b.get("c_loop_share")
    out.append((">= 60 % of the 2-worker atlas's wall time in the FMU's C loop",
                "n/a" if not share else f"{100 * share['of_total']:.1f} % end to end, "
                f"{100 * share['of_map']:.1f} % of the map",
                None if not share or not full else share["of_total"] >= 0.6))
    out.append(("atlas efficiency from 1 to 2 workers >= 0.8 (idle machine)",
                "n/a" if not b else f"{b['efficiency_1_to_n']:.2f} (map), {b['efficiency_1_to_n_total']:.2f} "
                "(end to end)",
                None if not b or not full else b["efficiency_1_to_n"] >= 0.8))
    return out


def machine() -> dict[str, str]:
    import casadi
    import fmpy
    import numpy as np
    import scipy
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = platform.processor() or "unknown"
    cc = shutil.which(os.environ.get("CC", "cc"))
    cc_version = (subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines() or ["?"])[0] \
        if cc else "none"
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "n/a"
    return {"nproc": str(os.cpu_count()), "cpu": cpu, "load average (1/5/15 min, at the end)": load,
            "os": platform.platform(),
            "python": platform.python_version(), "casadi": casadi.__version__,
            "fmpy": fmpy.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "cc": cc_version}


def format_table(rows: list[Row], markdown: bool = False) -> str:
    by = {r.key: r for r in rows}
    base = by.get("fmpy-sim")
    head = ["row", "what", "median", "RHS evals", "per eval", "vs fmpy-sim"]
    lines = []
    for r in rows:
        if r.unit == "step" and base is not None and base.seconds and r.seconds:
            rel = f"{r.seconds / base.seconds:.3g}x"
        else:
            rel = ""
        lines.append([r.key, r.label, time_text(r), _rhs_text(r), _per_rhs_text(r), rel])
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(line) + " |" for line in lines]
        return "\n".join(out)
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(head)]

    def fmt(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))
    return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(line) for line in lines])


def text(rows: list[Row], acc: dict, info: dict, markdown: bool = False, quick: bool = False) -> str:
    """The whole report as printed by `pvpdw bench`."""
    by = {r.key: r for r in rows}
    parts = ["quick sizes (a smoke test): the figures are not measurements and the targets are "
             "not judged", ""] if quick else []
    parts += [format_table(rows, markdown), ""]
    parts.append("notes:")
    parts += [f"  {r.key}: {r.note}" for r in rows if r.note]
    parts.append("")
    if "fmu_vs_scipy" in acc:
        line = (f"accuracy check (first {acc['steps_compared']} steps, alpha and T): "
                f"|scipy-numpy - FMU| = {acc['fmu_vs_scipy']:.1e} (limit 1e-6): "
                + ("PASSED" if acc["passed"] else "FAILED"))
        if "fmu_error" in acc:
            line += (f"; errors against the FMU at tol 1e-12: FMU {acc['fmu_error']:.1e}, "
                     f"scipy {acc['scipy_error']:.1e}")
        parts.append(line)
    else:
        parts.append("accuracy check: not run")
    parts.append("")
    parts.append("targets:")
    for what, where, ok in targets(by, acc):
        mark = "n/a " if ok is None else "----" if quick else ("pass" if ok else "MISS")
        parts.append(f"  [{mark}] {what}: {where}")
    parts.append("")
    parts.append("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    return "\n".join(parts)


def to_json(rows: list[Row], acc: dict, info: dict) -> dict:
    by = {r.key: r for r in rows}
    return {"rows": [{"key": r.key, "label": r.label, "seconds": r.seconds, "unit": r.unit,
                      "n_rhs": r.n_rhs, "seconds_per_rhs": r.per_rhs, "repeats": r.repeats,
                      "note": r.note, "extra": r.extra} for r in rows],
            "accuracy": acc, "machine": info,
            "targets": [{"target": t, "value": v, "passed": ok} for t, v, ok in targets(by, acc)]}
