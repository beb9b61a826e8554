"""The numbers of the pages, rendered from the result files the commands wrote.

A page marks a generated span as `<!-- generated:KEY -->TEXT<!-- /generated -->`; TEXT is
RENDER[KEY](results), where results are the JSON files of docs/figures/ that
docs/make-figures.sh wrote: gait.json (`pvpdw gait --json`), periodic.json (`pvpdw periodic
--json`), continuation.json (`pvpdw continue`), sweeps.json (`pvpdw figures`), cascade.json
(`pvpdw continue --max-period 32`) and lyapunov.json (`pvpdw lyapunov --grid`).

    python docs/tables.py          # rewrite the spans of README.md and docs/*.md

tests/test_docs.py checks that the committed pages equal their rendering, so a number in
them cannot drift from the file it was read from.
"""
from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "figures"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SPAN = re.compile(r"(<!-- generated:([\w-]+) -->)(.*?)(<!-- /generated -->)", re.S)


def load(folder: Path = RESULTS) -> dict:
    return {name: json.loads((folder / f"{name}.json").read_text())
            for name in ("gait", "periodic", "continuation", "sweeps", "cascade", "lyapunov")}


def _pair(values, fmt: str) -> str:
    return " / ".join(format(v, fmt) for v in values)


def _doublings(res: dict) -> list[float]:
    """The period-doubling values of the continuation, in the order of the cascade."""
    return sorted(b["param"] for b in res["continuation"]["bifurcations"] if b["type"] == "PD")


def _flip(periodic: dict) -> float:
    return min(m[0] for m in periodic["multipliers"])


def key_finding(res: dict) -> str:
    p, g = res["periodic"], res["gait"]
    steps = g["steps"][-g["cycle_steps"]:]
    dX = {round(s["dX"], 9) for s in steps}
    mus = ", ".join(f"{m[0]:.3f}" for m in p["multipliers"])
    kind = "stable" if p["stable"] else ("flip-unstable" if _flip(p) < -1 else "unstable")
    return (f"the Table I 1-period gait has specific resistance **SR = {p['cycle_SR']:.6f}** "
            f"(the paper reports 0.0109) and it is **{kind}** (multipliers {mus}). A simulation "
            f"settles on a stable **{g['period']}-period gait** (alpha "
            f"{_pair(sorted(s['alpha'] for s in steps), '.5f')} rad, "
            + ("equal step lengths" if len(dX) == 1 else "step lengths " + _pair(sorted(dX), ".6f"))
            + f", cycle SR {g['cycle_SR']:.6f})")


def doublings(res: dict) -> str:
    pd, R = _doublings(res), res["continuation"]["base"]["R"]
    later = ", ".join(f"{v:.8f} ({2 ** i} to {2 ** (i + 1)})" for i, v in enumerate(pd[1:], 1))
    return (f"for R = {R:g} m the 1-period gait is stable for l_T up to {pd[0]:.8f} m; the "
            f"doublings follow at {later} m, a cascade accumulating near l_T = {pd[-1]:.3f} m")


