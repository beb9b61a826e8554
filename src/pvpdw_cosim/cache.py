"""The package's cache folder: built FMUs, compiled collocation code, exported C trees.

$PVPDW_CACHE if set, else $XDG_CACHE_HOME/pvpdw-cosim (~/.cache/pvpdw-cosim). An artefact in
the cache is checked before use (`intact_zip`: the zip's own CRCs; `stamped`: the checksums a
build wrote after it succeeded; compiled libraries must load), so a damaged file is rebuilt,
never loaded.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import zipfile
from pathlib import Path

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.records import replacing

ENV = "PVPDW_CACHE"


_WRITABLE: set[Path] = set()   # folders this process has made and written into


def writable_folder(path: str | Path) -> Path:
    """`path` as a folder this process can write: made if needed (every call) and probed with a
    file (once per folder and process). OSError when it cannot be (the callers name what it
    was for)."""
    folder = Path(path)
    key = folder.absolute()
    folder.mkdir(parents=True, exist_ok=True)
    if key not in _WRITABLE:
        probe = folder / f".pvpdw-write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        _WRITABLE.add(key)
    return folder


def cache_dir(*parts: str) -> Path:
    """A folder in the cache (made if needed); InputError names the variable if it is unusable."""
    env = os.environ.get(ENV)
    root = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pvpdw-cosim"
    path = root.joinpath(*parts)
    try:
        writable_folder(path)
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


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def stamp(path: str | Path, files: dict[str, Path]) -> Path:
    """After a successful build: write the SHA-256 of each of `files` to the stamp `path`
    (atomically, so a reader sees a whole stamp or none)."""
    path = Path(path)
    with replacing(path) as tmp:
        tmp.write_text(json.dumps({k: [str(f), _digest(Path(f))] for k, f in files.items()}, indent=1))
    return path


def stamped(path: str | Path, what: str = "cached build") -> dict[str, Path] | None:
    """The files a stamp lists, if each still has the checksum it was built with; else None,
    with a one-line notice when a file is damaged or missing (the caller builds again)."""
    path = Path(path)
    try:
        entries = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    out = {}
    for key, (name, digest) in entries.items():
        f = Path(name)
        if not f.is_file() or _digest(f) != digest:
            print(f"pvpdw: note: the {what} {f} is damaged or missing; building it again", file=sys.stderr)
            with contextlib.suppress(OSError):
                path.unlink()
            return None
        out[key] = f
    return out
