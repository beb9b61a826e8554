"""What runs on a Dask worker: the FMU plugin and the two tasks (a row's seed, a row).

The client sends the FMU's bytes once, inside `FMUPlugin`; `setup` writes them to the
worker's own temporary folder, and each worker thread keeps one Simulator for the worker's
life (no extraction per cell or row, no file system shared with the client).
"""
from __future__ import annotations

import shutil
import tempfile
import threading
from collections.abc import Mapping, Sequence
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
        self.lock = threading.Lock()

    def simulator(self):
        sim = getattr(self.local, "sim", None)
        if sim is None:
            from pvpdw_cosim.simulate import Simulator
            sim = self.local.sim = Simulator(self.path)
            with self.lock:
                self.sims.append(sim)
        return sim

    def teardown(self, worker=None) -> None:
        for sim in getattr(self, "sims", []):
            sim.close()
        if getattr(self, "dir", None):
            shutil.rmtree(self.dir, ignore_errors=True)


def _sim(plugin: str):
    return get_worker().plugins[plugin].simulator()


def seed_task(plugin: str, params: Sequence[Mapping[str, float]], start: Sequence[float],
              settings: Settings, head: bool) -> list[dict]:
    """The first cells of a run of rows, each from the one before (the first from `start`;
    with `head`, the fixed transient: it is the root)."""
    sim, out = _sim(plugin), []
    for i, p in enumerate(params):
        seed = compute_seed(sim, p, start, settings, head and i == 0)
        out.append(seed)
        start = seed["carry"]
    return out


def row_task(plugin: str, row_params: Mapping[str, float], along: str, values: Sequence[float],
             seed: Mapping, settings: Settings) -> dict:
    """The rest of a row from its seed."""
    return compute_row(_sim(plugin), row_params, along, values, seed, settings)


def noop(x: int) -> int:
    return x