def reproduce_table(res: dict) -> str:
    p, g, sw = res["periodic"], res["gait"], res["sweeps"]
    steps = g["steps"][-g["cycle_steps"]:]
    pr = g["params"]
    M, tan_phi = 2 * pr["m"] + pr["m_T"], math.tan(pr["phi"])
    rec = g["recorded"]
    dE_err = max(abs(s["dE"] - M * pr["g"] * tan_phi * s["dX"]) / s["dE"] for s in rec)
    srs = sorted(s["SR"] for s in rec)
    dX = sorted({round(s["dX"], 6) for s in steps})
    fine, (c3, c4) = sw["enlarged"], sw["coarse"]
    pd = _doublings(res)
    after = [f"{what} from l_T = {v:g} m" for v, what in fine["transitions"]
             if v > fine["doubling"][1] and what != "fell"]
    sl = fine["slopes"]
    first, last = c3["first"], c3["last_1_period"]
    rows = [
        ("Table I, 1-period gait (`pvpdw periodic`)",
         f"SR **{p['cycle_SR']:.6f}**, v {p['cycle_v']:.5f} m/s, T {p['cycle_T']:.5f} s; "
         f"**{'stable' if p['stable'] else 'unstable'}** (flip, multiplier {_flip(p):.3f})",
         "SR **0.0109**, stable"),
        ("Table I, what a simulation settles on (`pvpdw gait`)",
         f"**{g['period']}-period** gait: alpha {_pair((s['alpha'] for s in steps), '.5f')} rad, "
         f"T {_pair((s['T'] for s in steps), '.5f')} s, dX "
         + (f"{dX[0]:.6f} m for both steps; " if len(dX) == 1 else f"{_pair(dX, '.6f')} m; ") +
         f"per-step SR {_pair((s['SR'] for s in steps), '.6f')}; **cycle SR {g['cycle_SR']:.6f}**, "
         f"cycle speed {g['cycle_v']:.5f} m/s", "1-period"),
        ("SR >= tan(phi) (Eq. 25)",
         f"every recorded step ({len(rec)}): the step with weak retraction at "
         f"{srs[0]:.5f}, tan(phi) = {tan_phi:.5f}, the one with strong retraction at {srs[-1]:.5f}",
         "\"the influence of swing-leg retraction is weak and strong\""),
        ("restored energy", f"dE = M g tan(phi) dX on every recorded step (to {dE_err:.0e}, relative)",
         "Eq. 21"),
        (f"R = {fine['R']:g} m, first period doubling",
         f"l_T between {fine['doubling'][0]:g} and {fine['doubling'][1]:g} m in the sweep of Figs. 8-9 "
         f"(every {fine['step']:g} m, {fine['transient']} + {fine['record']} steps per value; the values "
         f"between settle on no period within that transient); by continuation (`pvpdw continue`) "
         f"at {pd[0]:.8f} m",
         "below 0.3 m is not reported: the paper's Table I gait (l_T = 0.3 m) is 1-period"),
        (f"R = {fine['R']:g} m, further doublings, fall",
         "; ".join(after) + f"; falls at l_T = {fine['fall']:g} m ({fine['step']:g} m sweep) / "
         f"{c3['fall']:g} m ({c3['step']:g} m sweep); by continuation the doublings follow at "
         + ", ".join(f"{v:.5f}" for v in pd[1:]) + " m",
         "limit of l_T \"less than 0.4 m\""),
        (f"R = {c4['R']:g} m",
         f"doubling between {c4['doubling'][0]:g} and {c4['doubling'][1]:g} m ({c4['step']:g} m sweep), "
         + ", ".join(f"{what} from {v:g} m" for v, what in c4["transitions"]
                     if v > c4["doubling"][1] and what != "fell") + f", falls at {c4['fall']:g} m",
         "\"a larger R increases the stable domain\""),
        ("speed and step period vs l_T",
         f"speed falls, step period grows as l_T grows (R = {c3['R']:g} m: {first['cycle_v']:.4f} m/s, "
         f"{first['step_period']:.3f} s at l_T = {first['value']:g} m; {last['cycle_v']:.4f} m/s, "
         f"{last['step_period']:.3f} s at {last['value']:g} m, the last 1-period value)", "same trends"),
        ("after the first doubling",
         f"the cycle speed falls {sl['cycle_v_period_2'] / sl['cycle_v_period_1']:.1f} times faster "
         f"({sl['cycle_v_period_2']:.2f} against {sl['cycle_v_period_1']:.2f} m/s per m of l_T) and "
         f"the cycle SR rises {sl['cycle_SR_period_2'] / sl['cycle_SR_period_1']:.1f} times faster "
         f"({sl['cycle_SR_period_2']:.4f} against {sl['cycle_SR_period_1']:.4f} per m; least-squares "
         f"slopes over the 2- and the 1-period values of the Figs. 8-9 sweep)",
         "\"decreases / increases more rapidly after the first bifurcation point\""),
        ("step length, restored energy", "grow with l_T up to the first doubling, then shrink. They "
         "do not split in the 2-period gait (Eq. 28) and do split from the 4-period gait on (Figs. 6 "
         "and 7)", "same"),
    ]
    return "\n".join(["| | this project | paper |", "|---|---|---|",
                      *(f"| {a} | {b} | {c} |" for a, b, c in rows)])


def feigenbaum(res: dict) -> str:
    from pvpdw_cosim.periodic.cascade import cascade
    c = cascade(res["cascade"]["bifurcations"])
    rows = [f"| {d['period']} \u2192 {d['to_period']} | {d['param']:.8f} | "
            + (f"{c['ratios'][i - 1]:.4f}" if 0 < i <= len(c["ratios"]) else "") + " |"
            for i, d in enumerate(c["doublings"])]
    return "\n".join(["| doubling | l_T (m) | delta_n |", "|---|---|---|", *rows,
                      f"| accumulation (estimate) | {c['accumulation']:.8f} | |"])


def chaos(res: dict) -> str:
    ly, acc = res["lyapunov"], _accumulation(res)
    pts = ly["points"]
    after = [p for p in pts if p["value"] > acc]
    below = [p for p in pts if p["value"] < acc]
    top = max(after, key=lambda p: p["exponent"])
    positive = [p for p in after if p["exponent"] > 0]
    end = (f"the walk falls at l_T = {ly['fell_at']['value']:.4f} m" if ly["fell_at"]
           else f"the walk lasts to the sweep's end, l_T = {pts[-1]['value']:.4f} m")
    return (f"below the accumulation point every exponent is negative or zero within the estimate's "
            f"noise (the largest {max(p['exponent'] for p in below):+.4f} per step, at a doubling); past it "
            f"{len(positive)} of {len(after)} values have a positive exponent, up to "
            f"{top['exponent']:+.4f} per step at l_T = {top['value']:.4f} m; {end}")


def _accumulation(res: dict) -> float:
    from pvpdw_cosim.periodic.cascade import cascade
    return cascade(res["cascade"]["bifurcations"])["accumulation"]


RENDER: dict[str, Callable[[dict], str]] = {
    "key-finding": key_finding, "doublings": doublings, "reproduce-table": reproduce_table,
    "feigenbaum": feigenbaum, "chaos": chaos}


def render(text: str, res: dict) -> str:
    """`text` with every generated span's content rendered anew (a table on lines of its own)."""
    def one(m: re.Match) -> str:
        body = RENDER[m.group(2)](res)
        if "\n" in body:
            body = f"\n\n{body}\n\n"
        return m.group(1) + body + m.group(4)
    return SPAN.sub(one, text)


def main() -> int:
    res = load()
    for page in PAGES:
        text = page.read_text()
        new = render(text, res)
        if new != text:
            page.write_text(new)
            print(f"rewrote {page.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
