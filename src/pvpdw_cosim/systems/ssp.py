"""SSP 1.0 system files: write an .ssp archive, read it back, check it.

An archive holds SystemStructure.ssd and the FMUs under resources/. The .ssd names the
components (source resources/NAME.fmu), their connectors (every input and output of the
FMU, with its FMI type), the connections, and parameter values inline:

    ssd:Component / ssd:ParameterBindings / ssd:ParameterBinding / ssd:ParameterValues /
        ssv:ParameterSet / ssv:Parameters / ssv:Parameter name=.. / ssv:Real value=..

the form libcosim's SSP loader reads (it applies values to parameters and inputs only; the
biped's start state, FMI locals with initial = exact, is bound too, and the package's master
applies it). A DefaultExperiment carries the OSP annotation with a fixed step size, so
libcosimpy's CosimExecution.from_ssp_file runs the file as it is.

`check` validates the .ssd against the SSP 1.0 XML schemas that fmpy ships
(fmpy/ssp/schema) and checks its structure against the FMUs' model descriptions.
"""
from __future__ import annotations

import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from pvpdw_cosim.errors import DataError
from pvpdw_cosim.records import replacing

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
NS = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP}
SSD_NAME = "SystemStructure.ssd"
KIND_OF_CAUSALITY = {"input": "input", "output": "output", "parameter": "parameter"}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


@dataclass
class Component:
    """One element of the system: an FMU, its parameter values and start values."""

    name: str
    fmu: Path
    parameters: dict[str, float | int | bool] = field(default_factory=dict)
    connectors: dict[str, tuple[str, str]] = field(default_factory=dict)   # name -> (kind, type)


@dataclass
class System:
    """A system of FMUs: components and connections (start component, connector, end ...)."""

    name: str
    components: list[Component]
    connections: list[tuple[str, str, str, str]]
    description: str = ""
    step_size: float = 1e-3

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _fmt(value: float | int | bool) -> tuple[str, str]:
    if isinstance(value, bool):
        return "Boolean", "true" if value else "false"
    if isinstance(value, int):
        return "Integer", str(value)
    return "Real", repr(float(value))


def fmu_connectors(fmu: Path) -> dict[str, tuple[str, str]]:
    """Every input and output of the FMU as connector name -> (kind, FMI type)."""
    import fmpy
    md = fmpy.read_model_description(str(fmu))
    return {v.name: (v.causality, v.type) for v in md.modelVariables if v.causality in ("input", "output")}


