"""Every FMU's modelDescription.xml (the biped and every controller, FMI 2.0 and 3.0) against
the standard's XML schema that fmpy ships (fmpy/schema/fmi2, fmpy/schema/fmi3), checked here
directly so that a schema error is reported as such, with the line and the element, before
an importer with a strict parser (fmi-sim's fmi-schema, see docs/fmu.md) refuses the FMU."""
from __future__ import annotations

import zipfile
from pathlib import Path

import fmpy
import pytest
from lxml import etree

from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim.systems.controllers import MODELS

SCHEMA = Path(fmpy.__file__).parent / "schema"


def _schema(version: int) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(SCHEMA / f"fmi{version}" / f"fmi{version}ModelDescription.xsd")))


def _problems(xml: bytes, version: int) -> list[str]:
    schema = _schema(version)
    doc = etree.fromstring(xml, etree.XMLParser(resolve_entities=False, no_network=True))
    return [] if schema.validate(doc) else [f"line {e.line}: {e.message}" for e in schema.error_log]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name", sorted(MODELS))
def test_model_description_is_schema_valid(name, version):
    fmu = ensure_fmu(MODELS[name], fmi_version=version)
    xml = zipfile.ZipFile(fmu).read("modelDescription.xml")
    assert etree.fromstring(xml).get("fmiVersion") == f"{version}.0"
    assert _problems(xml, version) == []


@pytest.mark.parametrize("name", sorted(MODELS))
def test_fmi3_units_come_from_declared_types(name):
    """FMI 3.0: no Float64 carries a `unit` (fmi-sim refuses it); each declaredType is a
    Float64Type whose unit is defined, and it is the unit the variable table gives; fmpy
    resolves the same units."""
    model = MODELS[name]
    fmu = ensure_fmu(model, fmi_version=3)
    root = etree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    defined = {u.get("name") for u in root.findall("UnitDefinitions/Unit")}
    types = {t.get("name"): t.get("unit") for t in root.findall("TypeDefinitions/Float64Type")}
    assert len(types) == len(root.findall("TypeDefinitions/Float64Type"))   # names unique
    assert set(types.values()) <= defined
    floats = root.findall("ModelVariables/Float64")
    assert floats and all(f.get("unit") is None for f in floats)
    unit_of = {f.get("name"): types[f.get("declaredType")] for f in floats if f.get("declaredType")}
    want = {v.name: v.unit for v in model.table.variables if v.type == "Real" and v.unit}
    assert unit_of == {**want, "time": "s"}
    md = fmpy.read_model_description(str(fmu), validate=True)
    assert {v.name: v.declaredType.unit for v in md.modelVariables if v.declaredType} == unit_of
