"""A Dask worker's FMU files: the copies its tasks brought, found by their SHA-256 digest.

Each task carries the FMU's bytes and their SHA-256 digest. A worker writes an FMU it has
not seen to its own temporary folder and keeps it, with one Simulator per worker thread, in
a cache of at most `CACHE` FMUs keyed by the digest: no extraction per cell or row, no file
system shared with the client, and nothing registered on the cluster that could outlive a
client killed mid-map (a worker plugin would stay on every worker for good). An FMU pushed
out of the cache, or left at the worker's exit, frees an instance only once no task uses it.
"""
from __future__ import annotations

import atexit
import hashlib
import shutil
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

CACHE = 2   # FMUs a worker keeps (two maps with different FMUs at once stay fast)


class FMUCopy:
    """An FMU written to a temporary folder, and one Simulator per thread that uses it."""

    def __init__(self, fmu: bytes, name: str) -> None:
        self.name = name
        self.dir = Path(tempfile.mkdtemp(prefix="pvpdw-atlas-worker-"))
        self.path = self.dir / "pvpdw_biped.fmu"
        self.path.write_bytes(fmu)
        self.local = threading.local()
        self.sims: list = []
        self.busy: set[int] = set()
        self.closed = False
        self.lock = threading.Lock()

    @contextmanager
    def use(self) -> Iterator:
        """This thread's Simulator (made on first use), for the duration of a task."""
        with self.lock:
            if self.closed:
                raise RuntimeError(f"the FMU copy {self.name} was closed")
            sim = getattr(self.local, "sim", None)
            if sim is None:
                from pvpdw_cosim.simulate import Simulator
                sim = self.local.sim = Simulator(self.path)
                self.sims.append(sim)
            self.busy.add(id(sim))
        try:
            yield sim
        finally:
            with self.lock:
                self.busy.discard(id(sim))
                if self.closed:
                    self._close(sim)

    def _close(self, sim) -> None:
        sim.close()
        if all(s.fmu is None for s in self.sims):
            shutil.rmtree(self.dir, ignore_errors=True)

    def close(self) -> None:
        """Free the instances no task uses; the last task out frees the rest and the folder."""
        with self.lock:
            self.closed = True
            for sim in self.sims:
                if id(sim) not in self.busy:
                    sim.close()
            if not self.busy:
                shutil.rmtree(self.dir, ignore_errors=True)


_cache: OrderedDict[str, FMUCopy] = OrderedDict()
_cache_lock = threading.Lock()


def packed(path: str | Path) -> tuple[str, bytes]:
    """(SHA-256 digest, bytes) of the FMU file at `path`: what a task carries to a worker
    (`fmu_copy`'s arguments) and the digest a cell kind records."""
    data = Path(path).read_bytes()
    return hashlib.sha256(data).hexdigest(), data


def fmu_copy(key: str, fmu: bytes) -> FMUCopy:
    """The worker's copy of the FMU with digest `key` (made from `fmu` on first use; the
    least recently used copy beyond CACHE is closed)."""
    with _cache_lock:
        copy = _cache.get(key)
        if copy is None:
            if hashlib.sha256(fmu).hexdigest() != key:
                raise ValueError("the FMU's bytes do not have the digest sent with them")
            copy = _cache[key] = FMUCopy(fmu, key[:12])
            while len(_cache) > CACHE:
                _cache.popitem(last=False)[1].close()
        _cache.move_to_end(key)
        return copy


@atexit.register
def _close_all() -> None:
    with _cache_lock:
        while _cache:
            _cache.popitem()[1].close()


def shipped(key: str) -> Path | None:
    """The file of the FMU with digest `key` if a task brought it to this worker (None else)."""
    with _cache_lock:
        copy = _cache.get(key)
        return None if copy is None or copy.closed else copy.path


def companion(model: str, digest: str) -> Path:
    """The FMU of controller `model` with SHA-256 `digest`: the copy a Dask task shipped to
    this worker (`shipped`), else this machine's build of it, if it is that FMU."""

    from pvpdw_cosim.errors import DataError
    from pvpdw_cosim.systems.controllers import fmu_path

    path = shipped(digest)
    if path is not None:
        return path
    path = fmu_path(model)
    if packed(path)[0] != digest:
        raise DataError(f"the {model} FMU here ({path}) is not the one the basin was made with "
                        f"(SHA-256 {digest[:12]}...): make the map afresh")
    return path
