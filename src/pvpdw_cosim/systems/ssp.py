"""SSP 1.0 system files: write an .ssp archive, read it back, check it.

An archive holds SystemStructure.ssd, the FMUs under resources/ and the system's one
parameter set, resources/<system>.ssv (ssv:ParameterSet named after the system, parameters
named COMPONENT.VARIABLE). The .ssd names the components (source resources/NAME.fmu), their
connectors (every output of the FMU and every input a connection feeds, with its FMI type:
an input declared but not connected is wired wrongly or crashes fmpy's simulate_ssp), the
connections, and binds the parameter set twice, with the same values:

    ssd:System / ssd:ParameterBindings / ssd:ParameterBinding source=resources/<system>.ssv
        (the system-level binding, which SSP defines and fmpy reads)
    ssd:Component / ssd:ParameterBindings / ssd:ParameterBinding / ssd:ParameterValues /
        ssv:ParameterSet name=<system> (each component's part of the set, inline and first:
        libcosim and ecos read component bindings only, libcosim applies a component's
        first set; ecos merges the parts of one name into one set, applied by
        init(parameter_set=<system>))

Each FMU copy in the archive also starts at its component's values (`fmu_with_start_values`:
resources/start_values.txt, which the package's FMI 2 FMUs read, and modelDescription.xml's
start attributes), because ecos's plain init() applies no set at all. A system's other named
sets (System.parameter_sets: the presets) follow each component's first binding, inline
under their names, and are written whole as resources/presets/<name>.ssv (`preset_path`).

A component names its start state by the states (theta1 ...: what the package's masters
set); the archive binds it through the FMU's start-state parameters (NAME_start, which set
NAME: `start_parameters`) where the FMU has them, since libcosim applies values to
parameters and inputs only (an FMI local it drops with a warning). Reading maps them back.
A DefaultExperiment carries the OSP annotation with a fixed step size, so libcosimpy's
CosimExecution.from_ssp_file runs the file as it is.

`check` validates the .ssd and the .ssv against the SSP 1.0 XML schemas that fmpy ships
(fmpy/ssp/schema) and checks the structure against the FMUs' model descriptions.

Reading is defensive: an archive and each FMU in it are refused before anything is extracted
if they hold more than MAX_MEMBERS files or unpack to more than MAX_BYTES (a zip bomb), or
name a file outside their folder; a bound value must be a finite number of its type, and a
value the system's parameter set (or a preset's .ssv) and a component's binding both give
must be the same.
"""
from __future__ import annotations

import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from pvpdw_cosim.errors import DataError, InputError
from pvpdw_cosim.records import replacing

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
NS = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP}
SSD_NAME = "SystemStructure.ssd"
KIND_OF_CAUSALITY = {"input": "input", "output": "output", "parameter": "parameter"}
MAX_MEMBERS = 10_000     # files in one archive (an .ssp, or one FMU in it)
MAX_BYTES = 1 << 30      # bytes one archive unpacks to (1 GiB; this package's FMUs: < 1 MB)
VALUE_TYPES = {"Real": float, "Integer": int, "Boolean": bool}
# An FMI 3.0 variable's type as an SSP 1.0 connector type (the FMI 2.0 names are SSP's own)
SSP_TYPES = {"Float64": "Real", "Int32": "Integer"}


