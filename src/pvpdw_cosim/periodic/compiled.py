"""Generate a CasADi Function and its Jacobian to C, compile with the system cc, load it back.

The library is cached (pvpdw_cosim.cache: $PVPDW_CACHE/periodic) by a hash of the
generated C source, so a changed model or scheme recompiles and an unchanged one loads at once.
`casadi.external` picks up the generated `jac_<name>`, so AD through the loaded Function
(Newton, IFT sensitivities, continuation tangents) runs compiled code as well.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

from pvpdw_cosim.cache import cache_dir
from pvpdw_cosim.errors import BuildError
from pvpdw_cosim.records import replacing

# -O1: the 2.9 MB step model compiles in 6.8 s instead of 10.3 s (-O2), and its residual and
# Jacobian evaluate as fast (gcc 12, measured 2026-12-17: 232 and 228 us a residual call).
CFLAGS = ("-O1", "-shared", "-fPIC")


def compile_with_jacobian(f: ca.Function, compiler: str | None = None) -> ca.Function:
    """f as an external Function from a compiled C library holding f and jac_f.

    A cached library that does not load (truncated, overwritten) is compiled again."""
    cc = compiler or os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler {cc!r} found (set CC) for codegen=True")
    with tempfile.TemporaryDirectory() as tmp:
        src_name = f"{f.name()}.c"
        gen = ca.CodeGenerator(src_name, {"casadi_real": "double"})
        gen.add(f)
        gen.add(f.jacobian())
        gen.generate(tmp + "/")
        source = Path(tmp, src_name)
        digest = hashlib.sha256(source.read_bytes() + " ".join(CFLAGS).encode()).hexdigest()[:16]
        lib = cache_dir("periodic") / f"{f.name()}_{digest}.so"
        if lib.exists():
            try:
                return ca.external(f.name(), str(lib))
            except RuntimeError:
                print(f"pvpdw: note: the compiled library {lib} does not load; compiling it again",
                      file=sys.stderr)
                lib.unlink(missing_ok=True)
        with replacing(lib) as partial:   # parallel builds never load a half-written file
            r = subprocess.run([cc, *CFLAGS, "-o", str(partial), str(source), "-lm"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise BuildError(f"{cc} could not compile the collocation code:\n{r.stderr[-2000:]}")
    return ca.external(f.name(), str(lib))
