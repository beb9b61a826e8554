"""What runs on a Dask worker: the FMU plugin and the two tasks (a run of seeds, a row).

The client sends the FMU's bytes once per map, inside `FMUPlugin`; `setup` writes them to
the worker's own temporary folder, and each worker thread keeps one Simulator for the map
(no extraction per cell or row, no file system shared with the client). A task borrows its
thread's Simulator with `FMUPlugin.use`; the plugin's teardown (the map ended, or was
interrupted while a cancelled task still runs) frees an instance only once no task uses it.
"""
from __future__ import annotations

import shutil
import tempfile
import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

from distributed import WorkerPlugin, get_worker

from .grid import Settings
from .row import compute_row, compute_seed


class FMUPlugin(WorkerPlugin):
    """The FMU for the workers: its bytes, and one Simulator per worker thread."""

    def __init__(self, fmu: bytes, name: str) -> None:
        self.fmu, self.name = fmu, name

    def setup(self, worker=None) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="pvpdw-atlas-worker-"))
        self.path = self.dir / "pvpdw_biped.fmu"
        self.path.write_bytes(self.fmu)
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
                raise RuntimeError(f"the worker plugin {self.name} was torn down")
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

    def teardown(self, worker=None) -> None:
        with self.lock:
            self.closed = True
            for sim in self.sims:
                if id(sim) not in self.busy:
                    sim.close()
            if not self.busy:
                shutil.rmtree(self.dir, ignore_errors=True)


def _plugin(name: str) -> FMUPlugin:
    return get_worker().plugins[name]


def seed_task(plugin: str, params: Sequence[Mapping[str, float]], start: Sequence[float],
              settings: Settings, head: bool) -> list[dict]:
    """The first cells of a run of rows, each from the one before (the first from `start`;
    with `head`, the fixed transient: it is the root)."""
    out = []
    with _plugin(plugin).use() as sim:
        for i, p in enumerate(params):
            seed = compute_seed(sim, p, start, settings, head and i == 0)
            out.append(seed)
            start = seed["carry"]
    return out


def row_task(plugin: str, row_params: Mapping[str, float], along: str, values: Sequence[float],
             seed: Mapping, settings: Settings) -> dict:
    """The rest of a row from its seed."""
    with _plugin(plugin).use() as sim:
        return compute_row(sim, row_params, along, values, seed, settings)


def noop(x: int) -> int:
    return x
