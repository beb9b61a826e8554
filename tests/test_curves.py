"""Two-parameter bifurcation curves (periodic.curves, `pvpdw curve`) against one-parameter
continuation, the eigen-decomposition of the monodromy, and a small simulated atlas.

The curves run interpreted (no codegen); the default scheme where 1e-7 / 1e-8 are checked,
a coarse one for the command line and the 2-period curve.
"""
from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from pvpdw_cosim.cli import main as pvpdw_main
from pvpdw_cosim.errors import DataError, InputError
from pvpdw_cosim.periodic import continuation, curves, gait
from pvpdw_cosim.periodic.collocation import Scheme
from pvpdw_cosim.plots import subplots
from pvpdw_cosim.plots.curves import draw_curves

COARSE = Scheme(12, 3)
ROWS = (0.25, 0.3, 0.35, 0.4)      # R of the test atlas's rows
GRID = 0.01                        # its l_T step


@pytest.fixture(scope="module")
def pd_curve():
    """The period-1 doubling curve in (l_T, R), started as `--from l_T=0.19,R=0.3`."""
    return curves.trace_curve("pd", ("l_T", "R"), {"l_T": 0.19, "R": 0.3},
                              ranges={"R": (ROWS[0], ROWS[-1])})


def _doubling(R: float, lo: float, hi: float, period: int = 1, scheme: Scheme | None = None) -> float:
    """The l_T of the doubling of the `period`-period gait that `continue` finds at R."""
    an = continuation.analyse("l_T", lo, hi, {"R": R}, period=period, max_period=period,
                              scheme=scheme or Scheme())
    pds = [b.param for b in an.bifurcations if b.type == "PD" and b.period == period]
    assert len(pds) == 1
    return pds[0]


def _at(curve: curves.Curve, R: float) -> curves.CurvePoint:
    (pt,) = [p for p in curve.points if abs(p.lams[1] - R) < 1e-12]
    return pt


# ---------------------------------------------------------------------------- PD, period 1
def test_pd_curve_passes_through_the_one_parameter_doublings(pd_curve):
    """At R = 0.3 (the start, refined by the augmented Newton) and at R = 0.4 (reached by
    two-parameter continuation) the curve's l_T is the doubling that `continue` locates."""
    assert [e.type for e in pd_curve.events] == ["end", "start", "end"]
    for R, lo, hi in ((0.3, 0.17, 0.2), (0.4, 0.23, 0.26)):
        assert _at(pd_curve, R).lams[0] == pytest.approx(_doubling(R, lo, hi), abs=1e-7)
    np.testing.assert_allclose(_at(pd_curve, 0.3).lams[0], 0.18611988, atol=5e-9)   # README


def test_critical_multiplier_stays_at_minus_one(pd_curve):
    """The eigenvalues of the monodromy (stability.py, IFT on the collocation equations) have
    -1 at every point; its eigenvector is the augmented unknown v."""
    assert len(pd_curve.points) >= 5
    for pt in pd_curve.points:
        assert abs(pt.critical + 1.0) < 1e-8
        assert np.all(np.abs(pt.others + 1.0) > 0.1)          # a simple multiplier at -1
        v = pt.system.eigenvector(pt.z)
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-9)
        M = pt.gait.monodromy
        assert np.linalg.norm(M @ v + v) < 1e-8
        mu, V = np.linalg.eig(M)
        e = np.real(V[:, np.argmin(np.abs(mu + 1))])
        assert min(np.linalg.norm(v - e), np.linalg.norm(v + e)) < 1e-7
    # the curve bounds the stable 1-period region: the other multipliers are inside there
    assert all(pt.record()["others_inside"] for pt in pd_curve.points)


def test_small_atlas_boundary_lies_on_the_curve(pd_curve, sim, tmp_path):
    """Rows of a small atlas (steady-gait sweeps in l_T by simulation of the FMU, one per R):
    where period 1 gives way to period 2 is within one grid cell of the curve."""
    from pvpdw_cosim.steady.sweep import SweepSpec, run_sweep
    Rs = np.array([pt.lams[1] for pt in pd_curve.points])
    lts = np.array([pt.lams[0] for pt in pd_curve.points])
    assert np.all(np.diff(Rs) > 0) and np.all(np.diff(lts) > 0)
    for R in ROWS:
        spec = SweepSpec(param="l_T", start=0.12, stop=0.30, step=GRID, fixed={"R": R})
        recs = run_sweep(spec, tmp_path, sim=sim)
        periods = [r["period"] for r in recs]
        values = [r["value"] for r in recs]
        last1 = max(v for v, k in zip(values, periods, strict=True) if k == 1)
        first2 = min(v for v, k in zip(values, periods, strict=True) if k == 2)
        assert last1 < first2 and all(k == 1 for v, k in zip(values, periods, strict=True) if v < last1)
        boundary = 0.5 * (last1 + first2)
        on_curve = float(np.interp(R, Rs, lts))
        assert abs(boundary - on_curve) <= GRID, (R, last1, first2, on_curve)
        assert last1 < on_curve < first2


