"""Assemble an FMU: generated C + FMI layer -> CMake build -> zip with modelDescription.xml.

Every function takes the model to build (pvpdw_cosim.fmu.model.FMUModel; default the biped).
An FMU is cached under a key made of everything it is built from, so a second run reuses it
and any change to the model, the table or the FMI layer builds a new one. An FMU carries the
binaries of one or more platforms (pvpdw_cosim.fmu.platforms; default the host's), each
compiled once per key and kept in the cache with a stamp of its checksum.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

import casadi as ca
import fmpy

from pvpdw_cosim import __version__
from pvpdw_cosim.cache import cache_dir, intact_zip, stamp, stamped
from pvpdw_cosim.errors import BuildError, InputError
from pvpdw_cosim.fmu import codegen, description
from pvpdw_cosim.fmu.model import BIPED, FMUModel
from pvpdw_cosim.fmu.platforms import Platform, host, resolve
from pvpdw_cosim.records import replacing

FMI_VERSION = "2.0"   # the default of the FMUs built here (binaries folders: platforms.FOLDER_NAMES)
FMI_VERSIONS = ("2.0", "3.0")
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
LAYER_FILES = tuple(BIPED.layer)


def _package_files(model: FMUModel = BIPED) -> list[Path]:
    here = Path(__file__).parent
    toolchains = Path(str(resources.files("pvpdw_cosim.fmu_build") / "toolchains"))
    return model.files() + [here / n for n in ("model.py", "codegen.py", "description.py", "build.py",
                                               "platforms.py")] + sorted(toolchains.glob("*.cmake"))


def fmi_version_of(version: str | int) -> str:
    """"2.0" or "3.0" from 2, 3, "2", "3.0", ...; InputError names the known ones."""
    v = str(version).strip()
    v = v if "." in v else v + ".0"
    if v not in FMI_VERSIONS:
        raise InputError(f"FMI version {version!r}: the FMU is built for FMI 2 or 3")
    return v


def build_key(model: FMUModel = BIPED, fmi_version: str = FMI_VERSION) -> str:
    """Hash of every input of the build (sources, CasADi version, package version, FMI version)."""
    h = hashlib.sha256(f"{__version__} {ca.__version__} {sys.platform} {model.identifier}".encode())
    files = _package_files(model)
    if fmi_version != FMI_VERSION:
        h.update(f"fmi {fmi_version}".encode())
        files += model.layer_files(model.layer3)
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def default_fmu_path(model: FMUModel = BIPED, fmi_version: str = FMI_VERSION) -> Path:
    return cache_dir(build_key(model, fmi_version)) / f"{model.identifier}.fmu"


def write_sources(dest: Path, model: FMUModel = BIPED, fmi_version: str = FMI_VERSION) -> str:
    """Write a self-contained C source tree (model, FMI layer, headers, CMakeLists.txt).

    Returns the GUID. The tree builds with `cmake -S dest -B build` and no Python (for FMI
    3.0 with -DPVPDW_FMI_VERSION=3: the tree then also holds the model's FMI 3.0 layer
    (`layer3`, e.g. fmi3_biped.c) and the FMI 3.0 headers).
    """
    dest.mkdir(parents=True, exist_ok=True)
    guid = codegen.generate(dest, model=model)
    layer = resources.files("pvpdw_cosim.fmu_build")
    for name, source in model.layer.items():
        (dest / name).write_bytes((layer / source).read_bytes())
    headers = Path(fmpy.__file__).parent / "c-code"
    for name in FMI_HEADERS:
        shutil.copyfile(headers / name, dest / name)
    if fmi_version == "3.0":
        for name, source in model.layer3.items():
            (dest / name).write_bytes((layer / source).read_bytes())
        for name in FMI3_HEADERS:
            shutil.copyfile(headers / name, dest / name)
    return guid


def source_files(tree: Path) -> list[str]:
    """The C files another tool compiles to rebuild the FMU (listed in SourceFiles).

    One unity file that includes fmi2_biped.c, cosim_solver.c and the generated model: importers compile
    SourceFiles without our CMake settings (no defines, default visibility), and in one
    unit the CasADi functions are static, so only the fmi2* functions are exported.
    """
    return ["pvpdw_biped_all.c"]


def _run(cmd: list[str], log: Path) -> None:
    with open(log, "a") as f:
        f.write("$ " + " ".join(cmd) + "\n")
        f.flush()
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        tail = log.read_text().splitlines()[-15:]
        raise BuildError(f"{' '.join(cmd[:2])} failed (exit {r.returncode}); log {log}:\n" + "\n".join(tail))


def compile_tree(tree: Path, build_dir: Path, model: FMUModel = BIPED, platform: Platform | None = None,
                 fp_contract: bool = False, fmi_version: str = FMI_VERSION) -> Path:
    """Build the shared library for `platform` (default the host, with the system C compiler)
    with CMake; return its path. `fp_contract` lets the compiler fuse multiply-adds (off by
    default: then every platform computes the same doubles)."""
    platform = platform or host()
    cmake = shutil.which("cmake")
    if cmake is None:
        raise BuildError("cmake was not found on PATH; install CMake (e.g. `pip install cmake`)")
    cross = platform.cmake_args()   # (a missing cross compiler: one line, before any work)
    build_dir.mkdir(parents=True, exist_ok=True)
    log = build_dir / "build.log"
    log.write_text("")
    _run([cmake, "-S", str(tree), "-B", str(build_dir), "-DCMAKE_BUILD_TYPE=Release",
          f"-DMODEL_IDENTIFIER={model.identifier}", f"-DPVPDW_FP_CONTRACT={'ON' if fp_contract else 'OFF'}",
          *([f"-DPVPDW_FMI_VERSION={fmi_version[0]}"] if fmi_version != FMI_VERSION else []), *cross], log)
    _run([cmake, "--build", str(build_dir), "--config", "Release"], log)
    name = platform.library(model.identifier)
    for candidate in (build_dir / name, build_dir / "Release" / name):
        if candidate.exists():
            return candidate
    raise BuildError(f"the build finished but {name} is not in {build_dir}")


def platform_binary(tree: Path, build_dir: Path, model: FMUModel, platform: Platform,
                    fp_contract: bool = False, fmi_version: str = FMI_VERSION) -> Path:
    """The library of `model` for `platform`, from the cache when its stamp checks, else
    compiled from `tree` in `build_dir` and then cached."""
    folder = cache_dir(build_key(model, fmi_version), f"binary-{platform.tuple}{'-contract' if fp_contract else ''}")
    done = folder / "built.json"
    found = stamped(done, f"cached {platform.tuple} binary")
    if found is not None and "library" in found:
        return found["library"]
    lib = compile_tree(tree, build_dir, model, platform, fp_contract, fmi_version)
    with replacing(folder / lib.name) as tmp:
        shutil.copyfile(lib, tmp)
    stamp(done, {"library": folder / lib.name})
    return folder / lib.name


def build_fmu(out: Path | None = None, with_sources: bool = False, work_dir: Path | None = None,
              model: FMUModel = BIPED, platforms: str | list[str] | None = None,
              fp_contract: bool = False, fmi_version: str | int = FMI_VERSION) -> Path:
    """Build the FMU of `model` (the biped: both interfaces) and return its path.

    `fmi_version`: 2 (the default) or 3 (the model's FMI 3.0 layer, `layer3`, e.g.
    fmu_build/fmi3_biped.c, with a modelDescription.xml of FMI 3.0 from the same table;
    binaries in platform-tuple folders).

    `platforms`: the platforms whose binaries it carries (pvpdw_cosim.fmu.platforms.resolve:
    None = the host's only, "all", or platform tuples). With `with_sources` the C sources go
    into sources/ and are listed in modelDescription.xml, so another platform can compile
    the FMU. `fp_contract` (for measurements) builds with fused multiply-adds.
    """
    fmi_version = fmi_version_of(fmi_version)
    if fmi_version == "3.0" and not model.layer3:
        raise InputError(f"{model.identifier}: the model has no FMI 3.0 layer")
    if with_sources and model is not BIPED:
        raise InputError(f"{model.identifier}: a source FMU (--with-sources) is built for the biped only")
    if fmi_version == "3.0" and with_sources:
        raise InputError("a source FMU (--with-sources) is built for FMI 2 only; the FMI 3.0 FMU "
                         "carries binaries")
    targets = resolve(platforms)
    for p in targets:   # every cross compiler is there before anything is built
        if not p.native:
            p.cc()
    out = Path(out) if out else default_fmu_path(model, fmi_version)
    if out.is_dir():
        raise InputError(f"{out} is a folder; give the FMU's file name (e.g. {out / (model.identifier + '.fmu')})")
    if out.suffix != ".fmu":
        raise InputError(f"{out}: an FMU's file name ends with .fmu")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot write {out}: {e.strerror or e}") from None
    remove_stale_work(out.parent, out.stem)
    if work_dir:
        work = Path(work_dir)
        if work.exists():
            shutil.rmtree(work)
    else:  # a folder of its own, so two processes building at once do not clash
        work = Path(tempfile.mkdtemp(prefix=f".{out.stem}-build-{os.getpid()}-", dir=out.parent))
    try:
        return _build(out, work, with_sources, model, targets, fp_contract, fmi_version)
    except BuildError:
        raise   # the work folder stays: the log is in it
    except BaseException:   # Ctrl-C or anything else: leave nothing behind
        shutil.rmtree(work, ignore_errors=True)
        raise


def remove_stale_work(folder: Path, stem: str) -> None:
    """Remove the work folders of builds whose process is gone (killed mid-build)."""
    for old in folder.glob(f".{stem}-build-*"):
        try:
            pid = int(old.name.split("-build-", 1)[1].split("-", 1)[0])
        except (IndexError, ValueError):
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(old, ignore_errors=True)
        except PermissionError:
            pass


def _build(out: Path, work: Path, with_sources: bool, model: FMUModel, targets: list[Platform],
           fp_contract: bool, fmi_version: str = FMI_VERSION) -> Path:
    tree = work / "sources"
    guid = write_sources(tree, model, fmi_version)
    def one(p: Platform) -> Path:
        return platform_binary(tree, work / "build" / p.tuple, model, p, fp_contract, fmi_version)

    if len(targets) == 1:
        built = [one(targets[0])]
    else:   # one compiler per core: the platforms' builds are independent
        with ThreadPoolExecutor(max_workers=max(1, min(len(targets), os.cpu_count() or 1))) as pool:
            built = list(pool.map(one, targets))
    libs = {f"binaries/{p.folder(fmi_version)}/{p.library(model.identifier)}": lib
            for p, lib in zip(targets, built, strict=True)}
    if fmi_version == "3.0":
        xml = description.model_description3(model.table, guid, model.functions("")[model.jacobian], model)
    else:
        xml = description.model_description(
            model.table, guid, model.functions("")[model.jacobian],
            source_files=source_files(tree) if with_sources else None, model=model)
    with replacing(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)   # (never a half-written FMU under its name)
        for member, lib in libs.items():
            z.write(lib, member)
        if with_sources:
            for f in sorted(tree.iterdir()):
                if f.is_file():
                    z.write(f, f"sources/{f.name}")
    shutil.rmtree(work, ignore_errors=True)  # (kept when the build fails: the log is in it)
    return out


def ensure_fmu(model: FMUModel = BIPED, fmi_version: str | int = FMI_VERSION) -> Path:
    """The cached FMU of `model` (of `fmi_version`) for the installed sources, built on first
    use; rebuilt (with a notice) when damaged (truncated, empty, not a zip, a member whose CRC
    does not match)."""
    fmi_version = fmi_version_of(fmi_version)
    path = default_fmu_path(model, fmi_version)
    binary = f"binaries/{host().folder(fmi_version)}/{host().library(model.identifier)}"
    if not intact_zip(path, ("modelDescription.xml", binary), f"cached FMU {model.identifier}"):
        build_fmu(path, model=model, fmi_version=fmi_version)
    return path
