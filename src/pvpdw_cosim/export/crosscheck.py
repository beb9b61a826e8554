"""FMI Cross-Check style reference results: `<model>_ref.opt` and `<model>_ref.csv`.

The format follows the rules of the FMI Cross-Check (github.com/modelica/fmi-cross-check):

- `<model>_ref.opt`: one `Name,value` pair per line, with StartTime, StopTime, StepSize
  (the communication step for co-simulation) and RelTol;
- `<model>_ref.csv`: comma-separated, a header of double-quoted variable names, `time` first,
  then every output of the FMU, one row per communication point.

`<model>` is the FMU's file name without `.fmu`. The reference is a co-simulation run through
fmpy from the FMU's start values (the Table I gait). Every value is finite: before the first
heel strike (step_count = 0) the step outputs describe the start state (t_impact_last = the
start time, alpha_last = alpha_prev_last = -theta1, `*_plus` = the start state, the others 0).
"""
from __future__ import annotations

import math
from pathlib import Path

import fmpy
import numpy as np
from fmpy.util import read_csv

from pvpdw_cosim.errors import DataError

START_TIME = 0.0
STOP_TIME = 10.0
STEP_SIZE = 0.01
REL_TOL = 1e-10


def reference_paths(fmu_path: str | Path) -> tuple[Path, Path]:
    """(`<model>_ref.csv`, `<model>_ref.opt`) next to the FMU."""
    fmu_path = Path(fmu_path)
    stem = fmu_path.name[:-4] if fmu_path.name.endswith(".fmu") else fmu_path.stem
    return fmu_path.with_name(stem + "_ref.csv"), fmu_path.with_name(stem + "_ref.opt")


def output_names(fmu_path: str | Path) -> list[str]:
    md = fmpy.read_model_description(str(fmu_path))
    return [v.name for v in md.modelVariables if v.causality == "output"]


def simulate(fmu_path: str | Path, opts: dict[str, float], names: list[str] | None = None) -> np.ndarray:
    """A co-simulation run through fmpy with the settings of an opt file."""
    names = names or output_names(fmu_path)
    return fmpy.simulate_fmu(
        str(fmu_path), fmi_type="CoSimulation", start_time=opts["StartTime"],
        stop_time=opts["StopTime"], output_interval=opts["StepSize"],
        relative_tolerance=opts["RelTol"], output=names, validate=False)


def _literal(value: float) -> str:
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return "nan" if math.isnan(value) else repr(float(value))


def write_csv(path: Path, result: np.ndarray, names: list[str] | None = None) -> None:
    """Write a structured result array in the cross-check CSV format (full precision).

    Columns: time, then `names` (default: the result's fields) in that order.
    """
    names = ["time", *[n for n in (names or result.dtype.names) if n != "time"]]
    with open(path, "w", newline="\n") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in result:
            f.write(",".join(_literal(row[n].item()) for n in names) + "\n")


def write_opt(path: Path, opts: dict[str, float]) -> None:
    with open(path, "w", newline="\n") as f:
        for key in ("StartTime", "StopTime", "StepSize", "RelTol"):
            f.write(f"{key},{opts[key]!r}\n")


def default_opts() -> dict[str, float]:
    return {"StartTime": START_TIME, "StopTime": STOP_TIME, "StepSize": STEP_SIZE, "RelTol": REL_TOL}


def write_reference(fmu_path: str | Path) -> list[Path]:
    """Simulate the FMU and write `<model>_ref.csv` and `<model>_ref.opt` next to it."""
    fmu_path = Path(fmu_path)
    csv_path, opt_path = reference_paths(fmu_path)
    opts = default_opts()
    names = output_names(fmu_path)
    result = simulate(fmu_path, opts, names)
    write_opt(opt_path, opts)
    write_csv(csv_path, result, names)   # in the order of modelDescription.xml
    return [csv_path, opt_path]


def read_opt(path: str | Path) -> dict[str, float]:
    """Read an opt file as the cross-check scripts do, with their checks."""
    opts: dict[str, float] = {}
    for line in Path(path).read_text().splitlines():
        segments = line.split(",")
        if len(segments) == 2:
            opts[segments[0]] = float(segments[1])
    for key in ("StepSize", "StartTime", "StopTime", "RelTol"):
        if key not in opts:
            raise DataError(f"{path}: missing element {key!r}")
    if not opts["StartTime"] < opts["StopTime"]:
        raise DataError(f"{path}: StartTime must be < StopTime")
    if not 0 <= opts["StepSize"] <= opts["StopTime"] - opts["StartTime"]:
        raise DataError(f"{path}: StepSize must be >= 0 and <= StopTime - StartTime")
    return opts


def read_reference(path: str | Path) -> np.ndarray:
    """Read a reference CSV (fmpy's reader of the cross-check format)."""
    return read_csv(str(path))


def max_deviation(result: np.ndarray, reference: np.ndarray, names: list[str] | None = None) -> dict[str, float]:
    """Per column, the largest |result - reference| at the reference's times.

    Rows are matched by position (both runs use the reference's communication points; their
    times are checked to agree). A NaN counts as agreeing only with a NaN.
    """
    if len(result) != len(reference):
        raise ValueError(f"{len(result)} rows against {len(reference)} in the reference")
    dt = float(np.max(np.abs(result["time"] - reference["time"])))
    out = {"time": dt}
    for name in names or [n for n in reference.dtype.names if n != "time"]:
        a = np.asarray(result[name], dtype=float)
        b = np.asarray(reference[name], dtype=float)
        both_nan = np.isnan(a) & np.isnan(b)
        diff = np.where(both_nan, 0.0, np.abs(a - b))
        out[name] = float(np.max(np.where(np.isnan(diff), np.inf, diff)))
    return out