# ---------------------------------------------------------------------------- fold
def test_fold_curve_passes_through_the_fold_in_psi():
    """Started at l_T = 0.28, the fold curve in (psi, l_T) reaches l_T = 0.3 (Table I) at the
    fold that `continue` finds in psi there."""
    c = curves.trace_curve("fold", ("psi", "l_T"), {"psi": -0.05, "l_T": 0.28},
                           ranges={"l_T": (0.28, 0.3)})
    an = continuation.analyse("psi", -0.04, -0.07, max_period=1)
    (fold,) = [b.param for b in an.bifurcations if b.type == "fold"]
    end = c.points[-1]
    assert end.lams[1] == pytest.approx(0.3, abs=1e-12)
    assert end.lams[0] == pytest.approx(fold, abs=1e-7)
    assert end.lams[0] == pytest.approx(-0.0522738, abs=1e-7)          # README
    assert all(abs(pt.critical - 1.0) < 1e-8 for pt in c.points)
    assert c.points[0].lams[0] < end.lams[0] - 1e-3                     # it moved in psi


# ---------------------------------------------------------------------------- others
def test_two_period_doubling_curve():
    """--period 2: the 2 -> 4 doubling curve; at its other end it is `continue`'s 2 -> 4
    doubling of the 2-period branch (coarse scheme on both sides)."""
    c = curves.trace_curve("pd", ("l_T", "R"), {"l_T": 0.33, "R": 0.3}, period=2,
                           ranges={"R": (0.3, 0.33)}, directions=(1.0,), scheme=COARSE)
    end = c.points[-1]
    assert end.lams[1] == pytest.approx(0.33, abs=1e-12)
    two = continuation.solve_periodic_gait(2, {"R": 0.33, "l_T": end.lams[0] + 0.01}, scheme=COARSE)
    an = continuation.analyse("l_T", end.lams[0] + 0.01, end.lams[0] - 0.02, start_gait=two,
                              max_period=2, scheme=COARSE)
    (pd,) = [b.param for b in an.bifurcations if b.type == "PD" and b.period == 2]
    assert end.lams[0] == pytest.approx(pd, abs=1e-7)
    for pt in c.points:
        assert gait.minimal_period(pt.gait) == 2 and abs(pt.critical + 1) < 1e-8


def test_events_along_the_doubling_curve():
    """Up from R = 0.3 (coarse scheme) the 1 -> 2 curve turns in R, meets a second multiplier
    at -1 and ends where the step shrinks to the at-rest limit; each event is where its test
    function vanishes, checked on the located point."""
    c = curves.trace_curve("pd", ("l_T", "R"), {"l_T": 0.19, "R": 0.3}, scheme=COARSE,
                           directions=(1.0,), ranges={"R": (0.3, 0.7)},
                           settings=curves.CurveSettings(ds_max=0.08))
    kinds = [e.type for e in c.events]
    assert kinds[0] == "start" and kinds[-2:] == ["invalid", "end"]
    turns = [e for e in c.events if e.type == "turning_point" and e.detail.endswith("in R")]
    assert turns
    top = turns[0].point
    assert abs(top.tangent[-1]) < 1e-8 * abs(top.tangent[-2])
    assert top.lams[1] == pytest.approx(max(p.lams[1] for p in c.points), abs=1e-10)
    (r2,) = [e.point for e in c.events if e.type == "R2"]
    assert np.min(np.abs(r2.others + 1.0)) < 1e-4 and abs(r2.critical + 1) < 1e-4
    end = c.points[-1]
    # it ends where the step shrinks to the at-rest limit (cycle.MIN_ALPHA): no gait beyond
    assert abs(end.gait.margins["step"]) < 1e-8 and c.events[-2].detail.startswith("step")
    assert min(abs(a) for a in end.gait.alphas) == pytest.approx(1e-3, abs=1e-8)
    assert all(pt.gait.valid for pt in c.points[:-1])


def test_cli_margins_are_the_gait_margins():
    from pvpdw_cosim.cli import curves as cli_curves
    assert cli_curves.MARGINS == gait.MARGINS


def test_validity_curve_holds_the_margin_at_zero():
    """A zero-impulse curve in (psi, l_T): the vertical impulse from the impact map of each
    point's gait (PeriodicGait.steps) is zero; it starts where `continue` loses validity."""
    c = curves.trace_curve("validity", ("psi", "l_T"), {"psi": -0.03, "l_T": 0.3},
                           margin="impulse_y", ranges={"l_T": (0.29, 0.3)}, scheme=COARSE)
    assert c.margin[0] == "impulse_y"
    an = continuation.analyse("psi", -0.03, -0.08, max_period=1, scheme=COARSE)
    (lost,) = [b.param for b in an.bifurcations if b.type == "invalid" and b.detail == "impulse_y"]
    start = next(e.point for e in c.events if e.type == "start")
    assert start.lams == (pytest.approx(lost, abs=1e-7), 0.3)
    assert len(c.points) >= 3
    for pt in c.points:
        assert abs(pt.gait.steps[c.margin[1]]["impulse_y"]) < 1e-9