def ssp_type(fmi_type: str) -> str:
    """The SSP connector type of an FMI 2.0 or 3.0 variable type."""
    return SSP_TYPES.get(fmi_type, fmi_type)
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
    source: Path | None = None     # the .ssp it was read from, if any (named in errors)
    # other named parameter sets (the presets): set name -> component -> NAME -> value
    parameter_sets: dict[str, dict[str, dict]] = field(default_factory=dict)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise InputError(f"system {self.name}: no component {name!r}")

    @property
    def label(self) -> str:
        """How errors name the system: its file, else its name."""
        return str(self.source) if self.source else f"system {self.name}"

    def validate(self) -> System:
        """The system itself, or InputError naming what a writer or a master could not use:
        a component that is no Component, a missing FMU file, a name used twice, a bound
        value that is not a finite number (or Boolean), a connection that is not 4 names."""
        if not isinstance(self.components, list) or not self.components:
            raise InputError(f"system {self.name!r}: components must be a non-empty list of Component")
        seen = set()
        for c in self.components:
            if not isinstance(c, Component) or not isinstance(c.name, str) or not c.name:
                raise InputError(f"system {self.name!r}: {c!r} is not a named Component")
            if c.name in seen:
                raise InputError(f"system {self.name!r}: two components are named {c.name!r}")
            seen.add(c.name)
            if isinstance(c.fmu, str):
                c.fmu = Path(c.fmu)
            if not isinstance(c.fmu, Path) or not c.fmu.is_file():
                raise InputError(f"component {c.name}: no FMU file {c.fmu!r}")
            if not isinstance(c.parameters, dict):
                raise InputError(f"component {c.name}: parameters must be a dict NAME -> value")
            for name, value in c.parameters.items():
                _check_value(f"component {c.name}: {name}", value, InputError)
        if not isinstance(self.connections, list) or not all(
                isinstance(k, (tuple, list)) and len(k) == 4 and all(isinstance(x, str) for x in k)
                for k in self.connections):
            raise InputError(f"system {self.name!r}: a connection is 4 names (start element, "
                             "connector, end element, connector)")
        step_size(self.step_size, f"system {self.name!r}: step_size", InputError)
        return self


def _check_value(what: str, value: object, error: type[Exception]) -> None:
    if not isinstance(value, (bool, int, float)) or (isinstance(value, float) and not math.isfinite(value)):
        raise error(f"{what} = {value!r}: a bound value is a finite number or a Boolean")


def step_size(value: object, what: str, error: type[Exception] = InputError) -> float:
    """A communication step size in s: a finite number > 0 (the fixed step libcosim reads)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and value > 0):
        raise error(f"{what} = {value!r}: a step size is a finite number of seconds > 0")
    return float(value)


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
    return {v.name: (v.causality, ssp_type(v.type)) for v in md.modelVariables
            if v.causality in ("input", "output")}


def start_parameters(fmu: Path) -> dict[str, str]:
    """The FMU's start-state parameters as state NAME -> parameter NAME_start: a parameter
    whose name is a local variable's plus "_start" (variables.toml's section start)."""
    from pvpdw_cosim.simulate import read_fmu
    var = {v.name: v for v in read_fmu(Path(fmu)).modelVariables}
    return {n[:-6]: n for n, v in var.items() if n.endswith("_start") and v.causality == "parameter"
            and n[:-6] in var and var[n[:-6]].causality == "local"}


def bound_values(c: Component, values: dict | None = None) -> dict[str, float | int | bool]:
    """The component's values (or `values` for it) as the archive binds them: a start state
    through the FMU's start-state parameters (`start_parameters`)."""
    names = start_parameters(c.fmu)
    return {names.get(n, n): v for n, v in (c.parameters if values is None else values).items()}


def preset_path(name: str) -> str:
    """Where in the archive the named parameter set (preset) `name` is: resources/presets/<name>.ssv."""
    return f"resources/presets/{name}.ssv"


def _parameter_set(parent: ET.Element | None, name: str, values: dict) -> ET.Element:
    """An ssv:ParameterSet `name` holding `values` (NAME -> value), under `parent` if given."""
    attrs = {"version": "1.0", "name": name}
    pset = ET.Element(_q("ssv", "ParameterSet"), attrs) if parent is None else \
        ET.SubElement(parent, _q("ssv", "ParameterSet"), attrs)
    plist = ET.SubElement(pset, _q("ssv", "Parameters"))
    for pname, value in values.items():
        vtype, text = _fmt(value)
        ET.SubElement(ET.SubElement(plist, _q("ssv", "Parameter"), {"name": pname}),
                      _q("ssv", vtype), {"value": text})
    return pset


def ssv_path(system: System) -> str:
    """Where in the archive the system's parameter set is: resources/<system>.ssv."""
    return f"resources/{system.name}.ssv"


