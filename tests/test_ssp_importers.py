"""The archives `pvpdw system` writes, run unchanged by three SSP importers: ecos (ecospy),
libcosim (libcosimpy) and fmpy's simulate_ssp, against the package's master (Jacobi).

Each importer is a test dependency (the test extra, and Debian's libtbb12 for ecospy): a
missing one fails here with a message naming the package, it is not skipped.
"""
from __future__ import annotations

import importlib
import re
import zipfile

import numpy as np
import pytest

from pvpdw_cosim import presets
from pvpdw_cosim.errors import DataError
from pvpdw_cosim.params import STATES
from pvpdw_cosim.systems import ssp
from pvpdw_cosim.systems.catalog import PLANT, SYSTEMS, make_system
from pvpdw_cosim.systems.master import Master, perturbed

H = 0.01          # communication step of every run
N = 4             # heel strikes per run
EPS = 1e-3        # the perturbed start: theta1, dtheta1, dtheta2 off the gait


def need(module: str, package: str, why: str = ""):
    """The importer's module, or a failure naming the package to install."""
    try:
        return importlib.import_module(module)
    except (ImportError, OSError) as e:
        pytest.fail(f"{package} is not installed ({e}); `pip install -e .[test]`{why}", pytrace=False)


@pytest.fixture
def ecos_tmp(monkeypatch, tmp_path):
    """ecospy 0.7.2 leaves each archive it unpacked in $TMPDIR/ecos_ssp_*: here, tmp_path."""
    monkeypatch.setenv("TMPDIR", str(tmp_path))


@pytest.fixture(scope="module")
def archives(tmp_path_factory):
    """(system name, start) -> archive: each system as `pvpdw system` writes it ("gait")
    and with its biped's bound start state moved EPS off the gait ("perturbed")."""
    out = {}
    for name in SYSTEMS:
        system, _ = make_system(name)
        out[name, "gait"] = ssp.write_ssp(system, tmp_path_factory.mktemp(f"{name}-gait"))
        b = system.component(PLANT)
        b.parameters.update(zip(STATES, perturbed([b.parameters[n] for n in STATES], EPS)))
        out[name, "perturbed"] = ssp.write_ssp(system, tmp_path_factory.mktemp(f"{name}-perturbed"))
    return out


def master_times(path, schedule=None) -> list[float]:
    """Heel-strike times of the package's Jacobi master on the archive."""
    with ssp.SspFile(path) as f, Master(f.system) as m:
        return [s["t_impact"] for s in m.run(H, steps=N, schedule=schedule).steps]


def ecos_times(path, parameter_set=None) -> list[float]:
    """ecos's heel-strike times; a plain init() unless a parameter set is named."""
    ecospy = need("ecospy", "ecospy", " (and Debian's libtbb12: apt-get install libtbb12)")
    ecospy.EcosLib.set_log_level("err")
    with ecospy.EcosSimulation(step_size=H, ssp_path=str(path)) as sim:
        assert sim.init(parameter_set=parameter_set)
        times, count = [], 0
        while count < N and sim.get_time() < 5 * N:
            sim.step()
            c = sim.get_integer(f"{PLANT}::step_count")
            if c > count:
                times.append(sim.get_real(f"{PLANT}::t_impact_last"))
                count = c
        sim.terminate()
    return times