def ssd_text(system: System) -> str:
    """The SystemStructure.ssd of `system` (components named resources/<file name>)."""
    from pvpdw_cosim import __version__
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": system.name,
                       "generationTool": f"pvpdw-cosim {__version__}"})
    sysel = ET.SubElement(root, _q("ssd", "System"), {"name": system.name,
                                                      "description": system.description})
    elements = ET.SubElement(sysel, _q("ssd", "Elements"))
    for c in system.components:
        comp = ET.SubElement(elements, _q("ssd", "Component"),
                             {"name": c.name, "type": "application/x-fmu-sharedlibrary",
                              "source": f"resources/{c.fmu.name}"})
        conns = ET.SubElement(comp, _q("ssd", "Connectors"))
        for name, (kind, vtype) in (c.connectors or fmu_connectors(c.fmu)).items():
            conn = ET.SubElement(conns, _q("ssd", "Connector"), {"name": name, "kind": kind})
            ET.SubElement(conn, _q("ssc", vtype))
        if c.parameters:
            pb = ET.SubElement(ET.SubElement(comp, _q("ssd", "ParameterBindings")),
                               _q("ssd", "ParameterBinding"))
            pset = ET.SubElement(ET.SubElement(pb, _q("ssd", "ParameterValues")),
                                 _q("ssv", "ParameterSet"), {"version": "1.0", "name": c.name})
            plist = ET.SubElement(pset, _q("ssv", "Parameters"))
            for name, value in c.parameters.items():
                vtype, text = _fmt(value)
                ET.SubElement(ET.SubElement(plist, _q("ssv", "Parameter"), {"name": name}),
                              _q("ssv", vtype), {"value": text})
    connections = ET.SubElement(sysel, _q("ssd", "Connections"))
    for a, ca_, b, cb in system.connections:
        ET.SubElement(connections, _q("ssd", "Connection"),
                      {"startElement": a, "startConnector": ca_, "endElement": b, "endConnector": cb})
    exp = ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0"})
    ann = ET.SubElement(ET.SubElement(exp, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        {"type": "com.opensimulationplatform"})
    ET.SubElement(ET.SubElement(ann, _q("osp", "Algorithm")), _q("osp", "FixedStepAlgorithm"),
                  {"baseStepSize": repr(float(system.step_size))})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_ssp(system: System, out_dir: str | Path) -> Path:
    """Write OUT_DIR/<name>.ssp (SystemStructure.ssd + resources/*.fmu); return its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{system.name}.ssp"
    with replacing(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, ssd_text(system))
        for fmu in sorted({c.fmu for c in system.components}):
            z.write(fmu, f"resources/{fmu.name}")
    return path


# ---------------------------------------------------------------------------- reading
def _value(el: ET.Element, path: Path) -> float | int | bool:
    kind, text = el.tag.split("}")[1], el.get("value")
    try:
        if kind == "Real":
            return float(text)
        if kind == "Integer":
            return int(text)
        if kind == "Boolean":
            if text not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return text in ("true", "1")
    except (TypeError, ValueError):
        pass
    raise DataError(f"{path}: parameter value {text!r} is not a valid ssv:{kind}")


class SspFile:
    """An .ssp archive, extracted to a folder of its own (`close` removes it)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(f"{self.path}: no such file")
        if not zipfile.is_zipfile(self.path):
            raise DataError(f"{self.path} is not an SSP archive (not a zip file)")
        self.dir = Path(tempfile.mkdtemp(prefix="pvpdw-ssp-"))
        try:
            with zipfile.ZipFile(self.path) as z:
                names = z.namelist()
                if SSD_NAME not in names:
                    raise DataError(f"{self.path} holds no {SSD_NAME}")
                for n in names:
                    if n.startswith("/") or ".." in Path(n).parts:
                        raise DataError(f"{self.path}: unsafe member name {n!r}")
                z.extractall(self.dir)
            self.system = self._parse()
        except BaseException:
            self.close()
            raise

    def _parse(self) -> System:
        ssd_path = self.dir / SSD_NAME
        try:
            root = ET.parse(ssd_path).getroot()
        except ET.ParseError as e:
            raise DataError(f"{self.path}: {SSD_NAME} is not well-formed XML ({e})") from None
        if root.tag != _q("ssd", "SystemStructureDescription"):
            raise DataError(f"{self.path}: {SSD_NAME} is not an SSP 1.0 SystemStructureDescription")
        sysel = root.find("ssd:System", NS)
        if sysel is None:
            raise DataError(f"{self.path}: {SSD_NAME} has no ssd:System")
        comps = []
        for el in sysel.findall("ssd:Elements/ssd:Component", NS):
            name, source = el.get("name"), el.get("source")
            if not name or not source:
                raise DataError(f"{self.path}: a component without name or source")
            fmu = (self.dir / source).resolve()
            if self.dir.resolve() not in fmu.parents or not fmu.is_file():
                raise DataError(f"{self.path}: component {name}: FMU {source} is not in the archive")
            if not zipfile.is_zipfile(fmu):
                raise DataError(f"{self.path}: component {name}: {source} is not an FMU (not a zip file)")
            connectors = {}
            for c in el.findall("ssd:Connectors/ssd:Connector", NS):
                types = [t.tag.split("}")[1] for t in c if t.tag.startswith(f"{{{SSC}}}")]
                connectors[c.get("name")] = (c.get("kind"), types[0] if types else "")
            values = {}
            for p in el.findall("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                                "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
                typed = [t for t in p if t.tag.startswith(f"{{{SSV}}}")]
                if not typed:
                    raise DataError(f"{self.path}: parameter {p.get('name')} of {name} has no value")
                values[p.get("name")] = _value(typed[0], self.path)
            comps.append(Component(name, fmu, values, connectors))
        if not comps:
            raise DataError(f"{self.path}: the system has no FMU component")
        conns = []
        for c in sysel.findall("ssd:Connections/ssd:Connection", NS):
            conns.append((c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                          c.get("endConnector")))
        step = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                         "osp:FixedStepAlgorithm", NS)
        return System(sysel.get("name") or root.get("name") or self.path.stem, comps, conns,
                      sysel.get("description") or "",
                      float(step.get("baseStepSize")) if step is not None else 1e-3)

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> SspFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def schema_problems(ssd: str | Path) -> list[str]:
    """Problems of an .ssd against the SSP 1.0 schema (SystemStructureDescription.xsd)."""
    import fmpy
    from lxml import etree
    xsd = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    doc = etree.parse(str(ssd))
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def structure_problems(system: System) -> list[str]:
    """Connections against connectors, connectors and bindings against the FMUs' variables."""
    import fmpy
    out = []
    variables = {}
    for c in system.components:
        md = fmpy.read_model_description(str(c.fmu))
        variables[c.name] = {v.name: v for v in md.modelVariables}
        for name, (kind, vtype) in c.connectors.items():
            v = variables[c.name].get(name)
            if v is None:
                out.append(f"{c.name}.{name}: connector of no variable of {c.fmu.name}")
            elif KIND_OF_CAUSALITY.get(v.causality) != kind or v.type != vtype:
                out.append(f"{c.name}.{name}: connector {kind} {vtype}, variable {v.causality} {v.type}")
        for name in c.parameters:
            v = variables[c.name].get(name)
            if v is None:
                out.append(f"{c.name}: parameter value for {name}, which {c.fmu.name} does not have")
            elif not (v.causality in ("parameter", "input") or v.initial in ("exact", "approx")):
                out.append(f"{c.name}.{name}: a value is bound to a {v.causality} variable")
    names = {c.name: c for c in system.components}
    inputs_fed: set[tuple[str, str]] = set()
    for a, ca_, b, cb in system.connections:
        if a not in names or b not in names:
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: no such component")
            continue
        start, end = names[a].connectors.get(ca_), names[b].connectors.get(cb)
        if start is None or end is None:
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: no such connector")
            continue
        if start[0] != "output" or end[0] != "input":
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: from a {start[0]} to a {end[0]}")
        if start[1] != end[1]:
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: {start[1]} to {end[1]}")
        if (b, cb) in inputs_fed:
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: the input has two sources")
        inputs_fed.add((b, cb))
    return out


def check(path: str | Path) -> list[str]:
    """All problems of an .ssp archive: schema, then structure; [] if none."""
    with SspFile(path) as f:
        return schema_problems(f.dir / SSD_NAME) + structure_problems(f.system)
