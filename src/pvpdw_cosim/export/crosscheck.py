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

`write_cross_check` writes the whole FMI Cross-Check tree of the four FMUs (`pvpdw
cross-check DIR`): per FMU at most 10 chosen variables (REF_VARIABLES), the controllers fed the
biped's outputs of the same run (`<model>_in.csv`), and the same run inside each FMU as an
FMI-LS-REF experiment (github.com/modelica/fmi-ls-ref: extra/org.fmi-standard.fmi-ls-ref/
with fmi-ls-manifest.xml, an EXP file and its CSVs).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
from fmpy.util import read_csv

from pvpdw_cosim import __version__
from pvpdw_cosim.errors import DataError, InputError
from pvpdw_cosim.fmu.build import FMI_VERSIONS, ensure_fmu
from pvpdw_cosim.fmu.model import FMUModel
from pvpdw_cosim.fmu.platforms import host
from pvpdw_cosim.records import replacing
from pvpdw_cosim.systems.controllers import MODELS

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
    _write_text(path, _csv_text(result[names]))


def write_opt(path: Path, opts: dict[str, float]) -> None:
    _write_text(path, "".join(f"{key},{opts[key]!r}\n" for key in ("StartTime", "StopTime", "StepSize", "RelTol")))


def _write_text(path: Path, text: str) -> None:
    """Write `text` with Unix newlines, whole or not at all (records.replacing)."""
    with replacing(path) as tmp, open(tmp, "w", newline="\n") as f:
        f.write(text)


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


# ---------------------------------------------------------------- the FMI Cross-Check layout
# fmus/<2.0|3.0>/<cs|me>/<platform>/<tool>/<version>/<Model>/ (github.com/modelica/fmi-cross-check),
# the platform named as the cross-check names it for each FMI version
TOOL = "pvpdw-cosim"
PLATFORM = {"2.0": "linux64", "3.0": "x86_64-linux"}
# at most 10 variables per reference (the cross-check's rule), chosen to show the gait
REF_VARIABLES = {
    "biped": ["thetaH", "x_hip", "y_hip", "E", "step_count", "t_impact_last", "alpha_last", "T_last",
              "theta1_plus", "dtheta1_plus"],
    "pvpdw_law": ["u1", "u2"],
    "stepcontrol": ["dphi", "dphi_raw", "updates"],
    "energytrack": ["dphi", "E_error"],
}
# a controller's recorded input: the biped outputs of the Table I run it is fed (same names)
INPUTS = {"pvpdw_law": ["thetaH"], "stepcontrol": ["step_count", "theta1_plus", "dtheta1_plus", "dtheta2_plus"],
          "energytrack": ["thetaH", "E"]}
KINDS = {"cs": "CoSimulation", "me": "ModelExchange"}
LS_REF = "extra/org.fmi-standard.fmi-ls-ref"
LS_REF_VERSION = "1.0.0-alpha.1"
LS_REF_DESCRIPTION = "Layered Standard providing information on related files included in an FMU."


def recorded_input(name: str, opts: dict[str, float]) -> np.ndarray | None:
    """The input of controller `name` (None for the biped): the biped's outputs of the Table I
    co-simulation run over the reference's communication points, `time` first."""
    if name not in INPUTS:
        return None
    biped = simulate(ensure_fmu(), opts, INPUTS[name])
    return biped[["time", *INPUTS[name]]]


def reference_run(fmu_path: Path, name: str, kind: str, opts: dict[str, float]) -> tuple[np.ndarray, np.ndarray | None]:
    """(result, input) of the reference run of the FMU of `name` through fmpy."""
    stimuli = recorded_input(name, opts)
    result = fmpy.simulate_fmu(
        str(fmu_path), fmi_type=KINDS[kind], start_time=opts["StartTime"], stop_time=opts["StopTime"],
        output_interval=opts["StepSize"], relative_tolerance=opts["RelTol"], input=stimuli,
        output=REF_VARIABLES[name], validate=False)
    return result[["time", *REF_VARIABLES[name]]], stimuli   # (fmpy orders model exchange's by type)


def ls_ref_files(name: str, result: np.ndarray, stimuli: np.ndarray | None, opts: dict[str, float]) -> dict[str, str]:
    """The FMI-LS-REF files (name in the FMU -> text) of the reference run: the manifest, one
    experiment (an EXP file) and its reference (and stimuli) CSV."""
    files: dict[str, str] = {}
    ns = "http://fmi-standard.org/fmi-ls-manifest"
    ET.register_namespace("fmi-ls", ns)
    root = ET.Element("fmiReferences", {f"{{{ns}}}fmi-ls-name": "org.fmi-standard.fmi-ls-ref",
                                        f"{{{ns}}}fmi-ls-version": LS_REF_VERSION,
                                        f"{{{ns}}}fmi-ls-description": LS_REF_DESCRIPTION})
    exps = ET.Element("Experiments")
    exp = ET.SubElement(exps, "Experiment", name="table1", startTime=repr(opts["StartTime"]),
                        stopTime=repr(opts["StopTime"]), stepSize=repr(opts["StepSize"]),
                        tolerance=repr(opts["RelTol"]),
                        description="Table I of Asano & Luo from the FMU's start values"
                                    + (", fed the biped's outputs of that run" if stimuli is not None else ""))
    if stimuli is not None:
        ET.SubElement(exp, "Stimuli", source="table1_in.csv")
        files["table1_in.csv"] = _csv_text(stimuli)
    ET.SubElement(exp, "References", source="table1_ref.csv")
    files["table1_ref.csv"] = _csv_text(result)
    ET.SubElement(root, "Related", type="application/x-ma-ls-experiments", source="table1.exp",
                  role="experiment/smoke-test", description="the Table I reference run")
    for f in files:
        ET.SubElement(root, "Related", type="text/csv", source=f,
                      role="result" if f.endswith("_ref.csv") else "testcase",
                      description="reference result" if f.endswith("_ref.csv") else "stimuli of the run")
    for key, tree in (("table1.exp", exps), ("fmi-ls-manifest.xml", root)):
        ET.indent(tree)
        files[key] = '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(tree, encoding="unicode") + "\n"
    return {f"{LS_REF}/{k}": v for k, v in files.items()}