def libcosim_times(path) -> list[float]:
    need("libcosimpy", "libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    with ssp.SspFile(path) as f:
        var = {v.name: v.valueReference for v in
               importlib.import_module("fmpy").read_model_description(str(f.system.component(PLANT).fmu)).modelVariables}
    ex = CosimExecution.from_ssp_file(str(path), step_size=round(H * 1e9))
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    i = ex.slave_index_from_instance_name(PLANT)
    times, count, k = [], 0, 0
    while count < N and k * H < 5 * N:
        assert ex.step()
        k += 1
        c = obs.last_integer_values(i, [var["step_count"]])[0]
        if c > count:
            times.append(obs.last_real_values(i, [var["t_impact_last"]])[0])
            count = c
    return times


def fmpy_times(path, ssv=None, given=True) -> list[float]:
    """fmpy's simulate_ssp with the archive's parameter set (the system-level binding, which
    fmpy's read_ssd reads from resources/<system>.ssv), or the .ssv file `ssv`. fmpy 0.3.32
    sets a Boolean from the .ssv's text ("false" != 0.0 is True), so Booleans are given as
    Python bools. With given = False no set is applied: the FMUs' own start values."""
    need("fmpy.ssp.simulation", "fmpy")
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd, read_ssv
    if ssv is None:
        (binding,) = read_ssd(str(path)).system.parameterBindings
        (pset,) = binding.parameterValues
    else:
        pset = read_ssv(str(ssv))
    for p in pset.parameters:
        if p.type == "Boolean":
            p.value = p.value == "true"
    r = simulate_ssp(str(path), stop_time=1.3 * N, step_size=H, parameter_set=pset if given else None)
    count, t = r[f"{PLANT}.step_count"], r[f"{PLANT}.t_impact_last"]
    new = np.nonzero(np.diff(np.concatenate([[0], count])))[0]
    return list(t[new])[:N]


def first_step_zero(path):
    """A schedule for the package's master that holds every connected input at 0 over the
    first communication step: fmpy's simulate_ssp starts its connectors at 0 and transfers
    nothing during initialization."""
    with ssp.SspFile(path) as f:
        zero = {(b, cb): (0 if f.system.component(b).connectors[cb][1] == "Integer" else 0.0)
                for _, _, b, cb in f.system.connections}
    return lambda t: zero if t == 0.0 else {}


def agree(got, ref, tol):
    assert len(got) == len(ref) == N, (got, ref)
    assert np.max(np.abs(np.array(got) - ref)) <= tol, (got, ref)


# ---------------------------------------------------------------------------- the archive's form
@pytest.mark.parametrize("name", SYSTEMS)
def test_the_archive_has_one_parameter_set_and_every_input_connected(archives, name):
    path = archives[name, "gait"]
    assert ssp.check(path) == []    # .ssd and .ssv against the SSP 1.0 schemas, and the structure
    with zipfile.ZipFile(path) as z:
        ssd, ssv = z.read(ssp.SSD_NAME).decode(), z.read(f"resources/{name}.ssv").decode()
    assert f'<ssd:ParameterBinding source="resources/{name}.ssv"' in ssd
    named = re.findall(r'<ssv:ParameterSet version="1.0" name="([^"]*)"', ssd)
    assert named[0] == name and set(named) == {name} | set(presets.names() if name == "pvpdw" else [])
    with ssp.SspFile(path) as f:
        assert f.parameter_files == [(f.dir / f"resources/{name}.ssv").resolve()]
        assert {m.group(1) for m in re.finditer(r'<ssv:Parameter name="([^"]+)"', ssv)} == \
            set(ssp.system_parameters(f.system))
        fed = {(b, cb) for _, _, b, cb in f.system.connections}
        inputs = {(c.name, n) for c in f.system.components for n, (kind, _) in c.connectors.items()
                  if kind == "input"}
        assert inputs == fed


def edited(src, dst, name: str, edit):
    """A copy of the archive `src` with its member `name` (bytes) edited."""
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w") as out:
        for i in z.infolist():
            out.writestr(i, edit(z.read(i)) if i.filename == name else z.read(i))
    return dst


def test_a_parameter_set_that_disagrees_with_a_binding_is_refused(archives, tmp_path):
    bad = edited(archives["stabilized", "gait"], tmp_path / "bad.ssp", "resources/stabilized.ssv", lambda d: re.sub(
        rb'(name="stepcontrol.dphi_max">\s*<ssv:Real value=")[^"]+', rb"\g<1>0.02", d))
    with pytest.raises(DataError, match=r"stepcontrol.dphi_max = 0.02 in the system's parameter set, "
                                        r"0.01 in the component's binding"):
        ssp.SspFile(bad)


def test_a_preset_file_that_disagrees_with_its_inline_copies_is_refused(archives, tmp_path):
    bad = edited(archives["pvpdw", "gait"], tmp_path / "bad.ssp", "resources/presets/compass-gait.ssv",
                 lambda d: re.sub(rb'(name="biped.gamma">\s*<ssv:Real value=")[^"]+', rb"\g<1>0.06", d))
    with pytest.raises(DataError, match=r"resources/presets/compass-gait.ssv and the components' copies of "
                                        r"the parameter set 'compass-gait' differ \(at biped.gamma\)"):
        ssp.SspFile(bad)


def test_a_hostile_parameter_set_is_refused(archives, tmp_path):
    """The .ssv is read like the .ssd: no entities expanded or fetched, no file outside."""
    path = archives["stabilized", "gait"]
    laughs = (b'<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaaaaaaaa">'
              + b"".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">'.encode() for p, c in zip("abcdefgh", "bcdefghi"))
              + b']><l>&i;</l>')
    xxe = b'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]><x>&e;</x>'
    for i, text in enumerate((laughs, xxe)):
        bad = edited(path, tmp_path / f"{i}.ssp", "resources/stabilized.ssv", lambda d, t=text: t)
        with pytest.raises(DataError, match="resources/stabilized.ssv is not well-formed XML"):
            ssp.SspFile(bad)
    out = edited(path, tmp_path / "out.ssp", ssp.SSD_NAME, lambda d: d.replace(
        b'source="resources/stabilized.ssv"', b'source="../../etc/passwd"'))
    with pytest.raises(DataError, match=r"the system's parameter set \.\./\.\./etc/passwd is not in the archive"):
        ssp.SspFile(out)


# ---------------------------------------------------------------------------- the importers
@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("start", ["gait", "perturbed"])
def test_ecos_runs_the_archive_as_the_master_does(archives, ecos_tmp, name, start):
    """A plain init() applies no parameter set, but the archive's FMUs start at the system's
    values (resources/start_values.txt), start state included, and ecos's fixed-step
    algorithm is the master's Jacobi ordering: the same heel strikes."""
    path = archives[name, start]
    agree(ecos_times(path), master_times(path), 1e-9)


@pytest.mark.parametrize("name, given", [("pvpdw", True), ("stabilized", True), ("stabilized", False)])
def test_fmpy_runs_the_archive_as_the_master_does_from_zero_connectors(archives, name, given):
    """simulate_ssp applies the parameter set if given one, start state included, and the
    FMUs start at the system's values anyway; its master is Jacobi with every connector 0
    over the first communication step (`first_step_zero`), which no archive can change."""
    path = archives[name, "perturbed"]
    agree(fmpy_times(path, given=given), master_times(path, schedule=first_step_zero(path)), 1e-9)


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("start", ["gait", "perturbed"])
def test_libcosim_runs_the_archive_as_the_master_does(archives, name, start):
    """libcosim applies parameters and inputs only: the start state, bound through the
    biped's start-state parameters (theta1_start ...), is applied, the perturbed one too."""
    path = archives[name, start]
    agree(libcosim_times(path), master_times(path), 1e-9)


def test_the_archives_fmus_start_at_the_systems_values(archives, ecos_tmp):
    """ecospy 0.7.2's init() applies a parameter set only when it names one, and never the
    model description's start values: the FMU copies in the archive carry the system's
    values as their own, in resources/start_values.txt and in modelDescription.xml."""
    ecospy = need("ecospy", "ecospy", " (and Debian's libtbb12: apt-get install libtbb12)")
    path = archives["pvpdw", "perturbed"]
    with ecospy.EcosSimulation(step_size=H, ssp_path=str(path)) as sim:
        assert sim.init()
        assert sim.get_bool(f"{PLANT}::pvpdw_on") is False      # the FMU's built-in start value is true
        got = [sim.get_real(f"{PLANT}::{n}") for n in STATES]
    with ssp.SspFile(path) as f:
        bound = f.system.component(PLANT).parameters
        assert got == [bound[n] for n in STATES]
        md = importlib.import_module("fmpy").read_model_description(str(f.system.component(PLANT).fmu))
        start = {v.name: v.start for v in md.modelVariables}
        assert [float(start[n]) for n in STATES] == [float(start[f"{n}_start"]) for n in STATES] == got


def test_the_start_values_are_found_through_an_escaped_resources_uri(archives, tmp_path):
    """fmpy passes file:///.../a%20folder%20%C3%BC/resources: the FMU decodes it."""
    fmpy = importlib.import_module("fmpy")
    from fmpy.fmi2 import FMU2Slave
    path = archives["stabilized", "perturbed"]
    with zipfile.ZipFile(path) as z:
        (tmp_path / "biped.fmu").write_bytes(z.read("resources/pvpdw_biped.fmu"))
    folder = tmp_path / "a folder \u00fc"
    md = fmpy.read_model_description(str(tmp_path / "biped.fmu"))
    fmpy.extract(str(tmp_path / "biped.fmu"), unzipdir=str(folder))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="b")
    fmu.instantiate()
    try:
        vr = {v.name: v.valueReference for v in md.modelVariables}
        got = fmu.getReal([vr[n] for n in STATES])
    finally:
        fmu.freeInstance()
    with ssp.SspFile(path) as f:
        assert got == [f.system.component(PLANT).parameters[n] for n in STATES]


