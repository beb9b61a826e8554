"""What a sweep shows: period changes, the first doubling, the fall."""
from __future__ import annotations

from collections.abc import Sequence

from pvpdw_cosim.steady.sweep import SweepSpec


def _period_text(p: int | None) -> str:
    return "aperiodic" if p is None else f"period {p}"


def transitions(records: Sequence[dict]) -> list[tuple[float, str]]:
    """(value, what starts there): each change of period along the sweep, and falls."""
    out: list[tuple[float, str]] = []
    last = object()
    for r in records:
        what = "fell" if r["fell"] else _period_text(r["period"])
        if what != last:
            out.append((r["value"], what))
            last = what
    return out


def first_doubling(records: Sequence[dict]) -> float | None:
    """The first value with a period above 1 after a 1-period gait (None if there is none)."""
    seen_one = False
    for r in records:
        if r["fell"]:
            continue
        if r["period"] == 1:
            seen_one = True
        elif seen_one and r["period"] is not None and r["period"] >= 2:
            return r["value"]
    return None


def doubling_bracket(records: Sequence[dict]) -> tuple[float | None, float | None]:
    """(last 1-period value, first value with a period >= 2 after it): the first doubling
    lies between them; values in between did not settle (see gait.detect_period)."""
    last_one = None
    for r in records:
        if r["fell"]:
            continue
        if r["period"] == 1:
            last_one = r["value"]
        elif last_one is not None and r["period"] is not None and r["period"] >= 2:
            return last_one, r["value"]
    return last_one, None


def fall_value(records: Sequence[dict]) -> float | None:
    return next((r["value"] for r in records if r["fell"]), None)


def summary(spec: SweepSpec, records: Sequence[dict]) -> str:
    parts = [f"{v:g}: {w}" for v, w in transitions(records)]
    return f"{spec.name}: {len(records)} values; " + ("; ".join(parts) or "nothing done")
