"""Generate a model's C code: CasADi functions plus a header written from the variable table.

The hand-written FMI layer (fmu_build/fmi2_biped.c for the biped) includes `model_vars.h`
and the CasADi header; it never names a value reference or a start value itself. Every
function takes the model (pvpdw_cosim.fmu.model.FMUModel); the default is the biped.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import casadi as ca

from pvpdw_cosim.fmu.model import BIPED, FMUModel
from pvpdw_cosim.model.variables import Table

MODEL_IDENTIFIER = BIPED.identifier
C_PREFIX = BIPED.c_prefix
MODEL_C = BIPED.model_c
VARS_H = "model_vars.h"
SIZES_H = "model_sizes.h"

# kinds, in the order the C layer's enum expects them
KINDS = ("parameter", "setting", "state", "input", "output", "step", "diagnostic", "derivative", "start")


def _c_double(value: float | None) -> str:
    if value is None:
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return repr(float(value))


def _c_ident(name: str) -> str:
    return name.replace("(", "_").replace(")", "")


def generate_model_c(out_dir: Path, model: FMUModel = BIPED) -> dict[str, ca.Function]:
    """Write the model's C file and header (all its functions in one file) into out_dir."""
    fns = model.functions(model.c_prefix)
    cg = ca.CodeGenerator(model.model_c, {"with_header": True, "casadi_real": "double"})
    for f in fns.values():
        cg.add(f)
    out_dir.mkdir(parents=True, exist_ok=True)
    cg.generate(str(out_dir) + "/")
    return fns


def guid(out_dir: Path, table: Table, model: FMUModel = BIPED) -> str:
    """A GUID fixed by the generated model, the table and the FMI layer's sources, so FMU
    states serialized by one build are refused by any other."""
    from importlib import resources
    h = hashlib.sha256((out_dir / model.model_c).read_bytes())
    h.update(repr(table.variables).encode())
    for name in sorted(n for n in set(model.layer.values()) if n.endswith((".c", ".h", ".inc"))):
        h.update((resources.files("pvpdw_cosim.fmu_build") / name).read_bytes())
    d = h.hexdigest()
    return f"{{{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"


def n_indicators(fns: dict[str, ca.Function]) -> int:
    """Event indicators of the model (heel strike, fall): the size of its indicator function
    (0 for a model without one)."""
    return fns["indicators"].size1_out(0) if "indicators" in fns else 0


