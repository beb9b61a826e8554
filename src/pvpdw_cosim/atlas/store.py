"""An atlas on disk: an xarray Dataset in a Zarr store (format 2) in one folder.

One dimension per grid parameter, named as the parameter, with its values as coordinates;
`step` (the steps of a cycle, 16, NaN-padded) and `component` (theta1 theta2 dtheta1
dtheta2). Per cell: `period` (k, 0 aperiodic, -1 fall, -2 not computed yet, -3 no gait), `speed`, `SR`,
`step_period` (cycle time / steps), `dX` (mean step length), `cycle_time`, `alpha` (per step
of the cycle; for an aperiodic gait the last 16 recorded steps), `spread`,
`steps_simulated`, `transient`, `rhs_evaluations`, `fall_reason`, `state` (the last
post-impact state), `elapsed` (seconds; the only timing, left out of comparisons). Per row:
`start` (the state its first cell started from) and `done`.

Each row is one Zarr chunk of every variable, written by the client alone as the row
arrives, `done` last; the chunk files are written atomically (a temporary file renamed). So
a map killed at any moment holds complete rows marked done and nothing else that counts, and
a resume recomputes exactly the rows not marked. A lock (flock on a file in the folder, which
the kernel releases when the process dies) keeps a second writer out: `Busy`.
"""
from __future__ import annotations

import fcntl
import json
import os
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from pvpdw_cosim.errors import Busy, DataError
from pvpdw_cosim.params import STATES
from pvpdw_cosim.records import versions
from pvpdw_cosim.steady.period import MAX_PERIOD

from .grid import Grid
from .row import REASON_CHARS, SCALARS

FORMAT = "pvpdw-atlas/1"
LOCK = ".pvpdw-atlas.lock"
NOT_DONE = -2
TIMING = ("elapsed",)          # variables that hold timings, not results
CELL_VARS = (*SCALARS, "alpha", "state", "fall_reason")
ROW_VARS = ("start", "done")
MATCH_KEYS = ("format", "grid", "params", "origin")
WHAT = {"format": "format", "grid": "grid, fixed parameters or settings",
        "params": "parameter set", "origin": "start state"}


