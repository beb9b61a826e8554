"""Write modelDescription.xml from the variable table and the model's Jacobian sparsity.

The model (pvpdw_cosim.fmu.model.FMUModel, default the biped) gives the identifier, the
description, the interfaces it offers and its log categories."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import casadi as ca

from pvpdw_cosim import __version__
from pvpdw_cosim.fmu.codegen import n_indicators
from pvpdw_cosim.fmu.model import BIPED, FMUModel
from pvpdw_cosim.model.variables import Table, Variable

# SI base-unit exponents of the units the table uses (FMI 2 BaseUnit attributes)
UNITS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2}, "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "kg.m2": {"kg": 1, "m": 2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
    "N.s": {"kg": 1, "m": 1, "s": -1}, "1": {}, "rad/J": {"rad": 1, "kg": -1, "m": -2, "s": 2},
}

# the quantity of each unit: FMI 3.0 gives a Float64 its unit through a Float64Type of this
# name (declaredType), not a `unit` attribute, as the Modelica Reference-FMUs do, so that strict
# importers (fmi-sim's fmi-schema 0.8.0, docs/fmu.md) load the FMU
QUANTITIES: dict[str, str] = {
    "kg": "Mass", "m": "Length", "s": "Time", "rad": "Angle", "rad/s": "AngularVelocity",
    "rad/s2": "AngularAcceleration", "m/s": "Velocity", "m/s2": "Acceleration",
    "kg.m2": "MomentOfInertia", "N.m": "Torque", "J": "Energy", "W": "Power", "N.s": "Impulse",
    "1": "Dimensionless", "rad/J": "AnglePerEnergy",
}

LOG_CATEGORIES = BIPED.log_categories


def _fmt(value: float | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value))


def _scalar(v: Variable, index_of: dict[str, int]) -> ET.Element:
    sv = ET.Element("ScalarVariable", name=v.name, valueReference=str(v.value_reference),
                    description=v.description, causality=v.causality, variability=v.variability)
    if v.initial:
        sv.set("initial", v.initial)
    ET.SubElement(sv, v.type, _value_attributes(v, index_of))
    return sv


def _value_attributes(v: Variable, ref_of: dict[str, int]) -> dict[str, str]:
    """unit, derivative (the state's reference in `ref_of`: FMI 2 index, FMI 3 value
    reference), min, max and start of `v`, as both versions write them."""
    attrs: dict[str, str] = {}
    if v.type == "Real":
        if v.unit:
            attrs["unit"] = v.unit
        if v.derivative_of:
            attrs["derivative"] = str(ref_of[v.derivative_of])
        if v.min is not None:
            attrs["min"] = _fmt(v.min)
        if v.max is not None:
            attrs["max"] = _fmt(v.max)
    if v.start is not None and v.initial != "calculated":
        attrs["start"] = str(int(v.start)) if v.type == "Integer" else _fmt(v.start)
    return attrs


def _dependencies(table: Table, jacobian: ca.Function, index_of: dict[str, int]) -> dict[str, str]:
    """For each derivative and output: the states and inputs it depends on (references in
    `index_of`; an Integer input, a controller's trigger, acts on every output)."""
    sp = jacobian.sparsity_out(0)
    rows = [f"der({s.name})" for s in table.section("state")] + table.names("output")
    cols = table.names("state") + [v.name for v in table.section("input") if v.type == "Real"]
    deps: dict[str, list[int]] = {r: [] for r in rows}
    for r, c in zip(*sp.get_triplet()):
        deps[rows[r]].append(index_of[cols[c]])
    triggers = [index_of[v.name] for v in table.section("input") if v.type == "Integer"]
    for name in table.names("output"):   # an Integer input (a trigger) acts on every output
        deps[name] = sorted(set(deps[name]) | set(triggers))
    return {r: " ".join(str(i) for i in sorted(d)) for r, d in deps.items()}


def model_description(table: Table, guid: str, jacobian_sparsity: ca.Function,
                      source_files: list[str] | None = None, model: FMUModel = BIPED) -> str:
    """The modelDescription.xml text of `model`: co-simulation, and model exchange if the
    model offers it."""
    index_of = {v.name: i + 1 for i, v in enumerate(table.variables)}
    flag = {True: "true", False: "false"}
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model.identifier, "guid": guid,
        "description": model.description,
        "generationTool": f"pvpdw-cosim {__version__} (CasADi {ca.__version__})",
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": str(n_indicators(model.functions(""))),
    })
    common = {"modelIdentifier": model.identifier,
              "canGetAndSetFMUstate": flag[model.can_get_set_state],
              "canSerializeFMUstate": flag[model.can_get_set_state],
              "providesDirectionalDerivative": flag[model.provides_directional_derivative],
              "canNotUseMemoryManagementFunctions": "false"}
    elements = []
    if model.model_exchange:
        elements.append(ET.SubElement(root, "ModelExchange",
                                      {**common, "completedIntegratorStepNotNeeded": "true"}))
    elements.append(ET.SubElement(root, "CoSimulation", {
        **common, "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0"}))
    if source_files:
        for element in elements:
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
    for name, desc in model.log_categories.items():
        ET.SubElement(cats, "Category", name=name, description=desc)
    ET.SubElement(root, "DefaultExperiment", model.default_experiment)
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
    if table.section("derivative"):
        ders = ET.SubElement(ms, "Derivatives")
        for v in table.section("derivative"):
            ET.SubElement(ders, "Unknown", index=str(index_of[v.name]), dependencies=deps[v.name])
    init = ET.SubElement(ms, "InitialUnknowns")
    for v in table.variables:
        if v.causality == "output" or v.section == "derivative":
            ET.SubElement(init, "Unknown", index=str(index_of[v.name]))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# ---------------------------------------------------------------- FMI 3.0
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


