"""Result files: the sweep format (JSON lines + metadata) and CSV, read by everyone who reads
results (figures, the bifurcation diagram's overlay, resume).

A sweep is `<name>.jsonl`, one JSON object per parameter value, next to `<name>.meta.json`
(its definition, all parameters, the FMU's GUID, package versions). Per-step values sit in a
record as columns (`columns`/`rows`).
"""
from __future__ import annotations

import csv
import json
import platform
from collections.abc import Iterable, Mapping, Sequence
from importlib import metadata
from pathlib import Path

import numpy as np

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


def read_records(data_path: str | Path, repair: bool = False) -> list[dict]:
    """The complete lines of a sweep file; with `repair`, cut a partly written last line."""
    data_path = Path(data_path)
    if not data_path.exists():
        return []
    raw = data_path.read_bytes()
    records, good = [], 0
    for line in raw.splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
        good += len(line)
    if good != len(raw):
        if not repair:
            raise ValueError(f"{data_path}: line {len(records) + 1} is incomplete "
                             "(an interrupted sweep; resume it)")
        with open(data_path, "r+b") as f:
            f.truncate(good)
    return records


def load_sweep(meta_path: str | Path) -> tuple[dict, list[dict]]:
    """(metadata, records) of a sweep, from its .meta.json (the .jsonl sits next to it)."""
    meta_path = Path(meta_path)
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != FORMAT:
        raise ValueError(f"{meta_path} is not a sweep file of format {FORMAT}")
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