def all_versions() -> dict[str, str]:
    out = versions()
    for pkg in ("dask", "distributed", "xarray", "zarr"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


@contextmanager
def lock(path: str | Path) -> Iterator[None]:
    """Hold the folder's write lock (Busy when another process holds it)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise Busy(f"{path}: another pvpdw atlas is writing this store") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)   # releases the lock


def make_meta(grid: Grid, fmu: Mapping, origin: Mapping, command: str) -> dict:
    """The store's attributes: what it is (compared on resume) and how it was made."""
    params = {k: v for k, v in grid.robot_params().items() if k not in grid.names}
    return {"format": FORMAT, "grid": grid.to_dict(), "params": params,
            "grid_parameters": grid.names, "along": grid.along, "origin": dict(origin),
            "fmu": dict(fmu), "versions": all_versions(), "command": command,
            "created": datetime.now(UTC).isoformat(timespec="seconds")}


def _template(grid: Grid, meta: Mapping):
    import xarray as xr
    dims = tuple(grid.names)
    shape = grid.shape
    rdims = tuple(a.name for a in grid.row_axes)
    rshape = tuple(len(a) for a in grid.row_axes)
    data: dict[str, Any] = {}
    for key, dtype in SCALARS.items():
        fill = NOT_DONE if key == "period" else (np.nan if np.dtype(dtype).kind == "f" else 0)
        data[key] = (dims, np.full(shape, fill, dtype=dtype))
    data["alpha"] = (dims + ("step",), np.full(shape + (MAX_PERIOD,), np.nan))
    data["state"] = (dims + ("component",), np.full(shape + (4,), np.nan))
    data["fall_reason"] = (dims, np.full(shape, "", dtype=f"<U{REASON_CHARS}"))
    data["start"] = (rdims + ("component",), np.full(rshape + (4,), np.nan))
    data["done"] = (rdims, np.zeros(rshape, dtype=np.uint8))
    coords = {a.name: (a.name, np.array(a.values)) for a in grid.axes}
    coords["step"] = ("step", np.arange(MAX_PERIOD, dtype=np.int8))
    coords["component"] = ("component", np.array(STATES, dtype="<U8"))
    ds = xr.Dataset(data, coords=coords, attrs=dict(meta))
    ds["period"].attrs["meaning"] = ("k: period-k gait (1..16); 0: aperiodic; -1: fall; -2: not computed; "
                                     "-3: no gait (at rest or dying out, reason in fall_reason)")
    for name, unit in (("speed", "m/s"), ("step_period", "s"), ("dX", "m"), ("cycle_time", "s"),
                       ("alpha", "rad"), ("elapsed", "s")):
        ds[name].attrs["units"] = unit
    # one chunk per row: a row is written in one piece and never shares a chunk file
    along = grid.names.index(grid.along)
    enc = {}
    for name in CELL_VARS:
        ch = [1] * len(shape)
        ch[along] = shape[along]
        enc[name] = {"chunks": tuple(ch) + ds[name].shape[len(shape):]}
    enc["start"] = {"chunks": (1,) * len(rshape) + (4,)}
    enc["done"] = {"chunks": (1,) * len(rshape)}
    return ds, enc


def read_meta(path: str | Path) -> dict:
    """The attributes of the atlas store at `path` (DataError if it is none or damaged)."""
    path = Path(path)
    attrs_file = path / ".zattrs"
    if not (path / ".zmetadata").exists():
        if attrs_file.exists() or (path / ".zgroup").exists():
            raise DataError(f"{path}: an incomplete atlas store (its creation was interrupted); "
                            "remove it and start again")
        raise DataError(f"{path}: not an atlas store (no Zarr metadata)")
    try:
        attrs = json.loads(attrs_file.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"{attrs_file}: unreadable ({e})") from None
    if attrs.get("format") != FORMAT:
        raise DataError(f"{path}: not an atlas store of format {FORMAT}")
    if not isinstance(attrs.get("grid"), dict):
        raise DataError(f"{path}: the atlas store's grid attribute is damaged")
    return attrs


def exists(path: str | Path) -> bool:
    """Is there anything at `path` but the lock file?"""
    path = Path(path)
    return path.exists() and any(p.name != LOCK for p in path.iterdir())


class Store:
    """An open atlas store (call under `lock`): which rows are done, write a row."""

    def __init__(self, path: str | Path) -> None:
        import zarr
        self.path = Path(path)
        self.meta = read_meta(self.path)
        self.grid = Grid.from_dict(self.meta["grid"])
        try:
            self.group = zarr.open_group(str(self.path), mode="r+", zarr_format=2)
            missing = [v for v in CELL_VARS + ROW_VARS if v not in self.group]
        except Exception as e:  # zarr raises many kinds on a damaged store
            raise DataError(f"{self.path}: cannot open the atlas store ({e})") from None
        if missing:
            raise DataError(f"{self.path}: the atlas store lacks {', '.join(missing)}")

    @classmethod
    def create(cls, path: str | Path, grid: Grid, meta: Mapping) -> Store:
        ds, enc = _template(grid, meta)
        with warnings.catch_warnings():   # the lock file is no Zarr object
            warnings.filterwarnings("ignore", message=".*not recognized as a component")
            ds.to_zarr(str(path), mode="a", encoding=enc, consolidated=True, zarr_format=2)
        return cls(path)

    def check(self, meta: Mapping) -> list[str]:
        """Refuse (DataError) a store made for another map or with another FMU; return
        warnings (other package versions)."""
        for key in MATCH_KEYS:
            if key == "origin" and meta.get("origin", {}).get("source") == "collocation":
                continue   # the stored collocation gait is reused, not recomputed
            if self.meta.get(key) != meta.get(key):
                raise DataError(f"{self.path}: made with another {WHAT[key]} than this map "
                                f"({_diff(self.meta.get(key), meta.get(key))}); use another --out")
        old, new = self.meta.get("fmu", {}).get("guid"), meta["fmu"]["guid"]
        if old != new:
            raise DataError(f"{self.path}: made with FMU {old}, this is {new}; use another --out")
        changed = [k for k, v in meta.get("versions", {}).items()
                   if self.meta.get("versions", {}).get(k) != v]
        return [f"resuming {self.path} with other package versions ({', '.join(changed)})"] if changed else []

    # ------------------------------------------------------------------ rows
    def done(self) -> np.ndarray:
        """The done flags over the row axes."""
        return np.asarray(self.group["done"][...]).astype(bool)

    def first_cells(self) -> dict[str, np.ndarray]:
        """Per row: the start state, and the period and end state of its first cell."""
        along = self.grid.names.index(self.grid.along)
        sel = tuple(0 if i == along else slice(None) for i in range(len(self.grid.axes)))
        return {"start": np.asarray(self.group["start"][...]),
                "period": np.asarray(self.group["period"][sel]),
                "state": np.asarray(self.group["state"][sel])}

    def write_row(self, row: tuple[int, ...], result: Mapping[str, np.ndarray]) -> None:
        """Write one row's cells (the row's chunk of every variable), then mark it done."""
        along = self.grid.names.index(self.grid.along)
        it = iter(row)
        sel = tuple(slice(None) if i == along else next(it) for i in range(len(self.grid.axes)))
        for name in CELL_VARS:
            self.group[name][sel] = result[name]
        self.group["start"][row] = result["start"]
        self.group["done"][row] = 1


def _diff(a: Any, b: Any, path: str = "") -> str:
    """The first difference of two JSON-like values, as 'where: old there, new here'."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for k in list(a) + [k for k in b if k not in a]:
            if a.get(k) != b.get(k):
                return _diff(a.get(k), b.get(k), f"{path}.{k}" if path else str(k))
    where = f"{path}: " if path else ""
    return f"{where}{_short(a)} there, {_short(b)} here"


def _short(v: Any) -> str:
    text = json.dumps(v) if not isinstance(v, str) else v
    return text if len(text) <= 60 else text[:57] + "..."


def load(path: str | Path):
    """The atlas at `path` as an xarray Dataset (loaded; attrs decoded)."""
    import xarray as xr
    read_meta(path)
    try:
        ds = xr.open_zarr(str(path), consolidated=True).load()
    except Exception as e:
        raise DataError(f"{path}: cannot read the atlas store ({e})") from None
    return ds
