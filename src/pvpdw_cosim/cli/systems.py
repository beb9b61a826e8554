"""`pvpdw system` and `pvpdw cosim`: systems of FMUs as SSP files, and the master that runs them."""
from __future__ import annotations

import argparse
import json
import math

from pvpdw_cosim.cli.args import add_param, count, number, parameters, positive

SYSTEMS = ("pvpdw", "stabilized")   # pvpdw_cosim.systems.catalog.SYSTEMS (checked by the tests)
ORDERINGS = ("jacobi", "gauss-seidel", "libcosim")


def cmd_system(args: argparse.Namespace) -> int:
    from pvpdw_cosim.systems.catalog import make_system
    from pvpdw_cosim.systems.ssp import write_ssp
    system, info = make_system(args.name, parameters(args.param), dphi_max=args.dphi_max,
                               step_size=args.step)
    path = write_ssp(system, args.out)
    if args.json:
        print(json.dumps({"ssp": str(path), **info}, indent=1))
    else:
        print(path)
        if "controller" in info:
            c = info["controller"]
            mus = ", ".join(f"{m[0]:.6f}" + (f"{m[1]:+.6f}j" if m[1] else "")
                            for m in c["open_loop_multipliers"])
            print(f"held 1-period gait: multipliers {mus}; deadbeat gain K = "
                  + ", ".join(f"{k:.6g}" for k in c["K"]) + f", |dphi| <= {c['dphi_max']:g} rad")
    return 0


def cmd_cosim(args: argparse.Namespace) -> int:
    from pvpdw_cosim.errors import InputError
    from pvpdw_cosim.params import robot
    from pvpdw_cosim.systems.master import run_libcosim, run_ssp
    from pvpdw_cosim.systems.ssp import SspFile
    if args.steps is None and args.stop is None:
        raise InputError("give --steps N or --stop T")
    if args.perturb is not None and not math.isfinite(args.perturb):
        raise InputError(f"--perturb must be finite, got {args.perturb}")
    if args.ordering == "libcosim":
        run = run_libcosim(args.file, args.step, steps=args.steps, stop=args.stop, perturb=args.perturb)
    else:
        run = run_ssp(args.file, args.step, steps=args.steps, stop=args.stop, ordering=args.ordering,
                      perturb=args.perturb)
    with SspFile(args.file) as f:
        plant = [c for c in f.system.components if c.name == "biped"] or f.system.components[:1]
        p = robot({k: v for k, v in plant[0].parameters.items() if k in _model_params()})
    from pvpdw_cosim.cycle import cycle_values
    if args.json:
        out = run.to_dict() | {"file": str(args.file),
                               "cycle_last_2": (cycle_values(run.steps[-2:], p)
                                                if len(run.steps) >= 2 else None)}
        print(json.dumps(out, indent=1))
        return 1 if run.fell else 0
    print(f"{args.file}: {run.ordering}, step {run.step_size:g} s, {len(run.steps)} heel strikes, "
          f"t = {run.end_time:.6g} s")
    print(f"{'step':>4} {'t [s]':>10} {'alpha':>12} {'T [s]':>10} {'dX [m]':>10} {'SR':>10} {'dphi':>11}")
    for s in run.steps:
        print(f"{s['step']:>4} {s['t_impact']:10.5f} {s['alpha']:12.9f} {s['T']:10.6f} {s['dX']:10.6f} "
              f"{s['SR']:10.7f} {s.get('dphi', 0.0):11.3e}")
    if run.fell:
        print(f"FELL: {run.reason}")
        return 1
    return 0


def cmd_system_study(args: argparse.Namespace) -> int:
    from pvpdw_cosim.systems.study import run_all
    res = run_all(args.out, quick=args.quick)
    for f in res["figures"]:
        print(f)
    print(f"{args.out}/systems_study.json")
    return 0


def _model_params() -> set[str]:
    from pvpdw_cosim.params import names
    return set(names())


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("system", help="write a system of FMUs as an SSP 1.0 archive (.ssp)",
                       description="Write DIR/NAME.ssp: SystemStructure.ssd (components, "
                       "connectors, connections, parameter values) and the FMUs in resources/. "
                       "pvpdw: the biped driven by the PVPDW-law controller FMU. stabilized: the "
                       "biped with its own law and the step-to-step controller FMU holding its "
                       "1-period gait (deadbeat gain computed for the given parameters).")
    p.add_argument("name", metavar="NAME", help=f"the system: {', '.join(SYSTEMS)}")
    add_param(p)
    p.add_argument("--dphi-max", type=positive, default=None,
                   help="stabilized: bound on |dphi| in rad (default: the controller's, 0.01)")
    p.add_argument("--step", type=positive, default=1e-3,
                   help="fixed step written for libcosim (OSP annotation; default 0.001 s)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for NAME.ssp")
    p.add_argument("--json", action="store_true", help="print the gait and the gains as JSON")
    p.set_defaults(func=cmd_system)

    p = sub.add_parser("cosim", help="run an .ssp system with the package's fmpy master (or libcosim)",
                       description="Co-simulate an SSP system with a fixed communication step. "
                       "Prints one line per heel strike of the biped; --json prints an object "
                       "whose `steps` have the keys of `pvpdw gait --json`.")
    p.add_argument("file", metavar="FILE.ssp")
    p.add_argument("--step", type=number, required=True, metavar="H",
                   help="communication step in s (> 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--steps", type=count, metavar="N", help="stop after N heel strikes")
    g.add_argument("--stop", type=positive, metavar="T", help="stop at time T s")
    p.add_argument("--perturb", type=number, metavar="EPS",
                   help="start off the bound gait state by EPS in theta1, dtheta1, dtheta2 "
                        "(theta2 = -theta1)")
    p.add_argument("--ordering", choices=ORDERINGS, default="jacobi",
                   help="jacobi (default, as libcosim), gauss-seidel (plant first), or libcosim "
                        "(run by libcosimpy)")
    p.add_argument("--json", action="store_true", help="print the run as JSON")
    p.set_defaults(func=cmd_cosim)

    p = sub.add_parser("system-study", help="the communication-step and controller measurements",
                       description="Run the measurements of docs/systems.md (communication step, "
                       "masters, holding the 1-period gait, the l_T range for R = 0.3, torque "
                       "pulses) and write systems_study.json and three figures to --out "
                       "(about 1.5 minutes on 2 cores; --quick: a coarse version).")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quick", action="store_true", help="fewer step sizes and l_T values")
    p.set_defaults(func=cmd_system_study)