# ---------------------------------------------------------------------------- command line
@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("curve")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = pvpdw_main(["curve", "--kind", "pd", "--params", "l_T,R", "--from", "l_T=0.19,R=0.3",
                         "--range", "R=0.29:0.32", "--json", "--out", str(out), "--no-progress",
                         "--elements", "12", "--degree", "3"])
    return rc, json.loads(buf.getvalue()), out


def test_curve_command_json_and_files(cli_run):
    rc, data, out = cli_run
    assert rc == 0
    assert data["kind"] == "pd" and data["params"] == ["l_T", "R"] and data["period"] == 1
    assert len(data["points"]) >= 3
    for pt in data["points"]:
        assert {"l_T", "R", "alpha", "T", "SR", "multipliers"} <= set(pt)
        assert len(pt["alpha"]) == len(pt["T"]) == 1 and len(pt["multipliers"]) == 3
        assert all(len(m) == 2 for m in pt["multipliers"])
        assert 0.29 - 1e-12 <= pt["R"] <= 0.32 + 1e-12
    assert {"start", "end"} <= {e["type"] for e in data["events"]}
    assert all({"type", "l_T", "R"} <= set(e) for e in data["events"])
    assert sorted(round(e["R"], 12) for e in data["events"] if e["type"] == "end") == [0.29, 0.32]
    saved = json.loads((out / "curve.json").read_text())
    assert saved["points"] == data["points"] and saved["events"] == data["events"]
    rows = (out / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("l_T,R,alpha_0,T_0,SR") and len(rows) == len(data["points"]) + 1
    assert len((out / "events.csv").read_text().splitlines()) == len(data["events"]) + 1
    assert (out / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_draw_curves_on_an_atlas_axes(cli_run):
    _, data, out = cli_run
    fig, ax = subplots()
    (line,) = draw_curves(ax, [out / "curve.json"], "l_T", "R")
    assert line.get_label() == "PD 1\u21922"
    np.testing.assert_allclose(line.get_xdata(), [p["l_T"] for p in data["points"]])
    fig, ax = subplots()
    (line,) = draw_curves(ax, [out / "curve.json"], "R", "l_T")     # the atlas's axes swapped
    np.testing.assert_allclose(line.get_xdata(), [p["R"] for p in data["points"]])
    with pytest.raises(DataError, match="the axes are"):
        draw_curves(ax, [out / "curve.json"], "psi", "R")
    with pytest.raises(DataError, match="not a curve"):
        draw_curves(ax, [out / "events.csv"], "l_T", "R")


@pytest.mark.parametrize("argv, says", [
    (["--params", "l_T", "--from", "l_T=0.19"], "needs two parameters"),
    (["--params", "l_T,l_T", "--from", "l_T=0.19"], "must differ"),
    (["--params", "l_T,pvpdw_on", "--from", "l_T=0.19,pvpdw_on=1"], "two real model parameters"),
    (["--params", "l_T,nope", "--from", "l_T=0.19,nope=1"], "unknown parameter"),
    (["--params", "l_T,R", "--from", "l_T=0.19"], "the start needs exactly l_T=V,R=V"),
    (["--params", "l_T,R", "--from", "l_T=0.19,R=0.3", "--range", "R=0.4:0.3"], "LO must be below HI"),
    (["--params", "l_T,R", "--from", "l_T=0.19,R=0.3", "--range", "R=0.35:0.4"], "outside its range"),
    (["--params", "l_T,R", "--from", "l_T=0.19,R=0.3", "--set", "R=0.3"], "cannot also be fixed"),
    (["--params", "l_T,R", "--from", "l_T=0.19,R=0.3", "--kind", "validity", "--margin", "early_strike"],
     "invalid choice"),
    (["--params", "l_T,R", "--from", "l_T=0.0,R=0.3", "--elements", "12", "--degree", "3"],
     "no period doubling of the 1-period gait in l_T within [-0.05, 0.05] at R = 0.3"),
])
def test_bad_input_exits_with_one_line(argv, says, capsys):
    try:
        rc = pvpdw_main(["curve", "--kind", "pd", "--no-progress", *argv])
    except SystemExit as e:    # usage errors leave through argparse
        rc = e.code
    assert rc == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pvpdw: error: "), lines
    assert says in lines[0]


def test_bad_input_from_the_shell():
    """The same through the installed command line: one line on stderr, status 2."""
    for argv in (["--params", "l_T"], ["--params", "l_T,R", "--from", "l_T=0.0,R=0.3",
                                      "--elements", "12", "--degree", "3"]):
        r = subprocess.run([sys.executable, "-m", "pvpdw_cosim.cli", "curve", "--kind", "pd",
                            "--from", "l_T=0.19", "--no-progress", *argv],
                           capture_output=True, text=True, timeout=120)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("pvpdw: error: "), r.stderr


def test_untraceable_margin_is_refused():
    with pytest.raises(InputError, match="on/off condition: not traceable"):
        curves.trace_curve("validity", ("l_T", "R"), {"l_T": 0.7, "R": 0.3}, margin="early_strike")