# The heel-strike records in bulk of the biped's FMI 3.0 layer (fmu_build/fmi3_biped.c):
# strike_records [STRIKE_ROWS][len(STRIKE_COLUMNS)], one row per heel strike of the last
# fmi3DoStep, in the columns pvpdw_cosim.simulate.RECORD_VARIABLES reads one by one.
STRIKE_ROWS = 64
STRIKE_COLUMNS = ("t_impact_last", "alpha_prev_last", "alpha_last", "T_last", "dX_last", "v_last", "dE_last",
                  "abs_work_last", "SR_last", "impulse_x_last", "impulse_y_last", "liftoff_speed_last",
                  "E_loss_last", "theta1_plus", "theta2_plus", "dtheta1_plus", "dtheta2_plus")
STRIKE_VARIABLES = ("strike_records", "strike_records_filled", "strikes_per_return")


def has_strike_records(model: FMUModel) -> bool:
    """Does `model`'s FMI 3.0 layer keep the heel-strike records in bulk (fmi3_biped.c)?"""
    return "fmi3_biped.c" in model.layer3


def fmi3_extra_references(table: Table, model: FMUModel = BIPED) -> dict[str, int]:
    """The value references FMI 3.0 adds after the table's (as fmu_build/fmi3_biped.c numbers
    them from N_VR, one past the last): the independent variable `time`, then one Float64 per
    event indicator (FMI 3.0 names event indicators by variable), then STRIKE_VARIABLES if
    the layer has them."""
    first = max(v.value_reference for v in table.variables) + 1
    names = ["time"] + [f"indicator_{n}" for n in model.indicators]
    names += list(STRIKE_VARIABLES) if has_strike_records(model) else []
    return {n: first + i for i, n in enumerate(names)}


def _strike_variables(mv: ET.Element, extra: dict[str, int]) -> list[str]:
    """Declare the bulk heel-strike records (see STRIKE_ROWS) in ModelVariables `mv`; the
    value references it adds to the outputs: none. The records are local variables (read by
    value reference, as every variable may be), not outputs, so an importer that reads each
    output as one value (fmi-sim 0.7 does: it asks for 1 value of the 64 x 17 array, which the
    FMU must refuse) never meets them; the scalar outputs carry every strike as before."""
    vr = {n: str(extra[n]) for n in STRIKE_VARIABLES}
    rec = ET.SubElement(mv, "Float64", name="strike_records", valueReference=vr["strike_records"],
                        causality="local", variability="discrete", initial="calculated",
                        description="the records of the heel strikes of the last fmi3DoStep, one row per "
                                    "strike (row j % rows: its j-th), columns " + " ".join(STRIKE_COLUMNS))
    ET.SubElement(rec, "Dimension", start=str(STRIKE_ROWS))
    ET.SubElement(rec, "Dimension", start=str(len(STRIKE_COLUMNS)))
    ET.SubElement(mv, "Int32", name="strike_records_filled", valueReference=vr["strike_records_filled"],
                  causality="local", variability="discrete", initial="calculated",
                  description="heel strikes recorded in strike_records since the last fmi3DoStep began "
                              "(model exchange: since initialization)")
    ET.SubElement(mv, "Int32", name="strikes_per_return", valueReference=vr["strikes_per_return"],
                  causality="parameter", variability="tunable", start="1", min="1", max=str(STRIKE_ROWS),
                  description="with early return (without event mode): the heel strikes an fmi3DoStep "
                              "goes through before it returns early (1: at each)")
    return []


