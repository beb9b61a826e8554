"""The FMU's binaries for other platforms, checked for real on this machine.

    pvpdw platform-check [--model biped|pvpdw_law|stepcontrol] [--fmu FMU] [--steps N] [--fp-contract]

- x86_64-linux (the host), aarch64-linux under qemu-user and x86_64-windows under wine: the C
  driver fmu_build/platform_driver.c, compiled for each platform, loads the binary, walks N
  heel strikes in co-simulation and prints their times with %.17g; every platform's times
  must agree with the host's (`agree`; they are bit-identical on aarch64-linux);
- every binary exports exactly the FMI 2.0 functions (the Windows DLL also imports nothing
  beyond the system's KERNEL32 and msvcrt);
- the macOS dylibs (no macOS here): the Mach-O header's CPU type and the exported symbols,
  read from the file (`macho`).

Emulators and binutils come from the Debian packages of the cross compilers (qemu-user, wine,
gcc-aarch64-linux-gnu, gcc-mingw-w64-x86-64); a missing one is a BuildError naming the package.
"""
from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
import time
import zipfile
from importlib import resources
from pathlib import Path

import fmpy

from pvpdw_cosim.cache import cache_dir
from pvpdw_cosim.conformance.memcheck import Check
from pvpdw_cosim.errors import BuildError, DataError, InputError
from pvpdw_cosim.fmi_binding import FMI2_SIGNATURES
from pvpdw_cosim.fmu.build import FMI_VERSION
from pvpdw_cosim.fmu.platforms import PLATFORMS, Platform, host

FMI2_FUNCTIONS = frozenset(FMI2_SIGNATURES)
# how to run a program of each platform here (None: not here); the packages that bring it
EMULATORS = {"aarch64-linux": (["qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"], "the Debian package qemu-user"),
             "x86_64-windows": (["wine"], "the Debian packages wine and wine64")}
NM = {"aarch64-linux": (["aarch64-linux-gnu-nm", "-D", "--defined-only"],
                        "the Debian package binutils-aarch64-linux-gnu"),
      "x86_64-linux": (["nm", "-D", "--defined-only"], "the Debian package binutils")}
OBJDUMP_PE = ("x86_64-w64-mingw32-objdump", "the Debian package binutils-mingw-w64-x86-64")
WINDOWS_SYSTEM_DLLS = {"kernel32.dll", "msvcrt.dll"}
MACHO_CPU = {"x86_64-darwin": 0x01000007, "aarch64-darwin": 0x0100000C}   # CPU_TYPE_X86_64, _ARM64
# what zig's linker exports from every dylib besides the code's own symbols: the image's
# Mach-O header and the DSO handle (it has no option to hide them)
MACHO_LINKER_SYMBOLS = frozenset({"_mh_dylib_header", "__dso_handle"})


# heel-strike times of another platform agree with the host's: they are the same doubles where
# the C library's libm is glibc's (aarch64-linux); the Windows C runtime's sin, cos, tan, exp
# differ from glibc's in the last bit for some arguments (docs/fmu.md, Platforms), and on the
# flip-unstable Table I gait a difference grows by |-1.577| per step. So strike k (from 1) may
# differ by AGREEMENT * GROWTH**(k - 1) s.
AGREEMENT = 1e-12
GROWTH = 1.6


def max_difference(strikes: list[str], reference: list[str]) -> float:
    """The largest difference (s) between two lists of printed heel-strike times."""
    return max(abs(float(a) - float(b)) for a, b in zip(strikes, reference, strict=True))


def agree(strikes: list[str], reference: list[str]) -> bool:
    """Whether each heel-strike time is within its bound (AGREEMENT, GROWTH) of the reference."""
    return all(abs(float(a) - float(b)) <= AGREEMENT * GROWTH ** k
               for k, (a, b) in enumerate(zip(strikes, reference, strict=True)))


def tool(name: str, package: str) -> str:
    found = shutil.which(name)
    if found is None:
        raise BuildError(f"{name} is not on PATH; install {package}")
    return found


def runner(platform: Platform) -> list[str] | None:
    """The command prefix that runs a program of `platform` here: [] for the host, an
    emulator, or None when it cannot run here (macOS)."""
    if platform.native:
        return []
    if platform.tuple not in EMULATORS:
        return None
    cmd, package = EMULATORS[platform.tuple]
    return [tool(cmd[0], package), *cmd[1:]]


