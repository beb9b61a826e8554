"""What runs on a Dask worker: the two tasks (a run of seeds, a row), on the worker's FMU
copies (atlas.fmu_copies: each task carries the FMU's bytes and their SHA-256 digest)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from .fmu_copies import fmu_copy
from .grid import Settings
from .row import compute_row, compute_seed


def _companions(companions: Sequence[tuple[str, bytes]]) -> None:
    """Keep the FMUs a cell kind runs besides the biped's (atlas.cells.companion_fmus)."""
    for key, data in companions:
        fmu_copy(key, data)


def seed_task(key: str, fmu: bytes, params: Sequence[Mapping[str, float]], start: Sequence[float],
              settings: Settings, head: bool, companions: Sequence[tuple[str, bytes]] = ()) -> list[dict]:
    """The first cells of a run of rows, each from the one before (the first from `start`;
    with `head`, the fixed transient: it is the root); `companions`: (digest, bytes) of the
    other FMUs the cells run."""
    out = []
    _companions(companions)
    with fmu_copy(key, fmu).use() as sim:
        for i, p in enumerate(params):
            seed = compute_seed(sim, p, start, settings, head and i == 0)
            out.append(seed)
            start = seed["carry"]
    return out


def row_task(key: str, fmu: bytes, row_params: Mapping[str, float], along: str,
             values: Sequence[float], seed: Mapping, settings: Settings,
             companions: Sequence[tuple[str, bytes]] = ()) -> dict:
    """The rest of a row from its seed."""
    _companions(companions)
    with fmu_copy(key, fmu).use() as sim:
        return compute_row(sim, row_params, along, values, seed, settings)


def noop(x: int) -> int:
    return x
