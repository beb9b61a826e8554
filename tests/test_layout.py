"""The architecture as tests: layers, no import cycles, the CLI apart, one plotting backend.

Layers, bottom to top (a module may import from its own layer and the ones below):
    0 model            the variable table and the CasADi equations
    1 foundations      errors, params, presets, cycle, records, progress
    2 the FMU          fmu/ (codegen, description, build), fmi_logging, fmi_binding
    3 the runner       simulate (Simulator: the FMU through fmpy)
    4 analyses         steady/ (by simulation), periodic/ (BVPs)
    5 products         plots/, export/, conformance/, systems/, atlas/, walkers/, robustness/
    6 bench            benchmarks over all of the above
    7 cli              the `pvpdw` command
"""
from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "pvpdw_cosim"
LAYERS = {
    "model": 0,
    "errors": 1, "params": 1, "presets": 1, "cycle": 1, "records": 1, "progress": 1, "cache": 1,
    "fmu": 2, "fmi_logging": 2, "fmi_binding": 2,
    "simulate": 3,
    "steady": 4, "periodic": 4,
    "plots": 5, "export": 5, "conformance": 5, "systems": 5, "atlas": 5, "walkers": 5,
    "robustness": 5,
    "bench": 6,
    "cli": 7,
}


def _modules() -> dict[str, Path]:
    """Dotted name -> file, for the package and its two mapped folders (model/, fmu_build/)."""
    out = {}
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        out[".".join(["pvpdw_cosim", *parts])] = path
    for path in (ROOT / "model").glob("*.py"):
        name = path.stem
        out["pvpdw_cosim.model" + ("" if name == "__init__" else f".{name}")] = path
    return out


