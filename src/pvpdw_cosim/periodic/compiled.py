"""Generate a CasADi Function and its Jacobian to C, compile with the system cc, load it back.

The library is cached under $PVPDW_CACHE (default ~/.cache/pvpdw_cosim) by a hash of the
generated C source, so a changed model or scheme recompiles and an unchanged one loads at once.
`casadi.external` picks up the generated `jac_<name>`, so AD through the loaded Function
(Newton, IFT sensitivities, continuation tangents) runs compiled code as well.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

CFLAGS = ("-O2", "-shared", "-fPIC")


def cache_dir() -> Path:
    """Directory of the compiled libraries."""
    xdg = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    root = os.environ.get("PVPDW_CACHE") or xdg / "pvpdw_cosim"
    path = Path(root) / "periodic"
    path.mkdir(parents=True, exist_ok=True)
    return path


def compile_with_jacobian(f: ca.Function, compiler: str | None = None) -> ca.Function:
    """f as an external Function from a compiled C library holding f and jac_f."""
    cc = compiler or os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise RuntimeError(f"no C compiler {cc!r} found (set CC) for codegen=True")
    with tempfile.TemporaryDirectory() as tmp:
        src_name = f"{f.name()}.c"
        gen = ca.CodeGenerator(src_name, {"casadi_real": "double"})
        gen.add(f)
        gen.add(f.jacobian())
        gen.generate(tmp + "/")
        source = Path(tmp, src_name).read_bytes()
        digest = hashlib.sha256(source + " ".join(CFLAGS).encode()).hexdigest()[:16]
        lib = cache_dir() / f"{f.name()}_{digest}.so"
        if not lib.exists():
            partial = lib.with_suffix(f".{os.getpid()}.tmp")
            subprocess.run([cc, *CFLAGS, "-o", str(partial), str(Path(tmp, src_name)), "-lm"],
                           check=True, capture_output=True)
            partial.replace(lib)   # atomic: parallel builds never load a half-written file
    return ca.external(f.name(), str(lib))
