"""Result files: the sweep format (JSON lines + metadata) and CSV, read by everyone who reads
results (figures, the bifurcation diagram's overlay, resume).

A sweep is `<name>.jsonl`, one JSON object per parameter value, next to `<name>.meta.json`
(its definition, all parameters, the FMU's GUID, package versions). Per-step values sit in a
record as columns (`columns`/`rows`).
"""
from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import os
import platform
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from importlib import metadata
from pathlib import Path

import numpy as np

from pvpdw_cosim.errors import Busy, DataError

FORMAT = "pvpdw-sweep/1"
TIMING_FIELDS = ("elapsed_s", "created")


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("pvpdw-cosim", "fmpy", "numpy", "casadi", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def fmu_info(fmu_path: str | Path) -> dict:
    import fmpy
    md = fmpy.read_model_description(str(fmu_path))
    return {"guid": md.guid, "model": md.modelName, "fmi_version": md.fmiVersion}


RECORD_KEYS = ("i", "value", "period", "fell", "steps")   # every sweep record has these


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number a record may hold")


def parse_line(line: bytes, path: Path, lineno: int, required: Sequence[str] = RECORD_KEYS) -> dict:
    """One JSON-lines record; DataError names the file and the line when it is damaged
    (not UTF-8, not JSON, NaN or infinite numbers, a missing key)."""
    try:
        rec = json.loads(line.decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError:
        raise DataError(f"{path}:{lineno}: the line is not UTF-8 text (a damaged record)") from None
    except ValueError as e:
        raise DataError(f"{path}:{lineno}: a damaged record ({e})") from None
    if not isinstance(rec, dict):
        raise DataError(f"{path}:{lineno}: a record is a JSON object, this is {type(rec).__name__}")
    missing = [k for k in required if k not in rec]
    if missing:
        raise DataError(f"{path}:{lineno}: the record has no {', '.join(missing)}")
    return rec


def dump_line(rec: Mapping) -> str:
    """A record as one JSON line; NaN and infinities are refused, never written."""
    return json.dumps(rec, allow_nan=False) + "\n"


def read_records(data_path: str | Path, repair: bool = False) -> list[dict]:
    """The records of a sweep file.

    Only the last line may be incomplete (no newline: a write cut short by an interruption);
    with `repair` it is cut off and counted as not done, otherwise it is an error. Any other
    damage is a DataError naming the file and the line: a finished value is never dropped.
    """
    data_path = Path(data_path)
    if not data_path.exists():
        return []
    raw = data_path.read_bytes()
    records, good = [], 0
    for lineno, line in enumerate(raw.splitlines(keepends=True), 1):
        if not line.endswith(b"\n"):
            if not repair:
                raise DataError(f"{data_path}:{lineno}: the last line is incomplete (an "
                                "interrupted sweep; resume it)")
            print(f"pvpdw: note: {data_path}:{lineno}: cut off the incomplete last line (a write "
                  "interrupted before it ended); that value is computed again", file=sys.stderr)
            with open(data_path, "r+b") as f:
                f.truncate(good)
            break
        records.append(parse_line(line, data_path, lineno))
        good += len(line)
    return records


def read_json(path: str | Path) -> dict:
    """A JSON object from a file; DataError names the file when it is not one."""
    path = Path(path)
    try:
        data = json.loads(path.read_bytes().decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError) as e:
        raise DataError(f"{path}: not a readable JSON file ({e})") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a JSON object")
    return data


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary file beside `path`, of this process (the suffix kept, for writers that
    read the format from it). When the block ends it replaces `path` in one step, so a reader
    or a second writer never sees half a file; when the block fails it is removed."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json_atomic(path: str | Path, data: Mapping) -> Path:
    """Write a JSON file so that a reader sees the old or the new file, never half of one."""
    with replacing(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    return Path(path)


def load_sweep(meta_path: str | Path) -> tuple[dict, list[dict]]:
    """(metadata, records) of a sweep, from its .meta.json (the .jsonl sits next to it)."""
    meta_path = Path(meta_path)
    meta = read_json(meta_path)
    if meta.get("format") != FORMAT:
        raise DataError(f"{meta_path} is not a sweep file of format {FORMAT}")
    data = meta_path.with_name(meta_path.name.removesuffix(".meta.json") + ".jsonl")
    return meta, read_records(data)


def find_sweeps(sweep_dir: str | Path) -> list[tuple[dict, list[dict]]]:
    return [load_sweep(p) for p in sorted(Path(sweep_dir).glob("*.meta.json"))]


def columns(steps: Sequence[Mapping]) -> dict[str, list]:
    """Per-step records as columns: {key: [value of step 1, step 2, ...]}."""
    keys = list(steps[0]) if steps else []
    return {k: [list(s[k]) if isinstance(s[k], tuple) else s[k] for s in steps] for k in keys}


def rows(cols: Mapping[str, Sequence]) -> list[dict]:
    """The inverse of `columns`."""
    n = len(next(iter(cols.values()), []))
    return [{k: cols[k][j] for k in cols} for j in range(n)]


def write_csv(path: Path, header: Sequence[str], data: Iterable[Sequence]) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in data:
            w.writerow([f"{x:.10g}" if isinstance(x, float) else x for x in row])
    return path


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        r = list(csv.reader(f))
    cols = list(zip(*r[1:])) if len(r) > 1 else [()] * len(r[0])
    out = {}
    for name, col in zip(r[0], cols):
        try:
            out[name] = np.array([float(x) if x != "" else np.nan for x in col])
        except ValueError:
            out[name] = np.array(col)
    return out


class DirectoryLock:
    """An exclusive lock on a results folder, so one process at a time writes it.

    fcntl.flock on `<dir>/.lock`: the kernel releases it when the holding process ends in
    any way (kill -9 included), so a crash never leaves it held. The file names the holder.
    """

    def __init__(self, folder: str | Path, what: str = "results") -> None:
        self.folder, self.what = Path(folder), what
        self._fd: int | None = None

    def __enter__(self) -> DirectoryLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / ".lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise Busy(f"{self.folder}: {holder} is writing these {self.what}; wait for it to "
                       "end (or stop it) and run again") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pvpdw process {os.getpid()}".encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)   # closing releases the lock
            self._fd = None
