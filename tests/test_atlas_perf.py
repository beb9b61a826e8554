"""The atlas's start is computed once: the collocation origin is kept in the cache."""
from __future__ import annotations

import pytest

from pvpdw_cosim.atlas import run as atlas_run


def test_collocation_origin_is_cached_to_the_bit(tmp_path, monkeypatch):
    monkeypatch.setenv("PVPDW_CACHE", str(tmp_path))
    items = (("R", 0.15), ("l_T", -0.3))
    atlas_run._collocation_origin.cache_clear()
    first = atlas_run._collocation_origin(items)
    assert atlas_run._origin_file(items).exists()

    def no_solver(*a, **kw):
        raise AssertionError("the collocation solver ran although the origin was cached")
    monkeypatch.setattr("pvpdw_cosim.periodic.solve_periodic_gait", no_solver)
    atlas_run._collocation_origin.cache_clear()
    assert atlas_run._collocation_origin(items) == first   # the same floats, read back
    # another first cell is another entry
    assert atlas_run._origin_file((("R", 0.2), ("l_T", -0.3))) != atlas_run._origin_file(items)
    # a damaged entry is recomputed (here: by the solver, which now refuses)
    atlas_run._origin_file(items).write_text("{not json")
    atlas_run._collocation_origin.cache_clear()
    with pytest.raises(AssertionError, match="solver ran"):
        atlas_run._collocation_origin(items)
    atlas_run._collocation_origin.cache_clear()