def system_parameters(system: System) -> dict[str, float | int | bool]:
    """The system's one parameter set: every component's bound values, named COMPONENT.VARIABLE."""
    return {f"{c.name}.{n}": v for c in system.components for n, v in bound_values(c).items()}


def ssv_text(system: System, preset: str | None = None) -> str:
    """The system's parameter set (or its named set `preset`) as an SSP 1.0 .ssv file
    (ssv:ParameterSet named after the system, or the preset; names COMPONENT.VARIABLE)."""
    if preset is None:
        root = _parameter_set(None, system.name, system_parameters(system))
    else:
        sets = system.parameter_sets[preset]
        root = _parameter_set(None, preset, {f"{c.name}.{n}": v for c in system.components
                                             for n, v in bound_values(c, sets.get(c.name, {})).items()})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def ssd_text(system: System) -> str:
    """The SystemStructure.ssd of `system` (components named resources/<file name>)."""
    from pvpdw_cosim import __version__
    root = ET.Element(_q("ssd", "SystemStructureDescription"),
                      {"version": "1.0", "name": system.name,
                       "generationTool": f"pvpdw-cosim {__version__}"})
    sysel = ET.SubElement(root, _q("ssd", "System"), {"name": system.name,
                                                      "description": system.description})
    if any(c.parameters for c in system.components):
        ET.SubElement(ET.SubElement(sysel, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding"),
                      {"source": ssv_path(system)})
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
            _parameter_set(ET.SubElement(pb, _q("ssd", "ParameterValues")), system.name, bound_values(c))
        for pname, sets in system.parameter_sets.items():   # after the system's own: libcosim's
            if sets.get(c.name):                            # default is a component's first set
                pb = ET.SubElement(comp.find("ssd:ParameterBindings", NS), _q("ssd", "ParameterBinding"))
                _parameter_set(ET.SubElement(pb, _q("ssd", "ParameterValues")), pname,
                               bound_values(c, sets[c.name]))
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


def write_ssp(system: System, out_dir: str | Path, replace: bool = True) -> Path:
    """Write OUT_DIR/<name>.ssp (SystemStructure.ssd, resources/*.fmu and the parameter set
    resources/<name>.ssv); return its path.
    With replace = False an existing archive is an error, not overwritten."""
    if not isinstance(system, System):
        raise InputError(f"write_ssp takes a System, not {type(system).__name__}")
    system.validate()
    if not isinstance(system.name, str) or not system.name or Path(system.name).name != system.name:
        raise InputError(f"a system's name is a file name, not {system.name!r}")
    if not isinstance(out_dir, (str, Path)):
        raise InputError(f"out_dir must be a folder (a path), not {type(out_dir).__name__}")
    out_dir = Path(out_dir)
    path = out_dir / f"{system.name}.ssp"
    if not replace and path.exists():
        raise InputError(f"{path} exists; give another folder, or replace it (--force)")
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {c.fmu.name: c.fmu for c in system.components}
    if len(files) != len({c.fmu for c in system.components}):
        raise InputError(f"system {system.name}: two different FMUs share a file name (resources/ holds one)")
    with replacing(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, ssd_text(system))
        if any(c.parameters for c in system.components):
            z.writestr(ssv_path(system), ssv_text(system))
        for pname in system.parameter_sets:
            z.writestr(preset_path(pname), ssv_text(system, pname))
        for fmu in sorted({c.fmu for c in system.components}):
            users = [c for c in system.components if c.fmu == fmu]
            if len(users) == 1 and users[0].parameters:
                z.writestr(f"resources/{fmu.name}", fmu_with_start_values(fmu, bound_values(users[0])))
            else:   # (two components, two sets of values: the FMU's own start values)
                z.write(fmu, f"resources/{fmu.name}")
    return path


START_VALUES = "resources/start_values.txt"   # what the FMU reads at instantiation (fmi2_shared.inc)


def fmu_with_start_values(fmu: Path, values: dict[str, float | int | bool]) -> bytes:
    """The FMU (its bytes) with `values` (NAME -> value) as its start values: written to
    resources/start_values.txt, which the package's FMI 2 FMUs apply at instantiation and
    reset, and into modelDescription.xml's start attributes (a start-state parameter's state
    too), so an importer that applies no parameter set still runs the system's values."""
    import io

    from pvpdw_cosim.simulate import read_fmu
    types = {v.name: v.type for v in read_fmu(Path(fmu)).modelVariables}
    # what the FMU reads: Reals and Booleans (a value of another type is structure_problems')
    values = {n: v for n, v in values.items() if types.get(n) == ("Boolean" if isinstance(v, bool) else "Real")}
    states = {p: s for s, p in start_parameters(fmu).items()}
    described = {**values, **{states[n]: v for n, v in values.items() if n in states}}
    lines = [f"{n} {_fmt(v)[1]}" for n, v in values.items()]
    buf = io.BytesIO()
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as out:
        for info in src.infolist():
            if info.filename == START_VALUES:
                continue
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                data = _described_starts(data, described)
            out.writestr(info, data)
        out.writestr(START_VALUES, "# the system's values (pvpdw_cosim.systems.ssp)\n" + "\n".join(lines) + "\n")
    return buf.getvalue()


def _described_starts(xml: bytes, values: dict) -> bytes:
    """modelDescription.xml with the start attribute of each variable in `values` replaced."""
    root = ET.fromstring(xml)
    for sv in root.iter("ScalarVariable"):
        if sv.get("name") in values:
            for typed in sv:
                if "start" in typed.attrib:
                    typed.set("start", _fmt(values[sv.get("name")])[1])
    return ('<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")).encode()


# ---------------------------------------------------------------------------- reading
def zip_members(path: Path, what: str = "an archive", label: str | None = None) -> list[zipfile.ZipInfo]:
    """The members of the zip archive at `path`, checked before anything is extracted:
    DataError if it is no zip, holds more than MAX_MEMBERS files, unpacks to more than
    MAX_BYTES (the sizes its directory declares, which extraction holds it to) or names a
    file outside its folder. Messages name the file as `label` (default: its path)."""
    label = label or str(path)
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise DataError(f"{label} is not {what} (not a readable zip file: {e})") from None
    if len(infos) > MAX_MEMBERS:
        raise DataError(f"{label}: {len(infos)} files, more than {what} may hold ({MAX_MEMBERS})")
    total = sum(i.file_size for i in infos)
    if total > MAX_BYTES:
        big = max(infos, key=lambda i: i.file_size)
        raise DataError(f"{label} unpacks to {total / 2**20:.0f} MiB (its largest file, {big.filename}: "
                        f"{big.file_size / 2**20:.0f} MiB), more than {what} may ({MAX_BYTES >> 20} MiB)")
    for i in infos:
        n = i.filename
        if n.startswith("/") or "\\" in n or ":" in n or ".." in Path(n).parts:
            raise DataError(f"{label}: unsafe member name {n!r}")
    return infos


def extract_fmu(fmu: Path) -> Path:
    """The FMU unpacked into a new temporary folder (checked first, see zip_members); the
    caller removes it. Nothing is left behind when this fails."""
    zip_members(fmu, "an FMU")
    folder = Path(tempfile.mkdtemp(prefix="pvpdw-fmu-"))
    try:
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
    except BaseException as e:
        shutil.rmtree(folder, ignore_errors=True)
        if isinstance(e, (zipfile.BadZipFile, OSError, EOFError)):
            raise DataError(f"{fmu}: cannot unpack the FMU ({e})") from None
        raise
    return folder


def _value(el: ET.Element, path: Path, where: str) -> float | int | bool:
    kind, text = el.tag.split("}")[1], el.get("value")
    value: float | int | bool | None = None
    try:
        if kind == "Real":
            value = float(text)
        elif kind == "Integer":
            value = int(text)
        elif kind == "Boolean" and text in ("true", "false", "1", "0"):
            value = text in ("true", "1")
    except (TypeError, ValueError):
        pass
    if value is None:
        raise DataError(f"{path}: {where}: value {text!r} is not a valid ssv:{kind}")
    if isinstance(value, float) and not math.isfinite(value):
        raise DataError(f"{path}: {where}: value {text!r} is not a finite number")
    return value


def _required(el: ET.Element, attrs: tuple[str, ...], path: Path, what: str) -> list[str]:
    values = [el.get(a) for a in attrs]
    missing = [a for a, v in zip(attrs, values, strict=True) if not v]
    if missing:
        raise DataError(f"{path}: {what} without {' or '.join(missing)}")
    return values  # type: ignore[return-value]


class SspFile:
    """An .ssp archive, extracted to a folder of its own (`close` removes it)."""

    def __init__(self, path: str | Path) -> None:
        if not isinstance(path, (str, Path)):
            raise InputError(f"an SSP file is a path, not {type(path).__name__}")
        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(f"{self.path}: no such file")
        if not zipfile.is_zipfile(self.path):
            raise DataError(f"{self.path} is not an SSP archive (not a zip file)")
        names = [i.filename for i in zip_members(self.path, "an SSP archive")]
        if SSD_NAME not in names:
            raise DataError(f"{self.path} holds no {SSD_NAME}")
        self.dir = Path(tempfile.mkdtemp(prefix="pvpdw-ssp-"))
        try:
            try:
                with zipfile.ZipFile(self.path) as z:
                    z.extractall(self.dir)
            except (zipfile.BadZipFile, OSError, EOFError) as e:
                raise DataError(f"{self.path}: cannot unpack the archive ({e})") from None
            self.system = self._parse()
        except BaseException:
            self.close()
            raise

    def _root(self, file: Path, label: str, prefix: str, tag: str) -> ET.Element:
        """The root element of an XML file of the archive, which must be an SSP 1.0 `tag`."""
        try:
            root = ET.parse(file).getroot()
        except ET.ParseError as e:
            raise DataError(f"{self.path}: {label} is not well-formed XML ({e})") from None
        if root.tag != _q(prefix, tag):
            raise DataError(f"{self.path}: {label} is not an SSP 1.0 {tag}")
        return root

    def _parse(self) -> System:
        root = self._root(self.dir / SSD_NAME, SSD_NAME, "ssd", "SystemStructureDescription")
        sysel = root.find("ssd:System", NS)
        if sysel is None:
            raise DataError(f"{self.path}: {SSD_NAME} has no ssd:System")
        comps = []
        named: dict[str, dict[str, dict]] = {}
        for el in sysel.findall("ssd:Elements/ssd:Component", NS):
            name, source = _required(el, ("name", "source"), self.path, "a component")
            if name in {c.name for c in comps}:
                raise DataError(f"{self.path}: two components are named {name!r}")
            fmu = (self.dir / source).resolve()
            if self.dir.resolve() not in fmu.parents or not fmu.is_file():
                raise DataError(f"{self.path}: component {name}: FMU {source} is not in the archive")
            if not zipfile.is_zipfile(fmu):
                raise DataError(f"{self.path}: component {name}: {source} is not an FMU (not a zip file)")
            zip_members(fmu, "an FMU", f"{self.path}: component {name}: {source}")
            connectors = {}
            for c in el.findall("ssd:Connectors/ssd:Connector", NS):
                (cname,) = _required(c, ("name",), self.path, f"a connector of {name}")
                types = [t.tag.split("}")[1] for t in c if t.tag.startswith(f"{{{SSC}}}")]
                connectors[cname] = (c.get("kind") or "", types[0] if types else "")
            values: dict[str, float | int | bool] = {}
            for k, pset in enumerate(el.findall("ssd:ParameterBindings/ssd:ParameterBinding/"
                                                "ssd:ParameterValues/ssv:ParameterSet", NS)):
                own = self._parameters(pset, f"of {name}")
                if k == 0:   # a component's first set is its part of the system's set
                    values = own
                    continue
                sname = pset.get("name") or ""
                if name in named.setdefault(sname, {}):
                    raise DataError(f"{self.path}: component {name} binds the parameter set {sname!r} twice")
                named[sname][name] = own
            comps.append(Component(name, fmu, values, connectors))
        if not comps:
            raise DataError(f"{self.path}: the system has no FMU component")
        self._system_set(sysel, {c.name: c for c in comps})
        for c in comps:
            c.parameters = self._start_state(c, c.parameters)
            for sets in named.values():
                if c.name in sets:
                    sets[c.name] = self._start_state(c, sets[c.name])
        self.preset_files = [f for f in (self.dir / preset_path(n) for n in named) if f.is_file()]
        for f in self.preset_files:   # each must say what the components' copies say
            pname = f.stem
            given = self._parameters(self._root(f, preset_path(pname), "ssv", "ParameterSet"), f"of {pname}")
            inline = {f"{c.name}.{n}": v for c in comps for n, v in
                      bound_values(c, named[pname].get(c.name, {})).items()}
            if given != inline:
                diff = sorted(set(given.items()) ^ set(inline.items()))[0][0]
                raise DataError(f"{self.path}: {preset_path(pname)} and the components' copies of the "
                                f"parameter set {pname!r} differ (at {diff})")
        conns = []
        for c in sysel.findall("ssd:Connections/ssd:Connection", NS):
            conns.append(tuple(_required(c, ("startElement", "startConnector", "endElement", "endConnector"),
                                         self.path, "a connection")))
        step = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                         "osp:FixedStepAlgorithm", NS)
        h = 1e-3
        if step is not None:
            text = step.get("baseStepSize")
            if text is None:
                raise DataError(f"{self.path}: osp:FixedStepAlgorithm has no baseStepSize")
            try:
                h = step_size(float(text), "", DataError)
            except (ValueError, DataError):
                raise DataError(f"{self.path}: baseStepSize {text!r} is not a step size (a finite "
                                "number of seconds > 0)") from None
        return System(sysel.get("name") or root.get("name") or self.path.stem, comps, conns,
                      sysel.get("description") or "", h, self.path, named)

    def _parameters(self, pset: ET.Element, whose: str) -> dict[str, float | int | bool]:
        """The values of one ssv:ParameterSet (NAME -> value); DataError names `whose`."""
        values: dict[str, float | int | bool] = {}
        for p in pset.findall("ssv:Parameters/ssv:Parameter", NS):
            (pname,) = _required(p, ("name",), self.path, f"a parameter {whose}")
            typed = [t for t in p if t.tag.startswith(f"{{{SSV}}}")]
            if not typed:
                raise DataError(f"{self.path}: parameter {pname} {whose} has no value")
            if pname in values:
                raise DataError(f"{self.path}: parameter {pname} {whose} is bound twice")
            values[pname] = _value(typed[0], self.path, f"parameter {pname} {whose}")
        return values

    def _system_set(self, sysel: ET.Element, comps: dict[str, Component]) -> None:
        """Apply the system-level bindings (a .ssv in the archive, or inline), names
        COMPONENT.VARIABLE, to the components: a value a component does not bind is added,
        one it binds must be the same (an archive whose two copies disagree is refused)."""
        self.parameter_files: list[Path] = []
        for b in sysel.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            source = b.get("source")
            if source is None:
                sets = b.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
            else:
                ssv = (self.dir / source).resolve()
                if self.dir.resolve() not in ssv.parents or not ssv.is_file():
                    raise DataError(f"{self.path}: the system's parameter set {source} is not in the archive")
                sets = [self._root(ssv, source, "ssv", "ParameterSet")]
                self.parameter_files.append(ssv)
            for pset in sets:
                for full, value in self._parameters(pset, "of the system").items():
                    cname, _, var = full.partition(".")
                    if cname not in comps or not var:
                        raise DataError(f"{self.path}: the system's parameter {full} names no "
                                        "component (COMPONENT.VARIABLE)")
                    bound = comps[cname].parameters
                    if var in bound and (type(bound[var]) is not type(value) or bound[var] != value):
                        raise DataError(f"{self.path}: {full} = {value!r} in the system's parameter set, "
                                        f"{bound[var]!r} in the component's binding")
                    bound[var] = value

    def _start_state(self, c: Component, values: dict) -> dict:
        """`values` of component `c` with the start state bound through start-state
        parameters named by the states (a state bound both ways must have one value)."""
        try:
            names = start_parameters(c.fmu)
        except (DataError, InputError) as e:
            raise DataError(f"{self.path}: component {c.name}: {str(e).replace(str(c.fmu), c.fmu.name)}") from None
        values = dict(values)
        for state, param in names.items():
            if param in values:
                value = values.pop(param)
                if state in values and values[state] != value:
                    raise DataError(f"{self.path}: component {c.name}: {param} = {value!r} but "
                                    f"{state} = {values[state]!r} (both set the start state)")
                values[state] = value
        return values

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> SspFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def schema_problems(ssd: str | Path, schema_file: str = "SystemStructureDescription.xsd") -> list[str]:
    """Problems of an .ssd (or, with schema_file = SystemStructureParameterValues.xsd, an .ssv)
    against the SSP 1.0 schema."""
    import fmpy
    from lxml import etree
    xsd = Path(fmpy.__file__).parent / "ssp" / "schema" / schema_file
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False)
    try:
        doc = etree.parse(str(ssd), parser)
    except (etree.XMLSyntaxError, OSError) as e:
        raise DataError(f"{ssd}: not a readable XML file ({str(e).splitlines()[0] if str(e) else e})") from None
    if schema.validate(doc):
        return []
    where = "" if schema_file == "SystemStructureDescription.xsd" else f"{Path(ssd).name}: "
    return [f"{where}line {e.line}: {e.message}" for e in schema.error_log]


