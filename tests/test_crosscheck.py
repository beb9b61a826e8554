"""`pvpdw cross-check DIR`: the FMI Cross-Check tree of the three FMUs (FMI 2.0 and 3.0), checked
by fmpy's own cross-check validator, and the FMI-LS-REF reference run inside each FMU."""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

from pvpdw_cosim import __version__
from pvpdw_cosim.cli import main
from pvpdw_cosim.export import crosscheck

STOP = 1.5   # one heel strike (T = 1.274 s): small, and the reference still shows a step
LS = "{http://fmi-standard.org/fmi-ls-manifest}"


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("xc")
    assert main(["cross-check", str(root), "--stop-time", str(STOP)]) == 0
    return root


def _folders(tree: Path) -> list[Path]:
    return sorted(p.parent for p in tree.glob("fmus/*/*/*/*/*/*/README.md"))


def test_layout_covers_the_four_fmus_in_both_versions(tree):
    got = {p.relative_to(tree / "fmus").parts for p in _folders(tree)}
    want = {(v, k, plat, "pvpdw-cosim", __version__, m)
            for v, plat in (("2.0", "linux64"), ("3.0", "x86_64-linux"))
            for k, m in (("cs", "pvpdw_biped"), ("me", "pvpdw_biped"), ("cs", "pvpdw_law"),
                         ("cs", "pvpdw_stepcontrol"), ("cs", "pvpdw_energytrack"))}
    assert got == want
    for folder in _folders(tree):
        m = folder.name
        names = {p.name for p in folder.iterdir()}
        assert {f"{m}.fmu", f"{m}_ref.csv", f"{m}_ref.opt", "README.md"} <= names
        assert (f"{m}_in.csv" in names) == (m != "pvpdw_biped")   # the controllers are fed an input
        header = (folder / f"{m}_ref.csv").read_text().splitlines()[0].split(",")
        assert header[0] == '"time"' and 2 <= len(header) <= 11   # at most 10 variables


def test_fmpy_cross_check_validator_finds_no_problems(tree):
    problems = {str(f): validate_test_fmu(str(f)) for f in _folders(tree)}
    assert len(problems) == 10 and all(p == [] for p in problems.values()), problems


def test_validator_can_fail(tree, tmp_path):
    """The validator is not blind: a reference naming a variable the FMU does not have is a problem."""
    folder = _folders(tree)[0]
    copy = tmp_path.joinpath(*folder.relative_to(tree).parts)
    copy.mkdir(parents=True)
    for f in folder.iterdir():
        copy.joinpath(f.name).write_bytes(f.read_bytes())
    ref = copy / f"{folder.name}_ref.csv"
    lines = ref.read_text().splitlines()
    ref.write_text("\n".join([lines[0] + ',"no_such_variable"'] + [row + ",0" for row in lines[1:]]) + "\n")
    problems = validate_test_fmu(str(copy))
    assert len(problems) == 1 and "no_such_variable" in problems[0], problems


def test_the_references_are_reproduced_and_the_controller_follows_its_input(tree):
    """Re-simulating an FMU from its folder's files passes the cross-check's result check; the
    law's u1 moves with the recorded hip angle and the step controller updates at each strike."""
    for m, version in (("pvpdw_law", "3.0"), ("pvpdw_stepcontrol", "2.0")):
        folder = crosscheck.model_dir(tree, version, "cs", m)
        opts = crosscheck.read_opt(folder / f"{m}_ref.opt")
        ref = crosscheck.read_reference(folder / f"{m}_ref.csv")
        stimuli = crosscheck.read_reference(folder / f"{m}_in.csv")
        result = fmpy.simulate_fmu(str(folder / f"{m}.fmu"), stop_time=opts["StopTime"],
                                   output_interval=opts["StepSize"], input=stimuli,
                                   output=list(ref.dtype.names[1:]))
        assert validate_result(result, ref, t_start=opts["StartTime"], t_stop=opts["StopTime"]) is None
        assert opts["StopTime"] == STOP and len(ref) == round(STOP / opts["StepSize"]) + 1
    law = crosscheck.read_reference(crosscheck.model_dir(tree, "3.0", "cs", "pvpdw_law") / "pvpdw_law_ref.csv")
    assert np.ptp(law["u1"]) > 1e-3 and np.all(law["u2"] == 0)
    sc = crosscheck.read_reference(crosscheck.model_dir(tree, "2.0", "cs", "pvpdw_stepcontrol")
                                   / "pvpdw_stepcontrol_ref.csv")
    assert sc["updates"][-1] == 2   # the start and the one heel strike before STOP


@pytest.mark.parametrize("version, kind, m", [("2.0", "me", "pvpdw_biped"), ("3.0", "cs", "pvpdw_stepcontrol")])
def test_each_fmu_carries_its_reference_run_as_fmi_ls_ref(tree, version, kind, m):
    folder = crosscheck.model_dir(tree, version, kind, m)
    with zipfile.ZipFile(folder / f"{m}.fmu") as z:
        base = "extra/org.fmi-standard.fmi-ls-ref/"
        manifest = ET.fromstring(z.read(base + "fmi-ls-manifest.xml"))
        assert manifest.tag == "fmiReferences"
        assert manifest.get(LS + "fmi-ls-name") == "org.fmi-standard.fmi-ls-ref"
        assert manifest.get(LS + "fmi-ls-version") == "1.0.0-alpha.1"
        related = {r.get("source"): r.get("role") for r in manifest.iter("Related")}
        assert all(base + s in z.namelist() for s in related)   # every file it names is there
        exp_file = next(s for s, role in related.items() if role.startswith("experiment"))
        experiments = ET.fromstring(z.read(base + exp_file))
        (exp,) = experiments.iter("Experiment")
        assert float(exp.get("stopTime")) == STOP
        ref_text = z.read(base + exp.find("References").get("source")).decode()
        assert ref_text == (folder / f"{m}_ref.csv").read_text()   # the same run as the cross-check's
        assert (exp.find("Stimuli") is not None) == (m != "pvpdw_biped")
        assert fmpy.read_model_description(str(folder / f"{m}.fmu")).fmiVersion == version


def test_a_bad_stop_time_is_one_clear_error(tmp_path, capsys):
    assert main(["cross-check", str(tmp_path / "x"), "--stop-time", "0.01"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pvpdw: error: stop time 0.01") and "\n" not in err
    assert not (tmp_path / "x").exists()


def test_a_controller_source_fmu_is_one_clear_error(tmp_path, capsys):
    out = tmp_path / "law.fmu"
    assert main(["build-fmu", "--model", "pvpdw_law", "--with-sources", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "pvpdw: error: pvpdw_law: a source FMU (--with-sources) is built for the biped only"
    assert list(tmp_path.iterdir()) == []