def compile_driver(platform: Platform, folder: Path) -> Path:
    """platform_driver.c compiled for `platform` (statically where the platform needs it)."""
    src = Path(str(resources.files("pvpdw_cosim.fmu_build") / "platform_driver.c"))
    headers = Path(fmpy.__file__).parent / "c-code"
    folder.mkdir(parents=True, exist_ok=True)
    exe = folder / f"platform_driver-{platform.tuple}{'.exe' if platform.system == 'Windows' else ''}"
    libs = ["-static-libgcc"] if platform.system == "Windows" else ["-ldl"]
    cmd = [*platform.cc(), "-O2", "-std=c99", "-Wall", "-I", str(headers), str(src), "-o", str(exe), *libs]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"compiling the {platform.tuple} driver failed: {' '.join(cmd)}\n{r.stderr}")
    return exe


def wine_env(prefix: Path) -> dict[str, str]:
    """wine with its own prefix (made on first use, the slow part of wine's first start) and
    no debug output."""
    return dict(os.environ, WINEPREFIX=str(prefix), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")


def stop_wine(prefix: Path) -> None:
    """End the wineserver of `prefix` (it outlives the program by a few seconds)."""
    server = shutil.which("wineserver")
    if server and prefix.exists():
        subprocess.run([server, "-k"], env=wine_env(prefix), capture_output=True, timeout=60)


def walk(platform: Platform, driver: Path, library: Path, fmu: Path, n_steps: int,
         env: dict[str, str] | None = None) -> list[str]:
    """The heel-strike times (as printed, %.17g) of the binary `library` walked by `driver`;
    for an FMU without step_count (a controller) ["stepped 10"] after ten steps."""
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    prefix = runner(platform)
    if prefix is None:
        raise BuildError(f"{platform.tuple} programs cannot run on this machine")
    cmd = [*prefix, str(driver), str(library), md.guid]
    strikes = {"step_count", "t_impact_last"} <= vr.keys()   # the biped's outputs
    if strikes:
        cmd += [str(vr["step_count"]), str(vr["t_impact_last"]), str(n_steps)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    lines = [line.strip() for line in r.stdout.splitlines()]
    out = [line.split()[2] for line in lines if line.startswith("strike ")] if strikes \
        else [line for line in lines if line.startswith("stepped ")]
    if r.returncode != 0 or len(out) != (n_steps if strikes else 1):
        raise BuildError(f"the {platform.tuple} driver failed (exit {r.returncode}): {' '.join(cmd)}\n"
                         f"{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return out


def _uleb(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, at


def macho(path: Path) -> tuple[int, set[str]]:
    """(cputype, exported symbols) of a 64-bit Mach-O file: its header, and the export trie
    dyld resolves symbols from (LC_DYLD_INFO_ONLY or LC_DYLD_EXPORTS_TRIE), leading _ removed."""
    data = Path(path).read_bytes()
    if len(data) < 32 or struct.unpack_from("<I", data)[0] != 0xFEEDFACF:
        raise DataError(f"{path} is not a 64-bit little-endian Mach-O file")
    _, cputype, _, _, ncmds, _, _, _ = struct.unpack_from("<8I", data)
    trie = None
    at = 32
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<2I", data, at)
        if cmd == 0x80000022:   # LC_DYLD_INFO_ONLY: export_off, export_size at byte 40
            off, n = struct.unpack_from("<2I", data, at + 40)
            trie = data[off:off + n]
        elif cmd == 0x80000033:   # LC_DYLD_EXPORTS_TRIE
            off, n = struct.unpack_from("<2I", data, at + 8)
            trie = data[off:off + n]
        at += size
    if trie is None:
        raise DataError(f"{path} has no export trie")
    names: set[str] = set()
    stack = [(0, "")]
    while stack:
        node, prefix = stack.pop()
        info, at = _uleb(trie, node)
        if info:
            names.add(prefix[1:] if prefix.startswith("_") else prefix)
        at += info
        count, at = trie[at], at + 1
        for _ in range(count):   # edges: a label (C string), then the child's offset
            end = trie.index(b"\0", at)
            label = trie[at:end].decode()
            child, at = _uleb(trie, end + 1)
            stack.append((child, prefix + label))
    return cputype, names


def exports(platform: Platform, library: Path) -> set[str]:
    """The names `library` exports (nm for ELF, objdump for PE, the Mach-O reader for macOS)."""
    if platform.system == "Darwin":
        return macho(library)[1]
    if platform.system == "Windows":
        text = _objdump(library)
        table = text.split("[Ordinal/Name Pointer] Table", 1)[-1].split("\n\n", 1)[0]
        return {line.split()[-1] for line in table.splitlines()[1:] if line.strip()}
    cmd, package = NM.get(platform.tuple, NM["x86_64-linux"])
    out = subprocess.run([tool(cmd[0], package), *cmd[1:], str(library)], capture_output=True, text=True,
                         check=True).stdout
    return {w[-1] for w in (line.split() for line in out.splitlines()) if len(w) == 3 and w[1] in "TtDdBb"}


def _objdump(library: Path) -> str:
    return subprocess.run([tool(*OBJDUMP_PE), "-p", str(library)], capture_output=True, text=True,
                          check=True).stdout


def dll_imports(library: Path) -> set[str]:
    """The DLLs a Windows DLL imports (lower case)."""
    return {line.split("DLL Name:", 1)[1].strip().lower() for line in _objdump(library).splitlines()
            if "DLL Name:" in line}


def extract(fmu: Path, folder: Path, identifier: str) -> dict[str, Path]:
    """{platform tuple: its binary} of the FMU, unpacked into `folder`."""
    out = {}
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        for p in PLATFORMS.values():
            member = f"binaries/{p.folder(FMI_VERSION)}/{p.library(identifier)}"
            if member in names:
                out[p.tuple] = Path(z.extract(member, folder))
    return out


def check_binary(p: Platform, lib: Path, fmu: Path, n_steps: int, work: Path,
                 reference: list[str] | None) -> tuple[Check, list[str] | None]:
    """One platform's checks (exports, imports, CPU type, the walk against `reference`);
    returns the check and the walk's output (None when it cannot run here)."""
    t0 = time.perf_counter()
    names = exports(p, lib) - (MACHO_LINKER_SYMBOLS if p.system == "Darwin" else frozenset())
    ok, detail = names == FMI2_FUNCTIONS, f"exports the {len(FMI2_FUNCTIONS)} fmi2 functions only"
    if not ok:
        detail = (f"exports {sorted(names - FMI2_FUNCTIONS)[:5]} beyond the fmi2 functions, "
                  f"lacks {sorted(FMI2_FUNCTIONS - names)[:5]}")
    if p.system == "Windows":
        extra = dll_imports(lib) - WINDOWS_SYSTEM_DLLS
        ok = ok and not extra
        detail += "; imports system DLLs only" if not extra else f"; imports {sorted(extra)}"
    if p.system == "Darwin":
        cpu = macho(lib)[0]
        ok, detail = ok and cpu == MACHO_CPU[p.tuple], detail + f"; Mach-O cputype 0x{cpu:08x}"
    out = None
    if runner(p) is not None:
        driver = work / f"platform_driver-{p.tuple}{'.exe' if p.system == 'Windows' else ''}"
        if not driver.exists():
            compile_driver(p, work)
        env = wine_env(work / "wineprefix") if p.system == "Windows" else None
        out = walk(p, driver, lib, fmu, n_steps, env)
        if reference is None:
            detail += f"; walked: {out[-1]}"
        elif out == reference:
            detail += "; " + (out[-1] + " as on the host" if out[-1].startswith("stepped")
                              else "heel-strike times bit-identical to the host's")
        else:
            diff = max_difference(out, reference)
            ok = ok and agree(out, reference)
            detail += f"; heel-strike times differ from the host's by up to {diff:.3g} s"
    return Check(f"{p.tuple} binary", ok, time.perf_counter() - t0, detail), out


def run_all(fmu: Path, identifier: str, n_steps: int = 3, work: Path | None = None) -> list[Check]:
    """Every check of the module docstring on the binaries in `fmu`; the host's binary walks
    first and is the reference. A platform missing from the FMU is a failed check."""
    with tempfile.TemporaryDirectory(prefix="pvpdw-platforms-") as tmp:
        work = Path(work or tmp)
        binaries = extract(fmu, work / "unpacked", identifier)
        checks: list[Check] = []
        reference = None
        for p in [host(), *(q for q in PLATFORMS.values() if not q.native)]:
            if p.tuple not in binaries:
                checks.append(Check(f"{p.tuple} binary", False, 0.0, "not in the FMU"))
                continue
            check, out = check_binary(p, binaries[p.tuple], fmu, n_steps, work, reference)
            reference = reference if reference is not None else out
            checks.append(check)
        stop_wine(work / "wineprefix")
        return checks


def all_platforms_fmu(model_name: str = "biped", fp_contract: bool = False) -> Path:
    """The FMU of `model_name` (biped, pvpdw_law, stepcontrol) with every platform's binary,
    in the cache (the binaries are cached per platform; this re-zips them)."""
    from pvpdw_cosim.fmu.build import build_fmu, build_key
    from pvpdw_cosim.systems.controllers import MODELS
    if model_name not in MODELS:
        raise InputError(f"unknown FMU {model_name!r}; FMUs: {', '.join(MODELS)}")
    model = MODELS[model_name]
    out = cache_dir(build_key(model)) / f"{model.identifier}-all{'-contract' if fp_contract else ''}.fmu"
    return build_fmu(out, model=model, platforms="all", fp_contract=fp_contract)