def _csv_text(result: np.ndarray) -> str:
    """A structured array as cross-check CSV text: a header of quoted names, full precision."""
    names = list(result.dtype.names)
    rows = [",".join(f'"{n}"' for n in names)]
    rows += [",".join(_literal(row[n].item()) for n in names) for row in result]
    return "\n".join(rows) + "\n"


def with_ls_ref(fmu_path: Path, out: Path, files: dict[str, str]) -> Path:
    """Write the FMU to `out` (which may be `fmu_path`) with the FMI-LS-REF `files` under
    extra/ (replacing any earlier ones; written whole)."""
    with zipfile.ZipFile(fmu_path) as src:
        members = [(item, src.read(item.filename)) for item in src.infolist()
                   if not item.filename.startswith(LS_REF + "/")]
    with replacing(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for item, data in members:
            z.writestr(item, data)
        for member, text in files.items():
            z.writestr(member, text)
    return out


def embed_reference(fmu_path: str | Path, name: str, opts: dict[str, float] | None = None) -> Path:
    """Put the Table I reference run of the FMU of `name` (biped, pvpdw_law, stepcontrol)
    into the FMU itself, as FMI-LS-REF under extra/."""
    fmu_path = Path(fmu_path)
    opts = opts or default_opts()
    result, stimuli = reference_run(fmu_path, name, "cs", opts)
    return with_ls_ref(fmu_path, fmu_path, ls_ref_files(name, result, stimuli, opts))


def model_dir(root: Path, fmi_version: str, kind: str, identifier: str) -> Path:
    """fmus/<2.0|3.0>/<cs|me>/<platform>/pvpdw-cosim/<version>/<Model>/ under `root`."""
    return root / "fmus" / fmi_version / kind / host().folder(fmi_version) / TOOL / __version__ / identifier


def write_cross_check(root: str | Path, stop_time: float = STOP_TIME) -> list[Path]:
    """Write the FMI Cross-Check tree of all four FMUs (FMI 2.0 and 3.0; the biped for
    co-simulation and model exchange, the controllers for co-simulation, fed the biped's
    outputs of the same run); each FMU carries its reference run as FMI-LS-REF under extra/.
    Returns the model folders."""
    if not (isinstance(stop_time, (int, float)) and math.isfinite(stop_time) and stop_time >= 10 * STEP_SIZE):
        raise InputError(f"stop time {stop_time!r}: the reference run needs a finite stop time >= {10 * STEP_SIZE} s")
    opts = {**default_opts(), "StopTime": float(stop_time)}
    folders = []
    for version in FMI_VERSIONS:
        for name, model in MODELS.items():
            fmu = ensure_fmu(model, version)
            for kind in ("cs", "me") if model.model_exchange else ("cs",):
                folder = model_dir(Path(root), version, kind, model.identifier)
                folder.mkdir(parents=True, exist_ok=True)
                result, stimuli = reference_run(fmu, name, kind, opts)
                with_ls_ref(fmu, folder / f"{model.identifier}.fmu", ls_ref_files(name, result, stimuli, opts))
                csv, opt = reference_paths(folder / f"{model.identifier}.fmu")
                write_opt(opt, opts)
                write_csv(csv, result, REF_VARIABLES[name])
                if stimuli is not None:
                    write_csv(folder / f"{model.identifier}_in.csv", stimuli)
                _write_text(folder / "README.md", _readme(model, name, version, kind, opts, stimuli is not None))
                folders.append(folder)
    return folders


def _readme(model: FMUModel, name: str, version: str, kind: str, opts: dict[str, float], fed: bool) -> str:
    fed_text = (f"The FMU is fed `{model.identifier}_in.csv`: the biped's {', '.join(INPUTS[name])} of "
                "the same run (the biped FMU's co-simulation from its start values).\n\n") if fed else ""
    return (f"# {model.identifier} (FMI {version}, {'co-simulation' if kind == 'cs' else 'model exchange'})\n\n"
            f"{model.description}.\n\n"
            f"Exported by pvpdw-cosim {__version__}. The reference `{model.identifier}_ref.csv` is the Table I run "
            f"of Asano & Luo from the FMU's start values, {opts['StartTime']} to {opts['StopTime']} s, "
            f"communication step {opts['StepSize']} s, relative tolerance {opts['RelTol']}, simulated with fmpy "
            f"{fmpy.__version__}; its variables: {', '.join(REF_VARIABLES[name])}.\n\n{fed_text}"
            f"{ZERO_GAINS if name == 'stepcontrol' else ''}"
            f"The same run is inside the FMU as an FMI-LS-REF experiment ({LS_REF}/).\n")


ZERO_GAINS = ("The controller's gains start at zero (the cross-check sets no parameters), so dphi is 0 "
              "throughout; the run shows the trigger: `updates` counts the updates, one at the start and "
              "one per heel strike.\n\n")