def _variable3(v: Variable, vr_of: dict[str, int]) -> ET.Element:
    attrs = {"name": v.name, "valueReference": str(v.value_reference), "description": v.description,
             "causality": v.causality, "variability": v.variability}
    if v.initial:
        attrs["initial"] = v.initial
    values = _value_attributes(v, vr_of)
    if "unit" in values:
        attrs["declaredType"] = QUANTITIES[values.pop("unit")]
    return ET.Element(FMI3_TYPES[v.type], {**attrs, **values})


def _units3(root: ET.Element, used: set[str]) -> None:
    """UnitDefinitions and one Float64Type per unit in `used` (named after its quantity)."""
    units = ET.SubElement(root, "UnitDefinitions")
    types = []
    for u in sorted(used):
        if u not in UNITS or u not in QUANTITIES:
            raise ValueError(f"unit {u!r} of the variable table has no BaseUnit definition or quantity")
        ET.SubElement(ET.SubElement(units, "Unit", name=u), "BaseUnit", {k: str(e) for k, e in UNITS[u].items()})
        types.append({"name": QUANTITIES[u], "quantity": QUANTITIES[u], "unit": u})
    defs = ET.SubElement(root, "TypeDefinitions")
    for t in sorted(types, key=lambda t: t["name"]):
        ET.SubElement(defs, "Float64Type", t)


def model_description3(table: Table, guid: str, jacobian_sparsity: ca.Function,
                       model: FMUModel = BIPED) -> str:
    """The FMI 3.0 modelDescription.xml of `model` from the same table: Float64, Int32 and
    Boolean variables, an independent `time`, the event indicators as variables; co-simulation
    (with event mode and early return if the model has events: `fmi3_event_mode`), and model
    exchange if the model offers it."""
    vr_of = {v.name: v.value_reference for v in table.variables}
    extra = fmi3_extra_references(table, model)
    flag = {True: "true", False: "false"}
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model.identifier, "instantiationToken": guid,
        "description": model.description,
        "generationTool": f"pvpdw-cosim {__version__} (CasADi {ca.__version__})",
        "variableNamingConvention": "structured"})
    common = {"modelIdentifier": model.identifier,
              "canGetAndSetFMUState": flag[model.can_get_set_state],
              "canSerializeFMUState": flag[model.can_get_set_state],
              "providesDirectionalDerivatives": flag[model.provides_directional_derivative],
              "providesAdjointDerivatives": flag[model.provides_directional_derivative]}
    if model.model_exchange:
        ET.SubElement(root, "ModelExchange", {**common, "needsCompletedIntegratorStep": "false"})
    ET.SubElement(root, "CoSimulation", {
        **common, "canHandleVariableCommunicationStepSize": "true", "hasEventMode": flag[model.fmi3_event_mode],
        "mightReturnEarlyFromDoStep": flag[model.fmi3_event_mode],
        "canReturnEarlyAfterIntermediateUpdate": "false",
        "providesIntermediateUpdate": "false", "maxOutputDerivativeOrder": "0"})
    _units3(root, {v.unit for v in table.variables if v.unit} | {"s"})
    cats = ET.SubElement(root, "LogCategories")
    for name, desc in model.log_categories.items():
        ET.SubElement(cats, "Category", name=name, description=desc)
    ET.SubElement(root, "DefaultExperiment", model.default_experiment)
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", name="time", valueReference=str(extra["time"]), causality="independent",
                  variability="continuous", declaredType=QUANTITIES["s"],
                  description="simulation time")
    for v in sorted(table.variables, key=lambda v: v.value_reference):
        mv.append(_variable3(v, vr_of))
    for n in model.indicators:
        ET.SubElement(mv, "Float64", name=f"indicator_{n}", valueReference=str(extra[f"indicator_{n}"]),
                      causality="local", variability="continuous",
                      description=f"event indicator {n} (model/hybrid.py INDICATORS)")
    strikes = _strike_variables(mv, extra) if has_strike_records(model) else []
    deps = _dependencies(table, jacobian_sparsity, vr_of)
    ms = ET.SubElement(root, "ModelStructure")
    for v in table.variables:
        if v.causality == "output":
            ET.SubElement(ms, "Output", valueReference=str(v.value_reference), dependencies=deps.get(v.name, ""))
    for ref in strikes:
        ET.SubElement(ms, "Output", valueReference=ref)
    for v in table.section("derivative"):
        ET.SubElement(ms, "ContinuousStateDerivative", valueReference=str(v.value_reference),
                      dependencies=deps[v.name])
    for v in table.variables:
        if v.causality == "output" or v.section == "derivative":
            ET.SubElement(ms, "InitialUnknown", valueReference=str(v.value_reference))
    for ref in strikes:
        ET.SubElement(ms, "InitialUnknown", valueReference=ref)
    for n in model.indicators:
        ET.SubElement(ms, "EventIndicator", valueReference=str(extra[f"indicator_{n}"]))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