def generate_vars_h(out_dir: Path, fns: dict[str, ca.Function], table: Table, model_guid: str,
                    model: FMUModel = BIPED) -> None:
    """Write model_sizes.h (counts, work sizes: all the solver needs) and model_vars.h
    (value references, start values, ranges, names, kinds; includes model_sizes.h)."""
    reals = [v for v in table.variables if v.type == "Real"]
    real_inputs = [v for v in table.section("input") if v.type == "Real"]
    int_inputs = [v for v in table.section("input") if v.type == "Integer"]
    ints = [v for v in table.variables if v.type == "Integer"]
    bools = [v for v in table.variables if v.type == "Boolean"]
    reals.sort(key=lambda v: v.value_reference)
    params = table.model_parameters
    header = f"/* Generated from {Path(model.table_path).name} by pvpdw_cosim.fmu.codegen: do not edit. */"
    sizes = [
        header, "#ifndef MODEL_SIZES_H", "#define MODEL_SIZES_H", "",
        f"#define N_REAL {len(reals)}", f"#define N_INTEGER {len(ints)}",
        f"#define N_BOOLEAN {len(bools)}",
        f"#define N_STATES {len(table.section('state'))}",
        f"#define N_INPUTS {len(real_inputs)}",
        f"#define N_INTEGER_INPUTS {len(int_inputs)}",
        f"#define N_OUTPUTS {len(table.section('output'))}",
        f"#define N_PARAMS {len(params)}",
        f"#define N_INDICATORS {n_indicators(fns)}",
        # the last N_QUADRATURES states are quadratures (biped.quadrature_rates)
        f"#define N_QUADRATURES {fns['integrand'].size1_out(0) if 'integrand' in fns else 0}",
        f"#define N_KINKS {fns['kinks'].size1_out(0) if 'kinks' in fns else 0}",
    ]
    # CasADi work sizes: the maximum over all functions, so one work area serves all
    for what in ("arg", "res", "iw", "w"):
        size = max(getattr(f, f"sz_{what}")() for f in fns.values())
        sizes.append(f"#define SZ_{what.upper()} {max(size, 1)}")
    sizes += ["", "#endif", ""]
    (out_dir / SIZES_H).write_text("\n".join(sizes))
    lines = [
        header, "#ifndef MODEL_VARS_H", "#define MODEL_VARS_H", "#include <math.h>", "",
        f'#include "{SIZES_H}"', "",
        f'#define MODEL_IDENTIFIER_STR "{model.identifier}"',
        f'#define MODEL_GUID "{model_guid}"',
        "",
        "enum { " + ", ".join(f"KIND_{k.upper()}" for k in KINDS) + " };",
        "",
    ]
    # value references are unique across types: Reals 0 .. N_REAL - 1, then the Integers,
    # then the Booleans, each a contiguous block (model.variables.load)
    int_base, bool_base = len(reals), len(reals) + len(ints)
    for block, base in ((reals, 0), (ints, int_base), (bools, bool_base)):
        if sorted(v.value_reference for v in block) != list(range(base, base + len(block))):
            raise ValueError("value references are not one contiguous block per type")
    lines += [f"#define VR_INTEGER_BASE {int_base}", f"#define VR_BOOLEAN_BASE {bool_base}",
              "#define N_VR (VR_BOOLEAN_BASE + N_BOOLEAN)", ""]
    ints.sort(key=lambda v: v.value_reference)
    bools.sort(key=lambda v: v.value_reference)
    for v in reals + ints + bools:
        lines.append(f"#define VR_{_c_ident(v.name)} {v.value_reference}")
    lines.append("")

    def arr(ctype: str, name: str, items: list[str]) -> None:
        lines.append(f"static const {ctype} {name}[] = {{")
        lines.extend(f"    {it}," for it in items)
        lines.append("};")

    index_in_kind = {}
    for kind in KINDS:
        for i, v in enumerate(table.section(kind)):
            index_in_kind[v.name] = i
    for i, v in enumerate(params):
        index_in_kind[v.name] = i   # parameters and settings index the p vector
    arr("char*", "REAL_NAME", [f'"{v.name}"' for v in reals])
    arr("int", "REAL_KIND", [f"KIND_{v.section.upper()}" for v in reals])
    arr("int", "REAL_INDEX", [str(index_in_kind[v.name]) for v in reals])
    arr("double", "REAL_START", [_c_double(v.start) for v in reals])
    arr("double", "REAL_MIN", [_c_double(v.min) for v in reals])
    arr("double", "REAL_MAX", [_c_double(v.max) for v in reals])
    arr("int", "REAL_MIN_EXCL", [str(int(v.min_exclusive)) for v in reals])
    arr("int", "REAL_MAX_EXCL", [str(int(v.max_exclusive)) for v in reals])
    arr("char*", "INTEGER_NAME", [f'"{v.name}"' for v in ints] or ['""'])
    arr("int", "INTEGER_KIND", [f"KIND_{v.section.upper()}" for v in ints] or ["-1"])
    arr("int", "INTEGER_START", [str(int(v.start or 0)) for v in ints] or ["0"])
    arr("char*", "BOOLEAN_NAME", [f'"{v.name}"' for v in bools] or ['""'])
    arr("int", "BOOLEAN_START", [str(int(bool(v.start))) for v in bools] or ["0"])
    arr("int", "BOOLEAN_PARAM_INDEX", [str(index_in_kind[v.name]) for v in bools] or ["-1"])
    for key, rows in (("STATE", table.section("state")), ("INPUT", real_inputs),
                      ("INTEGER_INPUT", int_inputs), ("OUTPUT", table.section("output")),
                      ("DERIVATIVE", table.section("derivative"))):
        arr("int", f"{key}_VR", [str(v.value_reference) for v in rows] or ["-1"])
    starts = table.section("start")   # start-state parameters and the states they set
    lines.append(f"#define N_START {len(starts)}")
    if starts:   # (a table without them gets no arrays: an array nothing reads is a warning)
        arr("int", "START_PARAM_VR", [str(v.value_reference) for v in starts])
        arr("int", "START_STATE_VR", [str(table[v.start_of].value_reference) for v in starts])
    step_reals = [v for v in table.section("step") if v.type == "Real"]
    lines.append(f"#define N_STEP_REAL {len(step_reals)}")
    arr("int", "STEP_REAL_VR", [str(v.value_reference) for v in step_reals] or ["-1"])
    arr("int", "PARAM_VR", [str(v.value_reference) if v.type == "Real" else "-1" for v in params] or ["-1"])
    lines += _hybrid_lines(model, fns)
    lines += ["", "#endif", ""]
    (out_dir / VARS_H).write_text("\n".join(lines))


def _c_string(text: str) -> str:
    return json.dumps(text)   # ASCII text: JSON's escapes are C's


def _hybrid_lines(model: FMUModel, fns: dict[str, ca.Function]) -> list[str]:
    """The hybrid parts' names for the C layer (model.hybrid): IND_<name> for each event
    indicator, and the margins' and conditions' counts and messages, checked against the
    sizes of the functions that compute them."""
    lines = [f"#define IND_{name} {i}" for i, name in enumerate(model.indicators)]
    if model.indicators and len(model.indicators) != n_indicators(fns):
        raise ValueError(f"{len(model.indicators)} indicator names for {n_indicators(fns)} indicators")
    for key, fn, rows in (("MARGIN", "margins", model.margins), ("CONDITION", "conditions", model.conditions)):
        if not rows:
            continue
        if fns[fn].size1_out(0) != len(rows):
            raise ValueError(f"{len(rows)} {fn} named for {fns[fn].size1_out(0)} computed")
        lines.append(f"#define N_{key}S {len(rows)}")
        # only the messages: a names array nothing reads would be an unused variable
        lines.append(f"static const char* {key}_TEXT[] = {{")
        lines.extend(f"    {_c_string(row[1])},   /* {row[0]} */" for row in rows)
        lines.append("};")
    return lines


def generate(out_dir: Path, table: Table | None = None, model: FMUModel = BIPED) -> str:
    """Generate all model C into out_dir; return the GUID."""
    table = table or model.table
    fns = generate_model_c(out_dir, model)
    model_guid = guid(out_dir, table, model)
    generate_vars_h(out_dir, fns, table, model_guid, model)
    return model_guid
