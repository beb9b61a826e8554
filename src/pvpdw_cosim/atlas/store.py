"""An atlas on disk: an xarray Dataset in a Zarr store (format 2) in one folder.

One dimension per grid parameter, named as the parameter, with its values as coordinates;
`step` (the steps of a cycle, 16, NaN-padded) and `component` (theta1 theta2 dtheta1
dtheta2). Per cell: `period` (k, or a `row.Code`: 0 aperiodic, -1 fall, -2 not computed yet,
-3 no gait), `speed`, `SR`, `step_period` (cycle time / steps), `dX` (mean step length),
`cycle_time`, `alpha` (per step of the cycle; for an aperiodic gait the last 16 recorded
steps), `spread`, `steps_simulated`, `transient`, `rhs_evaluations`, `fall_reason`, `state`
(the last post-impact state), `elapsed` (seconds; the only timing, left out of comparisons).
With `Settings.lyapunov_steps` > 0 also `lyapunov` (an aperiodic cell's largest Lyapunov
exponent per step, NaN for the other classes; summary.json splits the aperiodic cells into
"chaotic", a positive exponent, and "transient"); a store without it reads and resumes as one
made with lyapunov_steps = 0.
A basin store (atlas.cells) adds `attractor` and `steps_to_settle`; its section coordinate
`alpha`, a dimension, replaces the cycle's `alpha`.
Per row: `start` (the state its first cell started from), `checksum` (a digest of each of the
row's chunk files) and `done`.

**Creation** writes the metadata only (no chunk: a grid of millions of cells costs no memory)
and then the marker file `.pvpdw-atlas-created`. A folder without the marker holds no row
(rows are written only after it), so a creation interrupted at any moment (Ctrl-C, kill -9,
a full disk) is cleared and made again by the next run.

**Rows.** Each row is one Zarr chunk of every variable, written by the client alone as the
row arrives: the cells, `start`, the row's digests in `checksum`, `done` last; Zarr writes a
chunk file atomically (a temporary file renamed). So a map killed at any moment holds
complete rows marked done and nothing else that counts. Before a store is read or resumed
every done row is verified: each of its chunk files exists and has the digest recorded. A
damaged row fails `load` (one line naming the variable and chunk), and a resume recomputes
it (the computation is deterministic, so it is the row it was). A lock (flock on a file in
the folder, which the kernel releases when the process dies) keeps a second writer out.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from pvpdw_cosim.errors import Busy, DataError, PvpdwError
from pvpdw_cosim.params import STATES
from pvpdw_cosim.records import replacing, versions, write_json_atomic
from pvpdw_cosim.steady.period import MAX_PERIOD

from .cells import COORDINATES, EXTRA
from .grid import Grid
from .row import LYAPUNOV, REASON_CHARS, SCALARS, Code, scalars

FORMAT = "pvpdw-atlas/2"
LOCK = ".pvpdw-atlas.lock"
CREATED = ".pvpdw-atlas-created"
SUMMARY = "summary.json"
NOT_DONE = int(Code.NOT_DONE)
# variables that hold timings, not results (the digests include the timings' chunks)
TIMING = ("elapsed", "checksum")
CELL_VARS = (*SCALARS, "alpha", "state", "fall_reason")
CLASS_VARS = ("period", "attractor")   # variables holding a row.Code class
EXTRA_VARS = tuple(name for extra in EXTRA.values() for name in extra)   # of the cell kinds
CHECKED = (*CELL_VARS, "start")   # a row's chunks, each with its digest in `checksum`


def cell_vars(grid: Grid) -> tuple[str, ...]:
    """The per-cell variables of `grid`'s store: CELL_VARS and those of its cell kind (whose
    coordinates may take a variable's name: a basin's `alpha` axis)."""
    extra = [v for v in scalars(grid.settings) if v not in SCALARS]
    return (*(v for v in CELL_VARS if v not in grid.names), *extra)


def checked(grid: Grid) -> tuple[str, ...]:
    """A row's chunks of `grid`'s store, in the order of their digests in `checksum`."""
    return (*cell_vars(grid), "start")
ROW_VARS = ("start", "checksum", "done")
COORDS = ("step", "component", "chunk")
MATCH_KEYS = ("format", "grid", "grid_parameters", "params", "origin")
WHAT = {"format": "format", "grid": "grid, fixed parameters or settings",
        "grid_parameters": "order of the grid axes", "params": "parameter set",
        "origin": "start state"}


# the lock, the marker and the summary are files of ours in the store's folder, no Zarr objects;
# Zarr warns about each when it lists the folder. Filtered for the process (warnings.catch_warnings
# is not thread-safe: a map and a reader may run in two threads) and around each listing (for
# callers that reset the filters, as pytest does)
OURS = r"Object at (\.pvpdw-atlas|summary\.json)"
warnings.filterwarnings("ignore", message=OURS, category=UserWarning)


@contextmanager
def _quiet() -> Iterator[None]:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=OURS, category=UserWarning)
        yield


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
    """Hold the folder's write lock (Busy when another process holds it). A lock file made
    here is removed again unless a store was made (the run was refused: nothing is left,
    not even a folder made here)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DataError(f"{path}: a file, not an atlas folder; choose another --out")
    made, lock_file = not path.exists(), path / LOCK
    try:
        path.mkdir(parents=True, exist_ok=True)
        lock_made = not lock_file.exists()
        fd = os.open(lock_file, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise DataError(f"{path}: cannot make the atlas folder ({e.strerror})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock_made = False   # the holder's
            raise Busy(f"{path}: another pvpdw atlas is writing this store") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        if lock_made and not (path / CREATED).exists():
            lock_file.unlink(missing_ok=True)
            if made and not any(path.iterdir()):
                path.rmdir()
        os.close(fd)   # releases the lock


def make_meta(grid: Grid, fmu: Mapping, origin: Mapping, command: str) -> dict:
    """The store's attributes: what it is (compared on resume) and how it was made."""
    params = {k: v for k, v in grid.robot_params().items() if k not in grid.names}
    return {"format": FORMAT, "grid": grid.to_dict(), "params": params,
            "grid_parameters": grid.names, "along": grid.along, "origin": dict(origin),
            "fmu": dict(fmu), "versions": all_versions(), "command": command,
            "created": datetime.now(UTC).isoformat(timespec="seconds")}


def _layout(grid: Grid) -> dict[str, tuple[tuple[str, ...], tuple[int, ...], tuple[int, ...], Any]]:
    """name -> (dims, shape, chunks, dtype) of every data variable: one chunk per row."""
    dims, shape = tuple(grid.names), grid.shape
    rdims = tuple(a.name for a in grid.row_axes)
    rshape = tuple(len(a) for a in grid.row_axes)
    cell_chunks = tuple(n if name == grid.along else 1 for name, n in zip(dims, shape, strict=True))
    out = {key: (dims, shape, cell_chunks, np.dtype(dt))
           for key, dt in scalars(grid.settings).items()}
    if "alpha" not in dims:   # a basin's section coordinate alpha replaces the cycle's alphas
        out["alpha"] = (dims + ("step",), shape + (MAX_PERIOD,), cell_chunks + (MAX_PERIOD,),
                        np.dtype(float))
    out["state"] = (dims + ("component",), shape + (4,), cell_chunks + (4,), np.dtype(float))
    out["fall_reason"] = (dims, shape, cell_chunks, np.dtype(f"<U{REASON_CHARS}"))
    ones = (1,) * len(rshape)
    out["start"] = (rdims + ("component",), rshape + (4,), ones + (4,), np.dtype(float))
    n = len(checked(grid))
    out["checksum"] = (rdims + ("chunk",), rshape + (n,), ones + (n,),
                       np.dtype(np.uint64))
    out["done"] = (rdims, rshape, ones, np.dtype(np.uint8))
    return out


def _template(grid: Grid, meta: Mapping):
    """The empty atlas as a lazy Dataset (nothing is held in memory) and its encoding."""
    import dask.array as da
    import xarray as xr
    data: dict[str, Any] = {}
    enc: dict[str, dict] = {}
    for name, (dims, shape, chunks, dtype) in _layout(grid).items():
        fill = NOT_DONE if name in CLASS_VARS else "" if dtype.kind == "U" else \
            np.nan if dtype.kind == "f" else 0
        data[name] = (dims, da.full(shape, fill, dtype=dtype, chunks=chunks))
        enc[name] = {"chunks": chunks}
    for name in CLASS_VARS:
        if name in enc:   # a cell of a row not written reads as not computed
            enc[name]["_FillValue"] = NOT_DONE
    coords = {a.name: (a.name, np.array(a.values)) for a in grid.axes}
    coords["step"] = ("step", np.arange(MAX_PERIOD, dtype=np.int8))
    coords["component"] = ("component", np.array(STATES, dtype="<U8"))
    coords["chunk"] = ("chunk", np.array(checked(grid), dtype="<U16"))
    ds = xr.Dataset(data, coords=coords, attrs=dict(meta))
    ds["period"].attrs["meaning"] = ("k: period-k gait (1..16); 0: aperiodic; -1: fall; -2: not computed; "
                                     "-3: no gait (at rest or dying out, reason in fall_reason)")
    if "lyapunov" in ds.data_vars:
        ds["lyapunov"].attrs["meaning"] = ("largest Lyapunov exponent per step of an aperiodic cell "
                                           "(> 0: chaos); NaN for the other classes")
    for name, unit in (("speed", "m/s"), ("step_period", "s"), ("dX", "m"), ("cycle_time", "s"),
                       ("alpha", "rad"), ("elapsed", "s")):
        if name in ds.data_vars:
            ds[name].attrs["units"] = unit
    return ds, enc


def _read_attrs(path: Path) -> dict | None:
    try:
        attrs = json.loads((path / ".zattrs").read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return attrs if isinstance(attrs, dict) else None


def read_meta(path: str | Path) -> dict:
    """The attributes of the atlas store at `path` (DataError if it is none or damaged)."""
    path = Path(path)
    if not path.is_dir():
        raise DataError(f"{path}: no atlas store there")
    attrs = _read_attrs(path)
    if attrs is None:
        if (path / ".zattrs").exists():
            raise DataError(f"{path}/.zattrs: unreadable (not a JSON object)")
        raise DataError(f"{path}: not an atlas store (no Zarr attributes)")
    fmt = attrs.get("format")
    if fmt != FORMAT:
        if isinstance(fmt, str) and fmt.startswith("pvpdw-atlas/"):
            raise DataError(f"{path}: an atlas store of format {fmt}; this pvpdw reads {FORMAT} "
                            "(compute the map again)")
        raise DataError(f"{path}: not an atlas store of format {FORMAT}")
    if not (path / CREATED).exists():
        raise DataError(f"{path}: an incomplete atlas store (its creation was interrupted); "
                        "run the same `pvpdw atlas` again to make it afresh")
    return attrs


def interrupted(path: str | Path) -> bool:
    """Is `path` the leftover of an interrupted creation (no marker, nothing but what a
    creation writes, so no row)? It is then safe to clear."""
    path = Path(path)
    if (path / CREATED).exists():
        return False
    attrs = _read_attrs(path)
    if attrs is not None and attrs.get("format") != FORMAT:
        return False   # a foreign or older store: never cleared
    if any(p.name not in (".zarray", ".zattrs") for p in (path / "done").glob("*")):
        return False   # a row is marked done: no creation leaves that
    names = {*CELL_VARS, *ROW_VARS, *COORDS, *STATES, *COORDINATES, *EXTRA_VARS, *LYAPUNOV}
    for p in path.iterdir():
        if p.name in (LOCK, ".zgroup", ".zattrs", ".zmetadata") or p.name.startswith(".pvpdw-atlas"):
            continue
        if not (p.is_dir() and (p.name in names or p.name in _robot_names())):
            return False
    return True


def _robot_names() -> list[str]:
    from pvpdw_cosim.params import robot_names
    return robot_names()


def exists(path: str | Path) -> bool:
    """Is there anything at `path` but the lock file?"""
    path = Path(path)
    return path.exists() and any(p.name != LOCK for p in path.iterdir())


def _digest(data: bytes) -> int:
    return int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")


class Store:
    """An open atlas store: its grid, which rows are done (verified), write a row (call
    under `lock`)."""

    def __init__(self, path: str | Path, writable: bool = True) -> None:
        import zarr
        self.path = Path(path)
        self.meta = read_meta(self.path)
        try:
            self.grid = Grid.from_dict(self.meta["grid"])
        except (PvpdwError, KeyError, TypeError) as e:
            raise DataError(f"{self.path}: the atlas store's grid attribute is damaged ({e})") from None
        missing = [k for k in MATCH_KEYS if k not in self.meta]
        if missing or self.meta["grid_parameters"] != self.grid.names:
            raise DataError(f"{self.path}: the atlas store's attributes are damaged "
                            f"({'no ' + missing[0] if missing else 'grid_parameters'})")
        layout = _layout(self.grid)
        # the arrays as Zarr reads them (.zmetadata) and as each .zarray says: both must agree
        # with the grid, or readers of the two would see different stores
        for consolidated in (False, True):
            try:
                with _quiet():
                    group = zarr.open_group(str(self.path), mode="r+" if writable else "r",
                                            zarr_format=2, use_consolidated=consolidated)
                    names = set(group.array_keys())
            except Exception as e:  # noqa: BLE001 (zarr raises many kinds on a damaged store)
                raise DataError(f"{self.path}: cannot open the atlas store ({e})") from None
            lacking = [v for v in layout if v not in names]
            if lacking:
                raise DataError(f"{self.path}: the atlas store lacks {', '.join(lacking)}")
            arrays = {}
            for name, (_, shape, chunks, dtype) in layout.items():
                try:
                    a = group[name]
                except Exception as e:  # noqa: BLE001
                    raise DataError(f"{self.path}: cannot open {name} ({e})") from None
                sep = getattr(a.metadata, "dimension_separator", ".")
                if a.shape != shape or a.chunks != chunks or a.dtype != dtype or sep != ".":
                    raise DataError(f"{self.path}: {name} has shape {a.shape}, chunks {a.chunks}, "
                                    f"dtype {a.dtype}; the grid needs {shape}, {chunks}, {dtype}")
                # every chunk of a row is a file, even one that equals the fill value (a missing
                # file is then always damage, never "all fill")
                arrays[name] = a.with_config({"write_empty_chunks": True}) if writable else a
        self.group, self.arrays = group, arrays
        for axis in self.grid.axes:
            try:
                ok = axis.name in names and self.group[axis.name].shape == (len(axis),) and \
                    np.array_equal(self.group[axis.name][...], np.array(axis.values))
            except Exception:  # noqa: BLE001 (an unreadable chunk)
                ok = False
            if not ok:
                raise DataError(f"{self.path}: the coordinate {axis.name} is damaged (not the grid's values)")
        self._along = self.grid.names.index(self.grid.along)

    @classmethod
    def create(cls, path: str | Path, grid: Grid, meta: Mapping) -> Store:
        """Make the store in `path` (under `lock`). A creation interrupted before is cleared
        first: Zarr's append mode, which lets the lock file be, must never meet arrays that
        exist (xarray refuses: "variable 'elapsed' already exists, but encoding was provided")."""
        path = Path(path)
        if exists(path):
            if not interrupted(path):
                raise DataError(f"{path}: not empty; choose another --out")
            for p in path.iterdir():
                if p.name != LOCK:
                    shutil.rmtree(p) if p.is_dir() else p.unlink()
        ds, enc = _template(grid, meta)
        try:
            with _quiet():
                ds.to_zarr(str(path), mode="a", encoding=enc, consolidated=True, zarr_format=2,
                           compute=False)
            with replacing(path / CREATED) as tmp:   # the store is complete from here on
                tmp.write_text(json.dumps({"created": meta.get("created")}) + "\n")
        except OSError as e:
            raise DataError(f"{path}: cannot write the atlas store ({e.strerror or e}); "
                            "run the same command again when there is room") from None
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
        old, new = (self.meta.get("fmu") or {}).get("guid"), meta["fmu"]["guid"]
        if old != new:
            raise DataError(f"{self.path}: made with FMU {old}, this is {new}; use another --out")
        changed = [k for k, v in meta.get("versions", {}).items()
                   if (self.meta.get("versions") or {}).get(k) != v]
        return [f"resuming {self.path} with other package versions ({', '.join(changed)})"] if changed else []

    # ------------------------------------------------------------------ rows
    def _chunk(self, name: str, row: tuple[int, ...]) -> Path:
        """The file of `row`'s chunk of variable `name` (Zarr 2, '.'-separated indices)."""
        dims = _layout(self.grid)[name][0]
        it = iter(row)
        index = [0 if d == self.grid.along or d not in self.grid.names else next(it) for d in dims]
        return self.path / name / ".".join(map(str, index))

    def _per_row(self, name: str, problems: list[str]) -> np.ndarray:
        """A row variable read whole, or row by row when a chunk is unreadable (a damaged
        chunk reads as zeros and is named in `problems`)."""
        a = self.arrays[name]
        try:
            return np.asarray(a[...])
        except Exception:  # noqa: BLE001 (a damaged chunk: find it below)
            out = np.zeros(a.shape, dtype=a.dtype)
            for row in self.grid.rows():
                try:
                    out[row] = a[row]
                except Exception:  # noqa: BLE001
                    problems.append(f"{name} chunk {self._chunk(name, row).name} is unreadable")
            return out

    def verify(self) -> tuple[np.ndarray, list[str]]:
        """(done, problems): the rows marked done whose every chunk is there with its digest,
        and one line per damaged chunk."""
        problems: list[str] = []
        done = self._per_row("done", problems).astype(bool)
        sums = self._per_row("checksum", problems)
        for row in zip(*np.nonzero(done), strict=True):
            row = tuple(int(i) for i in row)
            for k, name in enumerate(checked(self.grid)):
                f = self._chunk(name, row)
                try:
                    ok = _digest(f.read_bytes()) == int(sums[row][k])
                    why = "damaged (its digest differs)"
                except OSError:
                    ok, why = False, "missing"
                if not ok:
                    problems.append(f"{name} chunk {f.name} is {why}")
                    done[row] = False
        return done, problems

    def first_cells(self, done: np.ndarray) -> dict[str, np.ndarray]:
        """Per row: the start state, and the period and end state of its first cell (read
        for the rows `done`, verified; the others' chunks may be damaged or missing)."""
        sel = tuple(0 if i == self._along else slice(None) for i in range(len(self.grid.axes)))
        try:
            return {"start": np.asarray(self.arrays["start"][...]),
                    "period": np.asarray(self.arrays["period"][sel]),
                    "state": np.asarray(self.arrays["state"][sel])}
        except Exception:  # noqa: BLE001 (a damaged chunk of a row not done: read row by row)
            rows = [tuple(int(i) for i in r) for r in zip(*np.nonzero(done), strict=True)]
            out = {"start": np.full(done.shape + (4,), np.nan), "period": np.full(done.shape, NOT_DONE),
                   "state": np.full(done.shape + (4,), np.nan)}
            for row in rows:
                it = iter(row)
                cell = tuple(0 if i == self._along else next(it) for i in range(len(self.grid.axes)))
                out["start"][row] = self.arrays["start"][row]
                out["period"][row] = self.arrays["period"][cell]
                out["state"][row] = self.arrays["state"][cell]
            return out

    def write_row(self, row: tuple[int, ...], result: Mapping[str, np.ndarray]) -> None:
        """Write one row's cells (the row's chunk of every variable), its digests, then mark
        it done."""
        it = iter(row)
        sel = tuple(slice(None) if i == self._along else next(it) for i in range(len(self.grid.axes)))
        try:
            for name in cell_vars(self.grid):
                self.arrays[name][sel] = result[name]
            self.arrays["start"][row] = result["start"]
            sums = [_digest(self._chunk(name, row).read_bytes()) for name in checked(self.grid)]
            self.arrays["checksum"][row] = np.array(sums, dtype=np.uint64)
            self.arrays["done"][row] = 1
        except OSError as e:
            raise DataError(f"{self.path}: cannot write a row ({e.strerror or e}); the rows written "
                            "are kept: free some room and add --resume") from None

    def write_summary(self) -> dict:
        """Write summary.json in the store (call under `lock`); return it."""
        summary = self.summary()
        write_json_atomic(self.path / SUMMARY, summary)
        return summary

    def summary(self) -> dict:
        """The class counts and steps of the rows done (verified)."""
        done, _ = self.verify()
        cells = np.expand_dims(done, self._along)
        period = np.where(cells, np.asarray(self.arrays["period"][...]), NOT_DONE)
        lyap = np.asarray(self.arrays["lyapunov"][...]) if "lyapunov" in self.arrays else None
        return summarize(self.grid.names, period, np.asarray(self.arrays["steps_simulated"][...]), done,
                         lyap)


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


def load(path: str | Path, damaged: str = "refuse"):
    """The atlas at `path` as an xarray Dataset of numbers (loaded, `period` an int8). Every
    done row is verified first: a damaged one is a DataError naming the first damaged chunk
    (`damaged="mask"`: its cells read as not computed instead). Cells of rows not done read
    as not computed (period -2)."""
    import xarray as xr
    path = Path(path) if isinstance(path, (str, os.PathLike)) else path
    if not isinstance(path, Path):
        raise DataError(f"an atlas store is a folder, got {path!r:.60}")
    store = Store(path, writable=False)
    done, problems = store.verify()
    if problems and damaged != "mask":
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise DataError(f"{path}: damaged: {problems[0]}{more}; `pvpdw atlas ... --resume` "
                        "recomputes such rows")
    try:
        ds = xr.open_zarr(str(path), consolidated=True, mask_and_scale=False).load()
    except Exception as e:  # noqa: BLE001 (zarr and numcodecs raise many kinds)
        raise DataError(f"{path}: cannot read the atlas store ({e})") from None
    grid = store.grid
    mask = xr.DataArray(done, dims=[a.name for a in grid.row_axes])
    for name in CLASS_VARS:
        if name in ds:
            ds[name] = ds[name].where(mask, NOT_DONE).astype(np.int8)
    ds["done"] = mask.astype(np.uint8)
    ds.attrs["grid_parameters"], ds.attrs["along"] = grid.names, grid.along
    return ds


def class_label(code: int) -> str:
    """'period k', 'aperiodic', 'fall', 'no gait' or 'not computed' for a class code."""
    labels = {int(Code.APERIODIC): "aperiodic", int(Code.FALL): "fall", int(Code.NO_GAIT): "no gait",
              NOT_DONE: "not computed"}
    return labels.get(int(code), f"period {int(code)}")


def summarize(names: list[str], period: np.ndarray, steps: np.ndarray, done: np.ndarray,
              lyapunov: np.ndarray | None = None) -> dict:
    """What an atlas holds: cells per class (and their fraction of the cells computed: for a
    basin, the basin fraction of each attractor), steps simulated (per class and in all).
    With the cells' Lyapunov exponents, the aperiodic class is split into "chaotic" cells
    (a positive exponent) and "transient" ones (the others: not positive, or NaN when the
    walker fell on the way)."""
    computed = period != NOT_DONE
    classes = {}
    for code in sorted(set(period[computed].ravel().tolist()), key=lambda c: (c <= 0, abs(c))):
        m = period == code
        classes[class_label(code)] = {
            "cells": int(m.sum()), "fraction": int(m.sum()) / int(computed.sum()),
            "steps_per_cell": round(float(steps[m].mean()), 1)}
        if lyapunov is not None and code == int(Code.APERIODIC):
            chaotic = int((m & (lyapunov > 0)).sum())
            classes["aperiodic"] |= {"chaotic": chaotic, "transient": int(m.sum()) - chaotic}
    return {"shape": dict(zip(names, period.shape, strict=True)),
            "cells": int(period.size), "cells_computed": int(computed.sum()),
            "rows_done": int(done.sum()), "rows": int(done.size),
            "steps": int(steps[computed].sum()),
            "steps_per_cell": round(float(steps[computed].mean()), 1) if computed.any() else None,
            "classes": classes}