def test_a_bad_start_value_in_an_fmu_refuses_the_instance(tmp_path):
    """The FMU checks its resources' start values as its setter would, naming the line."""
    from pvpdw_cosim.errors import FMUError
    from pvpdw_cosim.systems import controllers
    bad = tmp_path / "pvpdw_biped.fmu"
    bad.write_bytes(ssp.fmu_with_start_values(controllers.fmu_path("biped"), {"pvpdw_on": False, "m": -1.0}))
    system = ssp.System("bad", [ssp.Component(PLANT, bad)], [])
    with pytest.raises(FMUError, match=r"fmi2Instantiate of pvpdw_biped.fmu failed: .*start_values.txt line 3: "
                                       r"m = -1 is outside its valid range \(0, 10000\]"):
        Master(system)


# ---------------------------------------------------------------------------- presets
def test_the_pvpdw_archive_carries_every_preset_as_a_parameter_set(archives):
    """resources/presets/<P>.ssv (schema-valid, `check`) and the same values inline in each
    component, after its part of the system's set (libcosim's default is a component's first)."""
    path = archives["pvpdw", "gait"]
    assert ssp.check(path) == []
    with ssp.SspFile(path) as f:
        assert [p.name for p in f.preset_files] == [f"{n}.ssv" for n in presets.names()]
        assert list(f.system.parameter_sets) == presets.names()
        for name in presets.names():
            pre, sets = presets.get(name), f.system.parameter_sets[name]
            assert [sets[PLANT][n] for n in STATES] == list(pre.state)
            assert {k: sets[PLANT][k] for k in pre.params} == {**pre.params, "pvpdw_on": False}
            assert sets["law"]["phi"] == (pre.params["phi"] if pre.params["pvpdw_on"] else 0.0)
            ssv = (f.dir / ssp.preset_path(name)).read_text()
            named = dict(re.findall(r'<ssv:Parameter name="([^"]+)">\s*<ssv:\w+ value="([^"]+)"', ssv))
            inline = {f"{c}.{k}": v for c, vals in sets.items()
                      for k, v in ssp.bound_values(f.system.component(c), vals).items()}
            assert named == {k: ssp._fmt(v)[1] for k, v in inline.items()}
        assert f.system.component(PLANT).parameters["theta1"] != presets.get("compass-gait").state[0]


@pytest.mark.parametrize("preset", ["table1-slope", "compass-gait"])
def test_a_preset_set_runs_the_presets_walker_in_ecos_and_fmpy(archives, ecos_tmp, sim, preset):
    """ecos applies the preset's set by its name, fmpy the preset's .ssv: each runs the
    preset's walker as the package's one-FMU Simulator does (passive walkers: the law FMU's
    torque is 0, so fmpy's connectors at 0 over the first step change nothing)."""
    path = archives["pvpdw", "gait"]
    pre = presets.get(preset)
    ref = [s["t_impact"] for s in sim.run_steps(N, params=dict(pre.params), state=pre.state).steps]
    agree(ecos_times(path, preset), ref, 1e-9)
    with zipfile.ZipFile(path) as z:
        ssv = z.extract(ssp.preset_path(preset), path.parent / "extracted")
    agree(fmpy_times(path, ssv), ref, 1e-9)
