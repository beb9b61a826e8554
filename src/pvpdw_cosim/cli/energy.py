"""`pvpdw energy-budget` and `pvpdw closed-loop-range`: where the input energy of each step
goes along l_T, and how far the step-to-step controller's loop holds the 1-period gait."""
from __future__ import annotations

import argparse
import json

from pvpdw_cosim.cli.args import add_param, number, numbers, output_dir, parameters, positive, positive_int


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("energy-budget", help="each step's energy budget along a parameter, every branch",
                       description="Trace the 1-period branch and the branches born at its period "
                       "doublings (continuation), and write each gait's per-step budget: positive and "
                       "negative input work, heel-strike loss, the time from the swing leg's retraction "
                       "to the strike; JSON (energy_budget.json) and a figure (energy_budget.png).")
    p.add_argument("--name", default="l_T", help="the parameter continued (default l_T)")
    p.add_argument("--from", dest="start", type=number, default=0.0, metavar="X", help="start (default 0)")
    p.add_argument("--to", dest="stop", type=number, default=0.345, metavar="X", help="end (default 0.345)")
    p.add_argument("--max-period", type=positive_int, default=4, metavar="K",
                   help="largest period followed at a doubling (default 4)")
    p.add_argument("--every", type=positive_int, default=1, metavar="N",
                   help="budget every N-th continuation point (and each branch's last; default 1)")
    p.add_argument("--out", required=True, help="folder for energy_budget.json and energy_budget.png")
    p.add_argument("--json", action="store_true", help="print the JSON instead of a summary")
    add_param(p, "a base parameter (default R=0.3); repeatable")
    p.set_defaults(func=cmd_budget)

    q = sub.add_parser("closed-loop-range", help="the step-to-step loop along l_T, its multipliers and end",
                       description="For each l_T: the 1-period gait, the deadbeat gain, the multipliers "
                       "of the closed-loop step map as the co-simulation realises it (fitted, with the "
                       "communication delay) and whether the loop holds the gait; then where the largest "
                       "multiplier crosses 1 and its type (closed_loop_range.json).")
    q.add_argument("--lT", type=numbers, required=True, metavar="X,Y,...", help="values of l_T (m)")
    q.add_argument("--R", type=positive, default=0.3, help="foot radius (m, default 0.3)")
    q.add_argument("--step", type=positive, default=0.01, metavar="H", help="communication step (s, default 0.01)")
    q.add_argument("--steps", type=positive_int, default=200, metavar="N",
                   help="steps of the hold test (held: within 1e-6 over the second half; default 200)")
    q.add_argument("--out", required=True, help="folder for closed_loop_range.json")
    q.add_argument("--json", action="store_true", help="print the JSON instead of a table")
    q.set_defaults(func=cmd_range)


def _write(folder, name: str, data: dict):
    from pvpdw_cosim.records import replacing
    path = output_dir(folder) / name
    with replacing(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, default=float))
    return path


def cmd_budget(args: argparse.Namespace) -> int:
    from pvpdw_cosim.plots.energy import budget_figure
    from pvpdw_cosim.robustness.energy import budget_along
    output_dir(args.out)
    over = {"R": 0.3, **parameters(args.param)}
    res = budget_along(args.name, args.start, args.stop, over, args.max_period, args.every)
    path = _write(args.out, "energy_budget.json", res)
    fig = budget_figure(res, output_dir(args.out) / "energy_budget.png")
    if args.json:
        print(json.dumps(res, indent=1, default=float))
        return 0
    print(f"{path}, {fig}")
    for b in res["bifurcations"]:
        print(f"{b['type']} of the {b['period']}-period branch at {args.name} = {b['param']:.8f}")
    last = {}
    for r in res["points"]:
        last[r["period"]] = r
    for k, r in sorted(last.items()):
        negs = ", ".join(f"{-s['W_neg']:.4f}" for s in r["steps"])
        print(f"{k}-period at {args.name} = {r[args.name]:.4f}: cycle SR {r['cycle_SR']:.6f} = tan(phi) "
              f"{r['tan_phi']:.6f} + {r['SR_excess']:.6f}; |W-| per step {negs} J")
    return 0


def cmd_range(args: argparse.Namespace) -> int:
    from pvpdw_cosim.systems.closed_range import closed_loop_range, range_end
    output_dir(args.out)
    rows = closed_loop_range(args.lT, R=args.R, h=args.step, n_steps=args.steps)
    res = {"R": args.R, "h": args.step, "steps": args.steps, "rows": rows, "end": range_end(rows)}
    path = _write(args.out, "closed_loop_range.json", res)
    if args.json:
        print(json.dumps(res, indent=1, default=float))
        return 0
    print(path)
    for r in rows:
        if "max_abs_closed_loop_multiplier" not in r:
            print(f"l_T = {r['l_T']:.4f}: {r['reason']}")
            continue
        ratio = "-" if r["alpha_ratio"] is None else f"{r['alpha_ratio']:.3f}"
        print(f"l_T = {r['l_T']:.4f}: held {r['held']}, open-loop |mu| {r['max_abs_open_loop_multiplier']:.3f}, "
              f"closed loop |mu| {r['max_abs_closed_loop_multiplier']:.3f} ({r['leading']}), "
              f"alpha deviation ratio {ratio}")
    e = res["end"]
    print("no crossing of |mu| = 1 in the values" if e is None else
          f"the loop loses the gait at l_T = {e['l_T']:.4f} m (between {e['between'][0]:g} and "
          f"{e['between'][1]:g}): a {e['type']}")
    return 0