def _imports(name: str, path: Path) -> set[str]:
    """Every pvpdw_cosim module `path` imports, at any depth (function-level imports too)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("pvpdw_cosim")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("pvpdw_cosim"):
                found.add(mod)
                found |= {f"{mod}.{a.name}" for a in node.names}
    return found


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2:
        return None
    if parts[1] == "fmu_build":
        return 2
    return LAYERS.get(parts[1])


MODULES = _modules()


def test_every_module_has_a_layer():
    missing = sorted(m for m in MODULES if m != "pvpdw_cosim" and _layer(m) is None)
    assert not missing, f"modules outside every layer (add them to LAYERS): {missing}"


def test_no_module_imports_from_a_layer_above_it():
    bad = []
    for name, path in MODULES.items():
        own = _layer(name)
        if own is None:
            continue
        for imported in _imports(name, path):
            layer = _layer(imported)
            if layer is not None and layer > own:
                bad.append(f"{name} (layer {own}) imports {imported} (layer {layer})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles_between_modules():
    graph = {n: {i for i in _imports(n, p) if i in MODULES and i != n} for n, p in MODULES.items()}
    # packages import their own submodules; a cycle through a package's __init__ is still one
    seen, stack, cycles = set(), [], []

    def visit(n):
        if n in stack:
            cycles.append(stack[stack.index(n):] + [n])
            return
        if n in seen:
            return
        seen.add(n)
        stack.append(n)
        for m in graph.get(n, ()):
            visit(m)
        stack.pop()

    for n in graph:
        visit(n)
    # a package __init__ re-exporting its submodules is not a cycle of behaviour
    real = [c for c in cycles if not any(c[i + 1].startswith(c[i] + ".") for i in range(len(c) - 1))]
    assert not real, "\n".join(" -> ".join(c) for c in real)


@pytest.mark.parametrize("forbidden", ["argparse", "pvpdw_cosim.cli"])
def test_features_do_not_import_the_command_line(forbidden):
    bad = []
    for name, path in MODULES.items():
        if name.startswith("pvpdw_cosim.cli"):
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n == forbidden or n.startswith(forbidden + ".") for n in names):
                bad.append(name)
    assert not bad, f"{forbidden} imported by {bad}"


def test_one_plotting_backend_and_no_pyplot():
    bad = [n for n, p in MODULES.items()
           if "matplotlib.pyplot" in p.read_text() or "matplotlib.use(" in p.read_text()]
    assert not bad, f"pyplot or a backend switch in {bad} (use pvpdw_cosim.plots.new_figure)"


def test_pyproject_lists_every_package():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(cfg["tool"]["setuptools"]["packages"])
    packages = {n for n, p in MODULES.items() if p.name == "__init__.py"} | {"pvpdw_cosim.fmu_build"}
    assert packages <= listed, f"not in pyproject.toml: {sorted(packages - listed)}"


def test_cli_defaults_agree_with_the_features():
    from pvpdw_cosim.bench import ALL_ROWS
    from pvpdw_cosim.cli import bench as cli_bench
    from pvpdw_cosim.cli import periodic as cli_periodic
    from pvpdw_cosim.cli import steady as cli_steady
    from pvpdw_cosim.periodic.collocation import Scheme
    from pvpdw_cosim.steady import gait, period
    assert (cli_steady.DEFAULT_TRANSIENT, cli_steady.DEFAULT_RECORD, cli_steady.SIM_TOL) == \
        (gait.DEFAULT_TRANSIENT, gait.DEFAULT_RECORD, gait.SIM_TOL)
    assert cli_steady.PERIOD_TOL == period.PERIOD_TOL
    s = Scheme()
    assert (s.elements, s.degree, s.points) == (cli_periodic.ELEMENTS, cli_periodic.DEGREE, cli_periodic.POINTS)
    assert tuple(cli_bench.ROWS) == tuple(ALL_ROWS)
    from pvpdw_cosim.cli.args import FMU_MODELS
    from pvpdw_cosim.systems.controllers import MODELS
    assert tuple(MODELS) == FMU_MODELS
    import argparse

    from pvpdw_cosim.cli import robustness as cli_robustness
    from pvpdw_cosim.robustness import markov
    sub = argparse.ArgumentParser().add_subparsers()
    cli_robustness.add_rough_parsers(sub)
    mfpt = sub.choices["mfpt"].parse_args(["--sigma", "0.001"])
    assert (mfpt.resolution, mfpt.bins, mfpt.max_points, mfpt.pilots) == \
        (markov.RESOLUTION, markov.BINS, markov.MAX_POINTS, markov.PILOTS)


def test_one_entry_point():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert cfg["project"]["scripts"] == {"pvpdw": "pvpdw_cosim.cli:main"}
    mains = [n for n, p in MODULES.items() if "__main__" in p.read_text()
             and not n.startswith("pvpdw_cosim.cli") and n.removesuffix(".__main__") not in MOVED]
    assert not mains, f"entry points outside the CLI: {mains}"


# the entry points before the CLI took them over: each says where the command went
MOVED = {"pvpdw_cosim.export.fuzz": "pvpdw fuzz", "pvpdw_cosim.export.memcheck": "pvpdw memcheck",
         "pvpdw_cosim.periodic": "pvpdw periodic"}


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_entry_point_points_to_the_new_command(old):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", old, "--help"], capture_output=True, text=True, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and MOVED[old] in lines[0], r.stderr


def test_package_data_carries_every_file_of_the_mapped_folders():
    """A regular (not editable) install carries model/ and fmu_build/ through package-data
    patterns: a file no pattern matches would be missing from an installed package."""
    from fnmatch import fnmatch
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    data = cfg["tool"]["setuptools"]["package-data"]
    for package, folder in (("pvpdw_cosim.model", "model"), ("pvpdw_cosim.fmu_build", "fmu_build")):
        for path in (ROOT / folder).rglob("*"):
            rel = path.relative_to(ROOT / folder).as_posix()
            if path.is_dir() or path.suffix == ".py" or "__pycache__" in rel or rel.endswith(".md"):
                continue
            assert any(fnmatch(rel, pat) for pat in data[package]), f"{folder}/{rel} is not in package-data"
