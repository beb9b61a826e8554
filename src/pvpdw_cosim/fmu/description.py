"""Write modelDescription.xml from the variable table and the model's Jacobian sparsity."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import casadi as ca

from pvpdw_cosim import __version__
from pvpdw_cosim.fmu.codegen import MODEL_IDENTIFIER, n_indicators
from pvpdw_cosim.model import biped
from pvpdw_cosim.model.variables import Table, Variable

# SI base-unit exponents of the units the table uses (FMI 2 BaseUnit attributes)
UNITS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2}, "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "kg.m2": {"kg": 1, "m": 2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
    "N.s": {"kg": 1, "m": 1, "s": -1}, "1": {},
}

LOG_CATEGORIES = {
    "logEvents": "heel strikes and other events",
    "logStatusWarning": "falls and non-physical impacts",
    "logStatusError": "rejected calls and invalid values",
    "logAll": "everything",
}


def _fmt(value: float | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value))


def _scalar(v: Variable, index_of: dict[str, int]) -> ET.Element:
    sv = ET.Element("ScalarVariable", name=v.name, valueReference=str(v.value_reference),
                    description=v.description, causality=v.causality, variability=v.variability)
    if v.initial:
        sv.set("initial", v.initial)
    attrs: dict[str, str] = {}
    if v.type == "Real":
        if v.unit:
            attrs["unit"] = v.unit
        if v.derivative_of:
            attrs["derivative"] = str(index_of[v.derivative_of])
        if v.min is not None:
            attrs["min"] = _fmt(v.min)
        if v.max is not None:
            attrs["max"] = _fmt(v.max)
    if v.start is not None and v.initial != "calculated":
        attrs["start"] = _fmt(v.start)
    ET.SubElement(sv, v.type, attrs)
    return sv


def _dependencies(table: Table, jacobian: ca.Function, index_of: dict[str, int]) -> dict[str, str]:
    """For each derivative and continuous output: the states and inputs it depends on."""
    sp = jacobian.sparsity_out(0)
    rows = [f"der({s.name})" for s in table.section("state")] + table.names("output")
    cols = table.names("state") + table.names("input")
    deps: dict[str, list[int]] = {r: [] for r in rows}
    for r, c in zip(*sp.get_triplet()):
        deps[rows[r]].append(index_of[cols[c]])
    return {r: " ".join(str(i) for i in sorted(d)) for r, d in deps.items()}


def model_description(table: Table, guid: str, jacobian_sparsity: ca.Function,
                      source_files: list[str] | None = None) -> str:
    """The modelDescription.xml text for one FMU offering both interfaces."""
    index_of = {v.name: i + 1 for i, v in enumerate(table.variables)}
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": MODEL_IDENTIFIER, "guid": guid,
        "description": "Asano & Luo's biped with semicircular feet and a torso on a bisecting "
                       "hip mechanism, driven by pseudo virtual passive dynamic walking",
        "generationTool": f"pvpdw-cosim {__version__} (CasADi {ca.__version__})",
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": str(n_indicators(biped.functions())),
    })
    common = {"modelIdentifier": MODEL_IDENTIFIER, "canGetAndSetFMUstate": "true",
              "canSerializeFMUstate": "true", "providesDirectionalDerivative": "true",
              "canNotUseMemoryManagementFunctions": "false"}
    me = ET.SubElement(root, "ModelExchange", {**common, "completedIntegratorStepNotNeeded": "true"})
    cs = ET.SubElement(root, "CoSimulation", {
        **common, "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0"})
    if source_files:
        for element in (me, cs):
            files = ET.SubElement(element, "SourceFiles")
            for name in source_files:
                ET.SubElement(files, "File", name=name)
    units = ET.SubElement(root, "UnitDefinitions")
    used = sorted({u for v in table.variables for u in (v.unit,) if u})
    for u in used:
        if u not in UNITS:
            raise ValueError(f"unit {u!r} of the variable table has no BaseUnit definition")
        unit = ET.SubElement(units, "Unit", name=u)
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[u].items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, desc in LOG_CATEGORIES.items():
        ET.SubElement(cats, "Category", name=name, description=desc)
    ET.SubElement(root, "DefaultExperiment", startTime="0", stopTime="30", stepSize="0.01")
    mv = ET.SubElement(root, "ModelVariables")
    for v in table.variables:
        mv.append(_scalar(v, index_of))
    deps = _dependencies(table, jacobian_sparsity, index_of)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for v in table.variables:
        if v.causality == "output":
            ET.SubElement(outs, "Unknown", index=str(index_of[v.name]),
                          dependencies=deps.get(v.name, ""))
    ders = ET.SubElement(ms, "Derivatives")
    for v in table.section("derivative"):
        ET.SubElement(ders, "Unknown", index=str(index_of[v.name]), dependencies=deps[v.name])
    init = ET.SubElement(ms, "InitialUnknowns")
    for v in table.variables:
        if v.causality == "output" or v.section == "derivative":
            ET.SubElement(init, "Unknown", index=str(index_of[v.name]))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