def structure_problems(system: System) -> list[str]:
    """Connections against connectors, connectors and bindings against the FMUs' variables."""
    from pvpdw_cosim.simulate import read_fmu
    out = []
    variables = {}
    for c in system.components:
        try:
            md = read_fmu(c.fmu)
        except (DataError, InputError) as e:
            out.append(f"{c.name}: {str(e).replace(str(c.fmu), c.fmu.name)}")
            continue
        variables[c.name] = {v.name: v for v in md.modelVariables}
        for name, (kind, vtype) in c.connectors.items():
            v = variables[c.name].get(name)
            if v is None:
                out.append(f"{c.name}.{name}: connector of no variable of {c.fmu.name}")
            elif KIND_OF_CAUSALITY.get(v.causality) != kind or ssp_type(v.type) != vtype:
                out.append(f"{c.name}.{name}: connector {kind} {vtype}, variable {v.causality} {v.type}")
        for name in c.parameters:
            v = variables[c.name].get(name)
            if v is None:
                out.append(f"{c.name}: parameter value for {name}, which {c.fmu.name} does not have")
            elif not (v.causality in ("parameter", "input") or v.initial in ("exact", "approx")):
                out.append(f"{c.name}.{name}: a value is bound to {_a(v.causality)} variable")
            elif type(c.parameters[name]) is not VALUE_TYPES.get(ssp_type(v.type)):
                out.append(f"{c.name}.{name}: {_a(type(c.parameters[name]).__name__)} value is bound "
                           f"to {_a(v.type)} variable")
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
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: from {_a(start[0])} to {_a(end[0])}")
        if start[1] != end[1]:
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: {start[1]} to {end[1]}")
        if (b, cb) in inputs_fed:
            out.append(f"connection {a}.{ca_} -> {b}.{cb}: the input has two sources")
        inputs_fed.add((b, cb))
    return out


def _a(word: str) -> str:
    return ("an " if word[:1].lower() in "aeiou" else "a ") + word


def check(path: str | Path) -> list[str]:
    """All problems of an .ssp archive: schema (the .ssd, then each .ssv), then structure; []
    if none (DataError if it cannot be read at all)."""
    with SspFile(path) as f:
        ssv = [p for s in f.parameter_files + f.preset_files
               for p in schema_problems(s, "SystemStructureParameterValues.xsd")]
        return schema_problems(f.dir / SSD_NAME) + ssv + structure_problems(f.system)
