"""`pvpdw gsn`: the gait sensitivity norm and the floor-step limits of a walker's gait."""
from __future__ import annotations

import argparse
import json

from pvpdw_cosim.cli.args import add_param, parameters, positive, positive_int


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("gsn", help="gait sensitivity norm and floor-step limits of the stable gait",
                       description="Find the stable gait (the smallest stable period), compute Hobbelen "
                       "& Wisse's gait sensitivity norm to one floor step from the collocation's "
                       "linearized step map and from the FMU (central differences), and the largest "
                       "single step down and up it survives.")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--steps", type=positive_int, default=100, metavar="K", help="strikes in the norm (default 100)")
    p.add_argument("--survive", type=positive_int, default=50, metavar="N",
                   help="steps without a fall that make a floor step tolerated (default 50)")
    p.add_argument("--scan-step", type=positive, default=1e-3, metavar="M", help="scan step in dh (m, default 0.001)")
    p.add_argument("--scan-to", type=positive, default=0.1, metavar="M",
                   help="largest |dh| scanned (m, default 0.1)")
    p.add_argument("--controller", choices=("stepcontrol", "energy"), default=None,
                   help="measure the 1-period gait held by this controller FMU (GSN from the FMUs only)")
    add_param(p)
    p.set_defaults(func=cmd_gsn)


def cmd_gsn(args: argparse.Namespace) -> int:
    from pvpdw_cosim.robustness.report import robustness
    if args.controller:
        return _controlled(args)
    out = robustness(parameters(args.param), K=args.steps, survive_steps=args.survive,
                     scan_step=args.scan_step, scan_to=args.scan_to)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for line in out.get("unstable", []):
        print(line)
    if out["gsn"] is None:
        print(f"no GSN: {out['why']}")
        return 0
    print(f"stable {out['stable_gait']['period']}-period gait; GSN over K = {out['K']} strikes:")
    for ph in out["phases"]:
        def edge(v):
            return "none up to the scan's end" if v is None else f"{v:.5f} m"
        print(f"  step at the strike ending step {ph['phase']}: GSN {ph['gsn_linear']:.10g} (linearized), "
              f"{ph['gsn_fmu']:.10g} (FMU); max step down {edge(ph['max_step_down'])}, up "
              f"{edge(ph['max_step_up'])}; tolerated beyond: down {ph['tolerated_beyond_down']}, "
              f"up {ph['tolerated_beyond_up']}")
    return 0


def _controlled(args: argparse.Namespace) -> int:
    from pvpdw_cosim.robustness.closed_loop import controlled_robustness
    out = controlled_robustness(args.controller, parameters(args.param), K=args.steps,
                                survive_steps=args.survive, scan_step=args.scan_step, scan_to=args.scan_to)
    if args.json:
        print(json.dumps(out, indent=1))
    elif out["gsn_fmu"] is None:
        print(f"no GSN: {out['why']}")
    else:
        def edge(v):
            return "none up to the scan's end" if v is None else f"{v:.5f} m"
        print(f"1-period gait held by {args.controller}: GSN {out['gsn_fmu']:.10g} over K = {out['K']} strikes "
              f"(FMUs); max step down {edge(out['max_step_down'])}, up {edge(out['max_step_up'])}")
    return 0
