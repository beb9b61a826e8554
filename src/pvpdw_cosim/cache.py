"""The package's cache folder: built FMUs, compiled collocation code, exported C trees.

$PVPDW_CACHE if set, else $XDG_CACHE_HOME/pvpdw-cosim (~/.cache/pvpdw-cosim). An artefact in
the cache is checked before use (`intact_zip`: the zip's own CRCs; compiled libraries must
load), so a damaged file is rebuilt, never loaded.
"""
from __future__ import annotations

import contextlib
import os
import sys
import zipfile
from pathlib import Path

from pvpdw_cosim.errors import InputError

ENV = "PVPDW_CACHE"


def cache_dir(*parts: str) -> Path:
    """A folder in the cache (made if needed); InputError names the variable if it is unusable."""
    env = os.environ.get(ENV)
    root = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pvpdw-cosim"
    path = root.joinpath(*parts)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        source = f"${ENV} = {env}" if env else f"the default cache {root} (set ${ENV} to move it)"
        raise InputError(f"cannot use {source}: {e.strerror or e}") from None
    return path


def intact_zip(path: str | Path, members: tuple[str, ...] = (), what: str = "cached file") -> bool:
    """True if `path` is a complete zip (every member's CRC checks) holding `members`. A
    damaged one is removed, with a one-line notice on stderr, so the caller builds it again.
    The check needs no file beside the archive, so concurrent builders cannot race on one."""
    path = Path(path)
    if not path.exists():
        return False
    try:
        with zipfile.ZipFile(path) as z:
            ok = z.testzip() is None and all(m in z.namelist() for m in members)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError):
        ok = False
    if not ok:
        print(f"pvpdw: note: the {what} {path} is damaged or incomplete; building it again",
              file=sys.stderr)
        with contextlib.suppress(OSError):
            path.unlink()
    return ok
